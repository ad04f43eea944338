"""Diagnosis against a healthy reference (issue 10 items 1 and 2): the discrepancy model and
the verdicts on bags of the variant plant (a plant that is not the twin)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from gt_twin.gap import discrepancy as DM
from gt_twin.gap.data import BagData

CANDIDATES = ("compressor_fouling", "inlet_filter_dp", "sensor_bias")


# ---------------------------------------------------------------------- synthetic
def _synthetic_bag(seed: int, duration: float = 3600.0) -> BagData:
    """A 1 Hz grid-mode bag whose load and IGV wander over 70-125 MW / 60-86 deg."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 1.0, 1.0)
    phase = rng.uniform(0, 2 * math.pi, 3)
    load = (97.5 + 20 * np.sin(2 * math.pi * t / 1500 + phase[0])
            + 7 * np.sin(2 * math.pi * t / 370 + phase[1])) * 1e6
    igv = np.radians(np.clip(57 + 29 * (load / 1e6 - 70) / 55
                             + 2 * np.sin(2 * math.pi * t / 800 + phase[2]), 57, 86))
    T0 = 290 + 0 * t
    U = np.column_stack([T0, 101325 + 0 * t, 8 * load / 120e6, igv, 314.16 + 0 * t])
    Y = np.ones((t.size, 5))
    return BagData(tu=t, U=U, ty=t, Y=Y, mode="grid", ngen=load)


def _structure(bag: BagData) -> np.ndarray:
    """A smooth model-form error (fractions) in the span of the features, per channel."""
    op = DM.operating_point(bag, bag.ty)
    L, ig = op["L"], op["I"]
    base = 0.004 * (L - 0.8) - 0.006 * (L - 0.8) ** 2 + 0.002 * ig * L + 0.01 * op["dL30"]
    return np.column_stack([base * s for s in (1.0, 2.0, -1.5, 0.3, 0.5)])


def _noise(n: int, rng: np.random.Generator, sd: float = 4e-4, rho: float = 0.9
           ) -> np.ndarray:
    """AR(1) noise (correlated, as twin residuals are), five channels."""
    e = rng.standard_normal((n, 5)) * sd * math.sqrt(1 - rho * rho)
    x = np.zeros((n, 5))
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def test_discrepancy_recovers_structure_and_calibrates_variance() -> None:
    rng = np.random.default_rng(3)
    refs = []
    for s in (1, 2):
        b = _synthetic_bag(s)
        refs.append((b, _structure(b) + _noise(b.ty.size, rng), b.ty >= 30))
    disc = DM.learn(refs, ("T3", "P3", "T7", "P7", "Ngen"))
    assert not disc.use_t0  # the references do not span T0
    test = _synthetic_bag(9)
    truth = _structure(test)
    M, _ = disc.predict(disc.features(test, test.ty))
    for k in range(5):
        err = np.sqrt(np.mean((M[:, k] - truth[:, k]) ** 2))
        size = np.sqrt(np.mean((truth[:, k] - truth[:, k].mean()) ** 2))
        # measured: 3-15 % of the structure's RMS (P7, the smallest, 15 %); margin to 25 %
        assert err < 0.25 * size, (k, err, size)
    # calibrated predictive variance: held-out 5 s block means of a fresh realisation
    R = truth + _noise(test.ty.size, rng)
    X = disc.features(test, test.ty)
    Xb, _ = DM.block_means(test.ty, np.column_stack([X, R]))
    p = X.shape[1]
    Mb, Vb = disc.predict(Xb[:, :p])
    for k, c in enumerate(disc.channels):
        m = disc.models[c]
        sd = np.sqrt(Vb[:, k] + m.c2 * m.fit.s2)
        inside = float(np.mean(np.abs(Xb[:, p + k] - Mb[:, k]) <= 2 * sd))
        # nominal 95 %; measured 0.953-0.975 on this set; stated bounds 0.85-0.995
        # (an uncalibrated variance covers far less, an inflated one everything)
        assert 0.85 <= inside <= 0.995, (c, inside)
        assert m.c2 >= 1.0


