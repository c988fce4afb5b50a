"""``grindforce sysid frf|compliance|tune``: identify the cell on the simulator or from recorded data (sections 3-5),
and tune a law for what was identified."""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..errors import CliError

CSV_HELP = """
CSV files: a header row naming the columns, then one row per tick.
  t      time, s (optional; the period is taken from it, else from --period)
  u      commanded displacement (product units: mm; thesis units: counts)
  and exactly one output column:
  z      measured displacement (mm | counts)
  force  measured force (N | dN)
  accel  accelerometer output, g (converted with -1/omega^2, valid 0.6-10 Hz)
"""


def register(sub):
    p = sub.add_parser("sysid", help="system identification: frequency response, delay, compliance",
                       description="System identification of the cell (thesis sections 3-5).")
    s = p.add_subparsers(dest="sysid_command", metavar="STUDY")
    s.required = True

    frf = s.add_parser(
        "frf",
        help="frequency response, coherence, sine tests and the delay fit",
        description="Estimate the frequency response and coherence (averaged periodograms, Hamming, 50 % overlap), "
        "the sine-test points (Fourier series) and a pure-delay fit, either by running an FrfStudySpec on the "
        "simulator or from CSV files.",
        epilog=CSV_HELP + "\nExample spec: "
        + json.dumps({"units": "thesis", "plant": {"robot_delay_s": 0.1}, "output": "position",
                      "random": {"gain": 50}, "sines": [{"samples_per_cycle": p} for p in (32, 16, 8, 4)]}),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    frf.add_argument("spec", nargs="?", help="FrfStudySpec JSON file ('-' = stdin); or use --csv")
    frf.add_argument("--csv", metavar="FILE", help="random-input record to analyse")
    frf.add_argument("--sine-csv", metavar="FILE", action="append", default=[],
                     help="a sine-test record (repeatable)")
    frf.add_argument("--segment", type=int, default=256, help="periodogram segment length L, samples (CSV)")
    frf.add_argument("--threshold", type=float, default=0.9, help="coherence threshold of the fitted band (CSV)")
    frf.add_argument("--band", type=float, nargs=2, metavar=("LOW", "HIGH"), help="valid band, Hz (CSV)")
    frf.add_argument("--delay-hint", type=float, metavar="S", help="delay, s, to unwrap sine tests without a random record")
    _common_args(frf)
    frf.set_defaults(func=run_frf)

    comp = s.add_parser(
        "compliance",
        help="force against displacement, eq. 25 fitted per branch and combined",
        description="Fit F = (b/a)(exp(a z) - 1) to pairs {u_k, force_(k+n)}, split into increasing and decreasing "
        "displacement, from a ComplianceStudySpec run on the simulator or from CSV files.",
        epilog=CSV_HELP + "\nExample spec: "
        + json.dumps({"units": "thesis", "plant": {"compliance": {"preset": "thesis-sec5"}, "noise_std": 5},
                      "amplitudes": [50, 100, 150, 200]}),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    comp.add_argument("spec", nargs="?", help="ComplianceStudySpec JSON file ('-' = stdin); or use --csv")
    comp.add_argument("--csv", metavar="FILE", action="append", default=[], help="a record with u and force (repeatable)")
    comp.add_argument("--pair-delay", type=int, default=4, help="n: pair u_k with force_(k+n) (CSV)")
    comp.add_argument("--transition", type=float, default=0.0,
                      help="displacement after each reversal left out of the fits (CSV)")
    _common_args(comp)
    comp.set_defaults(func=run_compliance)
    _register_tune(s)


def _register_tune(s):
    t = s.add_parser(
        "tune", help="a law's parameters for an identified cell, by batch simulation over the standard scenarios",
        description="Choose a law's parameters for the cell that `grindforce sysid frf` (its delay fit) and "
                    "`grindforce sysid compliance` (its model) identified: every numeric parameter of the law's kind "
                    "is swept within its bounds and scored by the mean RMS error over the standard scenario set "
                    "(sine tracking against ramps, a step, the cell a tick slower and faster, 30 %% stiffer and "
                    "softer). Prints the chosen law, its score and the starting law's as JSON.")
    t.add_argument("--frf", metavar="FRF.json", help="output of grindforce sysid frf (the delay)")
    t.add_argument("--compliance", metavar="COMPLIANCE.json", help="output of grindforce sysid compliance (a, b)")
    t.add_argument("--delay-s", type=float, help="robot delay, s (instead of --frf; default 0.112)")
    t.add_argument("--a", type=float, help="compliance a, 1/mm (instead of --compliance)")
    t.add_argument("--b", type=float, help="compliance b, N/mm (instead of --compliance)")
    t.add_argument("--law", default='{"kind": "nonlinear"}', metavar="JSON",
                   help='the law to start from, product units (default {"kind": "nonlinear"})')
    t.add_argument("--force", type=float, default=20.0, help="operating force of the scenarios, N (default 20)")
    t.add_argument("--parameters", nargs="+", metavar="NAME", help="tune only these parameters (default all)")
    t.add_argument("--period", type=float, default=0.028,
                   help="the cell's tick, s (default 0.028; 0.004 for RSI at its own rate): the scenarios run at it "
                        "and the law's n counts its ticks")
    t.set_defaults(func=run_tune)


def run_tune(args) -> int:
    from pydantic import TypeAdapter, ValidationError

    from ..control.compliance import preset
    from ..control.laws.params import LawParams
    from ..control.tuning import IdentifiedCell, cell_from_analyses, tune
    from ..errors import format_validation_error

    def read(path):
        if path is None:
            return None
        try:
            return json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise CliError(f"{path}: {exc}") from None

    try:
        law = TypeAdapter(LawParams).validate_json(args.law)
    except ValidationError as exc:
        raise CliError(f"--law: {format_validation_error(exc)}") from None
    nominal_c = preset("thesis-a0.011-b0.17")
    if not (math.isfinite(args.period) and 0.002 <= args.period <= 1.0):
        raise CliError(f"--period {args.period:g}: give 0.002 to 1 s")
    nominal = IdentifiedCell(robot_delay_s=0.112, a=nominal_c.a, b=nominal_c.b, period_s=args.period,
                             source={"delay": "default 0.112 s", "compliance": "default thesis-a0.011-b0.17"})
    try:
        cell = cell_from_analyses(read(args.frf), read(args.compliance), nominal)
        changes = {}
        if args.delay_s is not None:
            changes.update(robot_delay_s=args.delay_s)
            cell.source["delay"] = "--delay-s"
        for name in ("a", "b"):
            if getattr(args, name) is not None:
                changes[name] = getattr(args, name)
                cell.source["compliance"] = "--a/--b"
        if changes:
            cell = cell_from_analyses(None, None, IdentifiedCell(**{**cell.__dict__, **changes}))
        result = tune(law, cell, force=args.force, parameters=args.parameters)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    json.dump(result.to_dict(), sys.stdout, allow_nan=False)
    sys.stdout.write("\n")
    return 0


def _common_args(p):
    p.add_argument("--units", choices=("product", "thesis"), default="product", help="units of CSV data")
    p.add_argument("--period", type=float, default=0.028, help="sample period T, s, for CSV data without t")
    p.add_argument("--plot", metavar="OUT.png", help="write the figure")
    p.add_argument("--records", action="store_true", help="include the input and output records in the JSON")
    p.add_argument("--title", help="figure title")


def _source(args):
    if bool(args.spec) == bool(args.csv):
        raise CliError("give either a spec file or --csv data (not both, not neither)")


def read_record(path: str, *, spec_units: str, period: float, outputs=("z", "force", "accel")):
    """An ExperimentRecord from a CSV file with columns t (optional), u and one output column."""
    from ..sysid import ExperimentRecord, SysidError

    p = Path(path)
    if not p.is_file():
        raise CliError(f"{path}: no such file")
    with p.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise CliError(f"{path}: empty file")
    header = [h.strip().lower() for h in rows[0]]
    if "u" not in header:
        raise CliError(f"{path}: no 'u' column (header: {', '.join(header)})")
    found = [c for c in outputs if c in header]
    if len(found) != 1:
        raise CliError(f"{path}: need exactly one output column of {', '.join(outputs)}; found {found or 'none'}")
    cols = {name: i for i, name in enumerate(header)}
    data = {}
    for name in ["u", found[0]] + (["t"] if "t" in cols else []):
        vals = []
        for line, row in enumerate(rows[1:], start=2):
            if not any(cell.strip() for cell in row):
                continue
            try:
                vals.append(float(row[cols[name]]))
            except (IndexError, ValueError):
                raise CliError(f"{path}: line {line}, column {name!r}: not a number") from None
        data[name] = np.asarray(vals)
    output = {"z": "position", "force": "force", "accel": "acceleration"}[found[0]]
    t = data.get("t")
    if t is not None and t.size > 1:
        dt = np.diff(t)
        if np.any(dt <= 0):
            raise CliError(f"{path}: column 't' must increase")
        period = float(np.median(dt))
    try:
        return ExperimentRecord.from_arrays(data["u"], data[found[0]], output=output, period=period,
                                            spec_units=spec_units, t=t, source={"kind": "csv", "path": str(path)})
    except SysidError as exc:
        raise CliError(f"{path}: {exc}") from None


def _emit(result, args):
    for note in getattr(result, "notes", ()):
        print(f"grindforce sysid: note: {note}", file=sys.stderr)
    json.dump(result.to_dict(records=args.records), sys.stdout, allow_nan=False)
    sys.stdout.write("\n")


def run_frf(args) -> int:
    from ..sysid import FrfStudySpec, SysidError, analyse_frf, run_frf_study
    from ._common import load_model

    if bool(args.spec) == bool(args.csv or args.sine_csv):
        raise CliError("give either a spec file or --csv/--sine-csv data (not both, not neither)")
    try:
        if args.spec:
            spec = load_model(FrfStudySpec, args.spec)
            result = run_frf_study(spec)
            title = args.title or spec.name
        else:
            rec = read_record(args.csv, spec_units=args.units, period=args.period) if args.csv else None
            sines = [read_record(p, spec_units=args.units, period=args.period) for p in args.sine_csv]
            result = analyse_frf(rec, sines, segment=args.segment, coherence_threshold=args.threshold,
                                 valid_band=tuple(args.band) if args.band else None, delay_hint=args.delay_hint)
            title = args.title
    except SysidError as exc:
        raise CliError(str(exc)) from None
    if args.plot:
        from ..plots.sysid import frf_plot

        frf_plot(result, args.plot, title=title or "")
    _emit(result, args)
    return 0


def run_compliance(args) -> int:
    from ..sysid import ComplianceStudySpec, SysidError, analyse_compliance, run_compliance_study
    from ._common import load_model

    _source(args)
    try:
        if args.spec:
            spec = load_model(ComplianceStudySpec, args.spec)
            result = run_compliance_study(spec)
            title = args.title or spec.name
        else:
            recs = [read_record(p, spec_units=args.units, period=args.period, outputs=("force",)) for p in args.csv]
            result = analyse_compliance(recs, pair_delay=args.pair_delay, transition=args.transition,
                                        labels=[Path(p).stem for p in args.csv])
            title = args.title
    except SysidError as exc:
        raise CliError(str(exc)) from None
    if args.plot:
        from ..plots.sysid import compliance_plot

        compliance_plot(result, args.plot, title=title or "")
    _emit(result, args)
    return 0
