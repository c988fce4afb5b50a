"""The dry run: a planned pass simulated in closed loop on the cell's *identified* model, before it touches the work.

The identified cell (:class:`IdentifiedModel`) is what system identification found, not what
the law assumes: the robot's response (the frequency-response fit: a delay, or FIR taps carrying
the fractional delay and the servo's roll-off, :func:`~grindforce.control.laws.extended.response_from_sysid`),
the compliance of the latest compliance fit (with its loading/unloading hysteresis), the force
sensor's lag (its filter) and its noise. :func:`dry_run` runs the pass's law, built exactly as the
worker builds it (:func:`~grindforce.control.simulate.build`), against that plant tick by tick,
and reports

* the predicted force, error (y - r) and correction traces over the profile;
* the predicted RMS and peak error, from the one metric definition
  (:func:`~grindforce.control.simulate.tracking_metrics`);
* any predicted trip: the caller passes the worker's own safety supervisor
  (:class:`grindforce.loop.safety.SafetySupervisor`, duck-typed here: ``check_sample`` after each
  reading, ``check_command`` before each send, in the worker's order), so the force cap, the step
  limit and the correction window are judged by the same code; the prediction ends at the trip, as
  the pass would;
* contact loss: ticks after the first contact where the disk leaves the work (the true force is 0);
* with a contact plan (``contact_uncertainty > 0``): the contact search and soft landing before force
  control, by the worker's own sequence (:func:`~grindforce.control.contact.contact_sequence`): the
  approach ending the stand-off short of the nominal surface, the search at the set speed, the step
  back, the settle and the ramp to the first value, then force control with the surface offset the
  landing estimated added to the law's corrections; the time to contact, the peak force at contact and
  the approach's traces, or the search's failure (no contact within its range) as the predicted trip;
* the law's position on the stability map (:mod:`grindforce.control.robustness`): the identified
  stiffness over the model's at the profile's mean force (the map's ``ab_ratio`` axis), the
  identified loop delay minus the law's n (``delay_mismatch``), the law's parameter, and the loop's
  linearised spectral radius there.

Pure numpy/scipy: the shells (the REST route, the CLI) read the identified model from the store or
identify it, and pass the safety supervisor in.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from . import units
from .compliance import ExponentialCompliance
from .contact import ContactPlan, contact_sequence, plan_for_pass
from .plant import Filter, Plant, PlantConfig
from .profiles import Step
from .robustness import linearised_spectral_radius
from .samples import ForceSample
from .simulate import build, tracking_metrics
from .spec import RunSpec

DEFAULT_NOISE = 0.2
"""N: the sensor noise assumed when nothing identified it (the thesis' 2 dN)."""
RESPONSE_TAPS = 64
"""FIR taps of the identified robot response (2.3 s at 28 ms: the servo's creep towards a held command too)."""
CONTACT_FORCE = 1.0
"""N: the desired force from which the disk leaving the work is contact lost (the contact search's threshold)."""
DRY_RUN_SEED = 1
"""The noise seed of a dry run (another one than the simulated cell's own 0: a prediction, not a replay)."""


@dataclass(frozen=True)
class IdentifiedModel:
    """The cell as identified (product units).

    Attributes:
        a, b: Compliance of the latest compliance fit (1/mm, N/mm at zero force).
        robot_delay_s: The robot's delay from send to effect, s (used when there are no taps).
        response_taps: FIR taps on the command history (index 0 = the command sent last, unit sum): the
            identified robot response (fractional delay and roll-off), or None for the pure delay.
        sensor_filter: (b, a) of the force sensor's filter (its lag), or None.
        noise_std: Sensor noise, N (std).
        sensor_resolution: The sensor's output step, N (0: continuous).
        hysteresis: Relative force gap between loading and unloading (the compliance fit's beta).
        quantize_counts: Commands are whole counts (VAL-II's ALTER).
        source: Where each part came from (experiment ids, settings, or "nominal").
        period_s: The tick the taps, the sensor filter and ``loop_delay_ticks`` are at, s (the cell's period:
            a dry run simulates a pass at this period only).
    """

    a: float
    b: float
    robot_delay_s: float = 4 * units.SAMPLE_PERIOD
    response_taps: tuple[float, ...] | None = None
    sensor_filter: Filter | None = None
    noise_std: float = DEFAULT_NOISE
    sensor_resolution: float = 0.0
    hysteresis: float = 0.0
    quantize_counts: bool = False
    source: dict = field(default_factory=dict)
    period_s: float = units.SAMPLE_PERIOD

    def plant_config(self, seed: int | None = DRY_RUN_SEED) -> PlantConfig:
        """The identified cell as a simulated plant (at its ``period_s``)."""
        return PlantConfig(
            compliance=ExponentialCompliance(self.a, self.b), robot_delay=self.robot_delay_s / self.period_s,
            response_taps=None if self.response_taps is None else tuple(float(x) for x in self.response_taps),
            sensor_filter=self.sensor_filter, noise_std=self.noise_std, sensor_resolution=self.sensor_resolution,
            hysteresis=self.hysteresis, quantize_counts=self.quantize_counts, seed=seed, period=self.period_s)

    def loop_delay_ticks(self) -> float:
        """Ticks from a sample to the command computed from it taking (half) effect: the response's
        centre of mass plus the interface tick (the law's n should be about this)."""
        h = self.plant_config().kernel()
        return float(np.sum(np.arange(h.size) * h) / np.sum(h)) + 1.0

    @classmethod
    def from_dict(cls, data: dict) -> "IdentifiedModel":
        """The model from :meth:`to_dict`'s JSON (``loop_delay_ticks`` is derived and ignored).

        Raises:
            ValueError: a field is missing, unknown or not a finite number in its range.
        """
        if not isinstance(data, dict):
            raise ValueError("model: give a JSON object")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(data) - known - {"loop_delay_ticks"})
        if unknown:
            raise ValueError(f"model: unknown field(s) {', '.join(unknown)}")
        kw = {k: v for k, v in data.items() if k in known}
        for name in ("a", "b"):
            if name not in kw:
                raise ValueError(f"model.{name}: missing")
        for name in ("a", "b", "robot_delay_s", "noise_std", "sensor_resolution", "hysteresis", "period_s"):
            if name in kw:
                v = kw[name]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ValueError(f"model.{name}: must be a finite number >= 0, got {v!r}")
                kw[name] = float(v)
        if not (kw["a"] > 0 and kw["b"] > 0):
            raise ValueError("model.a, model.b: must be > 0")
        if "period_s" in kw and not units.MIN_PERIOD <= kw["period_s"] <= 1.0:
            raise ValueError(f"model.period_s: must be within {units.MIN_PERIOD} to 1 s, got {kw['period_s']!r}")
        if kw.get("hysteresis", 0.0) >= 1:
            raise ValueError("model.hysteresis: must be < 1")
        if kw.get("response_taps") is not None:
            kw["response_taps"] = tuple(float(x) for x in kw["response_taps"])
        if kw.get("sensor_filter") is not None:
            b, a = kw["sensor_filter"]
            kw["sensor_filter"] = (tuple(float(x) for x in b), tuple(float(x) for x in a))
        out = cls(**kw)
        out.plant_config()  # the plant's own checks (taps with unit sum, a stable sensor filter) name the field
        return out

    def to_dict(self) -> dict:
        d = asdict(self)
        d["response_taps"] = None if self.response_taps is None else [float(x) for x in self.response_taps]
        d["sensor_filter"] = None if self.sensor_filter is None else [list(map(float, x)) for x in self.sensor_filter]
        d["loop_delay_ticks"] = self.loop_delay_ticks()
        return d