def test_coverage_flags_extrapolation() -> None:
    rng = np.random.default_rng(4)
    b = _synthetic_bag(1)
    disc = DM.learn([(b, _structure(b) + _noise(b.ty.size, rng), b.ty >= 30)],
                    ("T3", "P3", "T7", "P7", "Ngen"))
    inside = disc.coverage(b, b.ty)
    assert inside["outside"] < 0.02 and not inside["extrapolating"]
    hot = _synthetic_bag(1)
    hot.U[:, 0] += 8.0  # a hotter day than the reference's
    out = disc.coverage(hot, hot.ty)
    assert out["outside_T0"] == 1.0 and out["extrapolating"]


# ---------------------------------------------------------------------- variant bags
def _cli(*args: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "gt_twin.cli", *args, "--json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def variant_case(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One variant unit (docs/variant.md): two healthy reference days (mixed profile,
    1800 s, T0 290.5-293.6 K, 67-126 MW), a healthy test bag (load ramp, 600 s) and a
    fouled one (compressor fouling 0.015, exp shape, 600 s); the reference learned once."""
    from gt_twin.gap.diagnosis import Options, learn_reference
    from gt_twin.model.engine import Engine

    d = tmp_path_factory.mktemp("variant")
    common = ("make-variant-bag", "--variant-seed", "7", "--namespace", "unit1")
    paths = {k: d / k for k in ("ref_a", "ref_b", "healthy", "foul")}
    _cli(*common, "--seed", "160", "--profile", "mixed", "--duration", "1800",
         "--out", str(paths["ref_a"]))
    _cli(*common, "--seed", "159", "--profile", "mixed", "--duration", "1800",
         "--out", str(paths["ref_b"]))
    _cli(*common, "--seed", "117", "--profile", "load_ramp", "--duration", "600",
         "--out", str(paths["healthy"]))
    _cli(*common, "--seed", "101", "--profile", "load_ramp", "--duration", "600",
         "--effect", "compressor_fouling", "--magnitude", "0.015", "--out", str(paths["foul"]))
    opt = Options(candidates=CANDIDATES, workers=1)
    eng = Engine()
    ref = learn_reference((paths["ref_a"], paths["ref_b"]), eng, None, opt)
    return {"paths": paths, "ref": ref, "opt": opt, "engine": eng}


def _diagnose(case: dict, name: str):
    from gt_twin.gap.data import load_bag
    from gt_twin.gap.diagnosis import diagnose

    bag = load_bag(case["paths"][name], case["engine"], None, mode="grid")
    return diagnose(bag, case["engine"], None, case["opt"], reference=case["ref"])


def test_healthy_variant_against_reference_is_none_or_model_form(variant_case) -> None:
    d = _diagnose(variant_case, "healthy")
    assert d.verdict in ("none", "model_form"), (d.verdict, d.reason)
    ref = d.as_dict()["reference"]
    assert ref is not None and set(ref) >= {"calibration", "discrepancy", "coverage",
                                            "model_form"}
    assert not ref["coverage"]["extrapolating"]


def test_fouled_variant_against_reference_names_fouling(variant_case) -> None:
    d = _diagnose(variant_case, "foul")
    assert d.verdict == "compressor_fouling", (d.verdict, d.reason)


def test_without_reference_says_it_cannot_separate(variant_case) -> None:
    res = _cli("diagnose", str(variant_case["paths"]["healthy"]), "--candidates", "sensor_bias",
               "--workers", "1")
    assert res["reference"] is None
    assert "cannot separate model-form error" in res["reason"]
    assert "cannot separate model-form error" in res["reference_note"]


# ---------------------------------------------------------------------- benchmark references
def test_span_load_program_spans_the_range_with_mixed_moves() -> None:
    from gt_twin.gap.benchmark import span_load_program

    lo, hi = 80e6, 104e6
    t, w = span_load_program(lo, hi, 95e6, 1200.0, np.random.default_rng(5))
    assert t[-1] >= 1200.0 and np.all(np.diff(t) >= 0)
    assert w.min() == pytest.approx(lo) and w.max() == pytest.approx(hi)
    rate = np.abs(np.diff(w)) / np.maximum(np.diff(t), 1e-9)
    moving = rate > 0
    # ramps 5-15 MW/min or 1 MW/s steps of 4-10 MW (the mixed profile's moves)
    ramp = (rate >= 5e6 / 60 - 1) & (rate <= 15e6 / 60 + 1)
    step = np.isclose(rate, 1e6) & (np.abs(np.diff(w)) <= 10e6 + 1)
    assert np.all(ramp[moving] | step[moving])


@pytest.fixture(scope="module")
def span_case(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Benchmark case 3 of seed 12 (compressor fouling, mixed profile) with both reference
    designs' bags written."""
    from gt_twin.gap import benchmark as B

    d = tmp_path_factory.mktemp("span")
    cs = B.variant_case(12, 3, 300.0, 10.0, B.VARIANT_CLASSES, 900.0, "span")
    refs, bag = B.make_variant_case_bags(cs, d)
    return {"cs": cs, "refs": refs, "bag": bag, "dir": d}


