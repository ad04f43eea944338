"""In-control average run lengths (ARL, in blocks) of the reference detectors and the
threshold solvers (docs/monitoring.md "Detectors and thresholds from a false-alarm rate").

- EWMA (Roberts 1959): Markov chain of Brook & Evans (1972), as in Lucas & Saccucci (1990,
  *Technometrics* 32:1).
- CUSUM (Page 1954), two-sided: Siegmund's approximation (Siegmund 1985).
- MEWMA (Lowry, Woodall, Champ & Rigdon 1992, *Technometrics* 34:46): the one-dimensional
  chain of Runger & Prabhu (1996, *JASA* 91:1701) in control, their two-dimensional chain
  off target (a day's offset).
- Day-to-day offsets: the ARL averaged (harmonic mean) over the offsets' distribution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

ARL_CAP = 1e13  # blocks; the chains lose precision beyond (~1.5 million years of 5 s)


def _phi(x: np.ndarray) -> np.ndarray:
    from scipy.special import ndtr

    return ndtr(x)


def ewma_arl(L: float, lam: float, m: int = 151, shift: float = 0.0) -> float:
    """ARL (blocks) of a two-sided EWMA of N(shift, 1) with limit L asymptotic sd
    (Brook & Evans 1972 Markov chain, ``m`` states; Lucas & Saccucci 1990)."""
    h = L * math.sqrt(lam / (2.0 - lam))
    w = 2.0 * h / m
    c = -h + w * (np.arange(m) + 0.5)
    lo = (c[None, :] - w / 2 - (1 - lam) * c[:, None]) / lam - shift
    hi = (c[None, :] + w / 2 - (1 - lam) * c[:, None]) / lam - shift
    P = _phi(hi) - _phi(lo)
    with np.errstate(all="ignore"):
        arl = float(np.linalg.solve(np.eye(m) - P, np.ones(m))[m // 2])
    return arl if math.isfinite(arl) and 0.0 < arl < ARL_CAP else ARL_CAP


def cusum_arl(h: float, k: float, shift: float = 0.0) -> float:
    """ARL (blocks) of a two-sided CUSUM of N(shift, 1): Siegmund's approximation per side,
    ARL = (exp(-2 D b) + 2 D b - 1) / (2 D^2), D = +-shift - k, b = h + 1.166."""
    b = h + 1.166

    def side(d: float) -> float:
        if abs(d) < 1e-9:
            return b * b
        x = -2.0 * d * b
        return (math.exp(min(x, 700.0)) - x - 1.0) / (2.0 * d * d)

    return min(1.0 / (1.0 / side(shift - k) + 1.0 / side(-shift - k)), ARL_CAP)


_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(9)  # nodes / weights for N(0, 1)
_GH_W = _GH_W / _GH_W.sum()


def offset_arl(arl: Any, sd: float) -> float:
    """The false-alarm ARL over days whose offset is N(0, sd^2) (in whitened units): the
    harmonic mean of arl(shift) over the offset (Gauss-Hermite, 9 nodes)."""
    if sd <= 0.0:
        return float(arl(0.0))
    rate = sum(w / max(arl(sd * x), 1.0) for x, w in zip(_GH_X, _GH_W, strict=True))
    return 1.0 / rate


def mewma_arl(H: float, lam: float, p: int, m: int = 120) -> float:
    """In-control ARL (blocks) of a MEWMA of p independent N(0, 1), signal at T^2 > H
    (T^2 = ||E||^2 (2 - lam) / lam): Runger & Prabhu (1996) chain on ||E||^2 / lam^2."""
    from scipy.stats import ncx2

    U = H * lam / (2.0 - lam) / lam ** 2  # limit on ||E||^2 / lam^2
    edges = np.linspace(0.0, U, m + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    nc = ((1.0 - lam) ** 2) * mid  # non-centrality of ||E_k||^2 / lam^2 given state i
    F = ncx2.cdf(edges[None, :], p, np.maximum(nc[:, None], 1e-12))
    P = np.diff(F, axis=1)
    with np.errstate(all="ignore"):
        arl = float(np.linalg.solve(np.eye(m) - P, np.ones(m))[0])
    return arl if math.isfinite(arl) and 0.0 < arl < ARL_CAP else ARL_CAP


def mewma_arl_shift(H: float, lam: float, p: int, d: float, m1: int = 35, m2: int = 25
                    ) -> float:
    """ARL (blocks) of a MEWMA of p independent N(mu, 1) with ||mu|| = d, signal at T^2 > H:
    the two-dimensional Markov chain of Runger & Prabhu (1996, JASA 91:1701) -- the EWMA's
    component along mu (a univariate EWMA of N(d, 1), ``m1`` cells) and the squared norm of
    the p - 1 others (non-central chi-square transitions, ``m2`` cells), the states inside
    the control region x^2 + y < U kept. d = 0 gives :func:`mewma_arl` (p > 1)."""
    from scipy.stats import ncx2

    if d <= 0.0 or p < 2:
        return mewma_arl(H, lam, p) if p >= 2 or d <= 0.0 else ewma_arl(
            math.sqrt(H), lam, 101, d)
    U = H * lam / (2.0 - lam)  # limit on ||E||^2
    a = math.sqrt(U)
    w1 = 2.0 * a / m1
    c1 = -a + w1 * (np.arange(m1) + 0.5)
    lo = (c1[None, :] - w1 / 2 - (1 - lam) * c1[:, None]) / lam - d
    hi = (c1[None, :] + w1 / 2 - (1 - lam) * c1[:, None]) / lam - d
    P1 = _phi(hi) - _phi(lo)
    e2 = np.linspace(0.0, U, m2 + 1)
    mid2 = 0.5 * (e2[1:] + e2[:-1])
    nc = ((1.0 - lam) / lam) ** 2 * mid2
    F = ncx2.cdf(e2[None, :] / lam ** 2, p - 1, np.maximum(nc[:, None], 1e-12))
    P2 = np.diff(F, axis=1)
    inside = ((c1[:, None] ** 2 + mid2[None, :]) < U).ravel()  # states kept
    P = np.kron(P1, P2)[np.ix_(inside, inside)]
    start = int(np.cumsum(inside)[int(np.argmin(np.abs(c1))) * m2]) - 1
    with np.errstate(all="ignore"):
        arl = float(np.linalg.solve(np.eye(P.shape[0]) - P, np.ones(P.shape[0]))[start])
    return arl if math.isfinite(arl) and 0.0 < arl < ARL_CAP else ARL_CAP


def mewma_offset_nodes(offset_sd: np.ndarray, decor: np.ndarray, n: int = 7
                       ) -> tuple[float, ...]:
    """Nodes of the distribution of the MEWMA's day-to-day offset norm d = ||R^-1/2 delta||,
    delta_j ~ N(0, offset_sd_j^2) independent per channel (whitened units): the ``n``
    quantiles at (i + 0.5) / n of 20000 seeded draws (equal weights; rounded to 0.01)."""
    sd = np.asarray(offset_sd, dtype=float)
    if not np.any(sd > 0.0):
        return ()
    g = np.random.default_rng(20261215).standard_normal((20000, sd.size))
    d = np.linalg.norm((g * sd[None, :]) @ decor.T, axis=1)
    q = np.quantile(d, (np.arange(n) + 0.5) / n)
    return tuple(round(float(x), 2) for x in q)


def mewma_offset_arl(H: float, lam: float, p: int, nodes: Sequence[float]) -> float:
    """In-control ARL of the MEWMA over days whose offset norm has the equal-weight
    ``nodes``: the harmonic mean of :func:`mewma_arl_shift` (as :func:`offset_arl`)."""
    if not nodes:
        return mewma_arl(H, lam, p)
    rate = sum(1.0 / max(mewma_arl_shift(H, lam, p, d), 1.0) for d in nodes) / len(nodes)
    return 1.0 / rate


def solve_threshold(arl_target: float, arl: Any, lo: float, hi: float) -> float:
    """The threshold x in [lo, hi] with arl(x) = arl_target (ARL increasing in x)."""
    a, b = lo, hi
    la = math.log(arl_target)
    for _ in range(60):
        mid = 0.5 * (a + b)
        if math.log(max(arl(mid), 1e-300)) < la:
            a = mid
        else:
            b = mid
        if b - a < 2e-3 * max(1.0, mid):
            break
    return 0.5 * (a + b)


def solve_threshold_log(arl_target: float, arl: Any, lo: float, hi: float) -> float:
    """As :func:`solve_threshold` by the Illinois (regula falsi) method on log ARL, which is
    near linear in the threshold: few evaluations of an expensive ``arl``."""
    la = math.log(arl_target)
    a, b = lo, hi
    fa = math.log(max(arl(a), 1e-300)) - la
    fb = math.log(max(arl(b), 1e-300)) - la
    if fa >= 0.0:
        return a
    if fb <= 0.0:
        return b
    side = 0
    for _ in range(40):
        c = (a * fb - b * fa) / (fb - fa)
        fc = math.log(max(arl(c), 1e-300)) - la
        if abs(fc) < 0.02 or b - a < 2e-3 * max(1.0, c):  # ARL within 2 %
            return c
        if fc < 0.0:
            a, fa = c, fc
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = c, fc
            if side == 1:
                fa *= 0.5
            side = 1
    return 0.5 * (a + b)


def channel_arl(arl_unit: float, channels: int) -> float:
    """Per-channel ARL giving the unit ``arl_unit`` over ``channels`` detectors (Sidak)."""
    p = 1.0 - (1.0 - 1.0 / arl_unit) ** (1.0 / channels)
    return 1.0 / p
