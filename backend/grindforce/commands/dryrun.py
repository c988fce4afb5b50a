"""``grindforce dryrun SPEC.json``: a pass simulated on the identified cell before it runs, and its figures."""

from __future__ import annotations

import json
import sys
import time

from ._common import add_output_args


def register(sub):
    p = sub.add_parser(
        "dryrun",
        help="predict a pass on the identified cell: RMS and peak error, trips, contact loss, stability",
        description="Simulate a RunSpec's pass in closed loop on the cell's identified model (its frequency-response "
                    "and compliance fits, sensor lag and noise), judged by the loop worker's safety supervisor. "
                    "Without --model the spec's own plant (the simulated cell) is identified first, by the "
                    "console's two experiments simulated offline.",
    )
    p.add_argument("spec", help="RunSpec JSON file, or - for stdin")
    p.add_argument("--model", metavar="MODEL.json",
                   help="the identified model (the 'model' object of POST /api/runs/dryrun's dry_run)")
    p.add_argument("--limits", metavar="LIMITS.json", help="the safety limits (default the cell's defaults)")
    p.add_argument("--surface-offset", type=float, default=0.0, metavar="MM",
                   help="with limits.contact_uncertainty > 0: where the surface is assumed to be from the nominal "
                        "one, mm (+ = farther away; default 0); the contact search and landing are predicted")
    p.add_argument("--seed", type=int, default=1, help="the prediction's noise seed (default 1)")
    p.add_argument("--json", action="store_true", help="print the prediction with its traces as JSON")
    add_output_args(p, traces="the predicted traces", figure="the prediction")
    p.set_defaults(func=run)


def run(args) -> int:
    from pydantic import ValidationError

    import math

    from ..control.dryrun import IdentifiedModel, dry_run, plan_for_pass
    from ..control.spec import RunSpec
    from ..errors import CliError
    from ..loop.safety import SafetyLimits, SafetySupervisor
    from ..plots import figure_format
    from ._common import check_output_args, format_validation_error, load_model, read_json, write_traces_csv

    check_output_args(args)
    spec = load_model(RunSpec, args.spec).to_product()
    limits = SafetyLimits()
    if args.limits:
        try:
            limits = SafetyLimits.model_validate(read_json(args.limits))
        except ValidationError as exc:
            raise CliError(f"{args.limits}: {format_validation_error(exc)}") from None
    if args.model:
        data = read_json(args.model)
        try:
            model = IdentifiedModel.from_dict(data.get("model", data) if isinstance(data, dict) else data)
        except (ValueError, TypeError) as exc:
            raise CliError(f"{args.model}: {exc}") from None
    else:
        from ..sysid.cell_model import identify_simulated

        model = identify_simulated(spec.plant, force_cap=limits.force_cap, period=spec.period)
    if not (math.isfinite(args.surface_offset) and abs(args.surface_offset) <= 100):
        raise CliError(f"--surface-offset {args.surface_offset:g}: give -100 to 100 mm")
    # the contact search's settle waits for what the simulated cell's retract takes (the spec's plant)
    # at the spec's period_s (none: 28 ms), which a model given with --model must have been identified at
    plan, _ = plan_for_pass(spec, limits, spec.plant.build("product", spec.period).retract_ticks(), spec.period)
    started = time.perf_counter()
    try:
        dry = dry_run(spec, model, safety=SafetySupervisor(limits, spec.period), force_cap=limits.force_cap,
                      seed=args.seed, contact_force=limits.contact_threshold, contact=plan,
                      surface_offset=args.surface_offset)
    except ValueError as exc:
        raise CliError(f"{args.model or args.spec}: {exc}") from None
    dry.elapsed_s = time.perf_counter() - started
    wrote = []
    if args.csv:
        wrote.append(write_traces_csv(args.csv, dry))
    if args.plot:
        from ..plots import dryrun_plot

        dryrun_plot(dry, args.plot, title=spec.name or f"dry run: {spec.law.kind} law, {spec.profile.kind} profile",
                    fmt=args.format, dpi=args.dpi)
        wrote.append({"path": args.plot, "what": f"figure ({figure_format(args.plot, args.format)})"})
    out = dry.to_dict(traces=args.json)
    if not args.json:
        m = out["metrics"]
        out = {"ok": out["ok"], "summary": out["summary"], "rms_error": m.get("rms_error"),
               "max_error": m.get("max_error"), "peak_force": m.get("peak_force"), "trip": out["trip"],
               "contact_loss": out["contact_loss"], "contact": out["contact"], "stability": out["stability"],
               "model_source": out["model"]["source"], "ticks": out["ticks"], "elapsed_ms": dry.elapsed_s * 1e3,
               "units": "product"}
        if wrote:
            out["wrote"] = wrote
    json.dump(out, sys.stdout, indent=None if args.json else 2, allow_nan=False)
    sys.stdout.write("\n")
    if args.json:
        for w in wrote:
            print(f"wrote {w['path']} ({w['what']})", file=sys.stderr)
    if dry.trip is not None:
        print(f"warning: predicted trip at tick {dry.trip['tick']}: {dry.trip['message']}", file=sys.stderr)
    return 0
