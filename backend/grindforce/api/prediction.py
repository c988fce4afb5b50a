"""The dry run of a planned pass on this cell's identified model, as the routes and the run start use it (no HTTP).

The identified model is the latest complete frequency-response and compliance experiments
(:mod:`grindforce.store.identified`), the cell's nominal plant filling the gaps; the prediction is
:func:`grindforce.control.dryrun.dry_run`, judged by the worker's own safety supervisor.
"""

from __future__ import annotations

import time
from typing import Any

from ..control.dryrun import DEFAULT_NOISE, IdentifiedModel, dry_run, identified_model, plan_for_pass
from ..control.measured import sensor_filter
from ..control.precheck import Check
from ..control.spec import RunSpec
from ..loop.safety import SafetyLimits, SafetySupervisor
from ..store.identified import latest_compliance, latest_frf, latest_sensor_noise
from .deps import cell_plant

MAX_TICKS = 40_000
"""Longest pass a dry run simulates (18.7 minutes; about a second of CPU): a longer one is not predicted."""
MAX_POINTS = 4096
"""Trace points returned and stored (a longer pass is decimated by a whole stride)."""


def identified_cell_model(session, settings, limits: SafetyLimits) -> IdentifiedModel:
    """The cell as identified, at the cell's period: the latest sysid fits, the cell's nominal plant and sensor
    where there are none."""
    period = settings.cell.period_s
    nominal = cell_plant(settings).build("product", period)
    simulated = settings.cell.kind == "simulated"
    source: dict[str, Any] = {}
    frf = latest_frf(session)
    comp = latest_compliance(session)
    if frf is not None:
        source["response"] = f"experiment {frf[0]}"
    if comp is not None:
        source["compliance"] = f"experiment {comp[0]}"
    if limits.check_identified_noise is not None:
        noise, source["noise"] = limits.check_identified_noise, "limits.check_identified_noise"
    elif simulated:
        noise, source["noise"] = nominal.noise_std, "the simulated cell's noise_std"
    elif (measured := latest_sensor_noise(session, cell=settings.cell.name)) is not None:
        noise, source["noise"] = measured[1], f"the sensor check of run {measured[0]} (at rest)"
    else:
        noise, source["noise"] = DEFAULT_NOISE, "the thesis' 2 dN (no identified noise: limits.check_identified_noise)"
    if simulated:
        lag, resolution, counts = nominal.sensor_filter, nominal.sensor_resolution, nominal.quantize_counts
        source["sensor"] = "the simulated cell's sensor"
    else:
        hz = (settings.cell.sensor or {}).get("filter_hz", 60) if settings.cell.kind == "valii_astek" else None
        lag = sensor_filter(int(hz), period) if hz else None
        resolution, counts = 0.0, settings.cell.kind == "valii_astek"
        source["sensor"] = f"the Astek filter at {hz} Hz" if hz else "no sensor lag known"
    return identified_model(frf=frf[1] if frf else None, compliance=comp[1] if comp else None, nominal=nominal,
                            sensor_filter=lag, noise_std=noise, sensor_resolution=resolution, quantize_counts=counts,
                            source=source, period=period)


def _decimate(traces: dict[str, list], ticks: int) -> tuple[dict[str, list], int]:
    stride = max(1, -(-ticks // MAX_POINTS))
    if stride == 1:
        return traces, 1
    return {k: v[::stride] for k, v in traces.items()}, stride


def predict(session, spec: RunSpec, limits: SafetyLimits, settings) -> dict:
    """The dry run of ``spec`` (product units) on this cell's identified model under ``limits``, JSON-ready.

    At the cell's period (the spec's profile and delay in seconds become its ticks), as the worker runs it."""
    spec = spec.at_period(settings.cell.period_s)
    if spec.ticks > MAX_TICKS:
        return {"ok": None, "ticks": spec.ticks, "summary": f"not predicted: {spec.ticks} ticks is longer than the "
                                                           f"dry run's {MAX_TICKS}", "traces": None}
    model = identified_cell_model(session, settings, limits)
    # with contact_uncertainty > 0 the contact search and landing are predicted too, on the nominal surface;
    # their settle waits what the cell's retract takes (the simulated cell is the spec's plant; a hardware driver 0)
    period = model.period_s
    retract = (spec.to_product().plant.build("product", period).retract_ticks() if settings.cell.kind == "simulated"
               else 0)
    plan, _ = plan_for_pass(spec, limits, retract, period)
    started = time.perf_counter()
    result = dry_run(spec, model, safety=SafetySupervisor(limits, period), force_cap=limits.force_cap,
                     contact_force=limits.contact_threshold, contact=plan)
    result.elapsed_s = time.perf_counter() - started
    out = result.to_dict()
    out["traces"], out["stride"] = _decimate(out["traces"], spec.ticks)
    if out.get("contact") and out["contact"].get("traces"):
        c = out["contact"]
        c["traces"], c["stride"] = _decimate(c["traces"], len(c["traces"]["k"]))
    out["period_s"] = period
    return out


def prediction_check(prediction: dict) -> Check:
    """The dry run as one item of the pre-start check."""
    if prediction.get("ok") is None:
        return Check("dry_run", None, prediction.get("summary", "not predicted"))
    m = prediction.get("metrics") or {}
    values = {"rms_error": m.get("rms_error"), "max_error": m.get("max_error"), "peak_force": m.get("peak_force"),
              "trip": (prediction.get("trip") or {}).get("cause"),
              "contact_lost_ticks": prediction["contact_loss"]["ticks"],
              "linearised_radius": prediction["stability"]["linearised_radius"]}
    return Check("dry_run", bool(prediction["ok"]), "dry run on the identified cell: " + prediction["summary"], values)


def predict_for_start(session, spec: RunSpec, limits: SafetyLimits, settings) -> dict | None:
    """The prediction stored with a run as it starts; a failure to predict never stops a pass (it is recorded)."""
    try:
        return predict(session, spec, limits, settings)
    except (ValueError, ArithmeticError, TypeError, KeyError) as exc:
        return {"ok": None, "summary": f"not predicted: {type(exc).__name__}: {exc}", "traces": None}


__all__ = ["MAX_TICKS", "MAX_POINTS", "predict", "predict_for_start", "identified_cell_model", "prediction_check"]
