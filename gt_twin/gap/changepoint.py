"""Multiple change points of a (multi-channel) series, steps and slopes: PELT, BIC penalty.

Method: the Pruned Exact Linear Time search of Killick, Fearnhead & Eckley (2012, "Optimal
detection of changepoints with a linear computational cost", J. Am. Stat. Assoc.
107:1590-1598) minimises  sum over segments of C(segment) + beta per change,  with the
Gaussian cost of a constant mean per channel, C = sum_c sum_t (x_ct - mean_c)^2 / s_c^2,
and a BIC-type penalty beta = PEN_MULT (d + 1) log n (d channels: one new mean per channel
plus the location per change; Schwarz 1978). The cost is exact (the optimal segmentation
for this objective), the pruning keeps it near-linear when changes are not rare.

Autocorrelation: hourly residuals are strongly correlated (lag-1 rho ~ 0.9), so the white
variance would make every slow wander a "change". The scale s_c^2 is a long-run variance,
the larger of two estimates: the AR(1) one, sigma^2 (1 + rho) / (1 - rho) (the penalty
inflated by the measured lag-1 correlation; exact for AR(1) noise), and ``block`` x the
variance of means of ``block`` rows, estimated robustly from the differences of
consecutive block means (MAD; the rare steps do not move it), which also takes in the
daily and weekly structure of real residuals that the AR(1) model misses. The
lag-1 rho = 1 - var(dx) / (2 var x) (robust variances; var x from differences at lag
``block``, where the correlation has died out, so the rare steps hardly move it) and the
AR(1) inflation (1 + rho) / (1 - rho) are reported for comparison.

Per change: the size per channel (mean after - mean before over the adjacent segments) with
its standard error s_c sqrt(1/n_a + 1/n_b), and the location's uncertainty from the
likelihood profile of one change between the neighbouring change points (weights
exp(-Delta C / 2), the central ``LEVEL`` interval).

Changes of slope (:func:`segment_trend`): the same PELT on the discontinuous
piecewise-linear cost, C = sum_c sum_t (x_ct - a_c - b_c t)^2 / s_c^2 (a least-squares
line per segment and channel; segment-additive, so PELT stays exact and the K = 0 pruning
holds), penalty PEN_MULT (2 d + 1) log n (a new level and a new slope per channel plus the
location). The model nests steps and kinks; each change is then classified: ``"slope"``
when the slope change alone pays its BIC price (sum over channels of z^2 > d log n, z =
slope change / its standard error s_c sqrt(1/Stt_b + 1/Stt_a)) and a continuous kink
fits the two adjacent segments better than a step, else ``"step"`` (a step whose
neighbour was missed leaves a ramp on one side: without the second rule it reads as a
slope change). A
continuous kink (Fearnhead, Maidstone & Letchford 2019, "Detecting changes in slope with
an L0 penalty", J. Comput. Graph. Stat. 28:265-275, CPOP) would cost d log n less per change
but is not segment-additive (it needs functional pruning over the value at the kink).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from gt_twin.gap.stats import robust_std

PEN_MULT = 1.0  # x (d + 1) log n
LEVEL = 0.9  # central probability of the location interval
BLOCK_MULT = 4  # block of the long-run variance = BLOCK_MULT x the minimum segment
TREND_BIN = 24  # rows per mean the slope search runs on
TREND_BLOCK = 192  # rows, default block of the long-run variance for the slope search


def _rvar(d: np.ndarray) -> float:
    return robust_std(d) ** 2


@dataclass
class NoiseScale:
    """Per channel: white sd, lag-1 rho, AR(1) inflation and the long-run variance used."""

    sd: np.ndarray
    rho: np.ndarray
    ar1_inflation: np.ndarray
    lr_var: np.ndarray  # long-run variance (the cost's s^2), data units^2
    block: int

    def summary(self) -> dict:
        return {"sd": self.sd.tolist(), "rho_lag1": self.rho.tolist(),
                "ar1_inflation": self.ar1_inflation.tolist(),
                "long_run_sd": np.sqrt(self.lr_var).tolist(),
                "long_run_inflation": (self.lr_var / self.sd ** 2).tolist(),
                "block_rows": self.block}


def noise_scale(X: np.ndarray, block: int) -> NoiseScale:
    """Robust noise scale of each column of X (n, d); see the module docstring."""
    X = np.atleast_2d(X.T).T
    sd, rho, infl, lr = [], [], [], []
    for c in range(X.shape[1]):
        x = X[:, c]
        v1, vk = _rvar(np.diff(x)), _rvar(x[block:] - x[:-block])
        s2 = max(vk / 2.0, v1 / 2.0)  # var(x_t+k - x_t) = 2 sigma^2 (1 - rho_k), rho_k ~ 0
        r = min(max(1.0 - v1 / (2.0 * s2), 0.0), 0.995) if s2 > 0 else 0.0
        nb = x.size // block
        m = np.nanmean(x[:nb * block].reshape(nb, block), axis=1) if nb >= 4 else x
        vlr = block * _rvar(np.diff(m)) / 2.0 if nb >= 4 else s2 * (1 + r) / (1 - r)
        sd.append(math.sqrt(s2))
        rho.append(r)
        infl.append((1 + r) / (1 - r))
        lr.append(max(vlr, s2 * (1 + r) / (1 - r)))
    return NoiseScale(np.array(sd), np.array(rho), np.array(infl), np.array(lr), block)


def penalty(n: int, d: int, mult: float = PEN_MULT) -> float:
    """BIC-type penalty per change: mult (d + 1) log n."""
    return mult * (d + 1) * math.log(max(n, 2))


def penalty_trend(n: int, d: int, mult: float = PEN_MULT) -> float:
    """BIC-type penalty per change of the piecewise-linear model: mult (2 d + 1) log n (a new
    level and a new slope per channel, plus the location)."""
    return mult * (2 * d + 1) * math.log(max(n, 2))


class _Cost:
    """Segment costs from cumulative sums (scaled columns, NaN rows contribute zero).

    ``trend`` False: residual sum of squares about the segment mean; True: about the
    segment's least-squares line (time in units of the series length, so the sums stay
    O(n)). ``P`` stacks the cumulative sums of 1, x, x^2 (and t, t^2, t x) per channel."""

    def __init__(self, Z: np.ndarray, trend: bool = False):
        ok = np.isfinite(Z)
        Z0 = np.where(ok, Z, 0.0)
        n, d = Z.shape
        t = np.broadcast_to((np.arange(n, dtype=float) / max(n, 1))[:, None], (n, d)) * ok
        terms = [ok.astype(float), Z0, Z0 * Z0] + ([t, t * t, t * Z0] if trend else [])
        self.trend = trend
        self.P = np.stack([np.vstack([np.zeros(d), np.cumsum(a, axis=0)]) for a in terms])

    def __call__(self, s: np.ndarray | int, t: np.ndarray | int) -> np.ndarray:
        """Cost of the segments [s, t) (arrays broadcast)."""
        s, t = np.atleast_1d(s), np.atleast_1d(t)
        D = self.P[:, t] - self.P[:, s]
        n = np.maximum(D[0], 1.0)
        c = D[2] - D[1] * D[1] / n
        if self.trend:
            ctt = D[4] - D[3] * D[3] / n
            ctx = D[5] - D[3] * D[1] / n
            c = c - np.where(ctt > 1e-300, ctx * ctx / np.maximum(ctt, 1e-300), 0.0)
        return np.sum(c, axis=-1)


@njit(cache=True)
def _pelt(P, beta, min_size, trend):  # pragma: no cover - jitted
    n = P.shape[1] - 1
    d = P.shape[2]
    F = np.full(n + 1, np.inf)
    F[0] = -beta
    last = np.zeros(n + 1, dtype=np.int64)
    cand = np.zeros(n + 1, dtype=np.int64)
    c = np.zeros(n + 1)
    m = 1  # candidates: cand[:m]
    for t in range(min_size, n + 1):
        s_new = t - min_size
        if s_new >= min_size:  # every candidate leaves at least min_size rows to t
            cand[m] = s_new
            m += 1
        best = np.inf
        for i in range(m):
            s = cand[i]
            v = F[s]
            for j in range(d):
                k = max(P[0, t, j] - P[0, s, j], 1.0)
                a = P[1, t, j] - P[1, s, j]
                v += P[2, t, j] - P[2, s, j] - a * a / k
                if trend:
                    st = P[3, t, j] - P[3, s, j]
                    ctt = P[4, t, j] - P[4, s, j] - st * st / k
                    ctx = P[5, t, j] - P[5, s, j] - st * a / k
                    if ctt > 1e-300:
                        v -= ctx * ctx / ctt
            c[i] = v
            if v < best:
                best = v
                last[t] = s
        F[t] = best + beta
        k = 0
        for i in range(m):  # PELT pruning (K = 0 for these costs)
            if c[i] <= F[t]:
                cand[k] = cand[i]
                k += 1
        m = k
    return last


def pelt(Z: np.ndarray, beta: float, min_size: int, trend: bool = False) -> list[int]:
    """Optimal change points (segment starts, excluding 0) of the scaled series Z (n, d);
    ``trend``: of the piecewise-linear (discontinuous) model, else of the mean."""
    Z = np.atleast_2d(Z.T).T
    n = Z.shape[0]
    if n < 2 * min_size:
        return []
    cost = _Cost(Z, trend)
    last = _pelt(cost.P, float(beta), int(min_size), bool(trend))
    cps = []
    t = n
    while t > 0:
        t = int(last[t])
        if t > 0:
            cps.append(t)
    return sorted(cps)


@dataclass
class Change:
    """One change point: start row of the new segment, sizes per channel, uncertainty."""

    index: int
    size: np.ndarray  # per channel, data units (after - before)
    se: np.ndarray
    interval: tuple[int, int]  # central LEVEL interval of the location (rows)
    before: tuple[int, int]  # adjacent segments [start, end)
    after: tuple[int, int]

    @property
    def z(self) -> np.ndarray:
        return self.size / self.se


@dataclass
class Segmentation:
    changes: list[Change]
    scale: NoiseScale
    beta: float
    n: int
    min_size: int
    extra: dict = field(default_factory=dict)

    def stable_stretches(self, k: int = 5) -> list[tuple[int, int]]:
        """The ``k`` longest segments [start, end) between change points."""
        edges = [0] + [c.index for c in self.changes] + [self.n]
        segs = list(zip(edges[:-1], edges[1:], strict=True))
        return sorted(segs, key=lambda s: s[0] - s[1])[:k]


def _profile(cost: _Cost, a: int, b: int, min_size: int) -> tuple[int, int]:
    taus = np.arange(a + min_size, b - min_size + 1)
    if taus.size == 0:
        return (a, b)
    c = cost(a, taus) + cost(taus, b)
    w = np.exp(-(c - c.min()) / 2.0)
    cw = np.cumsum(w) / w.sum()
    lo = taus[min(int(np.searchsorted(cw, (1 - LEVEL) / 2)), taus.size - 1)]
    hi = taus[min(int(np.searchsorted(cw, 1 - (1 - LEVEL) / 2)), taus.size - 1)]
    return (int(lo), int(hi))


def segment(X: np.ndarray, min_size: int, block: int | None = None,
            scale: NoiseScale | None = None, beta: float | None = None,
            pen_mult: float = PEN_MULT) -> Segmentation:
    """Change points in the mean of X (n, d) (NaN rows allowed, they carry no cost).

    ``scale`` (default :func:`noise_scale` with ``block`` = ``min_size``) and ``beta``
    (default :func:`penalty` of n, d) may be given, so windows of a series are segmented at
    the same threshold as the whole."""
    X = np.atleast_2d(np.asarray(X, dtype=float).T).T
    n, d = X.shape
    sc = scale or noise_scale(X, block or BLOCK_MULT * min_size)
    b = beta if beta is not None else penalty(n, d, pen_mult)
    Z = X / np.sqrt(sc.lr_var)
    cps = pelt(Z, b, min_size)
    cost = _Cost(Z)
    edges = [0] + cps + [n]
    out = []
    for i, t in enumerate(cps):
        a, e = edges[i], edges[i + 2]
        xb, xa = X[a:t], X[t:e]
        nb = np.maximum(np.sum(np.isfinite(xb), axis=0), 1)
        na = np.maximum(np.sum(np.isfinite(xa), axis=0), 1)
        size = np.nanmean(xa, axis=0) - np.nanmean(xb, axis=0)
        se = np.sqrt(sc.lr_var * (1.0 / na + 1.0 / nb))
        out.append(Change(t, size, se, _profile(cost, a, e, min_size), (a, t), (t, e)))
    return Segmentation(out, sc, b, n, min_size)


# ---------------------------------------------------------------------- changes of slope
@dataclass
class TrendChange:
    """One change of the piecewise-linear model at row ``index`` (start of the new segment):
    per channel the slopes before / after (data units per row) with standard errors, the
    jump of the fitted lines at ``index`` with its standard error, and the ``kind``:
    ``"slope"`` when the slope change alone pays its BIC price (sum of z^2 over the
    channels > d log n) and a continuous kink at ``index`` fits the two segments better
    than a step (:func:`_kink_beats_step`), else ``"step"``."""

    index: int
    slope_before: np.ndarray
    slope_after: np.ndarray
    slope_se_before: np.ndarray
    slope_se_after: np.ndarray
    jump: np.ndarray
    jump_se: np.ndarray
    interval: tuple[int, int]
    before: tuple[int, int]
    after: tuple[int, int]
    kind: str

    @property
    def slope_change(self) -> np.ndarray:
        return self.slope_after - self.slope_before

    @property
    def slope_se(self) -> np.ndarray:
        return np.hypot(self.slope_se_before, self.slope_se_after)

    @property
    def slope_z(self) -> np.ndarray:
        return self.slope_change / self.slope_se

    @property
    def jump_z(self) -> np.ndarray:
        return self.jump / self.jump_se


@dataclass
class TrendSegmentation:
    changes: list[TrendChange]
    scale: NoiseScale
    beta: float
    n: int
    min_size: int

    @property
    def slopes(self) -> list[TrendChange]:
        return [c for c in self.changes if c.kind == "slope"]


def line_fit(x: np.ndarray, a: int, b: int, at: float) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray, np.ndarray]:
    """Least-squares line per column of x[a:b] (NaN rows left out), time in rows: slope (per
    row), value at row ``at``, and the factors 1 / sum (t - tbar)^2 and
    1 / n + (at - tbar)^2 / sum (t - tbar)^2 that give their variances times s^2."""
    seg = x[a:b]
    t = np.arange(a, b, dtype=float)[:, None]
    ok = np.isfinite(seg)
    n = np.maximum(ok.sum(axis=0), 1)
    tb = np.sum(np.where(ok, t, 0.0), axis=0) / n
    xb = np.sum(np.where(ok, seg, 0.0), axis=0) / n
    dt = np.where(ok, t - tb, 0.0)
    stt = np.maximum(np.sum(dt * dt, axis=0), 1e-300)
    b1 = np.sum(dt * np.where(ok, seg - xb, 0.0), axis=0) / stt
    return b1, xb + b1 * (at - tb), 1.0 / stt, 1.0 / n + (at - tb) ** 2 / stt


def _kink_beats_step(Z: np.ndarray, tau: int) -> bool:
    """On the scaled rows Z of two adjacent segments (change at ``tau``): does a continuous
    kink (line + (t - tau)+) fit better than a step (line + 1{t >= tau}), summed over the
    channels? Both have the same number of parameters."""
    t = np.arange(Z.shape[0], dtype=float) / max(Z.shape[0], 1)
    t0 = tau / max(Z.shape[0], 1)
    rss = np.zeros(2)
    for j in range(Z.shape[1]):
        ok = np.isfinite(Z[:, j])
        for k, extra in enumerate((np.maximum(t - t0, 0.0), (t >= t0).astype(float))):
            A = np.column_stack([np.ones(t.size), t, extra])[ok]
            _, res, *_ = np.linalg.lstsq(A, Z[ok, j], rcond=None)
            rss[k] += float(res[0]) if res.size else 0.0
    return bool(rss[0] < rss[1])


def _refine(cps: list[int], cost: _Cost, n: int, w: int, beta: float,
            min_size: int) -> list[int]:
    """Back on the rows after the binned search: each change moved to its best row within
    ``w`` of the bin edge (neighbours fixed), then changes whose removal raises the row cost
    by less than ``beta`` dropped, smallest first (a step inside a bin leaves a short
    corrective segment on the bin grid)."""
    cps = list(cps)
    for i in range(len(cps)):  # neighbours may come closer than min_size by < w rows
        a = (cps[i - 1] if i else 0) + min(min_size, w)
        e = (cps[i + 1] if i + 1 < len(cps) else n) - min(min_size, w)
        taus = np.arange(max(cps[i] - w, a), min(cps[i] + w, e) + 1)
        if taus.size:
            lo, hi = (cps[i - 1] if i else 0), (cps[i + 1] if i + 1 < len(cps) else n)
            cps[i] = int(taus[np.argmin(cost(lo, taus) + cost(taus, hi))])
    while cps:
        edges = [0] + cps + [n]
        gain = [float(cost(edges[i], edges[i + 2])[0] - cost(edges[i], edges[i + 1])[0]
                      - cost(edges[i + 1], edges[i + 2])[0]) for i in range(len(cps))]
        k = int(np.argmin(gain))
        if gain[k] >= beta:
            break
        cps.pop(k)
    return cps


def bin_means(X: np.ndarray, width: int) -> np.ndarray:
    """NaN-aware means of consecutive ``width`` rows (the last bin may be shorter)."""
    n, d = X.shape
    k = -(-n // width)
    Y = np.full((k * width, d), np.nan)
    Y[:n] = X
    Y = Y.reshape(k, width, d)
    ok = np.isfinite(Y)
    cnt = ok.sum(axis=1)
    return np.where(cnt > 0, np.where(ok, Y, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.nan)


def segment_trend(X: np.ndarray, min_size: int, scale: NoiseScale | None = None,
                  beta: float | None = None, block: int | None = None,
                  pen_mult: float = PEN_MULT, width: int = TREND_BIN) -> TrendSegmentation:
    """Changes of level and/or slope of X (n, d): PELT on the discontinuous piecewise-linear
    Gaussian cost (a least-squares line per segment and channel, scaled by the long-run
    variance), penalty :func:`penalty_trend` of n rows; each change classified step / slope.

    The search runs on means of ``width`` rows (the long-run variance of such means is
    lr_var / width; a slope change is located to hundreds of rows, so the bin costs no
    resolution, and the search is width^2 times cheaper), then refined on the rows
    (:func:`_refine`); slopes, jumps and the location interval are in rows, the lines
    fitted on the rows themselves. ``scale``
    default: :func:`noise_scale` with ``block`` (default :data:`TREND_BLOCK`): a block of
    the order of the trend segments would take the trend for noise."""
    X = np.atleast_2d(np.asarray(X, dtype=float).T).T
    n, d = X.shape
    sc = scale or noise_scale(X, block or TREND_BLOCK)
    b = beta if beta is not None else penalty_trend(n, d, pen_mult)
    w = max(int(width), 1)
    Zb = bin_means(X, w) / np.sqrt(sc.lr_var / w)
    mb = max(-(-min_size // w), 2)
    cost = _Cost(X / np.sqrt(sc.lr_var), trend=True)
    cps = _refine([c * w for c in pelt(Zb, b, mb, trend=True)], cost, n, w, b, min_size)
    edges = [0] + cps + [n]
    out = []
    for i, t in enumerate(cps):
        a, e = edges[i], edges[i + 2]
        sb, vb, fsb, fvb = line_fit(X, a, t, t)
        sa, va, fsa, fva = line_fit(X, t, e, t)
        ssb, ssa = np.sqrt(sc.lr_var * fsb), np.sqrt(sc.lr_var * fsa)
        chi_slope = float(np.sum((sa - sb) ** 2 / (ssb ** 2 + ssa ** 2)))
        kind = "slope" if chi_slope > d * math.log(max(n, 2)) and \
            _kink_beats_step(X[a:e] / np.sqrt(sc.lr_var), t - a) else "step"
        out.append(TrendChange(t, sb, sa, ssb, ssa, va - vb, np.sqrt(sc.lr_var * (fvb + fva)),
                               _profile(cost, a, e, min_size), (a, t), (t, e), kind))
    return TrendSegmentation(out, sc, b, n, min_size)
