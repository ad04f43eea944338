"""``gt-twin calibrate``: model correction (Section 4.2, Tables 8-10) and multi-point fits.

Sources: ``--point table7`` (the paper's case, default), ``--point table7-synthetic``
(Table 7's inputs with targets the model reaches exactly, see docs/calibration.md),
``--csv FILE`` (steady points, SI columns) or ``--bag PATH`` (steady windows of a plant bag).
One point runs the paper's experiment (``--runs`` independent searches, statistics, polish);
several points run the multi-point fit with a held-out split and identifiability analysis.
``--mode grid`` (default: n and Wf in, T3 P3 T7 P7 Ngen compared) or ``island`` (the
paper's: Wf and Ngen in, T3 P3 T7 P7 n compared). ``--prior map|none``: the polish's MAP
term (default map, except ``none`` for one point in island mode, the paper's experiment).
"""

from __future__ import annotations

import argparse
from typing import Any

from gt_twin.commands._common import progress
from gt_twin.errors import InputError
from gt_twin.progress import bar as progress_bar

NAME = "calibrate"
HELP = "model correction: DE / DBO / MIDBO on Table 7 (Tables 8-10), CSV or bag steady points"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--point", default=None, choices=("table7", "table7-synthetic"),
                     help="single calibration point (default table7)")
    src.add_argument("--csv", default=None, metavar="FILE",
                     help="steady points: columns T0 P0 Wf Ngen IGV T3 P3 T7 P7 n in SI")
    src.add_argument("--bag", default=None, metavar="PATH",
                     help="plant bag: steady windows of plant/inputs + plant/measurements")
    parser.add_argument("--window", type=float, default=60.0,
                        help="steady-window length for --bag, s (default 60)")
    parser.add_argument("--mode", default="grid", choices=("grid", "island"),
                        help="grid (default): n and Wf in, Ngen compared; island (the "
                             "paper's): Wf and Ngen in, n compared")
    parser.add_argument("--prior", default=None, choices=("map", "none"),
                        help="MAP prior in the polish (default map; none for one point in "
                             "island mode, the paper's experiment)")
    parser.add_argument("--noise", type=float, default=None, metavar="FRACTION",
                        help="1-sigma relative error of one channel of one point that the "
                             "prior is weighed against (default 1e-3)")
    parser.add_argument("--optimizer", default="midbo", choices=("de", "dbo", "midbo"))
    parser.add_argument("--runs", type=int, default=None,
                        help="independent runs (default 30 for one point, 1 for several)")
    parser.add_argument("--iters", type=int, default=100, help="iterations T (default 100)")
    parser.add_argument("--pop", type=int, default=100, help="population (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="base seed; run k uses (seed, k)")
    parser.add_argument("--no-polish", action="store_true",
                        help="skip the least-squares polish after the global search")
    parser.add_argument("--holdout", type=float, default=0.25,
                        help="held-out fraction for several points (default 0.25)")
    parser.add_argument("--weights", default=None, metavar="CH=W,...",
                        help="Eq. 14 weights, e.g. T3=1,P3=1,T7=1,P7=1,Ngen=4 (n in island "
                             "mode), or 'noise' for 1/sigma^2 of the default sensor noise "
                             "(default equal)")
    parser.add_argument("--record", default=None, metavar="FILE",
                        help="write the calibration record (YAML, atomic)")
    parser.add_argument("--sign", default=None, metavar="KEY",
                        help="sign the record with this Ed25519 private key (gt-twin keygen; "
                             "mode 0600); needs --record and --unit")
    parser.add_argument("--unit", default=None, metavar="UNIT_ID",
                        help="unit the record is for (the twin's unit_id, e.g. unit1); "
                             "written into the record's identity")


def _weights(text: str | None, mode: str = "grid") -> dict[str, float] | None:
    if not text:
        return None
    if text.strip() == "noise":
        from gt_twin.calibration.synthetic import DEFAULT_NOISE, NGEN_NOISE

        w = {k: 1.0 / v**2 for k, v in DEFAULT_NOISE.items()}
        if mode == "grid":
            del w["n"]
            w["Ngen"] = 1.0 / NGEN_NOISE**2
        return w
    out = {}
    for item in text.split(","):
        k, eq, v = item.partition("=")
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise InputError(f"--weights item {item!r}: expected CHANNEL=NUMBER") from None
        if not eq:
            raise InputError(f"--weights item {item!r}: expected CHANNEL=NUMBER")
    return out


def run(args: argparse.Namespace) -> dict:
    from gt_twin.calibration import calibrate as cal
    from gt_twin.calibration import points as pts
    from gt_twin.calibration.synthetic import synthetic_table7
    from gt_twin.model.engine import Engine

    key = None
    if args.sign or args.unit:
        from gt_twin.security import signing

        if not args.record:
            raise InputError("--sign / --unit need --record FILE")
        if args.sign and not args.unit:
            raise InputError("--sign needs --unit UNIT_ID (the twin checks the record's unit)")
        key = signing.load_private_key(args.sign) if args.sign else None  # fail before fitting
    eng = Engine()
    window = None
    read: dict | None = None
    warning = ""
    if args.csv:
        data, source = pts.load_csv(args.csv, eng), f"csv:{args.csv}"
    elif args.bag:
        data, report = pts.load_bag_report(args.bag, eng, window_s=args.window,
                                           mode=args.mode)
        source = f"bag:{args.bag}"
        read = report.as_dict()
        lost = report.loss_note()
        if lost:
            warning = f"bag partly read: {lost} - calibrated on what was intact"
            progress(f"calibrate: WARNING {warning}")
        window = {"window_s": args.window, "windows": list(data.ids)}
    elif args.point == "table7-synthetic":
        data, source = synthetic_table7(engine=eng), "table7-synthetic"
    else:
        data, source = pts.table7_point(eng), "table7"
    single = len(data) == 1
    runs = args.runs if args.runs is not None else (30 if single else 1)
    bar = progress_bar(total=runs, desc=NAME, unit="run")

    def on_run(k: int, res: Any) -> None:
        bar.update(1)
        bar.set_postfix(F=f"{res.f:.3g}")

    kw = dict(engine=eng, method=args.optimizer, runs=runs, iters=args.iters, pop=args.pop,
              seed=args.seed, do_polish=not args.no_polish,
              weights=_weights(args.weights, args.mode), mode=args.mode, prior=args.prior,
              noise=args.noise, on_run=on_run)
    try:
        if single:
            result = cal.calibrate_point(data, **kw)
            result["summary"] += "\n" + _factor_table(result)
        else:
            result = cal.calibrate_multipoint(data, holdout=args.holdout, **kw)
            result["summary"] = _multipoint_summary(result)
    finally:
        bar.close()
    result["source"] = source
    if read is not None:
        result["read"], result["read_warning"] = read, warning
        if warning:
            result["summary"] += f"\nWARNING: {warning}"
    if args.record:
        rec = cal.make_record(result, source=source,
                              point_ids=result.get("fit_ids", list(data.ids)), window=window)
        if read is not None:
            rec["read_report"] = read
        if args.unit:
            rec["identity"] = signing.identity(args.unit, eng.cfg)
            rec["created"] = rec["time_utc"]
        if key is not None:
            rec = signing.sign_record(rec, key)
            result["signature_key_id"] = rec["signature"]["key_id"]
        result["record"] = str(cal.write_record(args.record, rec))
    return result


def _factor_table(r: dict) -> str:
    """Factors with 1-sigma uncertainty, prior, bound and identifiability (Markdown)."""
    lines = ["", f"prior {r['prior']['method']}; factors on a bound: "
             f"{', '.join(r['factors_at_bounds']) or 'none'}; held at the prior: "
             f"{', '.join(r['fixed']) or 'none'}", "",
             "| factor | value | 1-sigma | prior | bound | identified |",
             "|---|---|---|---|---|---|"]
    for name, f in r["factor_report"].items():
        lines.append(f"| {name} | {f['value']:.5g} | {f['sd']:.2g} | {f['prior_mean']:.4g} "
                     f"+- {f['prior_sd']:.2g} | {f['at_bound'] or '-'} | "
                     f"{'fixed' if f['fixed'] else ('yes' if f['identifiable'] else 'no')} |")
    return "\n".join(lines)


def _multipoint_summary(r: dict) -> str:
    lines = [f"mode {r['mode']}: {len(r['fit_ids'])} fit points, {len(r['holdout_ids'])} "
             f"held out; F fit {r['objective_fit']:.3g} (default factors "
             f"{r['objective_fit_default']:.3g})"]
    if "objective_holdout" in r:
        lines.append(f"F held-out {r['objective_holdout']:.3g} "
                     f"(default factors {r['objective_holdout_default']:.3g})")
    lines.append(_factor_table(r))
    idf = r["identifiability"]
    lines += ["", "| k | singular value | std. error (box widths) | well determined |",
              "|---|---|---|---|"]
    for k, (s, se, ok) in enumerate(zip(idf["singular_values"], idf["standard_error"],
                                        idf["well_determined"], strict=True)):
        lines.append(f"| {k} | {s:.3g} | {se:.3g} | {'yes' if ok else 'no'} |")
    return "\n".join(lines)
