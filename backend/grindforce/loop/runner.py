"""One pass, tick by tick: the part of the worker that needs no process.

:class:`PassRunner` owns the state machine, the cell, the law and the safety
supervisor of one armed pass, and runs it::

    for k in range(N):                      # FORCE_CONTROL, eq. 69's k = 0..N-1
        late = clock.wait()                 # the cell's tick (28 ms on VAL-II)
        s = cell.read_force()               # y_k
        trip = safety.check_sample(...)     # force cap, NaN, stale, overruns
        u = controller.step(k, y_k)         # u_(k+n): the law (open loop for k < n, eq. 69)
        trip = safety.check_command(...)    # step limit, correction window, NaN
        cell.send(u)                        # or, after a trip or an abort, cell.depart()
        record(k, t, r, y, u, du, psi, d, force, position, state, lateness)
    DEPART: cell.depart(), then cell.retract_ticks more ticks (read and recorded)

It does no math of its own: the law comes from ``spec.law.build`` through
:func:`grindforce.control.simulate.build`, the plant lives in the cell. With the
free-running clock and the simulated cell a pass gives exactly the arrays of
:func:`grindforce.control.simulate.simulate` for the same RunSpec.

The worker process (:mod:`grindforce.loop.worker`) wraps a runner with its
threads; tests run a runner in-process with the free-running clock.
"""

from __future__ import annotations

import gc
import math
import threading
import time
import uuid
from datetime import datetime, timezone
from typing import Callable, Literal

import numpy as np
from pydantic import ValidationError

from ..cell.base import Cell, TickClock
from ..cell.factory import factory_period
from ..cell.simulated import SimulatedCell
from ..control import units
from ..control.jsonable import jsonable
from ..control.laws.base import Controller
from ..control.profiles import Step
from ..control.simulate import build, tracking_metrics
from ..control.spec import RunSpec
from ..errors import format_validation_error
from .contact import ContactOutcome, ContactPlan, contact_sequence, plan_for_pass, sensor_check
from .events import Event, RunRecord
from .clock import DeadlineClock, FreeRunningClock, LatenessHistogram, lateness_summary
from .passes import ACTIVE, CommandResult, PassMachine, PassState
from .safety import SafetyLimits, SafetySupervisor, Trip

S = PassState

COLUMNS = ("k", "t", "r", "y", "u", "du", "psi", "d", "force", "position", "state", "lateness_ms", "r_cmd")
"""One sample row. t = k T, s; r, y, force N; u, du, d, position mm; lateness ms.

r is the profile as planned, r_cmd the one the law tracks (the same unless the law prefilters
it, :class:`~grindforce.control.laws.extended.ExtendedNonlinear`).

r, u, du and psi are NaN where there is none (psi for laws without a prediction,
u and du at a tick whose send was replaced by the retract, all four during DEPART);
d, force and position are the simulated truth (NaN from hardware).
"""

STOP_REASONS = {
    "abort": ("abort", "aborted by the operator"),
    "shutdown": ("shutdown", "the worker is shutting down"),
    "parent_lost": ("parent_lost", "the process that started the worker went away"),
    "terminated": ("terminated", "the worker was sent SIGTERM"),
}
ABORT_CAUSES = ("abort", "shutdown")
"""Stops that end ABORTED; every other stop or trip ends FAULTED."""


def rows_to_arrays(rows, columns=COLUMNS) -> dict[str, np.ndarray]:
    """Sample rows -> one array per column (``state`` as strings, ``k`` as ints)."""
    out = {}
    cols = list(zip(*rows, strict=False)) if rows else [()] * len(columns)
    for name, col in zip(columns, cols, strict=False):
        if name == "state":
            out[name] = np.asarray(col, dtype=str)
        elif name == "k":
            out[name] = np.asarray(col, dtype=np.int64)
        else:
            out[name] = np.asarray(col, dtype=float)
    return out


MAX_CORRECTIONS = 200_000
"""Longest correction sequence a pass may send (the longest profile)."""


