"""Reference-based fault warning: residuals judged against "the reference at this operating
point", thresholds from a target false-alarm rate (docs/monitoring.md).

A **reference** is a healthy period of the unit replayed through the twin (its calibration).
On it, per compared channel, the reference discrepancy model of
:mod:`gt_twin.gap.discrepancy` (Bayesian ridge on operating-point features, held-out
calibrated predictive variance; reused as it is) is learned on ``BLOCK_S`` = 5 s block
means of the residual. On-line, every 5 s block mean ybar_k of the residual gives

    u_k = (ybar_k - M(x_k)) / sqrt(V(x_k) + c^2 s^2)        (standardised, ~unit variance)
    z_k = (u_k - phi u_{k-1}) / sqrt(1 - phi^2)             (AR(1) prewhitening)

with M, V the discrepancy's mean and calibrated variance at the block's operating point x_k
and phi the lag-1 autocorrelation of u on the reference (the correlated-noise model of the
block residual: the slow propagated input noise and the structure the basis misses;
Montgomery, *Introduction to Statistical Quality Control*, ch. 10, residual charts of an
AR fit). A block after a pause (settling, a gap) starts the AR(1) memory again.

Detectors on z (all three run; ``method`` picks the one that sets the channel levels; the
default ``mewma`` raises a channel only with the unit's MEWMA, on the channels carrying its
signal — one false-alarm rate for the unit, docs/monitoring.md "Which detector decides"):

- **EWMA** per channel (Roberts 1959): E_k = (1 - lam) E_{k-1} + lam z_k, alarm at
  |E_k| > L sqrt(lam / (2 - lam)); its in-control ARL from the Markov-chain approximation of
  Brook & Evans (1972) as used by Lucas & Saccucci (1990, *Technometrics* 32:1).
- **CUSUM** per channel, two-sided (Page 1954), reference k, decision interval h; ARL from
  Siegmund's approximation (Siegmund 1985, *Sequential Analysis*): one side
  ARL = (exp(2 k b) - 2 k b - 1) / (2 k^2), b = h + 1.166; two sides 1/ARL = 2/ARL+.
- **MEWMA** on the vector of z across channels (Lowry, Woodall, Champ & Rigdon 1992,
  *Technometrics* 34:46), decorrelated by the reference's correlation matrix of z:
  T^2 = E' S^-1 E, S = lam / (2 - lam) R; ARL from the one-dimensional Markov chain of
  Runger & Prabhu (1996, *JASA* 91:1701) on ||E||^2 (non-central chi-square transitions).

**Thresholds from ARL0.** ``arl_warn_days`` / ``arl_error_days`` are the in-control average
run lengths wanted *for the unit* (days of healthy running per false WARN / ERROR). The
per-channel detectors share that rate with Sidak's correction over the C channels
(per-block false-alarm probability 1 - (1 - 1/ARL_unit)^(1/C)); the MEWMA is one statistic
for the unit and takes ARL_unit itself. The thresholds are solved from the ARL formulas
above by bisection; a test checks the formulas against Monte-Carlo at shorter ARLs.

**Day-to-day offsets** (``offset_sd``, measured leave-one-reference-out) enter the
thresholds: EWMA / CUSUM per channel by the ARL averaged over N(0, sd^2) offsets, the MEWMA
by its off-target ARL from the two-dimensional chain of Runger & Prabhu (1996) averaged over
the offset norm's distribution (:func:`mewma_offset_arl`).

**Coverage gate.** A block whose load, load change (5 / 30 / 180 s) or ambient lies outside
the reference's range (plus margins) is *held*: the statistics are frozen (no raise, no
clear), the AR(1) memory restarts after it, and /diagnostics says why in one line
(:meth:`ReferenceModel.gate`).

Without a reference the monitor learns one from the first ``learn_s`` seconds of residuals
(after settling) as the twin did before, but with the same model (it then extrapolates
widely: the predictive variance grows outside that window's operating range).
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gt_twin.gap import discrepancy as DM
from gt_twin.gap.data import BagData
from gt_twin.twin.alarms import AlarmBook
from gt_twin.twin.detectors import (
    BLOCK_S,
    BlockDetectors,
    MonitorConfig,
)
from gt_twin.twin.monitoring import LEVEL_NAMES, OK, WARN

HISTORY_S = max(DM.DELAYS_S) + 2.0 * DM.INPUT_SMOOTH_S + BLOCK_S  # inputs kept for features
PHI_MAX = 0.95
# s, time constants of the discrepancy's soak features L - lag_tau(L) (heat soakage of the
# hot section / exhaust casing, docs/monitoring.md "Heat soakage"); () = none
SOAK_LAGS_S: tuple[float, ...] = ()
# day-level ambient features of the discrepancy (P0, humidity ratio): used when every
# reference carries them and spans enough of them (DM.AMBIENT_SPAN_MIN; session 7: unit 4's
# P7 day offsets follow the day's humidity and P0, docs/monitoring.md)
AMBIENT_FEATURES: tuple[str, ...] = DM.AMBIENT_FEATURES
SLOW_WINDOW_S = 600.0  # s, window of the slow within-day wander of z (>> the EWMA memory)
# engineering units of an alarm's size: (unit, factor on residual x measured value SI)
LOAD_REF_W_MW = DM.LOAD_REF_W / 1e6  # MW per unit of the load features
# the gated features (discrepancy names) and how /diagnostics names them
GATE_FEATURES = (("L", "load"), ("dL5s", "load change over 5 s"),
                 ("dL30s", "load change over 30 s"), ("dL180s", "load change over 180 s"))
ENG_UNITS = {"T3": ("K", 1.0), "T7": ("K", 1.0), "P3": ("kPa", 1e-3), "P7": ("kPa", 1e-3),
             "Ngen": ("MW", 1e-6), "n": ("rpm", 30.0 / math.pi)}




# ------------------------------------------------------------------ the reference model
@dataclass
class ReferenceModel:
    """What healthy looks like: discrepancy (mean, variance), AR(1) and correlation of z."""

    channels: tuple[str, ...]
    discrepancy: DM.Discrepancy
    phi: np.ndarray  # (C,) lag-1 coefficient of the standardised block residual u
    noise_var: np.ndarray  # (C,) c^2 s^2 of each channel's discrepancy (block variance)
    corr: np.ndarray  # (C, C) correlation of the whitened z on the reference
    blocks: int
    source: str = ""
    z_sd: dict[str, float] = field(default_factory=dict)  # sd of z on the reference
    offset_sd: np.ndarray | None = None  # (C,) day-to-day offset of z (leave-one-out)
    offset_dof: int = 0  # number of leave-one-out offsets offset_sd was estimated from
    # (C,) sd of the slow within-day wander of held-out z (SLOW_WINDOW_S means beyond the
    # white 1 / n; leave-one-out) and the number of windows it was estimated from
    slow_sd: np.ndarray | None = None
    slow_windows: int = 0
    # (C,) the leave-one-out offset sd of the model with its ambient features (offset_sd
    # is the larger of it and the ambient-free model's, :func:`learn_model`); None without
    offset_sd_ambient: np.ndarray | None = None

    def standardise(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Block features X (K, p) and residual block means Y (K, C) -> (u, e)."""
        M, V = self.discrepancy.predict(X)
        e = Y - M
        return e / np.sqrt(V + self.noise_var[None, :]), e

    def gate(self, X: np.ndarray, T0: np.ndarray, cfg: MonitorConfig
             ) -> tuple[np.ndarray, list[str]]:
        """Coverage gate on block features X (K, p) and ambient T0 (K,) K: (held (K,), one
        line per held block saying why, '' otherwise). Inputs only (load, its changes over
        5 / 30 / 180 s, ambient) against the reference blocks' range plus the margins; IGV is
        not gated (under T7 control it is moved by the effects the monitor is to see)."""
        d = self.discrepancy
        K = X.shape[0]
        held = np.zeros(K, dtype=bool)
        why = [""] * K
        if not cfg.gate:
            return held, why
        checks = []
        m = cfg.gate_load_margin
        for name, label in GATE_FEATURES:
            if name in d.names:
                j = d.names.index(name)
                checks.append((X[:, j], d.lo[j] - m, d.hi[j] + m, d.lo[j], d.hi[j], label,
                               LOAD_REF_W_MW, "MW"))
        lo, hi = d.ranges["T0"]
        mt = cfg.gate_t0_margin_k
        checks.append((np.asarray(T0, dtype=float), lo - mt, hi + mt, lo, hi, "ambient",
                       1.0, "K"))
        for v, a, b, r0, r1, label, f, unit in checks:
            bad = ((v < a) | (v > b)) & ~held
            for k in np.flatnonzero(bad):
                side = "below" if v[k] < a else "above"
                sg = "+" if label.startswith("load change") else ""
                why[k] = (f"held: {label} {v[k] * f:{sg}.1f} {unit} {side} the reference's "
                          f"{r0 * f:{sg}.1f} to {r1 * f:{sg}.1f} {unit}")
            held |= bad
        return held, why

    def summary(self) -> dict[str, Any]:
        return {"source": self.source, "blocks": self.blocks, "block_s": BLOCK_S,
                "phi": dict(zip(self.channels, np.round(self.phi, 4).tolist(), strict=True)),
                "z_sd_on_reference": self.z_sd,
                "offset_sd": (dict(zip(self.channels, np.round(self.offset_sd, 3).tolist(),
                                       strict=True)) if self.offset_sd is not None else None),
                "slow_sd": (dict(zip(self.channels, np.round(self.slow_sd, 3).tolist(),
                                     strict=True)) if self.slow_sd is not None else None),
                "slow_windows": self.slow_windows,
                "offset_sd_with_ambient_features": (
                    dict(zip(self.channels, np.round(self.offset_sd_ambient, 3).tolist(),
                             strict=True)) if self.offset_sd_ambient is not None else None),
                "discrepancy": self.discrepancy.summary()}


