"""Tests of the ICV and CMF dynamic models (gt_twin.model.dynamics) and their tools."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gt_twin.model import layout as L
from gt_twin.model.correction import CorrectionFactors
from gt_twin.model.cycle import icv_rates
from gt_twin.model.dynamics import CmfModel, IcvModel, StepReport, make_model, simulate
from gt_twin.model.engine import TABLE7_INPUTS, Engine
from gt_twin.model.steady import SteadySolver
from gt_twin.units import RPM_PER_RAD_S, inputs_to_si

BASE = inputs_to_si(TABLE7_INPUTS)
KINDS = ("icv", "cmf")


@pytest.fixture(scope="module")
def engine() -> Engine:
    return Engine()


def _step(t: np.ndarray, channel: str, frac: float, t_step: float = 1.0) -> dict:
    U = {k: np.full(t.size, v) for k, v in BASE.items()}
    U[channel] = np.where(t >= t_step - 1e-9, BASE[channel] * (1 + frac), BASE[channel])
    return U


def _grid(duration: float, dstep: float) -> np.ndarray:
    return np.arange(int(round(duration / dstep)) + 1) * dstep


def _steady(engine: Engine, channel: str, frac: float) -> dict:
    inp = dict(TABLE7_INPUTS)
    inp[channel] *= 1 + frac
    r = SteadySolver(engine).solve(inp, warm=False)
    assert r.converged
    return r.outputs()


# ---------------------------------------------------------------------- trim and drift
@pytest.mark.parametrize("kind", KINDS)
def test_trim_holds_for_600_s(engine, kind):
    model = make_model(kind, engine, dstep=0.02)
    t = _grid(600.0, 0.02)
    out = simulate(model, t, BASE)
    assert out["steps"] == t.size - 1 and out["rejected"] == 0
    for name in L.STATION_NAMES:
        if name[0] in "WTP" or name in ("n", "piC", "piG"):
            y = out[name]
            drift = np.max(np.abs(y / y[0] - 1.0))
            assert drift < 1e-6, (name, drift)


def test_icv_ngv_air_mixes_with_the_combustor_outflow(engine):
    """Off equilibrium the NGV air mixes with W4_out = W41_map - Wcool, not the inflow."""
    model = IcvModel(engine)
    x = np.array([model._x[0], model._x[1] * 1.03, model._x[2] * 0.98, model._x[3]])
    s = np.zeros(L.N_S)
    dx = np.zeros(4)
    icv_rates(x, model._u, model.p, model.c, model.G, s, dx)
    G = model.G
    from gt_twin.model import gas

    W_out = s[L.S_W41_MAP] - s[L.S_WCOOL]
    assert s[L.S_W4] == pytest.approx(W_out, rel=1e-12)
    assert abs(W_out / (s[L.S_W31] + model._u[L.U_WF]) - 1.0) > 0.01  # really off balance
    # energy of the mix at 41 with the outflow, to the fixed-point tolerance
    lhs = s[L.S_W41_MAP] * gas.enthalpy(s[L.S_T41], s[L.S_FAR41], G)
    rhs = (W_out * gas.enthalpy(s[L.S_T4], s[L.S_FAR4], G)
           + s[L.S_WCOOL] * gas.enthalpy(s[L.S_T3], 0.0, G))
    assert lhs == pytest.approx(rhs, rel=1e-9)
    assert s[L.S_W41] == pytest.approx(s[L.S_W41_MAP], rel=1e-9)


def test_off_map_is_flagged_in_the_step_report(engine):
    model = IcvModel(engine)
    rep = model.trim(0.0, BASE)
    assert rep.ok and not rep.off_map and model.state()["off_map"] == 0.0
    assert 0.25 < model.state()["surge_margin"] < 0.35  # measured 0.304 at Table 7
    model._s[L.S_OFF_MAP] = 1.0  # as a step beyond the surge line leaves it
    rep = model._flag_off_map(StepReport(True, "ok", "", 1, 5))
    assert rep.off_map and "beyond the surge line" in rep.message


@pytest.mark.parametrize("kind", KINDS)
def test_humidity_input_channel(engine, kind):
    """Optional "humidity": tables follow it; absent, the config's (dry) air. Grid mode
    (at 0.02 kg/kg the island engine has no steady state at Table 7's fuel and load)."""
    base = {k: v for k, v in BASE.items() if k != "Ngen"}
    base["n"] = 100.0 * math.pi
    humid = make_model(kind, engine.with_humidity(0.02), mode="grid")
    assert humid.trim(0.0, base).ok
    model = make_model(kind, engine, mode="grid")
    assert model.trim(0.0, {**base, "humidity": 0.02}).ok
    for k, v in humid.measurements().items():
        assert model.measurements()[k] == pytest.approx(v, rel=1e-9), k
    assert model.state()["humidity"] == 0.02
    rep = model.advance(0.1, {**base, "humidity": 0.3})
    assert not rep.ok and rep.status == "bad_input" and "humidity" in rep.message
    # a humidity step in a series: T3 falls (higher cp), dry again without the channel
    t = _grid(4.0, 0.02)
    hum = np.where(t >= 1.0, 0.02, 0.0)
    out = simulate(make_model(kind, engine, mode="grid"), t, {**base, "humidity": hum},
                   channels=("T3",))
    assert out["rejected"] == 0 and out["T3"][-1] < out["T3"][0] - 0.5
    assert model.trim(0.0, base).ok and model.state()["humidity"] == 0.0


def test_icv_trim_is_a_root_of_the_icv_rates(engine):
    model = IcvModel(engine)
    model.trim(0.0, BASE)
    dx = np.zeros(4)
    icv_rates(model._x, model._u, model.p, model.c, model.G, np.zeros(L.N_S), dx)
    assert np.max(np.abs(dx / model._x)) < 1e-12
    # and the ICV equilibrium is the CMF steady point (same equations)
    ref = SteadySolver(engine).solve(TABLE7_INPUTS).outputs()
    y = model.measurements()
    for ch in L.MEASURED:
        assert abs(y[ch] / ref[ch] - 1.0) < 1e-9


# ---------------------------------------------------------------------- stability
@pytest.mark.parametrize("dstep, V4, V42", [(0.02, 2.0, 100.0), (0.05, 1.0, 50.0)])
def test_small_volumes_need_and_get_substeps(engine, dstep, V4, V42):
    kw = dict(dstep=dstep, V4=V4, V42=V42)
    model = IcvModel(engine, **kw)
    z = model.eigenvalues()[0] * dstep
    amp = abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
    assert amp > 1.0, "plain RK4 must be unstable here for this test to mean anything"
    t = _grid(30.0, dstep)
    U = _step(t, "Wf", 0.10)
    out = simulate(model, t, U, channels=("n", "T7", "P4", "P42"))
    names = out["status_names"]
    assert "substepped" in {names[int(c)] for c in out["status"]}
    assert out["rejected"] == 0 and out["substeps"] > out["steps"]
    for ch in ("n", "T7", "P4", "P42"):
        assert np.all(np.isfinite(out[ch]))
    ref = _steady(engine, "Wf", 0.10)
    assert abs(out["n"][-1] / ref["n"] - 1) < 1e-3
    assert np.max(out["T7"]) < 1.1 * ref["T7"]
    rep = model.advance(model.t + dstep, {k: float(v[-1]) for k, v in U.items()})
    assert rep.ok and rep.substeps > rep.steps


def test_without_substeps_rk4_goes_unstable_and_is_rejected(engine):
    kw = dict(dstep=0.05, V4=1.0, V42=50.0)
    t = _grid(10.0, 0.05)
    bare = IcvModel(engine, max_substeps=1, **kw)
    out = simulate(bare, t, _step(t, "Wf", 0.10), channels=("n", "T7"))
    assert out["rejected"] > 0
    assert np.all(np.isfinite(out["n"])) and np.all(np.isfinite(out["T7"]))


# ---------------------------------------------------------------------- step responses
@pytest.mark.parametrize("kind", KINDS)
def test_step_response_directions(engine, kind):
    t = _grid(40.0, 0.02)
    # IGV -5 %: at -10 % (70 deg) the island (speed-mode) engine has no steady state at
    # Table 7's fuel and load (net power peaks at 119.9 MW near 2900 rpm; docs/model.md)
    cases = {("Wf", 0.10): (+1, +1), ("Ngen", -0.10): (+1, -1), ("IGV", -0.05): (-1, +1)}
    for (ch, frac), (sn, sT) in cases.items():
        out = simulate(make_model(kind, engine, dstep=0.02), t, _step(t, ch, frac),
                       channels=("n", "T7"))
        ref = _steady(engine, ch, frac)
        n, T7 = out["n"], out["T7"]
        assert np.sign(ref["n"] - n[0]) == sn and np.sign(ref["T7"] - T7[0]) == sT
        assert np.sign(n[-1] - n[0]) == sn, (ch, kind)
        i = int(round(3.0 / 0.02))  # 2 s after the step T7 has moved the right way
        assert np.sign(T7[i] - T7[0]) == sT, (ch, kind)
    # Wf +10 %: the T7 overshoot (peak above the new steady value)
    out = simulate(make_model(kind, engine, dstep=0.02), t, _step(t, "Wf", 0.10),
                   channels=("T7",))
    assert out["T7"].max() > _steady(engine, "Wf", 0.10)["T7"] + 10.0


def test_cmf_and_icv_reach_the_steady_solution(engine):
    t = _grid(200.0, 0.05)
    ref = _steady(engine, "Wf", 0.10)
    finals = {}
    for kind in KINDS:
        model = make_model(kind, engine, dstep=0.05)
        out = simulate(model, t, _step(t, "Wf", 0.10), channels=("n",))
        assert out["rejected"] == 0
        finals[kind] = model.measurements()
        for ch in L.MEASURED:
            assert abs(finals[kind][ch] / ref[ch] - 1) < 1e-4, (kind, ch)
    for ch in L.MEASURED:
        assert abs(finals["icv"][ch] / finals["cmf"][ch] - 1) < 1e-4


def test_icv_lags_cmf_and_peaks_lower(engine):
    t = _grid(20.0, 0.01)
    peak = {}
    for kind in KINDS:
        out = simulate(make_model(kind, engine, dstep=0.01), t, _step(t, "Wf", 0.10),
                       channels=("T7",))
        peak[kind] = out["T7"].max() - out["T7"][0]
        first = out["T7"][int(round(1.01 / 0.01))] - out["T7"][0]
        if kind == "cmf":  # algebraic gas path: T7 jumps within one step
            assert first > 0.9 * peak[kind]
        else:  # the combustor volume delays it
            assert first < 0.2 * peak[kind]
    assert peak["icv"] < peak["cmf"]


def test_rk4_converges_with_dstep(engine):
    out = {}
    for dstep in (0.01, 0.1):
        t = _grid(30.0, dstep)
        out[dstep] = simulate(IcvModel(engine, dstep=dstep), t, _step(t, "Wf", 0.1),
                              channels=("n", "T7"))
    a, b = out[0.1], out[0.01]
    idx = np.rint(a["t"] / 0.01).astype(int)
    for ch in ("n", "T7"):
        assert np.max(np.abs(a[ch] / b[ch][idx] - 1)) < 1e-3


# ---------------------------------------------------------------------- bad input, time
@pytest.mark.parametrize("kind", KINDS)
def test_bad_input_is_reported_and_state_held(engine, kind):
    model = make_model(kind, engine, dstep=0.02)
    model.trim(0.0, BASE)
    up = dict(BASE, Wf=BASE["Wf"] * 1.1)
    assert model.advance(1.0, up).ok
    y0, t0 = model.measurements(), model.t
    bad = [dict(up, Wf=float("nan")), dict(up, P0=float("inf")), dict(up, IGV=3.0),
           {k: v for k, v in up.items() if k != "T0"}, dict(up, Ngen="x"), None]
    for u in bad:
        rep = model.advance(2.0, u)
        assert isinstance(rep, StepReport)
        assert not rep.ok and rep.status == "bad_input" and rep.message
        y = model.measurements()
        assert all(math.isfinite(v) for v in y.values()) and y == y0
        assert model.t == t0
    rep = model.advance(float("nan"), up)
    assert not rep.ok and rep.status == "bad_input"
    rep = model.advance(2.0, up)
    assert rep.ok and rep.steps == 50 and model.t == 2.0


@pytest.mark.parametrize("kind", KINDS)
def test_time_backwards_and_huge_gap_retrim(engine, kind):
    model = make_model(kind, engine, dstep=0.02)
    model.trim(0.0, BASE)
    n_trim = model.measurements()["n"]
    up = dict(BASE, Wf=BASE["Wf"] * 1.1)
    model.advance(10.0, up)
    assert model.measurements()["n"] > n_trim * 1.01
    rep = model.advance(5.0, BASE)
    assert rep.ok and rep.status == "reset" and rep.steps == 0
    assert model.t == 5.0 and abs(model.measurements()["n"] / n_trim - 1) < 1e-9
    rep = model.advance(5.0 + 3600.0, up)
    assert rep.ok and rep.status == "reset"
    assert abs(model.measurements()["n"] / _steady(engine, "Wf", 0.1)["n"] - 1) < 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_load_beyond_maximum_output_is_rejected_not_nan(engine, kind):
    # +10 % load at the Table 7 fuel flow has no steady state: the shaft stalls
    model = make_model(kind, engine, dstep=0.02)
    t = _grid(40.0, 0.02)
    out = simulate(model, t, _step(t, "Ngen", 0.10), channels=("n", "T7", "T3"))
    names = {out["status_names"][int(c)] for c in out["status"]}
    assert out["rejected"] > 0 and names & {"out_of_range", "nonconverged"}
    for ch in ("n", "T7", "T3"):
        assert np.all(np.isfinite(out[ch]))
    y = model.measurements()
    assert all(math.isfinite(v) for v in y.values())
    rep = model.advance(model.t + 0.02, dict(BASE, Ngen=BASE["Ngen"] * 1.1))
    assert not rep.ok and rep.status in ("out_of_range", "nonconverged")
    rep = model.advance(model.t - 1.0, BASE)  # a re-trim recovers
    assert rep.ok and rep.status == "reset"


# ---------------------------------------------------------------------- bookkeeping
def test_calls_per_step_are_counted(engine):
    icv = IcvModel(engine, dstep=0.02)
    icv.trim(0.0, BASE)
    up = dict(BASE, Wf=BASE["Wf"] * 1.1)
    c0, j0 = icv.counters()["calls"], icv.counters()["jacobians"]
    rep = icv.advance(0.02, up)  # first step after a trim: 4 RK4 stages + output
    jac = icv.counters()["jacobians"] - j0  # the input moved: eigenvalues refreshed (5 each)
    assert jac == 1 and rep.steps == 1 and rep.calls == 5 + 5 * jac
    j1 = icv.counters()["jacobians"]
    rep = icv.advance(0.2, up)  # 9 steps; k1 of the first reused from the output evaluation
    jac = icv.counters()["jacobians"] - j1
    assert rep.steps == 9 and rep.calls == 3 + 8 * 4 + 1 + 5 * jac
    assert icv.counters()["calls"] - c0 == 10 + rep.calls
    # at an equilibrium every k1 equals the previous rates: 3 new stages + 1 output
    icv.trim(icv.t, BASE)
    out = simulate(icv, _grid(10.0, 0.02) + icv.t, BASE, trim=False)
    assert out["calls"] == 4 * out["steps"] + 1  # + k1 of the first step after the trim
    cmf = CmfModel(engine, dstep=0.02)
    out = simulate(cmf, _grid(10.0, 0.02), BASE)
    assert 4.0 <= out["calls_per_step"] < 4.1  # 4 gas-path solves, converged at once
    out = simulate(cmf, _grid(10.0, 0.02), _step(_grid(10.0, 0.02), "Wf", 0.1))
    assert 4.0 < out["calls_per_step"] < 12.0


def test_set_factors_changes_outputs_at_once(engine):
    for kind in KINDS:
        model = make_model(kind, engine, dstep=0.02)
        model.trim(0.0, BASE)
        T3 = model.measurements()["T3"]
        model.set_factors(CorrectionFactors(Com_eta=0.98))
        assert model.measurements()["T3"] > T3 + 1.0  # less efficient -> hotter
        rep = model.advance(5.0, BASE)
        assert rep.ok


def test_zero_order_hold_convention(engine):
    model = CmfModel(engine, dstep=0.1)
    t = _grid(3.0, 0.1)
    out = simulate(model, t, _step(t, "Wf", 0.1, t_step=1.0), channels=("T7",))
    k = int(round(1.0 / 0.1))
    assert out["T7"][k] == pytest.approx(out["T7"][0], rel=1e-9)  # t = 1 s- : old input
    assert out["T7"][k + 1] > out["T7"][0] + 10.0
    assert out["inputs"]["Wf"][k] == pytest.approx(BASE["Wf"] * 1.1)


def test_state_is_si(engine):
    model = IcvModel(engine)
    st = model.state()
    assert st["n"] == pytest.approx(model.measurements()["n"])
    assert 250 < st["n"] < 400  # rad/s, not rpm
    assert st["n"] * RPM_PER_RAD_S == pytest.approx(model.icv_state()["n"] * RPM_PER_RAD_S)


# ---------------------------------------------------------------------- tools
def test_turning_angle_tells_corner_from_curve():
    from gt_twin.studies.sensitivity import turning_angles

    s = np.linspace(0, 1, 2001)
    x = np.where(s < 0.5, s, 0.5)
    y = np.where(s < 0.5, 0.0, s - 0.5)  # a right-angle corner
    c1, c2 = turning_angles(x, y, 0.02).max(), turning_angles(x, y, 0.005).max()
    assert c1 > 40 and c2 > 0.5 * c1
    th = np.linspace(0, np.pi / 2, 2001)  # a quarter circle, same length scale
    a1 = turning_angles(np.cos(th), np.sin(th), 0.02 * np.pi / 2).max()
    a2 = turning_angles(np.cos(th), np.sin(th), 0.005 * np.pi / 2).max()
    assert a2 < 0.5 * a1 and a1 < 2.0


def test_simulate_cli_json(capsys):
    from gt_twin.cli import main

    rc = main(["simulate", "--json", "--series", "--model", "icv", "--mode", "island",
               "--duration", "5",
               "--dstep", "0.05",
               "--step", "Wf:+10%"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("model", "steps", "calls_per_step", "wall_s", "realtime_factor", "series"):
        assert key in res
    assert res["steps"] == 100 and res["model"] == "icv"
    s = res["series"]
    assert len(s["t"]) == len(s["n"]) == len(s["T7"]) == 101
    assert 250 < s["n"][0] < 400 and s["n"][-1] > s["n"][0]
    assert s["Wf"][-1] == pytest.approx(TABLE7_INPUTS["Wf"] * 1.1)


@pytest.fixture(scope="module")
def study(tmp_path_factory, engine):
    """The full Section 5.1 study as ``gt-twin sensitivity`` runs it (102 runs, 120 s each,
    both models, every sweep); only the PNG figures are left out. ~40-75 s of CPU."""
    from gt_twin.studies.sensitivity import DURATION, run_study

    out = tmp_path_factory.mktemp("sensitivity")
    return out, run_study(out, duration=DURATION, engine=engine, figures=False)


def test_sensitivity_study_structure(study):
    out, res = study
    assert res["runs"] == 102 and res["duration_s"] == 120.0
    for name, c in res["checks"].items():
        assert set(c) == {"value", "expected", "ok"}, name
        assert isinstance(c["ok"], bool)
    assert (out / "responses.csv").stat().st_size > 0
    assert (out / "metrics.csv").read_text().count("\n") == 1 + 4 * 5 * 2 * 3


# Measured with this tree (engine with K24 re-admission; study steps Wf +10 %, Ngen -10 %,
# IGV -10 %): 17 of the 20 checks pass. The README's "18 of 20" (failing: J vs V4 on T7, and
# the IGV step's T7 jump) predates today's physics changes. Failing now:
# - all_runs_completed: 18,047 rejected intervals, all in IGV-step runs at low inertia
#   (ICV J = 1000: 2,777; CMF J = 1000 / 2000 / 3000: 8,475 / 5,090 / 1,705);
# - V4_slows_T7_icv: the ICV IGV-step 63 %-of-peak T7 times 46.3 21.6 9.8 7.9 8.5 s for V4 =
#   1 10 30 50 100 m3 (Wf and Ngen steps do increase);
# - IGV_step_T7_initial_jump_icv_larger: ICV 27.2 K < CMF 43.8 K within 1 s.
SECTION5_FAILING = {"all_runs_completed", "V4_slows_T7_icv",
                    "IGV_step_T7_initial_jump_icv_larger"}


def test_sensitivity_checks_pass_and_fail_as_measured(study):
    _, res = study
    checks = res["checks"]
    assert len(checks) == 20
    failing = {k for k, c in checks.items() if not c["ok"]}
    assert failing == SECTION5_FAILING, failing
    assert sum(c["ok"] for c in checks.values()) == 17
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "`gt-twin sensitivity`: 17 of 20 checks" in readme


def test_sensitivity_check_values_as_measured(study):
    """Each check's value against its measured value (margins stated per line), so a check
    that keeps passing for another reason is seen too."""
    c = {k: v["value"] for k, v in study[1]["checks"].items()}
    approx = pytest.approx
    assert c["all_runs_completed"] == approx(18047, rel=0.02)  # count of rejected intervals
    assert c["dstep_insensitive"]["icv"] == approx(2.40e-6, rel=0.1)
    assert c["dstep_insensitive"]["cmf"] < 1e-6  # measured 1.3e-8; expectation < 1e-3
    assert c["V42_insensitive_icv"] == approx(3.50e-4, rel=0.05)
    rn, rt = c["J_most_sensitive_then_V4_icv_n"], c["J_most_sensitive_then_V4_icv_T7"]
    assert (rn["J"], rn["V4"]) == (approx(0.636, abs=0.005), approx(0.0384, abs=0.0005))
    assert (rt["J"], rt["V4"]) == (approx(3.69, abs=0.02), approx(0.0462, abs=0.0005))
    assert c["V4_slows_n_icv"]["IGV"] == approx([25.24, 28.01, 33.52, 38.42, 49.30], abs=0.05)
    assert c["V4_slows_T7_icv"]["IGV"] == approx([46.32, 21.58, 9.82, 7.88, 8.49], abs=0.05)
    assert c["V4_lowers_icv_T7_peak_wf"] == approx([43.13, 39.63, 35.53, 33.07, 29.38],
                                                   abs=0.05)  # K
    assert c["J_raises_icv_T7_peak_wf"] == approx([22.24, 25.70, 27.91, 29.38, 30.72],
                                                  abs=0.05)  # K
    assert c["J_cmf_T7_peak_nearly_constant_wf"]["relative_spread"] == approx(0.0154,
                                                                              abs=0.0005)
    assert c["J_dominates_dstep_cmf"]["J"] == approx(0.961, abs=0.005)
    assert c["J_slows_n"]["icv:Wf"] == approx([1.82, 2.60, 3.36, 4.04, 4.85], abs=0.02)  # s
    assert c["Wf_step_T7_peak_icv_below_cmf"] == {"icv": approx(29.38, abs=0.05),
                                                  "cmf": approx(44.09, abs=0.05)}  # K
    assert c["IGV_step_n_initial_jump_icv_larger"] == {"icv": approx(4.164, abs=0.01),
                                                       "cmf": approx(0.331, abs=0.01)}
    assert c["IGV_step_T7_initial_jump_icv_larger"] == {"icv": approx(27.20, abs=0.05),
                                                        "cmf": approx(43.80, abs=0.05)}
    assert c["IGV_step_W2_initial_jump_icv_larger"] == {"icv": approx(33.25, abs=0.05),
                                                        "cmf": approx(32.06, abs=0.05)}
    assert c["V4_raises_icv_early_n_swing_igv"] == approx([0.268, 0.637, 1.773, 2.727, 4.164],
                                                          abs=0.005)
    assert c["small_V4_icv_approaches_cmf_wf"][0] == approx(0.0154, abs=0.0005)
    mt = c["map_trajectory_cmf_sharp_icv_smooth"]
    assert mt["icv"]["max_turn_deg_0p5pct"] == approx(3.02, abs=0.05)
    assert mt["cmf"]["max_turn_deg_0p5pct"] == approx(54.72, abs=0.05)
    fin = c["final_state_equals_steady_wf_ngen"]
    assert max(abs(v) for ch in ("Wf", "Ngen") for v in fin[ch].values()) < 1e-8
