"""Contact search and soft landing against today's direct start (issue 17): prints figures, asserts nothing.

    PYTHONPATH=backend python bench/contact.py [--force 10] [--uncertainty 6] [--speed 5] [--hardware-step 1]

For each simulated cell and each surface offset from -5 to +5 mm (- = higher than planned), one
pass with the thesis' direct start (APPROACH to PSTART, eq. 47/69's open-loop start: the baseline)
and one with the contact search and soft landing (grindforce.loop.contact), in this process, on the
free-running clock (the arrays are the cell's ticks). A constant profile of ``--force`` N.

Printed per offset and start: the outcome, the peak true contact force before the retract and
its excess over the first profile value (the target: <= +2 N), whether contact was lost after the
first touch (a bounce), the time to contact (first true force >= the contact threshold) and the
time until the force is within 1 N of the first value, both from the end of the approach.

Then the same on the emulated hardware cells, each pass through the cell's driver against its
emulator in its own process (``grindforce emulate valii|rsi --surface-offset``): VAL-II ALTER +
Astek over ptys and KUKA RSI (4 ms) + Net F/T over UDP, the thesis' plant (a 0.011/count,
b 0.17 dN/count, 5 ticks) behind both (the RSI emulator runs several robot cycles a tick, which
the measured cell's servo and filter cannot). Hardware gives no true force: the peak and the
times are the sensor's (Astek whole 0.1 N, Net F/T 1e-6 N; no noise). ``--hardware-step``
spaces the offsets (1 mm: 11 offsets x 2 starts x 2 cells, a few minutes); 0 skips them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from grindforce.cell.simulated import SimulatedCell, SimulatedCellOptions
from grindforce.control.spec import RunSpec
from grindforce.loop import PassRunner, SafetyLimits

CELLS = {
    "measured cell (noise 0.2 N, servo, sensor filter)": {"preset": "measured-cell", "seed": 3},
    "thesis ideal plant (a0.011 b0.17, 4 ticks)": {"preset": "thesis-ideal", "seed": 3},
}
T = 0.028


def one(plant, force, offset, limits):
    spec = RunSpec.model_validate({"plant": plant, "law": {"kind": "nonlinear", "gain": 0.14},
                                   "profile": {"kind": "constant", "value": force, "ticks": 200}})
    runner = PassRunner(cell_factory=SimulatedCell.factory(SimulatedCellOptions(surface_offset=offset)))
    res = runner.arm(spec, limits)
    if not res.ok:
        return {"state": f"refused: {res.reason}"}
    runner.start_pass()
    return figures(runner.record, runner.samples(), "force", force, limits)


def figures(rec, a, channel, force, limits):
    """The outcome and contact figures of one pass from its rows (``channel``: true "force" or measured "y")."""
    on = a["state"] != "DEPART"
    f = a[channel][on]
    out = {"state": rec["state"] if rec["fault"] is None else f"{rec['state']} ({rec['fault']['cause']})"}
    if not f.size or not np.any(f > 0):
        return out
    first = int(np.argmax(f > 0))
    touch = int(np.argmax(f >= limits.contact_threshold)) if np.any(f >= limits.contact_threshold) else None
    near = np.nonzero(np.abs(f - force) <= 1.0)[0]
    period = rec.get("period_s") or T
    out.update(peak=float(f.max()), excess=float(f.max()) - force, lost=bool(np.any(f[first:] <= 0)),
               t_contact=None if touch is None else touch * period,
               t_near=float(near[0]) * period if near.size else None)
    return out


def fmt(x, spec="{:6.2f}"):
    return "   -  " if x is None else spec.format(x)


HARDWARE_SPEC = {"delay": 5, "plant": {"compliance": {"preset": "thesis-a0.011-b0.17"}},
                 "model": {"preset": "thesis-a0.011-b0.17"}, "law": {"kind": "nonlinear", "gain": 0.14}}
LOOSE = {"stale_ticks": 50, "overrun_ms": 1000.0, "max_consecutive_overruns": 1000}
"""The loop's timing checks relaxed as in tests/cell (the emulators share a loaded machine); the force cap stays."""


