"""``grindforce loop SPEC.json``: one pass through the loop worker process.

Unlike ``simulate``, this runs the product's real loop: the worker process, its
clock (28 ms deadlines, or back to back with ``--free-running``), the pass state
machine, the safety supervisor and the simulated cell. Exit code 0 when the pass
ends COMPLETE, 1 when it ends ABORTED or FAULTED (the fault is printed).
"""

from __future__ import annotations

import json
import sys

from ..errors import CliError
from ._common import load_model


def register(sub):
    p = sub.add_parser(
        "loop",
        help="run one pass through the loop worker (real-time or free-running)",
        description="Run one pass of a RunSpec through the loop worker process: the simulated cell, "
                    "the deadline clock, the pass state machine and the safety supervisor.",
    )
    p.add_argument("spec", help="RunSpec JSON file, or - for stdin")
    p.add_argument("--free-running", action="store_true", help="ticks back to back instead of every 28 ms")
    p.add_argument("--limits", metavar="LIMITS.json", help="SafetyLimits JSON (default: 45 N cap, ...)")
    p.add_argument("--json", action="store_true", help="print the whole run record with its sample arrays")
    p.add_argument("--timeout", type=float, default=None, help="s to wait for the pass (default: its length + 30 s)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..control.spec import RunSpec
    from ..loop import LoopError, LoopSupervisor, SafetyLimits
    from ..loop.supervisor import nan_to_none

    spec = load_model(RunSpec, args.spec)
    limits = load_model(SafetyLimits, args.limits) if args.limits else SafetyLimits()
    clock = "free" if args.free_running else "realtime"
    if clock == "realtime":
        print(f"grindforce loop: real-time pass of {spec.ticks} ticks ({spec.ticks * 0.028:.1f} s)...",
              file=sys.stderr)
    sup = LoopSupervisor(clock=clock)
    try:
        sup.start()
        record = sup.run_pass(spec, limits, timeout=args.timeout)
    except LoopError as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt:
        sup.abort()
        raise
    finally:
        sup.shutdown()
    samples = record.pop("samples")
    if args.json:
        out = dict(record)
        out["samples"] = {k: v.tolist() for k, v in samples.items()}
        json.dump(nan_to_none(out), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        summary = {k: record[k] for k in ("run_id", "state", "fault", "aborted", "clock", "ticks",
                                          "force_control_ticks", "rows", "metrics", "lateness", "retract",
                                          "duration_s")}
        summary["sched"] = sup.hello.get("sched")
        json.dump(nan_to_none(summary), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    return 0 if record["state"] == "COMPLETE" else 1
