"""``gt-twin bench-optimizers``: the paper's Table 6 (DE, DBO, MIDBO on F1-F6)."""

from __future__ import annotations

import argparse
from typing import Any

from gt_twin.progress import bar as progress_bar

NAME = "bench-optimizers"
HELP = "reproduce Table 6: DE, DBO and MIDBO on the benchmark functions F1-F6"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=30, help="independent runs (default 30)")
    parser.add_argument("--iters", type=int, default=1000, help="iterations T (default 1000)")
    parser.add_argument("--pop", type=int, default=50, help="population size (default 50)")
    parser.add_argument("--dim", type=int, default=30, help="dimension of F1-F4 (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument("--dim100", action="store_true", help="also run F1-F4 at D = 100")
    parser.add_argument(
        "--no-equal-evals", action="store_true", help="skip the equal-evaluation block"
    )
    parser.add_argument(
        "--no-r-compare",
        action="store_true",
        help="skip the comparison of the two readings of MIDBO's R",
    )
    parser.add_argument(
        "--functions", default=None, help="comma-separated subset, e.g. F1,F5 (default all)"
    )
    parser.add_argument(
        "--algorithms", default="DE,DBO,MIDBO", help="comma-separated subset of DE,DBO,MIDBO"
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="LABEL=ALG:K=V,...",
        help="extra runs with changed options, e.g. "
        "'tao-best=MIDBO:tao_accept=best,DF=0.9' (repeatable)",
    )


def _value(text: str) -> Any:
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def parse_variant(spec: str) -> tuple[str, tuple[str, dict[str, Any]]]:
    """'label=ALG:key=val,key=val' -> (label, (ALG, {key: val})); ValueError if malformed."""
    label, sep, rest = spec.partition("=")
    alg, sep2, kvs = rest.partition(":")
    if not sep or not label.strip() or not alg.strip():
        raise ValueError(f"--variant {spec!r}: expected LABEL=ALG:key=value,...")
    opts: dict[str, Any] = {}
    for item in filter(None, (kv.strip() for kv in kvs.split(","))) if sep2 else ():
        k, eq, v = item.partition("=")
        if not eq or not k.strip():
            raise ValueError(f"--variant {spec!r}: bad option {item!r} (want key=value)")
        opts[k.strip()] = _value(v.strip())
    return label.strip(), (alg.strip().upper(), opts)


def run(args: argparse.Namespace) -> dict:
    from gt_twin.calibration.table6 import markdown_table, run_table6

    funcs = [f for f in args.functions.split(",") if f.strip()] if args.functions else None
    algs = tuple(a.strip().upper() for a in args.algorithms.split(",") if a.strip())
    variants = dict(parse_variant(v) for v in args.variant)
    bar = progress_bar(desc=NAME, unit="run")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        res = run_table6(
            runs=args.runs,
            iters=args.iters,
            pop=args.pop,
            dim=args.dim,
            seed=args.seed,
            functions=funcs,
            algorithms=algs,
            equal_evals=not args.no_equal_evals,
            dim100=args.dim100,
            progress=progress,
            workers=args.workers,
            compare_r_forms=not args.no_r_compare,
            variants=variants,
        )
    finally:
        bar.close()
    res["summary"] = markdown_table(res)
    return res
