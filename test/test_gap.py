"""Gap diagnosis on plant-simulator bags whose effect the diagnosis does not see.

Each case writes a bag (label-free) with the benchmark's own machinery and calls
``diagnose_bag(path)``; only the test knows the truth. The plant is the grid-connected one
(shaft speed following a wandering grid frequency) and the twin runs in grid mode (measured
n in, T3 P3 T7 P7 Ngen compared), both defaults; one case runs both in island mode. Short
bags (300 s at 10 Hz) keep the module to a couple of minutes on two cores.
"""

import inspect
import json
from pathlib import Path

import numpy as np
import pytest

from gt_twin.gap import benchmark as B
from gt_twin.gap.diagnosis import Options, diagnose_bag

DURATION = 300.0


def _case(effect: str, magnitude: float | None, profile: str, seed: int,
          options: dict | None = None) -> B.CaseSpec:
    params, opts = {}, {}
    if effect != "none":
        from gt_twin.plant.effects import build_effect, make_effect

        e = make_effect(effect, magnitude, seed=seed) if options is None else \
            build_effect(effect, {"bias": magnitude, "drift": 0.0}, **options)
        params, opts = dict(e.values), dict(e.options)
    return B.CaseSpec(case=seed, seed=seed, effect=effect, magnitude=magnitude,
                      profile=profile, duration_s=DURATION, rate_hz=10.0, params=params,
                      options=opts)


@pytest.fixture(scope="module")
def diagnose(tmp_path_factory):
    root = tmp_path_factory.mktemp("gap")

    def run(cs: B.CaseSpec, mode: str = "grid"):
        bag = B.make_case_bag(cs, root / f"{cs.effect}_{mode}", plant_mode=mode)
        return bag, diagnose_bag(bag, options=Options(workers=2, mode=mode))

    return run


def test_diagnosis_takes_only_a_bag_path():
    params = list(inspect.signature(diagnose_bag).parameters)
    assert params[0] == "path"
    assert not {"effect", "truth", "label", "magnitude"} & set(params)


def test_effect_free_bag_is_none(diagnose):
    _, d = diagnose(_case("none", None, "load_ramp", 11))
    assert d.verdict == "none", d.reason
    assert d.info["within_noise"]
    assert d.info["mode"] == "grid" and d.info["channels"] == ["T3", "P3", "T7", "P7", "Ngen"]
    assert d.info["inputs"] == ["T0", "P0", "Wf", "IGV", "n"]
    assert set(d.as_dict()["tests"]) == {"T3", "P3", "T7", "P7", "Ngen"}


def test_compressor_fouling_found_with_its_size(diagnose):
    cs = _case("compressor_fouling", 0.03, "load_ramp", 12)
    bag, d = diagnose(cs)
    assert d.verdict == "compressor_fouling", d.reason
    hf = d.how_far()
    assert hf["shrinkage"] > 0.8
    # the effect named is the best *significant* candidate, also in the JSON and the plot
    sig = [r for r in d.as_dict()["ranking"] if r["significant"]]
    assert sig[0]["label"] == hf["label"] == d.identified.label
    assert abs(hf["params"]["dW0"] - cs.params["dW0"]) < 0.3 * cs.params["dW0"]
    # the bag carries no label of its effect
    blob = b"".join(p.read_bytes() for p in Path(bag).rglob("*") if p.is_file())
    assert b"fouling" not in blob and b"compressor_fouling" not in blob


def test_island_mode_keeps_the_paper_twin(diagnose):
    """--mode island: Ngen in, n compared (on the speed-governed plant of the earlier bags)."""
    cs = _case("compressor_fouling", 0.03, "load_ramp", 12)
    _, d = diagnose(cs, mode="island")
    assert d.info["mode"] == "island" and d.info["channels"] == ["T3", "P3", "T7", "P7", "n"]
    assert d.verdict == "compressor_fouling", d.reason
    hf = d.how_far()
    assert hf["shrinkage"] > 0.8 and "n" in hf["per_channel"]
    assert abs(hf["params"]["dW0"] - cs.params["dW0"]) < 0.3 * cs.params["dW0"]


def test_sensor_bias_found_on_its_channel(diagnose):
    _, d = diagnose(_case("sensor_bias", 0.01, "mixed", 13, {"channel": "P7"}))
    assert d.verdict == "sensor_bias", d.reason
    best = d.how_far()
    assert best["label"] == "sensor_bias[P7,const]"  # a constant bias: the constant form
    assert abs(best["params"]["bias"] - 0.01) < 0.002


