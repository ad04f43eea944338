"""Checks of the reference's discrepancy model on re-diagnosed variant cases (docs/gap.md §10,
session 7): where its prediction departs from a case's raw residual, and what three ideas
(clamping IGV to the references' range given the load, the soak features) would change.

    PYTHONPATH=. .venv/bin/python bench/discrepancy_checks.py OUT/case_K.pkl [...]

The pickles are written by ``bench/rediagnose_variant_case.py``. Per case: the T7 residual
and the discrepancy's T7 prediction in 15 s means (‰), per reference the same against load
L, IGV I and T0 (30 s means), the case's IGV deviation from the references' I(L) (cubic
fit, in units of its scatter), and the sd / mean of the residual relative to the reference
per channel (‰) for the model as learned, with IGV clamped to the references' conditional
range, and with soak features L - lag_tau(L) for tau = 300 / 900 s and 200 / 600 s.
"""

from __future__ import annotations

import pickle
import sys

import numpy as np

from gt_twin.gap import discrepancy as DM
from gt_twin.gap.diagnosis import Options, baseline, twin_spec, widened
from gt_twin.model.engine import Engine


def _means(x: np.ndarray, n: int) -> np.ndarray:
    k = x.size // n
    return np.round([np.nanmean(x[i * n:(i + 1) * n]) * 1e3 for i in range(k)], 1)


def check(path: str, eng: Engine, opt: Options) -> None:
    with open(path, "rb") as fh:
        p = pickle.load(fh)
    d, ref = p["d"], p["ref"]
    ctx, disc = d.context, ref.discrepancy
    j = disc.channels.index("T7")
    R0 = d.series["R0"]
    rows = d.series["train"] | d.series["test"]
    print(f"== {path}: {d.verdict}")
    refs, Ls, Is = [], [], []
    for k, bag in enumerate(ref.bags):
        _, _, ok, R = baseline(bag, twin_spec(bag, widened(eng), ref.factors, opt))
        use = ok & (bag.ty >= bag.ty[0] + opt.settle_s)
        refs.append((bag, R, use))
        op = DM.operating_point(bag, bag.ty)
        M, _ = disc.predict(disc.features(bag, bag.ty))
        Xb, _ = DM.block_means(bag.ty[use], np.column_stack([op["L"][use], op["I"][use]]))
        Ls.append(Xb[:, 0])
        Is.append(Xb[:, 1])
        for i in range(bag.ty.size // 300):
            s = slice(i * 300, (i + 1) * 300)
            print(f"  ref{k} t {bag.ty[s][0] - bag.ty[0]:6.0f} s  L {op['L'][s].mean():.3f} "
                  f"I {op['I'][s].mean():.3f} T0 {op['T0'][s].mean():.2f}  T7 residual "
                  f"{np.nanmean(R[s, j]) * 1e3:6.2f}  predicted {np.nanmean(M[s, j]) * 1e3:6.2f}")
    X = disc.features(ctx.bag, ctx.bag.ty)
    M, _ = disc.predict(X)
    print("  case T7 residual (15 s, ‰)  ", _means(R0[:, j], 150))
    print("  case T7 predicted (15 s, ‰) ", _means(M[:, j], 150))
    L, Ig = np.concatenate(Ls), np.concatenate(Is)
    c = np.polyfit(L, Ig, 3)
    scatter = float(np.std(Ig - np.polyval(c, L)))
    op = DM.operating_point(ctx.bag, ctx.bag.ty)
    dev = op["I"] - np.polyval(c, op["L"])
    print(f"  case IGV - refs' I(L), in units of its scatter {scatter:.4f}:",
          np.round([dev[i * 150:(i + 1) * 150].mean() / scatter for i in range(dev.size // 150)],
                   1))
    # IGV clamped to the references' conditional range given the load
    c2 = np.polyfit(L, Ig, 2)
    dv = Ig - np.polyval(c2, L)
    nm = disc.names
    iL, iI, iI2, iLI = nm.index("L"), nm.index("I"), nm.index("I^2"), nm.index("L*I")
    Xc = X.copy()
    Ic = np.clip(np.polyval(c2, X[:, iL]) + np.clip(X[:, iI] - np.polyval(c2, X[:, iL]),
                                                     dv.min(), dv.max()), 0.0, 1.0)
    Xc[:, iI], Xc[:, iI2], Xc[:, iLI] = Ic, Ic ** 2, X[:, iL] * Ic
    Mc, _ = disc.predict(Xc)
    variants = {"as learned": M, "IGV clamped given L": Mc}
    for lags in ((300.0, 900.0), (200.0, 600.0)):
        dd = DM.learn(refs, refs[0][0].channels, lags)
        variants[f"soak {lags[0]:g}/{lags[1]:g} s"], _ = dd.predict(dd.features(ctx.bag,
                                                                                 ctx.bag.ty))
    for name, Mv in variants.items():
        D = (R0 - Mv)[rows]
        print(f"  {name:22s}", " ".join(f"{ch}: sd {np.nanstd(D[:, k]) * 1e3:5.2f} mean "
                                         f"{np.nanmean(D[:, k]) * 1e3:+6.2f}"
                                         for k, ch in enumerate(disc.channels)))


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[4].strip(), file=sys.stderr)
        return 2
    eng, opt = Engine(), Options()
    for path in argv:
        try:
            check(path, eng, opt)
        except (OSError, pickle.UnpicklingError, KeyError) as exc:
            print(f"discrepancy_checks: {path}: {exc}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
