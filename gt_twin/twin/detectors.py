"""The reference detectors on the whitened block residual z: their settings
(:class:`MonitorConfig`), thresholds solved from the unit's false-alarm rate
(:func:`thresholds`, formulas in :mod:`gt_twin.twin.arl`) and the EWMA / CUSUM per channel
and MEWMA for the unit with hysteresis (:class:`BlockDetectors`); docs/monitoring.md
"Detectors and thresholds from a false-alarm rate", "Which detector decides"."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gt_twin.gap import discrepancy as DM
from gt_twin.twin.arl import (
    channel_arl,
    cusum_arl,
    ewma_arl,
    mewma_arl,
    mewma_offset_arl,
    mewma_offset_nodes,
    offset_arl,
    solve_threshold,
    solve_threshold_log,
)
from gt_twin.twin.monitoring import OK, WARN, hysteresis_step

BLOCK_S = DM.BLOCK_S  # s, block means (the discrepancy model's own block length)
SECONDS_PER_DAY = 86400.0
CUSUM_K_OFFSETS = 4.0  # CUSUM reference value at least this many day-to-day offset sds
# a channel carries the MEWMA's signal (is named by it) from this share of T^2 on (the
# largest share always); once named it stays until the unit clears
NAME_SHARE = 0.2


@dataclass(frozen=True)
class MonitorConfig:
    """Settings of the reference monitor (days of healthy running per false alarm)."""

    # which detector sets the channel levels: mewma (the unit's MEWMA, on the channels that
    # carry its signal) | ewma | cusum (per channel); docs/monitoring.md "Which detector
    # decides"
    method: str = "mewma"
    arl_warn_days: float = 20.0  # unit in-control ARL of a WARN, days
    arl_error_days: float = 200.0  # unit in-control ARL of an ERROR, days
    ewma_lambda: float = 0.05  # per block of BLOCK_S
    cusum_k: float = 0.5  # reference value, in whitened sd
    mewma_lambda: float = 0.05
    clear_blocks: int = 12  # hysteresis: below clear_fraction of the threshold this long
    clear_fraction: float = 0.5
    learn_s: float = 600.0  # no reference: learn on the first learn_s s after settling
    relearn_s: float = 1800.0  # window a re-learn uses (the last relearn_s s)
    history_events: int = 100  # alarm history kept
    mewma_offsets: bool = True  # MEWMA threshold over the day-to-day offsets (2-D chain)
    gate: bool = True  # hold the detectors outside the reference's coverage
    gate_load_margin: float = DM.LOAD_MARGIN  # of 120 MW, on load and load changes
    gate_t0_margin_k: float = DM.T0_MARGIN_K  # K, on ambient
    # the day-to-day offset sd enters the thresholds at this one-sided upper confidence
    # bound (chi-square, dof = the leave-one-out estimates); 0: the estimate itself
    offset_confidence: float = 0.8
    # the slow within-day wander of z beyond the AR(1) (ReferenceModel.slow_sd) enters the
    # thresholds as a further random offset (docs/monitoring.md "Slow wander")
    slow_wander: bool = True

    def __post_init__(self) -> None:
        if self.method not in ("ewma", "cusum", "mewma"):
            raise ValueError(f"monitor method {self.method!r}: use ewma, cusum or mewma")
        if not 0.0 < self.arl_warn_days < self.arl_error_days:
            raise ValueError("need 0 < arl_warn_days < arl_error_days")
        for k in ("ewma_lambda", "mewma_lambda"):
            if not 0.0 < getattr(self, k) <= 1.0:
                raise ValueError(f"{k} must be in (0, 1]")
        if not 0.0 <= self.offset_confidence < 1.0:
            raise ValueError("offset_confidence must be in [0, 1)")
        if self.learn_s < DM.MIN_BLOCKS * BLOCK_S or self.relearn_s < DM.MIN_BLOCKS * BLOCK_S:
            raise ValueError(f"learn_s and relearn_s must be >= {DM.MIN_BLOCKS * BLOCK_S:g} s")


@dataclass(frozen=True)
class Thresholds:
    """Thresholds of the three detectors for WARN and ERROR, from the config's ARL0s."""

    ewma: tuple[float, float]  # L (asymptotic sd of the EWMA)
    cusum_k: float  # reference value (whitened sd): max(cusum_k, CUSUM_K_OFFSETS x offset sd)
    cusum: tuple[float, float]  # h (whitened sd)
    mewma: tuple[float, float]  # H (T^2)
    arl_channel_blocks: tuple[float, float]
    arl_unit_blocks: tuple[float, float]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


_THRESHOLD_CACHE: dict[tuple[Any, ...], Thresholds] = {}