def test_span_references_cover_the_case(span_case) -> None:
    from gt_twin.gap.data import load_bag
    from gt_twin.model.engine import Engine

    eng = Engine()
    assert len(span_case["refs"]) == 2  # the head of the day and the spanning day
    bags = [load_bag(p, eng, "unit1", mode="grid") for p in (*span_case["refs"],
                                                             span_case["bag"])]
    ops = [DM.operating_point(b, b.ty) for b in bags]
    case, refs = ops[-1], ops[:-1]
    lo = min(o["L"].min() for o in refs)
    hi = max(o["L"].max() for o in refs)
    # the spanning day reaches the case's load range +/- 5 MW (within the control's 1 MW)
    assert lo <= case["L"].min() - 4e6 / DM.LOAD_REF_W
    assert hi >= case["L"].max() + 4e6 / DM.LOAD_REF_W
    t_lo = min(o["T0"].min() for o in refs)
    t_hi = max(o["T0"].max() for o in refs)
    assert t_lo <= case["T0"].min() + 0.1 and t_hi >= case["T0"].max() - 0.1


def test_span_reference_does_not_depend_on_the_effect(span_case) -> None:
    from dataclasses import replace

    from gt_twin.gap import benchmark as B
    from gt_twin.variant.params import Variant
    from gt_twin.variant.plant import VariantPlant

    cs = span_case["cs"]
    runs = []
    for c in (cs, replace(cs, effect="none", magnitude=None)):
        total = c.reference_s + c.duration_s
        prof = VariantPlant(Variant.draw(c.variant_seed), c.profile, total, c.seed,
                            B._variant_effects(c), rate_hz=c.rate_hz).profile
        runs.append(B.span_reference_run(c, prof))
    assert np.array_equal(runs[0].measurements.values, runs[1].measurements.values)
    assert np.array_equal(runs[0].inputs.values, runs[1].inputs.values)


def test_head_design_keeps_one_reference(tmp_path) -> None:
    from gt_twin.gap import benchmark as B

    cs = B.variant_case(12, 1, 120.0, 2.0, B.VARIANT_CLASSES, 300.0, "head")
    refs, bag = B.make_variant_case_bags(cs, tmp_path)
    assert len(refs) == 1 and refs[0].name.endswith("_ref") and bag.name.endswith("_bag")
    with pytest.raises(ValueError, match="reference design"):
        B.variant_case(12, 1, 120.0, 2.0, B.VARIANT_CLASSES, 300.0, "tail")