class SafetyChecks(Protocol):
    """What the dry run needs of the worker's safety supervisor."""

    def check_sample(self, tick: int, sample: Any, lateness_ns: int) -> Any: ...

    def check_command(self, tick: int, u: float, u_prev: float) -> Any: ...


@dataclass
class DryRun:
    """A predicted pass (product units). Arrays have shape (N,) over the profile; after a trip, NaN.

    Attributes:
        t, r: Time (s) and the desired force (N).
        y: Predicted measured force, N (what the sensor reads).
        force: Predicted true contact force, N.
        error: y - r, N.
        u: Predicted correction, mm; du its change per tick.
        metrics: :func:`tracking_metrics` of the ticks run (rms_error, max_error, peak_force ...).
        trip: The predicted safety trip (the supervisor's Trip as a dict), or None.
        contact_loss: first tick and count of ticks after first contact with the disk off the work while
            the profile asks for at least ``contact_force``.
        stability: The law's position on the stability map.
        model: The identified model it ran on.
        elapsed_s: Wall time of the simulation (set by the caller, who keeps time).
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    force: np.ndarray
    error: np.ndarray
    u: np.ndarray
    du: np.ndarray
    metrics: dict
    trip: dict | None
    contact_loss: dict
    stability: dict
    model: dict
    ticks: int
    ticks_run: int
    law: str
    elapsed_s: float | None = None
    contact: dict | None = None
    """The contact search and landing (None: the thesis' direct start): plan, found, time_to_contact_s,
    search_ticks, settled_force, surface_offset (the landing's estimate), peak_force (N, the largest true
    force from the search to the end of force control, the bench's peak force at contact), landing_peak_force
    (before force control), lost_after_contact_ticks, and ``traces`` (k < 0, t, y, force, u of the approach)."""

    CHANNELS = ("t", "r", "y", "force", "error", "u", "du")

    @property
    def ok(self) -> bool:
        """No predicted trip and no contact lost."""
        return self.trip is None and not self.contact_loss.get("lost")

    def summary(self) -> str:
        m = self.metrics
        parts = []
        if m.get("rms_error") is not None:
            parts.append(f"predicted RMS error {m['rms_error']:.3g} N, peak {m['max_error']:.3g} N")
        if self.trip is not None:
            parts.append(f"predicted trip at tick {self.trip['tick']}: {self.trip['message']}")
        c = self.contact
        if c is not None and c.get("found"):
            parts.append(f"contact after {c['time_to_contact_s']:.2f} s of search, peak {c['peak_force']:.3g} N")
        if self.contact_loss.get("lost"):
            parts.append(f"contact lost on {self.contact_loss['ticks']} ticks from tick {self.contact_loss['first_tick']}")
        return "; ".join(parts) or "no prediction"

    def to_dict(self, *, traces: bool = True, digits: int = 5) -> dict:
        """JSON-ready (NaN as None); traces rounded to ``digits`` decimals."""

        def clean(a):
            a = np.round(np.asarray(a, dtype=float), digits)
            return [None if not math.isfinite(v) else float(v) for v in a.tolist()]

        out = finite_tree({"ok": self.ok, "summary": self.summary(), "law": self.law, "ticks": self.ticks,
                           "ticks_run": self.ticks_run, "metrics": self.metrics, "trip": self.trip,
                           "contact_loss": self.contact_loss, "stability": self.stability, "model": self.model,
                           "elapsed_s": self.elapsed_s, "units": "product",
                           "contact": None if self.contact is None else
                           {k: v for k, v in self.contact.items() if k != "traces"}})
        if traces:
            out["traces"] = {c: clean(getattr(self, c)) for c in self.CHANNELS}
            if self.contact is not None:
                out["contact"]["traces"] = {c: clean(v) for c, v in self.contact["traces"].items()}
        return out


def finite_tree(x):
    """``x`` with every non-finite float (and numpy scalar) as None or a plain number: JSON any store accepts."""
    if isinstance(x, dict):
        return {k: finite_tree(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_tree(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def stability_position(spec: RunSpec, model: IdentifiedModel, force: float) -> dict:
    """Where the law sits on the stability map against the identified cell, at operating force ``force`` (N).

    x = identified stiffness / the law's model stiffness at ``force`` (the map's ``ab_ratio`` axis
    is this with a and b scaled together), the delay mismatch in whole ticks, the law's parameter on
    the map's y axis, and the loop's linearised spectral radius there (None: no linearisation).
    """
    spec = spec.to_product()
    law_model = spec.model.resolve("product")
    plant = ExponentialCompliance(model.a, model.b)
    f0 = max(float(force), 0.0)
    s_p, s_m = float(plant.stiffness_at_force(f0)), float(law_model.stiffness_at_force(f0))
    mismatch = int(round(model.loop_delay_ticks() - spec.delay))
    mismatch = max(mismatch, 1 - spec.delay)
    radius = linearised_spectral_radius(spec.law.kind, spec.law.model_dump(), spec.delay, s_p, s_m, mismatch)
    parameter = "gain" if "gain" in type(spec.law).model_fields else None
    return {"force": f0, "stiffness_ratio": s_p / s_m, "x_axis": "ab_ratio", "delay_mismatch": mismatch,
            "delay": spec.delay, "parameter": parameter,
            "value": float(getattr(spec.law, parameter)) if parameter else None,
            "linearised_radius": radius, "stable": None if radius is None else bool(radius < 1.0),
            # the body of POST /api/stability/map that draws the map this point lies on
            "map_request": {"law": spec.law.model_dump(mode="json"), "model": spec.model.model_dump(mode="json"),
                            "delay": spec.delay, "axis": "ab_ratio", "parameter": parameter,
                            "force": min(max(f0, 1.0), 1000.0)} if parameter else None}


def dry_run(spec: RunSpec, model: IdentifiedModel, *, safety: SafetyChecks | None = None,
            force_cap: float | None = None, seed: int | None = DRY_RUN_SEED,
            contact_force: float = CONTACT_FORCE, contact: ContactPlan | None = None,
            surface_offset: float = 0.0) -> DryRun:
    """Simulate ``spec``'s pass on the identified cell ``model``, judged by ``safety``.

    Args:
        spec: The pass (any units; the prediction is in product units). Its law, model, delay,
            profile and disturbance are used; its plant is not (the identified model replaces it).
        model: The identified cell.
        safety: The worker's safety supervisor for this pass (a fresh one: it keeps counters), or None
            for no trips.
        force_cap: N, for the metrics' ``peak_force`` and ``ticks_above_force_cap`` (default the spec's).
        seed: The noise seed.
        contact_force: N: a tick where the profile asks at least this much and the disk is off the work
            counts as contact lost (below it, a profile touching zero lifts off by design).
        contact: The pass's contact plan (:func:`~grindforce.control.contact.plan_for_pass`), or None for
            the thesis' direct start from the nominal surface.
        surface_offset: mm, where the surface is assumed to be from the nominal one (+ = farther away), as
            the simulated cell's ``surface_offset``: 0 predicts the pass on the planned surface.
    """
    p = spec.to_product()
    if not math.isclose(p.period, model.period_s, rel_tol=1e-9):
        raise ValueError(f"period_s: the identified model is at {model.period_s * 1e3:g} ms, the pass at "
                         f"{p.period * 1e3:g} ms (build the model at the cell's period)")
    _, controller, r, d = build(p)
    cfg = model.plant_config(seed)
    plant = Plant(cfg)
    ticks = int(r.size)
    nan = math.nan
    y = np.full(ticks, nan)
    u = np.full(ticks, nan)
    force = np.full(ticks, nan)
    deflection = np.full(ticks, nan)
    off = float(surface_offset)
    dl = (d + off).tolist() if off else d.tolist()
    sample, send, step = plant.sample, plant.send, controller.step
    check_sample = safety.check_sample if safety is not None else None
    check_command = safety.check_command if safety is not None else None
    trip = None
    u_prev = 0.0
    run = ticks
    sigma = 0.0
    contact_out = None
    seqno = 0
    u_last = 0.0
    if contact is not None:
        trip, sigma, u_last, contact_out, seqno = _search_and_land(
            contact, p, float(np.asarray(getattr(controller, "commanded_reference", r), dtype=float)[0]), plant,
            dl[0], check_sample, check_command)
        if trip is not None:
            run = 0
        elif sigma:
            u_prev = u_last  # the worker's force control starts from the landing's last command
    for k in range(ticks if run else 0):
        yk = sample(dl[k])
        y[k], force[k], deflection[k] = yk, plant.force, plant.deflection
        seqno += 1
        if check_sample is not None:
            trip = check_sample(k, ForceSample(float(yk), seqno, seqno), 0)
            if trip is not None:
                run = k + 1
                break
        uk = step(k, yk)
        if sigma:
            uk += sigma
        if check_command is not None:
            trip = check_command(k, uk, u_prev)
            if trip is not None:
                run = k + 1
                break
        send(uk)
        u[k] = uk
        u_prev = uk
    du = np.diff(u, prepend=u_last if contact_out is not None and sigma else 0.0)
    t = np.arange(ticks) * p.period
    cap = p.force_cap if force_cap is None else float(force_cap)
    stepp = p.profile if isinstance(p.profile, Step) and p.profile.step_tick(p.period) < run else None
    metrics: dict = {}
    if run > p.delay:
        metrics = tracking_metrics(t[:run], r[:run], y[:run], p.delay, stepp, force_cap=cap,
                                   true_force=force[:run], period=p.period)
    touched = np.flatnonzero(force[:run] > 0.0)
    lost = np.zeros(0, dtype=int)
    if touched.size:
        after = np.arange(touched[0], run)
        lost = after[(deflection[after] <= 0.0) & (r[after] >= contact_force)]
    contact_loss = {"lost": bool(lost.size), "ticks": int(lost.size),
                    "first_tick": int(lost[0]) if lost.size else None,
                    "first_contact_tick": int(touched[0]) if touched.size else None}
    if contact_out is not None:
        fc = force[:run]
        landing = contact_out.pop("landing_peak_force")
        peaks = [v for v in (landing, float(np.max(fc)) if run else None) if v is not None]
        contact_out["landing_peak_force"] = landing
        contact_out["peak_force"] = max(peaks) if peaks else None
        if contact_out["lost_after_contact_ticks"]:
            contact_loss["lost"] = True
    trip_d = None
    if trip is not None:
        trip_d = trip.to_dict() if hasattr(trip, "to_dict") else dict(trip)
    return DryRun(t=t, r=r, y=y, force=force, error=y - r, u=u, du=du, metrics=metrics, trip=trip_d,
                  contact_loss=contact_loss, stability=stability_position(p, model, float(np.mean(r))),
                  model=model.to_dict(), ticks=ticks, ticks_run=run, law=p.law.kind, contact=contact_out)


@dataclass
class _Trip:
    """A trip of the contact sequence itself (no contact, the force's sign, the push test), as the worker's."""

    tick: int
    cause: str
    message: str
    values: dict
    state: str = "APPROACH"

    def to_dict(self) -> dict:
        return asdict(self)


def _search_and_land(plan: ContactPlan, p: RunSpec, r0: float, plant: Plant, d0: float, check_sample,
                     check_command):
    """The worker's contact search and landing on the identified plant (the path held at its first point, d0).

    Returns (trip or None, sigma, the last command, the contact dict, the last sensor sequence number).
    """
    law_model = p.model.resolve("product")
    plant.reset(-plan.standoff)  # the approach ends the stand-off short of PSTART, at rest
    k0 = -plan.max_ticks
    info: dict = {"plan": plan.to_dict(), "found": False}
    seq = contact_sequence(plan, law_model, r0, info, first_tick=k0)
    ks, ys, fs, us, ds = [], [], [], [], []
    trip = None
    outcome = None
    u_prev = -plan.standoff
    uj = next(seq)
    j = 0
    while True:
        k = k0 + j
        j += 1
        yj = plant.sample(d0)
        ks.append(k)
        ys.append(float(yj))
        fs.append(float(plant.force))
        ds.append(float(plant.deflection))
        if check_sample is not None:
            trip = check_sample(k, ForceSample(float(yj), j, j), 0)
        if trip is None and check_command is not None:
            trip = check_command(k, uj, u_prev)
        if trip is not None:
            trip.state = "APPROACH"
            us.append(math.nan)
            break
        plant.send(uj)
        us.append(uj)
        u_prev = uj
        try:
            uj = seq.send(float(yj))
        except StopIteration as end:
            outcome = end.value
            break
    if outcome is not None and outcome.status != "landed":
        cause = "no_contact" if outcome.status == "no_contact" else "sensor_check"
        message = outcome.reason if cause == "no_contact" else f"sensor check: {outcome.reason}"
        trip = _Trip(k0 + j - 1, cause, message, outcome.values)
    f = np.asarray(fs)
    dfl = np.asarray(ds)
    lost = 0
    if info.get("found"):
        after = np.asarray(ks) > info["contact_tick"]
        lost = int(np.count_nonzero(after & (dfl <= 0.0)))
    info.update(outcome=None if outcome is None else outcome.status, approach_ticks=j,
                landing_peak_force=float(f.max()) if f.size else None, lost_after_contact_ticks=lost,
                traces={"k": ks, "t": [k * p.period for k in ks], "y": ys, "force": fs, "u": us})
    sigma = outcome.sigma if outcome is not None and outcome.status == "landed" else 0.0
    return trip, sigma, u_prev, info, j


def nominal_response_taps(plant: PlantConfig, n_taps: int = RESPONSE_TAPS) -> tuple[float, ...]:
    """The impulse response of a plant's robot (its delay kernel, then its servo filter) as FIR taps, unit sum,
    trailing taps below 1e-6 trimmed: the nominal plant as the dry run's response where nothing was identified."""
    from scipy import signal

    h = np.zeros(max(n_taps, plant.kernel().size))
    h[:plant.kernel().size] = plant.kernel()
    if plant.servo is not None:
        h = signal.lfilter(plant.servo[0], plant.servo[1], h)
    keep = np.flatnonzero(np.abs(h) > 1e-6)
    h = h[:keep[-1] + 1] if keep.size else h[:1]
    return tuple(float(x) for x in h / h.sum())


def identified_model(*, frf: dict | None, compliance: dict | None, nominal: PlantConfig | None,
                     sensor_filter: Filter | None = None, noise_std: float | None = None,
                     sensor_resolution: float = 0.0, quantize_counts: bool = False,
                     source: dict | None = None, period: float = units.SAMPLE_PERIOD) -> IdentifiedModel:
    """An :class:`IdentifiedModel` from stored sysid results, the cell's nominal plant filling the gaps.

    Args:
        frf: A frequency-response experiment's stored result (``{"analysis": ...}``), or None.
        compliance: ``{"a", "b"}`` (product) of a compliance fit, with an optional ``hysteresis``
            (relative), or None.
        nominal: The cell's nominal plant (its delay and compliance where nothing was identified), built at
            ``period``; None: the thesis' 4-tick robot and default model.
        sensor_filter, noise_std, sensor_resolution, quantize_counts: The sensor and command path (the
            filter at ``period``).
        source: Where frf and compliance came from (labels merged into the model's ``source``).
        period: The cell's tick, s: the response's taps are fitted to the measured frequency response (in Hz,
            whatever period it was measured at) at this tick, as many as cover RESPONSE_TAPS ticks of 28 ms
            (at most 256).
    """
    from .laws.extended import response_from_sysid

    src = dict(source or {})
    taps = None
    period = float(period)
    # the same span in seconds at a shorter tick, within the plant's 256 taps (1.02 s at 4 ms)
    n_taps = min(256, max(RESPONSE_TAPS, round(RESPONSE_TAPS * units.SAMPLE_PERIOD / period)))
    delay_s = nominal.robot_delay * period if nominal is not None else 4.0 * units.SAMPLE_PERIOD
    if frf is not None:
        resp = response_from_sysid(frf, period=period, n_taps=n_taps)
        if resp["response_taps"] is not None:
            taps = tuple(resp["response_taps"])
        delay_s = float(resp["response_delay_s"] or 0.0)
    elif nominal is not None:
        taps = nominal_response_taps(nominal, n_taps)
        src.setdefault("response", "the cell's nominal response")
    else:
        src.setdefault("response", "the thesis' 4-tick robot")
    if compliance is not None:
        a, b = float(compliance["a"]), float(compliance["b"])
        hyst = compliance.get("hysteresis")
        hyst = float(hyst) if isinstance(hyst, (int, float)) and math.isfinite(hyst) and 0 <= hyst < 1 else 0.0
    else:
        comp = nominal.compliance if nominal is not None else ExponentialCompliance.from_thesis(0.011, 0.17)
        a, b = float(comp.a), float(comp.b)
        hyst = float(nominal.hysteresis) if nominal is not None else 0.0
        src.setdefault("compliance", "the cell's nominal compliance")
    noise = DEFAULT_NOISE if noise_std is None else float(noise_std)
    return IdentifiedModel(a=a, b=b, robot_delay_s=delay_s, response_taps=taps, sensor_filter=sensor_filter,
                           noise_std=noise, sensor_resolution=float(sensor_resolution), hysteresis=hyst,
                           quantize_counts=bool(quantize_counts), source=src, period_s=period)


__all__ = ["IdentifiedModel", "DryRun", "dry_run", "identified_model", "stability_position",
           "nominal_response_taps", "plan_for_pass", "DEFAULT_NOISE", "DRY_RUN_SEED", "CONTACT_FORCE", "RESPONSE_TAPS"]
