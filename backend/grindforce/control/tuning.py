"""Tune a law for an identified cell: choose its parameters by batch simulation over a standard scenario set.

The cell is what system identification found (section 3's delay fit and section 5's
compliance fit): a plant with that delay and compliance, and the law's model set to the
same compliance and its delay n to the loop's (robot delay + the interface tick). The
**standard scenario set** (:func:`standard_scenarios`) follows DESIGN's rule that a law
is as good as its worst plausible cell: tracking a sinusoid about the operating force
against ramps of -5, 0 and +5 %, a step, and the -5 % ramp again on the cell with its
delay a tick longer and a tick shorter and its compliance 30 % stiffer and softer.

The candidates (:func:`candidate_grid`) span every numeric parameter of the law's kind
within its own bounds (log-spaced about the default, the default itself included), so
the tuner works for any law kind, including ones added later. The score is the mean RMS
error (y - r) over the scenarios; a candidate that diverges in any scenario scores
infinity. Pure numpy/pydantic.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import units
from .jsonable import jsonable
from .spec import RunSpec

MAX_CANDIDATES = 400
MAX_PER_PARAMETER = 21
SCENARIO_TICKS = 512


@dataclass(frozen=True)
class IdentifiedCell:
    """What identification found, product units.

    Attributes:
        robot_delay_s: Open-loop delay from command to position (the frequency-response fit), s.
        a, b: Compliance (1/mm, N/mm at zero force).
        source: Where each came from (experiment ids, or "nominal").
    """

    robot_delay_s: float
    a: float
    b: float
    source: dict = field(default_factory=dict)
    noise_std: float = 0.2
    """N: sensor noise of the scenarios (the thesis' 2 dN): a law tuned without it would be tuned for a cell that is not there."""
    period_s: float = units.SAMPLE_PERIOD
    """The cell's tick, s: the scenarios run at it and n counts its ticks (a law is tuned for the rate it runs at)."""

    @property
    def loop_delay(self) -> int:
        """n, ticks of the cell: the robot's delay in whole ticks plus the interface tick (section 6.2)."""
        return max(1, int(round(self.robot_delay_s / self.period_s)) + 1)

    def plant(self, **changes) -> dict:
        return {"compliance": {"a": self.a, "b": self.b}, "robot_delay_s": self.robot_delay_s,
                "noise_std": self.noise_std, "seed": 1, **changes}


def standard_scenarios(cell: IdentifiedCell, force: float = 20.0, ticks: int = SCENARIO_TICKS) -> list[dict]:
    """The scenario set: (name, plant dict, profile, disturbance), product units."""
    sine = {"kind": "sinusoid", "amplitude": force / 2, "offset": force / 2, "frequency": 0.13951, "ticks": ticks}
    step = {"kind": "step", "initial": force / 2, "final": force, "step_time": ticks * units.SAMPLE_PERIOD / 3,
            "ticks": ticks}
    ramp = {"kind": "ramp", "grade": -5.0}
    d_s = cell.period_s  # a tick of the cell
    out = [
        {"name": "sine, ramp -5 %", "plant": cell.plant(), "profile": sine, "disturbance": ramp},
        {"name": "sine, flat", "plant": cell.plant(), "profile": sine, "disturbance": {"kind": "none"}},
        {"name": "sine, ramp +5 %", "plant": cell.plant(), "profile": sine, "disturbance": {"kind": "ramp", "grade": 5.0}},
        {"name": "step, ramp -5 %", "plant": cell.plant(), "profile": step, "disturbance": ramp},
        {"name": "delay +1 tick", "plant": cell.plant(robot_delay_s=cell.robot_delay_s + d_s), "profile": sine,
         "disturbance": ramp},
        {"name": "compliance x 1.3", "plant": {**cell.plant(), "compliance": {"a": cell.a * 1.3, "b": cell.b * 1.3}},
         "profile": sine, "disturbance": ramp},
        {"name": "compliance x 0.7", "plant": {**cell.plant(), "compliance": {"a": cell.a * 0.7, "b": cell.b * 0.7}},
         "profile": sine, "disturbance": ramp},
    ]
    if cell.robot_delay_s - d_s >= 0:
        out.insert(5, {"name": "delay -1 tick", "plant": cell.plant(robot_delay_s=cell.robot_delay_s - d_s),
                       "profile": sine, "disturbance": ramp})
    return out


def _bounds(info) -> tuple[float | None, float | None, bool, bool]:
    lo = hi = None
    lo_open = hi_open = False
    for m in info.metadata:
        if getattr(m, "gt", None) is not None:
            lo, lo_open = float(m.gt), True
        if getattr(m, "ge", None) is not None:
            lo, lo_open = float(m.ge), False
        if getattr(m, "lt", None) is not None:
            hi, hi_open = float(m.lt), True
        if getattr(m, "le", None) is not None:
            hi, hi_open = float(m.le), False
    return lo, hi, lo_open, hi_open


def parameter_values(law, name: str, count: int) -> list[float]:
    """``count`` values of one numeric parameter: the default times 1/4 .. 4 (log), clipped to its bounds, default included."""
    info = type(law).model_fields[name]
    value = float(getattr(law, name))
    lo, hi, lo_open, hi_open = _bounds(info)
    if hi is not None and (value <= 0 or hi <= 10.0 * value):
        # a narrow bounded range (K of the nonlinear law, 0..1): evenly over all of it
        vals = np.linspace(0.0 if lo is None else lo, hi, count)
    else:
        vals = value * np.geomspace(0.25, 4.0, count)
    if lo is not None:
        vals = vals[vals > lo] if lo_open else vals[vals >= lo]
    if hi is not None:
        vals = vals[vals < hi] if hi_open else vals[vals <= hi]
    return sorted({round(float(v), 12) for v in vals if not math.isclose(v, value, rel_tol=1e-9)} | {value})


def numeric_parameters(law) -> list[str]:
    """The law's float parameters (what the tuner varies; flags and ints stay as given), without those of a
    part the configuration switches off (:meth:`inactive_parameters`: varying them would change nothing)."""
    inactive = law.inactive_parameters() if hasattr(law, "inactive_parameters") else set()
    return [n for n, f in type(law).model_fields.items() if n != "kind" and f.annotation is float and n not in inactive]


def candidate_grid(law, max_candidates: int = MAX_CANDIDATES) -> list:
    """Parameter sets of the law's kind over all its numeric parameters (the law itself among them)."""
    names = numeric_parameters(law)
    if not names:
        return [law]
    if 2 ** len(names) > max_candidates:
        return _star(law, names, max_candidates)
    per = max(2, min(MAX_PER_PARAMETER, int(max_candidates ** (1.0 / len(names)))))
    return _grid(law, names, per, max_candidates)


def _star(law, names, max_candidates):
    """Too many parameters for even a two-value grid: the law itself and each parameter varied alone."""
    per = max(2, min(MAX_PER_PARAMETER, (max_candidates - 1) // len(names)))
    cls, base = type(law), law.model_dump()
    cands = [law]
    for name in names:
        for value in parameter_values(law, name, per):
            try:
                cand = cls.model_validate({**base, name: value})
            except ValueError:  # a combination the law's own checks refuse
                continue
            if cand != law:
                cands.append(cand)
    return cands[:max_candidates]


@dataclass
class TuningResult:
    """The chosen parameters and how every candidate did.

    Attributes:
        law: The best candidate (a law parameter model).
        default: The law as given (the baseline).
        score, default_score: Mean RMS error over the scenarios, N.
        scenarios: Names; per_scenario: the best's and the default's RMS in each.
        candidates: How many were simulated.
        delay: n, ticks; cell: the identified cell.
    """

    law: Any
    default: Any
    score: float
    default_score: float
    scenarios: list[str]
    per_scenario: dict
    candidates: int
    delay: int
    cell: IdentifiedCell

    @property
    def ratio(self) -> float:
        """Tuned over default mean RMS (<= 1: no worse)."""
        return self.score / self.default_score if self.default_score > 0 else 1.0

    def to_dict(self) -> dict:
        f = jsonable

        return {"law": self.law.model_dump(), "default": self.default.model_dump(), "score": f(self.score),
                "default_score": f(self.default_score), "ratio": f(self.ratio), "scenarios": self.scenarios,
                "per_scenario": {k: [f(v) for v in vs] for k, vs in self.per_scenario.items()},
                "candidates": self.candidates, "delay": self.delay,
                "cell": {"robot_delay_s": self.cell.robot_delay_s, "a": self.cell.a, "b": self.cell.b,
                         "source": self.cell.source, "period_s": self.cell.period_s}, "units": "product"}


def scenario_scores(laws, cell: IdentifiedCell, *, force: float = 20.0, ticks: int = SCENARIO_TICKS,
                    delay: int | None = None) -> tuple[list[str], np.ndarray]:
    """RMS error (y - r, from tick n on) of each law in each standard scenario of ``cell``: (names, (S, L) array).

    The laws' model is the cell's compliance and their delay n the cell's loop delay (or ``delay``);
    a pass that diverges scores infinity.
    """
    from .simulate import simulate_batch

    n = cell.loop_delay if delay is None else int(delay)
    model = {"a": cell.a, "b": cell.b}
    scenarios = standard_scenarios(cell, force, ticks)
    scores = np.zeros((len(scenarios), len(laws)))
    for s, sc in enumerate(scenarios):
        specs = [RunSpec.model_validate({"units": "product", "period_s": cell.period_s, "delay": n,
                                         "force_cap": 1e4, "plant": sc["plant"],
                                         "model": model, "law": c.model_dump(), "profile": sc["profile"],
                                         "disturbance": sc["disturbance"]}) for c in laws]
        with np.errstate(over="ignore", invalid="ignore"):
            res = simulate_batch(specs)
            e = res.y - res.r
            rms = np.sqrt(np.mean(e[:, n:] ** 2, axis=1))
        scores[s] = np.where(np.isfinite(rms) & (rms < 1e6), rms, np.inf)
    return [s["name"] for s in scenarios], scores


COORDINATE_VALUES = 9
"""Values per parameter in each sweep of the coordinate search."""
COORDINATE_ROUNDS = 2


def tune(law, cell: IdentifiedCell, *, force: float = 20.0, ticks: int = SCENARIO_TICKS,
         max_candidates: int = MAX_CANDIDATES, parameters: list[str] | None = None) -> TuningResult:
    """Choose ``law``'s parameters for ``cell`` (see the module docstring).

    With few numeric parameters every combination on the grid is simulated (one batch per
    scenario). When the grid would exceed ``max_candidates`` (a law with many parameters) the
    search is coordinate-wise: each parameter in turn is swept over :data:`COORDINATE_VALUES`
    values with the others at their best so far, for :data:`COORDINATE_ROUNDS` rounds.

    Args:
        parameters: Only these numeric parameters are tuned (default all of them).
    """
    if not (force > 0 and math.isfinite(force)):
        raise ValueError(f"force must be > 0 N, got {force}")
    names_all = numeric_parameters(law)
    chosen = names_all if parameters is None else list(parameters)
    unknown = [p for p in chosen if p not in names_all]
    if unknown:
        raise ValueError(f"parameters: the {law.kind} law has no numeric parameter {', '.join(unknown)} "
                         f"(it has {', '.join(names_all) or 'none'})")
    per = max(3, min(MAX_PER_PARAMETER, int(max_candidates ** (1.0 / max(1, len(chosen))))))
    if math.prod(len(parameter_values(law, p, per)) for p in chosen) <= max_candidates and per >= 5:
        cands = _grid(law, chosen, per, max_candidates)
        names, scores = scenario_scores(cands, cell, force=force, ticks=ticks)
        evaluated = len(cands)
    else:
        cands, names, scores, evaluated = _coordinate_search(law, chosen, cell, force, ticks)
    default_index = next(i for i, c in enumerate(cands) if c == law)
    mean = scores.mean(axis=0)
    best = int(np.argmin(np.where(np.isfinite(mean), mean, np.inf)))
    return TuningResult(law=cands[best], default=law, score=float(mean[best]), default_score=float(mean[default_index]),
                        scenarios=names,
                        per_scenario={"tuned": scores[:, best].tolist(), "default": scores[:, default_index].tolist()},
                        candidates=evaluated, delay=cell.loop_delay, cell=cell)


def _grid(law, names, per, max_candidates):
    axes = [parameter_values(law, n, per) for n in names]
    while math.prod(len(a) for a in axes) > max_candidates and per > 2:
        per -= 1
        axes = [parameter_values(law, n, per) for n in names]
    cls, base = type(law), law.model_dump()
    return [cls.model_validate({**base, **dict(zip(names, combo, strict=True))}) for combo in itertools.product(*axes)] or [law]


def _coordinate_search(law, names, cell, force, ticks):
    cls = type(law)
    seen: dict = {}

    def score(cands):
        new = [c for c in cands if c.model_dump_json() not in seen]
        if new:
            scen, sc = scenario_scores(new, cell, force=force, ticks=ticks)
            for j, c in enumerate(new):
                seen[c.model_dump_json()] = (c, sc[:, j], scen)
        return [seen[c.model_dump_json()] for c in cands]

    best = law
    best_mean = float(np.mean(score([law])[0][1]))
    for _ in range(COORDINATE_ROUNDS):
        for name in names:
            values = parameter_values(best, name, COORDINATE_VALUES)
            cands = [cls.model_validate({**best.model_dump(), name: v}) for v in values]
            for c, sc, _scen in score(cands):
                m = float(np.mean(sc))
                if m < best_mean:
                    best, best_mean = c, m
    entries = list(seen.values())
    cands = [e[0] for e in entries]
    return cands, entries[0][2], np.stack([e[1] for e in entries], axis=1), len(cands)


def cell_from_analyses(frf: dict | None, compliance: dict | None, nominal: IdentifiedCell) -> IdentifiedCell:
    """The identified cell from the JSON of an frf analysis (its delay fit) and a compliance analysis (its model),
    as ``grindforce sysid frf|compliance`` print them; what is missing comes from ``nominal``."""
    source = dict(nominal.source)
    tau, a, b = nominal.robot_delay_s, nominal.a, nominal.b
    d = (frf or {}).get("delay") or (frf or {}).get("sine_delay")
    if d and d.get("tau") is not None:
        tau, source["delay"] = float(d["tau"]), "frequency response fit"
    m = ((compliance or {}).get("model") or {}).get("product")
    if m:
        a, b, source["compliance"] = float(m["a"]), float(m["b"]), "compliance fit"
    if not (tau >= 0 and a > 0 and b > 0 and all(map(math.isfinite, (tau, a, b)))):
        raise ValueError(f"the identified cell is not usable: delay {tau} s, a {a}, b {b}")
    return IdentifiedCell(robot_delay_s=tau, a=a, b=b, source=source, noise_std=nominal.noise_std,
                          period_s=nominal.period_s)


__all__ = ["IdentifiedCell", "standard_scenarios", "candidate_grid", "numeric_parameters", "parameter_values",
           "TuningResult", "tune", "scenario_scores", "cell_from_analyses", "MAX_CANDIDATES"]