def test_fitted_level_of_both_time_shapes() -> None:
    from gt_twin.gap.benchmark import fitted_level

    # linear: 0.01 + 0.03 /h over 600 s = 0.015; saturating: 0.002 + 0.02 (1 - e^-2)
    assert fitted_level("compressor_fouling", {"dW0": 0.01, "dW_rate": 0.03}, 600.0) == \
        pytest.approx(0.015)
    assert fitted_level("compressor_fouling", {"dW0": 0.002, "dW_inf": 0.02, "tau_s": 300.0},
                        600.0) == pytest.approx(0.002 + 0.02 * 0.8646647)
    assert fitted_level("sensor_bias", {"bias": 0.01, "drift": -0.02}, 1800.0) == \
        pytest.approx(0.0)
    assert fitted_level("heat_soakage", {"tau": 30.0, "frac": 0.3}, 600.0) is None


# ---------------------------------------------------------------------- level uncertainty
def _white_model(n: int, sd: float, reps: int, seed: int):
    from gt_twin.gap.noise import _from_realisations

    rng = np.random.default_rng(seed)
    chans = ("T3", "P3", "T7", "P7", "Ngen")
    nulls = [rng.standard_normal((n, 5)) * sd for _ in range(reps)]
    use = np.ones(n, dtype=bool)
    w = dict.fromkeys(chans, sd)
    return _from_realisations(nulls, chans, w, dict(w), {}, 0.1, use, []), use


def test_added_level_bounds_what_a_constant_offset_gains() -> None:
    """White noise sd 1e-3 over 3000 rows: a constant offset of 1e-3 (one noise level) is
    chi2 ~ 3000 against the noise alone; with a level uncertainty of sd 1e-3 it is ~1
    (a^2 / sd^2), split between the two blocks by their lengths; other bins unchanged."""
    from gt_twin.gap.noise import add_level

    n = 3000
    noise, use = _white_model(n, 1e-3, 40, 5)
    off = np.full((n, 5), 1e-3)
    before = float(np.sum(noise.whiten(off, use) ** 2)) / 5
    S1 = {c: noise.channels[c].S[1:].copy() for c in noise.names}
    tot = dict(noise.total)
    add_level(noise, dict.fromkeys(noise.names, 1e-3), use)
    after = float(np.sum(noise.whiten(off, use) ** 2)) / 5
    head = np.arange(n) < 1800
    part = float(np.sum(noise.whiten(off, head) ** 2)) / 5
    assert 2500 < before < 3500, before
    assert 0.8 < after < 1.2, after  # exactly a^2 / (sd^2 + sigma^2 / n) = 0.9997
    assert 0.5 < part < 0.7, part   # 1800 / 3000 of it
    for c in noise.names:
        assert np.array_equal(noise.channels[c].S[1:], S1[c]) and noise.total[c] == tot[c]


def test_level_sd_is_block_scatter_less_the_noise_block_means() -> None:
    """The added level is sqrt(s^2 - the noise realisations' 5 s block-mean variance):
    white noise sd 1e-3 at 10 Hz has block means of sd 1e-3 / sqrt(50)."""
    from types import SimpleNamespace

    from gt_twin.gap.diagnosis import level_sd

    n = 3000
    noise, use = _white_model(n, 1e-3, 40, 6)
    s = {"T3": 5e-4, "P3": 1e-4, "T7": 2e-3, "P7": 0.0, "Ngen": 1e-3}
    models = {c: SimpleNamespace(c2=2.0, fit=SimpleNamespace(s2=v * v)) for c, v in s.items()}
    out = level_sd(SimpleNamespace(models=models), noise, use)["channels"]
    nb2 = 1e-6 / 50
    for c, v in s.items():
        want = math.sqrt(max(v * v - nb2, 0.0))
        assert out[c]["added_sd"] == pytest.approx(want, rel=0.05, abs=2e-6), c
        assert out[c]["noise_block_rms"] == pytest.approx(math.sqrt(nb2), rel=0.1)
    assert out["P7"]["added_sd"] == 0.0  # never negative


