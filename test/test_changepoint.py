"""The event finder (gt_twin.gap.changepoint) on synthetic hourly series: no data needed.

The steps are of the size of the UCI record's filter changes (AFDP drops of 1.5-2.3 mbar,
one rise of 0.8 mbar) on AR(1) noise (lag-1 rho 0.9, sd 0.4 mbar: the order of the
load-corrected AFDP record's hour-to-hour structure)."""

import numpy as np
import pytest

from gt_twin.gap import changepoint as CP

STEPS = ((1500, -1.5), (3900, 0.8), (5200, -2.3), (7300, -1.8))  # row, mbar
N = 8760  # one year of hours


def ar1(n: int, rho: float, sd: float, rng: np.random.Generator) -> np.ndarray:
    e = rng.standard_normal(n) * sd * np.sqrt(1 - rho * rho)
    u = np.empty(n)
    u[0] = rng.standard_normal() * sd
    for i in range(1, n):
        u[i] = rho * u[i - 1] + e[i]
    return u


def series(seed: int, steps=STEPS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = ar1(N, 0.9, 0.4, rng) + 4.0
    for t, d in steps:
        x[t:] += d
    return x


def brute_force(Z: np.ndarray, beta: float, min_size: int) -> list[int]:
    """Optimal partitioning without pruning (Jackson et al. 2005), O(n^2)."""
    n = Z.shape[0]
    cost = CP._Cost(Z)
    F = np.full(n + 1, np.inf)
    F[0] = -beta
    last = np.zeros(n + 1, dtype=int)
    for t in range(min_size, n + 1):
        for s in [0] + list(range(min_size, t - min_size + 1)):
            v = F[s] + cost(s, t)[0] + beta
            if v < F[t]:
                F[t], last[t] = v, s
    out, t = [], n
    while t > 0:
        t = int(last[t])
        if t > 0:
            out.append(t)
    return sorted(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pelt_equals_optimal_partitioning(seed):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((300, 2))
    x[90:, 0] += 1.5
    x[200:, 1] -= 1.0
    for beta in (5.0, 12.0, 40.0):
        assert CP.pelt(x, beta, 10) == brute_force(x, beta, 10)


# Measured over seeds 0-19 (this test's series): every step found and no other change;
# largest timing error 12 rows for the 1.5 mbar step, 0 for the 2.3 and 1.8 mbar steps,
# 50 rows for the 0.8 mbar rise (z ~ 6); 78 of the 80 90 % location intervals hold the true
# row. Tolerances: 24 rows for the >= 1.5 mbar steps, 75 rows for the 0.8 mbar one;
# at least 80 % of the intervals (margins of 12 / 25 rows and 17 %-points).
def test_steps_found_at_their_times():
    covered = total = 0
    for seed in range(10):
        seg = CP.segment(series(seed)[:, None], 48)
        assert len(seg.changes) == len(STEPS), [c.index for c in seg.changes]
        for c, (t, d) in zip(seg.changes, STEPS, strict=True):
            assert abs(c.index - t) <= (24 if abs(d) >= 1.5 else 75), (seed, c.index, t)
            assert np.sign(c.size[0]) == np.sign(d)
            assert abs(c.size[0] - d) < 3 * c.se[0]
            covered += c.interval[0] <= t <= c.interval[1]
            total += 1
    assert covered / total >= 0.8


def test_no_change_on_noise_alone():
    n_false = sum(len(CP.segment(series(s, ())[:, None], 48).changes) for s in range(10))
    assert n_false == 0


def test_white_variance_would_call_the_wander_changes():
    """Without the long-run scale (white sd only) AR(1) wander is segmented: the reason for
    the inflation."""
    x = series(3, ())[:, None]
    sc = CP.noise_scale(x, 48)
    white = CP.NoiseScale(sc.sd, sc.rho, sc.ar1_inflation, sc.sd ** 2, 48)
    assert len(CP.segment(x, 48, scale=white).changes) > 10
    assert len(CP.segment(x, 48, scale=sc).changes) == 0


def test_noise_scale_on_ar1():
    x = series(4, ())[:, None]
    sc = CP.noise_scale(x, 48)
    # AR(1), rho 0.9, sd 0.4: long-run variance sd^2 (1 + rho) / (1 - rho) = 3.04 mbar^2.
    # Measured (seed 4): sd 0.404, rho 0.902; lr_var over seeds 0-19 2.19-6.16 (0.72-2.02 x
    # the AR(1) value: the block estimate is noisy with 45 blocks and the max is taken).
    # Margins: 10 % on sd, 0.03 on rho, [0.5, 2.5] x on lr_var.
    assert sc.sd[0] == pytest.approx(0.4, rel=0.1)
    assert sc.rho[0] == pytest.approx(0.9, abs=0.03)
    assert 0.5 * 3.04 <= sc.lr_var[0] <= 2.5 * 3.04


def test_stable_stretches_are_the_longest_segments():
    seg = CP.segment(series(0)[:, None], 48)
    st = seg.stable_stretches(2)
    edges = [0] + [t for t, _ in STEPS] + [N]
    lengths = sorted(np.diff(edges))[::-1]
    assert [b - a for a, b in st] == pytest.approx(lengths[:2], abs=100)


# ---------------------------------------------------------------------- changes of slope
H = 8760  # hours per year
KINKS = ((H, -1.5), (2 * H, +1.0))  # row, change of the drift in % per year


def drift_series(seed: int, kinks=KINKS, n: int = 3 * H) -> np.ndarray:
    """A power gap in %: AR(1) noise (rho 0.9, sd 0.4 %) and a drift that starts at 0,
    turns to -1.5 %/year after one year and to -0.5 %/year after two (continuous kinks)."""
    rng = np.random.default_rng(seed)
    x = ar1(n, 0.9, 0.4, rng)
    t = np.arange(n)
    for k, ds in kinks:
        x += ds / H * np.clip(t - k, 0, None)
    return x


@pytest.mark.parametrize("seed", [0, 1])
def test_trend_pelt_equals_optimal_partitioning(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(300)
    x = rng.standard_normal((300, 2))
    x[:, 0] += 0.05 * np.clip(t - 120, 0, None)
    x[200:, 1] -= 1.5
    cost = CP._Cost(x, trend=True)
    for beta in (8.0, 20.0):
        F = np.full(301, np.inf)
        F[0] = -beta
        last = np.zeros(301, dtype=int)
        for e in range(20, 301):
            for s in [0] + list(range(20, e - 20 + 1)):
                v = F[s] + cost(s, e)[0] + beta
                if v < F[e]:
                    F[e], last[e] = v, s
        out, e = [], 300
        while e > 0:
            e = int(last[e])
            if e > 0:
                out.append(e)
        assert CP.pelt(x, beta, 20, trend=True) == sorted(out)


# Measured over seeds 0-39 (this series, minimum segment 720 rows): both kinks found as
# "slope" in 40 of 40 and no other change; timing error -1755..+1900 rows at the -1.5 %/yr
# kink, -2365..+2537 at the +1 %/yr one; 79 of 80 90 % intervals hold the true row; the
# slope change within 4.04 of its standard error (90 % within 1.9). A single kink with one
# year each side: 0.5 %/yr found 20 of 40, 1 %/yr 39 of 40, 2 %/yr 40 of 40.
# Tolerances: 2400 / 3000 rows (margins ~500 rows), >= 80 % of the intervals, 5 se.
def test_slope_changes_found_at_their_times():
    covered = total = 0
    for seed in range(20):
        seg = CP.segment_trend(drift_series(seed)[:, None], 720)
        assert [c.kind for c in seg.changes] == ["slope", "slope"], \
            [(c.index, c.kind) for c in seg.changes]
        for c, (t, ds), tol in zip(seg.changes, KINKS, (2400, 3000), strict=True):
            assert abs(c.index - t) <= tol, (seed, c.index, t)
            assert abs(c.slope_change[0] * H - ds) <= 5 * c.slope_se[0] * H
            covered += c.interval[0] <= t <= c.interval[1]
            total += 1
    assert covered / total >= 0.8


# Measured over seeds 0-39 of the step series (test_steps_found_at_their_times's): 152
# changes, all "step", none "slope"; the 0.8 mbar rise is missed in 8 seeds (the larger
# penalty) and then leaves a ramp that reads as a slope change without the kink-vs-step
# rule. Pure AR(1) noise: no change in 40 of 40.
def test_no_slope_change_on_a_pure_step_series():
    kinds = [c.kind for s in range(20) for c in CP.segment_trend(series(s)[:, None], 720).changes]
    assert kinds.count("slope") == 0
    assert kinds.count("step") >= 3 * 20
    assert sum(len(CP.segment_trend(series(s, ())[:, None], 720).changes) for s in range(10)) == 0


def test_a_kink_is_not_called_a_step_nor_a_step_a_kink():
    """The classification on its own: one noiseless-ish kink and one step."""
    rng = np.random.default_rng(5)
    t = np.arange(4000)
    kink = 0.002 * np.clip(t - 2000, 0, None) + 0.05 * rng.standard_normal(t.size)
    step = 2.0 * (t >= 2000) + 0.05 * rng.standard_normal(t.size)
    ck = CP.segment_trend(kink[:, None], 240).changes
    cs = CP.segment_trend(step[:, None], 240).changes
    assert [c.kind for c in ck] == ["slope"] and abs(ck[0].index - 2000) <= 240
    assert [c.kind for c in cs] == ["step"] and abs(cs[0].index - 2000) <= 24
    assert ck[0].slope_change[0] == pytest.approx(0.002, rel=0.1)
    assert cs[0].jump[0] == pytest.approx(2.0, abs=0.1)


def measure_slopes(seeds: int = 40) -> None:
    """The figures quoted above and in docs/uci.md §2 (``python test/test_changepoint.py``)."""
    err: dict[int, list[int]] = {t: [] for t, _ in KINKS}
    cov = tot = bad = 0
    zmax = 0.0
    for s in range(seeds):
        ch = CP.segment_trend(drift_series(s)[:, None], 720).changes
        if [c.kind for c in ch] != ["slope", "slope"]:
            bad += 1
            continue
        for c, (t, ds) in zip(ch, KINKS, strict=True):
            err[t].append(c.index - t)
            cov += c.interval[0] <= t <= c.interval[1]
            tot += 1
            zmax = max(zmax, abs(c.slope_change[0] * H - ds) / (c.slope_se[0] * H))
    print(f"drift series: {seeds - bad}/{seeds} exactly two slope changes; timing error "
          + ", ".join(f"{min(v)}..{max(v)} rows at {t}" for t, v in err.items())
          + f"; intervals {cov}/{tot}; max |error|/se {zmax:.2f}")
    for ds in (0.5, 1.0, 2.0):
        f = sum(any(abs(c.index - H) < 3000 for c in CP.segment_trend(
            drift_series(s, ((H, ds),), 2 * H)[:, None], 720).slopes) for s in range(seeds))
        print(f"one kink of {ds} %/yr, a year each side: found {f}/{seeds}")
    kinds = [c.kind for s in range(seeds)
             for c in CP.segment_trend(series(s)[:, None], 720).changes]
    noise = sum(len(CP.segment_trend(series(s, ())[:, None], 720).changes) for s in range(seeds))
    print(f"step series: {kinds.count('step')} step, {kinds.count('slope')} slope; "
          f"noise: {noise} changes")


if __name__ == "__main__":
    measure_slopes()
