"""Multiple change points in the mean of a (multi-channel) series: PELT, BIC penalty.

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


class _Cost:
    """Segment costs from cumulative sums (scaled columns, NaN rows contribute zero)."""

    def __init__(self, Z: np.ndarray):
        ok = np.isfinite(Z)
        Z0 = np.where(ok, Z, 0.0)
        self.S1 = np.vstack([np.zeros(Z.shape[1]), np.cumsum(Z0, axis=0)])
        self.S2 = np.vstack([np.zeros(Z.shape[1]), np.cumsum(Z0 * Z0, axis=0)])
        self.N = np.vstack([np.zeros(Z.shape[1]), np.cumsum(ok, axis=0)]).astype(float)

    def __call__(self, s: np.ndarray | int, t: np.ndarray | int) -> np.ndarray:
        """Cost of the segments [s, t) (arrays broadcast)."""
        s, t = np.atleast_1d(s), np.atleast_1d(t)
        n = np.maximum(self.N[t] - self.N[s], 1.0)
        s1 = self.S1[t] - self.S1[s]
        return np.sum(self.S2[t] - self.S2[s] - s1 * s1 / n, axis=-1)


@njit(cache=True)
def _pelt(S1, S2, N, beta, min_size):  # pragma: no cover - jitted
    n = S1.shape[0] - 1
    d = S1.shape[1]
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
                k = max(N[t, j] - N[s, j], 1.0)
                a = S1[t, j] - S1[s, j]
                v += S2[t, j] - S2[s, j] - a * a / k
            c[i] = v
            if v < best:
                best = v
                last[t] = s
        F[t] = best + beta
        k = 0
        for i in range(m):  # PELT pruning (K = 0 for this cost)
            if c[i] <= F[t]:
                cand[k] = cand[i]
                k += 1
        m = k
    return last


def pelt(Z: np.ndarray, beta: float, min_size: int) -> list[int]:
    """Optimal change points (segment starts, excluding 0) of the scaled series Z (n, d)."""
    Z = np.atleast_2d(Z.T).T
    n = Z.shape[0]
    if n < 2 * min_size:
        return []
    cost = _Cost(Z)
    last = _pelt(cost.S1, cost.S2, cost.N, float(beta), int(min_size))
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