def test_transient_model_finds_the_excess_in_transients_only() -> None:
    """A residual whose variance grows with the squared 5 s load change (sd 1e-3 plus an
    excess of variance 0.05 x dL5^2, up to 1.8 x the noise sd) gives that coefficient on
    dL5^2 (NNLS on the 10 s local mean square: measured 0.95 of it; bounds 0.6-1.6) and
    next to none on a channel without one (measured 0.6 % of the excess; bound 5 %);
    added to a noise model it raises the local scale only where the load moves."""
    from gt_twin.gap.diagnosis import TRANSIENT_FEATURES, add_transient, transient_model

    rng = np.random.default_rng(8)
    b = _synthetic_bag(2)
    op = DM.operating_point(b, b.ty)
    n = b.ty.size
    E = rng.standard_normal((n, 5)) * 1e-3
    E[:, 2] += rng.standard_normal(n) * np.sqrt(0.05 * op["dL5"] ** 2)
    rows = b.ty >= 30
    coef = transient_model([(b, E, rows)], ("T3", "P3", "T7", "P7", "Ngen"))
    k = TRANSIENT_FEATURES.index("dL5")
    assert 0.6 * 0.05 < coef["T7"][k] < 1.6 * 0.05, coef["T7"]
    q = np.column_stack([op[f] ** 2 for f in TRANSIENT_FEATURES])
    assert float(np.max(q @ coef["T3"])) < 0.05 * float(np.max(q @ coef["T7"]))
    noise, _ = _white_model(n, 1e-3, 4, 9)
    g0 = noise.channels["T7"].g.copy()
    add_transient(noise, b, coef)
    g = noise.channels["T7"].g
    moving = op["dL5"] ** 2 > np.quantile(op["dL5"] ** 2, 0.9)
    still = op["dL5"] ** 2 < np.quantile(op["dL5"] ** 2, 0.1)
    assert np.mean(g[moving] / g0[moving]) > 1.05 and np.allclose(g[still], g0[still],
                                                                  rtol=0.02)


def test_window_cuts_inputs_and_measurements() -> None:
    b = _synthetic_bag(3, duration=600.0)
    w = b.window(100.0, 400.0)
    assert w.tu[0] == 100.0 and w.tu[-1] == 400.0 and w.ty.size == 301
    assert w.U.shape == (301, b.U.shape[1]) and np.array_equal(w.ngen, b.ngen[100:401])
    assert "[100-400 s]" in w.source


def test_block_test_needs_a_material_size() -> None:
    """White noise sd 1e-3 at 10 Hz plus a 60 s sine on T7: the 10 s block means' RMS
    beyond the realisations' own is the sine's, a/sqrt(2) x sinc(pi 10/60) = 0.955 a/sqrt(2)
    (a block mean of a sine), in noise levels; an amplitude of 0.3 noise levels is
    significant on the block test's p and ratio but below MATERIAL_TEST (0.5), 1.5 is above.
    Measured: 0.199 and 0.994 against 0.202 and 1.012; channels without the sine 0-0.06
    (bound 0.1)."""
    from gt_twin.gap.scoring import MATERIAL_TEST, noise_tests, within_noise

    n = 6000
    noise, use = _white_model(n, 1e-3, 40, 11)
    t = np.arange(n) * 0.1
    rng = np.random.default_rng(12)
    gain = math.sin(math.pi / 6) / (math.pi / 6)
    for a, material in ((0.3, False), (1.5, True)):
        R = rng.standard_normal((n, 5)) * 1e-3
        R[:, 2] += a * 1e-3 * np.sin(2 * math.pi * t / 60.0)
        tests = noise_tests(t, R, noise, use)
        nt = tests["T7"]
        want = a * gain / math.sqrt(2.0) * 1e-3 / noise.total["T7"]
        assert nt.block_size == pytest.approx(want, rel=0.15, abs=0.03), (a, nt.block_size)
        assert nt.p_block < 1e-6 and nt.block_ratio > 1.25  # the test alone would fail it
        assert (nt.block_size >= MATERIAL_TEST) is material
        assert within_noise(tests) is not material
        for c in ("T3", "P3", "P7", "Ngen"):
            assert tests[c].block_size < 0.1, (c, tests[c].block_size)
