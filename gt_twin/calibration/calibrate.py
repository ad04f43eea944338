"""Model correction (Section 4.2): global search (DE | DBO | MIDBO), polish, statistics.

- :func:`calibrate_point`: the paper's experiment on one steady point (Table 7 by default):
  ``runs`` independent searches, Tables 8 (objective), 9 (per-target |relative error|) and
  10 (errors before / after), then a bounded least-squares polish from the best individual.
- :func:`calibrate_multipoint`: many steady points, a held-out split, the identifiability
  analysis (:func:`identifiability`) and the held-out error.
- :func:`write_record`: the calibration record (YAML, written atomically).
- Issue 9: ``mode`` grid (n in, Ngen compared) or island (the paper's); the polish is a MAP
  estimate (:class:`Prior`, Gaussian prior toward the default factors, widths in
  ``correction.PRIOR_SD``) inside the box, factors without effect (K3) are held at the prior
  (:func:`null_factors`), :func:`posterior` gives the Laplace uncertainty per factor and
  :func:`factors_at_bounds` the factors on a bound (docs/calibration.md, "Identification").

Relative errors are fractions (measured - simulated) / measured throughout.
"""

from __future__ import annotations

import math
import os
import platform
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.optimize import least_squares

from gt_twin.calibration.objective import CalibrationObjective, validate_bounds
from gt_twin.calibration.points import MEASURED, OperatingPoints, table7_point
from gt_twin.calibration.synthetic import make_synthetic_points  # noqa: F401 (re-export)
from gt_twin.errors import InputError
from gt_twin.model.correction import FACTOR_NAMES, CorrectionFactors, prior_arrays
from gt_twin.model.engine import Engine

METHODS = ("de", "dbo", "midbo")

# The paper's results (Ma et al. 2026, Tables 8-10) for the comparison table; fractions.
PAPER_TABLE8 = {"de": (1.79e-3, 3.44e-3, 1.01e-3), "dbo": (5.20e-5, 2.86e-3, 5.56e-3),
                "midbo": (6.00e-8, 1.06e-4, 1.95e-4)}
PAPER_TABLE9 = {
    "de": {"T3": (1.54e-4, 2.58e-3, 2.02e-3), "P3": (1.16e-4, 2.80e-3, 2.20e-3),
           "T7": (1.02e-4, 3.55e-3, 3.02e-3), "P7": (8.10e-5, 3.20e-3, 2.70e-3),
           "n": (2.97e-4, 3.08e-3, 2.56e-3)},
    "dbo": {"T3": (3.00e-6, 3.30e-3, 9.97e-3), "P3": (7.03e-6, 1.10e-3, 1.92e-3),
            "T7": (3.40e-5, 2.10e-3, 2.54e-3), "P7": (6.99e-6, 9.93e-4, 1.11e-3),
            "n": (2.31e-6, 3.04e-3, 7.63e-3)},
    "midbo": {"T3": (2.06e-8, 1.33e-4, 3.84e-4), "P3": (3.30e-8, 4.94e-5, 1.02e-4),
              "T7": (7.35e-9, 8.72e-5, 1.55e-4), "P7": (3.96e-8, 7.37e-5, 1.11e-4),
              "n": (5.49e-8, 7.20e-5, 1.21e-4)},
}
PAPER_TABLE10 = {"before": {"T3": 0.018, "P3": 0.021, "T7": -0.016, "P7": 0.031, "n": 0.023},
                 "after": {"T3": -2.16e-8, "P3": -3.30e-8, "T7": -7.35e-9, "P7": 1.01e-7,
                           "n": -8.93e-8}}


