"""Hardware links against their emulators: tick lateness, late replies, RSI reply latency, RSI trips.

    PYTHONPATH=backend python bench/hardware_links.py [--ticks 300] [--rsi-passes 10] [--rsi-seconds 60]

Runs one pass per pairing (VAL-II + Astek over ptys, RSI + Net F/T over UDP) through the
loop's PassRunner, each emulator in its own process, and prints figures; nothing is asserted.

Then the RSI figures of issue 10: ``--rsi-passes`` healthy passes of ``--rsi-seconds`` each on
one emulator with the product's default RSI settings and safety limits (only the addresses
set: RSI at its own rate, a tick every 4 ms cycle; ``--rsi-period 0.028`` for the thesis' 28 ms loop
spread over the cycles; at its own rate each pass starts with a contact search, as a direct start's
first deflection in one cycle is refused), printing the trips; the late replies as the robot counts them (a reply that has not
reached the robot before its next cycle, by the kernel's arrival stamp) beside the baseline in
the same run, the emulator's former rule (replies this process had not read 0.9 cycle after the
cycle began); and one pass with forged datagrams (a ``<Rob>`` from a stranger socket, IPOC jumps
from the robot's own socket), printing how many of them were answered (must be 0).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from grindforce.cell.config import RsiConfig
from grindforce.cell.factory import make_cell
from grindforce.control.simulate import simulate
from grindforce.control.spec import RunSpec
from grindforce.loop.runner import PassRunner
from grindforce.loop.safety import SafetyLimits
from grindforce.loop.worker import tune_process

BACKEND = Path(__file__).resolve().parents[1] / "backend"


def emulator(*args):
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    proc = subprocess.Popen([sys.executable, "-m", "grindforce.cli", "emulate", *args], stdout=subprocess.PIPE,
                            text=True, env=env)
    return proc, json.loads(proc.stdout.readline())


def finish(proc):
    proc.send_signal(signal.SIGTERM)  # not SIGINT: a background job starts with SIGINT ignored
    out, _ = proc.communicate(timeout=10)
    return json.loads(out.splitlines()[-1])


def free_ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def run(name, cfg, spec):
    cells = []
    runner = PassRunner(cell_factory=lambda s: cells.append(make_cell(cfg, s)) or cells[-1])
    runner.arm(spec)
    t0 = time.perf_counter()
    runner.start_pass()
    wall = time.perf_counter() - t0
    rec, h = runner.record, cells[-1].health()
    a = runner.samples()
    y = a["y"][a["state"] == "FORCE_CONTROL"]
    period = rec["period_s"]
    sim = simulate(spec.at_period(period)).y
    lat = rec["lateness"]
    print(f"{name}: state {rec['state']}, {y.size} ticks of {period * 1000:g} ms in {wall:.2f} s "
          f"(ratio to {sim.size} x {period * 1000:g} ms: {wall / (sim.size * period):.3f})")
    print(f"  tick lateness p50 {lat.get('p50_ms')} ms, p99 {lat.get('p99_ms')} ms, max {lat.get('max_ms')} ms")
    print(f"  late replies {h.late_replies}, robot cycle rate {h.cycle_rate_hz:.2f} Hz, dropped {h.dropped_samples}")
    if "max_reply_latency_us" in h.detail:
        print(f"  RSI responder worst reply latency {h.detail['max_reply_latency_us']:.0f} us")
    print(f"  max |y - y_simulate| {np.max(np.abs(y - sim[: y.size])):.3g} N")


def rsi_cell(ready, rsi_port, netft_port, **robot):
    """The product's default RSI + Net F/T settings; only the addresses are the emulator's."""
    return {"kind": "rsi_netft",
            "robot": {"listen_host": "127.0.0.1", "listen_port": rsi_port, "robot_host": "127.0.0.1",
                      "robot_port": ready["rsi_source_port"], **robot},
            "sensor": {"host": "127.0.0.1", "port": netft_port}}


RESPONDER = {}
"""Overrides of the responder's settings (--responder-priority 0: normal scheduling, the comparison)."""


SEARCH = SafetyLimits(contact_uncertainty=2.0)
"""At RSI's own rate a pass starts with a contact search and soft landing (a direct start's first deflection,
about 4 mm, would go in one 4 ms cycle and is refused); the rest are the default limits."""