class CorrectionSequence:
    """Stands in for a law in a pass that sends a given sequence of corrections (open loop).

    ``step(k, y)`` returns the k-th correction whatever y is: the pass records y, and the
    safety supervisor checks each correction before it is sent, as it does a law's.
    """

    has_prediction = False
    kind = "corrections"

    def __init__(self, corrections, delay: int = 1):
        u = np.asarray(corrections, dtype=float)
        if u.ndim != 1 or not 1 <= u.size <= MAX_CORRECTIONS:
            raise ValueError(f"must be a sequence of 1 to {MAX_CORRECTIONS} numbers (mm), got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"correction {int(np.argmin(np.isfinite(u)))} is not finite")
        self._u = u.tolist()
        self.length = u.size
        self.delay = delay
        self.psi = math.nan
        self.u = 0.0

    def step(self, k: int, y) -> float:
        self.u = u = self._u[k]
        return u


class _ClockFailed(Exception):
    """Internal: this tick's clock raised, so there is no sample to read."""


class PassRunner:
    """The pass state machine driving a cell (see the module docstring).

    Args:
        clock: "realtime" (a :class:`~grindforce.loop.clock.DeadlineClock` on the cell's period)
            or "free" (ticks back to back). A cell whose :meth:`~grindforce.cell.base.Cell.clock`
            returns a clock (the robot paces the loop) overrides both.
        cell_factory: ``factory(spec) -> Cell``; default the simulated cell of the spec.
        emit: Called with every event dict (state, fault, result).
        on_sample: Called with every sample row (a tuple in :data:`COLUMNS` order).
    """

    def __init__(self, clock: str = "free", cell_factory: Callable[[RunSpec], Cell] | None = None,
                 emit: Callable[[Event], None] | None = None, on_sample: Callable[[tuple], None] | None = None):
        if clock not in ("realtime", "free"):
            raise ValueError(f"clock must be 'realtime' or 'free', got {clock!r}")
        self.mode = clock
        self.cell_factory = cell_factory or SimulatedCell.from_spec
        self._emit = emit or (lambda event: None)
        self._on_sample = on_sample
        self.stop = threading.Event()
        """Set to end the pass early (abort, shutdown, parent lost); interrupts the approach too."""
        self.stop_reason: str | None = None
        self.machine = PassMachine(on_change=self._state_changed)
        self.run_id: str | None = None
        self.spec: RunSpec | None = None
        """The spec as given (stored with the run)."""
        self.run_spec: RunSpec | None = None
        """The spec at the cell's period (:meth:`RunSpec.at_period`): what the pass runs."""
        self.period_s: float = units.SAMPLE_PERIOD
        """The armed cell's tick T, s (every row's t = k T; stored with the run)."""
        self.limits: SafetyLimits | None = None
        self.cell: Cell | None = None
        self.cell_name: str | None = None
        self.controller: Controller | CorrectionSequence | None = None
        self.safety: SafetySupervisor | None = None
        self.clock: TickClock | None = None
        self.clock_source = clock
        """"realtime", "free" or "cell" (the cell's own clock paced the last pass)."""
        self.rows: list[tuple] = []
        self.histogram = LatenessHistogram()
        self.record: RunRecord | None = None
        """The last finished pass's run record."""
        self.retracted = True
        """False from the start of an approach until a retract has cleared the tool."""
        self.in_contact: bool | None = False
        self.mode_of_pass = "law"
        """"law" (the spec's law) or "corrections" (a given sequence, open loop)."""
        self.plan: ContactPlan | None = None
        """The contact search and landing of the armed pass (None: the thesis' direct start)."""
        self.check: dict | None = None
        self.contact: dict | None = None

    # -- state --------------------------------------------------------------
    @property
    def state(self) -> str:
        return self.machine.state.value

    @property
    def legal_commands(self) -> list[str]:
        return self.machine.legal

    def announce(self) -> None:
        """Emit the current state (the worker's first event)."""
        self._state_changed(self.machine)

    def _state_changed(self, machine: PassMachine) -> None:
        self._emit({"type": "state", "state": machine.state.value, "legal": machine.legal,
                    "run_id": self.run_id, "fault": machine.fault})

    def _refused(self, command: str) -> CommandResult | None:
        reason = self.machine.refusal(command)
        return None if reason is None else self.machine.result(False, reason)

    # -- commands -----------------------------------------------------------
    def arm(self, spec, limits=None, run_id: str | None = None, corrections=None, probe: bool = False) -> CommandResult:
        """Validate the spec against the limits, build the law, connect and tare the cell: ARMED.

        Args:
            corrections: Instead of the spec's law, send this sequence of corrections (mm, one per
                tick of force control; an open-loop identification experiment). The spec then
                gives the cell only (its plant, on the simulated cell); every safety check, the
                retract on a trip and the DEPART at the end apply unchanged.
            probe: The guided push test alone (mode ``push_test``): the sensor check, the approach
                short of the work, the contact search and the push test (``limits.push_test`` and
                ``contact_uncertainty > 0``), then the retract; no landing and no force control.
                The spec gives the cell and the law's model (the expected stiffness).
        """
        if (refused := self._refused("arm")) is not None:
            return refused
        try:
            spec = spec if isinstance(spec, RunSpec) else RunSpec.model_validate(spec)
        except ValidationError as exc:
            return self.machine.result(False, f"spec: {format_validation_error(exc)}")
        try:
            limits = SafetyLimits() if limits is None else (
                limits if isinstance(limits, SafetyLimits) else SafetyLimits.model_validate(limits))
        except ValidationError as exc:
            return self.machine.result(False, f"limits: {format_validation_error(exc)}")
        # the pass runs at its cell's period: the profile, the disturbance and n from delay_s are sampled at it
        known = factory_period(self.cell_factory)
        period = known or units.SAMPLE_PERIOD
        prepared = self._prepare(spec, limits, corrections, period)
        if isinstance(prepared, CommandResult):
            return prepared
        run_spec, controller, r, r_cmd = prepared
        plan = None
        if probe and (corrections is not None or not limits.push_test):
            return self.machine.result(False, "limits.push_test: a push test runs with push_test set and no "
                                              "corrections")
        if limits.push_test and not (limits.contact_uncertainty > 0 and corrections is None):
            return self.machine.result(False, "limits.push_test: the push test runs at contact, during the contact "
                                              "search: set contact_uncertainty > 0 (a law's pass)")
        self._close_cell()
        try:
            cell = self.cell_factory(spec)
        except Exception as exc:  # a backend's failure is a refusal, never a crash of the worker
            return self.machine.result(False, f"cell: {exc}")
        cell_period = float(getattr(cell, "period_s", units.SAMPLE_PERIOD))
        if not math.isclose(cell_period, period, rel_tol=1e-9, abs_tol=1e-12):
            if known is not None:
                self._close_cell(cell)
                return self.machine.result(False, f"cell: it ticks every {cell_period * 1e3:g} ms, not the "
                                                  f"{period * 1e3:g} ms its settings name")
            prepared = self._prepare(spec, limits, corrections, cell_period)  # a factory that did not say its period
            if isinstance(prepared, CommandResult):
                self._close_cell(cell)
                return prepared
            run_spec, controller, r, r_cmd = prepared
            period = cell_period
        try:
            if self.mode == "realtime" or cell.clock() is not None:
                # The pass's full collection, before the cell's links start (the tick then runs with the collector
                # off, see run()): a collection of a large process holds the interpreter for as long as it takes
                # (1.5 s seen in a test process), and a hardware link's responder thread answering the robot every
                # cycle from connect() on would stall behind it, its socket filling with <Rob>s the robot no longer
                # waits for.
                gc.collect()
            cell.connect()
            cell.tare()
            if limits.contact_uncertainty > 0 and corrections is None:
                if not getattr(cell, "supports_contact_search", False):
                    raise ValueError(f"the {getattr(cell, 'name', 'cell')} cell cannot end its approach short of "
                                     f"PSTART: set limits.contact_uncertainty = 0")
                plan, _ = plan_for_pass(run_spec, limits, int(getattr(cell, "retract_ticks", 0) or 0), period=period)
                cell.set_standoff(plan.standoff)
        except Exception as exc:  # a backend's failure is a refusal, never a crash of the worker
            self._close_cell(locals().get("cell"))
            return self.machine.result(False, f"cell: {exc}")
        self.plan, self.check, self.contact = plan, None, None
        self._model = spec.to_product().model.resolve("product") if plan is not None else None
        self.spec, self.limits, self.cell, self.controller = spec, limits, cell, controller
        self.run_spec, self.period_s = run_spec, period
        self.mode_of_pass = "push_test" if probe else ("law" if corrections is None else "corrections")
        self.cell_name = getattr(cell, "name", type(cell).__name__)
        self._r = r.tolist()
        self._r_cmd = r_cmd.tolist()
        self.stop.clear()  # a stop meant for an earlier pass does not carry over
        self.stop_reason = None
        self.run_id = run_id or uuid.uuid4().hex
        self.rows = []
        self.record = None
        self.retracted, self.in_contact = True, cell.in_contact()
        self.machine.to(S.ARMED)
        return self.machine.result(True, f"armed: {run_spec.ticks} ticks of {period * 1e3:g} ms, sensor tared")

    def _prepare(self, spec: RunSpec, limits: SafetyLimits, corrections, period: float):
        """The spec at ``period``, its law (or the corrections) and its reference, checked against the limits:
        (run_spec, controller, r, r_cmd), or the refusal."""
        try:
            run_spec = spec.at_period(period)
        except ValidationError as exc:
            return self.machine.result(False, f"spec at the cell's period of {period * 1e3:g} ms: "
                                              f"{format_validation_error(exc)}")
        except ValueError as exc:
            return self.machine.result(False, f"spec: {exc}")
        if corrections is not None:
            try:
                controller = CorrectionSequence(corrections, run_spec.delay)
            except (ValueError, TypeError) as exc:
                return self.machine.result(False, f"corrections: {exc}")
            r = np.full(controller.length, math.nan)
        else:
            try:
                _, controller, r, _ = build(run_spec)
            except (ValueError, ArithmeticError) as exc:
                return self.machine.result(False, f"spec: {exc}")
        peak = int(np.argmax(r)) if corrections is None else 0
        if corrections is None and r[peak] > limits.force_cap:
            return self.machine.result(
                False, f"profile: force {r[peak]:.4g} N at tick {peak} is above the safety cap "
                       f"limits.force_cap = {limits.force_cap:g} N")
        r_cmd = np.asarray(getattr(controller, "commanded_reference", r), dtype=float)
        peak = int(np.argmax(r_cmd))
        if r_cmd[peak] > limits.force_cap:
            return self.machine.result(
                False, f"law.prefilter: the prefiltered profile reaches {r_cmd[peak]:.4g} N at tick {peak}, above the "
                       f"safety cap limits.force_cap = {limits.force_cap:g} N (lower prefilter_max_gain or the profile)")
        return run_spec, controller, r, r_cmd

    def tare(self) -> CommandResult:
        if (refused := self._refused("tare")) is not None:
            return refused
        try:
            assert self.cell is not None  # ARMED holds the cell arm() connected
            self.cell.tare()
        except Exception as exc:
            return self.machine.result(False, f"cell: {exc}")
        return self.machine.result(True, "sensor tared")

    def reset(self) -> CommandResult:
        if (refused := self._refused("reset")) is not None:
            return refused
        self._close_cell()
        self.spec = self.limits = self.controller = None
        self.machine.to(S.IDLE)
        return self.machine.result(True, "reset")

    def abort(self, reason: str = "abort") -> CommandResult:
        """Abort: in ARMED at once (the tool has not moved), during a pass by stopping it."""
        if (refused := self._refused("abort")) is not None:
            return refused
        if self.machine.state in ACTIVE:
            self.request_stop(reason)
            return self.machine.result(True, "abort requested: retracting")
        self._end_armed(reason)
        return self.machine.result(True, "aborted before the approach")

    def request_stop(self, reason: str) -> None:
        """End the running pass early (thread-safe; the first reason wins)."""
        if not self.stop.is_set():
            self.stop_reason = reason
            self.stop.set()

    def begin(self) -> CommandResult:
        """Accept ``start``: the state becomes APPROACH; :meth:`run` then runs the pass."""
        if (refused := self._refused("start")) is not None:
            return refused
        # The stop event is not cleared here: an abort that came while the start was
        # queued stops the approach at once. arm() clears it.
        self.machine.to(S.APPROACH)
        return self.machine.result(True, "started")

    def start_pass(self, poll: Callable[[], None] | None = None) -> CommandResult:
        """``begin`` then ``run`` (in-process use): returns once the pass has ended."""
        result = self.begin()
        if result.ok:
            self.run(poll)
        return result

    def shutdown(self, reason: str = "shutdown") -> None:
        """Retract whatever is armed or running and close the cell (call from the tick thread)."""
        if self.machine.state == S.ARMED:
            self._end_armed(reason)
        self._close_cell()

    # -- the pass -----------------------------------------------------------
    def run(self, poll: Callable[[], None] | None = None) -> RunRecord:
        """Run the started pass to COMPLETE, ABORTED or FAULTED; returns the run record.

        Args:
            poll: Called once per tick (the worker handles commands there).
        """
        if self.machine.state != S.APPROACH:
            raise RuntimeError(f"run() needs a started pass (APPROACH), the state is {self.state}")
        cell, ctl, limits = self.cell, self.controller, self.limits
        assert cell is not None and ctl is not None and limits is not None  # arm() set them; APPROACH follows ARMED
        period = self.period_s
        self.safety = SafetySupervisor(limits, period)
        own = cell.clock()
        if own is not None:
            self.clock = own
        else:
            self.clock = DeadlineClock(int(round(period * 1e9))) if self.mode == "realtime" else FreeRunningClock()
        self.clock_source = "cell" if own is not None else self.mode
        self.histogram = LatenessHistogram()
        self.rows = []
        # a row's t counts the ticks of whoever keeps time: the robot's clock (its cycle) or the worker's (the cell's)
        self._period_s = own.period_ns * 1e-9 if own is not None else period
        started_wall, started = time.time(), time.perf_counter()
        realtime = self.mode == "realtime" or own is not None
        if realtime:  # no collector pauses in the tick; objects from arming are left alone
            gc.collect(1)  # the young ones only: arm() collected the rest before the cell's links started
            gc.freeze()
            gc.disable()
        self.retracted = False
        ending: Trip | None = None
        fc_ticks = 0
        self.check, self.contact, self._touched, self._clock_started = None, None, False, False
        offset = 0.0
        try:
            self._emit_check("running")
            try:
                self.check = sensor_check(cell, limits)
            except Exception as exc:
                self.check = {"ok": False, "reason": f"the sensor check could not read the sensor: {exc}",
                              "check": "read"}
            self._emit_check("push_test" if self.check["ok"] is not False and limits.push_test else "done")
            if self.check["ok"] is False:
                ending = Trip(-1, "sensor_check", f"sensor check: {self.check['reason']}",
                              {k: v for k, v in self.check.items() if k not in ("ok", "reason")},
                              state=S.APPROACH.value)
            if ending is None:
                try:
                    cell.approach(self.stop)
                except Exception as exc:
                    ending = Trip(-1, "cell_error", f"approach failed: {exc}", {"error": type(exc).__name__},
                                  state=S.APPROACH.value)
            if ending is None and self.stop.is_set():
                ending = self._stop_trip(-1, S.APPROACH)
            if ending is None and self.plan is not None:
                self._touched = True
                ending, offset = self._search_and_land(cell, poll)
                if limits.push_test:
                    self._emit_check("done")
            if ending is None and self.mode_of_pass != "push_test":
                if self.plan is not None:
                    cell.begin_path()
                self.machine.to(S.FORCE_CONTROL)
                ending, fc_ticks = self._force_control(cell, ctl, poll, offset)
            retract = self._depart(cell, fc_ticks, ending, poll)
        finally:
            if realtime:
                gc.enable()
                gc.unfreeze()
        if ending is None and retract["in_contact"] is True:
            ending = Trip(fc_ticks, "retract_failed",
                          f"still in contact {retract['bound_ticks']} ticks after the retract",
                          {"bound_ticks": retract["bound_ticks"]}, state=S.DEPART.value)
        if ending is None and self.stop.is_set():
            ending = self._stop_trip(fc_ticks, S.DEPART)  # aborted while departing
        final = S.COMPLETE if ending is None else (S.ABORTED if ending.cause in ABORT_CAUSES else S.FAULTED)
        fault = ending.to_dict() if ending is not None and final == S.FAULTED else None
        if fault is not None:
            self._emit({"type": "fault", "run_id": self.run_id, **fault})
        self._close_cell()
        self.record = self._make_record(final, fault, ending, fc_ticks, retract, started_wall,
                                        time.perf_counter() - started)
        self.machine.to(final, fault)
        self._emit({"type": "result", "run_id": self.run_id, "record": self.record})
        self.stop.clear()
        return self.record

    def _emit_check(self, phase: Literal["running", "push_test", "done"]) -> None:
        """The sensor check as the console shows it: ``running`` (the limits it applies), ``push_test`` (the
        check at rest passed, the push test follows at contact) or ``done`` (its figures and verdict)."""
        lim = self.limits
        assert lim is not None  # a pass is armed
        self._emit({"type": "sensor_check", "run_id": self.run_id, "phase": phase, "mode": self.mode_of_pass,
                    "check": self.check,
                    "limits": {"check_samples": lim.check_samples, "check_max_tare_residual": lim.check_max_tare_residual,
                               "check_noise_factor": lim.check_noise_factor, "push_test": lim.push_test,
                               "push_mm": lim.push_mm, "push_tolerance": lim.push_tolerance}})

    def _stop_trip(self, tick: int, state: PassState) -> Trip:
        cause, message = STOP_REASONS.get(self.stop_reason or "", ("abort", "stopped"))
        return Trip(tick, cause, message, {}, state=state.value)

    def _search_and_land(self, cell: Cell, poll) -> tuple[Trip | None, float]:
        """The contact search and soft landing (:mod:`grindforce.loop.contact`); (trip or None, surface offset).

        Rows are recorded in APPROACH with k < 0 (the last landing tick is k = -1 only without a gap:
        k counts from -max_ticks, so it stays increasing whatever the search took).
        """
        plan, model, T = self.plan, self._model, self._period_s
        clock, safety, stop, rows, on_sample = self.clock, self.safety, self.stop, self.rows, self._on_sample
        assert plan is not None and model is not None  # arm() made both for a contact search
        assert clock is not None and safety is not None  # run() made both
        nan, state = math.nan, S.APPROACH.value
        r0 = float(self._r_cmd[0])
        k0 = -plan.max_ticks
        info = {"plan": plan.to_dict(), "found": False}
        self.contact = info
        self._clock_started = True
        clock.start()
        j = 0
        u_prev = -plan.standoff

        def tick(u):
            """One tick: wait, read, check, send u; (trip or None, y)."""
            nonlocal j, u_prev
            k = k0 + j
            j += 1
            y = d = force = pos = nan
            trip = None
            try:
                late = clock.wait()
            except Exception as exc:
                late, trip = 0, Trip(k, "cell_error", f"the cell's clock failed: {exc}", {"error": type(exc).__name__})
            self.histogram.add(late)
            if trip is None:
                try:
                    s = cell.read_force()
                except Exception as exc:
                    trip = Trip(k, "cell_error", f"read_force failed: {exc}", {"error": type(exc).__name__})
                else:
                    y, ex = s.force, s.extra
                    d, force, pos = ex.get("d", nan), ex.get("force", nan), ex.get("position", nan)
                    trip = safety.check_sample(k, s, late)
            if trip is None and stop.is_set():
                trip = self._stop_trip(k, S.APPROACH)
            if trip is None and u is not None:
                u = u(y) if callable(u) else u
                trip = safety.check_command(k, u, u_prev)
                if trip is None:
                    try:
                        cell.send(u)
                    except Exception as exc:
                        trip = Trip(k, "cell_error", f"send failed: {exc}", {"u": u, "error": type(exc).__name__})
            du = nan
            if trip is not None:
                trip.state, u = state, nan
            elif u is not None:
                du, u_prev = u - u_prev, u
            row = (k, k * T, nan, y, nan if u is None else u, du, nan, d, force, pos, state, late * 1e-6, nan)
            rows.append(row)
            if on_sample is not None:
                on_sample(row)
            if poll is not None and trip is None:
                poll()
            return trip, y

        # the search, the step back, the push test and the landing: the pure sequence the dry run drives too
        seq = contact_sequence(plan, model, r0, info, probe=self.mode_of_pass == "push_test", first_tick=k0, period=T)
        u = next(seq)
        sigma = 0.0
        while True:
            trip, y = tick(u)
            if trip is not None:
                return trip, sigma
            try:
                u = seq.send(y)
            except StopIteration as end:
                outcome: ContactOutcome = end.value
                break
            sigma = float(info.get("surface_offset_at_contact", 0.0))  # type: ignore[arg-type]  # the sequence's own number
        if "push_test" in info:
            self.check = {**(self.check or {}), "push_test": info["push_test"]}
        last = k0 + j - 1
        if outcome.status == "sign":
            self.check = {**(self.check or {}), "ok": False, "check": "sign",
                          "reason": "the force fell as the tool moved into the work"}
            return Trip(last, "sensor_check", f"sensor check: {outcome.reason}", outcome.values, state=state), 0.0
        if outcome.status == "no_contact":
            return Trip(last, "no_contact", outcome.reason, outcome.values, state=state), 0.0
        if outcome.status == "push_test":
            self.check = {**(self.check or {}), "ok": False, "reason": outcome.reason,
                          "check": outcome.values["check"]}
            return Trip(last, "sensor_check", f"sensor check: {outcome.reason}", outcome.values, state=state), 0.0
        return None, outcome.sigma

    def _force_control(self, cell: Cell, ctl, poll, offset: float = 0.0):
        """k = 0..N-1 (eq. 69); returns (the trip or stop that ended it early or None, ticks run).

        ``offset``: the surface offset the contact search found, added to every correction the law computes.
        """
        rows, on_sample = self.rows, self._on_sample
        hist_add = self.histogram.add
        clock, safety, stop = self.clock, self.safety, self.stop
        assert clock is not None and safety is not None  # run() made both
        wait, read, step, send = clock.wait, cell.read_force, ctl.step, cell.send
        check_sample, check_command = safety.check_sample, safety.check_command
        r, r_cmd, T, predicts = self._r, self._r_cmd, self._period_s, ctl.has_prediction
        nan, state = math.nan, S.FORCE_CONTROL.value
        u_prev = 0.0
        if offset:
            u_prev = self.rows[-1][4] if self.rows and math.isfinite(self.rows[-1][4]) else offset
        if not getattr(self, "_clock_started", False):
            clock.start()
        self._clock_started = False
        for k in range(ctl.length):
            y = u = du = psi = d = force = pos = nan
            trip = None
            try:
                late = wait()
            except Exception as exc:  # a robot-paced clock whose link failed: trip, never escape the loop
                late = 0
                trip = Trip(k, "cell_error", f"the cell's clock failed: {exc}", {"error": type(exc).__name__})
            hist_add(late)
            try:
                if trip is not None:
                    raise _ClockFailed
                s = read()
            except _ClockFailed:
                pass
            except Exception as exc:
                trip = Trip(k, "cell_error", f"read_force failed: {exc}", {"error": type(exc).__name__})
            else:
                y, ex = s.force, s.extra
                d, force, pos = ex.get("d", nan), ex.get("force", nan), ex.get("position", nan)
                trip = check_sample(k, s, late)
                if trip is None and stop.is_set():
                    trip = self._stop_trip(k, S.FORCE_CONTROL)
                if trip is None:
                    try:
                        u = step(k, y)
                        if offset:
                            u += offset
                        if predicts:
                            psi = ctl.psi
                    except Exception as exc:
                        trip = Trip(k, "controller_error", f"the law raised {type(exc).__name__}: {exc}",
                                    {"y": y, "error": type(exc).__name__})
                if trip is None:
                    trip = check_command(k, u, u_prev)
                if trip is None:
                    try:
                        send(u)
                    except Exception as exc:
                        trip = Trip(k, "cell_error", f"send failed: {exc}", {"u": u, "error": type(exc).__name__})
            if trip is not None:
                trip.state = state
                u = nan  # not sent: this tick's send is the retract
            else:
                du = u - u_prev
                u_prev = u
            row = (k, k * T, r[k], y, u, du, psi, d, force, pos, state, late * 1e-6, r_cmd[k])
            rows.append(row)
            if on_sample is not None:
                on_sample(row)
            if trip is not None:
                return trip, k + 1
            if poll is not None:
                poll()
        return None, ctl.length

    def _depart(self, cell: Cell, k: int, ending: Trip | None, poll) -> dict:
        """DEPART: the retract (at the next tick after a complete pass), then its bound of ticks."""
        self.machine.to(S.DEPART)
        clock, rows, on_sample, hist_add = self.clock, self.rows, self._on_sample, self.histogram.add
        nan, state, T = math.nan, S.DEPART.value, self._period_s
        bound = int(getattr(cell, "retract_ticks", 0) or 0)
        # a trip or stop in APPROACH has tick -1 (the contact search's rows have k < -1 and touch the work)
        approached = ending is None or ending.tick >= 0 or getattr(self, "_touched", False)

        def tick(k):
            try:
                late = clock.wait()
            except Exception:  # the retract goes on whatever the clock does: pace it ourselves
                time.sleep(T)
                late = 0
            hist_add(late)
            y = d = force = pos = nan
            try:
                s = cell.read_force()
                y, ex = s.force, s.extra
                d, force, pos = ex.get("d", nan), ex.get("force", nan), ex.get("position", nan)
            except Exception:
                pass  # the retract goes on whatever the sensor does
            row = (k, k * T, nan, y, nan, nan, nan, d, force, pos, state, late * 1e-6, nan)
            rows.append(row)
            if on_sample is not None:
                on_sample(row)
            if poll is not None:
                poll()

        if ending is None and self.mode_of_pass != "push_test":  # NOALTER at the next interrupt, then DEPARTS
            tick(k)
            k += 1
        depart_error = None
        try:
            cell.depart()
        except Exception as exc:
            depart_error = f"{type(exc).__name__}: {exc}"
        cleared_after = None
        for j in range(bound if approached else 0):
            tick(k + j)
            contact = cell.in_contact()
            if contact is False and cleared_after is None:
                cleared_after = j + 1
            elif contact:
                cleared_after = None
        contact = cell.in_contact()
        if contact is False and cleared_after is None:
            cleared_after = 0
        self.in_contact = contact
        self.retracted = contact is not True and depart_error is None
        return {"bound_ticks": bound, "cleared_after_ticks": cleared_after, "in_contact": contact,
                "depart_error": depart_error}

    def _end_armed(self, reason: str) -> None:
        """Abort or stop in ARMED: the tool never left the approach point; depart anyway, to be sure."""
        cell = self.cell
        assert cell is not None  # ARMED holds the cell arm() connected
        try:
            cell.depart()
        except Exception:
            pass
        self.in_contact = cell.in_contact()
        self.retracted = self.in_contact is not True
        cause, message = STOP_REASONS.get(reason, ("abort", "stopped"))
        ending = Trip(-1, cause, message, {}, state=S.ARMED.value)
        final = S.ABORTED if cause in ABORT_CAUSES else S.FAULTED
        fault = ending.to_dict() if final == S.FAULTED else None
        self._close_cell()
        self.rows = []
        self.record = self._make_record(final, fault, ending, 0, {"bound_ticks": 0, "cleared_after_ticks": 0,
                                                                  "in_contact": self.in_contact,
                                                                  "depart_error": None}, time.time(), 0.0)
        self.machine.to(final, fault)
        self._emit({"type": "result", "run_id": self.run_id, "record": self.record})
        self.stop.clear()

    def _close_cell(self, cell: Cell | None = None) -> None:
        cell = cell or self.cell
        if cell is not None:
            try:
                cell.close()
            except Exception:
                pass
        if cell is self.cell:
            self.cell = None

    # -- the record ---------------------------------------------------------
    def samples(self) -> dict[str, np.ndarray]:
        """The last pass's samples, one array per column of :data:`COLUMNS`."""
        return rows_to_arrays(self.rows)

    def _make_record(self, final, fault, ending, fc_ticks, retract, started_wall, duration) -> RunRecord:
        spec, limits, period = self.run_spec, self.limits, self.period_s
        assert spec is not None and self.spec is not None and limits is not None  # the pass was armed
        rows = self.rows
        fc = [row for row in rows if row[10] == S.FORCE_CONTROL.value and math.isfinite(row[3])]
        metrics = {}
        if len(fc) > spec.delay and self.mode_of_pass == "law":
            a = rows_to_arrays(fc)
            profile = spec.to_product().profile
            step = profile if isinstance(profile, Step) else None
            if step is not None and step.step_tick(period) >= len(fc):
                step = None  # the pass ended before the step
            try:
                metrics = {k: jsonable(v)
                           for k, v in tracking_metrics(a["t"], a["r"], a["y"], spec.delay, step,
                                                              force_cap=limits.force_cap, period=period).items()}
            except (ValueError, ArithmeticError) as exc:  # a record is written whatever the samples were
                metrics = {"error": f"{type(exc).__name__}: {exc}"}
        lateness = lateness_summary([row[11] for row in rows], limits.overrun_ms)
        lateness = {k: jsonable(v) for k, v in lateness.items()}
        lateness["missed"] = int(getattr(self.clock, "missed", 0) or 0) if self.clock is not None else 0
        causes = getattr(self.clock, "late_causes", None)
        if causes is not None:  # the deadline clock's: why ticks were late (the cell's own clock says nothing)
            lateness["late_causes"] = dict(causes)
            lateness["max_oversleep_ms"] = self.clock.max_oversleep_ns * 1e-6  # type: ignore[union-attr]
            lateness["max_spin_gap_ms"] = self.clock.max_spin_gap_ns * 1e-6  # type: ignore[union-attr]
        ended = None
        if ending is not None and final == S.ABORTED:
            ended = {"tick": ending.tick, "cause": ending.cause, "message": ending.message, "state": ending.state}
        record: RunRecord = {
            "run_id": self.run_id,
            "mode": self.mode_of_pass,
            "state": final.value,
            "fault": fault,
            "aborted": ended,
            "spec": self.spec.model_dump(mode="json"),
            "period_s": getattr(self, "_period_s", period) if self.rows else period,
            "limits": limits.model_dump(),
            "cell": self.cell_name,
            "clock": self.clock_source,
            "units": "product",
            "columns": list(COLUMNS),
            "rows": len(rows),
            "ticks": spec.ticks,
            "force_control_ticks": fc_ticks,
            "metrics": metrics,
            "lateness": lateness,
            "stale_samples": self.safety.stale_samples if self.safety is not None else 0,
            "retract": retract,
            "sensor_check": self.check,
            "contact": self.contact,
            "started_at": datetime.fromtimestamp(started_wall, timezone.utc).isoformat(),
            "duration_s": duration,
        }
        estimate = compliance_estimate(self.controller, spec)
        if estimate is not None:  # an adaptive law: the model the cell's next pass starts from
            record["compliance_estimate"] = estimate
        return record


def compliance_estimate(controller, spec) -> dict | None:
    """The compliance an adaptive law ended the pass with (product units), beside the model it started from."""
    if controller is None or not getattr(controller, "adaptation", False) or not getattr(controller, "updates", 0):
        return None
    est = controller.estimate
    return {"a": jsonable(float(est.a)), "b": jsonable(float(est.b)),
            "a_start": float(controller.model.a), "b_start": float(controller.model.b),
            "updates": int(getattr(controller, "updates", 0))}


__all__ = ["PassRunner", "CorrectionSequence", "COLUMNS", "rows_to_arrays", "ABORT_CAUSES", "compliance_estimate"]
