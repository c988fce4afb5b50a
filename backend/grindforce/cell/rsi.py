"""The console's end of KUKA RSI: a responder thread that answers every RSI cycle, and the loop's tick clock.

The robot sends ``<Rob>`` every RSI cycle (4 or 12 ms) and must get a ``<Sen>``
echoing its IPOC before the next one. A thread (:class:`RsiResponder`) answers
every cycle while the loop thread sleeps in :meth:`RsiResponder.wait_tick`.
Ticks are on the robot's time base: tick k is the first ``<Rob>`` whose IPOC
(ms) is at least ``IPOC_0 + k * period`` (``period_s``), posted after that
cycle's reply has gone out.

**RSI at its own rate** (the default: ``period_s`` left out is ``cycle_s``): every cycle is a
tick, the law runs every RSI cycle and each reply carries the whole step to the last target
(nothing is spread; tick k + 1's reply applies the correction computed from tick k's sample).
A longer ``period_s`` (28 ms, VAL-II's tick: every 7th cycle at 4 ms) keeps the thesis' loop rate.

Corrections are relative (RKorr is this cycle's increment, tool frame). With a longer tick
(28 ms, VAL-II's) the tick's absolute target u is spread over the cycles before the next tick:
each reply sends ``(u - PosCorr.Z) / cycles_left``, where PosCorr is the
correction the robot reports as applied, so an increment the robot dropped
(a late reply) is sent again instead of being lost.

Who is answered: only ``<Rob>`` from the configured robot (``robot_host``, and
``robot_port`` or else the source port of the session's first ``<Rob>``), and
only when its IPOC continues the robot's: ahead of the last one by whole RSI
cycles, at most the stall timeout's worth (lost cycles are counted). A
stranger, a duplicate, an older IPOC or a jump is counted and ignored, never
answered. After the robot has been silent for the stall timeout the next
``<Rob>`` starts a new track (a restarted RSI context; counted, and a fault if
a pass was running).

Lateness is counted as RSI counts it: the robot's ``<Delay D=..>`` (late
replies since RSI started: a reply is late when it has not reached the robot
before its next cycle). More than ``max_late_in_row`` in a row (RSI's own
criterion, which stops RSI at ``robot_timeout_cycles``), more than
``max_late_in_window`` within the last ``late_window_cycles`` cycles (RSI's
late percentage), or more than ``max_late_replies`` in the pass (if set)
raises CellError. Limits as RSI's correction
objects would apply them: a target outside [lower, upper] mm or needing more
than ``max_cycle_step_mm`` per cycle is refused (CellError), never clipped
silently.

The retract is confirmed by the robot (state idle); it is given up, with the
reason, after ``depart_timeout_s`` or once the robot has been silent for
``robot_timeout_cycles`` cycles (its RSI has stopped: nothing can confirm it).
"""

from __future__ import annotations

import collections
import math
import os
import socket
import threading
import time
from dataclasses import dataclass, field

from . import rsi_framer as rf
from ._link import RateMeter, check_total
from .base import CellError
from .config import RsiConfig
from .framing import FrameError, serial_distance
from .transport import UdpTransport


def ipoc_distance(newer: int, older: int) -> int:
    return serial_distance(newer, older, 32)


@dataclass
class RsiStats:
    robs: int = 0
    replies: int = 0
    bad_datagrams: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    late_replies: int = 0
    """This pass, from the robot's Delay counter."""
    limited_cycles: int = 0
    """Cycles whose catch-up increment was held to max_cycle_step_mm (the rest follows next cycle)."""
    ticks: int = 0
    skipped_ticks: int = 0
    max_reply_latency_us: float = 0.0
    strangers: int = 0
    """Datagrams from another address or port than the robot's: ignored, never answered."""
    ipoc_jumps: int = 0
    """<Rob> from the robot whose IPOC does not continue the robot's (not whole cycles ahead, or too far): ignored."""
    last_jumps: collections.deque = field(default_factory=lambda: collections.deque(maxlen=8))
    """The latest jumps as (IPOC, the track's last IPOC, ms since that one, after a silence): what a person
    reads to tell a jumped robot from a stalled responder."""
    lost_cycles: int = 0
    """RSI cycles whose <Rob> never arrived (IPOC gaps)."""
    resyncs: int = 0
    """New IPOC tracks taken after the robot was silent for the stall timeout."""
    stale_at_start: int = 0
    """Datagrams already queued on the socket when the responder started (sent before anyone listened; the robot
    no longer waits for their answers): dropped unanswered, so the IPOC track starts at the robot's live cycle."""
    late_in_row: int = 0
    """Late replies in a row now (this pass)."""
    max_late_in_row: int = 0
    """The longest run of late replies in this pass."""
    late_in_window: int = 0
    """Late replies within the last ``late_window_cycles`` cycles now."""
    max_late_in_window: int = 0