def block_features(bag: BagData, t: np.ndarray, R: np.ndarray, disc: DM.Discrepancy | None
                   = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Block means (``BLOCK_S``) of the features and of the residuals R (N, C) at rows t.

    Returns (X (K, p) with the discrepancy's features, Y (K, C), block times (K,)). With
    ``disc`` None all features (T0 included) are returned, as :func:`DM.learn` makes them.
    """
    lags = () if disc is None else disc.lags
    amb = () if disc is None else disc.ambient
    X, _ = DM.design(DM.operating_point(bag, t, lags, amb),
                     True if disc is None else disc.use_t0, lags, amb)
    Xb, tb = DM.block_means(t, np.column_stack([X, R]))
    p = X.shape[1]
    return Xb[:, :p], Xb[:, p:], tb


def _ar1_z(u: np.ndarray, tb: np.ndarray, phi: np.ndarray,
           restart: np.ndarray | None = None) -> np.ndarray:
    """z of the block series u (K, C) at block times tb (restart after a gap, or at the
    blocks where ``restart`` is set)."""
    z = np.empty_like(u)
    prev = None
    tp = -math.inf
    s = np.sqrt(1.0 - phi ** 2)
    for k in range(u.shape[0]):
        if prev is None or tb[k] - tp > 2.0 * BLOCK_S or (restart is not None
                                                          and restart[k]):
            z[k] = u[k]
        else:
            z[k] = (u[k] - phi * prev) / s
        prev, tp = u[k], tb[k]
    return z


def slow_wander(z: np.ndarray, tb: np.ndarray, window_s: float = SLOW_WINDOW_S
                ) -> tuple[np.ndarray, np.ndarray]:
    """Window means of held-out z (K, C) about its own mean: (sum over windows of
    m_w^2 - 1 / n_w per channel (C,), the windows' block counts). Under the AR(1)
    null z is white with unit variance, so E[m_w^2] = 1 / n_w + sigma_slow^2 for a component
    slower than the window; only windows with >= 90 % of their blocks count."""
    C = z.shape[1]
    if z.shape[0] == 0:
        return np.zeros(C), np.zeros(0)
    zc = z - z.mean(axis=0)
    w = np.floor((tb - tb[0]) / window_s).astype(np.int64)
    full = 0.9 * window_s / BLOCK_S
    acc = np.zeros(C)
    ns = []
    for k in np.unique(w):
        sel = w == k
        n = int(sel.sum())
        if n < full:
            continue
        m = zc[sel].mean(axis=0)
        acc += m * m - 1.0 / n
        ns.append(n)
    return acc, np.array(ns, dtype=float)


def learn_model(refs: Sequence[tuple[BagData, np.ndarray, np.ndarray]],
                channels: Sequence[str], source: str = "",
                lags: Sequence[float] | None = None,
                ambient: Sequence[str] | None = None,
                ambient_offset: str = "max") -> ReferenceModel:
    """Learn the reference from healthy (bag, residuals R (N, C), rows used) triples;
    ``lags``: the discrepancy's soak time constants (s; None: ``SOAK_LAGS_S``); ``ambient``:
    its day-level ambient features (None: ``AMBIENT_FEATURES``; each kept only when the
    references carry and span it, :func:`DM.learn`). With ambient features the day-to-day
    offset sd is, per channel, the larger of the leave-one-out offsets' RMS with and without
    them (``ambient_offset`` "max"; "fit": with them only): the features move the mean, but
    leave-one-out between reference days of one program cannot see the day offsets that
    are not ambient (session 7, docs/monitoring.md).

    Raises ValueError (one line) when the reference is too short."""
    if ambient_offset not in ("max", "fit"):
        raise ValueError(f"ambient_offset {ambient_offset!r}: use 'max' or 'fit'")
    lags = SOAK_LAGS_S if lags is None else tuple(float(x) for x in lags)
    ambient = AMBIENT_FEATURES if ambient is None else tuple(ambient)
    disc = DM.learn(refs, channels, lags, ambient)

    def u_of(d: DM.Discrepancy, ref: tuple[BagData, np.ndarray, np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray]:
        bag, R, rows = ref
        use = rows & np.all(np.isfinite(R), axis=1)
        X, Y, tb = block_features(bag, bag.ty[use], R[use], d)
        nv_ = np.array([d.models[c].c2 * d.models[c].fit.s2 for c in channels])
        M, V = d.predict(X)
        return (Y - M) / np.sqrt(V + nv_[None, :]), tb

    us, tbs = [], []
    for ref in refs:
        u, tb = u_of(disc, ref)
        us.append(u)
        tbs.append(tb)
    nv = np.array([disc.models[c].c2 * disc.models[c].fit.s2 for c in channels])
    num = np.zeros(len(channels))
    den = np.zeros(len(channels))
    for u, tb in zip(us, tbs, strict=True):
        ok = np.diff(tb) <= 2.0 * BLOCK_S
        a, b = u[:-1][ok], u[1:][ok]
        a = a - u.mean(axis=0)
        b = b - u.mean(axis=0)
        num += np.sum(a * b, axis=0)
        den += np.sum(a * a, axis=0)
    phi = np.clip(np.where(den > 0, num / np.maximum(den, 1e-300), 0.0), 0.0, PHI_MAX)
    Z = np.vstack([_ar1_z(u, tb, phi) for u, tb in zip(us, tbs, strict=True)])
    C = np.corrcoef(Z, rowvar=False) if Z.shape[0] > 2 else np.eye(len(channels))
    C = np.where(np.isfinite(C), C, 0.0)
    np.fill_diagonal(C, 1.0)
    z_sd = {c: float(np.std(Z[:, j])) for j, c in enumerate(channels)}
    # day-to-day offset: each reference predicted by a model of the others (mean z);
    # a single reference: each half by the other
    offs = []
    slow_acc = np.zeros(len(channels))
    slow_n = 0
    parts = list(refs)
    if len(parts) == 1:  # one reference: its two halves stand for two periods
        bag, R, rows = parts[0]
        t = bag.ty
        mid = 0.5 * (t[rows].min() + t[rows].max()) if rows.any() else 0.0
        parts = [(bag, R, rows & (t < mid)), (bag, R, rows & (t >= mid))]

    def held_out(amb: Sequence[str]) -> list[tuple[np.ndarray, np.ndarray]]:
        """(z, block stamps) of each part under a model of the other parts."""
        out = []
        for g in range(len(parts) if len(parts) >= 2 else 0):
            try:
                d = DM.learn([r for i, r in enumerate(parts) if i != g], channels, lags, amb)
            except ValueError:
                continue
            u, tb = u_of(d, parts[g])
            out.append((_ar1_z(u, tb, phi), tb))
        return out

    for zh, tb in held_out(disc.ambient):
        offs.append(np.mean(zh, axis=0))
        a, n = slow_wander(zh, tb)
        slow_acc += a
        slow_n += n.size
    offset_sd = np.sqrt(np.mean(np.square(offs), axis=0)) if offs else np.zeros(len(channels))
    slow_sd = np.sqrt(np.maximum(slow_acc / max(slow_n, 1), 0.0))
    offset_fit = None
    if disc.ambient and len(parts) >= 2:
        offset_fit = offset_sd
        free = [np.mean(zh, axis=0) for zh, _ in held_out(())] if ambient_offset == "max" \
            else []
        if free:
            offset_sd = np.maximum(offset_fit, np.sqrt(np.mean(np.square(free), axis=0)))
    return ReferenceModel(channels=tuple(channels), discrepancy=disc, phi=phi, noise_var=nv,
                          corr=C, blocks=int(Z.shape[0]), source=source, z_sd=z_sd,
                          offset_sd=offset_sd, offset_dof=len(offs), slow_sd=slow_sd,
                          slow_windows=slow_n, offset_sd_ambient=offset_fit)


def block_t0(bag: BagData, t: np.ndarray) -> np.ndarray:
    """Block means (``BLOCK_S``) of the smoothed ambient T0 (K) at rows t, for the gate."""
    return DM.block_means(t, DM.operating_point(bag, t)["T0"][:, None])[0][:, 0]


def run_blocks(model: ReferenceModel, X: np.ndarray, Y: np.ndarray, tb: np.ndarray,
               cfg: MonitorConfig, T0: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Batch: levels of every method at each block (K, C) (``mewma`` (K,), the unit's;
    ``mewma_channels`` (K, C), the channels it names), z (K, C),
    ``held`` (K,) (the coverage gate; ambient not gated when ``T0`` is None), the scores
    ``ewma_score`` / ``cusum_score`` (K, C), ``t2`` (K,) and ``mewma_share`` (K, C, the
    channels' shares of T^2) after each block, and the ``detectors`` (their thresholds)."""
    u, e = model.standardise(X, Y)
    mid = 0.5 * sum(model.discrepancy.ranges["T0"])
    held, _ = model.gate(X, np.full(X.shape[0], mid) if T0 is None else T0, cfg)
    z = _ar1_z(u, tb, model.phi, np.concatenate([[False], held[:-1]]))
    det = BlockDetectors(model.channels, model.corr, cfg, model.offset_sd, model.offset_dof,
                         model.slow_sd)
    K, C = u.shape
    out = {"ewma": np.zeros((K, C), dtype=np.int8), "cusum": np.zeros((K, C), dtype=np.int8),
           "mewma": np.zeros(K, dtype=np.int8),
           "mewma_channels": np.zeros((K, C), dtype=np.int8), "z": z, "held": held,
           "ewma_score": np.zeros((K, C)), "cusum_score": np.zeros((K, C)),
           "t2": np.zeros(K), "mewma_share": np.zeros((K, C)), "detectors": det}
    tp = -math.inf
    for k in range(K):
        if tb[k] - tp > 2.0 * BLOCK_S and k:
            det.reset()  # a pause: the statistics start again (as the runtime does)
        r = det.hold() if held[k] else det.update(z[k], e[k])
        for m in ("ewma", "cusum", "mewma", "mewma_channels"):
            out[m][k] = r[m]
        out["ewma_score"][k], out["cusum_score"][k] = det.scores["ewma"], det.scores["cusum"]
        out["t2"][k], out["mewma_share"][k] = det.t2, det.mewma_contributions()
        tp = tb[k]
    return out


# ------------------------------------------------------------------ the on-line monitor
class ChannelView:
    """What the runtime and /diagnostics see of one channel (duck type of
    :class:`~gt_twin.twin.monitoring.ResidualDetector`: ``level``, ``learning``, ...)."""

    def __init__(self, monitor: ReferenceMonitor, ch: str) -> None:
        self.m, self.ch = monitor, ch
        self.mean = 0.0  # offset the runtime moves when new factors change the steady residual
        self.level = OK

    @property
    def learning(self) -> bool:
        return self.m.model is None

    def reset(self, relearn: bool = False) -> None:
        self.m.pause()

    def update(self, r: float) -> int:  # the runtime feeds the monitor instead
        return self.level

    def describe(self) -> dict[str, str]:
        return self.m.describe(self.ch)

    def message(self) -> str:
        return self.m.message(self.ch)


class ReferenceMonitor:
    """Streaming reference-based detectors of one twin (see the module docstring).

    Feed :meth:`add_input` (stamp, T0 K, Ngen W, IGV rad; P0 Pa and humidity kg/kg when the
    plant gives them: the reference's ambient features) for every valid input sample and
    :meth:`add_residual` (stamp, {channel: residual}, {channel: measured SI}) for every
    answered measurement outside settling; read ``views`` (per channel), ``unit_level``,
    ``alarms``. :meth:`relearn` takes the last ``relearn_s`` as the new reference.
    """

    def __init__(self, channels: Sequence[str], model: ReferenceModel | None = None,
                 cfg: MonitorConfig | None = None) -> None:
        self.channels = tuple(channels)
        self.cfg = cfg or MonitorConfig()
        if model is not None and tuple(model.channels) != self.channels:
            raise ValueError(f"reference channels {model.channels} differ from the twin's "
                             f"{self.channels} (another mode?)")
        self.model: ReferenceModel | None = None
        self.det: BlockDetectors | None = None
        self.views = {c: ChannelView(self, c) for c in self.channels}
        self.alarms = AlarmBook(self.cfg.history_events)
        self.unit_level = OK
        keep = max(self.cfg.learn_s, self.cfg.relearn_s) + HISTORY_S
        # the soak features' load lags, kept as state from the first input (s)
        self._taus = tuple(sorted(set(SOAK_LAGS_S) | set(
            model.discrepancy.lags if model is not None else ())))
        self._lag = np.zeros(len(self._taus))
        self._inputs: deque[tuple[float, ...]] = deque()  # t, T0, Ngen, IGV, P0, hum, lags
        self._rows: deque[tuple[float, np.ndarray, np.ndarray]] = deque()  # t, r, measured
        self._keep_s = keep
        self._block: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._pending: list[list[tuple[float, np.ndarray, np.ndarray]]] = []
        self._t0: float | None = None  # s, first residual (times are reported from it)
        self._start_ns: int | None = None
        self._last_row = -math.inf
        self._u_prev: np.ndarray | None = None
        self._alarm_blocks: deque[float] = deque()  # block end times with any alarm
        self.blocks = 0
        self.learned_at_s: float | None = None
        self.source = "learning on the first window" if model is None else model.source
        self.relearns = 0
        self.last_relearn = ""
        self._relearn_after: tuple[float, str] | None = None  # (plant s, why) pending
        self.z = np.zeros(len(self.channels))
        self.held = ""  # why the detectors hold (the last block outside coverage), or ''
        self.held_blocks = 0
        if model is not None:
            self._use(model)

    # -------------------------------------------------------------- set-up
    def _use(self, model: ReferenceModel) -> None:
        self.model = model
        self.det = BlockDetectors(self.channels, model.corr, self.cfg, model.offset_sd,
                                  model.offset_dof, model.slow_sd)
        self._u_prev = None
        for v in self.views.values():
            v.mean = 0.0

    def set_origin(self, start_ns: int) -> None:
        """Times in alarms count from this stamp (the replay's first plant stamp)."""
        self._start_ns = int(start_ns)

    @property
    def origin_s(self) -> float | None:
        """Plant time (UTC epoch s) the alarms' times count from (None before any)."""
        return self._start_ns / 1e9 if self._start_ns is not None else self._t0

    def _t_rel(self, t: float) -> float:
        if self._start_ns is not None:
            return t - self._start_ns / 1e9
        return t - (self._t0 if self._t0 is not None else t)

    # -------------------------------------------------------------- feeding
    def add_input(self, stamp_ns: int, T0: float, ngen: float, igv: float,
                  p0: float = math.nan, humidity: float = math.nan) -> None:
        """One valid input sample (SI: K, W, rad; ambient P0 Pa and humidity ratio kg/kg,
        NaN when the plant does not give them)."""
        t = stamp_ns / 1e9
        if not (math.isfinite(T0) and math.isfinite(ngen) and math.isfinite(igv)):
            return
        if self._inputs and t <= self._inputs[-1][0]:
            if t < self._inputs[-1][0] - 5.0:  # time went back (a bag loop): start again
                self._inputs.clear()
            else:
                return
        if self._taus:  # the soak features' load lags (none by default)
            x = ngen / DM.LOAD_REF_W
            if not self._inputs:
                self._lag[:] = x  # soaked at the first load (as DM.load_lag)
            else:
                a = np.exp(-(t - self._inputs[-1][0]) / np.asarray(self._taus))
                self._lag = a * self._lag + (1.0 - a) * x
        self._inputs.append((t, T0, ngen, igv, float(p0), float(humidity),
                             *self._lag.tolist()))
        while self._inputs and self._inputs[0][0] < t - self._keep_s:
            self._inputs.popleft()
        self._flush()

    def add_residual(self, stamp_ns: int, residuals: Mapping[str, float] | Iterable[
            tuple[str, float]], measured: Mapping[str, float]) -> None:
        """One answered measurement's residuals (fractions) and measured values (SI)."""
        t = stamp_ns / 1e9
        rmap = dict(residuals)
        r = np.array([rmap.get(c, math.nan) for c in self.channels], dtype=float)
        y = np.array([measured.get(c, math.nan) for c in self.channels], dtype=float)
        if not np.isfinite(r).any():
            return
        if self._t0 is None:
            self._t0 = t
        if t < self._last_row - 5.0:  # a bag loop: start the block series again
            self.pause()
            self._rows.clear()
        if t - self._last_row > 2.0 * BLOCK_S:
            self._close(gap=True)
        if self._block and t >= self._block[0][0] + BLOCK_S:
            self._close(gap=False)
        self._block.append((t, r, y))
        self._last_row = max(self._last_row, t)
        self._flush()

    def pause(self) -> None:
        """The twin re-trimmed or settles: close the block, restart the AR(1) memory."""
        self._close(gap=True)

    def _close(self, gap: bool) -> None:
        if self._block:
            self._pending.append(self._block)
            self._block = []
        if gap:
            self._pending.append([])  # a marker: the block after it starts AR(1) again

    def _flush(self) -> None:
        """Process closed blocks once the inputs reach past them (centred smoothing)."""
        if not self._inputs:
            return
        newest = self._inputs[-1][0]
        while self._pending:
            blk = self._pending[0]
            if blk and blk[-1][0] + 0.5 * DM.INPUT_SMOOTH_S > newest:
                return
            self._pending.pop(0)
            if not blk:
                self._u_prev = None
                if self.det is not None:
                    self.det.reset()
                continue
            self._process(blk)

    def _input_bag(self, since: float = -math.inf) -> BagData:
        """The kept inputs (from plant time ``since``, s) as a BagData for the features."""
        if math.isfinite(since):
            k = len(self._inputs)
            while k > 0 and self._inputs[k - 1][0] >= since:
                k -= 1
            A = np.array(list(itertools.islice(self._inputs, k, None)))
        else:
            A = np.array(self._inputs)
        U = np.zeros((A.shape[0], 5))
        U[:, 0], U[:, 1] = A[:, 1], A[:, 4]  # island order T0 P0 Wf Ngen IGV
        U[:, 3], U[:, 4] = A[:, 2], A[:, 3]
        extras = {DM.lag_key(tau): A[:, 6 + i] for i, tau in enumerate(self._taus)}
        if np.isfinite(A[:, 5]).any():
            extras["humidity"] = A[:, 5]
        return BagData(tu=A[:, 0], U=U, ty=A[:, 0], Y=np.zeros((A.shape[0], 5)),
                       mode="island", extras=extras)

    def _process(self, blk: list[tuple[float, np.ndarray, np.ndarray]]) -> None:
        t = np.array([b[0] for b in blk])
        R = np.vstack([b[1] for b in blk])
        Ym = np.vstack([b[2] for b in blk])
        for row in blk:
            self._rows.append(row)
        while self._rows and self._rows[0][0] < t[-1] - self._keep_s:
            self._rows.popleft()
        if self.model is None:
            span = t[-1] - (self._rows[0][0] if self._rows else t[-1])
            if span >= self.cfg.learn_s:
                self._learn_window("first window", self.cfg.learn_s)
            return
        assert self.det is not None
        bag = self._input_bag(float(t[0]) - HISTORY_S)
        disc = self.model.discrepancy
        missing = [a for a in disc.ambient if not DM.has_ambient(bag, a)]
        if missing:  # the reference uses an ambient input this plant stream lacks: hold
            self.held = (f"held: no {', '.join(missing)} input (the reference's "
                         "discrepancy uses it)")
            self.held_blocks += 1
            self._u_prev = None
            return
        op = DM.operating_point(bag, t, disc.lags, disc.ambient)
        X, _ = DM.design(op, disc.use_t0, disc.lags, disc.ambient)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column: held below
            x = np.nanmean(X, axis=0)[None, :]
            y = np.nanmean(R, axis=0)[None, :]
            ymeas = np.nanmean(Ym, axis=0)
            t0 = float(np.nanmean(op["T0"]))
        held, why = self.model.gate(x, np.array([t0]), self.cfg)
        if not held[0] and not np.all(np.isfinite(x)):
            held[0] = True
            why[0] = ("held: " + ", ".join(n for n, v in zip(disc.names, x[0], strict=True)
                                            if not math.isfinite(v)) + " not finite")
        self.held = why[0] if held[0] else ""
        if held[0]:  # outside the reference's coverage: frozen, AR(1) memory restarts
            self.held_blocks += 1
            self._u_prev = None
            return
        offs = np.array([self.views[c].mean for c in self.channels])
        u, e = self.model.standardise(x, y - offs[None, :])
        u, e = u[0], e[0]
        if self._u_prev is None:
            z = u
        else:
            phi = self.model.phi
            z = (u - phi * self._u_prev) / np.sqrt(1.0 - phi ** 2)
        self._u_prev = np.where(np.isfinite(u), u, 0.0)
        self.z = z
        res = self.det.update(z, e)
        self.blocks += 1
        method = self.cfg.method
        lv = res["mewma_channels" if method == "mewma" else method]
        self.unit_level = int(res["mewma"])
        t_s = self._t_rel(float(t[-1]))
        any_alarm = False
        for j, c in enumerate(self.channels):
            level = int(lv[j])
            self.views[c].level = level
            unit, f = ENG_UNITS.get(c, ("", 1.0))
            size = float(self.det.size[j] * ymeas[j] * f) if math.isfinite(ymeas[j]) else 0.0
            self.alarms.set(c, level, t_s, method, size, unit)
            any_alarm |= level >= WARN
        share = self.det.mewma_contributions()  # the named channels, largest share first
        top = tuple(self.channels[j] for j in np.argsort(-share) if self.det.named[j])
        self.alarms.set("unit", self.unit_level, t_s, "mewma", 0.0, "", top)
        any_alarm |= self.unit_level >= WARN
        if any_alarm:
            self._alarm_blocks.append(float(t[-1]))
        while self._alarm_blocks and self._alarm_blocks[0] < t[-1] - self._keep_s:
            self._alarm_blocks.popleft()
        pend = self._relearn_after
        if pend is not None and t[-1] - pend[0] >= self.cfg.relearn_s:
            done, _ = self.relearn(pend[1])
            if done:  # refused (alarm in the window): tried again at the next block
                self._relearn_after = None

    def schedule_relearn(self, after_s: float, why: str) -> None:
        """Re-learn once ``relearn_s`` s of clean residuals after plant time ``after_s`` (s)
        are in (an accepted calibration, a water wash): the old reference no longer holds."""
        self._relearn_after = (float(after_s), why)

    # -------------------------------------------------------------- learning
    def _window(self, seconds: float) -> tuple[BagData, np.ndarray, np.ndarray] | None:
        if not self._rows or not self._inputs:
            return None
        t_end = self._rows[-1][0]
        rows = [r for r in self._rows if r[0] >= t_end - seconds]
        bag = self._input_bag()
        ty = np.array([r[0] for r in rows])
        R = np.vstack([r[1] for r in rows])
        bag.ty = ty
        bag.Y = np.zeros_like(R)
        return bag, R, np.ones(ty.size, dtype=bool)

    def _learn_window(self, why: str, seconds: float) -> str:
        w = self._window(seconds)
        if w is None:
            return "no residuals to learn from"
        try:
            model = learn_model([w], self.channels, source=why)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return f"cannot learn: {exc}"
        self._use(model)
        self.source = why
        self.learned_at_s = self._t_rel(float(w[0].ty[-1]))
        return ""

    def relearn(self, why: str = "operator request") -> tuple[bool, str]:
        """Take the last ``relearn_s`` s as the new reference; refused while in alarm or
        when any block of that window was in alarm. Returns (done, one-line reason)."""
        if self.alarms.in_alarm():
            names = ", ".join(sorted(self.alarms.active))
            return False, f"refused: in alarm ({names}); re-learning would hide the fault"
        if not self._rows:
            return False, "refused: no residuals yet"
        t_end = self._rows[-1][0]
        bad = [a for a in self._alarm_blocks if a >= t_end - self.cfg.relearn_s]
        if bad:
            return False, (f"refused: the last {self.cfg.relearn_s:.0f} s contain alarm "
                           f"blocks (latest {self._t_rel(bad[-1]):.0f} s); wait until the "
                           "window is clean")
        span = t_end - self._rows[0][0]
        if span < DM.MIN_BLOCKS * BLOCK_S:
            need = DM.MIN_BLOCKS * BLOCK_S
            return False, f"refused: only {span:.0f} s of residuals (need {need:.0f})"
        err = self._learn_window(f"re-learned ({why})", self.cfg.relearn_s)
        if err:
            return False, err
        self.relearns += 1
        self.last_relearn = f"{why} at {self.learned_at_s:.0f} s"
        return True, (f"re-learned on the last {min(span, self.cfg.relearn_s):.0f} s "
                      f"({self.model.blocks if self.model else 0} blocks)")

    # -------------------------------------------------------------- reporting
    def describe(self, ch: str) -> dict[str, str]:
        j = self.channels.index(ch)
        out = {"level": LEVEL_NAMES[self.views[ch].level], "learning": str(self.learning),
               "reference": self.source, "blocks": str(self.blocks),
               "held_blocks": str(self.held_blocks), "held": self.held or "no"}
        if self.det is not None and self.model is not None:
            thr = self.det.thr_ch[j]
            out.update({
                "method": self.cfg.method, "z": f"{self.z[j]:.3g}",
                "ewma_score": f"{self.det.scores['ewma'][j]:.3g}",
                "ewma_warn_error": f"{thr.ewma[0]:.3g} / {thr.ewma[1]:.3g}",
                "cusum_score": f"{self.det.scores['cusum'][j]:.3g}",
                "cusum_warn_error": f"{thr.cusum[0]:.3g} / {thr.cusum[1]:.3g}",
                "mewma_share": f"{self.det.mewma_contributions()[j]:.2f}",
                "phi": f"{self.model.phi[j]:.3g}",
                "arl0_unit_days_warn_error": f"{self.cfg.arl_warn_days:g} / "
                                             f"{self.cfg.arl_error_days:g}"})
        return out

    @property
    def learning(self) -> bool:
        return self.model is None

    def message(self, ch: str) -> str:
        if self.model is None:
            return f"learning the reference on the first {self.cfg.learn_s:.0f} s"
        a = self.alarms.active.get(ch)
        if a is not None:
            return a.text() + (f"; {self.held}" if self.held else "")
        if self.held:
            return self.held
        j = self.channels.index(ch)
        if self.cfg.method == "mewma" and self.det is not None:
            ew, warn = float(self.det.scores["ewma"][j]), self.det.thr_ch[j].ewma[0]
            if ew >= warn:  # shown, not raised: the unit's MEWMA decides (docs/monitoring.md)
                return (f"EWMA {ew:.3g} above its WARN threshold {warn:.3g}, not named by "
                        "the unit's MEWMA (not an alarm)")
        return "residual as the reference's at this operating point"

    def unit_message(self) -> str:
        if self.model is None:
            return f"learning the reference on the first {self.cfg.learn_s:.0f} s"
        a = self.alarms.active.get("unit")
        if a is None:
            if self.held:
                return self.held
            return f"T2 {self.det.t2:.3g} within the reference's noise (MEWMA)" if self.det \
                else ""
        return a.text() + (f"; {self.held}" if self.held else "")


def reference_from_bag(path: str, factors: Any, mode: str, engine: Any = None,
                       namespace: str | None = None, settle_s: float = 5.0,
                       dstep: float | None = None, kind: str = "icv") -> ReferenceModel:
    """Learn the reference from a healthy bag: the twin (these factors, zero-order-hold
    inputs as the runtime takes them) replayed on it by :func:`gt_twin.gap.twin.run_twin`,
    residuals after ``settle_s``. Raises GtTwinError subclasses with one line."""
    from gt_twin.errors import InputError
    from gt_twin.gap.data import load_bag
    from gt_twin.gap.twin import TwinSpec, at_measurements, run_twin, widened
    from gt_twin.model.engine import Engine

    eng = engine if engine is not None else Engine()
    bag = load_bag(path, eng, namespace, mode=mode)
    return reference_from_data(bag, factors, mode, eng, settle_s, dstep, kind, source=path,
                               runner=(TwinSpec, at_measurements, run_twin, widened),
                               error=InputError)


def reference_from_data(bag: BagData, factors: Any, mode: str, engine: Any,
                        settle_s: float = 5.0, dstep: float | None = None,
                        kind: str = "icv", source: str = "", runner: Any = None,
                        error: Any = ValueError) -> ReferenceModel:
    """As :func:`reference_from_bag` on a BagData already in memory."""
    if runner is None:
        from gt_twin.gap.twin import TwinSpec, at_measurements, run_twin, widened
    else:
        TwinSpec, at_measurements, run_twin, widened = runner
    step = float(dstep) if dstep is not None else float(engine.dstep)
    spec = TwinSpec(widened(engine), factors, kind=kind, dstep=step, mode=mode)
    R, ok = twin_residuals(bag, spec, run_twin, at_measurements)
    rows = ok & (bag.ty >= bag.ty[0] + settle_s)
    try:
        return learn_model([(bag, R, rows)], bag.channels, source=source)
    except ValueError as exc:
        raise error(f"reference {source}: {exc}") from exc


def twin_residuals(bag: BagData, spec: Any, run_twin: Any, at_measurements: Any
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (measured - twin) / measured (N, C) at the bag's measurement rows."""
    run = run_twin(spec, bag.tu, bag.U)
    Ys, ok = at_measurements(run, bag.ty)
    with np.errstate(divide="ignore", invalid="ignore"):
        R = (bag.Y - Ys) / bag.Y
    return R, ok & np.all(np.isfinite(R), axis=1)


def learn_for_runtime(rt: Any, reference: str, cfg: MonitorConfig | None = None,
                      namespace: str | None = None) -> ReferenceMonitor:
    """Learn ``reference`` (a bag, or a record: the calibrator's reference window or the bag
    a record names; :func:`gt_twin.twin.reference_source.resolve_reference`) for the twin
    runtime ``rt`` (its mode, engine, step and factors unless the record has its own) and
    switch the runtime's detectors to it."""
    from gt_twin.errors import InputError
    from gt_twin.twin.reference_source import load_reference_data, resolve_reference

    src = resolve_reference(reference)
    bag = load_reference_data(src, rt.engine, rt.mode, namespace)
    model = reference_from_data(bag, src.factors if src.factors is not None else rt.factors,
                                rt.mode, rt.engine, settle_s=max(rt.config.settle_time, 5.0),
                                dstep=float(rt.model.dstep),
                                kind=str(getattr(rt.model, "kind", "icv")), source=src.label,
                                error=InputError)
    return rt.use_reference(model, cfg)


def alarms_message(monitor: ReferenceMonitor | None, name: str, hardware_id: str
                   ) -> tuple[int, str] | None:
    """(version, JSON text) of ``twin/alarms`` (std_msgs/String, latched): the active alarms
    and their history (docs/monitoring.md); None without reference detectors."""
    import json

    if monitor is None:
        return None
    body = {"twin": name, "hardware_id": hardware_id, "reference": monitor.source,
            "learning": monitor.learning, "unit_level": LEVEL_NAMES[monitor.unit_level],
            **monitor.alarms.as_dict()}
    return monitor.alarms.version, json.dumps(body, allow_nan=False, default=float)


def relearn_request(monitor: ReferenceMonitor | None) -> tuple[bool, str]:
    """The ``~/relearn`` service (std_srvs/Trigger): (success, message)."""
    if monitor is None:
        return False, "no reference detectors (set the 'reference' parameter)"
    return monitor.relearn("operator request (~/relearn)")
