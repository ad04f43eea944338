"""WHERE the gap lies: regimes, bands, trends and signatures of the residuals.

All statistics are of the null residuals (the twin as it is) on the used rows (after the
settling time), per measured channel, in fractions:

- **regimes**: transient rows are those where a rolling std (``WINDOW_S``) of Ngen, Wf or
  IGV exceeds ``TRANSIENT_SIGMA`` times its noise level, dilated by ``SETTLE_AFTER_S``
  (lags and soakage outlast the input change); steady = the rest;
- **bands**: load bands (fractions of the design output) and ambient temperature terciles;
- **trend**: the GLS slope per hour with its standard error (from the noise tests);
- **signatures**: the correlation of the high-passed residual with the time derivative of
  the simulated channel and of the inputs at lags of +-``MAX_LAG_S`` (lags, missing
  dynamics, thermocouple lag: residual ~ -tau dy/dt / y), the slope of the residual on
  the derivative (an equivalent time constant), correlations of block means with T0, P0,
  extra channels (humidity, dP_filter, P_back) and time, and the gas-path analysis
  (:mod:`gt_twin.gap.gpa`) of the steady mean residual.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gt_twin.gap import gpa
from gt_twin.gap.data import BagData
from gt_twin.gap.noise import NoiseModel
from gt_twin.gap.stats import dilate, highpass_std, rolling_mean, rolling_std
from gt_twin.gap.twin import TwinSpec

WINDOW_S = 30.0
TRANSIENT_SIGMA = 4.0
SETTLE_AFTER_S = 60.0
MAX_LAG_S = 30.0
HIGHPASS_S = 60.0
BLOCK_S = 30.0
LOAD_EDGES = (0.0, 0.6, 0.8, 0.95, 10.0)  # fractions of the design output
MIN_STEADY_ROWS = 50  # fewer steady rows: the gas-path analysis uses all rows (quasi-steady)
CHI2_GPA = 25.0  # chi2 (5 dof) of the steady mean residual above which GPA is reported


def _mean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else None


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def transient_mask(bag: BagData) -> np.ndarray:
    """Transient measurement rows, detected from the inputs (see module docstring)."""
    dt = float(np.median(np.diff(bag.tu)))
    w = max(int(round(WINDOW_S / dt)), 3)
    flag = np.zeros(bag.tu.size, dtype=bool)
    for name in ("Ngen", "Wf", "IGV"):
        x = bag.input(name)
        s = highpass_std(x)
        if not math.isfinite(s) or s <= 0.0:
            s = 1e-9 * max(abs(float(np.nanmean(x))), 1.0)
        flag |= rolling_std(x, w) > TRANSIENT_SIGMA * s
    flag = dilate(flag, 0, int(round(SETTLE_AFTER_S / dt)))
    k = np.clip(np.searchsorted(bag.tu, bag.ty, side="right") - 1, 0, bag.tu.size - 1)
    return flag[k]


def _group_stats(R: np.ndarray, sel: np.ndarray, noise: NoiseModel) -> dict[str, Any]:
    out: dict[str, Any] = {"rows": int(sel.sum())}
    for k, c in enumerate(noise.names):
        m, r = _mean(R[sel, k]), _rms(R[sel, k])
        out[c] = {"mean": m, "rms": r,
                  "mean_in_noise": None if m is None else m / noise.total[c]}
    return out


def regimes(R: np.ndarray, rows: np.ndarray, trans: np.ndarray, noise: NoiseModel) -> dict:
    return {"transient_fraction": float(np.mean(trans[rows])) if rows.any() else 0.0,
            "steady": _group_stats(R, rows & ~trans, noise),
            "transient": _group_stats(R, rows & trans, noise)}


def bands(bag: BagData, R: np.ndarray, rows: np.ndarray, noise: NoiseModel,
          ngen_des: float) -> dict:
    """Residual means per load band and per ambient-temperature tercile."""
    u = bag.inputs_at(bag.ty)
    load = bag.ngen_at(bag.ty) / ngen_des
    out: dict[str, Any] = {"load": [], "T0": []}
    for lo, hi in zip(LOAD_EDGES[:-1], LOAD_EDGES[1:], strict=True):
        sel = rows & (load >= lo) & (load < hi)
        if sel.sum() >= max(20, 0.05 * rows.sum()):
            out["load"].append({"band": [lo, min(hi, float(load[rows].max()))],
                                **_group_stats(R, sel, noise)})
    T0 = u[:, bag.inputs.index("T0")]
    if rows.any() and np.ptp(T0[rows]) > 1.0:
        q = np.quantile(T0[rows], [0.0, 1 / 3, 2 / 3, 1.0])
        for a, b in zip(q[:-1], q[1:], strict=True):
            sel = rows & (a <= T0) & (b >= T0)
            out["T0"].append({"band_K": [float(a), float(b)], **_group_stats(R, sel, noise)})
    return out


def _gradient(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """dy/dt on stamps t (s) that may repeat (a damaged or bursty bag): samples sharing a
    stamp are averaged, the derivative is taken on the distinct stamps and mapped back (a
    repeated stamp would otherwise divide by zero)."""
    tu, inv, cnt = np.unique(t, return_inverse=True, return_counts=True)
    if tu.size < 2:
        return np.zeros_like(y)
    yu = np.bincount(inv, weights=y) / cnt
    return np.gradient(yu, tu)[inv]


def _xcorr(x: np.ndarray, d: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """Correlation of x[t] with d[t - lag] for each lag (samples)."""
    out = np.zeros(lags.size)
    n = x.size
    for i, L in enumerate(lags):
        if n - abs(int(L)) < 10:   # a short bag: too few pairs at this lag
            continue
        if L >= 0:
            a, b = x[L:], d[:n - L]
        else:
            a, b = x[:n + L], d[-L:]
        sa, sb = np.std(a), np.std(b)
        if sa > 0 and sb > 0:
            out[i] = float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb))
    return out


def derivative_signatures(bag: BagData, R: np.ndarray, Ys: np.ndarray, rows: np.ndarray
                          ) -> dict:
    """Lag correlations of high-passed residuals with derivatives (see module docstring)."""
    t = bag.ty
    dt = float(np.median(np.diff(t)))
    hp = max(int(round(HIGHPASS_S / dt)), 3)
    sm = max(int(round(1.0 / dt)), 1)
    step = max(int(round(1.0 / dt)), 1)
    lags = np.arange(-int(MAX_LAG_S / dt), int(MAX_LAG_S / dt) + 1, step)
    u = bag.inputs_at(t)
    regs = {f"d{c}_sim/dt": Ys[:, k] for k, c in enumerate(bag.channels)}
    regs.update({f"d{c}/dt": u[:, bag.inputs.index(c)] for c in ("Wf", "IGV")})
    regs["dNgen/dt"] = bag.ngen_at(t)
    der = {}
    for name, y in regs.items():
        ys = rolling_mean(np.where(np.isfinite(y), y, np.nanmean(y)), sm)
        der[name] = _gradient(ys, t)
    out: dict[str, Any] = {"lags_s": (lags * dt).tolist()}
    for k, c in enumerate(bag.channels):
        r = np.where(np.isfinite(R[:, k]), R[:, k], 0.0)
        x = (r - rolling_mean(r, hp))[rows]
        best = None
        curves = {}
        for name in dict.fromkeys((f"d{c}_sim/dt", "dNgen/dt", "dWf/dt", "dIGV/dt")):
            d = der[name][rows]
            cc = _xcorr(x, d, lags)
            curves[name] = cc.tolist()
            i = int(np.argmax(np.abs(cc)))
            if best is None or abs(cc[i]) > abs(best["corr"]):
                best = {"regressor": name, "corr": float(cc[i]), "lag_s": float(lags[i] * dt)}
        d = der[f"d{c}_sim/dt"][rows]
        y = Ys[rows, k]
        z = d / np.where(np.abs(y) > 0, y, 1.0)
        tau = -float(np.dot(x, z) / np.dot(z, z)) if np.dot(z, z) > 0 else None
        out[c] = {"best": best, "equivalent_lag_s": tau, "curves": curves}
    return out


def _blocks(x: np.ndarray, B: int) -> np.ndarray:
    n = x.size // B
    return np.nanmean(x[:n * B].reshape(n, B), axis=1) if n else np.zeros(0)


def ambient_signatures(bag: BagData, R: np.ndarray, rows: np.ndarray) -> dict:
    """Correlations (and slopes) of residual block means with ambient, extras and time."""
    t = bag.ty[rows]
    dt = float(np.median(np.diff(bag.ty)))
    B = max(int(round(BLOCK_S / dt)), 1)
    u = bag.inputs_at(bag.ty)[rows]
    drivers = {"T0": u[:, 0], "P0": u[:, 1], "time_h": t / 3600.0,
               "Ngen": bag.ngen_at(bag.ty)[rows]}
    k_ex = np.clip(np.searchsorted(bag.tu, bag.ty, side="right") - 1, 0, bag.tu.size - 1)
    for name, v in bag.extras.items():
        drivers[name] = v[k_ex][rows]
    bd = {n: _blocks(v, B) for n, v in drivers.items()}
    out: dict[str, Any] = {}
    for k, c in enumerate(bag.channels):
        rb = _blocks(R[rows, k], B)
        res = {}
        for n, v in bd.items():
            ok = np.isfinite(rb) & np.isfinite(v)
            if ok.sum() < 5 or np.std(v[ok]) == 0 or np.std(rb[ok]) == 0:
                continue
            cc = float(np.corrcoef(rb[ok], v[ok])[0, 1])
            slope = float(np.polyfit(v[ok], rb[ok], 1)[0])
            res[n] = {"corr": cc, "slope": slope}
        out[c] = res
    return out


def gas_path(bag: BagData, R: np.ndarray, steady: np.ndarray, noise: NoiseModel,
             spec: TwinSpec) -> dict:
    """Single-component gas-path analysis of the steady mean residual."""
    if steady.sum() < 10:
        return {"note": "no steady rows"}
    u = np.median(bag.inputs_at(bag.ty[steady]), axis=0)
    u_si = dict(zip(bag.inputs, u.tolist(), strict=True))
    chans = bag.channels
    try:
        H, names, _ = gpa.influence(spec.engine, spec.factors, u_si, spec.mode)
    except ValueError as exc:
        return {"note": str(exc)}
    r = np.array([np.nanmean(R[steady, k]) for k in range(len(chans))])
    n = max(int(steady.sum()), 1)
    se = np.array([noise.total[c] * math.sqrt(noise.channels[c].S[0] /
                                               max(float(np.mean(noise.channels[c].S)), 1e-300)
                                               / n) for c in chans])
    scale = np.array([noise.total[c] for c in chans])
    fits = gpa.isolate(H, names, r, se, scale)
    chi2 = float(np.sum((r / se) ** 2))
    return {"chi2_mean": chi2, "significant": bool(chi2 > CHI2_GPA), "operating_point": u_si,
            "mean_residual": dict(zip(chans, r.tolist(), strict=True)),
            "std_error": dict(zip(chans, se.tolist(), strict=True)),
            "influence": {f: dict(zip(chans, H[:, j].tolist(), strict=True))
                          for j, f in enumerate(names)},
            "components": fits}


def summary(res: dict, tests: dict, noise: NoiseModel) -> list[str]:
    """A few plain sentences on where the gap lies (residuals in % of the measured value)."""
    lines = []
    steady = res["regimes"]["steady"]
    big = sorted(noise.names, key=lambda c: -abs(steady[c]["mean_in_noise"] or 0.0))
    for c in big[:3]:
        st = res["regimes"]["steady"][c]
        tr = res["regimes"]["transient"][c]
        if st["mean"] is None:
            continue
        lines.append(f"{c}: steady mean residual {100 * st['mean']:+.3f} % "
                     f"({st['mean_in_noise']:+.1f} noise levels), transient RMS "
                     f"{100 * (tr['rms'] or 0):.3f} % vs noise {100 * noise.total[c]:.3f} %")
    for c, t in tests.items():
        if t["trend_se"] and abs(t["trend_per_h"]) > 4 * t["trend_se"]:
            lines.append(f"{c}: trend {100 * t['trend_per_h']:+.3f} %/h "
                         f"(+- {100 * t['trend_se']:.3f} %/h, GLS)")
    for c in noise.names:
        b = res["derivatives"][c]["best"]
        tau = res["derivatives"][c]["equivalent_lag_s"]
        if b and abs(b["corr"]) > 0.3:
            eq = f"; equivalent lag {tau:+.1f} s" if tau is not None else ""
            lines.append(f"{c}: high-passed residual correlates with {b['regressor']} "
                         f"(r = {b['corr']:+.2f} at lag {b['lag_s']:+.0f} s{eq})")
    comps = res["gas_path"].get("components") or []
    if comps and res["gas_path"].get("significant"):
        c0 = comps[0]
        ch = ", ".join(f"{k} {v:+.3%} +- {c0['std_error'][k]:.3%}"
                       for k, v in c0["change"].items())
        lines.append(f"gas-path analysis: {c0['component']} ({ch}) explains "
                     f"{c0['explained']:.0%} of the steady pattern")
    return lines


def analyse(bag: BagData, R0: np.ndarray, Ys: np.ndarray, noise: NoiseModel,
            rows: np.ndarray, spec: TwinSpec, tests: dict | None = None
            ) -> tuple[dict[str, Any], np.ndarray]:
    """The WHERE part of a diagnosis (JSON-ready) and the transient mask of the rows."""
    trans = transient_mask(bag)
    ngen_des = float(spec.engine.design["Ngen"])
    steady_rows = rows & ~trans
    quasi = steady_rows.sum() < max(MIN_STEADY_ROWS, 0.1 * rows.sum())
    if quasi:  # nothing held still long enough: quasi-steady analysis of all rows
        steady_rows = rows
    res: dict[str, Any] = {
        "regimes": regimes(R0, rows, trans, noise),
        "bands": bands(bag, R0, rows, noise, ngen_des),
        "trend": {c: {"per_h": t["trend_per_h"], "se": t["trend_se"]}
                  for c, t in (tests or {}).items()},
        "derivatives": derivative_signatures(bag, R0, Ys, rows),
        "ambient": ambient_signatures(bag, R0, rows),
        "gas_path": gas_path(bag, R0, steady_rows, noise, spec),
    }
    res["gas_path"]["rows"] = "all (few steady rows)" if quasi else "steady"
    res["summary"] = summary(res, tests or {}, noise)
    return res, trans