def _realtime_thread(priority: int | None) -> str:
    """SCHED_FIFO at ``priority`` for the calling thread (Linux: pid 0 is the thread) if allowed; what applied."""
    if not priority:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError) as exc:
        return f"normal (SCHED_FIFO {priority} refused: {exc.__class__.__name__})"


class RsiResponder:
    def __init__(self, transport: UdpTransport, config: RsiConfig):
        self.transport = transport
        self.config = config
        self.cycle_ms = round(config.cycle_s * 1000)
        self.period_ms = round(config.period_s * 1000)
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.stats = RsiStats()
        self.rate = RateMeter(256)
        self.error: str | None = None
        self.scheduler = "not started"
        """What the responder thread got of the scheduler (``responder_priority``)."""
        self.last: rf.Rob | None = None
        self.last_time_ns: int | None = None
        self._cmd = rf.CMD_NONE
        self._standoff: float | None = None  # mm, sent with CMD_SEARCH
        self._robot_ip: str | None = None
        self._peer: tuple[str, int] | None = None  # the robot's (address, port) of this RSI session
        self._candidate: tuple[tuple[str, int], int, bool] | None = None
        """After a silence: the first <Rob> of what may be a new track (address, IPOC, from the peer's socket)."""
        self._max_gap_ms = max(self.cycle_ms, round(config.stall_timeout_s * 1000))
        self._reset_pass(active=False)

    def _reset_pass(self, active: bool) -> None:
        self.pass_active = active
        self._ipoc0: int | None = None
        self._late_base = 0
        self._tick = -1  # newest tick posted by the responder
        self._tick_time_ns = 0
        self._tick_seen = -1  # newest tick returned by wait_tick
        self._path_tick: int | None = None  # a contact search: the first tick whose <Sen>s carry CMD_PATH
        self._target = 0.0
        self._plan_end: int | None = None
        self._left_path: int | None = None
        self._track_lost: str | None = None
        self._last_delay: int | None = None
        self._window: collections.deque[tuple[int, int]] = collections.deque()  # (IPOC, Delay) of the pass' <Rob>s

    # -- the responder thread -----------------------------------------------
    def start(self) -> None:
        host = self.config.robot_host
        try:
            self._robot_ip = socket.gethostbyname(host)
        except OSError as exc:
            raise CellError(f"RSI: robot_host {host!r} does not resolve: {exc}") from None
        self._stop.clear()
        # Whatever reached the socket between its bind and this start is dropped: answered, such a backlog would start
        # the IPOC track in the past and count the robot's live <Rob>s after it as jumps until a resync. (connect()
        # starts the responder right after the bind, so this is normally 0; the 17-22 jumps once seen in CI were a
        # responder stalled by a garbage collection after the start, fixed in PassRunner.arm.)
        self.stats.stale_at_start += len(self.transport.drain())
        self._thread = threading.Thread(target=self._run, name="rsi-responder", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None

    def _run(self) -> None:
        self.scheduler = _realtime_thread(self.config.responder_priority)
        try:
            while not self._stop.is_set():
                item = self.transport.recv(0.05)
                if item is not None:
                    self._answer(*item)
        except CellError as exc:
            with self._cond:
                self.error = str(exc)
                self._cond.notify_all()

    def _answer(self, data: bytes, addr) -> None:
        now = time.monotonic_ns()
        port = self.config.robot_port
        if addr[0] != self._robot_ip or (port is not None and addr[1] != port):
            self.stats.strangers += 1  # before parsing: a stranger costs the responder nothing
            return
        try:
            rob = rf.decode_rob(data)
        except FrameError:
            self.stats.bad_datagrams += 1
            return
        with self._cond:
            if not self._continues(rob, addr, now):
                return
            inc = self._increment(rob)
            cmd = self._command(rob)
            standoff = self._standoff if cmd == rf.CMD_SEARCH else None
            self.last, self.last_time_ns = rob, now
        self.transport.send(rf.encode_sen(rf.Sen(rob.ipoc, (0.0, 0.0, inc, 0.0, 0.0, 0.0), cmd, standoff)), addr)
        latency_us = (time.monotonic_ns() - now) / 1e3
        with self._cond:
            st = self.stats
            st.robs += 1
            st.replies += 1
            st.max_reply_latency_us = max(st.max_reply_latency_us, latency_us)
            self.rate.mark(now)
            self._track_pass(rob, now)
            self._cond.notify_all()

    def _continues(self, rob: rf.Rob, addr, now: int) -> bool:
        """Whether ``rob`` is the robot's next <Rob> (to be answered); counts what it is otherwise."""
        st = self.stats
        if self.last is None:
            self._peer = addr
            return True
        elapsed_ms = (now - self.last_time_ns) / 1e6
        stale = elapsed_ms > self.config.stall_timeout_s * 1000
        if addr == self._peer:
            gap = ipoc_distance(rob.ipoc, self.last.ipoc)
            # ahead by whole cycles, no further than the stall timeout or the time that has passed allow
            if gap > 0 and gap % self.cycle_ms == 0 and gap <= max(self._max_gap_ms, elapsed_ms + self.cycle_ms):
                st.lost_cycles += gap // self.cycle_ms - 1
                self._candidate = None  # the robot went on with its track: whatever came after the silence was not it
                return True
            if gap == 0:
                st.duplicates += 1  # answered already
                return False
            if gap < 0 and -gap <= self._max_gap_ms:
                st.out_of_order += 1  # overtaken: the robot no longer waits for it
                return False
            if not stale:
                st.ipoc_jumps += 1
                st.last_jumps.append((rob.ipoc, self.last.ipoc, round(elapsed_ms, 2), False))
                return False
        elif not stale:
            st.strangers += 1  # the robot's address, another port than its session's
            return False
        # The robot was silent for the stall timeout, then this. A restarted RSI context starts a new track, but so
        # would one stray datagram (a forged one, or an IPOC jump sent just after the robot's process stalled): a new
        # track is taken only when its next <Rob>, from the same socket, continues it by one cycle. Until then the
        # datagram is counted as what it looks like and not answered (a restart costs the robot one late reply).
        cand = self._candidate
        if cand is None or cand[0] != addr or ipoc_distance(rob.ipoc, cand[1]) != self.cycle_ms:
            if addr == self._peer:
                st.ipoc_jumps += 1
                st.last_jumps.append((rob.ipoc, self.last.ipoc, round(elapsed_ms, 2), True))
            else:
                st.strangers += 1
            self._candidate = (addr, rob.ipoc, addr == self._peer)
            return False
        self._candidate = None
        if cand[2]:
            st.ipoc_jumps -= 1  # the first <Rob> of the new track, not a jump after all
        else:
            st.strangers -= 1
        st.resyncs += 1
        if self.pass_active and self._ipoc0 is not None and self._track_lost is None:
            self._track_lost = (f"the robot's IPOC track was lost (silent for {elapsed_ms:.0f} ms, "
                                f"then IPOC {rob.ipoc})")
        self._peer = addr
        return True

    def _command(self, rob: rf.Rob) -> int:
        """This <Sen>'s Cmd: after :meth:`begin_path`, CMD_PATH from the first cycle of the tick it named on."""
        if (self._cmd == rf.CMD_SEARCH and self._path_tick is not None and self._ipoc0 is not None
                and ipoc_distance(rob.ipoc, self._ipoc0) // self.period_ms >= self._path_tick):
            self._cmd = rf.CMD_PATH
        return self._cmd

    def _increment(self, rob: rf.Rob) -> float:
        """This cycle's RKorr Z, mm: what is still missing of the target, over the cycles left."""
        if not (self.pass_active and self._ipoc0 is not None and rob.state in rf.CORRECTING):
            return 0.0
        remaining = self._target - rob.corr[2]
        left = 1
        if self._plan_end is not None:
            left = max(1, math.ceil(ipoc_distance(self._plan_end, rob.ipoc) / self.cycle_ms))
        inc = remaining / left
        step = self.config.max_cycle_step_mm
        if abs(inc) > step:
            inc = math.copysign(step, inc)
            self.stats.limited_cycles += 1
        return inc

    def _track_pass(self, rob: rf.Rob, now: int) -> None:
        if not self.pass_active:
            return
        if self._ipoc0 is None:
            if rob.state in rf.CORRECTING:
                self._ipoc0, self._late_base = rob.ipoc, rob.delay
                self._tick, self._tick_time_ns = 0, now
                self._last_delay = rob.delay
            return
        if self._track_lost is not None:
            return
        if rob.state not in rf.CORRECTING and self._left_path is None:
            self._left_path = rob.state
        st = self.stats
        st.late_replies = serial_distance(rob.delay, self._late_base, 32)
        new_late = serial_distance(rob.delay, self._last_delay, 32)
        self._last_delay = rob.delay
        st.late_in_row = st.late_in_row + new_late if new_late > 0 else 0
        st.max_late_in_row = max(st.max_late_in_row, st.late_in_row)
        window, span = self._window, self.config.late_window_cycles * self.cycle_ms
        window.append((rob.ipoc, rob.delay))
        while ipoc_distance(rob.ipoc, window[0][0]) > span:
            window.popleft()
        st.late_in_window = serial_distance(rob.delay, window[0][1], 32)
        st.max_late_in_window = max(st.max_late_in_window, st.late_in_window)
        tick = ipoc_distance(rob.ipoc, self._ipoc0) // self.period_ms
        if tick > self._tick:
            self._tick, self._tick_time_ns = tick, now

    # -- called by the loop thread ------------------------------------------
    def approach(self, stop=None, standoff: float = 0.0) -> None:
        """Command the approach; return once the robot is on the path (tick 0 posted), or once ``stop`` is set.

        ``standoff`` > 0 mm: a contact search (CMD_SEARCH): the approach ends that far short of PSTART and
        the robot holds the path (STATE_HOLD) until :meth:`begin_path`.
        """
        deadline = time.monotonic() + self.config.start_timeout_s
        with self._cond:
            self._reset_pass(active=True)
            self.stats.late_replies = self.stats.limited_cycles = 0
            self.stats.late_in_row = self.stats.max_late_in_row = 0
            self.stats.late_in_window = self.stats.max_late_in_window = 0
            self.stats.ticks = self.stats.skipped_ticks = 0
            self._cmd = rf.CMD_SEARCH if standoff > 0 else rf.CMD_START
            self._standoff = standoff if standoff > 0 else None
            self._target = -standoff if standoff > 0 else 0.0  # hold where the approach ends until a send
            ok = False
            while not ok and (remaining := deadline - time.monotonic()) > 0:
                if stop is not None and stop.is_set():
                    return
                ok = self._cond.wait_for(lambda: self._ipoc0 is not None or self.error, min(remaining, 0.05))
            if self.error:
                raise CellError(f"RSI: {self.error}")
            if not ok:
                self._cmd = rf.CMD_NONE
                self.pass_active = False
                raise CellError(f"RSI: robot not on the path within {self.config.start_timeout_s:g} s "
                                f"({self._describe_last()})")

    def wait_tick(self) -> int:
        """Block until the next tick; return its lateness, ns. CellError if the link or the pass failed."""
        cfg = self.config
        with self._cond:
            while True:
                if self.error:
                    raise CellError(f"RSI: {self.error}")
                if not self.pass_active or self._ipoc0 is None:
                    raise CellError("RSI: no pass running")
                if self._track_lost is not None:
                    raise CellError(f"RSI: {self._track_lost}")
                if self._left_path is not None:
                    raise CellError(f"RSI: the robot left the path (state "
                                    f"{rf.STATE_NAMES.get(self._left_path, self._left_path)})")
                if self.stats.late_in_row > cfg.max_late_in_row:
                    raise CellError(f"RSI: {self.stats.late_in_row} late replies in a row "
                                    f"(allowed {cfg.max_late_in_row}; the robot stops RSI at "
                                    f"{cfg.robot_timeout_cycles})")
                if self.stats.late_in_window > cfg.max_late_in_window:
                    raise CellError(f"RSI: {self.stats.late_in_window} late replies within the last "
                                    f"{cfg.late_window_cycles} cycles (allowed {cfg.max_late_in_window})")
                if cfg.max_late_replies is not None and self.stats.late_replies > cfg.max_late_replies:
                    raise CellError(f"RSI: {self.stats.late_replies} late replies in this pass "
                                    f"(allowed {cfg.max_late_replies})")
                if self._tick > self._tick_seen:
                    self.stats.skipped_ticks += self._tick - self._tick_seen - 1
                    self.stats.ticks += 1
                    self._tick_seen = self._tick
                    return time.monotonic_ns() - self._tick_time_ns
                silent_s = (time.monotonic_ns() - self.last_time_ns) / 1e9
                if silent_s >= cfg.stall_timeout_s:
                    if self.transport.pending() and self._thread is not None and self._thread.is_alive():
                        # the robot has sent: the responder has not read it yet (this host was busy)
                        self._cond.wait(self.cycle_ms / 1000)
                        continue
                    raise CellError(f"RSI: no <Rob> for {silent_s * 1000:.0f} ms")
                self._cond.wait(cfg.stall_timeout_s - silent_s)

    def begin_path(self) -> None:
        """After a contact search: the robot runs the path from the next tick on (its first cycle's <Sen>)."""
        with self._cond:
            if not self.pass_active or self._ipoc0 is None:
                raise CellError("RSI: no pass running to begin the path of")
            if self._cmd == rf.CMD_SEARCH:
                self._path_tick = self._tick_seen + 1

    def set_target(self, correction_mm: float) -> None:
        """The absolute tool-z correction to reach by the next tick, mm; refused beyond the limits."""
        cfg = self.config
        u = check_total(correction_mm, cfg.lower_limit_mm, cfg.upper_limit_mm)
        with self._cond:
            if not self.pass_active or self._ipoc0 is None or self.last is None:
                raise CellError("RSI: send() without a pass running")
            plan_end = (self._ipoc0 + (self._tick_seen + 1) * self.period_ms) % 2**32
            # the step the target needs over a tick's cycles (what the robot's limit is about); when this
            # host is late within the tick, the catch-up is held to the limit per cycle (limited_cycles),
            # so the refusal depends on the target, never on how late the loop thread ran
            cycles = max(1, math.ceil(self.period_ms / self.cycle_ms) - 1)
            per_cycle = abs(u - self.last.corr[2]) / cycles
            if per_cycle > cfg.max_cycle_step_mm:
                hint = ""
                if cycles == 1 and abs(self.last.corr[2]) < 1e-9:
                    # a direct start: the law's first command is the whole initial deflection, in one cycle
                    hint = (" (at RSI's own rate the first command's whole deflection goes in one cycle: start "
                            "with a contact search, limits.contact_uncertainty > 0, which lands softly, or set "
                            "robot.period_s to 0.028 to spread each tick over its cycles)")
                raise CellError(f"RSI: correction {u:.4f} mm needs {per_cycle:.4f} mm per cycle over {cycles} "
                                f"cycle(s), above max_cycle_step_mm = {cfg.max_cycle_step_mm}: refused{hint}")
            self._target, self._plan_end = u, plan_end

    def depart(self) -> None:
        """Command the retract; return once the robot reports it is idle (out of contact).

        CellError, with the reason, when it cannot be confirmed: the link failed, the robot
        stayed silent for ``robot_timeout_cycles`` cycles (its RSI has stopped), or
        ``depart_timeout_s`` passed.
        """
        cfg = self.config
        silent_limit_ns = cfg.robot_timeout_cycles * self.cycle_ms * 1_000_000
        with self._cond:
            self.pass_active = False
            self._cmd = rf.CMD_DEPART
            since = time.monotonic_ns()
            deadline = since + int(cfg.depart_timeout_s * 1e9)
            try:
                while True:
                    if self.error:
                        raise CellError(f"RSI: {self.error}; retract unconfirmed")
                    if self.last is not None and self.last_time_ns > since and self.last.state == rf.STATE_IDLE:
                        return
                    now = time.monotonic_ns()
                    heard = self.last_time_ns if self.last_time_ns is not None else since
                    silent = now - heard
                    if silent >= silent_limit_ns:
                        raise CellError(
                            f"RSI: robot silent: retract unconfirmed after {silent // (self.cycle_ms * 1_000_000)} "
                            f"cycles without a <Rob> (its RSI stops after {cfg.robot_timeout_cycles} late replies "
                            f"in a row; {self._describe_last()})")
                    if now >= deadline:
                        raise CellError(f"RSI: retract unconfirmed within {cfg.depart_timeout_s:g} s "
                                        f"({self._describe_last()})")
                    self._cond.wait(min(deadline - now, silent_limit_ns - silent) / 1e9)
            finally:
                self._cmd = rf.CMD_NONE

    def idle(self) -> bool:
        """The robot reports it is at home, out of contact, and no pass is running."""
        return not self.pass_active and self.last is not None and self.last.state == rf.STATE_IDLE

    def _describe_last(self) -> str:
        if self.last is None:
            return "no <Rob> received yet"
        age = (time.monotonic_ns() - self.last_time_ns) / 1e6
        return f"robot state {rf.STATE_NAMES.get(self.last.state, self.last.state)}, last <Rob> {age:.0f} ms ago"
