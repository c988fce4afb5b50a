"""A law's robustness map, and a law configuration tuned for an identified cell.

Both are batch simulations (:mod:`grindforce.control.robustness`, :mod:`grindforce.control.tuning`):
CPU work bounded by the request's validation (at most :data:`MAX_CELLS` map cells of at most
:data:`MAX_TICKS` ticks; the tuner's candidate grid is capped), run in a worker thread so the
event loop never waits on them, and one at a time per server (a second request meanwhile
gets 429), so no client can queue up work that would slow the others. The loop worker
runs in its own process and is never affected.
"""

from __future__ import annotations

import threading
from typing import Literal

from fastapi import APIRouter, HTTPException, status
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from starlette.concurrency import run_in_threadpool

from ...control.laws.params import LawParams, NonlinearParams
from ...control.robustness import AXIS_RANGES, default_grid, robustness_map
from ...control.spec import ComplianceSpec, PlantSpec, RunSpec
from ...control.tuning import IdentifiedCell, tune
from ...errors import FieldError
from ...store import crud
from ...store.models import RunStatus, SysidExperiment
from ..deps import EngineerDep, SessionDep, SettingsDep, ViewerDep, cell_plant
from ..schemas import Id
from ._common import AUTH, INVALID, NOT_FOUND

router = APIRouter(tags=["robustness"], responses=AUTH)

MAX_POINTS = 25
MAX_CELLS = 400
MAX_TICKS = 1024
BUSY = {429: {"description": "another map or tuning is being computed; try again in a moment"}}
_computing = threading.Semaphore(1)


