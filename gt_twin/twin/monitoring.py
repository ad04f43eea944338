"""Residual monitoring for fault warning: one detector per measured channel.

Each detector first learns the residual's mean and noise level over a healthy window
(``learn_samples`` samples), then runs an EWMA (Roberts 1959; Montgomery, *Introduction to
Statistical Quality Control*, ch. 9) or a two-sided CUSUM (Page 1954) on the standardised
residual. Levels follow diagnostic_msgs/DiagnosticStatus: OK 0, WARN 1, ERROR 2, STALE 3.
Hysteresis: a level is raised as soon as its threshold is crossed and lowered only after
the statistic has stayed below ``clear_fraction`` of that threshold for ``clear_samples``
samples. Non-finite residuals are skipped (counted), never fed into the statistic.

Spikes: the EWMA takes the standardised residual clipped at +-``ewma_clip`` sigma (a
Huber-type bound, as in robust control charts: Lucas & Crosier 1982, *Technometrics* 24;
Borror, Montgomery & Runger 1999, *J. Quality Technology* 31), so that a short burst of
absurd values cannot hold the alarm for long after it ends; a sustained fault still drives
the statistic to the clip and alarms within a few samples (the CUSUM sums are capped
likewise). Values that are no measurement at all never get here: the twin refuses them
(gt_twin.twin.inputs.MEASUREMENT_RANGES).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def hysteresis_step(level: int, below: int, score: float, warn: float, err: float,
                    clear_fraction: float, clear_count: int) -> tuple[int, int]:
    """One update of a level with hysteresis: ``(level, below)`` after ``score``. Raised at
    once when a threshold is crossed; lowered only after ``clear_count`` consecutive
    updates below ``clear_fraction`` of the threshold of the current level."""
    raised = ERROR if score >= err else WARN if score >= warn else OK
    if raised > level:
        return raised, 0
    if raised < level:
        threshold = err if level == ERROR else warn
        if score < clear_fraction * threshold:
            below += 1
            return (raised, 0) if below >= clear_count else (level, below)
    return level, 0


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds in units of the learned noise level (see module docstring)."""

    method: str = "ewma"  # "ewma" | "cusum"
    learn_samples: int = 600  # healthy window, samples (60 s at 10 Hz)
    ewma_lambda: float = 0.02  # EWMA weight of a new sample
    ewma_clip: float = 20.0  # EWMA: standardised residual clipped at +- this (sigma); 0 off
    warn_sigma: float = 5.0  # EWMA: |z| / sigma_z for WARN
    error_sigma: float = 10.0  # EWMA: |z| / sigma_z for ERROR
    cusum_k: float = 0.5  # CUSUM slack, sigma
    cusum_warn: float = 15.0  # CUSUM decision interval for WARN, sigma
    cusum_error: float = 40.0  # CUSUM decision interval for ERROR, sigma
    clear_fraction: float = 0.5  # hysteresis: clear below this fraction of the threshold
    clear_samples: int = 50  # ... for this many consecutive samples
    min_sigma: float = 1e-6  # floor of the learned noise level (fraction)

    def __post_init__(self) -> None:
        if self.method not in ("ewma", "cusum"):
            raise ValueError(f"detector method {self.method!r}: use 'ewma' or 'cusum'")
        if not 0.0 < self.ewma_lambda <= 1.0:
            raise ValueError(f"ewma_lambda={self.ewma_lambda} must be in (0, 1]")
        if not (math.isfinite(self.ewma_clip) and self.ewma_clip >= 0.0):
            raise ValueError(f"ewma_clip={self.ewma_clip} must be a finite number >= 0")
        if self.learn_samples < 10:
            raise ValueError("learn_samples must be >= 10")
        if not (0 < self.warn_sigma < self.error_sigma and
                0 < self.cusum_warn < self.cusum_error):
            raise ValueError("thresholds must satisfy 0 < warn < error")


@dataclass
class ResidualDetector:
    """Streaming detector for one channel's residual (a fraction)."""

    config: DetectorConfig = field(default_factory=DetectorConfig)
    n_learn: int = 0
    mean: float = 0.0
    _m2: float = 0.0
    sigma: float = math.nan
    score: float = 0.0
    stat: float = 0.0  # EWMA value (standardised) or max of the two CUSUM sums
    _cplus: float = 0.0
    _cminus: float = 0.0
    level: int = OK
    _below: int = 0
    skipped: int = 0
    samples: int = 0

    @property
    def learning(self) -> bool:
        return self.n_learn < self.config.learn_samples

    def reset(self, relearn: bool = False) -> None:
        """Restart the statistic (after a model reset); optionally forget the noise level."""
        self.stat = self._cplus = self._cminus = 0.0
        self.level, self._below = OK, 0
        if relearn:
            self.n_learn, self.mean, self._m2, self.sigma = 0, 0.0, 0.0, math.nan

    def update(self, r: float) -> int:
        """Feed one residual; return the level after it."""
        if r is None or not math.isfinite(r):
            self.skipped += 1
            return self.level
        self.samples += 1
        cfg = self.config
        if self.learning:  # Welford's running mean and variance
            self.n_learn += 1
            d = r - self.mean
            self.mean += d / self.n_learn
            self._m2 += d * (r - self.mean)
            if not self.learning:
                var = self._m2 / max(self.n_learn - 1, 1)
                self.sigma = max(math.sqrt(var), cfg.min_sigma)
            return OK
        x = (r - self.mean) / self.sigma
        if cfg.method == "ewma":
            lam = cfg.ewma_lambda
            c = cfg.ewma_clip
            if c > 0.0:
                x = c if x > c else -c if x < -c else x
            self.stat = lam * x + (1.0 - lam) * self.stat
            # std of the EWMA of unit white noise, inflated by the uncertainty of the
            # learned mean (variance 1/n_learn in units of sigma^2)
            score = abs(self.stat) / math.sqrt(lam / (2.0 - lam) + 1.0 / self.n_learn)
            warn, err = cfg.warn_sigma, cfg.error_sigma
        else:
            cap = 1.5 * cfg.cusum_error  # bounded so that the alarm can clear after a fault
            self._cplus = min(cap, max(0.0, self._cplus + x - cfg.cusum_k))
            self._cminus = min(cap, max(0.0, self._cminus - x - cfg.cusum_k))
            score = max(self._cplus, self._cminus)
            self.stat = score
            warn, err = cfg.cusum_warn, cfg.cusum_error
        self.score = score
        self.level, self._below = hysteresis_step(self.level, self._below, score, warn, err,
                                                  cfg.clear_fraction, cfg.clear_samples)
        return self.level

    def describe(self) -> dict[str, str]:
        """Key-value pairs for a DiagnosticStatus."""
        return {
            "level": LEVEL_NAMES[self.level],
            "learning": str(self.learning),
            "mean": f"{self.mean:.3e}",
            "sigma": f"{self.sigma:.3e}" if math.isfinite(self.sigma) else "n/a (learning)",
            "score": f"{self.score:.2f}",
            "samples": str(self.samples),
            "skipped_non_finite": str(self.skipped),
        }
