"""``gt-twin gap-benchmark``: blind plant cases for the gap diagnosis, scored afterwards.

``--cases N --seed S [--start K] --out DIR``: simulate and diagnose cases K .. K+N-1 (skipping
finished ones, so it runs in pieces), then score everything in DIR; ``--score DIR`` only
scores. Labels go to DIR/truth, results to DIR/results; only the scoring joins them. See
docs/gap.md. ``--json`` keys: ``cases``, ``confusion``, ``top1_accuracy``,
``top1_accuracy_detectable``, ``per_class_accuracy``, ``false_alarm_rate``,
``median_shrinkage``, ``magnitude``, ``targets``, ``mode``, ``plant_mode``, ``ran`` (this
call's cases), ``wall_s``, ``plant``. ``--mode grid|island`` (twin, default grid),
``--plant-mode``; ``--plant variant`` (cases on gt_twin.variant against a healthy reference
of the same unit, tasks on Dask: ``--scheduler ADDRESS`` or a LocalCluster;
``--reference-design span|head``, default span: see gt_twin.gap.benchmark).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from gt_twin.errors import InputError
from gt_twin.progress import bar as progress_bar

NAME = "gap-benchmark"
HELP = "blind benchmark of the gap diagnosis (plant cases, truth kept apart, scored after)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", type=int, default=0, help="number of cases to run")
    p.add_argument("--seed", type=int, default=0, help="benchmark seed")
    p.add_argument("--start", type=int, default=0, help="index of the first case")
    p.add_argument("--out", default="gap_benchmark", help="results folder (appended to)")
    p.add_argument("--score", default=None, nargs="+", metavar="DIR",
                   help="only score the folder DIR (several: scored together, e.g. one per "
                        "seed)")
    p.add_argument("--duration", type=float, default=600.0, help="bag length, s (600)")
    p.add_argument("--rate", type=float, default=10.0, help="recording rate, Hz (10)")
    p.add_argument("--workers", type=int, default=2, help="cases run in parallel")
    p.add_argument("--keep-bags", action="store_true", help="keep the case bags")
    p.add_argument("--mode", choices=("grid", "island"), default="grid",
                   help="twin operating mode (default grid: measured n in, Ngen compared)")
    p.add_argument("--plant-mode", choices=("grid", "island"), default="grid",
                   help="plant: grid-connected (wandering grid frequency, load control; "
                        "default) or island (speed governor, the earlier cases)")
    p.add_argument("--plant", choices=("twin", "variant"), default="twin",
                   help="twin: the twin's engine + one library effect (gt_twin.plant); "
                        "variant: an independent plant model (gt_twin.variant), each case "
                        "diagnosed against a healthy reference of its unit")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="--plant variant: Dask scheduler address (default: a LocalCluster "
                        "of --workers processes)")
    p.add_argument("--reference-s", type=float, default=1200.0,
                   help="--plant variant: healthy seconds before each case (its reference)")
    p.add_argument("--reference-design", choices=("span", "head"), default="span",
                   help="--plant variant: the case's references: span (default) the "
                        "--reference-s head of its day plus a healthy day of the unit "
                        "spanning the case's load range at its ambient; head: the head only")
    p.add_argument("--fit-band", action="store_true",
                   help="--plant variant: fit the steady-state candidates below the "
                        "discrepancy's Nyquist, 0.1 Hz (off by default: it raises false "
                        "alarms; docs/gap.md section 10, session 9)")
    p.add_argument("--classes", default=None, metavar="A,B,...",
                   help="draw the cases from these classes only (default: all 12 library "
                        "effects, none and the out-of-library ones; 'none' = false-alarm run)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from gt_twin.gap import benchmark as B

    t0 = time.perf_counter()
    folder = args.score if args.score else args.out
    ran: list[dict] = []
    if args.score is None:
        if args.cases < 0 or args.start < 0:
            raise InputError("--cases and --start must be >= 0")
        if not 60.0 <= args.duration <= 7200.0:
            raise InputError(f"--duration {args.duration}: use 60-7200 s")
        if args.fit_band and args.plant != "variant":
            raise InputError("--fit-band is for --plant variant (the twin plant is diagnosed "
                             "without a reference, where there is no fit band)")

        bar = progress_bar(total=args.cases, desc=NAME, unit="case")

        def report(r: dict) -> None:
            bar.update(1)
            bar.write(f"gap-benchmark: case {r['case']:5d} {case_mark(r):13s} expected "
                      f"{r['expected']:22s} got {r['verdict']:22s} ({r['wall_s']:.1f} s)")

        default = B.VARIANT_CLASSES if args.plant == "variant" else B.CLASSES
        classes = default if args.classes is None else tuple(
            c.strip() for c in args.classes.split(",") if c.strip())
        try:
            if args.plant == "variant":
                if not 300.0 <= args.reference_s <= 7200.0:
                    raise InputError(f"--reference-s {args.reference_s}: use 300-7200 s")
                ran = B.run_variant(args.out, args.seed, args.start, args.cases,
                                    duration_s=args.duration, rate_hz=args.rate,
                                    workers=max(args.workers, 1), keep_bags=args.keep_bags,
                                    classes=classes, progress=report, mode=args.mode,
                                    scheduler=args.scheduler, reference_s=args.reference_s,
                                    reference=args.reference_design,
                                    fit_band=args.fit_band)
            else:
                ran = B.run(args.out, args.seed, args.start, args.cases,
                            duration_s=args.duration, rate_hz=args.rate,
                            workers=max(args.workers, 1), keep_bags=args.keep_bags,
                            classes=classes, progress=report, mode=args.mode,
                            plant_mode=args.plant_mode)
        except ValueError as exc:
            raise InputError(str(exc)) from exc
        finally:
            bar.close()
    sc = B.score(folder)
    sc["ran"] = ran
    sc["wall_s"] = time.perf_counter() - t0
    t = sc["targets"]
    fa = sc["false_alarm_rate"]
    top = t.get("top1_accuracy") or t["top1_accuracy_detectable"]  # plant's own targets
    lines = [f"gap-benchmark {folder}: {sc['cases']} cases, {sc['classes']} classes "
             f"(twin {sc['mode']} mode, plant {sc['plant_mode']}, {sc['plant']})",
             f"  top-1 accuracy {sc['top1_accuracy']:.1%} "
             f"(95 % CI {_ci(sc['top1_accuracy_ci95'])}); on "
             f"detectable cases {_pct(sc['top1_accuracy_detectable'])} "
             f"({sc['detectable_cases']} cases, "
             f"95 % CI {_ci(sc['top1_accuracy_detectable_ci95'])}); target "
             f"{'(all cases) ' if 'top1_accuracy' in t else ''}{top['text']}: {_mark(top)}",
             (f"  false alarms {fa:.1%} of {sc['none_cases']} effect-free cases (95 % upper "
              f"bound {sc['false_alarm_upper95']:.1%}; {t['false_alarm_rate']['text']}: "
              f"{_mark(t['false_alarm_rate'])})" if fa is not None else
              "  false alarms: not measured (no effect-free case among these)"),
             f"  median held-out shrinkage {_pct(sc['median_shrinkage'])} "
             f"({t['median_shrinkage']['text']}: {_mark(t['median_shrinkage'])})",
             B.markdown_table(sc)]
    sc["summary"] = "\n".join(lines)
    return sc


def case_mark(r: dict) -> str:
    """A finished case in words: ok, FALSE ALARM, MISS, or 'undetectable' when the oracle
    (the true effect fitted with the diagnosis's own noise model) is not significant."""
    if r["verdict"] == r["expected"] or (r["expected"] == "none"
                                         and r["verdict"] == "model_form"):
        return "ok"
    if r["expected"] == "none":
        return "FALSE ALARM"
    if r.get("detectable") is False:
        return "undetectable"
    return "MISS"


def _mark(t: dict) -> str:
    """pass / FAIL of a target, n/a when no case measures it (e.g. only effect-free cases)."""
    return "n/a" if t["value"] is None else ("pass" if t["pass"] else "FAIL")


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1%}"


def _ci(ci) -> str:
    return "n/a" if ci is None else f"{ci[0]:.1%}-{ci[1]:.1%}"
