"""Identify a simulated cell offline, as the console's simple experiments do, into the dry run's model.

:func:`identify_simulated` runs the two experiments of the console's System identification view on a
:class:`~grindforce.control.spec.PlantSpec` by open-loop simulation (:mod:`grindforce.sysid.experiment`):
the random-input frequency response with the tool's position measured (low gain, 1024 ticks, 256-sample
segments) and the eq. 24 compliance test at the widest amplitude that keeps the peak force at 80 % of the
cap, and turns their results into an :class:`~grindforce.control.dryrun.IdentifiedModel` exactly as the
server does with stored results (:func:`~grindforce.control.dryrun.identified_model`). The CLI's
``grindforce dryrun`` and ``bench/dryrun.py`` use it; the server reads the experiments it stored.
The two study builders take the cell's period (None: 28 ms): the experiments sample at it, their
``ticks`` stay ticks of 28 ms (the record's duration); the dry run's model is identified at the
same period (:func:`identify_simulated`'s ``period``), as the server's is at its cell's.

Pure numpy/scipy/pydantic.
"""

from __future__ import annotations

from ..control import units
from ..control.dryrun import IdentifiedModel, identified_model
from ..control.spec import PlantSpec
from .excitation import COMPLIANCE_AMPLITUDES, COMPLIANCE_FREQUENCY, RECORD_PERIOD
from .study import ComplianceStudySpec, FrfStudySpec, run_compliance_study, run_frf_study

PEAK_FORCE_SHARE = 0.8
"""The compliance test's peak force, as a share of the force cap, on the cell's nominal compliance."""


def frf_study(plant: PlantSpec, ticks: int = 1024, gain: float = 50.0, period: float | None = None) -> FrfStudySpec:
    """The console's "frf, low" experiment: a filtered random input, the position measured, no sine tests."""
    return FrfStudySpec.model_validate({"units": "product", "period_s": period, "plant": plant.model_dump(),
                                        "output": "position",
                                        "random": {"gain": gain, "filtered": True, "ticks": ticks},
                                        "segment": min(256, ticks // 4), "sines": []})


def compliance_study(plant: PlantSpec, force_cap: float = 45.0, ticks: int = 1024,
                     period: float | None = None) -> ComplianceStudySpec:
    """The console's compliance experiment: eq. 24 at the widest amplitude under the cap, pairs n ticks
    (of the period) apart."""
    cfg = plant.build("product", units.SAMPLE_PERIOD if period is None else period)
    amp = units.counts_to_mm(COMPLIANCE_AMPLITUDES[-1])
    widest = float(cfg.compliance.deflection(PEAK_FORCE_SHARE * force_cap)) / 2.0
    freq = max(COMPLIANCE_FREQUENCY, 1.0 / (ticks * RECORD_PERIOD))  # one whole cycle in a short record
    return ComplianceStudySpec.model_validate({
        "units": "product", "period_s": period, "plant": plant.model_dump(), "ticks": ticks, "frequency": freq,
        "amplitudes": [min(amp, widest)], "pair_delay": int(round(cfg.phase_delay_ticks(freq))),
        "transition": 2 * cfg.hysteresis_width if cfg.hysteresis > 0 else 0.0})


def identify_simulated(plant: PlantSpec, *, force_cap: float = 45.0, ticks: int = 1024,
                       period: float | None = None) -> IdentifiedModel:
    """The simulated cell ``plant`` as its identification sees it (the sensor's lag, noise and resolution and
    the command counts are the cell's own settings, as on the server), the cell ticking every ``period`` s
    (None: 28 ms): the experiments and the model at that period."""
    frf = run_frf_study(frf_study(plant, ticks, period=period))
    comp = run_compliance_study(compliance_study(plant, force_cap, ticks, period=period))
    fit = comp.fits[comp.best]
    beta = fit.hysteresis.get("beta") if isinstance(fit.hysteresis, dict) else None
    period = units.SAMPLE_PERIOD if period is None else float(period)
    cfg = plant.build("product", period)
    return identified_model(
        frf={"analysis": frf.to_dict(records=False)},
        compliance={"a": comp.model.a, "b": comp.model.b, "hysteresis": beta}, nominal=cfg,
        sensor_filter=cfg.sensor_filter, noise_std=cfg.noise_std, sensor_resolution=cfg.sensor_resolution,
        quantize_counts=cfg.quantize_counts,
        source={"response": "frf study (simulated, 1024 ticks)" if ticks == 1024 else f"frf study ({ticks} ticks)",
                "compliance": "compliance study (simulated)", "noise": "the plant's noise_std",
                "sensor": "the plant's sensor"}, period=period)


__all__ = ["identify_simulated", "frf_study", "compliance_study"]
