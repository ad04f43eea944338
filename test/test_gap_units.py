"""Building blocks of the gap diagnosis: fast paths equal the hooks, noise model, scoring."""

import json
import math

import numpy as np
import pytest

from gt_twin.gap import benchmark as B
from gt_twin.gap.noise import ChannelNoise, smooth_periodogram
from gt_twin.gap.stats import dilate, gls_regression, highpass_std, rolling_mean
from gt_twin.gap.twin import apply_inputs, apply_measured, smooth_inputs, upsample_inputs
from gt_twin.plant.effected import actual_inputs, apply_measured_series
from gt_twin.plant.effects import build_effect

MEAS = ("T3", "P3", "T7", "P7", "n")
MEAS_GRID = ("T3", "P3", "T7", "P7", "Ngen")
INP = ("T0", "P0", "Wf", "Ngen", "IGV")
INP_GRID = ("T0", "P0", "Wf", "IGV", "n")


def _series(n=400, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    Y = np.column_stack([600 + 5 * np.sin(t / 3), 1.2e6 + 1e4 * np.cos(t / 5),
                         840 + 8 * np.sin(t / 2) + rng.normal(0, 0.5, n),
                         1.04e5 + 50 * np.sin(t), 314 + 0.1 * np.cos(t)])
    return t, Y


@pytest.mark.parametrize("names", [MEAS, MEAS_GRID], ids=["island", "grid"])
@pytest.mark.parametrize("effect,values,opts", [
    ("tc_lag", {"tau": 4.0}, {}),
    ("heat_soakage", {"tau": 30.0, "frac": 0.3}, {}),
    ("sensor_bias", {"bias": 0.01, "drift": 0.02}, {"channel": "T7"}),
])
def test_vectorised_sensor_effects_equal_their_hooks(effect, values, opts, names):
    t, Y = _series()
    fast = apply_measured([build_effect(effect, values, **opts)], t, Y, names)
    ref = apply_measured_series([build_effect(effect, values, **opts)], t,
                                {c: Y[:, k] for k, c in enumerate(names)})
    ref = np.column_stack([ref[c] for c in names])
    assert np.allclose(fast, ref, rtol=1e-12, atol=1e-9)
    assert not np.allclose(fast, Y)  # the effect did something
    np.testing.assert_array_equal(fast[:, 4], Y[:, 4])  # never on n / Ngen


@pytest.mark.parametrize("names", [INP, INP_GRID], ids=["island", "grid"])
@pytest.mark.parametrize("effect,values", [
    ("igv_offset", {"offset": 0.02, "tau": 5.0}),
    ("fuel_lhv_drift", {"dLHV": 0.01, "dLHV_rate": 0.02}),
])
def test_vectorised_input_effects_equal_their_hooks(effect, values, names):
    t = np.arange(300) * 0.1
    cols = {"T0": np.full(t.size, 288.0), "P0": np.full(t.size, 1.013e5),
            "Wf": 7.5 + 0.5 * np.sin(t / 4), "Ngen": np.full(t.size, 1.1e8),
            "IGV": np.radians(70 + 8 * np.sin(t / 3)), "n": 314.16 + 0.1 * np.sin(t / 7)}
    U = np.column_stack([cols[c] for c in names])
    fast = apply_inputs([build_effect(effect, values)], t, U, names)
    e = build_effect(effect, values)
    e.reset()
    ref = np.array([[actual_inputs([e], float(ti), dict(zip(names, row, strict=True)))[c]
                     for c in names] for ti, row in zip(t, U, strict=True)])
    assert np.allclose(fast, ref, rtol=1e-12, atol=1e-12)
    assert not np.allclose(fast, U)


def test_grid_mode_bag_drives_with_measured_speed_and_compares_power():
    """Grid mode: n of plant/measurements (held) is an input, the recorded Ngen a channel."""
    from gt_twin.bagio import NamedSeries
    from gt_twin.gap.data import from_series

    tu = np.arange(6) * 1.0
    U = np.column_stack([np.full(6, 288.0), np.full(6, 1.013e5), np.full(6, 7.0),
                         1.0e8 + 1e6 * np.arange(6), np.full(6, 1.3)])
    ty = np.array([0.0, 0.5, 2.0, 3.5, 5.0])  # measurements between input stamps
    n = 314.0 + np.arange(5) * 0.1
    Y = np.column_stack([np.full(5, 600.0), np.full(5, 1.2e6), np.full(5, 840.0),
                         np.full(5, 1.04e5), n])
    Y[2, 4] = np.nan  # a missing speed sample: the previous one is held
    inputs = NamedSeries.from_seconds(tu, INP, U)
    meas = NamedSeries.from_seconds(ty, MEAS, Y)
    g = from_series(inputs, meas, mode="grid")
    assert g.inputs == INP_GRID and g.channels == MEAS_GRID
    # n at the input stamps 0..5: the last measured (finite) speed at or before each
    np.testing.assert_allclose(g.input("n"), [314.0, 314.1, 314.1, 314.1, 314.3, 314.4])
    # Ngen at the measurement stamps: the last recorded input at or before each
    np.testing.assert_allclose(g.measured("Ngen"), 1.0e8 + 1e6 * np.array([0, 0, 2, 3, 5]))
    np.testing.assert_allclose(g.input("Ngen"), U[:, 3])  # kept for regimes and bands
    np.testing.assert_allclose(g.measured("T7"), 840.0)
    # an n channel in plant/inputs is used instead
    names = (*INP, "n")
    withn = NamedSeries.from_seconds(tu, names, np.column_stack([U, np.full(6, 313.0)]))
    np.testing.assert_allclose(from_series(withn, meas, mode="grid").input("n"), 313.0)
    assert "n" not in from_series(withn, meas, mode="grid").extras
    # island mode: the plant's channels as they are
    i = from_series(inputs, meas, mode="island")
    assert i.inputs == INP and i.channels == MEAS
    np.testing.assert_array_equal(i.U, U)


def test_smoothing_keeps_ramps_and_upsampling_keeps_samples():
    t = np.arange(100) * 0.1
    U = np.column_stack([t * 2.0 + 1.0] * 5)
    S = smooth_inputs(U, 11)
    assert np.allclose(S[10:-10], U[10:-10])
    tf, Uf = upsample_inputs(t, U, 10)
    assert tf.size == 991 and np.allclose(Uf[::10], U)


def _ar_noise(seed: int, n: int = 6000) -> np.ndarray:
    """AR(1) (phi 0.97) plus white noise: one realisation per seed."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n + 100)
    x = np.zeros(n + 100)
    for i in range(1, x.size):
        x[i] = 0.97 * x[i - 1] + 0.2 * e[i]
    return x[100:] + 0.05 * rng.standard_normal(n)


def test_whitening_makes_ar_noise_unit_white():
    """The spectrum is estimated on one realisation (seed 3) and whitens another (seed 4,
    independent: its own generator). Measured: variance 0.969, lag-1 correlation -0.014
    (seeds 4-8: 0.969-1.004, |r| <= 0.023). Bounds: variance 1 +- 0.06 (3.3 sampling
    standard errors sqrt(2/n) = 0.018), |r| < 0.05 (4 x 1/sqrt(n)); were 0.8-1.2 and 0.1."""
    n = 6000
    x = _ar_noise(3, n)
    P = np.abs(np.fft.rfft(x)) ** 2 / n
    ch = ChannelNoise(f=np.fft.rfftfreq(n, 0.1), S=smooth_periodogram(P), g=np.ones(n))
    y = _ar_noise(4, n)  # an independent realisation is whitened by the same spectrum
    w = ch.whiten(y, slice(0, n), 0.1)
    assert abs(np.var(w) - 1.0) < 0.06
    assert abs(np.corrcoef(w[:-1], w[1:])[0, 1]) < 0.05
    # a small offset is weighted by the low-frequency level, not by the white level
    X = ch.whiten(np.ones(n), slice(0, n), 0.1)[:, None]
    b, se, _ = gls_regression(w, X)
    assert se[0] > 5 * 0.05 / math.sqrt(n)


def test_noise_helpers():
    rng = np.random.default_rng(1)
    x = rng.normal(0, 2.0, 20000)
    assert abs(highpass_std(x) - 2.0) < 0.1
    assert np.allclose(rolling_mean(np.arange(10.0), 3)[1:-1], np.arange(1.0, 9.0))
    m = np.zeros(20, dtype=bool)
    m[5] = True
    assert np.flatnonzero(dilate(m, 1, 3)).tolist() == [4, 5, 6, 7, 8]


def test_benchmark_cases_are_reproducible_and_balanced():
    a = [B.case_spec(5, k, 600, 10) for k in range(len(B.CLASSES))]
    b = [B.case_spec(5, k, 600, 10) for k in range(len(B.CLASSES))]
    assert a == b
    assert sorted(c.effect for c in a) == sorted(B.CLASSES)
    for c in a:
        if c.effect == "none":
            assert c.expected == "none" and c.params == {}
        elif c.effect in ("combustor_dp", "compressor_seal_wear", "p3_oscillation"):
            assert c.expected == "unexplained"
        else:
            assert c.expected == c.effect


def test_score_joins_truth_and_results_only_at_scoring(tmp_path):
    cases = [("none", "none"), ("none", "tc_lag"), ("tc_lag", "tc_lag"),
             ("combustor_dp", "unexplained")]
    for k, (eff, got) in enumerate(cases):
        exp = "unexplained" if eff == "combustor_dp" else eff
        (tmp_path / "truth").mkdir(exist_ok=True)
        (tmp_path / "results").mkdir(exist_ok=True)
        (tmp_path / "truth" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "effect": eff, "expected": exp, "params": {"tau": 4.0}
             if eff == "tc_lag" else {}, "options": {}}))
        hf = {"shrinkage": 0.9, "params": {"tau": 5.0}} if got == "tc_lag" else {}
        (tmp_path / "results" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "verdict": got, "how_far": hf, "ranking": [{"options": {}}],
             "wall_s": 1.0}))
    sc = B.score(tmp_path)
    assert sc["cases"] == 4
    assert sc["false_alarm_rate"] == 0.5
    assert sc["top1_accuracy"] == 0.75
    assert sc["confusion"]["none"] == {"none": 1, "tc_lag": 1}
    assert sc["magnitude"][0]["rel_error"] == pytest.approx(0.25)


def test_benchmark_class_subset_for_a_false_alarm_run():
    cs = [B.case_spec(9, k, 600, 10, classes=("none",)) for k in range(5)]
    assert {c.effect for c in cs} == {"none"} and len({c.seed for c in cs}) == 5
    two = [B.case_spec(9, k, 600, 10, classes=("tc_lag", "none")).effect for k in range(4)]
    assert sorted(two) == ["none", "none", "tc_lag", "tc_lag"]
    with pytest.raises(ValueError, match="unknown"):
        B.case_spec(9, 0, 600, 10, classes=("rust",))


def test_benchmark_folder_refuses_other_classes(tmp_path):
    B.run(tmp_path, 3, 0, 0, classes=("none",))
    with pytest.raises(ValueError, match="classes"):
        B.run(tmp_path, 3, 0, 0)


def test_proportion_bounds_are_exact_binomial():
    from scipy.stats import binom

    from gt_twin.gap.stats import proportion_interval, proportion_upper

    up = proportion_upper(0, 60)
    assert binom.cdf(0, 60, up) == pytest.approx(0.05)  # P(0 alarms | rate = bound) = 5 %
    assert 0.04 < up < 0.05  # the rule of three: ~3/n
    lo, hi = proportion_interval(79, 100)
    assert binom.sf(78, 100, lo) == pytest.approx(0.025) and binom.cdf(79, 100, hi) == \
        pytest.approx(0.025)
    assert proportion_interval(0, 5)[0] == 0.0 and proportion_interval(5, 5)[1] == 1.0


def _score(label: str, bic: float, sig: bool = True):
    from gt_twin.gap.scoring import Score

    return Score(label=label, effect=label.split("[")[0], params={}, options={}, n_params=1,
                 S_train=0.0, S_test=0.0, bic=bic, dbic=bic - 1000.0,
                 lr_train=1e4 if sig else 0.0, p_train=0.0 if sig else 1.0, lr_null=None,
                 shrinkage=0.9, shrinkage_raw=0.5, material=5.0, n_test=1000)


def test_alternatives_are_significant_effects_within_a_bic_of_ten():
    from gt_twin.gap.diagnosis import Diagnosis

    rk = [_score("compressor_fouling", 100.0), _score("inlet_filter_dp", 104.0),
          _score("sensor_bias[T3]", 105.0, sig=False), _score("tc_lag", 111.0)]
    d = Diagnosis(verdict="compressor_fouling", reason="", ranking=rk, null=rk[0], where={},
                  noise={}, tests={}, info={}, identified=rk[0])
    assert d.identified is rk[0]
    assert d.alternatives == ["inlet_filter_dp"]  # not the insignificant one, not 11 away
    d = Diagnosis(verdict="none", reason="", ranking=rk, null=rk[0], where={}, noise={},
                  tests={}, info={})
    assert d.identified is None and d.alternatives == []


def test_truncated_bag_is_read_with_a_warning(tmp_path):
    import shutil
    from pathlib import Path

    from gt_twin.gap.data import load_bag

    src = Path(__file__).resolve().parents[1] / "bags" / "case_b"
    whole = load_bag(src)
    assert whole.read_warning == "" and whole.read.messages_read > 0
    bag = tmp_path / "case_b"
    shutil.copytree(src, bag)
    f = next(bag.glob("*.mcap"))
    with open(f, "r+b") as fh:
        fh.truncate(f.stat().st_size // 3)
    part = load_bag(bag)
    assert "truncated" in part.read_warning and part.read.bytes_unread > 0
    assert 0 < part.ty.size < whole.ty.size  # the intact part, not nothing


def test_score_joins_several_folders_without_colliding_case_numbers(tmp_path):
    """Two seeds' folders both have a case 0: scored together they are two cases."""
    import json as _json

    from gt_twin.gap import benchmark as B

    for name, verdict in (("s1", "none"), ("s2", "compressor_fouling")):
        for sub in ("truth", "results", "oracle"):
            (tmp_path / name / sub).mkdir(parents=True)
        (tmp_path / name / "truth" / "case_000000.json").write_text(_json.dumps(
            {"case": 0, "expected": "none", "effect": "none", "profile": "steady"}))
        (tmp_path / name / "results" / "case_000000.json").write_text(_json.dumps(
            {"case": 0, "verdict": verdict, "wall_s": 1.0}))
    one = B.score(tmp_path / "s1")
    both = B.score([tmp_path / "s1", tmp_path / "s2"])
    assert one["cases"] == 1 and one["top1_accuracy"] == 1.0
    assert both["cases"] == 2 and both["top1_accuracy"] == 0.5
    assert both["false_alarm_rate"] == 0.5 and both["none_cases"] == 2


def _partial(shrinkage: float, rms_after_over_noise: float):
    """A significant candidate (every other check passes) with the given shrinkage and
    held-out RMS after / noise level in each of two channels."""
    from gt_twin.gap.scoring import ChannelScore

    s = _score("ambient_humidity", 100.0)
    s.shrinkage = shrinkage
    s.channels = {c: ChannelScore(rms_before=5e-3, rms_after=rms_after_over_noise * 1e-3,
                                  noise=1e-3, shrinkage_raw=0.5, shrinkage=shrinkage)
                  for c in ("T3", "P3")}
    return s


def test_a_partial_fit_does_not_count_unless_little_is_left():
    """The verdict rule of session 5 (docs/gap.md §10): >= 75 % removed, or <= 0.5 noise
    levels of systematic RMS left (RMS over channels)."""
    from gt_twin.gap.scoring import significance_checks, significant

    # after = sqrt(5) noise levels: excess sqrt(5 - 1) = 2 noise levels left per channel
    wrong = _partial(0.46, math.sqrt(5.0))
    assert wrong.left == pytest.approx(2.0)
    assert not significant(wrong, 10)
    (c,) = [c for c in significance_checks(wrong, 10) if c.name == "explains"]
    assert not c.passed and "46%" in c.text and "2.00" in c.text
    # after = sqrt(1.09) noise levels: 0.3 left; a 46 % fit of a small gap counts
    small = _partial(0.46, math.sqrt(1.09))
    assert small.left == pytest.approx(0.3) and significant(small, 10)
    assert significant(_partial(0.80, math.sqrt(5.0)), 10)  # most of it removed
    assert not significant(_partial(0.74, math.sqrt(1.36)), 10)  # 0.6 left, 74 %


def test_verdict_rejects_a_partial_fit_accepted_as_within_the_noise():
    """Seed 14 case 7 of docs/gap.md §10: ambient_humidity removing 46 % with residuals
    'within the noise' was named; now the null residuals, not noise, give unexplained."""
    from gt_twin.gap.scoring import NoiseTest, verdict

    def test(p: float) -> dict:
        return {"T3": NoiseTest("T3", 0.0, 1.0, 0.0, 1.0, p, 1.0, 1.0, 1.0, 1.0, 5.0)}

    wrong = _partial(0.46, math.sqrt(5.0))
    v, reason, chosen = verdict([wrong], test(0.0), lambda s: test(1.0))
    assert (v, chosen) == ("unexplained", None) and "not noise" in reason
    right = _partial(0.88, math.sqrt(1.5))
    v, reason, chosen = verdict([right], test(0.0), lambda s: test(1.0))
    assert v == "ambient_humidity" and chosen is right and "within the noise" in reason


def test_saturating_fouling_signature_is_fitted():
    """compressor_fouling[sat]: flow x (1 - d), efficiency x (1 - r_eta d), (PR - 1) x
    (1 - r_pi d), d = dW0 + dW_inf (1 - e^(-t/tau)); at t = tau, d = 0.01 + 0.02 x 0.6321206."""
    from gt_twin.gap.candidates import Candidate
    from gt_twin.model import layout as L

    c = Candidate("compressor_fouling", shape="sat")
    assert c.n_params == 5 and c.label == "compressor_fouling[sat]"
    e = c.effect({"dW0": 0.01, "dW_inf": 0.02, "tau_s": 100.0, "eta_ratio": 0.8,
                  "pi_ratio": 0.4})
    p = e.model_changes(100.0)["p"]
    d = 0.01 + 0.02 * 0.6321206
    assert p[L.P_CM_SF_W] == pytest.approx(1.0 - d, abs=1e-8)
    assert p[L.P_CM_SF_ETA] == pytest.approx(1.0 - 0.8 * d, abs=1e-8)
    assert p[L.P_CM_SF_PI] == pytest.approx(1.0 - 0.4 * d, abs=1e-8)
    # starts: the library's ratio 0.5 and no PR loss, i.e. the earlier sat candidate
    assert {(s["eta_ratio"], s["pi_ratio"]) for s in c.starts()} == {(0.5, 0.0)}
    # the candidate's bounds contain the variant's drawn range (0.3-1, 0.3-0.9) with room
    b = c.spec.bounds_dict
    assert b["eta_ratio"][0] < 0.3 and b["eta_ratio"][1] > 1.0
    assert b["pi_ratio"][0] <= 0.0 and b["pi_ratio"][1] > 0.9


def test_band_limited_whitening_keeps_the_slow_part_only():
    """``f_max`` keeps the bins up to it (band-spectrum regression): with a flat unit
    spectrum the whitened series is the slow part of the input. A 100 s sine plus a 2 s
    sine of the same amplitude, cut at 0.1 Hz: measured error against the slow sine alone
    (amplitude 1) RMS 0.0122, max 0.0098 beyond the first and last 10 s (the mirror
    extension's kink rings at the ends: 0.19 there); bounds 0.02. Every bin (f_max None)
    returns the input unchanged (measured 2e-15; bound 1e-12)."""
    n, dt = 6000, 0.1
    t = np.arange(n) * dt
    slow, fast = np.sin(2 * np.pi * t / 100.0), np.sin(2 * np.pi * t / 2.0)
    ch = ChannelNoise(f=np.fft.rfftfreq(n, dt), S=np.ones(n // 2 + 1), g=np.ones(n))
    w = ch.whiten(slow + fast, slice(0, n), dt, f_max=0.1)
    assert np.sqrt(np.mean((w - slow) ** 2)) < 0.02
    assert np.max(np.abs(w - slow)[100:-100]) < 0.02
    assert np.max(np.abs(ch.whiten(slow + fast, slice(0, n), dt) - (slow + fast))) < 1e-12


def test_only_steady_state_candidates_get_the_fit_band():
    from gt_twin.gap.candidates import DYNAMIC_ONLY, FitContext, library_candidates
    from gt_twin.plant.effects import EFFECTS

    assert set(DYNAMIC_ONLY) <= set(EFFECTS)  # library candidates, no misspelt name
    ctx = FitContext(bag=None, spec=None, noise=None, base=None, train=np.ones(1, bool),
                     test=np.ones(1, bool), stop_u=0, fit_band_hz=0.1)
    bands = {c.label: ctx.band_of(c) for c in library_candidates()}
    assert bands["tc_lag"] is None and bands["wrong_J"] is None
    assert bands["fuel_lhv_drift"] == 0.1 and bands["sensor_bias[T7,const]"] == 0.1
    assert bands["compressor_fouling[sat]"] == 0.1


def test_variant_benchmark_folder_refuses_the_other_fit_band(tmp_path):
    """A folder's cases are all diagnosed with or all without the steady-state fit band."""
    B.run_variant(tmp_path, 3, 0, 0, classes=("none",))
    assert json.loads((tmp_path / "benchmark.json").read_text())["fit_band"] is False
    with pytest.raises(ValueError, match="another benchmark"):
        B.run_variant(tmp_path, 3, 0, 0, classes=("none",), fit_band=True)
    B.run_variant(tmp_path, 3, 0, 0, classes=("none",))  # the same settings: accepted


def test_fit_band_flags_reach_the_options(monkeypatch, capsys):
    import argparse

    from gt_twin.commands import diagnose, gap_benchmark
    from gt_twin.gap import diagnosis

    for mod, argv in ((diagnose, ["bag"]), (gap_benchmark, [])):
        p = argparse.ArgumentParser()
        mod.add_arguments(p)
        assert p.parse_args(argv).fit_band is False
        assert p.parse_args([*argv, "--fit-band"]).fit_band is True
    seen = []

    def stop(bag, correction, opt, *a, **k):
        seen.append(opt.steady_fit_band)
        raise RuntimeError("stop")

    monkeypatch.setattr(diagnosis, "diagnose_bag", stop)
    p = argparse.ArgumentParser()
    diagnose.add_arguments(p)
    for argv in (["bag", "--workers", "1"], ["bag", "--workers", "1", "--fit-band"]):
        with pytest.raises(RuntimeError, match="stop"):
            diagnose.run(p.parse_args(argv))
    assert seen == [False, True]
    assert "--fit-band has no effect without --reference" in capsys.readouterr().err


def test_fit_band_on_the_twin_plant_is_a_one_line_error():
    import argparse

    from gt_twin.commands import gap_benchmark
    from gt_twin.errors import InputError

    p = argparse.ArgumentParser()
    gap_benchmark.add_arguments(p)
    with pytest.raises(InputError, match="--fit-band is for --plant variant"):
        gap_benchmark.run(p.parse_args(["--cases", "1", "--fit-band"]))