def test_out_of_library_effect_is_unexplained(diagnose):
    _, d = diagnose(_case("combustor_dp", 0.025, "load_ramp", 14))
    assert d.verdict == "unexplained", d.reason
    # the report still says where: the (quasi-)steady pattern is significant, P3 carries it
    gp = d.where["gas_path"]
    assert gp["significant"]
    m = gp["mean_residual"]
    assert abs(m["P3"]) > 3 * abs(m["P7"])
    assert gp["components"][0]["explained"] > 0.5


def test_json_contract_keys(diagnose):
    _, d = diagnose(_case("none", None, "load_ramp", 11))
    out = d.as_dict()
    assert {"where", "ranking", "verdict"} <= set(out)
    r0 = out["ranking"][0]
    assert {"effect", "shrinkage", "bic", "params"} <= set(r0)
    assert len(out["ranking"]) >= 12
    assert all(isinstance(r["significant"], bool) for r in out["ranking"])
    assert out["how_far"] == {} and d.identified is None  # verdict none: nothing identified
    assert np.isfinite(out["info"]["wall_s"])
    assert out["info"]["bag_warning"] == "" and out["info"]["bag_read"]["truncated"] is False


def test_saturating_shapes_are_extra_candidates_of_the_same_effects():
    import math

    from gt_twin.gap.candidates import SHAPES, library_candidates
    from gt_twin.model import layout as L
    from gt_twin.plant import effects as E

    base = library_candidates(shapes=())
    full = library_candidates()
    extra = [c for c in full if c.shape == "sat"]
    const = [c for c in full if c.shape == "const"]
    assert len(full) == len(base) + 2 + len(E.BIAS_CHANNELS) and len(SHAPES) == 4
    assert {c.label for c in extra} == {"compressor_fouling[sat]", "inlet_filter_dp[sat]"}
    assert {c.label for c in const} == {f"sensor_bias[{ch},const]" for ch in E.BIAS_CHANNELS}
    for c in const:  # the library's constant-bias mode: one parameter (+1 for the channel)
        assert c.spec.params == ("bias",) and c.n_params == 2
        y = {"T3": 600.0, "P3": 1.2e6, "T7": 800.0, "P7": 1.05e5}
        ch = dict(c.options)["channel"]
        got = c.effect({"bias": 0.01}).measured(3600.0, y, 0.1)
        assert got[ch] == pytest.approx(1.01 * y[ch], rel=1e-12)
        assert {k: v for k, v in got.items() if k != ch} == {k: v for k, v in y.items()
                                                              if k != ch}
    for c in extra:
        # level, asymptote, time constant (+ fouling's efficiency and pressure-rise ratios,
        # session 5): BIC counts them all
        assert c.n_params == (5 if c.name == "compressor_fouling" else 3)
        assert c.spec.hooks == E.EFFECTS[c.name].hooks
        assert len(c.starts()) == 4
    foul = next(c for c in extra if c.name == "compressor_fouling")
    # with the library's ratio (0.5) and no pressure-rise loss it is the library's law
    e = foul.effect({"dW0": 0.01, "dW_inf": 0.02, "tau_s": 100.0, "eta_ratio": 0.5,
                     "pi_ratio": 0.0})
    # at t = tau the level is 0.01 + 0.02 (1 - 1/e) = 0.0226424; the library's law there
    lib = E.build_effect("compressor_fouling", {"dW0": 0.0226424, "dW_rate": 0.0})
    assert e.loss(100.0) == pytest.approx(0.0226424, rel=1e-6)
    got = e.model_changes(100.0)["p"]
    want = lib.model_changes(0.0)["p"]
    assert {k: got[k] for k in want} == pytest.approx(want, rel=1e-6)
    assert set(got) - set(want) == {L.P_CM_SF_PI} and got[L.P_CM_SF_PI] == 1.0
    assert e.loss(-5.0) == pytest.approx(0.01)  # before the origin: the start level
    filt = next(c for c in extra if c.name == "inlet_filter_dp")
    f = filt.effect({"dP0": 200.0, "dP_inf": 800.0, "tau_s": 60.0})
    st = {"W2": 380.0, "W2_des": 397.7, "P1": 101000.0, "sigma0": 0.99}
    got = f.model_changes(1e6, st)["p"]
    want = E.build_effect("inlet_filter_dp", {"dP": 1000.0}).model_changes(0.0, st)["p"]
    assert got == pytest.approx(want, rel=1e-9)
    assert f.model_changes(60.0, st)["p"] == pytest.approx(E.build_effect(
        "inlet_filter_dp", {"dP": 200.0 + 800.0 * (1 - math.exp(-1))}).model_changes(
        0.0, st)["p"], rel=1e-9)


