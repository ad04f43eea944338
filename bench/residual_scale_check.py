"""What dividing residuals by the noisy reading did to a fit (docs/gap.md §10, session 10).

    PYTHONPATH=. .venv/bin/python bench/residual_scale_check.py OUT/case_K.pkl LABEL \
        PARAM=V1,V2,...

The pickle is written by ``bench/rediagnose_variant_case.py``. For candidate LABEL with
its parameter PARAM set to each value (the other parameters at their null values), prints
the change of the diagnosis's whitened sum of squares on the training and held-out rows
against the value 0, with residuals as fractions of the reading's 10 s moving mean
(``BagData.residuals``, today's definition) and of the reading itself (the old one).
"""

from __future__ import annotations

import json
import pickle
import sys

import numpy as np

from gt_twin.gap import candidates as C
from gt_twin.gap.noise import PENALTY
from gt_twin.gap.twin import at_measurements


def main(argv: list[str]) -> int:
    if len(argv) != 3 or "=" not in argv[2]:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        with open(argv[0], "rb") as fh:
            ctx = pickle.load(fh)["d"].context
    except (OSError, pickle.UnpicklingError, EOFError, KeyError, TypeError,
            AttributeError) as exc:
        print(f"residual_scale_check: {argv[0]} is not a pickle of "
              f"rediagnose_variant_case.py ({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    by_label = {c.label: c for c in C.library_candidates(tuple({sh for _, sh in C.SHAPES}))}
    cand = by_label.get(argv[1])
    param, _, vals = argv[2].partition("=")
    if cand is None or param not in cand.null_values():
        print(f"residual_scale_check: no candidate {argv[1]!r} with parameter {param!r}",
              file=sys.stderr)
        return 2
    try:
        values = [float(v) for v in vals.split(",")]
    except ValueError as exc:
        print(f"residual_scale_check: values are numbers ({exc})", file=sys.stderr)
        return 2
    bag, noise = ctx.bag, ctx.noise
    off = ctx.offset if ctx.offset is not None else 0.0

    def sums(v: float, old: bool) -> tuple[float, float]:
        run = ctx.run(cand, {**cand.null_values(), param: v}, full=True)
        Ys, ok = at_measurements(run, bag.ty)
        with np.errstate(divide="ignore", invalid="ignore"):
            R = ((bag.Y - Ys) / bag.Y if old else bag.residuals(Ys)) - off
        R[~ok] = PENALTY
        return tuple(float(np.sum(noise.whiten(R, rows) ** 2))
                     for rows in (ctx.train, ctx.test))

    for old in (False, True):
        s0 = sums(0.0, old)
        for v in values:
            s = sums(v, old)
            print(json.dumps({"label": cand.label, param: v,
                              "residual": "(y - y_twin) / y" if old else
                              "(y - y_twin) / mean_10s(y)",
                              "dS_train": round(s[0] - s0[0], 1),
                              "dS_test": round(s[1] - s0[1], 1)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
