"""Held-out scores of candidates, the noise tests and the verdict.

On the held-out split (the end of the bag in time):

- ``S`` = whitened sum of squares (:class:`gt_twin.gap.noise.NoiseModel`), ~ chi2(N) for
  noise; ``bic = S + k ln N`` with k the candidate's parameters (+1 for a categorical
  option); the null model (the twin as it is) has k = 0;
- per channel the residual RMS before and after, its raw shrinkage 1 - after/before and the
  noise-corrected shrinkage 1 - sqrt(max(after^2 - s^2, 0) / (before^2 - s^2)) with s the
  channel's noise level (white + propagated input noise); the candidate's ``shrinkage`` is the
  noise-corrected one of the noise-weighted sum over channels, i.e. the fraction of the
  residual's systematic part (in RMS) that the effect removes.

Verdict (:func:`verdict`): a candidate is *significant* when its training likelihood-ratio
test passes (Bonferroni over candidates), its held-out BIC beats the null model's by at
least ``DBIC_MIN``, its held-out RMS shrinks, its predicted change is material (RMS >=
``MATERIAL`` noise levels in some channel, so a negligible systematic error of the plant's
instruments raises no alarm) and, for candidates that can trade input noise for fit, its
total gain (training likelihood ratio plus held-out sum-of-squares reduction) is ``KAPPA``
times what the same fit gains on effect-free replicates, and it *explains* the gap: it
removes at least ``SHRINK_NOISE`` of the systematic RMS or leaves at most ``LEFT_MAX`` noise
levels of it (a partial fit under a noise model widened by a reference's discrepancy error
must not pass as "within the noise"). The best significant candidate is the verdict when it
removes at least ``SHRINK_HIGH`` of the systematic RMS or leaves residuals that pass the
noise tests; ``unexplained`` when the residuals are not noise but no candidate explains them
so; ``none`` otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import stats as sst

from gt_twin.errors import InputError
from gt_twin.gap.noise import NoiseModel
from gt_twin.gap.stats import chi2_sf, gls_regression

ALPHA = 1e-3  # family-wise false-alarm level of the tests
MATERIAL = 0.25  # an effect must reach this many noise levels (RMS) somewhere
MATERIAL_TEST = 0.5  # a bias or trend of the null residual must reach this many noise levels
SHRINK_HIGH = 0.9  # an effect removing this much is the verdict even if structure is left
# A significant candidate must remove this much of the systematic RMS, or leave at most
# LEFT_MAX noise levels of it (RMS over channels), to count. Measured (docs/gap.md §10,
# session 5): right names accepted as "within the noise" removed 87-95 % on the variant
# plant, wrong ones 46 % (0.95 noise levels left) and 56 %; on the twin plant right names
# removing 46-74 % left 0.07-0.21 noise levels.
SHRINK_NOISE = 0.75
LEFT_MAX = 0.5
BLOCK_S = 10.0  # s, block length of the low-frequency test
# The block test's structure must also reach MATERIAL_TEST noise levels: the RMS of the
# residual's BLOCK_S means beyond the noise realisations' own (docs/gap.md §10, session 7).
VAR_MATERIAL = 1.25  # whitened variance ratio that counts as material excess
KAPPA = 3.0  # a calibrated candidate must gain KAPPA times its gain on effect-free data
DBIC_MIN = 10.0  # held-out BIC gain that counts as strong evidence (Kass & Raftery 1995)


def rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


@dataclass
class ChannelScore:
    rms_before: float
    rms_after: float
    noise: float
    shrinkage_raw: float
    shrinkage: float | None  # None when the channel has no systematic part


@dataclass
class Score:
    """Scores of one candidate (or of the null model, label 'none')."""

    label: str
    effect: str
    params: dict[str, float]
    options: dict[str, str]
    n_params: int
    S_train: float
    S_test: float
    bic: float
    dbic: float  # bic - bic(null); negative = better than the twin as it is
    lr_train: float  # S_train(null) - S_train(candidate)
    p_train: float  # p-value of lr_train under chi2(k)
    lr_null: float | None  # the same fit's total gain (train + held-out) on effect-free data
    shrinkage: float
    shrinkage_raw: float
    material: float  # max over channels of RMS(change) / noise on the held-out rows
    channels: dict[str, ChannelScore] = field(default_factory=dict)
    n_test: int = 0  # held-out residual values (rows x channels)
    evaluations: int = 0
    wall_s: float = 0.0
    status: str = "ok"

    @property
    def left(self) -> float:
        """Systematic RMS left on the held-out rows, noise levels (RMS over channels)."""
        ex = [max(c.rms_after ** 2 - c.noise ** 2, 0.0) / c.noise ** 2
              for c in self.channels.values() if c.noise > 0.0 and math.isfinite(c.rms_after)]
        return math.sqrt(sum(ex) / len(ex)) if ex else 0.0

    def brief(self) -> dict:
        return {"effect": self.effect, "label": self.label, "shrinkage": self.shrinkage,
                "left": self.left,
                "shrinkage_raw": self.shrinkage_raw, "bic": self.bic, "dbic": self.dbic,
                "params": self.params, "options": self.options, "lr_train": self.lr_train,
                "p_train": self.p_train, "lr_null": self.lr_null, "material": self.material,
                "per_channel": {c: vars(s) for c, s in self.channels.items()},
                "evaluations": self.evaluations, "wall_s": self.wall_s, "status": self.status}


def require_noise(noise: NoiseModel) -> None:
    """InputError (one line) when a channel's noise level is 0 or not finite.

    Scores are in noise levels; a flat, noise-free bag has none to measure the gap against.
    """
    bad = [c for c in noise.names
           if not (math.isfinite(noise.total[c]) and noise.total[c] > 0.0)]
    if bad:
        raise InputError(f"no measurement noise in {', '.join(bad)} (noise level "
                         f"{', '.join(f'{noise.total[c]:g}' for c in bad)}): a flat, "
                         "noise-free bag gives nothing to score the gap against; "
                         "diagnose needs recorded (noisy) plant data")


def _excess(ms: float, s2: float) -> float:
    return max(ms - s2, 0.0)


def channel_scores(R0: np.ndarray, R1: np.ndarray, noise: NoiseModel, rows: np.ndarray
                   ) -> tuple[dict[str, ChannelScore], float, float]:
    """Per-channel RMS before/after on ``rows``; overall (noise-corrected, raw) shrinkage."""
    require_noise(noise)
    out: dict[str, ChannelScore] = {}
    eb = ea = rb = ra = 0.0
    for k, c in enumerate(noise.names):
        b, a = rms(R0[rows, k]), rms(R1[rows, k])
        s = noise.total[c]
        xb, xa = _excess(b * b, s * s), _excess(a * a, s * s)
        sh = 1.0 - math.sqrt(xa / xb) if xb > 0.0 else None
        out[c] = ChannelScore(b, a, s, 1.0 - a / b if b > 0 else 0.0, sh)
        w = 1.0 / (s * s)
        eb += w * xb
        ea += w * xa
        rb += w * b * b
        ra += w * a * a
    shrink = 1.0 - math.sqrt(ea / eb) if eb > 0.0 else 0.0
    raw = 1.0 - math.sqrt(ra / rb) if rb > 0.0 else 0.0
    return out, shrink, raw


def sums_of_squares(R: np.ndarray, noise: NoiseModel, train: np.ndarray, test: np.ndarray
                    ) -> tuple[float, float]:
    """Whitened sums of squares of residuals R on the training and held-out rows."""
    return (float(np.sum(noise.whiten(R, train) ** 2)),
            float(np.sum(noise.whiten(R, test) ** 2)))


def score(label: str, effect: str, params: dict, options: dict, k: int, R: np.ndarray,
          R0: np.ndarray, S0: tuple[float, float], noise: NoiseModel, train: np.ndarray,
          test: np.ndarray, evaluations: int = 0, wall_s: float = 0.0,
          status: str = "ok", lr_null: float | None = None) -> Score:
    """Score residuals R of a candidate against the null residuals R0 (sums S0)."""
    S_tr, S_te = sums_of_squares(R, noise, train, test)
    S0_tr, S0_te = S0
    n_te = int(test.sum()) * len(noise.names)
    bic = S_te + k * math.log(max(n_te, 2))
    lr = S0_tr - S_tr
    chans, shrink, raw = channel_scores(R0, R, noise, test)
    dR = np.where(np.isfinite(R - R0), R - R0, 0.0)
    material = max(rms(dR[test, j]) / noise.total[c] for j, c in enumerate(noise.names))
    return Score(label=label, effect=effect, params=params, options=options, n_params=k,
                 S_train=S_tr, S_test=S_te, bic=bic, dbic=bic - S0_te, lr_train=lr,
                 p_train=chi2_sf(lr, k) if k else 1.0, lr_null=lr_null, shrinkage=shrink,
                 shrinkage_raw=raw, material=material, channels=chans, n_test=n_te,
                 evaluations=evaluations, wall_s=wall_s, status=status)


# ---------------------------------------------------------------------- noise tests
@dataclass
class NoiseTest:
    """Is the null residual of one channel noise? Test statistics, p-values, sizes."""

    channel: str
    bias: float
    bias_se: float
    trend_per_h: float
    trend_se: float
    p_level: float  # bias + trend, chi2(2)
    var_ratio: float  # whitened variance / 1
    p_var: float
    block_ratio: float  # block-mean chi2 / dof
    p_block: float
    size: float  # largest of |bias|, |trend x half duration| in noise levels
    # RMS of the BLOCK_S means beyond the noise realisations' own, in noise levels (None:
    # the noise model holds no realisations, no floor)
    block_size: float | None = None

    def failures(self, alpha: float) -> list[str]:
        """The tests this channel fails at level ``alpha`` and material size, in words."""
        out = []
        if self.p_level < alpha and self.size >= MATERIAL_TEST:
            out.append(f"bias or trend of {self.size:.1f} noise levels (p = {self.p_level:.2g})")
        if self.p_var < alpha and self.var_ratio >= VAR_MATERIAL:
            out.append(f"variance {self.var_ratio:.2f} x the noise's (p = {self.p_var:.2g})")
        if self.p_block < alpha and self.block_ratio >= VAR_MATERIAL and \
                (self.block_size is None or self.block_size >= MATERIAL_TEST):
            beyond = ("" if self.block_size is None else
                      f", {self.block_size:.1f} noise levels beyond it")
            out.append(f"{BLOCK_S:g} s block means {self.block_ratio:.2f} x the noise's"
                       f"{beyond} (low-frequency structure, p = {self.p_block:.2g})")
        return out

    def significant(self, alpha: float) -> bool:
        return bool(self.failures(alpha))


def block_mean_square(x: np.ndarray, B: int) -> float:
    """Mean square of the means of consecutive blocks of B samples of x (NaN as 0)."""
    x = np.where(np.isfinite(x), x, 0.0)
    nb = x.size // B
    return float(np.mean(x[:nb * B].reshape(nb, B).mean(axis=1) ** 2)) if nb else 0.0


def noise_tests(t: np.ndarray, R: np.ndarray, noise: NoiseModel, rows: np.ndarray
                ) -> dict[str, NoiseTest]:
    """Bias/trend (GLS), whitened-variance and block-mean tests per channel on ``rows``."""
    require_noise(noise)
    tt = t[rows]
    span = float(tt[-1] - tt[0]) if tt.size > 1 else 1.0
    X = np.column_stack([np.ones(t.size), (t - tt.mean()) / 3600.0])
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    B = max(int(round(BLOCK_S / dt)), 2)
    out = {}
    for k, c in enumerate(noise.names):
        Xw = np.column_stack([noise.whiten_channel(c, X[:, 0], rows),
                              noise.whiten_channel(c, X[:, 1], rows)])
        r = np.where(np.isfinite(R[:, k]), R[:, k], 0.0)
        e = noise.whiten_channel(c, r, rows)
        b, se, chi2 = gls_regression(e, Xw)
        n = max(e.size, 1)
        ss = float(np.sum(e * e))
        nb = e.size // B
        blocks = e[:nb * B].reshape(nb, B).sum(axis=1) if nb else np.zeros(1)
        q = float(np.sum(blocks ** 2) / B)
        s = noise.total[c]
        size = max(abs(b[0]), abs(b[1]) * span / 7200.0) / s
        own = [block_mean_square(W[rows, k], B) for W in noise.null]
        bsize = (math.sqrt(max(block_mean_square(r[rows], B) - float(np.mean(own)), 0.0)) / s
                 if own else None)
        out[c] = NoiseTest(
            channel=c, bias=float(b[0]), bias_se=float(se[0]), trend_per_h=float(b[1]),
            trend_se=float(se[1]), p_level=chi2_sf(chi2, 2), var_ratio=ss / n,
            p_var=float(sst.norm.sf((ss - n) / math.sqrt(2.0 * n))),
            block_ratio=q / max(nb, 1), p_block=chi2_sf(q, max(nb, 1)), size=size,
            block_size=bsize)
    return out


def within_noise(tests: dict[str, NoiseTest], alpha: float = ALPHA) -> bool:
    """True when no channel's test is significant and material (Bonferroni over 3 x 5)."""
    a = alpha / (3 * len(tests))
    return not any(t.significant(a) for t in tests.values())


