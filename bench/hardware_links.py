"""Hardware links against their emulators: tick lateness, late replies, RSI reply latency.

    PYTHONPATH=backend python bench/hardware_links.py [--ticks 300]

Runs one pass per pairing (VAL-II + Astek over ptys, RSI + Net F/T over UDP) through the
loop's PassRunner, each emulator in its own process, and prints figures; nothing is asserted.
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

from grindforce.cell.factory import make_cell
from grindforce.control.simulate import simulate
from grindforce.control.spec import RunSpec
from grindforce.loop.runner import PassRunner

BACKEND = Path(__file__).resolve().parents[1] / "backend"


def emulator(*args):
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    proc = subprocess.Popen([sys.executable, "-m", "grindforce.cli", "emulate", *args], stdout=subprocess.PIPE,
                            text=True, env=env)
    return proc, json.loads(proc.stdout.readline())


def finish(proc):
    proc.send_signal(signal.SIGINT)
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
    sim = simulate(spec).y
    lat = rec["lateness"]
    print(f"{name}: state {rec['state']}, {y.size} ticks in {wall:.2f} s "
          f"(ratio to {spec.ticks} x 28 ms: {wall / (spec.ticks * 0.028):.3f})")
    print(f"  tick lateness p50 {lat.get('p50_ms')} ms, p99 {lat.get('p99_ms')} ms, max {lat.get('max_ms')} ms")
    print(f"  late replies {h.late_replies}, robot cycle rate {h.cycle_rate_hz:.2f} Hz, dropped {h.dropped_samples}")
    if "max_reply_latency_us" in h.detail:
        print(f"  RSI responder worst reply latency {h.detail['max_reply_latency_us']:.0f} us")
    print(f"  max |y - y_simulate| {np.max(np.abs(y - sim[: y.size])):.3g} N")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=300)
    args = ap.parse_args()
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
                               "--netft-port", str(netft_port))
        run("RSI + Net F/T", {"kind": "rsi_netft",
                              "robot": {"listen_host": "127.0.0.1", "listen_port": rsi_port, "max_late_replies": 1000},
                              "sensor": {"host": "127.0.0.1", "port": netft_port}}, rsi_spec)
        print("  emulator:", {k: v for k, v in finish(proc).items() if k in ("late_replies", "replies")})


if __name__ == "__main__":
    main()