def stats(v: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Best (min) / mean / sample std (ddof=1, as MATLAB's ``std``) of run results."""
    a = np.asarray(v, dtype=float)
    return {"best": float(a.min()), "mean": float(a.mean()),
            "std": float(a.std(ddof=1)) if a.size > 1 else 0.0}


def errors_dict(e: np.ndarray, channels: Sequence[str] = MEASURED) -> dict[str, float]:
    return {k: float(v) for k, v in zip(channels, np.ravel(e), strict=True)}


def factors_dict(x: np.ndarray) -> dict[str, float]:
    return {k: float(v) for k, v in zip(FACTOR_NAMES, x, strict=True)}


# ----------------------------------------------------------------------------- search

def run_search(obj: Callable[[np.ndarray], np.ndarray], bounds: np.ndarray, method: str,
               runs: int,
               iters: int, pop: int, seed: int,
               on_run: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``runs`` independent searches; run k uses seed ``(seed, k)`` (bit-reproducible)."""
    from gt_twin.calibration.optimizers import minimize

    key = method.lower()
    if key not in METHODS:
        raise InputError(f"optimizer {method!r} unknown; choose from {', '.join(METHODS)}")
    if runs < 1 or iters < 1 or pop < 4:
        raise InputError(f"need runs >= 1, iters >= 1, pop >= 4 (got {runs}, {iters}, {pop})")
    out = []
    for k in range(runs):
        res = minimize(obj, bounds, method=key, pop=pop, iters=iters, seed=[int(seed), k])
        out.append(res)
        if on_run is not None:
            on_run(k, res)
    return out


# ----------------------------------------------------------------------------- prior

PRIOR_METHODS = ("map", "none")
DEFAULT_NOISE_REL = 1.0e-3  # sigma of one relative error (one channel, one steady point)
BOUND_TOL = 1.0e-4  # a factor within this fraction of its box width of a bound is "on" it
NULL_TOL = 1.0e-9  # |dr/d(x/width)| below this times the largest column: no effect at all
IDENTIFIED_RATIO = 0.5  # identifiable: posterior sd below this fraction of the prior sd


@dataclass(frozen=True)
class Prior:
    """Gaussian prior of the factors (MAP / Tikhonov term) and the data noise it is weighed
    against: ``mean``, ``sd`` (12,) in factor order, ``noise`` = 1-sigma of one relative
    error (fraction). ``method`` ``none`` keeps the paper's plain least squares."""

    mean: np.ndarray
    sd: np.ndarray
    noise: float = DEFAULT_NOISE_REL
    method: str = "map"

    @classmethod
    def default(cls, method: str = "map", noise: float | None = None) -> Prior:
        if method not in PRIOR_METHODS:
            raise InputError(f"prior {method!r} unknown; use one of {', '.join(PRIOR_METHODS)}")
        sig = DEFAULT_NOISE_REL if noise is None else float(noise)
        if not (math.isfinite(sig) and sig > 0):
            raise InputError(f"noise {noise!r} must be a positive fraction")
        mean, sd = prior_arrays()
        return cls(mean, sd, sig, method)

    def rows(self, x: np.ndarray, n_data: int, idx: np.ndarray) -> np.ndarray:
        """Prior residual rows for the free factors ``idx`` on the scale of the data
        residual vector (sum of squares F^2): sigma / sqrt(n_data) (x - mean) / sd."""
        if self.method == "none":
            return np.zeros(0)
        return self.noise / math.sqrt(n_data) * (x[idx] - self.mean[idx]) / self.sd[idx]

    def as_dict(self) -> dict[str, Any]:
        return {"method": self.method, "noise": self.noise,
                "mean": factors_dict(self.mean), "sd": factors_dict(self.sd)}


def factors_at_bounds(x: np.ndarray, bounds: np.ndarray, tol: float = BOUND_TOL
                      ) -> dict[str, str]:
    """{factor: "lower" | "upper"} for factors within ``tol`` of the box width of a bound
    (or beyond it)."""
    w = bounds[:, 1] - bounds[:, 0]
    out: dict[str, str] = {}
    for i, name in enumerate(FACTOR_NAMES):
        if x[i] <= bounds[i, 0] + tol * w[i]:
            out[name] = "lower"
        elif x[i] >= bounds[i, 1] - tol * w[i]:
            out[name] = "upper"
    return out


# ----------------------------------------------------------------------------- polish

@dataclass
class PolishResult:
    """Outcome of :func:`polish`: factors, objective F, relative errors (N, 5), record."""

    x: np.ndarray
    F: float
    errors: np.ndarray
    nfev: int
    wall_s: float
    status: int
    message: str
    active: list[str]
    cost: float = math.nan  # sqrt(F^2 + prior term): what the polish minimised
    fixed: tuple[str, ...] = ()


def fd_jacobian(obj: CalibrationObjective, x: np.ndarray, bounds: np.ndarray, *,
                rel_step: float = 1e-6, central: bool = False, tol: float = 1e-13,
                X0: np.ndarray | None = None, idx: np.ndarray | None = None) -> np.ndarray:
    """d(residual vector)/d(x[idx]) by finite differences, all perturbations in one batch.

    Steps are ``rel_step`` times the bound width, taken inward at a bound (one-sided there
    even when ``central``); every perturbed solve is warm-started from the base solution
    ``X0`` (1, N, 3). ``idx``: the factors differentiated (default all).
    """
    idx = np.arange(x.size) if idx is None else np.asarray(idx, dtype=np.int64)
    D = idx.size
    h = rel_step * (bounds[idx, 1] - bounds[idx, 0])
    up = np.where(x[idx] + h <= bounds[idx, 1], h, -h)
    dn_ok = x[idx] - up >= bounds[idx, 0]
    dn_ok &= x[idx] - up <= bounds[idx, 1]
    rows = []
    for k in range(D):
        r = x.copy()
        r[idx[k]] += up[k]
        rows.append(r)
    if central:
        for k in range(D):
            r = x.copy()
            r[idx[k]] -= up[k] if dn_ok[k] else 0.0
            rows.append(r)
    rows.append(x.copy())
    C = np.array(rows)
    X0r = None if X0 is None else np.repeat(X0, len(rows), axis=0)
    E, _, _ = obj.errors(C, X0r, tol)
    R = obj.residual_vector(E)
    r0 = R[-1]
    if central:
        den = np.where(dn_ok, 2.0 * up, up)
        lower = np.where(dn_ok[:, None], R[D:2 * D], r0[None, :])
        return ((R[:D] - lower) / den[:, None]).T
    return ((R[:D] - r0[None, :]) / up[:, None]).T


def null_factors(obj: CalibrationObjective, x: np.ndarray, bounds: np.ndarray) -> list[int]:
    """Factors with no effect on any compared output at ``x`` (Jacobian column, in box
    widths, below :data:`NULL_TOL` of the largest): structurally unidentifiable (K3)."""
    J = fd_jacobian(obj, x, bounds, rel_step=1e-4, central=True, tol=1e-13)
    col = np.linalg.norm(J * (bounds[:, 1] - bounds[:, 0])[None, :], axis=0)
    if not np.all(np.isfinite(col)) or col.max() <= 0:
        return []
    return [int(i) for i in np.flatnonzero(col < NULL_TOL * col.max())]


def _polish_one(obj: CalibrationObjective, x0: np.ndarray, bounds: np.ndarray, tol: float,
                max_nfev: int, prior: Prior | None, free: np.ndarray, xfix: np.ndarray
                ) -> tuple[Any, np.ndarray]:
    lo, hi = bounds[free, 0], bounds[free, 1]
    cache: dict[bytes, np.ndarray] = {}
    n_data = len(obj.points) * len(obj.channels)

    def full(z: np.ndarray) -> np.ndarray:
        x = xfix.copy()
        x[free] = np.clip(z, lo, hi)
        return x

    def fun(z: np.ndarray) -> np.ndarray:
        x = full(z)
        E, _, X = obj.errors(x[None, :], None, tol)
        cache.clear()
        cache[z.tobytes()] = X
        r = obj.residual_vector(E)[0]
        if prior is not None:
            r = np.concatenate([r, prior.rows(x, n_data, free)])
        return r

    def jac(z: np.ndarray) -> np.ndarray:
        x = full(z)
        J = fd_jacobian(obj, x, bounds, rel_step=1e-6, tol=tol, X0=cache.get(z.tobytes()),
                        idx=free)
        if prior is not None and prior.method != "none":
            J = np.vstack([J, np.diag(prior.noise / math.sqrt(n_data) / prior.sd[free])])
        return J

    z0 = np.clip(np.asarray(x0, float)[free], lo, hi)
    ls = least_squares(fun, z0, jac=jac, bounds=(lo, hi), x_scale=hi - lo, method="trf",
                       xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=max_nfev)
    return ls, full(ls.x)


def polish(obj: CalibrationObjective, starts: Sequence[np.ndarray], bounds: np.ndarray, *,
           tol: float = 1e-13, max_nfev: int = 100, prior: Prior | None = None,
           fixed: Sequence[int] = ()) -> PolishResult:
    """Bounded least squares (scipy ``least_squares``, TRF) on the weighted residuals.

    With a ``prior`` (method ``map``) the residual vector is extended by the prior rows
    (:meth:`Prior.rows`): the minimum is the MAP estimate of Eq. 14's errors with noise
    ``prior.noise`` and the Gaussian prior. ``fixed`` factors (indices) are held at the
    prior mean (``prior`` given) or at their value in the first start. Runs from each of
    ``starts`` and keeps the lowest cost. Iterates stay inside ``bounds`` (TRF is a
    feasible method; the returned x is clipped to the box as a guard against rounding);
    x is scaled by the bound widths, the Jacobian is batched forward differences (1e-6 of
    the widths), steady solves to max|eps| < ``tol`` warm-started from the current solution.
    """
    t0 = time.perf_counter()
    saved = obj.max_iter
    obj.max_iter = max(saved, 50)
    fixed_idx = np.array(sorted(set(int(i) for i in fixed)), dtype=np.int64)
    # fixed factors stay among the variables (removing a null column changed TRF's path and
    # cost it the exact fit of Table 7) but start at, and are reset to, their held value
    free = np.arange(len(FACTOR_NAMES))
    hold = np.asarray(starts[0], float).copy()
    if prior is not None:
        hold[fixed_idx] = prior.mean[fixed_idx]
    use_prior = prior if prior is not None and prior.method == "map" else None
    n_data = len(obj.points) * len(obj.channels)
    best, best_cost, best_F, best_E, best_x, k_best, nfev = (None, math.inf, math.inf, None,
                                                             None, 0, 0)
    try:
        for k, x0 in enumerate(starts):
            xs = np.asarray(x0, float).copy()
            xs[fixed_idx] = hold[fixed_idx]
            ls, x = _polish_one(obj, xs, bounds, tol, max_nfev, use_prior, free, xs)
            nfev += int(ls.nfev)
            x[fixed_idx] = hold[fixed_idx]
            x = np.clip(x, bounds[:, 0], bounds[:, 1])
            E, _, _ = obj.errors(x[None, :], None, tol)
            fval = float(obj.value_from_errors(E)[0])
            pr = use_prior.rows(x, n_data, free) if use_prior is not None else np.zeros(0)
            cost = math.sqrt(fval * fval + float(pr @ pr))
            if cost < best_cost:
                best, best_cost, best_F, best_E, best_x, k_best = ls, cost, fval, E[0], x, k
    finally:
        obj.max_iter = saved
    at = factors_at_bounds(best_x, bounds)
    active = [f"{k}={v}" for k, v in at.items()]
    return PolishResult(best_x, best_F, best_E, nfev, time.perf_counter() - t0,
                        int(best.status), f"start {k_best}: {best.message}", active,
                        best_cost, tuple(FACTOR_NAMES[i] for i in fixed_idx))


# ----------------------------------------------------------------------------- posterior

def posterior(obj: CalibrationObjective, x: np.ndarray, bounds: np.ndarray, prior: Prior,
              fixed: Sequence[int] = ()) -> dict[str, Any]:
    """Laplace (Gauss-Newton) posterior of the factors at ``x``.

    J = d(sqrt(w_i / mean w) e_ij)/dx (central differences, 1e-5 of the box widths) over
    the free factors. Precision H = J^T J / sigma^2 + diag(1 / sd_prior^2) and covariance
    H^-1, with sigma = max(prior.noise, sigma_hat), sigma_hat^2 = RSS / (n - p_eff) the
    residual noise of the fit and p_eff = sum s_k^2 / (1 + s_k^2) the effective number of
    parameters (s_k singular values of the prior-whitened Jacobian J diag(sd) / noise).
    The prior's information is always included (so sd <= prior sd); fixed factors report
    their prior sd. Directions with s_k < 1 are determined more by the prior than by the
    data. Bounds are ignored by the Laplace approximation: a factor on a bound is flagged.
    """
    fixed_idx = np.array(sorted(set(int(i) for i in fixed)), dtype=np.int64)
    free = np.setdiff1d(np.arange(len(FACTOR_NAMES)), fixed_idx)
    N, m = len(obj.points), len(obj.channels)
    scale = math.sqrt(N * m)
    J = fd_jacobian(obj, x, bounds, rel_step=1e-5, central=True, idx=free) * scale
    E, _, _ = obj.errors(x[None, :], None, 1e-12)
    r = obj.residual_vector(E)[0] * scale
    sd_p = prior.sd[free]
    Jw = J * sd_p[None, :] / prior.noise
    s = np.linalg.svd(Jw, compute_uv=False)
    p_eff = float(np.sum(s * s / (1.0 + s * s)))
    n_data = N * m
    sig_hat = float(np.sqrt(np.sum(r * r) / max(n_data - p_eff, 1.0)))
    sig = max(prior.noise, sig_hat)
    H = J.T @ J / sig**2 + np.diag(1.0 / sd_p**2)
    cov = np.linalg.inv(H)
    sd_f = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sd = prior.sd.copy()
    sd[free] = sd_f
    # directions in prior-sd units at the noise actually used
    _, sv, Vt = np.linalg.svd(J * sd_p[None, :] / sig, full_matrices=False)
    names = [FACTOR_NAMES[i] for i in free]
    dirs = []
    for k in range(len(sv)):
        v = Vt[k]
        order = np.argsort(-np.abs(v))
        comp = {names[i]: round(float(v[i]), 3) for i in order if abs(v[i]) >= 0.2}
        dirs.append({"singular_value": float(sv[k]), "prior_dominated": bool(sv[k] < 1.0),
                     "vector": comp})
    ident = {name: False for name in FACTOR_NAMES}
    for j, i in enumerate(free):
        ident[FACTOR_NAMES[i]] = bool(sd_f[j] < IDENTIFIED_RATIO * prior.sd[i])
    corr = cov / np.outer(sd_f, sd_f)
    return {"uncertainty": factors_dict(sd), "identifiable": ident,
            "fixed": [FACTOR_NAMES[i] for i in fixed_idx],
            "method": "Laplace / Gauss-Newton: cov = (J^T J / sigma^2 + diag(1/sd_prior^2))^-1",
            "sigma_stated": prior.noise, "sigma_residual": sig_hat, "sigma_used": sig,
            "p_eff": p_eff, "n_data": n_data, "directions": dirs,
            "correlation": {names[i]: {names[j]: float(corr[i, j]) for j in range(len(names))}
                            for i in range(len(names))}}


def factor_report(x: np.ndarray, bounds: np.ndarray, prior: Prior, post: Mapping[str, Any]
                  ) -> dict[str, dict[str, Any]]:
    """Per factor: value, sd, prior mean/sd, bounds, at_bound, identifiable, fixed."""
    at = factors_at_bounds(x, bounds)
    return {name: {"value": float(x[i]), "sd": post["uncertainty"][name],
                   "prior_mean": float(prior.mean[i]), "prior_sd": float(prior.sd[i]),
                   "lower": float(bounds[i, 0]), "upper": float(bounds[i, 1]),
                   "at_bound": at.get(name, ""), "identifiable": post["identifiable"][name],
                   "fixed": name in post["fixed"]}
            for i, name in enumerate(FACTOR_NAMES)}


def _finish(out: dict[str, Any], obj: CalibrationObjective, x: np.ndarray, B: np.ndarray,
            prior: Prior, fixed: Sequence[int]) -> None:
    """Common result keys: factors_at_bounds, uncertainty, identifiable, fixed, prior."""
    post = posterior(obj, x, B, prior, fixed)
    at = factors_at_bounds(x, B)
    out["factors_at_bounds"] = list(at)
    out["bounds_hit"] = at
    out["uncertainty"] = post["uncertainty"]
    out["identifiable"] = post["identifiable"]
    out["fixed"] = post["fixed"]
    out["unidentified_directions"] = [d for d in post["directions"] if d["prior_dominated"]]
    out["posterior"] = {k: v for k, v in post.items()
                        if k not in ("uncertainty", "identifiable", "fixed")}
    out["factor_report"] = factor_report(x, B, prior, post)
    out["prior"] = prior.as_dict()
    out["bound_tolerance"] = BOUND_TOL


# ----------------------------------------------------------------------------- tables

def _fmt(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.3g}"


def markdown_summary(method: str, table8: dict, table9: dict, before: dict, after: dict,
                     polished: dict | None, paper: bool = True,
                     channels: Sequence[str] = MEASURED) -> str:
    """Our Tables 8-10 beside the paper's (fractions; Table 10 also in percent).

    The paper's columns are shown only for the paper's case (Table 7, island mode)."""
    m = method.lower()
    paper = paper and tuple(channels) == MEASURED
    p8 = PAPER_TABLE8[m]
    lines = [f"Table 8 ({m.upper()}): objective F (Eq. 14, dimensionless)", "",
             "| indicator | ours | paper |", "|---|---|---|"]
    for i, k in enumerate(("best", "mean", "std")):
        lines.append(f"| {k} | {_fmt(table8[k])} | {_fmt(p8[i]) if paper else '-'} |")
    lines += ["", f"Table 9 ({m.upper()}): |relative error| per target as a fraction (the "
              "paper's unit: 0.01 = 1 %), ours / paper", "",
              "| target | best | mean | std |", "|---|---|---|---|"]
    for ch in channels:
        ours, pp = table9[ch], PAPER_TABLE9[m].get(ch, (math.nan,) * 3)
        cells = [f"{_fmt(ours[k])} / {_fmt(pp[i]) if paper else '-'}"
                 for i, k in enumerate(("best", "mean", "std"))]
        lines.append(f"| {ch} | " + " | ".join(cells) + " |")
    lines += ["", "Table 10: relative error before / after correction, in %", "",
              "| target | ours before | ours after search | ours after polish "
              "| paper before | paper after |", "|---|---|---|---|---|---|"]
    for ch in channels:
        pol = _fmt(100 * polished[ch]) if polished else "-"
        pb = _fmt(100 * PAPER_TABLE10["before"][ch]) if paper else "-"
        pa = _fmt(100 * PAPER_TABLE10["after"][ch]) if paper else "-"
        lines.append(f"| {ch} | {_fmt(100 * before[ch])} | {_fmt(100 * after[ch])} | {pol} "
                     f"| {pb} | {pa} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- single point

def resolve_prior(prior: str | Prior | None, mode: str, n_points: int,
                  noise: float | None = None) -> Prior:
    """The prior of a run: ``None`` means ``map`` except for the paper's experiment (one
    point in island mode: ``none``, an exact fit of 12 factors to 5 numbers)."""
    if isinstance(prior, Prior):
        return prior
    if prior is None:
        prior = "none" if (mode == "island" and n_points == 1) else "map"
    return Prior.default(prior, noise)


def calibrate_point(point: OperatingPoints | None = None, *, engine: Engine | None = None,
                    method: str = "midbo", runs: int = 30, iters: int = 100, pop: int = 100,
                    seed: int = 0, do_polish: bool = True,
                    weights: Mapping[str, float] | Sequence[float] | None = None,
                    bounds: np.ndarray | Mapping[str, tuple[float, float]] | None = None,
                    search_max_iter: int = 15, mode: str = "island",
                    prior: str | Prior | None = None, noise: float | None = None,
                    on_run: Callable[[int, Any], None] | None = None) -> dict[str, Any]:
    """The paper's correction experiment on one point (default: Table 7).

    ``mode`` ``island`` (the paper's: T3 P3 T7 P7 n compared) or ``grid`` (n in, Ngen
    compared). The search minimises Eq. 14; the polish the MAP cost when ``prior`` is
    ``map`` (default ``none`` in island mode, see :func:`resolve_prior`), with factors that
    have no effect (K3) held at the prior mean. Returns a dict with ``objective`` /
    ``per_target`` (Tables 8, 9: statistics over the runs of the search's best individuals),
    ``rel_error_before`` / ``rel_error_after`` (Table 10; after = the final factors),
    ``rel_error_after_search``, ``polish``, ``factors``, ``factors_at_bounds``,
    ``uncertainty``, ``identifiable``, ``fixed``, ``mode``, ``runs`` and ``wall_s``.
    """
    t0 = time.perf_counter()
    eng = engine or Engine()
    pt = point if point is not None else table7_point(eng)
    if len(pt) != 1:
        raise InputError(f"calibrate_point needs one operating point, got {len(pt)}; "
                         "use calibrate_multipoint")
    B = validate_bounds(bounds)
    obj = CalibrationObjective(eng, pt, weights=weights, max_iter=search_max_iter, mode=mode)
    pri = resolve_prior(prior, mode, 1, noise)
    ch = obj.channels
    c0 = CorrectionFactors().to_array()
    E0, _, _ = obj.errors(c0[None, :], None, 1e-13)
    results = run_search(obj, B, method, runs, iters, pop, seed, on_run)
    Xbest = np.array([r.x for r in results])
    Eb, _, _ = obj.errors(Xbest)
    Fb = obj.value_from_errors(Eb)
    k = int(np.argmin(Fb))
    table8 = stats(Fb)
    table9 = {c: stats(np.abs(Eb[:, 0, i])) for i, c in enumerate(ch)}
    out: dict[str, Any] = {
        "point": pt.ids[0], "mode": mode, "channels": list(ch), "optimizer": method.lower(),
        "runs": runs, "iters": iters, "pop": pop, "seed": seed, "objective": table8,
        "per_target": table9,
        "rel_error_before": errors_dict(E0[0, 0], ch),
        "rel_error_after_search": errors_dict(Eb[k, 0], ch),
        "best_run": k, "nfev_per_run": stats([r.nfev for r in results]),
        "objective_runs": [float(f) for f in Fb],
        "history_mean": np.mean([r.history for r in results], axis=0).tolist(),
        "history_best": np.asarray(results[k].history).tolist(),
    }
    xf, Ef = Xbest[k], Eb[k, 0]
    fixed = null_factors(obj, c0, B)
    if do_polish:
        pr = polish(obj, [Xbest[k], c0], B, prior=pri, fixed=fixed)
        if pri.method == "map" or Fb[k] >= pr.F:
            xf, Ef = pr.x, pr.errors[0]
        out["polish"] = {"objective": pr.F, "cost": pr.cost,
                         "rel_error": errors_dict(pr.errors[0], ch),
                         "max_abs_rel_error": float(np.max(np.abs(pr.errors))),
                         "nfev": pr.nfev, "wall_s": pr.wall_s, "status": pr.status,
                         "message": pr.message, "active_bounds": pr.active,
                         "fixed": list(pr.fixed)}
        # optimality gap of every run relative to the polished optimum (a floor of F)
        out["objective_gap"] = stats(np.maximum(Fb - min(pr.F, Fb.min()), 0.0))
    out["factors"] = factors_dict(xf)
    out["rel_error_after"] = errors_dict(Ef, ch)
    out["max_abs_rel_error_after"] = float(np.max(np.abs(Ef)))
    out["objective_after"] = float(obj.value_from_errors(Ef[None, None, :])[0])
    idf = identifiability(obj, xf, B)
    out["identifiability"] = {k2: idf[k2] for k2 in ("singular_values", "relative", "vectors")}
    _finish(out, obj, xf, B, pri, fixed if do_polish else [])
    out["steady_solves"] = int(obj.nfev)
    out["wall_s"] = time.perf_counter() - t0
    out["summary"] = markdown_summary(method, table8, table9, out["rel_error_before"],
                                      out["rel_error_after_search"],
                                      out["polish"]["rel_error"] if do_polish else None,
                                      paper=pt.ids[0].startswith("table7"), channels=ch)
    return out


# ----------------------------------------------------------------------------- identifiability

def identifiability(obj: CalibrationObjective, x: np.ndarray, bounds: np.ndarray, *,
                    sigma: float | None = None, se_max: float = 0.05) -> dict[str, Any]:
    """SVD of the scaled Jacobian of the weighted relative errors at factors ``x``.

    J[m, k] = d r_m / d (x_k / width_k), r = sqrt(w_i / mean(w)) e_ij stacked over points
    and channels, widths = bound widths. Singular values s_k and right-singular vectors
    v_k (rows, in factor order) tell which combinations of factors the data fix: the
    linearised standard error of v_k . (x / width) is se_k = sigma / s_k, with sigma the
    residual noise (estimated from the fit residuals when not given). A direction is
    *well determined* when se_k < ``se_max`` (fraction of the box width).
    """
    widths = bounds[:, 1] - bounds[:, 0]
    Jr = fd_jacobian(obj, x, bounds, rel_step=1e-5, central=True)
    N = len(obj.points)
    scale = math.sqrt(N * len(obj.channels))  # residual_vector * scale = sqrt(w / mean w) e
    J = Jr * scale * widths[None, :]
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    E, _, _ = obj.errors(x[None, :], None, 1e-12)
    r = obj.residual_vector(E)[0] * scale
    dof = max(J.shape[0] - int(np.sum(s > 1e-10 * s[0])), 1)
    sig = float(sigma) if sigma is not None else float(np.sqrt(np.sum(r * r) / dof))
    with np.errstate(divide="ignore"):
        se = np.where(s > 0, sig / s, np.inf)
    return {"singular_values": s.tolist(), "relative": (s / s[0]).tolist(),
            "vectors": [factors_dict(v) for v in Vt], "Vt": Vt,
            "standard_error": se.tolist(), "sigma": sig,
            "well_determined": [bool(e < se_max) for e in se], "se_max": se_max,
            "rank_numerical": int(np.sum(s > 1e-8 * s[0]))}


def _channel_rms(E: np.ndarray, channels: Sequence[str] = MEASURED) -> dict[str, float]:
    return {ch: float(np.sqrt(np.mean(E[:, i] ** 2))) for i, ch in enumerate(channels)}


def calibrate_multipoint(points: OperatingPoints, *, engine: Engine | None = None,
                         method: str = "midbo", runs: int = 1, iters: int = 50, pop: int = 40,
                         seed: int = 0, do_polish: bool = True, holdout: float = 0.25,
                         split_seed: int = 0,
                         weights: Mapping[str, float] | Sequence[float] | None = None,
                         bounds: np.ndarray | Mapping[str, tuple[float, float]] | None = None,
                         search_max_iter: int = 15, se_max: float = 0.05,
                         polish_max_nfev: int = 200, mode: str = "island",
                         prior: str | Prior | None = None, noise: float | None = None,
                         on_run: Callable[[int, Any], None] | None = None) -> dict[str, Any]:
    """Correction over many steady points with a held-out split and identifiability.

    The search minimises F = sqrt(mean_j F_j^2) over the fit points (objective.py, in
    ``mode`` grid or island); ``runs=0`` skips it (polish from the default factors only).
    The polish minimises the MAP cost (``prior`` ``map``, default for several points) or F
    (``none``), inside ``bounds``, with factors that have no effect held at the prior mean.
    Returns ``factors``, ``objective`` / ``per_target`` (statistics over the runs of F and
    of the per-channel RMS relative error at each run's best), ``objective_fit`` /
    ``objective_holdout`` at the final factors (and at the default factors), per-channel RMS
    relative errors, ``factors_at_bounds``, ``uncertainty``, ``identifiable``, ``fixed``,
    ``identifiability`` and the point ids of both sets.
    """
    t0 = time.perf_counter()
    eng = engine or Engine()
    B = validate_bounds(bounds)
    fit, held = points.split(holdout, split_seed)
    obj = CalibrationObjective(eng, fit, weights=weights, max_iter=search_max_iter, mode=mode)
    pri = resolve_prior(prior, mode, len(fit), noise)
    ch = obj.channels
    c0 = CorrectionFactors().to_array()
    E0, _, _ = obj.errors(c0[None, :])
    out: dict[str, Any] = {"mode": mode, "channels": list(ch),
                           "optimizer": method.lower() if runs else "none", "runs": runs,
                           "iters": iters, "pop": pop, "seed": seed}
    x = c0
    if runs > 0:
        results = run_search(obj, B, method, runs, iters, pop, seed, on_run)
        Fb = np.array([r.f for r in results])
        k = int(np.argmin(Fb))
        x = results[k].x
        out["objective"] = stats(Fb)
        out["objective_search"] = float(Fb[k])
        out["factors_search"] = factors_dict(x)
        Eb, _, _ = obj.errors(np.array([r.x for r in results]))
        out["per_target"] = {c: stats(np.sqrt(np.mean(Eb[:, :, i] ** 2, axis=1)))
                             for i, c in enumerate(ch)}
    elif not do_polish:
        raise InputError("runs=0 (no global search) needs the polish")
    fixed = null_factors(obj, c0, B) if do_polish else []
    if do_polish:
        pr = polish(obj, [x, c0] if runs > 0 else [c0], B, max_nfev=polish_max_nfev,
                    prior=pri, fixed=fixed)
        out["polish"] = {"objective": pr.F, "cost": pr.cost, "nfev": pr.nfev,
                         "wall_s": pr.wall_s, "status": pr.status, "message": pr.message,
                         "active_bounds": pr.active, "fixed": list(pr.fixed)}
        if runs == 0 or pri.method == "map" or out["objective_search"] >= pr.F:
            x = pr.x
    Ef, _, _ = obj.errors(x[None, :], None, 1e-12)
    out["factors"] = factors_dict(x)
    out["objective_fit"] = float(obj.value_from_errors(Ef)[0])
    out["objective_fit_default"] = float(obj.value_from_errors(E0)[0])
    out["rms_rel_error_fit"] = _channel_rms(Ef[0], ch)
    out["rel_error_after"] = out["rms_rel_error_fit"]
    if runs == 0:
        out["objective"] = stats([out["objective_fit"]])
        out["per_target"] = {c: stats([v]) for c, v in out["rms_rel_error_fit"].items()}
    ident = identifiability(obj, x, B, se_max=se_max)
    out["identifiability"] = {k2: v for k2, v in ident.items() if k2 != "Vt"}
    _finish(out, obj, x, B, pri, fixed)
    out["fit_ids"] = list(fit.ids)
    out["holdout_ids"] = list(held.ids) if held is not None else []
    if held is not None:
        hobj = CalibrationObjective(eng, held, weights=weights, max_iter=50, mode=mode)
        Eh, _, _ = hobj.errors(np.array([x, c0]), None, 1e-12)
        Fh = hobj.value_from_errors(Eh)
        out["objective_holdout"] = float(Fh[0])
        out["objective_holdout_default"] = float(Fh[1])
        out["rms_rel_error_holdout"] = _channel_rms(Eh[0], ch)
        out["rms_rel_error_holdout_default"] = _channel_rms(Eh[1], ch)
    out["steady_solves"] = int(obj.nfev)
    out["wall_s"] = time.perf_counter() - t0
    return out


# ----------------------------------------------------------------------------- record

def software_versions() -> dict[str, str]:
    import numba
    import scipy

    import gt_twin

    return {"gt_twin": gt_twin.__version__, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__}


def make_record(result: Mapping[str, Any], *, source: str, point_ids: Sequence[str],
                window: Any = None) -> dict[str, Any]:
    """The calibration record (plain data) of a calibrate_point / calibrate_multipoint result."""
    obj = {"fit": result.get("objective_fit", result.get("objective_after")),
           "holdout": result.get("objective_holdout")}
    return {
        "factors": dict(result["factors"]),
        "mode": result.get("mode", "island"),
        "objective": obj,
        "rel_error_after": dict(result["rel_error_after"]),
        "data": {"source": source, "point_ids": list(point_ids), "window": window,
                 "holdout_ids": list(result.get("holdout_ids", []))},
        "optimizer": {"method": result["optimizer"], "seed": result["seed"],
                      "runs": result["runs"], "iterations": result["iters"],
                      "pop": result["pop"], "polish": "polish" in result,
                      "prior": (result.get("prior") or {}).get("method", "none")},
        **({"uncertainty": dict(result["uncertainty"]),
            "factors_at_bounds": list(result.get("factors_at_bounds", [])),
            "identifiable": dict(result.get("identifiable", {})),
            "fixed": list(result.get("fixed", []))} if "uncertainty" in result else {}),
        "time_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": float(result["wall_s"]),
        "software": software_versions(),
    }


RECORD_MODE = 0o644  # rw-r--r--: a twin running as another user must read the record


def write_record(path: str | os.PathLike[str], record: Mapping[str, Any]) -> Path:
    """Write the record as YAML atomically: a temp file in the same directory, fsynced,
    mode :data:`RECORD_MODE` (0644; mkstemp's 0600 would lock out a twin running as another
    user; a record holds factors and provenance, nothing secret), ``os.replace`` onto
    ``path``, then the directory fsynced so the rename itself survives a power cut."""
    from gt_twin.jsonio import to_jsonable

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(to_jsonable(dict(record)), sort_keys=False)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fchmod(fh.fileno(), RECORD_MODE)
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(p.parent)
    return p


def fsync_dir(directory: Path) -> None:
    """fsync a directory (makes a rename in it durable); raises OSError when it fails."""
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
