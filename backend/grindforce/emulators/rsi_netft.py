"""A KUKA arm under RSI and an ATI Net F/T sensor over UDP on loopback, one plant, one thread.

Every RSI cycle (4 or 12 ms) the robot: handles the sensor's RDT requests,
samples the plant (on the path; out of contact otherwise), streams the Net F/T
record of that force, sends ``<Rob>`` to the console and takes the ``<Sen>``
with the same IPOC if it reached the robot's socket within ``reply_window``
(default: the whole cycle, i.e. before the robot's next ``<Rob>``, the deadline
RSI applies). Arrival is the kernel's receive time stamp (SO_TIMESTAMPNS), so
a reply that arrived in time while this process was not scheduled is not late;
the emulator also waits until the deadline has passed before it gives up. A
reply that is missing, arrived after the deadline or carries another IPOC is a
late reply (``<Delay>`` + 1) and no correction that cycle; more than
``rsi_timeout`` late replies in a row during a pass stop RSI (the robot halts
and goes silent, as a KRC does on that error). RKorr Z is added to the applied
correction (relative mode), refused beyond the robot's own limits with an error
stop.

The summary counts what the console must never do, whatever the timing:
``double_replies`` (a second ``<Sen>`` for one IPOC), ``foreign_replies`` (a
``<Sen>`` for an IPOC the robot never sent as a cycle), ``forged_answered`` (a
``<Sen>`` to the forger's socket); and, as a baseline, ``late_by_old_window``:
the cycles whose reply this process had not read 0.9 cycle after the cycle
began (the rule this emulator used before).

A contact search (``CMD_SEARCH``): the approach ends ``<Standoff>`` mm short of PSTART,
PosCorr.Z starts at -standoff, and the program holds the path (``STATE_HOLD``:
corrections applied, the path position still) until ``CMD_PATH``, from whose cycle
on the path runs. The work's surface can lie ``surface_offset`` mm (the plant
driver's) from the nominal one.

The plant's delay is the spec's (ticks of the console's loop, ``--period``; by default the
cycle, RSI at its own rate) in RSI cycles: with a 28 ms loop 4 ticks = 28 cycles at 4 ms, so at
tick boundaries the emulated cell matches the pure simulator.

Faults (``LINK:KIND@CYCLE[:COUNT]``, RSI cycles of the pass): robot
``silence`` (no <Rob>), ``late`` (replies ignored), ``malformed``, ``duplicate``
(<Rob> sent twice), ``reorder`` (a <Rob> held back and sent after the next one);
``jump`` (an extra <Rob> from the robot's socket with the IPOC 10**6 ms ahead,
before the cycle's own), ``forge`` (a <Rob> with the cycle's IPOC and the
depart state from another local socket, before the robot's own); sensor
``stop`` (no records), ``duplicate``, ``reorder``, ``malformed``, ``status``
(status word 0x80000000 ... set).
"""

from __future__ import annotations

import collections
import socket
import struct
import sys
import threading
import time

from ..cell import netft_framer as nf
from ..cell import rsi_framer as rf
from ..cell.framing import FrameError
from ._common import FaultPlan, PlantDriver, SensorFrontEnd, Ticker, emit

FAULTS = {
    "robot": ("silence", "late", "malformed", "duplicate", "reorder", "jump", "forge"),
    "sensor": ("stop", "duplicate", "reorder", "malformed", "status"),
}
STATUS_FAULT = 0x80020000
"""Status word of the ``status`` fault: the error bit and one gauge bit set."""
IPOC_JUMP_MS = 1_000_000
"""How far ahead the ``jump`` fault's IPOC is."""
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
"""Linux's kernel receive time stamps (CLOCK_REALTIME, ns); Python does not name the constant."""


def realtime(priority: int | None) -> str:
    """SCHED_FIFO at ``priority`` for this process if the OS lets it; what was applied, or why not."""
    if not priority:
        return "normal"
    try:
        import os

        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError) as exc:
        return f"normal ({exc.__class__.__name__}: {exc})"


