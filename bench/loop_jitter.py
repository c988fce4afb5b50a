"""Tick lateness of the real-time loop worker: p50, p99, max and overruns (printed, never asserted).

Runs one real-time pass of ``--duration`` seconds through :class:`grindforce.loop.LoopSupervisor`
(the worker process, its deadline clock, the simulated cell, the nonlinear law and
the safety supervisor: the product's real loop) and reports every tick's lateness
(how long after its 28 ms deadline the tick started). As a baseline, the same
statistics of a naive loop in this process (``time.sleep`` to the next deadline,
no spin, default scheduling) over the same grid are printed first, and the
worker's figures as ratios to it.

``--burn N`` runs N CPU-burning processes (``while True: pass``) beside both.

``--journal`` runs the pass four times, without, with, with and without the sample
journal (:mod:`grindforce.loop.journal`, in a temporary directory; the ABBA order cancels
a load that drifts), and prints the pooled passes with the journal against those
without: the journal is written by the worker's sender thread, so the tick's lateness
should not change.

``--period T`` runs the simulated cell at T s (default 0.028; 0.004 for an RSI-like cell): the
worker's deadline clock keeps it, the pass lasts ``--duration`` whatever T, and an overrun is a
tick later than half a period (SafetyLimits.overrun_ms, 14 ms at 28 ms, 2 ms at 4 ms).

Targets on a 2-core machine: p99 <= 0.5 ms, max <= 2 ms at 28 ms; p99 <= 0.2 ms, max <= 1 ms
at 4 ms (issue 15); no overrun.

Usage::

    PYTHONPATH=backend python bench/loop_jitter.py --duration 30
    PYTHONPATH=backend python bench/loop_jitter.py --duration 30 --burn
    PYTHONPATH=backend python bench/loop_jitter.py --duration 30 --burn --priority none
    PYTHONPATH=backend python bench/loop_jitter.py --duration 30 --journal
    PYTHONPATH=backend python bench/loop_jitter.py --duration 60 --period 0.004
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import tempfile
import time

import numpy as np

from grindforce.cell.simulated import SimulatedCell, SimulatedCellOptions
from grindforce.control import units
from grindforce.control.spec import RunSpec
from grindforce.loop import LoopSupervisor, SafetyLimits
from grindforce.loop.clock import DEFAULT_SPIN_NS

TARGET_P99_MS = 0.5
TARGET_MAX_MS = 2.0
TARGET_FAST = {0.004: (0.2, 1.0)}
"""period s -> (p99, max) ms targets of a faster cell (issue 15: RSI's 4 ms)."""


def burn() -> None:
    while True:
        pass


def summary(lateness_ms: np.ndarray, overrun_ms: float) -> dict:
    a = np.asarray(lateness_ms, dtype=float)
    p50, p99 = np.percentile(a, [50, 99])
    return {"ticks": a.size, "p50": p50, "p99": p99, "max": a.max(), "over_0.5": int(np.sum(a > 0.5)),
            "over_1": int(np.sum(a > 1.0)), "worst": np.sort(a)[-5:][::-1].round(3).tolist(), "over_2": int(np.sum(a > 2.0)), "overruns": int(np.sum(a > overrun_ms))}


def steal_s() -> float | None:
    """The host's steal time of every virtual CPU so far, s (/proc/stat, in USER_HZ ticks; None: not Linux)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def causes_line(lateness: dict, steal: float | None) -> str:
    """Why the late ticks were late (the worker's deadline clock attributes every tick over 0.5 ms)."""
    c = lateness.get("late_causes") or {}
    return (f"{'':<28} ticks > 0.5 ms late by cause: wait begun late {c.get('entered_late')}, sleep ended after the "
            f"deadline {c.get('overslept')}, CPU lost while spinning {c.get('stalled_spinning')}; worst oversleep "
            f"{lateness.get('max_oversleep_ms', float('nan')):.3f} ms (spin margin "
            f"{DEFAULT_SPIN_NS * 1e-6:g} ms), longest gap in a spin {lateness.get('max_spin_gap_ms', float('nan')):.3f} ms; host steal "
            f"during the pass {'n/a' if steal is None else f'{steal * 1e3:.0f} ms'}")


def naive_baseline(seconds: float, period_s: float = units.SAMPLE_PERIOD) -> np.ndarray:
    """Lateness, ms, of a plain sleep-to-the-deadline loop in this process."""
    period = int(round(period_s * 1e9))
    n = max(1, int(seconds / period_s))
    late = np.empty(n)
    deadline = time.perf_counter_ns() + period
    for k in range(n):
        remaining = deadline - time.perf_counter_ns()
        if remaining > 0:
            time.sleep(remaining * 1e-9)
        late[k] = (time.perf_counter_ns() - deadline) * 1e-6
        deadline += period
    return late


def line(name: str, s: dict, base: dict | None = None) -> str:
    out = (f"{name:<28} ticks {s['ticks']:6d}  p50 {s['p50']:7.3f} ms  p99 {s['p99']:7.3f} ms  "
           f"max {s['max']:7.3f} ms  >0.5ms {s['over_0.5']:5d}  >1ms {s['over_1']:4d}  >2ms {s['over_2']:4d}  overruns {s['overruns']}")
    out += f"\n{'':<28} the 5 latest ticks, ms: {s['worst']}"
    if base is not None:
        out += (f"\n{'':<28} vs baseline: p50 x{s['p50'] / base['p50']:.3g}  p99 x{s['p99'] / base['p99']:.3g}  "
                f"max x{s['max'] / base['max']:.3g}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="s of real-time loop (default 60)")
    ap.add_argument("--burn", type=int, nargs="?", const=1, default=0, metavar="N",
                    help="run N CPU-burning processes beside the loop (default 1 with the flag)")
    ap.add_argument("--baseline", type=float, default=5.0, help="s of the naive baseline loop (0: skip)")
    ap.add_argument("--priority", default="10", help="SCHED_FIFO priority of the worker, or 'none'")
    ap.add_argument("--cpu", type=int, default=None, help="pin the worker to this CPU")
    ap.add_argument("--no-pm-qos", action="store_true", help="do not hold /dev/cpu_dma_latency at 0")
    ap.add_argument("--journal", action="store_true", help="also run the pass with the sample journal on, and compare")
    ap.add_argument("--period", type=float, default=units.SAMPLE_PERIOD,
                    help="the simulated cell's tick, s (default 0.028; 0.004: RSI-like)")
    args = ap.parse_args()
    priority = None if args.priority == "none" else int(args.priority)
    period = args.period
    limits = SafetyLimits(overrun_ms=min(SafetyLimits().overrun_ms, period * 1e3 / 2))
    target_p99, target_max = TARGET_FAST.get(period, (TARGET_P99_MS, TARGET_MAX_MS))
    factory = SimulatedCell.factory(SimulatedCellOptions(period_s=period))
    ticks = int(args.duration / units.SAMPLE_PERIOD)  # a profile's ticks count 28 ms: the same duration at any T
    spec = RunSpec.model_validate({
        "name": "jitter benchmark",
        "plant": {"noise_std": 0.2, "seed": 1},
        "law": {"kind": "nonlinear", "gain": 0.14},
        "profile": {"kind": "constant", "value": 10.0, "ticks": ticks},
        "disturbance": {"kind": "ramp", "grade": -5, "end": 50.0},
    })
    print(f"cpus {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} (the machine is shared: other "
          f"processes may run), burners {args.burn}, worker priority {args.priority}, cpu {args.cpu}, "
          f"pm_qos {not args.no_pm_qos}, period {period * 1e3:g} ms, overrun above {limits.overrun_ms:g} ms")
    ctx = multiprocessing.get_context("spawn")
    burners = [ctx.Process(target=burn, daemon=True) for _ in range(args.burn)]
    for p in burners:
        p.start()
    try:
        time.sleep(0.5 if burners else 0.0)
        base = None
        if args.baseline > 0:
            base = summary(naive_baseline(args.baseline, period), limits.overrun_ms)
            print(line("naive sleep loop (baseline)", base))
        def one_pass(journal_dir=None):
            with LoopSupervisor(clock="realtime", cell_factory=factory, priority=priority, cpu=args.cpu,
                                pm_qos=not args.no_pm_qos, journal_dir=journal_dir) as sup:
                return sup.hello.get("sched"), sup.run_pass(spec, limits, timeout=args.duration + 60.0, run_id="1")

        steal0 = steal_s()
        sched, record = one_pass()
        steal1 = steal_s()
        lat = record["samples"]["lateness_ms"]
        s = summary(lat, limits.overrun_ms)
        print(line("loop worker", s, base))
        print(causes_line(record["lateness"], None if steal0 is None or steal1 is None else steal1 - steal0))
        if args.journal:
            pooled: dict[bool, list] = {False: [lat], True: []}
            with tempfile.TemporaryDirectory() as tmp:
                for on in (True, True, False):  # after the first pass without: ABBA
                    _, rec = one_pass(tmp if on else None)
                    pooled[on].append(rec["samples"]["lateness_ms"])
                    print(line(f"  pass {'with' if on else 'without'} journal", summary(pooled[on][-1],
                                                                                    limits.overrun_ms)))
                size = os.path.getsize(os.path.join(tmp, "run-1.journal"))
            off = summary(np.concatenate(pooled[False]), limits.overrun_ms)
            on_ = summary(np.concatenate(pooled[True]), limits.overrun_ms)
            print(line("pooled without journal", off))
            print(line("pooled with journal", on_, off).replace("vs baseline", "vs without"))
            print(f"journal: {record['rows']} rows, {size / 1024:.0f} KiB ({size / record['rows']:.0f} B a row)")
        print(f"worker scheduling: {sched}; pass {record['state']} at {record.get('period_s', period) * 1e3:g} ms, "
              f"missed ticks {record['lateness']['missed']}")
        ok = s["p99"] <= target_p99 and s["max"] <= target_max and s["overruns"] == 0
        print(f"targets p99 <= {target_p99} ms, max <= {target_max} ms, no overrun: {'met' if ok else 'NOT met'}")
    finally:
        for p in burners:
            p.terminate()
            p.join(2.0)


if __name__ == "__main__":
    main()
