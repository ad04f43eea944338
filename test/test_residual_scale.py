"""Residuals are fractions of a smoothed reading, not of the noisy reading itself
(gt_twin.gap.data, docs/gap.md §10 session 10)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gt_twin.gap.data import BagData, measurement_scale

SIGMA = 0.003  # relative sensor noise, about the variant plant's T7 (docs/variant.md)


def _bag(n: int = 3000, seed: int = 0) -> tuple[BagData, np.ndarray]:
    rng = np.random.default_rng(seed)
    ty = np.arange(n) * 0.1
    Yt = np.column_stack([np.full(n, v) for v in (620.0, 1.2e6, 810.0, 1.05e5, 1.2e8)])
    Yt *= 1.0 + 0.02 * np.sin(2 * np.pi * ty / 300.0)[:, None]  # a slow load swing
    Y = Yt * (1.0 + SIGMA * rng.standard_normal(Yt.shape))
    return BagData(tu=ty, U=np.zeros((n, 5)), ty=ty, Y=Y, mode="grid"), Yt


def _noise_ss(R: np.ndarray) -> np.ndarray:
    """Sum of squares per channel of R less its 10 s block means (the part a whitening
    that weights a level little sees)."""
    n = R.shape[0] // 100 * 100
    B = R[:n].reshape(-1, 100, R.shape[1])
    return np.sum((B - B.mean(axis=1, keepdims=True)) ** 2, axis=(0, 1))


def test_residual_noise_does_not_shrink_with_the_prediction():
    """A twin that predicts b lower must not make the residual's noise (1 + b) smaller:
    with (Y - Ys) / Y it did (the fit then gained about 2 b of the noise sum of squares and
    a -0.84 % T7 bias was fitted as -3.8 %)."""
    bag, Yt = _bag()
    ss = {b: _noise_ss(bag.residuals(Yt * (1.0 + b))) for b in (-0.05, 0.0, 0.05)}
    rel = np.abs(ss[-0.05] / ss[0.0] - 1.0).max(), np.abs(ss[0.05] / ss[0.0] - 1.0).max()
    # measured 3.5e-4 here (2.4-6.6e-4 over seeds 0-4: the 10 s mean's own noise), < 1e-3
    assert max(rel) < 1e-3, rel
    # the old definition on the same data: (1 + b)^2 - 1 = -9.75 % (measured): it can fail
    with np.errstate(divide="ignore", invalid="ignore"):
        old = {b: _noise_ss((bag.Y - Yt * (1.0 + b)) / bag.Y) for b in (-0.05, 0.0)}
    assert np.all(old[-0.05] / old[0.0] - 1.0 < -0.09)


def test_measurement_scale_is_the_moving_mean_of_finite_readings():
    ty = np.arange(400) * 0.1
    Y = np.column_stack([np.full(400, 5.0), np.arange(400.0), np.full(400, np.nan),
                         np.full(400, 2.0), np.full(400, 3.0)])
    Y[100:140, 3] = np.nan  # a 4 s gap: the 10 s window still holds readings
    Y[200, 4] = np.inf
    s = measurement_scale(ty, Y)
    assert np.allclose(s[:, 0], 5.0)
    assert np.allclose(s[200:300, 1], np.arange(200.0, 300.0))  # centred: no lag
    assert np.all(np.isnan(s[:, 2]))  # no reading at all: no scale, not 0
    assert np.allclose(s[:, 3], 2.0) and np.allclose(s[:, 4], 3.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(1.0, 1e8), st.just(float("nan"))), min_size=2,
                max_size=300), st.floats(0.01, 2.0))
def test_measurement_scale_stays_within_the_window(vals, dt):
    y = np.array(vals)
    ty = np.arange(y.size) * dt
    s = measurement_scale(ty, np.column_stack([y] * 5))[:, 0]
    fin = np.isfinite(y)
    if not fin.any():
        assert np.all(np.isnan(s))
        return
    ok = np.isfinite(s)
    assert np.all(s[ok] >= y[fin].min() * (1 - 1e-12))
    assert np.all(s[ok] <= y[fin].max() * (1 + 1e-12))
    assert np.all(ok[fin])  # every row with a reading has a scale