def rsi_trips(path: Path, seconds: float, passes: int, cycle: float = 0.004, period: float | None = None):
    """``passes`` fault-free passes of ``seconds`` each on one emulator, default settings: trips and late replies.

    ``period`` None: the default, RSI at its own rate (every cycle a tick, a contact search first); 0.028: the
    thesis' loop, each tick spread over its cycles (a direct start)."""
    ticks = max(10, round(seconds / 0.028))
    spec = thesis_spec(ticks)
    path.write_text(spec.model_dump_json())
    rsi_port, netft_port = free_ports(2)
    extra = [] if period is None else ["--period", str(period)]
    proc, ready = emulator("rsi", "--spec", str(path), "--console", f"127.0.0.1:{rsi_port}",
                           "--netft-port", str(netft_port), "--cycle", str(cycle), *extra)
    tick = cycle if period is None else period
    limits = SEARCH if period is None else None
    mode = ("RSI at its own rate, a contact search first" if period is None else
            f"a {period * 1000:g} ms loop spread over the cycles, a direct start")
    print(f"RSI healthy passes: {passes} x {ticks * 0.028:.1f} s ({round(ticks * 0.028 / tick)} ticks of "
          f"{tick * 1000:g} ms: {mode}), RSI cycle {cycle * 1000:g} ms, "
          f"default settings and safety limits; kernel arrival stamps: {ready.get('kernel_timestamps')}; "
          f"emulator {ready.get('scheduler')}")
    d = RsiConfig()
    print(f"  trips on: > {d.max_late_in_row} late replies in a row (robot stops RSI at {d.robot_timeout_cycles}), "
          f"> {d.max_late_in_window} within {d.late_window_cycles} cycles, no <Rob> for {d.stall_timeout_s * 1000:g} ms")
    trips = 0
    for i in range(passes):
        cells = []
        cfg = rsi_cell(ready, rsi_port, netft_port, cycle_s=cycle, **({} if period is None else {"period_s": period}),
                       **RESPONDER)
        runner = PassRunner(cell_factory=lambda s, cells=cells, cfg=cfg: cells.append(make_cell(cfg, s)) or cells[-1])
        armed = runner.arm(spec, limits)
        if not armed.ok:
            print(f"  pass {i + 1}: not armed: {armed.message}")
            trips += 1
            continue
        runner.start_pass()
        rec, h = runner.record, cells[-1].health()
        tripped = rec["state"] != "COMPLETE"
        trips += tripped
        fault = f", fault: {rec['fault']['message']}" if tripped else ""
        print(f"  pass {i + 1}: {rec['state']}, late replies {h.late_replies} (in a row at most "
              f"{h.detail['max_late_in_row']}, in a window at most {h.detail['max_late_in_window']}), worst reply {h.detail['max_reply_latency_us'] / 1000:.2f} ms, "
              f"lost cycles {h.detail['rob_lost_cycles']}, tick lateness p99 {rec['lateness'].get('p99_ms')} ms, "
              f"retract confirmed {rec['retract']['depart_error'] is None}, responder "
              f"{h.detail['responder_scheduler']}{fault}")
    summary = finish(proc)
    old_total = summary["late_by_old_window"]
    print(f"  trips in {passes} healthy passes: {trips}")
    print(f"  late replies (robot's deadline, reply before the next <Rob>): {summary['late_replies']} of "
          f"{summary['cycles']} cycles; baseline, the former rule (not read by the emulator within 0.9 cycle): "
          f"{old_total}")
    print(f"  console never answered twice / an unknown IPOC: double {summary['double_replies']}, "
          f"foreign {summary['foreign_replies']}; emulator's worst wake-up lateness {summary['max_lateness_ms']} ms")
    return trips


