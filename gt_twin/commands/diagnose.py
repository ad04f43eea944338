"""``gt-twin diagnose BAG``: where the sim-to-real gap lies, which effect explains it, how far.

See docs/gap.md. ``--json`` keys: ``verdict`` (an effect name, ``none`` or
``unexplained``), ``reason``, ``ranking`` [{``effect``, ``label``, ``shrinkage``, ``bic``,
``dbic``, ``params``, ``per_channel``, ...}], ``how_far``, ``where``, ``noise``, ``tests``,
``info`` (with ``mode`` and the compared ``channels``), ``alternatives`` (other effects
the data fit as well: held-out BIC within 10), ``report`` (paths, with ``--report DIR``).
``--mode grid`` (default) or ``island``. ``--reference REF_BAG`` (repeatable): verdicts
also ``model_form``; ``reference`` (null without one, then ``reference_note``) has
``bags``, ``calibration``, ``discrepancy``, ``coverage``, ``model_form``.
"""

from __future__ import annotations

import argparse
from contextlib import ExitStack
from typing import Any

from gt_twin.commands._common import progress
from gt_twin.errors import InputError
from gt_twin.progress import ProgressExecutor
from gt_twin.units import effect_param, pct, shrinkage_text

NAME = "diagnose"
HELP = "diagnose the sim-to-real gap of a plant bag (where, which effect, how far)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="bag directory, .mcap file or folder of bags")
    p.add_argument("--correction", default=None,
                   help="correction factors YAML or calibration record (default: defaults; "
                        "with --reference: calibrate on the references)")
    p.add_argument("--reference", action="append", default=[], metavar="REF_BAG",
                   help="healthy bag of the same unit (repeatable): the twin is calibrated "
                        "on it and the diagnosis asks what changed since (model-form error "
                        "learned on it)")
    p.add_argument("--report", "--out", default=None, dest="report", metavar="DIR",
                   help="write report.md and PNGs into this folder (--out: the same)")
    p.add_argument("--namespace", default=None, help="namespace of the plant topics")
    p.add_argument("--engine-config", default=None, help="engine YAML (default pg9171e.yaml)")
    p.add_argument("--model", choices=("icv", "cmf"), default="icv", help="dynamic model")
    p.add_argument("--mode", choices=("grid", "island"), default="grid",
                   help="twin operating mode: grid (default; measured n in, T3 P3 T7 P7 Ngen "
                        "compared) or island (the paper's: Ngen in, T3 P3 T7 P7 n compared)")
    p.add_argument("--dstep", type=float, default=0.1, help="integration step, s (0.1)")
    p.add_argument("--train-fraction", type=float, default=0.6,
                   help="time-ordered training split (default 0.6)")
    p.add_argument("--workers", type=int, default=2, help="processes for candidate fits")
    p.add_argument("--candidates", default=None,
                   help="comma-separated library effects to try (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise Monte-Carlo")
    p.add_argument("--fit-band", action="store_true",
                   help="with --reference: fit the steady-state candidates below the "
                        "discrepancy's Nyquist, 0.1 Hz (off by default; docs/gap.md §4)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from gt_twin.gap.diagnosis import Options, diagnose_bag, make_pool
    from gt_twin.model.engine import Engine
    from gt_twin.plant.effects import EFFECTS

    if not 0.2 <= args.train_fraction <= 0.9:
        raise InputError(f"--train-fraction {args.train_fraction}: use 0.2-0.9")
    if not 0.0 < args.dstep <= 1.0:
        raise InputError(f"--dstep {args.dstep}: must be in (0, 1] s")
    cands = None
    if args.candidates:
        cands = tuple(c.strip() for c in args.candidates.split(",") if c.strip())
        unknown = sorted(set(cands) - set(EFFECTS))
        if unknown:
            raise InputError(f"unknown candidates {unknown}; library: {sorted(EFFECTS)}")
    opt = Options(kind=args.model, mode=args.mode, dstep=args.dstep,
                  train_fraction=args.train_fraction, workers=max(int(args.workers), 1),
                  candidates=cands, seed=args.seed, steady_fit_band=args.fit_band)
    progress(f"diagnose: {args.bag} ({opt.kind.upper()} twin, {opt.mode} mode, dstep "
             f"{opt.dstep} s, {opt.workers} workers)")
    if args.fit_band and not args.reference:
        progress("diagnose: --fit-band has no effect without --reference (the fit band is "
                 "the reference's discrepancy model's)")
    if args.reference:
        progress(f"diagnose: reference {', '.join(args.reference)} (calibration + "
                 "model-form error)")
    with ExitStack() as stack:
        pool = (stack.enter_context(make_pool(opt.workers)) if opt.workers > 1 else None)
        ex = ProgressExecutor(pool, desc="diagnose: candidate fits", unit="fit",
                              label=lambda task: task[1].label)
        d = diagnose_bag(args.bag, args.correction, opt, Engine(args.engine_config),
                         args.namespace, references=args.reference, executor=ex)
    res = d.as_dict()
    if d.info.get("bag_warning"):
        progress(f"diagnose: WARNING {d.info['bag_warning']}")
    if args.report:
        from gt_twin.gap.report import write_report

        res["report"] = write_report(d, args.report)
        progress(f"diagnose: report in {res['report']['markdown']}")
    best = d.how_far()
    alt = f"; not told apart from {', '.join(d.alternatives)}" if d.alternatives else ""
    lines = [f"diagnose {args.bag}: verdict {d.verdict} ({d.reason}{alt})",
             f"  {d.info['mode']} mode, compared {' '.join(d.info['channels'])}; wall "
             f"{d.info['wall_s']:.1f} s"]
    if d.info.get("bag_warning"):
        lines.append(f"  WARNING: {d.info['bag_warning']}")
    if best:
        lines.append(f"  {best['label']}: " + ", ".join(effect_param(k, v)
                                                       for k, v in best["params"].items()))
        for c, v in best["per_channel"].items():
            lines.append(f"    {c:4s} held-out residual RMS {pct(v['rms_before'], 3):>9s} -> "
                         f"{pct(v['rms_after'], 3):>9s} (noise {pct(v['noise'], 3)})")
    for s in d.ranking[:5]:
        sig = "significant" if d.is_significant(s) else "not significant"
        lines.append(f"  {s.label:26s} held-out BIC gain {-s.dbic:10.0f}  systematic RMS "
                     f"removed {shrinkage_text(s.shrinkage):>20s}  {sig}")
    if d.reference is not None:
        cov, mf = d.reference["coverage"], d.reference["model_form"]
        lines.append(f"  reference: {len(d.reference['bags'])} bag(s); rows outside its "
                     f"coverage {cov['outside']:.0%}; model-form error largest in "
                     f"{mf['largest']} ({mf['channels'][mf['largest']]['rms']:.3%} RMS)")
    lines += [f"  where: {x}" for x in d.where.get("summary", [])]
    res["summary"] = "\n".join(lines)
    return res