def one_emulated(kind, force, offset, limits, tmp):
    """One pass on an emulated hardware cell (its own emulator process) through the driver."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.cell.hil_harness import Emulator, Pass, free_udp_ports

    spec = RunSpec.model_validate({**HARDWARE_SPEC, "profile": {"kind": "constant", "value": force, "ticks": 60}})
    path = Path(tmp) / "spec.json"
    path.write_text(spec.model_dump_json())
    common = ["--spec", str(path), "--surface-offset", str(offset)]
    if kind == "valii":
        emu = Emulator(["valii", *common])
        cell = {"kind": "valii_astek",
                "robot": {"port": emu.ready["robot_port"], "max_late_cycles": 100, "request_timeout_s": 0.5},
                "sensor": {"port": emu.ready["sensor_port"], "max_stale_samples": 20, "sample_timeout_s": 0.015}}
    else:  # "rsi": at its own rate (the default, a tick every 4 ms cycle); "rsi-28": the thesis' 28 ms loop, spread
        period = {"rsi": [], "rsi-28": ["--period", "0.028"]}[kind]
        rsi_port, netft_port = free_udp_ports(2)
        emu = Emulator(["rsi", *common, "--console", f"127.0.0.1:{rsi_port}", "--netft-port", str(netft_port),
                        *period])
        cell = {"kind": "rsi_netft",
                "robot": {"listen_host": "127.0.0.1", "listen_port": rsi_port, "robot_host": "127.0.0.1",
                          "robot_port": emu.ready["rsi_source_port"], "start_timeout_s": 5, "depart_timeout_s": 1.5,
                          "max_late_in_row": 50, "max_late_in_window": 900, "stall_timeout_s": 0.5,
                          **({"period_s": 0.028} if period else {})},
                "sensor": {"host": "127.0.0.1", "port": netft_port, "max_stale_samples": 20}}
    try:
        p = Pass(cell, spec, {**LOOSE, **limits.model_dump(exclude_defaults=True)})
    finally:
        emu.finish()
    if not p.armed.ok:
        return {"state": f"refused: {p.armed.reason}"}
    return figures(p.record, p.samples, "y", force, limits)


def table(title, rows_of, offsets, direct, soft):
    print(f"\n{title}")
    print(f"{'offset mm':>9} {'start':>7} {'outcome':>24} {'peak N':>7} {'excess':>7} {'bounce':>6} "
          f"{'contact s':>9} {'within 1 N s':>12}")
    worst = {"direct": -np.inf, "soft": -np.inf}
    for off in offsets:
        for label, limits in (("direct", direct), ("soft", soft)):
            r = rows_of(float(off), limits)
            if "excess" in r:
                worst[label] = max(worst[label], r["excess"])
            print(f"{off:9.1f} {label:>7} {r['state']:>24} {fmt(r.get('peak')):>7} {fmt(r.get('excess')):>7} "
                  f"{('yes' if r.get('lost') else 'no') if 'lost' in r else '-':>6} "
                  f"{fmt(r.get('t_contact')):>9} {fmt(r.get('t_near')):>12}")
    print(f"worst excess over the first value: direct {worst['direct']:+.2f} N, soft {worst['soft']:+.2f} N "
          f"(target <= +2 N)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", type=float, default=10.0, help="N, the constant profile")
    ap.add_argument("--uncertainty", type=float, default=6.0, help="mm, the soft landing's +- surface uncertainty")
    ap.add_argument("--speed", type=float, default=5.0, help="mm/s, the search's speed")
    ap.add_argument("--hardware-step", type=float, default=1.0,
                    help="mm between the emulated hardware cells' offsets (0: simulated cells only)")
    args = ap.parse_args()
    direct = SafetyLimits()
    soft = SafetyLimits(contact_uncertainty=args.uncertainty, contact_speed=args.speed)
    offsets = np.arange(-5.0, 5.01, 1.0)
    print(f"profile {args.force:g} N constant; soft landing: +-{args.uncertainty:g} mm at {args.speed:g} mm/s, "
          f"threshold {soft.contact_threshold:g} N, landing {soft.contact_landing_s:g} s; direct: the thesis' start")
    for name, plant in CELLS.items():
        table(name, lambda off, limits, plant=plant: one(plant, args.force, off, limits), offsets, direct, soft)
    if args.hardware_step > 0:
        import tempfile

        hw_offsets = np.arange(-5.0, 5.0 + 1e-9, args.hardware_step)
        with tempfile.TemporaryDirectory() as tmp:
            for kind, name in (("valii", "emulated VAL-II ALTER + Astek FS6 (thesis plant, measured force)"),
                               ("rsi", "emulated KUKA RSI 4 ms at its own rate + ATI Net F/T (thesis plant, "
                                       "measured force; a direct start's first deflection in one cycle is refused)"),
                               ("rsi-28", "emulated KUKA RSI 4 ms, a 28 ms loop spread over the cycles + ATI Net F/T "
                                          "(thesis plant, measured force)")):
                table(name, lambda off, limits, kind=kind: one_emulated(kind, args.force, off, limits, tmp),
                      hw_offsets, direct, soft)


if __name__ == "__main__":
    main()