@dataclass(frozen=True)
class Check:
    """One condition of :func:`significant`: its name, whether it passed, and in words."""

    name: str
    passed: bool
    text: str


def explains(s: Score) -> bool:
    """Removes >= SHRINK_NOISE of the systematic RMS or leaves <= LEFT_MAX noise levels."""
    return s.shrinkage >= SHRINK_NOISE or s.left <= LEFT_MAX


def significance_checks(s: Score, n_candidates: int, alpha: float = ALPHA) -> list[Check]:
    """The conditions a candidate must all pass to count (:func:`significant`), each with a
    sentence saying what was measured against what it needs."""
    a_c = alpha / max(n_candidates, 1)
    gain = s.lr_train - s.dbic + s.n_params * math.log(max(s.n_test, 2))
    p = f"= {s.p_train:.2g}" if s.p_train > 0.0 else "< 1e-300"
    out = [
        Check("training", s.p_train < a_c,
              f"training fit better than chance: p {p} (needs < {a_c:.2g})"
              if s.p_train < a_c else
              f"training fit no better than chance: p {p} (needs < {a_c:.2g})"),
        Check("material", s.material >= MATERIAL,
              f"changes the prediction by {s.material:.2f} noise levels RMS (needs >= "
              f"{MATERIAL:g})" if s.material >= MATERIAL else
              f"changes the prediction by only {s.material:.2f} noise levels RMS (needs >= "
              f"{MATERIAL:g}): negligible"),
        Check("held-out BIC", s.dbic <= -DBIC_MIN,
              f"held-out BIC {-s.dbic:.0f} lower than the twin as it is (needs >= "
              f"{DBIC_MIN:g})" if s.dbic <= -DBIC_MIN else
              (f"held-out BIC only {-s.dbic:.0f} lower (needs >= {DBIC_MIN:g})" if s.dbic < 0
               else f"held-out BIC {s.dbic:.0f} higher than the twin as it is: the fit does "
               "not carry over to held-out data")),
        Check("held-out RMS", s.shrinkage_raw > 0.0,
              f"held-out RMS {100 * s.shrinkage_raw:.2f} % lower" if s.shrinkage_raw > 0.0
              else (f"held-out RMS {100 * -s.shrinkage_raw:.2f} % higher: worse than no effect"
                    if s.shrinkage_raw < 0.0 else "held-out RMS unchanged")),
        Check("explains", explains(s),
              f"removes {s.shrinkage:.0%} of the systematic RMS, leaves {s.left:.2f} noise "
              f"levels (needs >= {SHRINK_NOISE:.0%} or <= {LEFT_MAX:g})" if explains(s) else
              f"removes only {s.shrinkage:.0%} of the systematic RMS and leaves {s.left:.2f} "
              f"noise levels (needs >= {SHRINK_NOISE:.0%} or <= {LEFT_MAX:g}): a partial "
              "fit"),
    ]
    if s.lr_null is not None:
        need = KAPPA * max(s.lr_null, 0.0)
        out.append(Check(
            "effect-free replicates", gain >= need,
            f"gains {gain:.0f} here, more than {KAPPA:g} x the {s.lr_null:.0f} the same fit "
            "gains on effect-free copies of this bag" if gain >= need else
            f"gains {gain:.0f} here, not {KAPPA:g} x the {s.lr_null:.0f} the same fit gains "
            "on effect-free copies of this bag (needs >= "
            f"{need:.0f}): it fits input noise, not an effect"))
    return out


