"""The UCI plant-data adapter: parse, re-design the twin, solve rows, fit a candidate.

The data folder (../shared/data/uci_gas_turbine_emissions beside the clone, read in place,
never copied) is required in CI (CI=true: a missing folder fails); elsewhere its absence
skips these tests.
"""

from pathlib import Path

import numpy as np
import pytest
from conftest import require_path

from gt_twin.gap import uci as U
from gt_twin.gap import uci_fit as F


@pytest.fixture(scope="module")
def data():
    for year in range(2011, 2016):
        require_path(U.DEFAULT_DATA / f"gt_{year}.csv", "the UCI gas-turbine data set")
    return U.load()


@pytest.fixture(scope="module")
def design(data):
    return U.design_engine(data.subset(np.isin(data.year, U.TRAIN_YEARS)))


def test_parses_all_years(data):
    assert len(data) == 36733
    assert sorted(set(data.year.tolist())) == [2011, 2012, 2013, 2014, 2015]
    assert np.all(np.diff(data.hours) == 1)
    for k in U.COLUMNS:
        assert np.all(np.isfinite(data[k]))
    assert float(np.median(data["CDP"])) == pytest.approx(11.965, abs=0.01)  # bar, not mbar


def test_redesigned_twin_reproduces_its_reference_point(design):
    ref = design.reference
    # measured (this tree): TEY 156.81 MW, the solved design point closes on TIT and TAT to
    # 4e-5 K, turbine efficiency 0.8724, W2 627.23 kg/s (were: > 140 MW, 0.5 K, 0.7-0.97,
    # 400-800 kg/s)
    assert ref["TEY"] == pytest.approx(156.81, abs=0.05)  # larger than the PG9171E
    eng = design.engine
    s = eng.evaluate(eng.x_design, eng.design_inputs)
    from gt_twin.model import layout as L

    assert abs(s[L.S_T41] - 273.15 - ref["TIT"]) < 1e-3
    assert abs(s[L.S_T7] - 273.15 - ref["TAT"]) < 1e-3
    assert eng.design_solution["etaG"] == pytest.approx(0.8724, abs=0.001)
    assert eng.design["W2"] == pytest.approx(627.23, abs=0.1)


def test_rows_solve_and_base_load_fits_better_than_part_load(data, design):
    sel = np.flatnonzero(data.year == 2012)[::40]
    D = data.subset(sel)
    Ys, st = U.simulate(design, D)
    # measured: every row solves; mean |residual| output at base load 2.23 %, TAT 0.209 %
    # (were: > 97 % solved, < 3 %, < 2 %); margins: one row in 100, 0.27 / 0.04 %-point
    assert np.mean(st < 2) >= 0.99
    R = U.residuals(U.measured_si(D), Ys)
    base = D["TIT"] >= U.BASE_LOAD_TIT
    assert np.nanmean(np.abs(R[base, 2])) < 0.025  # output at the design regime
    assert np.nanmean(np.abs(R[:, 1])) < 0.0025  # TAT held by the exhaust control


def test_humidity_candidate_fits_a_finite_gain(data, design):
    sel = np.flatnonzero(np.isin(data.year, U.TRAIN_YEARS))[::60]
    D = data.subset(sel)
    Ym = U.measured_si(D)
    ref = {"AFDP": design.reference["AFDP"], "sigma0": 0.99,
           "humidity": float(design.engine.gas.humidity)}
    sig = np.array([0.005, 0.0005, 0.003])
    cand = next(c for c in F.CANDIDATES if c.name == "ambient_humidity")
    m, nfev = F.fit((cand,), design, D, Ym, sig, ref, U.Variation())
    assert nfev >= 2
    assert np.isfinite(m.x).all() and cand.lo[0] <= m.x[0] <= cand.hi[0]


@pytest.fixture(scope="module")
def uci_result(data):
    """`gt-twin uci` as the README runs it (fit 2011-2013, diagnose 2014-2015). ~2 min CPU."""
    from gt_twin import cli

    args = cli.build_parser().parse_args(["uci", "--json"])
    return args._run(args)


# Measured (`gt-twin uci --json`, this tree): held-out RMS before any effect CDP 3.108 %,
# TAT 0.423 %, TEY 5.017 %; best effect exhaust_back_pressure, shrinkage 12.80 %; step at
# the 2013/2014 boundary TEY +4.120 %. Margins: the README's rounding (half a unit of its
# last digit).
def test_readme_uci_figures(uci_result):
    import re

    r = uci_result
    best = r["ranking"][0]
    rms = {c: v["rms_before"] for c, v in best["per_channel"].items()}
    assert best["effect"] == "exhaust_back_pressure"
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    m = re.search(r"held-out RMS CDP ([\d.]+) %,\s+TAT ([\d.]+) %, output ([\d.]+) %\); the best "
                  r"effect \(back-pressure\) removes (\d+) %.*?output \+([\d.]+) %", readme,
                  re.S)
    assert m, "README's UCI sentence changed: update this test with it"
    cdp, tat, tey, shrink, step = (float(x) for x in m.groups())
    assert 100 * rms["CDP"] == pytest.approx(cdp, abs=0.05)
    assert 100 * rms["TAT"] == pytest.approx(tat, abs=0.005)
    assert 100 * rms["TEY"] == pytest.approx(tey, abs=0.05)
    assert 100 * best["shrinkage"] == pytest.approx(shrink, abs=0.5)
    assert 100 * r["drift"]["step"]["TEY"] == pytest.approx(step, abs=0.05)


