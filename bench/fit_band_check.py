"""Refit candidates of a re-diagnosed variant case in other fit bands (docs/gap.md §10,
session 9): what the steady-state fit band changes in one candidate's fit and score.

    PYTHONPATH=. .venv/bin/python bench/fit_band_check.py OUT/case_K.pkl LABEL[,LABEL...] \
        [BANDS] [--values JSON]

The pickle is written by ``bench/rediagnose_variant_case.py``. BANDS: comma-separated fit
bands in Hz, ``all`` for every frequency bin (default ``all,0.1``). Per candidate label and
band: the fitted parameters, the diagnosis's own held-out score (``scoring.score``: dbic,
shrinkage, material, significant) and the mean residual per channel on the training and
held-out rows (‰, relative to the reference; ``null`` the twin as it is). ``--values``
also scores fixed parameter values (a JSON object, e.g. the truth) without fitting.
"""

from __future__ import annotations

import json
import pickle
import sys

import numpy as np

from gt_twin.gap import candidates as C
from gt_twin.gap.scoring import score, significant, sums_of_squares


def main(argv: list[str]) -> int:
    values = None
    if "--values" in argv:
        k = argv.index("--values")
        try:
            values = json.loads(argv[k + 1])
        except (IndexError, json.JSONDecodeError) as exc:
            print(f"fit_band_check: --values needs a JSON object ({exc})", file=sys.stderr)
            return 2
        argv = argv[:k] + argv[k + 2:]
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[3].strip(), file=sys.stderr)
        return 2
    try:
        bands = [None if b == "all" else float(b)
                 for b in (argv[2] if len(argv) > 2 else "all,0.1").split(",")]
    except ValueError as exc:
        print(f"fit_band_check: BANDS are numbers (Hz) or 'all' ({exc})", file=sys.stderr)
        return 2
    try:
        with open(argv[0], "rb") as fh:
            d = pickle.load(fh)["d"]
    except (OSError, pickle.UnpicklingError, EOFError, KeyError, TypeError) as exc:
        print(f"fit_band_check: {argv[0]} is not a pickle of rediagnose_variant_case.py "
              f"({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    ctx = d.context
    by_label = {c.label: c for c in C.library_candidates(tuple({sh for _, sh in C.SHAPES}))}
    unknown = [lab for lab in argv[1].split(",") if lab not in by_label]
    if unknown:
        print(f"fit_band_check: unknown candidate {', '.join(unknown)}", file=sys.stderr)
        return 2
    R0, _ = ctx.residuals_of(ctx.base)
    S0 = sums_of_squares(R0, ctx.noise, ctx.train, ctx.test)
    n_cands = len(d.ranking)
    out = []

    def _means(R) -> dict:
        return {part: {c: round(float(np.nanmean(R[rows, k])) * 1e3, 2)
                       for k, c in enumerate(ctx.noise.names)}
                for part, rows in (("train", ctx.train), ("test", ctx.test))}

    def row(cand: C.Candidate, vals: dict, R, band: str) -> dict:
        lr_null = next((s.lr_null for s in d.ranking if s.label == cand.label), None)
        sc = score(cand.label, cand.name, vals, dict(cand.options), cand.n_params, R, R0, S0,
                   ctx.noise, ctx.train, ctx.test, lr_null=lr_null)
        r = {"label": cand.label, "band_hz": band, "values": vals, "dbic": sc.dbic,
             "shrinkage": sc.shrinkage, "left": sc.left, "material": sc.material,
             "significant": significant(sc, n_cands),
             "mean_permille": _means(R), "null_mean_permille": _means(R0)}
        print(json.dumps(r), flush=True)
        return r

    for lab in argv[1].split(","):
        cand = by_label[lab]
        for band in bands:
            ctx.fit_band_hz = band
            fr = C.fit_candidate(ctx, cand)
            out.append(row(cand, fr.values, fr.R, "all" if band is None else band))
        if values is not None:
            R, _ = ctx.residuals_of(ctx.run(cand, values, full=True))
            out.append(row(cand, values, R, "fixed"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