def rsi_forged(path: Path, forged: int = 20, jumps: int = 20):
    """One pass with forged <Rob>s from a stranger socket and IPOC jumps from the robot's: answered (0).

    On the 28 ms loop (a direct start from 5 N); the responder's filter is the same at any period."""
    spec = thesis_spec(150)
    path.write_text(spec.model_dump_json())
    rsi_port, netft_port = free_ports(2)
    specs = [f"robot:forge@{40 + 40 * i}" for i in range(forged)] + [f"robot:jump@{60 + 40 * i}" for i in range(jumps)]
    args = [a for f in specs for a in ("--fault", f)]
    cycles_needed = 60 + 40 * max(forged, jumps)
    spec = thesis_spec(max(150, cycles_needed // 7 + 10))
    path.write_text(spec.model_dump_json())
    proc, ready = emulator("rsi", "--spec", str(path), "--console", f"127.0.0.1:{rsi_port}",
                           "--netft-port", str(netft_port), "--period", "0.028", *args)
    results = {}
    for label, robot in (("robot_port configured", {}), ("robot_port latched (None)", {"robot_port": None})):
        cells = []
        cfg = rsi_cell(ready, rsi_port, netft_port, period_s=0.028, **robot)
        runner = PassRunner(cell_factory=lambda s, cells=cells, cfg=cfg: cells.append(make_cell(cfg, s)) or cells[-1])
        runner.arm(spec)
        runner.start_pass()
        d = cells[-1].health().detail
        fault = runner.record["fault"]
        results[label] = (runner.record["state"] + (f" ({fault['message']})" if fault else ""),
                          d["rob_strangers"], d["rob_ipoc_jumps"])
    summary = finish(proc)
    print(f"RSI forged datagrams: 2 passes, each with {forged} forged <Rob> (stranger socket, the cycle's IPOC, "
          f"state depart) and {jumps} IPOC jumps (+{10**6} ms, robot's socket)")
    for label, (state, strangers, jumped) in results.items():
        print(f"  {label}: pass {state}, counted strangers {strangers}, IPOC jumps {jumped}")
    print(f"  forged datagrams answered: {summary['forged_answered']} of {summary['forged_sent']}; "
          f"IPOC jumps answered: {summary['foreign_replies']} of {summary['jumps_sent']}")


def thesis_spec(ticks):
    return RunSpec.model_validate({
        "delay": 5,
        "plant": {"compliance": {"preset": "thesis-a0.011-b0.17"}},
        "model": {"preset": "thesis-a0.011-b0.17"},
        "law": {"kind": "nonlinear", "gain": 0.14},
        "profile": {"kind": "sinusoid", "amplitude": 5.0, "offset": 5.0, "frequency": 0.27902, "ticks": ticks},
        "disturbance": {"kind": "ramp", "grade": -5},
    })


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--rsi-passes", type=int, default=10, help="healthy RSI passes (0: skip)")
    ap.add_argument("--rsi-seconds", type=float, default=60.0, help="length of each healthy RSI pass, s")
    ap.add_argument("--only-rsi", action="store_true", help="skip the one-pass-per-pairing figures")
    ap.add_argument("--priority", type=int, default=10,
                    help="SCHED_FIFO priority of this process (the loop thread), as the loop worker's real-time "
                         "option would give it on a cell (0: normal scheduling)")
    ap.add_argument("--rsi-period", type=float, default=None,
                    help="the healthy passes' loop tick, s (default: RSI at its own rate; 0.028: spread)")
    ap.add_argument("--responder-priority", type=int, default=None,
                    help="the RSI responder's SCHED_FIFO priority (default: the setting's default; 0: normal)")
    args = ap.parse_args()
    if args.responder_priority is not None:
        RESPONDER["responder_priority"] = args.responder_priority or None
    if args.priority:
        applied = tune_process(args.priority, None)
        print(f"loop thread (this process): {applied.get('policy')} {applied.get('fifo_error', '')}".rstrip())
    if args.rsi_passes:
        with tempfile.TemporaryDirectory() as tmp:
            rsi_forged(Path(tmp) / "forged.json")
            rsi_trips(Path(tmp) / "healthy.json", args.rsi_seconds, args.rsi_passes, period=args.rsi_period)
    if args.only_rsi:
        return
    spec = RunSpec.model_validate({
        "plant": {"quantize_counts": True, "sensor_resolution": 0.1},
        "law": {"kind": "nonlinear", "gain": 0.14},
        "profile": {"kind": "sinusoid", "amplitude": 5.0, "offset": 5.0, "frequency": 0.27902, "ticks": args.ticks},
        "disturbance": {"kind": "ramp", "grade": -5},
    })
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "spec.json"
        path.write_text(spec.model_dump_json())
        proc, ready = emulator("valii", "--spec", str(path))
        run("VAL-II + Astek", {"kind": "valii_astek", "robot": {"port": ready["robot_port"], "max_late_cycles": 1000},
                               "sensor": {"port": ready["sensor_port"]}}, spec)
        print("  emulator:", {k: v for k, v in finish(proc).items() if k in ("late_cycles", "replies")})
        rsi_spec = spec.model_copy(update={"plant": spec.plant.model_copy(update={"quantize_counts": False,
                                                                                   "sensor_resolution": 0.0})})
        path.write_text(rsi_spec.model_dump_json())
        rsi_port, netft_port = free_ports(2)
        proc, ready = emulator("rsi", "--spec", str(path), "--console", f"127.0.0.1:{rsi_port}",
                               "--netft-port", str(netft_port), "--period", "0.028")
        run("RSI + Net F/T (28 ms loop spread over the 4 ms cycles: the spec's direct start)",
            rsi_cell(ready, rsi_port, netft_port, max_late_replies=1000, max_late_in_row=50, period_s=0.028), rsi_spec)
        print("  emulator:", {k: v for k, v in finish(proc).items()
                              if k in ("late_replies", "late_by_old_window", "replies")})


if __name__ == "__main__":
    main()
