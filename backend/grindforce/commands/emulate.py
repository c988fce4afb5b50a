"""``grindforce emulate valii|rsi|netft``: a protocol emulator with the core's plant behind it.

The first line on stdout is JSON naming the endpoints (``{"event": "ready", ...}``);
later lines are events; on SIGINT or SIGTERM the emulator prints a summary
line and exits. Point the console's cell settings at the endpoints (README).
"""

from __future__ import annotations

import signal

from ..errors import CliError
from ._common import load_model

FAULT_HELP = ("inject a fault, LINK:KIND@CYCLE[:COUNT] (cycles of each pass; COUNT 0 = to the end), "
              "repeatable; see docs/hardware.md")


def register(sub):
    p = sub.add_parser("emulate", help="run a robot/sensor protocol emulator (VAL-II+Astek, RSI+Net F/T, Net F/T)",
                       description=__doc__)
    kinds = p.add_subparsers(dest="emulator", metavar="EMULATOR")
    kinds.required = True

    v = kinds.add_parser("valii", help="VAL-II ALTER robot and Astek FS6 sensor on two pseudo-terminals")
    _plant_args(v)
    v.add_argument("--mode", choices=["cumulative", "non_cumulative"], default="cumulative",
                   help="ALTER mode of the robot's program (default cumulative)")
    v.add_argument("--period", type=float, default=0.028, help="ALTER cycle, s (default 0.028)")
    v.add_argument("--reply-window", type=float, default=0.02,
                   help="how long the robot waits for each correction, s (default 0.02)")
    v.add_argument("--path-cycles", type=int, default=100_000, help="cycles from PSTART to PFINISH")
    v.add_argument("--counts-per-newton", type=float, default=10.0, help="sensor force scale (default 10)")
    v.add_argument("--realtime-priority", type=int, default=10, metavar="N",
                   help="run the emulated robot SCHED_FIFO at N if the OS allows, as a robot controller is hard "
                        "real time (default 10; 0 = normal scheduling)")
    v.set_defaults(func=run_valii)

    r = kinds.add_parser("rsi", help="KUKA RSI robot (UDP client) and ATI Net F/T sensor (UDP server) on loopback")
    _plant_args(r)
    r.add_argument("--console", required=True, metavar="HOST:PORT",
                   help="where the console's RSI responder listens (GRINDFORCE_CELL__ROBOT__LISTEN_PORT)")
    r.add_argument("--cycle", type=float, choices=[0.004, 0.012], default=0.004, help="RSI cycle, s (default 0.004)")
    r.add_argument("--period", type=float, default=None,
                   help="the console's force-loop tick, s (GRINDFORCE_CELL__ROBOT__PERIOD_S; default: the cycle, RSI "
                        "at its own rate, as the console's default): the spec's plant delay counts its ticks; 0.028: "
                        "a 28 ms loop whose corrections the console spreads over the cycles")
    r.add_argument("--netft-port", type=int, default=0, help="Net F/T UDP port (default: any free port, printed)")
    r.add_argument("--path-cycles", type=int, default=1_000_000, help="RSI cycles from PSTART to PFINISH")
    r.add_argument("--rsi-timeout", type=int, default=100,
                   help="late replies in a row that stop RSI during a pass (default 100)")
    r.add_argument("--realtime-priority", type=int, default=10, metavar="N",
                   help="run the emulated robot SCHED_FIFO at N if the OS allows, as a KRC is hard real time "
                        "(default 10; 0 = normal scheduling); the ready line says what was applied")
    r.set_defaults(func=run_rsi)

    n = kinds.add_parser("netft", help="an ATI Net F/T sensor alone, streaming a constant load")
    n.add_argument("--force", type=float, default=0.0, help="load on Fz, N (default 0)")
    n.add_argument("--rate-hz", type=float, default=1000.0, help="records per second (default 1000)")
    n.add_argument("--port", type=int, default=0, help="UDP port (default: any free port, printed)")
    n.add_argument("--fault", action="append", default=[], metavar="sensor:KIND@RECORD[:COUNT]", help=FAULT_HELP)
    n.set_defaults(func=run_netft)


def _plant_args(p):
    p.add_argument("--spec", metavar="SPEC.json",
                   help="a RunSpec whose plant and disturbance the emulated cell has (default: default plant, none)")
    p.add_argument("--fault", action="append", default=[], metavar="LINK:KIND@CYCLE[:COUNT]", help=FAULT_HELP)
    p.add_argument("--surface-offset", type=float, default=0.0, metavar="MM",
                   help="where the work's surface really is along tool z from the nominal one, mm (+ = lower, "
                        "farther away; - = higher: a direct start meets it early); for the contact search")


def _surface_offset(args) -> float:
    import math

    if not (math.isfinite(args.surface_offset) and abs(args.surface_offset) <= 100):
        raise CliError(f"--surface-offset must be within +-100 mm, got {args.surface_offset}")
    return args.surface_offset


def _spec(args):
    if not args.spec:
        return None
    from ..control.spec import RunSpec

    return load_model(RunSpec, args.spec)


def _faults(args, allowed):
    from ..emulators import FaultPlan

    try:
        return FaultPlan.parse(args.fault, allowed)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _serve(emulator, kind: str) -> int:
    from ..emulators import emit

    signal.signal(signal.SIGTERM, lambda *_: emulator.stop())
    emit("ready", emulator=kind, **emulator.endpoints())
    try:
        emulator.serve()
    except KeyboardInterrupt:
        pass
    finally:
        emit("summary", **emulator.final_summary())
        emulator.close()
    return 0


def run_valii(args) -> int:
    from ..emulators import PlantDriver
    from ..emulators.rsi_netft import realtime
    from ..emulators.valii_astek import FAULTS, ValiiAstekEmulator

    realtime(args.realtime_priority)
    try:
        plant = PlantDriver.from_spec(_spec(args), args.period, surface_offset=_surface_offset(args))
        emu = ValiiAstekEmulator(plant, mode=args.mode, period=args.period, reply_window=args.reply_window,
                                 path_cycles=args.path_cycles, faults=_faults(args, FAULTS),
                                 counts_per_newton=args.counts_per_newton)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return _serve(emu, "valii")


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise CliError(f"--console {text!r}: expected HOST:PORT") from None


def run_rsi(args) -> int:
    from ..emulators import PlantDriver
    from ..emulators.rsi_netft import FAULTS, RsiNetftEmulator

    try:
        period = args.cycle if args.period is None else args.period
        if not period >= args.cycle:
            raise ValueError(f"--period {period} must be at least one RSI cycle ({args.cycle} s)")
        plant = PlantDriver.from_spec(_spec(args), args.cycle, period / args.cycle,
                                      surface_offset=_surface_offset(args))
        emu = RsiNetftEmulator(plant, _address(args.console), cycle=args.cycle, path_cycles=args.path_cycles,
                               rsi_timeout=args.rsi_timeout, faults=_faults(args, FAULTS), netft_port=args.netft_port,
                               realtime_priority=args.realtime_priority)
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    return _serve(emu, "rsi")


def run_netft(args) -> int:
    from ..emulators.rsi_netft import FAULTS, NetFTEmulator

    if not args.rate_hz > 0:
        raise CliError("--rate-hz must be > 0")
    try:
        emu = NetFTEmulator(args.force, args.rate_hz, args.port, faults=_faults(args, {"sensor": FAULTS["sensor"]}))
    except OSError as exc:
        raise CliError(str(exc)) from None
    return _serve(emu, "netft")