def thresholds(cfg: MonitorConfig, channels: int, offset_sd: float = 0.0,
               mewma_nodes: Sequence[float] = ()) -> Thresholds:
    """Solve the thresholds for the config (cached); ``offset_sd``: sd of a channel's
    day-to-day offset in whitened units (EWMA and CUSUM thresholds then hold the ARL0
    averaged over such offsets, :func:`offset_arl`); ``mewma_nodes``: the MEWMA's offset
    norm nodes (:func:`mewma_offset_nodes`; its threshold then holds the ARL0 averaged over
    them, :func:`mewma_offset_arl`)."""
    offset_sd = round(float(offset_sd), 2)
    nodes = tuple(mewma_nodes)
    key = (cfg.arl_warn_days, cfg.arl_error_days, cfg.ewma_lambda, cfg.cusum_k,
           cfg.mewma_lambda, channels, offset_sd, nodes)
    if key in _THRESHOLD_CACHE:
        return _THRESHOLD_CACHE[key]
    per_day = SECONDS_PER_DAY / BLOCK_S
    unit = (cfg.arl_warn_days * per_day, cfg.arl_error_days * per_day)
    chan = tuple(channel_arl(a, channels) for a in unit)
    lam, sd = cfg.ewma_lambda, offset_sd
    k = max(cfg.cusum_k, CUSUM_K_OFFSETS * sd)
    ew = tuple(solve_threshold(a, lambda x: offset_arl(
        lambda d: ewma_arl(x, lam, 101, d), sd), 1.0, 60.0) for a in chan)
    cu = tuple(solve_threshold(a, lambda x: offset_arl(
        lambda d: cusum_arl(x, k, d), sd), 0.5, 2000.0) for a in chan)
    me0 = tuple(solve_threshold(a, lambda x: mewma_arl(x, cfg.mewma_lambda, channels),
                                1.0, 120.0) for a in unit)
    me = me0 if not nodes else tuple(solve_threshold_log(
        a, lambda x: mewma_offset_arl(x, cfg.mewma_lambda, channels, nodes), h0,
        h0 + 4.0 * max(nodes) ** 2 * (2.0 - cfg.mewma_lambda) / cfg.mewma_lambda)
        for a, h0 in zip(unit, me0, strict=True))
    t = Thresholds(ewma=ew, cusum_k=k, cusum=cu, mewma=me, arl_channel_blocks=chan,  # type: ignore[arg-type]
                   arl_unit_blocks=unit)
    _THRESHOLD_CACHE[key] = t
    return t


class _Hyst:
    """Level with hysteresis: raised at once, lowered after ``n`` blocks below ``frac``."""

    def __init__(self, n: int, frac: float) -> None:
        self.level, self.below, self.n, self.frac = OK, 0, n, frac

    def update(self, score: float, warn: float, err: float) -> int:
        self.level, self.below = hysteresis_step(self.level, self.below, score, warn, err,
                                                 self.frac, self.n)
        return self.level


def offset_sd_bound(sd: np.ndarray, dof: int, confidence: float) -> np.ndarray:
    """One-sided upper confidence bound of offset sds estimated as the RMS of ``dof``
    zero-mean normal offsets: sd sqrt(dof / chi2_{1-confidence}(dof)) (the chi-square
    interval of a variance). Thresholds set with it keep the in-control ARL at least at
    its target with probability ``confidence`` despite few reference periods (guaranteed
    in-control performance: Goedhart, Schoonhoven & Does 2017, J. Qual. Technol. 49:155;
    Jensen et al. 2006, J. Qual. Technol. 38:349). dof < 1 or confidence 0: sd itself."""
    sd = np.asarray(sd, dtype=float)
    if dof < 1 or confidence <= 0.0:
        return sd
    from scipy.stats import chi2

    return sd * float(np.sqrt(dof / chi2.ppf(1.0 - confidence, dof)))