def test_bias_step_shape_has_a_fitted_onset():
    from gt_twin.gap.candidates import library_candidates

    steps = [c for c in library_candidates(shapes=("step",)) if c.shape]
    assert [c.label for c in steps] == [f"sensor_bias[{ch},step]"
                                        for ch in ("T3", "P3", "T7", "P7")]
    c = steps[2]
    assert c.n_params == 3  # bias, onset, channel
    assert {s["t_on_s"] for s in c.starts(200.0)} == {50.0, 100.0, 150.0}
    e = c.effect({"bias": 0.01, "t_on_s": 100.0})
    y = {"T3": 600.0, "P3": 1.2e6, "T7": 800.0, "P7": 1.03e5}
    assert e.measured(99.0, y, 0.1)["T7"] == 800.0
    assert e.measured(101.0, y, 0.1)["T7"] == pytest.approx(804.0)  # half-way up the rise
    assert e.measured(105.0, y, 0.1) == pytest.approx({**y, "T7": 808.0})


def test_a_case_whose_diagnosis_raises_is_scored_as_error(tmp_path: Path, monkeypatch) -> None:
    """The benchmark keeps going when one diagnosis raises: the case's result row says
    ``error`` with the exception's text, the oracle calls it undetectable, the bag is removed."""
    import gt_twin.gap.diagnosis as D

    cs = B.case_spec(1214, 0, 60.0, 10.0)
    bag = tmp_path / "bags" / cs.name
    monkeypatch.setattr(B, "make_case_bag", lambda cs, out, plant_mode="grid": (
        bag.mkdir(parents=True), bag)[1])

    def boom(*a, **k):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(D, "diagnose_bag", boom)
    row = B.run_case(cs, tmp_path)
    assert row["verdict"] == "error" and row["detectable"] is False
    res = json.loads((tmp_path / "results" / f"{cs.name}.json").read_text())
    assert res["reason"] == "ZeroDivisionError: float division by zero"
    assert res["ranking"] == [] and res["sim_s"] >= 0 and res["wall_s"] >= 0
    assert not bag.exists()


def test_derivative_on_repeated_stamps_is_finite() -> None:
    """A damaged bag repeats stamps: the derivative used by the dynamic analysis stays
    finite and, for y = 2 t + 1, equals the slope 2 at every sample (repeats included)."""
    import warnings

    from gt_twin.gap.where import _gradient

    t = np.array([0.0, 0.1, 0.1, 0.2, 0.3, 0.3, 0.3, 0.4])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = _gradient(2.0 * t + 1.0, t)
    np.testing.assert_allclose(d, 2.0, rtol=1e-12)
    assert np.all(_gradient(np.ones(3), np.zeros(3)) == 0.0)


def test_bias_shapes_on_simulated_outputs():
    """The twin's vectorised sensor path applies the constant form as x (1 + bias) and
    sends the stepped form through its own hook (it once read a 'drift' it does not have):
    T7 800 K, bias 1 %, step at 300 s with a 30 s rise (candidates.STEP_RISE_S)."""
    from gt_twin.gap.candidates import STEP_RISE_S, Candidate
    from gt_twin.gap.twin import apply_measured

    t = np.array([0.0, 100.0, 300.0, 300.0 + STEP_RISE_S / 2, 300.0 + STEP_RISE_S, 600.0])
    Y = np.tile([600.0, 1.2e6, 800.0, 1.05e5, 1.0], (t.size, 1))
    c = Candidate("sensor_bias", (("channel", "T7"),), "const")
    assert apply_measured([c.effect({"bias": 0.01})], t, Y)[:, 2] == pytest.approx(
        np.full(t.size, 808.0), rel=1e-12)
    s = Candidate("sensor_bias", (("channel", "T7"),), "step")
    got = apply_measured([s.effect({"bias": 0.01, "t_on_s": 300.0})], t, Y)
    assert got[:, 2] == pytest.approx([800.0, 800.0, 800.0, 804.0, 808.0, 808.0], rel=1e-12)
    assert np.array_equal(got[:, [0, 1, 3, 4]], Y[:, [0, 1, 3, 4]])