def significant(s: Score, n_candidates: int, alpha: float = ALPHA) -> bool:
    """A candidate that counts: LR test, materiality, held-out BIC and RMS, calibration,
    and it explains most of the systematic part (:func:`explains`)."""
    return all(c.passed for c in significance_checks(s, n_candidates, alpha))


def verdict(ranking: list[Score], tests: dict[str, NoiseTest],
            after: Callable[[Score], dict[str, NoiseTest]], alpha: float = ALPHA
            ) -> tuple[str, str, Score | None]:
    """(verdict, reason, identified candidate or None) from the ranking (best first) and the
    null model's noise tests.

    ``after(score)`` gives the noise tests of the residuals with that candidate added. The
    best significant candidate (which explains the gap, :func:`explains`) is the verdict
    when it removes at least ``SHRINK_HIGH`` of the systematic RMS or leaves residuals
    within the noise; otherwise ``unexplained``.
    """
    sig = [s for s in ranking if significant(s, len(ranking), alpha)]
    if sig:
        best = sig[0]
        rest = within_noise(after(best), alpha)
        if best.shrinkage >= SHRINK_HIGH or rest:
            left = "residuals left within the noise" if rest else "some structure left"
            return best.effect, (f"{best.label} lowers the held-out BIC by {-best.dbic:.0f}, "
                                 f"removes {best.shrinkage:.0%} of the systematic RMS; {left}"
                                 ), best
        return "unexplained", (f"the best candidate {best.label} removes only "
                               f"{best.shrinkage:.0%} of the systematic RMS and leaves "
                               "residuals that are not noise"), None
    if not within_noise(tests, alpha):
        bad = [c for c, t in tests.items() if t.significant(alpha / (3 * len(tests)))]
        return "unexplained", (f"residuals of {', '.join(bad)} are not noise, and no "
                               "candidate is significant on held-out data"), None
    return "none", "residuals are within the noise (bias, trend, variance and block tests)", None