class BlockDetectors:
    """EWMA, CUSUM per channel and MEWMA across channels on whitened blocks z (C,)."""

    def __init__(self, channels: Sequence[str], corr: np.ndarray, cfg: MonitorConfig,
                 offset_sd: np.ndarray | None = None, offset_dof: int = 0,
                 slow_sd: np.ndarray | None = None) -> None:
        self.channels = tuple(channels)
        self.cfg = cfg
        C = len(self.channels)
        sd = np.zeros(C) if offset_sd is None else np.asarray(offset_sd, dtype=float)
        sd = offset_sd_bound(sd, offset_dof, cfg.offset_confidence)
        if cfg.slow_wander and slow_sd is not None:  # a slow offset on top of the day's
            sd = np.sqrt(sd ** 2 + np.asarray(slow_sd, dtype=float) ** 2)
        self.offset_sd_used = sd
        self.thr_ch = [thresholds(cfg, C, float(x)) for x in sd]  # per channel
        w, Q = np.linalg.eigh(0.5 * (corr + corr.T))
        self.decor = Q @ np.diag(1.0 / np.sqrt(np.maximum(w, 1e-3))) @ Q.T  # R^-1/2
        self.mewma_nodes = mewma_offset_nodes(sd, self.decor) if cfg.mewma_offsets else ()
        self.thr = thresholds(cfg, C, 0.0, self.mewma_nodes)
        self.reset()

    def reset(self) -> None:
        C = len(self.channels)
        cfg = self.cfg
        self.ewma = np.zeros(C)
        self.cp = np.zeros(C)
        self.cm = np.zeros(C)
        self.mw = np.zeros(C)
        self.size = np.zeros(C)  # mean residual beyond the reference over the alarm (fraction)
        self._acc = np.zeros(C)
        self._n = np.zeros(C)
        self.hyst = {m: [_Hyst(cfg.clear_blocks, cfg.clear_fraction) for _ in range(C)]
                     for m in ("ewma", "cusum")}
        self.unit_hyst = _Hyst(cfg.clear_blocks, cfg.clear_fraction)
        self.named = np.zeros(C, dtype=bool)  # channels carrying the MEWMA's raise
        self.scores: dict[str, np.ndarray] = {"ewma": np.zeros(C), "cusum": np.zeros(C)}
        self.t2 = 0.0
        self.last: dict[str, Any] = {"ewma": np.zeros(C, dtype=int),
                                     "cusum": np.zeros(C, dtype=int), "mewma": OK,
                                     "mewma_channels": np.zeros(C, dtype=int)}

    def hold(self) -> dict[str, Any]:
        """A block outside the reference's coverage: statistics frozen, no raise, no clear;
        returns the levels as they were."""
        return self.last

    def update(self, z: np.ndarray, e: np.ndarray) -> dict[str, Any]:
        """One block; returns the levels per method (channel arrays: ``ewma``, ``cusum``,
        ``mewma_channels`` = the unit's MEWMA level on the channels it names) and the MEWMA
        level ``mewma``."""
        cfg, thr = self.cfg, self.thr
        lam = cfg.ewma_lambda
        z = np.where(np.isfinite(z), z, 0.0)
        self.ewma = (1.0 - lam) * self.ewma + lam * z
        se = math.sqrt(lam / (2.0 - lam))
        ew = np.abs(self.ewma) / se
        k = np.array([t.cusum_k for t in self.thr_ch])
        cap = np.array([1.5 * t.cusum[1] for t in self.thr_ch])
        self.cp = np.minimum(np.maximum(0.0, self.cp + z - k), cap)
        self.cm = np.minimum(np.maximum(0.0, self.cm - z - k), cap)
        cu = np.maximum(self.cp, self.cm)
        lm = cfg.mewma_lambda
        self.mw = (1.0 - lm) * self.mw + lm * (self.decor @ z)
        self.t2 = float(self.mw @ self.mw) * (2.0 - lm) / lm
        self.scores = {"ewma": ew, "cusum": cu}
        lv = {"ewma": np.array([h.update(float(s), *t.ewma) for h, s, t in
                                zip(self.hyst["ewma"], ew, self.thr_ch, strict=True)]),
              "cusum": np.array([h.update(float(s), *t.cusum) for h, s, t in
                                 zip(self.hyst["cusum"], cu, self.thr_ch, strict=True)])}
        unit = self.unit_hyst.update(min(self.t2, 1.5 * thr.mewma[1]), *thr.mewma)
        if unit >= WARN:  # name the channels carrying the signal (sticky until it clears)
            share = self.mewma_contributions()
            self.named |= share >= NAME_SHARE
            self.named[int(np.argmax(share))] = True
        else:
            self.named[:] = False
        lv["mewma_channels"] = np.where(self.named, unit, OK)
        active = (self.named if cfg.method == "mewma"
                  else np.maximum(lv["ewma"], lv["cusum"]) >= WARN)
        ef = np.where(np.isfinite(e), e, 0.0)
        self._acc = np.where(active, self._acc + ef, 0.0)
        self._n = np.where(active, self._n + 1.0, 0.0)
        self.size = np.where(active, self._acc / np.maximum(self._n, 1.0), ef)
        self.last = {**lv, "mewma": unit}
        return self.last

    def mewma_contributions(self) -> np.ndarray:
        """Share of T^2 per channel: the squared components of the decorrelated EWMA vector
    R^-1/2 E (symmetric root, so component j stays channel j's; a simpler stand-in for the
    contributions T^2 - T^2_(j) of Runger, Alt & Montgomery 1996, *Commun. Stat. Theory
    Methods* 25:2203), for naming the channels of a MEWMA raise."""
        v = self.mw ** 2
        s = float(v.sum())
        return v / s if s > 0 else v