@pytest.fixture(scope="module")
def withheld_events(data):
    """Events found without AFDP (the column is NaN during the diagnosis), scored afterwards.
    ~1 min CPU (calibration + event analysis; the candidate ranking is not needed here)."""
    from gt_twin.gap import uci_events as E

    C = F.calibrated(withhold=("AFDP",))
    assert np.isnan(C.D["AFDP"]).all() and np.isfinite(C.hidden["AFDP"]).all()
    state = {"D": C.D, "des": C.des, "base": C.base, "Ym": C.Ym, "hidden": C.hidden}
    return E.analyse_events(state, ("AFDP",))


def test_withheld_scoring_structure(withheld_events):
    from gt_twin.gap import uci_events as E

    ev = withheld_events
    w = ev["withheld"]["dP_filter"]
    assert w["column"] == "AFDP" and w["effect"] == "inlet_filter_dp"
    assert ev["witness"]["AFDP"]["withheld_from_diagnosis"]
    assert not ev["witness"]["GTEP"]["withheld_from_diagnosis"]
    assert w["matched"] + w["missed"] == len(w["steps"])
    named = {e["row"] for e in ev["events"]
             if e["kind"] == "step" and e["verdict"] == "inlet_filter_dp"}
    assert w["events_named"] == len(named)
    for m in w["matches"]:
        assert abs(m["timing_error_rows"]) <= E.MATCH_ROWS and m["event_row"] in named
        assert np.sign(m["fitted_mbar"]) == np.sign(m["size_mbar"])
    assert set(w["named_not_explained"]) <= named
    for s in w["steps"]:
        d = s["detectability"]
        assert d["positions"] > 0
        for k in ("detection_rate", "named_rate", "false_positive_rate", "false_named_rate"):
            assert 0.0 <= d[k] <= 1.0
    for e in ev["events"]:
        assert isinstance(e["at_gap"], bool) and e["verdict"]
        assert e["kind"] in ("step", "slope")
        if e["kind"] == "step":
            assert e["interval_rows"][0] <= e["row"] <= e["interval_rows"][1]
        else:  # a slope event: slopes before / after with finite standard errors
            assert e["interval_rows"][0] <= e["interval_rows"][1]
            for c in ("CDP", "TAT", "TEY"):
                assert e["size"][c] == pytest.approx(e["slope_after_per_1000_rows"][c]
                                                     - e["slope_before_per_1000_rows"][c])
                assert np.isfinite(e["slope_change_se_per_year"][c])
                assert e["slope_change_se_per_year"][c] > 0
    # the record's clear filter changes (AFDP drops >= 1 mbar; measured: rows 14074, 20666,
    # 28444, -1.44 / -2.24 / -1.46 mbar, visible in the raw record) are among its own steps
    fc = w["filter_changes"]["rows"]
    for row in (14074, 20666, 28444):
        assert any(abs(r - row) <= E.MATCH_ROWS for r in fc), fc


def _ev(row, tey, verdict, value):
    return {"row": row, "size": {"TEY": tey}, "verdict": verdict,
            "ranking": [{"value": value}]}


def test_excursion_pairs():
    """No data needed: a step and its return within the window is an excursion; two
    different effects cancelling are model_form, one effect and its reverse keeps its name,
    a lasting step is untouched."""
    from gt_twin.gap import uci_events as E

    evs = [_ev(1000, -0.03, "compressor_fouling", 2.7), _ev(1060, 0.03, "t7_setpoint", -6.8),
           _ev(5000, 0.02, "t7_setpoint", -3.0), _ev(5100, -0.021, "t7_setpoint", 3.1),
           _ev(9000, 0.04, "firing_temperature", 7.0),
           _ev(9000 + E.WINDOW + 1, -0.04, "firing_temperature", -7.0)]
    E.excursions(evs)
    assert [e["excursion"] for e in evs] == [True, True, True, True, False, False]
    assert [e["verdict"] for e in evs] == ["model_form", "model_form", "t7_setpoint",
                                           "t7_setpoint", "firing_temperature",
                                           "firing_temperature"]
    assert evs[0]["verdict_step"] == "compressor_fouling"