class MapRequest(BaseModel):
    """A law on the cell's plant (or one given), swept against one kind of error of the cell."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [
        {"law": {"kind": "nonlinear", "gain": 0.14}, "axis": "ab_ratio"}]})
    law: LawParams = Field(default_factory=NonlinearParams, description="the law and its parameters (product units)")
    model: ComplianceSpec = Field(default_factory=lambda: ComplianceSpec(preset="thesis-a0.011-b0.17"),
                                  description="the compliance the law inverts")
    plant: PlantSpec | None = Field(None, description="the plant (default the cell's); ratios apply to the model")
    delay: int = Field(5, ge=1, le=50, description="n, ticks")
    axis: Literal["a_ratio", "b_ratio", "ab_ratio", "delay_mismatch", "ramp_grade"] = "ab_ratio"
    x: list[float] | None = Field(None, min_length=1, max_length=MAX_POINTS, description="default: the axis' range")
    parameter: str = Field("gain", min_length=1, max_length=40, description="the law parameter swept (y)")
    y: list[float] | None = Field(None, min_length=1, max_length=MAX_POINTS,
                                  description="default: 12 values from a quarter to four times the law's own (within its bounds)")
    force: float = Field(20.0, gt=0, le=1000, description="operating force F0, N")
    ticks: int = Field(600, ge=100, le=MAX_TICKS, description="ticks of each simulated pass")
    ramp_grade: float = Field(-5.0, ge=-15, le=15, description="%, the tracking scenario's ramp")

    @model_validator(mode="after")
    def _inside(self):
        lo, hi = AXIS_RANGES[self.axis]
        if self.x is not None and any(not lo <= v <= hi for v in self.x):
            raise ValueError(f"x: {self.axis} values must lie in [{lo:g}, {hi:g}]")
        nx = len(self.x) if self.x is not None else len(default_grid(self.axis, 11))
        ny = len(self.y) if self.y is not None else 12
        if nx * ny > MAX_CELLS:
            raise ValueError(f"at most {MAX_CELLS} cells (x values times y values), got {nx * ny}")
        return self


def _y_values(body: MapRequest) -> list[float]:
    if body.y is not None:
        return body.y
    from ...control.tuning import parameter_values

    if body.parameter not in type(body.law).model_fields or body.parameter == "kind":
        raise FieldError(("parameter",), f"the {body.law.kind} law has no parameter {body.parameter!r}")
    values = parameter_values(body.law, body.parameter, 12)
    if body.law.kind == "nonlinear" and body.parameter == "gain":
        values = [round(0.05 * i, 2) for i in range(1, 21)]  # K over its whole range, 0.05 .. 1
        values = sorted(set(values) | {float(body.law.gain)})[:MAX_CELLS // 11]
    return values


def _guarded(fn, *args, **kw):
    if not _computing.acquire(blocking=False):
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, "another map or tuning is being computed; try again")
    try:
        return fn(*args, **kw)
    finally:
        _computing.release()


@router.post("/api/stability/map", name="stability.map", responses={**INVALID, **BUSY})
async def stability_map(body: MapRequest, actor: ViewerDep, settings: SettingsDep):
    """The law's stable region, decay rate and RMS error over (cell error, parameter), with the linearised radius.

    About a second for the largest grid; ``base.value`` and ``nominal_x`` place the law's own configuration.
    """
    plant = body.plant or cell_plant(settings)
    try:
        spec = RunSpec.model_validate({"units": "product", "delay": body.delay, "plant": plant.model_dump(),
                                       "model": body.model.model_dump(), "law": body.law.model_dump()})
    except ValidationError as exc:
        err = exc.errors()[0]
        raise FieldError(tuple(map(str, err["loc"])) or ("plant",), err["msg"]) from None
    xs = body.x if body.x is not None else default_grid(body.axis, 11).tolist()
    ys = _y_values(body)
    try:
        rmap = await run_in_threadpool(_guarded, robustness_map, spec, body.axis, xs, ys, parameter=body.parameter,
                                       force=body.force, ticks=body.ticks, ramp_grade=body.ramp_grade)
    except ValueError as exc:
        raise FieldError(("y" if "=" in str(exc) else "parameter",), str(exc)) from None
    return rmap.to_dict()


# -- tuning from an identified cell ------------------------------------------------------------
class TuneRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    law: LawParams = Field(default_factory=NonlinearParams, description="the law kind, and the parameters to start from")
    name: str | None = Field(None, min_length=1, max_length=200, description="name of the stored configuration")
    force: float = Field(20.0, gt=0, le=1000, description="operating force of the scenarios, N")
    save: bool = Field(True, description="store the tuned law as a controller configuration")
    parameters: list[str] | None = Field(None, min_length=1, max_length=20,
                                         description="tune only these numeric parameters (default all)")


def _latest(session, kind: str, key: str):
    """The latest complete experiment of ``kind`` whose plot has ``key`` (a delay fit, a compliance fit)."""
    from sqlalchemy import select

    q = (select(SysidExperiment).where(SysidExperiment.kind == kind, SysidExperiment.status == RunStatus.complete)
         .order_by(SysidExperiment.created_at.desc(), SysidExperiment.id.desc()))
    for row in session.scalars(q.limit(50)):
        if ((row.result or {}).get("plot") or {}).get(key):
            return row
    return None


def identified_cell(session, experiment_id: int, settings) -> IdentifiedCell:
    """The delay of the frequency-response experiment and the compliance of the compliance one: the given
    experiment and the latest complete one of the other kind (the cell's nominal values where there is none)."""
    row = crud.get_experiment(session, experiment_id=experiment_id)
    if row.status != RunStatus.complete:
        raise FieldError(("experiment_id",), f"experiment {row.id} did not complete ({row.status.value})")
    plot = (row.result or {}).get("plot") or {}
    frf = row if row.kind == "frf" and plot.get("delay") else _latest(session, "frf", "delay")
    comp = row if row.kind == "compliance" else _latest(session, "compliance", "fit")
    nominal = cell_plant(settings).build("product", float(settings.cell.period_s))  # its delay in ticks of the cell
    source = {}
    delay = ((frf.result or {}).get("plot") or {}).get("delay") if frf is not None else None
    if delay and delay.get("tau_s") is not None:
        tau, source["delay"] = float(delay["tau_s"]), f"experiment {frf.id}"
    else:
        tau, source["delay"] = nominal.robot_delay * nominal.period, "the cell's nominal plant"
    fit = ((comp.result or {}).get("plot") or {}).get("fit") if comp is not None else None
    if fit and fit.get("product"):
        a, b = float(fit["product"]["a"]), float(fit["product"]["b"])
        source["compliance"] = f"experiment {comp.id}"
    else:
        a, b = nominal.compliance.a, nominal.compliance.b
        source["compliance"] = "the cell's nominal plant"
    return IdentifiedCell(robot_delay_s=tau, a=a, b=b, source=source, period_s=float(settings.cell.period_s))


@router.post("/api/sysid/experiments/{experiment_id}/tune", name="sysid.tune", tags=["system identification"],
             status_code=status.HTTP_201_CREATED, responses={**NOT_FOUND, **INVALID, **BUSY})
def tune_for_cell(experiment_id: Id, body: TuneRequest, actor: EngineerDep, session: SessionDep,
                  settings: SettingsDep):
    """Make a law configuration for the identified cell: choose the law's parameters by batch simulation over the
    standard scenario set (see :mod:`grindforce.control.tuning`); stored as a controller configuration."""
    cell = identified_cell(session, experiment_id, settings)
    try:
        # a plain route: the sweep and the database writes run on a worker thread, never the event loop
        result = _guarded(tune, body.law, cell, force=body.force, parameters=body.parameters)
    except ValueError as exc:
        raise FieldError(("parameters",) if str(exc).startswith("parameters") else ("law",), str(exc)) from None
    out = result.to_dict()
    out["config"] = None
    if body.save:
        name = body.name or f"{body.law.kind} tuned for {settings.cell.name} (sysid {experiment_id})"
        n = 1
        while crud_name_taken(session, name):
            n += 1
            name = f"{body.name or body.law.kind + ' tuned for ' + settings.cell.name} (sysid {experiment_id}) #{n}"
        row = crud.create_controller_config(
            session, name=name, law=result.law,
            description=(f"tuned by batch simulation for delay {cell.robot_delay_s:.4f} s ({cell.source['delay']}), "
                         f"a {cell.a:.4g} 1/mm, b {cell.b:.4g} N/mm ({cell.source['compliance']}); mean RMS "
                         f"{result.score:.3g} N against {result.default_score:.3g} N for the starting parameters; "
                         f"use delay n = {result.delay}"))
        out["config"] = {"id": row.id, "name": row.name}
        actor.commit(target=f"controller_config:{row.id}", new={"tuned_from": experiment_id, **result.law.model_dump()})
    return out


def crud_name_taken(session, name: str) -> bool:
    from sqlalchemy import select

    from ...store.models import ControllerConfig

    return session.scalar(select(ControllerConfig.id).where(ControllerConfig.name == name)) is not None
