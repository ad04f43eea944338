"""Model-form (discrepancy) model learned on healthy reference bags (issue 10 item 2).

After calibration a twin of a real unit keeps a residual that is a smooth function of the
operating point (map shapes, losses, cooling the twin does not have): the model discrepancy
delta(x) of Kennedy & O'Hagan (2001, "Bayesian calibration of computer models", J. R.
Statist. Soc. B 63:425), y_plant(x) = eta(x, theta) + delta(x) + noise. It is learned here
per compared channel on the calibrated twin's residuals of one or more healthy reference
bags of the unit, and the diagnosis of a later bag asks what changed since: the null
hypothesis is "the residuals look like the reference's at the same operating points".

**Choice: Bayesian ridge regression on a fixed smooth basis** (rather than a GP): the
features are those of the issue's prototype (load L = Ngen / 120 MW, L^2, IGV position I,
I^2, L I, the ambient T0 when the references span at least ``T0_SPAN_MIN_K``, and the change
of L and I over the last 5, 30 and 180 s); the fit is on 5 s block means after the settling
time. A ridge on 12 features is fitted and evaluated in microseconds, its extrapolation is
bounded (the mean prediction clamps the features to the references' range) and its
posterior covariance is closed-form; a GP on 12 dimensions with a few hundred blocks would
need its hyper-parameters fitted per channel and gives no better-defined predictive
variance out of coverage. The ridge penalty lambda per channel is chosen by held-out
(grouped) cross-validation: leave-one-reference-out with several references, otherwise
``FOLDS`` contiguous time folds of the one reference (so the held-out error includes
interpolation across the operating range, not just noise).

**Predictive variance, calibrated on held-out healthy data.** Posterior (ridge as a Gaussian
prior on the standardised coefficients): Sigma_beta = s^2 (X'X + Lambda)^-1, s^2 the block
residual variance; predictive variance of a held-out block v(x) = x' Sigma_beta x + s^2. The
blocks are autocorrelated (slow propagated noise, structure the basis misses), so that v is
too small; the cross-validated held-out errors e give the calibration factor
c^2 = mean(e^2 / v) (>= 1), and the stated predictive variance is c^2 v(x).

In the diagnosis the discrepancy's own prediction error enters the noise model as
additional null realisations: x(t)' d_beta with d_beta ~ N(0, c^2 Sigma_beta) (a random smooth
function of the operating point, growing outside the references' coverage) plus a bag-wide
offset ~ N(0, (c^2 - 1) s^2) (held-out error the basis does not capture); the bag's own
noise (white + propagated input noise) is already in the noise model.

**Coverage.** The fraction of the test bag's rows whose load, IGV or ambient lies outside
the references' range (margins ``LOAD_MARGIN``, ``IGV_MARGIN_DEG``, ``T0_MARGIN_K``) is
reported; above ``EXTRAPOLATION_FLAG`` the diagnosis flags extrapolation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gt_twin.gap.data import BagData

LOAD_REF_W = 120e6  # W, load normalisation (the Table 7 rating)
IGV_LO_DEG, IGV_SPAN_DEG = 57.0, 29.0  # IGV normalisation (the 57-86 deg range)
T0_REF_K, T0_SCALE_K = 288.15, 10.0
DELAYS_S = (5.0, 30.0, 180.0)  # s, the prototype's input changes
BLOCK_S = 5.0  # s, block means the model is fitted on
INPUT_SMOOTH_S = 5.0  # s, centred mean of the inputs the features are made of
T0_SPAN_MIN_K = 3.0  # T0 is a feature only when the references span this much
FOLDS = 4  # contiguous time folds with a single reference
LAMBDAS = tuple(10.0 ** k for k in np.arange(-3.0, 4.01, 0.5))  # x n_blocks
LOAD_MARGIN = 0.02  # of LOAD_REF_W
IGV_MARGIN_DEG = 0.5
T0_MARGIN_K = 1.0
# Day-level ambient features (opt-in, ``ambient=``; the reference monitor's default): the
# ambient pressure P0 (input, kPa about 101.325) and the humidity ratio (``bag.extras
# ["humidity"]`` kg/kg, g/kg about 10), linear terms. A feature enters only when the
# references span at least AMBIENT_SPAN_MIN of it; the mean prediction does not clamp
# them (a linear ambient correction, as the performance test codes' correction curves for
# barometric pressure and humidity, ASME PTC 22-2014 section 5; the unclamped predictive
# variance grows outside the references' range).
AMBIENT_FEATURES = ("P0", "humidity")
AMBIENT_REF = {"P0": (101325.0, 1000.0), "humidity": (0.010, 0.001)}  # (centre, scale) SI
AMBIENT_SPAN_MIN = {"P0": 300.0, "humidity": 0.001}  # Pa, kg/kg
EXTRAPOLATION_FLAG = 0.1  # fraction of rows outside coverage that is flagged
MIN_BLOCKS = 12


def _smooth(x: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or x.size < 3:
        return x
    w += 1 - w % 2
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo = np.clip(i - w // 2, 0, x.size)
    hi = np.clip(i + w // 2 + 1, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def lag_key(tau: float) -> str:
    """Name of the first-order lag of the load with time constant ``tau`` (s): the key of
    the operating point's soak feature, and of a bag's ``extras`` entry holding the lag
    itself (a streaming caller that keeps the lag's state passes it there)."""
    return f"lagL{tau:g}"


def load_lag(tu: np.ndarray, L: np.ndarray, tau: float) -> np.ndarray:
    """First-order lag (time constant ``tau`` s) of the load series L at times tu, exact for
    a zero-order hold between samples; before the first sample the first value is held
    (the unit soaked at its starting load)."""
    if L.size == 0:
        return L.copy()
    from scipy.signal import lfilter

    dt = float(np.median(np.diff(tu))) if tu.size > 1 else 1.0
    a = math.exp(-max(dt, 1e-6) / tau)
    y, _ = lfilter([1.0 - a], [1.0, -a], L, zi=[a * float(L[0])])
    return y


def has_ambient(bag: BagData, name: str) -> bool:
    """Whether ``bag`` carries the ambient feature ``name`` (``AMBIENT_FEATURES``)."""
    if name == "P0":
        return "P0" in bag.inputs
    return name in bag.extras


def operating_point(bag: BagData, t: np.ndarray, lags: Sequence[float] = (),
                    ambient: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Load (fraction of 120 MW), IGV (normalised 0-1 over 57-86 deg), T0 (K) at times t (s),
    from the recorded inputs smoothed over ``INPUT_SMOOTH_S``; also their changes over
    ``DELAYS_S`` (before the bag's start the first value is held) and, per ``lags`` time
    constant tau (s), the soak feature L - lag_tau(L) (the load's first-order lag,
    :func:`load_lag`, of the recorded load; ``bag.extras[lag_key(tau)]`` when given); per
    ``ambient`` name the smoothed ambient P0 (Pa) or humidity ratio (kg/kg, from
    ``bag.extras``)."""
    rate = bag.input_rate_hz if math.isfinite(bag.input_rate_hz) else 1.0
    w = max(int(round(INPUT_SMOOTH_S * rate)), 1)
    tu = bag.tu
    raw = bag.input("Ngen") / LOAD_REF_W
    L = _smooth(raw, w)
    ig = (np.degrees(_smooth(bag.input("IGV"), w)) - IGV_LO_DEG) / IGV_SPAN_DEG
    t0 = _smooth(bag.input("T0"), w)
    out = {"L": np.interp(t, tu, L), "I": np.interp(t, tu, ig), "T0": np.interp(t, tu, t0)}
    for d in DELAYS_S:
        out[f"dL{d:g}"] = out["L"] - np.interp(t - d, tu, L)
        out[f"dI{d:g}"] = out["I"] - np.interp(t - d, tu, ig)
    for tau in lags:
        k = lag_key(tau)
        lag = bag.extras[k] if k in bag.extras else load_lag(tu, raw, float(tau))
        out[k] = out["L"] - np.interp(t, tu, lag)
    for a in ambient:
        src = bag.input("P0") if a == "P0" else bag.extras[a]
        out[a] = np.interp(t, tu, _smooth(np.asarray(src, dtype=float), w))
    return out


def design(op: dict[str, np.ndarray], use_t0: bool, lags: Sequence[float] = (),
           ambient: Sequence[str] = ()) -> tuple[np.ndarray, list[str]]:
    """Feature matrix (N, p) without intercept and the feature names."""
    L, ig = op["L"], op["I"]
    cols = [L, L * L, ig, ig * ig, L * ig]
    names = ["L", "L^2", "I", "I^2", "L*I"]
    if use_t0:
        cols.append((op["T0"] - T0_REF_K) / T0_SCALE_K)
        names.append("T0")
    for d in DELAYS_S:
        cols += [op[f"dL{d:g}"], op[f"dI{d:g}"]]
        names += [f"dL{d:g}s", f"dI{d:g}s"]
    for tau in lags:
        cols.append(op[lag_key(tau)])
        names.append(f"soak{tau:g}s")
    for a in ambient:
        c0, sc = AMBIENT_REF[a]
        cols.append((op[a] - c0) / sc)
        names.append(a)
    return np.column_stack(cols), names


def block_means(t: np.ndarray, X: np.ndarray, block_s: float = BLOCK_S
                ) -> tuple[np.ndarray, np.ndarray]:
    """Means of the rows of X (N, k) in consecutive blocks of ``block_s`` (s); block times."""
    if t.size == 0:
        return np.empty((0, X.shape[1])), np.empty(0)
    k = np.floor((t - t[0]) / block_s).astype(np.int64)
    _, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    S = np.zeros((cnt.size, X.shape[1]))
    np.add.at(S, inv, X)
    T = np.zeros(cnt.size)
    np.add.at(T, inv, t)
    return S / cnt[:, None], T / cnt


@dataclass
class RidgeFit:
    """Bayesian ridge on standardised features with an unpenalised intercept."""

    beta: np.ndarray  # (p + 1,), intercept first
    A_inv: np.ndarray  # (p + 1, p + 1) = (X'X + Lambda)^-1
    s2: float  # block residual variance
    lam: float

    def mean(self, Z: np.ndarray) -> np.ndarray:
        return self.beta[0] + Z @ self.beta[1:]

    def param_var(self, Z: np.ndarray) -> np.ndarray:
        """x' Sigma_beta x per row (Z standardised, without the intercept column)."""
        X1 = np.column_stack([np.ones(Z.shape[0]), Z])
        return self.s2 * np.einsum("ij,jk,ik->i", X1, self.A_inv, X1)


def ridge(Z: np.ndarray, y: np.ndarray, lam: float) -> RidgeFit:
    """Ridge fit y ~ 1 + Z with penalty ``lam`` on the (standardised) slopes."""
    n, p = Z.shape
    X1 = np.column_stack([np.ones(n), Z])
    P = np.eye(p + 1) * lam
    P[0, 0] = 1e-9
    A_inv = np.linalg.inv(X1.T @ X1 + P)
    beta = A_inv @ (X1.T @ y)
    res = y - X1 @ beta
    df = float(np.sum(A_inv * (X1.T @ X1)))  # trace(X1 A_inv X1') without the n x n matrix
    s2 = float(res @ res) / max(n - df, 1.0)
    return RidgeFit(beta=beta, A_inv=A_inv, s2=s2, lam=lam)


def _folds(groups: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
    """Held-out masks: one per group (reference) with several, else contiguous time folds."""
    ug = np.unique(groups)
    if ug.size >= 2:
        return [groups == g for g in ug]
    edges = np.quantile(t, np.linspace(0.0, 1.0, FOLDS + 1))
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, FOLDS - 1)
    return [k == j for j in range(FOLDS)]


@dataclass
class ChannelModel:
    """One channel's discrepancy model: fit, held-out calibration factor and statistics."""

    fit: RidgeFit
    c2: float  # held-out calibration factor of the predictive variance
    cv_rmse: float  # held-out RMS error of block means (fraction)
    cv_coverage_2sigma: float  # held-out blocks within 2 calibrated sigma
    rms_reference: float  # RMS of the reference block means (fraction)

    def summary(self) -> dict[str, float]:
        return {"lambda": self.fit.lam, "c2": self.c2, "cv_rmse": self.cv_rmse,
                "cv_coverage_2sigma": self.cv_coverage_2sigma,
                "rms_reference": self.rms_reference, "block_sd": math.sqrt(self.fit.s2)}


def fit_channel(Z: np.ndarray, y: np.ndarray, folds: list[np.ndarray]) -> ChannelModel:
    """Choose lambda by held-out error over ``folds``, calibrate the predictive variance."""
    n = y.size
    best: tuple[float, float, np.ndarray, np.ndarray] | None = None
    for lam_rel in LAMBDAS:
        lam = lam_rel * n
        e = np.full(n, np.nan)
        v = np.full(n, np.nan)
        for held in folds:
            if held.all() or not held.any():
                continue
            f = ridge(Z[~held], y[~held], lam)
            e[held] = y[held] - f.mean(Z[held])
            v[held] = f.param_var(Z[held]) + f.s2
        fin = np.isfinite(e)
        sse = float(np.mean(e[fin] ** 2)) if fin.any() else math.inf
        if best is None or sse < best[1]:
            best = (lam, sse, e, v)
    assert best is not None
    lam, sse, e, v = best
    fin = np.isfinite(e) & (v > 0)
    c2 = max(float(np.mean(e[fin] ** 2 / v[fin])), 1.0) if fin.any() else 1.0
    cover = float(np.mean(np.abs(e[fin]) <= 2.0 * np.sqrt(c2 * v[fin]))) if fin.any() else 0.0
    fit = ridge(Z, y, lam)
    return ChannelModel(fit=fit, c2=c2, cv_rmse=math.sqrt(sse) if math.isfinite(sse) else 0.0,
                        cv_coverage_2sigma=cover, rms_reference=float(np.sqrt(np.mean(y * y))))


@dataclass
class Discrepancy:
    """The model-form error of the calibrated twin per compared channel (see module doc)."""

    channels: tuple[str, ...]
    names: list[str]
    use_t0: bool
    mu: np.ndarray  # feature means (standardisation)
    sd: np.ndarray
    lo: np.ndarray  # feature ranges of the reference blocks (mean prediction clamps)
    hi: np.ndarray
    models: dict[str, ChannelModel]
    ranges: dict[str, tuple[float, float]]  # L, I, T0 of the references
    n_blocks: int
    n_references: int
    notes: list[str] = field(default_factory=list)
    lags: tuple[float, ...] = ()  # s, time constants of the soak features L - lag(L)
    ambient: tuple[str, ...] = ()  # the ambient features used (``AMBIENT_FEATURES``)

    def _z(self, X: np.ndarray, clamp: bool) -> np.ndarray:
        if clamp:  # the ambient features extrapolate linearly (not clamped)
            free = np.isin(np.asarray(self.names), list(self.ambient))
            X = np.where(free, X, np.clip(X, self.lo, self.hi))
        return (X - self.mu) / self.sd

    def features(self, bag: BagData, t: np.ndarray) -> np.ndarray:
        X, _ = design(operating_point(bag, t, self.lags, self.ambient), self.use_t0,
                      self.lags, self.ambient)
        return X

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (N, C) (features clamped to the references' range) and the calibrated
        variance of the mean function (N, C) (unclamped: grows outside coverage)."""
        Zc, Zu = self._z(X, True), self._z(X, False)
        M = np.column_stack([self.models[c].fit.mean(Zc) for c in self.channels])
        V = np.column_stack([self.models[c].c2 * self.models[c].fit.param_var(Zu)
                             for c in self.channels])
        return M, V

    def draws(self, X: np.ndarray, k: int, rng: np.random.Generator) -> list[np.ndarray]:
        """``k`` realisations (N, C) of the discrepancy's prediction error at features X."""
        Zu = self._z(X, False)
        X1 = np.column_stack([np.ones(Zu.shape[0]), Zu])
        out = []
        for _ in range(k):
            D = np.empty((X.shape[0], len(self.channels)))
            for j, c in enumerate(self.channels):
                m = self.models[c]
                cov = m.c2 * m.fit.s2 * m.fit.A_inv
                cov = 0.5 * (cov + cov.T)
                w, Q = np.linalg.eigh(cov)
                db = Q @ (np.sqrt(np.maximum(w, 0.0)) * rng.standard_normal(w.size))
                off = math.sqrt(max(m.c2 - 1.0, 0.0) * m.fit.s2) * rng.standard_normal()
                D[:, j] = X1 @ db + off
            out.append(D)
        return out

    def coverage(self, bag: BagData, t: np.ndarray) -> dict[str, Any]:
        """Fractions of the rows at times t outside the references' load / IGV / T0 range."""
        op = operating_point(bag, t)
        checks = {"load": ("L", LOAD_MARGIN), "igv": ("I", IGV_MARGIN_DEG / IGV_SPAN_DEG),
                  "T0": ("T0", T0_MARGIN_K)}
        out: dict[str, Any] = {}
        union = np.zeros(t.size, dtype=bool)
        for key, (v, m) in checks.items():
            lo, hi = self.ranges[v]
            bad = (op[v] < lo - m) | (op[v] > hi + m)
            union |= bad
            out[f"outside_{key}"] = float(bad.mean()) if t.size else 0.0
        out["outside"] = float(union.mean()) if t.size else 0.0
        out["extrapolating"] = bool(out["outside"] > EXTRAPOLATION_FLAG)
        out["reference_range"] = {
            "load_W": [self.ranges["L"][0] * LOAD_REF_W, self.ranges["L"][1] * LOAD_REF_W],
            "igv_deg": [IGV_LO_DEG + IGV_SPAN_DEG * self.ranges["I"][0],
                        IGV_LO_DEG + IGV_SPAN_DEG * self.ranges["I"][1]],
            "T0_K": list(self.ranges["T0"])}
        out["test_range"] = {"load_W": [float(op["L"].min() * LOAD_REF_W),
                                        float(op["L"].max() * LOAD_REF_W)],
                             "T0_K": [float(op["T0"].min()), float(op["T0"].max())]}
        return out

    def summary(self) -> dict[str, Any]:
        return {"method": "bayesian ridge, held-out calibrated (Kennedy & O'Hagan 2001)",
                "features": self.names, "uses_T0": self.use_t0, "ambient": list(self.ambient),
                "blocks": self.n_blocks,
                "block_s": BLOCK_S, "references": self.n_references,
                "validation": ("leave-one-reference-out" if self.n_references >= 2
                               else f"{FOLDS} contiguous time folds"),
                "channels": {c: m.summary() for c, m in self.models.items()},
                "notes": self.notes}


def learn(refs: Sequence[tuple[BagData, np.ndarray, np.ndarray]],
          channels: Sequence[str], lags: Sequence[float] = (),
          ambient: Sequence[str] = ()) -> Discrepancy:
    """Fit the discrepancy on references: (bag, residuals R (N, C), rows used (bool N));
    ``lags``: time constants (s) of soak features L - lag_tau(L) added to the basis (heat
    soakage of the hot section and exhaust casing, which a first-order lag of the load
    represents and the 5 / 30 / 180 s load changes do not); ``ambient``: day-level ambient
    features (``AMBIENT_FEATURES``) to add, each kept only when every reference carries it
    and they span at least ``AMBIENT_SPAN_MIN`` of it."""
    lags = tuple(float(x) for x in lags)
    amb = [a for a in ambient if all(has_ambient(b, a) for b, _, _ in refs)]
    Xs, Ys, Ts, G = [], [], [], []
    keys = ("L", "I", "T0", *amb)
    ops: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    for g, (bag, R, rows) in enumerate(refs):
        use = rows & np.all(np.isfinite(R), axis=1)
        t = bag.ty[use]
        op = operating_point(bag, t, lags, amb)
        Xf, _ = design(op, True, lags, amb)
        Xb, tb = block_means(t, np.column_stack([Xf, R[use], *(op[k] for k in keys)]))
        p = Xf.shape[1]
        Xs.append(Xb[:, :p])
        Ys.append(Xb[:, p:p + len(channels)])
        for j, k in enumerate(keys):
            ops[k].append(Xb[:, p + len(channels) + j])
        Ts.append(tb + 1e7 * g)
        G.append(np.full(tb.size, g))
    X = np.vstack(Xs)
    Y = np.vstack(Ys)
    t = np.concatenate(Ts)
    groups = np.concatenate(G)
    if X.shape[0] < MIN_BLOCKS:
        raise ValueError(f"reference too short for a discrepancy model: {X.shape[0]} blocks "
                         f"of {BLOCK_S:g} s (need {MIN_BLOCKS})")
    ranges = {k: (float(np.min(np.concatenate(v))), float(np.max(np.concatenate(v))))
              for k, v in ops.items()}
    use_t0 = ranges["T0"][1] - ranges["T0"][0] >= T0_SPAN_MIN_K
    _, names = design({k: np.zeros(1) for k in ["L", "I", "T0", *amb]
                       + [f"d{a}{d:g}" for d in DELAYS_S for a in "LI"]
                       + [lag_key(x) for x in lags]}, True, lags, amb)
    notes = [] if use_t0 else [f"T0 not a feature: the references span only "
                               f"{ranges['T0'][1] - ranges['T0'][0]:.1f} K"]
    drop = [] if use_t0 else ["T0"]
    for a in list(amb):
        span = ranges[a][1] - ranges[a][0]
        if span < AMBIENT_SPAN_MIN[a]:
            drop.append(a)
            amb.remove(a)
            notes.append(f"{a} not a feature: the references span only {span:.4g} "
                         f"(need {AMBIENT_SPAN_MIN[a]:g} SI)")
    for name in drop:
        k = names.index(name)
        X = np.delete(X, k, axis=1)
        names = names[:k] + names[k + 1:]
    for a in ambient:
        if a not in ranges:
            notes.append(f"{a} not a feature: not carried by every reference")
    mu, sd = X.mean(axis=0), X.std(axis=0)
    flat = sd < 1e-9
    sd = np.where(flat, 1.0, sd)  # a constant feature: standardised to 0, no effect
    Z = (X - mu) / sd
    folds = _folds(groups, t)
    models = {c: fit_channel(Z, Y[:, j], folds) for j, c in enumerate(channels)}
    return Discrepancy(channels=tuple(channels), names=names, use_t0=use_t0, mu=mu, sd=sd,
                       lo=X.min(axis=0), hi=X.max(axis=0), models=models, ranges=ranges,
                       n_blocks=int(X.shape[0]), n_references=len(refs), notes=notes,
                       lags=lags, ambient=tuple(amb))