class _RecentSet:
    """The last ``size`` values added (membership in O(1))."""

    def __init__(self, size: int = 4096):
        self._order: collections.deque[int] = collections.deque()
        self._set: set[int] = set()
        self.size = size

    def add(self, value: int) -> None:
        if value in self._set:
            return
        self._order.append(value)
        self._set.add(value)
        if len(self._order) > self.size:
            self._set.discard(self._order.popleft())

    def __contains__(self, value: int) -> bool:
        return value in self._set


class TimestampedSocket:
    """A UDP socket whose datagrams come with their arrival time (kernel time stamp, else the time read)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.kernel_stamps = False
        if SO_TIMESTAMPNS is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                pass

    def recv(self, timeout: float) -> tuple[bytes, int, float] | None:
        """(data, arrival CLOCK_REALTIME ns, read time monotonic s), waiting up to ``timeout`` s; None if none."""
        self.sock.settimeout(timeout if timeout > 0 else 0.0)
        try:
            data, anc, _flags, _addr = self.sock.recvmsg(65535, socket.CMSG_SPACE(16))
        except (TimeoutError, BlockingIOError, ConnectionRefusedError, InterruptedError):
            return None
        read = time.monotonic()
        arrived = None
        for level, kind, cdata in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(cdata) >= 16:
                sec, nsec = struct.unpack("qq", cdata[:16])
                arrived = sec * 1_000_000_000 + nsec
        return data, (time.time_ns() if arrived is None else arrived), read

    def drain(self) -> list[bytes]:
        out = []
        while (item := self.recv(0.0)) is not None:
            out.append(item[0])
        return out


class NetFTSensor:
    """The RDT side: answers requests on its UDP socket, streams a record when :meth:`publish` is called."""

    def __init__(self, front: SensorFrontEnd, faults: FaultPlan, *, host: str = "127.0.0.1", port: int = 0,
                 counts_per_force: float = nf.COUNTS_PER_FORCE, counts_per_torque: float = nf.COUNTS_PER_TORQUE):
        self.front = front
        self.faults = faults
        self.cpf, self.cpt = counts_per_force, counts_per_torque
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.client = None
        self.remaining = 0  # records still to send; -1 = endless
        self.rdt_sequence = 0
        self.ft_sequence = 0
        self.streamed = 0
        """Records streamed since the last start request (the standalone emulator's fault index)."""
        self._held: bytes | None = None
        self.summary = {"records": 0, "biases": 0, "requests": 0, "bad_requests": 0}

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def poll_requests(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except (BlockingIOError, ConnectionRefusedError):
                return
            try:
                req = nf.decode_request(data)
            except FrameError:
                self.summary["bad_requests"] += 1
                continue
            self.summary["requests"] += 1
            if req.command == nf.CMD_START_STREAMING:
                self.client, self.remaining, self.streamed = addr, (req.sample_count or -1), 0
            elif req.command == nf.CMD_STOP:
                self.remaining = 0
                emit("netft_stopped")
            elif req.command == nf.CMD_SET_SOFTWARE_BIAS:
                self.front.zero()
                self.summary["biases"] += 1

    def _record(self, index: int) -> bytes:
        w = self.front.reading()
        counts = tuple(round(v * (self.cpf if i < 3 else self.cpt)) for i, v in enumerate(w))
        counts = tuple(max(-(2**31), min(2**31 - 1, c)) for c in counts)
        status = STATUS_FAULT if self.faults.active("sensor", "status", index) else 0
        self.rdt_sequence = (self.rdt_sequence + 1) % 2**32
        return nf.encode_record(nf.Record(self.rdt_sequence, self.ft_sequence, status, counts))

    def publish(self, index: int | None = None) -> None:
        """One conversion; streamed if a client asked.

        Args:
            index: What fault cycles count: the pass' RSI cycle (-1 outside a pass), or
                None for the records streamed since the start request.
        """
        self.ft_sequence = (self.ft_sequence + 1) % 2**32
        if self.client is None or self.remaining == 0:
            return
        if index is None:
            index = self.streamed
        self.streamed += 1
        active = self.faults.active
        if active("sensor", "stop", index):
            return
        data = self._record(index)
        if active("sensor", "malformed", index):
            data = data[:20]
        out = [data]
        if active("sensor", "duplicate", index):
            out.append(data)
        if active("sensor", "reorder", index) and self._held is None:
            self._held, out = data, []
        elif self._held is not None:
            out.append(self._held)  # the held record arrives after a newer one
            self._held = None
        for d in out:
            self._send(d)
        if self.remaining > 0:
            self.remaining -= 1

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.client)
            self.summary["records"] += 1
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()


class RsiNetftEmulator:
    def __init__(self, plant: PlantDriver, console: tuple[str, int], *, cycle: float = 0.004,
                 reply_window: float | None = None, path_cycles: int = 1_000_000, approach_cycles: int = 10,
                 depart_cycles: int = 10, rsi_timeout: int = 100, max_step_mm: float = 5.0,
                 limit_mm: float = 50.0, faults: FaultPlan | None = None, netft_port: int = 0,
                 counts_per_force: float = nf.COUNTS_PER_FORCE, counts_per_torque: float = nf.COUNTS_PER_TORQUE,
                 realtime_priority: int | None = None):
        self.plant = plant
        self.console = console
        self.scheduler = realtime(realtime_priority)
        """What the process asked of the scheduler (a KRC is hard real time; a stall of this process is not)."""
        self.cycle = cycle
        self.cycle_ms = round(cycle * 1000)
        self.reply_window = cycle if reply_window is None else reply_window
        if not 0 < self.reply_window <= cycle:
            raise ValueError("reply_window must be more than 0 and at most the RSI cycle")
        self.path_cycles = path_cycles
        self.approach_cycles = approach_cycles
        self.depart_cycles = depart_cycles
        self.rsi_timeout = rsi_timeout
        self.max_step_mm = max_step_mm
        self.limit_mm = limit_mm
        self.faults = faults or FaultPlan()
        self.front = SensorFrontEnd()
        self.netft = NetFTSensor(self.front, self.faults, port=netft_port, counts_per_force=counts_per_force,
                                 counts_per_torque=counts_per_torque)
        self.link = TimestampedSocket()
        self.sock = self.link.sock
        self.forger = TimestampedSocket()
        """A stranger on the console's host (the ``forge`` fault sends from it)."""
        self._sent_ipocs = _RecentSet()
        self._answered = _RecentSet()
        self._stop = threading.Event()
        self._ticker = Ticker(cycle)
        self.state = rf.STATE_IDLE
        self.stopped: str | None = None
        self.ipoc = 4_000_000
        self.delay = 0
        self.consecutive_late = 0
        self.connected = False
        self.korr = 0.0
        self.index = -1  # cycle of the pass, -1 outside one
        self.countdown = 0
        self.last_cmd = rf.CMD_NONE
        self.standoff: float | None = None
        self._held: bytes | None = None
        self.summary = {"searches": 0, "path_started_at": [], "passes": 0, "cycles": 0, "late_replies": 0, "replies": 0, "stale_replies": 0,
                        "late_by_old_window": 0, "double_replies": 0, "foreign_replies": 0, "jumps_sent": 0,
                        "forged_sent": 0, "forged_answered": 0, "departs": []}

    def endpoints(self) -> dict:
        return {"netft_port": self.netft.address[1], "rsi_source_port": self.sock.getsockname()[1],
                "forger_port": self.forger.sock.getsockname()[1],
                "console": f"{self.console[0]}:{self.console[1]}", "cycle_ms": self.cycle_ms,
                "kernel_timestamps": self.link.kernel_stamps, "scheduler": self.scheduler}

    def stop(self) -> None:
        self._stop.set()

    def serve(self) -> None:
        self._ticker.restart()
        while not self._stop.is_set():
            if self.stopped:
                self.netft.poll_requests()
                self.netft.publish(-1)
                self._ticker.sleep()
                continue
            self._cycle()
            self._ticker.sleep()

    def close(self) -> None:
        self.sock.close()
        self.forger.sock.close()
        self.netft.close()

    # -- one RSI cycle ------------------------------------------------------
    def _cycle(self) -> None:
        start = time.monotonic()
        j = self.index
        self.netft.poll_requests()
        on_path = self.state in rf.CORRECTING
        self.front.force = self.plant.sample() if on_path else 0.0
        self.netft.publish(j)
        corr = (0.0, 0.0, self.korr, 0.0, 0.0, 0.0)
        rob = rf.encode_rob(rf.Rob(self.ipoc, self.state, self.delay, corr))
        active = self.faults.active
        self.summary["forged_answered"] += len(self.forger.drain())
        if active("robot", "forge", j):
            forged = rf.Rob(self.ipoc, rf.STATE_DEPART, self.delay, (0.0, 0.0, 40.0, 0.0, 0.0, 0.0))
            self.forger.sock.sendto(rf.encode_rob(forged), self.console)
            self.summary["forged_sent"] += 1
        if active("robot", "jump", j):
            jumped = rf.Rob((self.ipoc + IPOC_JUMP_MS) % 2**32, self.state, self.delay, corr)
            self.sock.sendto(rf.encode_rob(jumped), self.console)
            self.summary["jumps_sent"] += 1
        self._sent_ipocs.add(self.ipoc)
        if not active("robot", "silence", j):
            if active("robot", "malformed", j):
                rob = rob[: len(rob) // 2]
            out = [rob]
            if active("robot", "duplicate", j):
                out.append(rob)
            if active("robot", "reorder", j) and self._held is None:
                self._held, out = rob, []
            elif self._held is not None:
                out.append(self._held)
                self._held = None
            for d in out:
                self.sock.sendto(d, self.console)
        sent_rt, sent = time.time_ns(), time.monotonic()
        sen, read = self._wait_reply(sent, sent_rt, ignore=active("robot", "late", j))
        self.summary["cycles"] += 1
        if self.connected and (sen is None or read > start + 0.9 * self.cycle):
            self.summary["late_by_old_window"] += 1
        if sen is None:
            if self.connected:
                self.delay += 1
                self.consecutive_late += 1
                self.summary["late_replies"] += 1
        else:
            self.connected = True
            self.consecutive_late = 0
            self._command(sen)
            if on_path:
                self._correct(sen.corr[2])
        if on_path:
            self.plant.apply(self.korr)
            self.index += 1
        self._advance()
        if self.consecutive_late > self.rsi_timeout:
            if self.state == rf.STATE_IDLE:
                self.connected, self.consecutive_late = False, 0  # wait for a sensor to answer again
            else:
                self._error_stop(f"{self.consecutive_late} late replies in a row (timeout {self.rsi_timeout})")
        self.ipoc = (self.ipoc + self.cycle_ms) % 2**32

    def _wait_reply(self, sent: float, sent_rt: int, ignore: bool) -> tuple[rf.Sen | None, float]:
        """This cycle's <Sen> if it arrived within the reply window of the <Rob> (and when it was read)."""
        deadline, deadline_rt = sent + self.reply_window, sent_rt + round(self.reply_window * 1e9)
        while True:
            remaining = deadline - time.monotonic()
            item = self.link.recv(remaining)  # past the deadline: what is queued (it may have arrived in time)
            if item is None:
                if remaining <= 0:
                    return None, time.monotonic()
                continue
            data, arrived_rt, read = item
            self.summary["replies"] += 1
            try:
                sen = rf.decode_sen(data)
            except FrameError:
                self.summary["stale_replies"] += 1
                continue
            self._check_reply(sen.ipoc)
            if sen.ipoc != self.ipoc or ignore or arrived_rt > deadline_rt:
                self.summary["stale_replies"] += 1
                continue
            return sen, read

    def _check_reply(self, ipoc: int) -> None:
        if ipoc not in self._sent_ipocs:
            self.summary["foreign_replies"] += 1
        elif ipoc in self._answered:
            self.summary["double_replies"] += 1
        else:
            self._answered.add(ipoc)

    def _command(self, sen: rf.Sen) -> None:
        cmd = sen.cmd
        if cmd == self.last_cmd:
            return
        self.last_cmd = cmd
        if cmd in (rf.CMD_START, rf.CMD_SEARCH) and self.state == rf.STATE_IDLE:
            if cmd == rf.CMD_SEARCH and not (sen.standoff is not None and 0 <= sen.standoff <= self.limit_mm):
                self._error_stop(f"CMD_SEARCH with standoff {sen.standoff!r} (0..{self.limit_mm} mm)")
                return
            self.standoff = sen.standoff if cmd == rf.CMD_SEARCH else None
            self.state, self.countdown = rf.STATE_APPROACH, self.approach_cycles
        elif cmd == rf.CMD_PATH and self.state == rf.STATE_HOLD:
            self.state = rf.STATE_PATH
            self.plant.held = False  # the path runs from this cycle on
            self.summary["path_started_at"].append(self.index)
        elif cmd == rf.CMD_DEPART and self.state in (rf.STATE_APPROACH, rf.STATE_PATH, rf.STATE_HOLD):
            self._begin_depart("command")

    def _correct(self, inc: float) -> None:
        if abs(inc) > self.max_step_mm:
            self._error_stop(f"correction {inc:.4f} mm in one cycle beyond {self.max_step_mm} mm")
            return
        if abs(self.korr + inc) > self.limit_mm:
            self._error_stop(f"total correction {self.korr + inc:.4f} mm beyond +-{self.limit_mm} mm")
            return
        self.korr += inc

    def _advance(self) -> None:
        if self.state == rf.STATE_APPROACH:
            self.countdown -= 1
            if self.countdown <= 0:
                if self.standoff is not None:  # a contact search: short of PSTART, the path held
                    self.plant.start_pass(-self.standoff, held=True)
                    self.state, self.korr, self.index = rf.STATE_HOLD, -self.standoff, 0
                    self.summary["searches"] += 1
                    emit("hold", standoff=self.standoff)
                else:
                    self.plant.start_pass()
                    self.state, self.korr, self.index = rf.STATE_PATH, 0.0, 0
                    emit("path")
        elif self.state == rf.STATE_PATH and self.plant.index >= self.path_cycles:
            self._begin_depart("end_of_path")
        elif self.state == rf.STATE_DEPART:
            self.countdown -= 1
            if self.countdown <= 0:
                self.state = rf.STATE_IDLE

    def _begin_depart(self, reason: str) -> None:
        self.summary["passes"] += 1
        self.summary["departs"].append(reason)
        emit("departed", reason=reason, cycles=max(self.index, 0), delay=self.delay)
        self.state, self.countdown, self.index = rf.STATE_DEPART, self.depart_cycles, -1

    def _error_stop(self, reason: str) -> None:
        self.stopped = reason
        emit("rsi_stopped", reason=reason, state=rf.STATE_NAMES.get(self.state, self.state))

    def final_summary(self) -> dict:
        return {**self.summary, "max_lateness_ms": round(self._ticker.max_lateness * 1e3, 3),
                "state": rf.STATE_NAMES.get(self.state, self.state), "stopped": self.stopped,
                "delay": self.delay, "korr": self.korr, "netft": self.netft.summary}


class NetFTEmulator:
    """A Net F/T alone, streaming a constant load at ``rate_hz``."""

    def __init__(self, force: float = 0.0, rate_hz: float = 1000.0, port: int = 0, faults: FaultPlan | None = None,
                 counts_per_force: float = nf.COUNTS_PER_FORCE, counts_per_torque: float = nf.COUNTS_PER_TORQUE):
        self.front = SensorFrontEnd()
        self.front.force = force
        self.netft = NetFTSensor(self.front, faults or FaultPlan(), port=port, counts_per_force=counts_per_force,
                                 counts_per_torque=counts_per_torque)
        self._ticker = Ticker(1.0 / rate_hz)
        self._stop = threading.Event()

    def endpoints(self) -> dict:
        return {"netft_port": self.netft.address[1]}

    def stop(self) -> None:
        self._stop.set()

    def serve(self) -> None:
        self._ticker.restart()
        while not self._stop.is_set():
            self.netft.poll_requests()
            self.netft.publish()
            self._ticker.sleep()

    def close(self) -> None:
        self.netft.close()

    def final_summary(self) -> dict:
        return self.netft.summary
