"""The variant plant (gt_twin/variant, docs/variant.md): an independent plant, not the twin.

Expected values here come from Table 7, from conservation laws evaluated on the plant's
outputs, from the stated parameter ranges or from the twin's own solver, never from the
variant code's own output for the same quantity.
"""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gt_twin.errors import InputError
from gt_twin.variant import TABLE7, Mods, Variant, VariantEngine, VariantPlant, make_effect
from gt_twin.variant.effects import EFFECTS
from gt_twin.variant.engine import IGV_MAX
from gt_twin.variant.params import RANGES
from gt_twin.variant.profiles import make_profile

PKG = Path(__file__).resolve().parents[1] / "gt_twin" / "variant"
FORBIDDEN = ("gt_twin.model", "gt_twin.plant", "gt_twin.gap")
IGV_T7 = math.radians(TABLE7["IGV"])


@pytest.fixture(scope="module")
def nominal() -> VariantEngine:
    return VariantEngine(Variant.nominal())


def _t7_inputs(e: VariantEngine, **kw):
    d = dict(T0=TABLE7["T0"], P0=TABLE7["P0"], omega=e.omega_d, Wf=TABLE7["Wf"],
             igv=IGV_T7, n=TABLE7["n"])
    d.update(kw)
    return d


# --- independence ------------------------------------------------------------------------
def test_package_imports_nothing_of_the_twin():
    for f in sorted(PKG.glob("*.py")):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""]
            for m in mods:
                assert not m.startswith(FORBIDDEN), f"{f.name} imports {m}"
    code = ("import sys; import gt_twin.variant as v; import gt_twin.commands.make_variant_bag;"
            "v.VariantPlant(v.Variant.draw(1), 'steady', 5.0, seed=1, pre_s=0.0).run();"
            f"bad = [m for m in sys.modules if m.startswith({FORBIDDEN!r})];"
            "print(','.join(bad))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=PKG.parents[1])
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"loaded twin modules: {r.stdout}"


# --- Table 7 -----------------------------------------------------------------------------
def test_nominal_reproduces_table7(nominal):
    p = nominal.solve(**_t7_inputs(nominal))
    # stated tolerance 1e-6 relative (measured ~1e-12: the sizing is exact)
    for k, got in (("T3", p.T3), ("P3", p.P3), ("T7", p.T7), ("P7", p.P7), ("Ngen", p.Ngen)):
        assert got == pytest.approx(TABLE7[k], rel=1e-6), k
    assert p.W2 + TABLE7["Wf"] == pytest.approx(p.W7, rel=1e-12)  # mass conserved


@pytest.mark.parametrize("seed", [1, 7, 23])
def test_drawn_units_are_sized_to_table7(seed):
    e = VariantEngine(Variant.draw(seed))
    p = e.solve(**_t7_inputs(e))
    for k, got in (("T3", p.T3), ("P3", p.P3), ("T7", p.T7), ("P7", p.P7), ("Ngen", p.Ngen)):
        assert got == pytest.approx(TABLE7[k], rel=1e-6), (seed, k)
    # plausible 9E: air flow, efficiencies
    assert 380.0 < e.W2d < 460.0 and 0.85 < e.eta_cd < 0.93 and 0.80 < e.eta_td < 0.92


def test_draws_stay_in_their_stated_ranges_and_differ():
    a, b = Variant.draw(1), Variant.draw(2)
    for k, (lo, hi, src) in RANGES.items():
        assert src, k
        for v in (a, b):
            assert lo <= getattr(v, k) <= hi, k
    assert sum(getattr(a, k) != getattr(b, k) for k in RANGES) == len(RANGES)
    # reproducible across processes and versions: seed 5 as drawn once (was: draw(5) ==
    # draw(5), the same call compared with itself in one process)
    v5 = Variant.draw(5)
    assert (v5.seed, v5.rake_n) == (5, 12)
    assert (v5.map_a, v5.map_c, v5.map_kc) == (2.060502093347711, 1.7438411581194253,
                                               1.0927077337419082)
    with pytest.raises(InputError):
        Variant.draw(-1)


# --- off-design: variants differ from each other and from the twin ------------------------
def test_part_load_differs_from_the_twin_and_between_units(nominal):
    from gt_twin.model.engine import Engine
    from gt_twin.model.steady import SteadySolver

    sv = SteadySolver(Engine())
    T0, P0 = TABLE7["T0"], TABLE7["P0"]
    ch = ("T3", "P3", "T7")

    def twin(ng, igv):
        r = sv.solve({"T0": T0, "P0": P0, "Ngen": ng, "IGV": igv}, mode="load")
        assert r.converged
        return np.array([r.stations[c] for c in ch] + [r.inputs["Wf"]])

    tw60, tw120 = twin(60e6, 57.0), twin(120e6, TABLE7["IGV"])
    shape, t7 = [], []
    for v in (Variant.nominal(), *(Variant.draw(s) for s in (1, 2, 3, 4))):
        e = nominal if v.seed is None else VariantEngine(v)
        p60 = e.steady_load(T0, P0, e.omega_d, 60e6, math.radians(57.0))
        p120 = e.steady_load(T0, P0, e.omega_d, 120e6, IGV_T7)
        y60 = np.array([p60.T3, p60.P3, p60.T7, p60.Wf])
        y120 = np.array([p120.T3, p120.P3, p120.T7, p120.Wf])
        # the part-load change relative to Table 7, variant against twin: a calibration at
        # Table 7 removes the offset, not this
        shape.append((y60 / y120) / (tw60 / tw120) - 1.0)
        t7.append(p60.T7)
    shape = np.array(shape)
    # measured: max |shape| per unit 1.3-8.2 % (nominal: P3 +2.6 %, Wf +2.4 %)
    assert np.all(np.max(np.abs(shape), axis=1) > 0.01), shape
    assert np.ptp(t7) > 20.0, t7  # units differ from each other (measured spread 59 K)


# --- conservation ------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["t7", "part", "effects"])
def test_energy_balance_closes(nominal, case):
    e = nominal
    if case == "t7":
        p = e.solve(**_t7_inputs(e))
    elif case == "part":
        p = e.steady_load(270.0, 100e3, 0.003, 70e6, math.radians(60.0))
    else:
        m = Mods(foul_dW=0.03, dp_filter=800.0, turb_cap=1.02, turb_eta=0.99, dp_back=1500.0,
                 lhv=1.01)
        p = e.solve(300.0, 101e3, 0.015, 7.0, math.radians(84.0), 3003.0, 2e6, 5e5, m)
    q = 0.0 if case != "effects" else 2e6 + 5e5
    heat = p.fuel_power * e.v.eta_b
    # first law of the control volume intake -> exhaust (sensible enthalpy, LHV basis)
    err = heat - (p.P_shaft + (p.h_exh - p.h_in) + q)
    assert abs(err) / heat < 1e-9, err  # measured < 1e-12
    # shaft = generator output + mechanical + generator losses
    assert p.Ngen + p.loss_mech + p.loss_gen == pytest.approx(p.P_shaft, rel=1e-12)
    assert 0.98 < p.Ngen / (p.P_shaft - p.loss_mech) < 0.995


def test_dynamic_energy_balance_with_soakage():
    run = VariantPlant(Variant.draw(4), "load_steps", 400.0, seed=4, noise=False).run()
    tr = run.true
    c = tr.column
    heat = c("fuel_power") * Variant.draw(4).eta_b
    err = heat - (c("P_shaft") + c("h_exh") - c("h_in") + c("Q_turb") + c("Q_exh"))
    assert np.max(np.abs(err) / heat) < 1e-9
    # soakage is always present: heat flows into the metal while loading, out while
    # unloading; it is 0 only when the metal has caught up
    q = c("Q_turb")
    assert q.max() > 1e5 and q.min() < -1e5


# --- grid --------------------------------------------------------------------------------
def test_grid_frequency_wander_statistics():
    v = Variant.nominal()
    sig = []
    for seed in range(6):
        prof = make_profile("steady", 6 * 3600.0, seed, 1.0, f_sigma=v.f_sigma,
                            f_tau=v.f_tau, f_smooth=v.f_smooth)
        sig.append(np.std(prof.freq - 50.0))
        # measured |mean - 50 Hz| 0.0004-0.0030 Hz over the seeds; bound 0.006 (was 0.015)
        assert abs(np.mean(prof.freq) - 50.0) < 0.006
    # OU std sigma, smoothed by a lag: sigma sqrt(tau/(tau + tau_s)); 6 x 6 h runs.
    # Measured: mean -0.2 % from it (single seeds -8.0 .. +7.5 %, so the 6-run mean has a
    # ~2 % standard error); rel 6 % = 3 standard errors (was 15 %)
    expect = v.f_sigma * math.sqrt(v.f_tau / (v.f_tau + v.f_smooth))
    assert np.mean(sig) == pytest.approx(expect, rel=0.06)
    # deterministic deviations: bumps of at most f_dfd centred on the full hours
    a = make_profile("steady", 4 * 3600.0, 2, 1.0, start_hour=6.25)
    b = make_profile("steady", 4 * 3600.0, 2, 1.0, start_hour=6.25, f_dfd=0.05)
    d = b.freq - a.freq
    assert 0.005 < np.max(np.abs(d)) <= 0.05
    hour_of = (6.25 + b.t / 3600.0) % 1.0
    near = (hour_of < 0.05) | (hour_of > 0.95)  # within 3 min of a full hour
    assert np.mean(np.abs(d[near])) > 5.0 * np.mean(np.abs(d[~near & (np.abs(hour_of - 0.5)
                                                                       < 0.3)]))
    # the plant's speed follows: n = 60 f (3000 rpm +/- ~0.04 %)
    run = VariantPlant(v, "steady", 600.0, seed=3, noise=False).run()
    n_rpm = run.true.column("n") * 30.0 / math.pi
    # measured (seed 3, 600 s, no noise): mean 2999.48 rpm, std 0.761 rpm (were 3000 +- 2 rpm
    # and 0.1-3 rpm); margins 0.1 rpm and 5 %
    assert np.mean(n_rpm) == pytest.approx(2999.48, abs=0.1)
    assert np.std(n_rpm) == pytest.approx(0.761, rel=0.05)


# --- effects -----------------------------------------------------------------------------
NO_CHANGE = Mods()


def _load_point(e, m=NO_CHANGE, igv=IGV_T7, ngen=120e6):
    return e.steady_load(TABLE7["T0"], TABLE7["P0"], e.omega_d, ngen, igv, mods=m)


def test_model_effects_move_channels_the_physical_way(nominal):
    e = nominal
    base = _load_point(e)
    foul = _load_point(e, Mods(foul_dW=0.03))
    assert foul.W2 < base.W2 and foul.P3 < base.P3 and foul.T7 > base.T7 and foul.Wf > base.Wf
    filt = _load_point(e, Mods(dp_filter=1000.0))
    assert filt.P2 < base.P2 - 900.0 and filt.P3 < base.P3 and filt.T7 > base.T7
    eros = _load_point(e, Mods(turb_cap=1.03, turb_eta=0.985))
    assert eros.P3 < base.P3 and eros.T7 > base.T7 and eros.Wf > base.Wf
    back = _load_point(e, Mods(dp_back=1500.0))
    assert abs((back.P7 - base.P7) / 1500.0 - 1.0) < 0.15
    assert back.T7 > base.T7
    lhv = _load_point(e, Mods(lhv=1.01))
    assert lhv.Wf / base.Wf - 1.0 == pytest.approx(-1.0 / 101.0, rel=0.02)
    opened = _load_point(e, igv=IGV_T7 + math.radians(1.0))  # an IGV offset, vanes more open
    assert opened.W2 > base.W2 and opened.T7 < base.T7
    # out of library: combustor loss (the turbine holds P4: P3 rises, less expansion work)
    comb = _load_point(e, Mods(dzeta_b=0.02))
    assert comb.P3 > base.P3 and comb.T3 > base.T3 and comb.T7 > base.T7 and comb.Wf > base.Wf
    seal = _load_point(e, Mods(eta_c=0.98))  # seal wear: hotter compressor, same flow map
    assert seal.T3 > base.T3 + 2.0 and seal.Wf > base.Wf and seal.T7 > base.T7
    # fouling grows nonlinearly (exponential approach) towards its magnitude
    f = make_effect("compressor_fouling", 0.03, 100.0, 1100.0)
    x = f.level(np.array([0.0, 100.0, 600.0, 1100.0]))
    assert x[0] == 0.0 and x[1] == 0.0 and 0.0 < x[2] < x[3] < 0.03
    assert x[2] > 0.5 * x[3]  # concave: more than half of the end level at mid-way


def _pair(effects, duration=360.0, seed=11):
    kw = dict(rate_hz=10.0, noise=False, pre_s=60.0)
    a = VariantPlant(Variant.draw(seed), "steady", duration, seed, (), **kw).run()
    b = VariantPlant(Variant.draw(seed), "steady", duration, seed, effects, **kw).run()
    return a, b


def test_sensor_effects_start_mid_bag():
    t7 = make_effect("t7_bias", 0.01, 180.0, 360.0)
    p3 = make_effect("p3_drift", 0.02, 180.0, 360.0)
    a, b = _pair([t7, p3])  # two effects at once
    t = a.measurements.to_seconds() - a.measurements.to_seconds()[0]
    before, after = t < 170.0, t > 300.0
    # reading / gas temperature, effect run against the clean run
    rT = (b.measurements.column("T7") / b.true.column("T7")) / \
        (a.measurements.column("T7") / a.true.column("T7")) - 1.0
    rP = (b.measurements.column("P3") / b.true.column("P3")) / \
        (a.measurements.column("P3") / a.true.column("P3")) - 1.0
    assert np.max(np.abs(rT[before])) < 1e-3 and np.max(np.abs(rP[before])) < 2e-4
    # T7 bias: the electronics read 1 % high against the gas ...
    assert np.median(rT[after]) == pytest.approx(0.01, abs=0.001)
    # ... and the exhaust-temperature loop, which reads them, holds the reading at its set
    # point: the vanes open and the gas runs ~1 % cooler (as on a real unit)
    assert np.median(b.true.column("T7")[after] / a.true.column("T7")[after]) < 0.995
    assert np.median(b.true.column("IGV")[after] - a.true.column("IGV")[after]) > 0.0
    # P3 drift 2 %/h from 180 s: at t s the reading is 0.02 (t - 180)/3600 high against
    # the gas (measured within 7.6e-5: the 100 Pa quantum is 8e-5 of P3, plus the lag)
    exp = 0.02 * (t[after] - 180.0) / 3600.0
    assert np.max(np.abs(rP[after] - exp)) < 1.5e-4


def test_tc_lag_and_p3_oscillation():
    lagd = make_effect("tc_lag", 8.0, 0.0, 300.0)
    osc = make_effect("p3_oscillation", 0.005, 60.0, 300.0, seed=3)
    assert 0.02 <= osc.freq_hz <= 0.1
    kw = dict(noise=False, pre_s=30.0)
    a = VariantPlant(Variant.draw(8), "load_steps", 300.0, 8, (), **kw).run()
    b = VariantPlant(Variant.draw(8), "load_steps", 300.0, 8, [lagd, osc], **kw).run()
    # the extra lag slows the reading against the gas on the steps
    da = np.abs(a.measurements.column("T7") - a.true.column("T7"))
    db = np.abs(b.measurements.column("T7") - b.true.column("T7"))
    assert np.max(db) > 1.5 * np.max(da)
    # P3: reading / gas oscillates by +/- 0.5 %, zero mean over whole periods
    r = (b.measurements.column("P3") / b.true.column("P3")) / \
        (a.measurements.column("P3") / a.true.column("P3")) - 1.0
    t = b.inputs.to_seconds() - b.inputs.to_seconds()[0]
    on = t >= 60.0
    assert np.max(np.abs(r[~on])) < 2e-4
    assert 0.0045 < np.max(r[on]) < 0.0055 and -0.0055 < np.min(r[on]) < -0.0045
    n_per = int(np.floor((t[-1] - 60.0) * osc.freq_hz))
    whole = on & (t < 60.0 + n_per / osc.freq_hz)
    assert abs(np.mean(r[whole])) < 3e-4


def test_fouling_in_closed_loop_at_fixed_load():
    a, b = _pair([make_effect("compressor_fouling", 0.03, 60.0, 360.0)])
    late = slice(-600, None)
    ca, cb = a.true.column, b.true.column
    # the load controller holds the power: more fuel for the same Ngen; the exhaust-
    # temperature loop opens the vanes against the hotter exhaust
    assert np.mean(cb("Ngen")[late]) == pytest.approx(np.mean(ca("Ngen")[late]), rel=3e-3)
    assert np.mean(cb("Wf")[late]) > np.mean(ca("Wf")[late])
    assert np.mean(cb("IGV")[late]) > np.mean(ca("IGV")[late])
    # at the fouled run's own boundary conditions the clean machine passes more air at a
    # higher P3 and a cooler exhaust: the map itself has changed
    e = VariantEngine(Variant.draw(11))
    k = len(b.true) - 1
    x = {n: float(cb(n)[k]) for n in ("T0", "P0", "humidity", "Wf", "IGV", "n", "Q_turb",
                                       "Q_exh")}
    clean = e.solve(x["T0"], x["P0"], x["humidity"], x["Wf"], x["IGV"],
                    x["n"] * 30.0 / math.pi, x["Q_turb"], x["Q_exh"])
    assert cb("W2")[k] < clean.W2 * 0.985 and cb("P3")[k] < clean.P3
    assert cb("T7")[k] > clean.T7


def test_effect_registry_and_bad_input():
    assert set(EFFECTS) == {"compressor_fouling", "inlet_filter_dp", "turbine_erosion",
                            "exhaust_back_pressure", "t7_bias", "p3_drift", "fuel_lhv_drift",
                            "igv_offset", "tc_lag", "combustor_dp", "compressor_seal_wear",
                            "p3_oscillation"}
    out = {n for n, d in EFFECTS.items() if not d.in_library}
    assert out == {"combustor_dp", "compressor_seal_wear", "p3_oscillation"}
    with pytest.raises(InputError):
        make_effect("nosuch", 1.0, 0.0, 100.0)
    with pytest.raises(InputError):
        make_effect("compressor_fouling", -0.01, 0.0, 100.0)
    with pytest.raises(InputError):
        make_effect("compressor_fouling", 0.01, 200.0, 100.0)


# --- instruments --------------------------------------------------------------------------
def test_rake_reading_lags_the_gas_on_a_load_step():
    run = VariantPlant(Variant.draw(8), "load_steps", 300.0, seed=8, noise=False).run()
    gas = run.true.column("T7")
    rd = run.measurements.column("T7")
    dg = np.diff(gas)
    k = int(np.argmax(np.abs(dg)))  # the steepest gas-temperature change
    # a first-order lag of several seconds: the reading has moved less than the gas 1 s on
    assert abs(rd[k + 10] - rd[k]) < 0.7 * abs(gas[k + 10] - gas[k])


# --- the command: bag format, truth kept apart, reproducible -------------------------------
def test_make_variant_bag_truth_apart_and_reproducible(tmp_path, capsys):
    from gt_twin.bagio import read_plant_series
    from gt_twin.cli import main

    outs = []
    for k in range(2):
        out = tmp_path / f"bag{k}"
        argv = ["make-variant-bag", "--seed", "5", "--profile", "load_ramp", "--effect",
                "compressor_fouling,t7_bias", "--magnitude", "0.03,0.01", "--start-s", "60,120",
                "--duration", "240", "--namespace", "unit1", "--out", str(out), "--truth",
                str(tmp_path / f"truth{k}.json"), "--instrumented", "--json"]
        assert main(argv) == 0
        res = json.loads(capsys.readouterr().out)
        outs.append(out)
    truth = json.loads((tmp_path / "truth0.json").read_text())
    assert truth["library_effects"] == ["compressor_fouling", "sensor_bias"]
    assert truth["in_library"] is True
    assert truth["effects"][1]["library_options"] == {"channel": "T7", "kind": "bias"}
    assert res["samples"] == 2401 and res["topics"] == ["/unit1/plant/inputs",
                                                        "/unit1/plant/measurements"]
    i0, m0, _ = read_plant_series(outs[0])
    i1, m1, _ = read_plant_series(outs[1])
    assert i0.names == ("T0", "P0", "Wf", "Ngen", "IGV", "humidity", "dP_filter", "P_back")
    assert m0.names == ("T3", "P3", "T7", "P7", "n")
    assert np.all(np.diff(i0.stamps_ns) == 100_000_000)  # 10 Hz
    assert np.array_equal(i0.values, i1.values) and np.array_equal(m0.values, m1.values)
    # the truth never appears in the bag: names, metadata, every byte of every file
    words = [b"fouling", b"t7_bias", b"sensor_bias", b"compressor", b"bias", b"effect",
             b"truth", b"variant", b"0.03"]
    for f in outs[0].rglob("*"):
        data = f.read_bytes().lower()
        for w in words:
            assert w not in data, (f.name, w)
        assert not any(w.decode() in f.name for w in words)


def test_cli_errors_are_one_line(tmp_path, capsys):
    from gt_twin.cli import main

    for argv in (["make-variant-bag", "--effect", "nosuch", "--json"],
                 ["make-variant-bag", "--magnitude", "0.1", "--json"],
                 ["make-variant-bag", "--effect", "t7_bias", "--magnitude", "nan", "--json"],
                 ["make-variant-bag", "--duration", "0", "--json"]):
        rc = main([*argv, "--out", str(tmp_path / "x")])
        out = capsys.readouterr()
        assert rc == 2
        assert json.loads(out.out)["error"]
        assert len(out.err.strip().splitlines()) == 1 and "Traceback" not in out.err


def test_base_load_limits_the_exhaust_temperature():
    # a hot day with set points above the unit's capability: the temperature limit holds T7
    v = Variant.draw(3)
    run = VariantPlant(v, "steady", 240.0, seed=3, noise=False, pre_s=120.0).run()
    e = VariantEngine(v)
    lim = TABLE7["T7"] + v.t7_set_offset + v.t7_limit_margin
    p = e.steady_wf_for_t7(310.0, 101e3, 0.01, lim, IGV_MAX)
    assert abs(p.T7 - lim) < 1e-3
    assert p.Ngen < 120e6
    assert np.max(run.measurements.column("T7")) < lim + 3.0


def test_recording_rate_samples_the_same_plant():
    # 1 Hz records every tenth control period of the same 10 Hz closed loop
    kw = dict(noise=False, pre_s=30.0)
    a = VariantPlant(Variant.draw(6), "load_steps", 120.0, 6, rate_hz=10.0, **kw).run()
    b = VariantPlant(Variant.draw(6), "load_steps", 120.0, 6, rate_hz=1.0, **kw).run()
    assert len(b.inputs) == 121 and np.all(np.diff(b.inputs.stamps_ns) == 1_000_000_000)
    assert np.array_equal(b.true.values, a.true.values[::10])
    assert np.array_equal(b.inputs.stamps_ns, a.inputs.stamps_ns[::10])
    with pytest.raises(InputError):
        VariantPlant(Variant.draw(6), "steady", 10.0, 6, rate_hz=3.0)


def test_counterfactual_signature_is_zero_before_the_effect():
    from gt_twin.variant import counterfactual

    eff = make_effect("inlet_filter_dp", 1000.0, 100.0, 240.0)
    cf = counterfactual(Variant.draw(9), "load_ramp", 240.0, 9, [eff], pre_s=30.0)
    t = cf.clean.inputs.to_seconds() - cf.clean.inputs.to_seconds()[0]
    # same seed: same ambient, load, grid and instrument noise -> identical before t_s
    for c, s in cf.signature.items():
        assert np.all(s[t < 100.0] == 0.0), c
    late = t > 200.0
    # filter loss: lower P3; on load control more fuel for the same power, while the
    # exhaust-temperature limit caps the fuel (the end of this short bag's fast ramp) less
    # fuel and less power
    assert np.mean(cf.signature["P3"][late]) < -0.002
    wf, ng = np.mean(cf.signature["Wf"][late]), np.mean(cf.signature["Ngen"][late])
    assert wf > 0.001 or (wf < 0.0 and ng < -0.002), (wf, ng)
    assert cf.summary()["P3"]["max_abs"] > 0.002


def test_fouling_ratios_are_drawn_and_leave_the_other_draws_alone():
    """foul_eta_ratio / foul_pr_ratio come from their own stream: seed 7's map_a and rake
    size are the values drawn before they were added (commit 47a81ba: 2.798146915738284,
    12), and the ratios lie in their stated ranges and differ between units."""
    a, b = Variant.draw(7), Variant.draw(8)
    assert a.map_a == 2.798146915738284 and a.rake_n == 12
    assert a.off_Ngen == pytest.approx(9.291686131072431e-05, rel=1e-12)
    for v in (a, b):
        assert 0.3 <= v.foul_eta_ratio <= 1.0 and 0.3 <= v.foul_pr_ratio <= 0.9
    assert a.foul_eta_ratio != b.foul_eta_ratio
    assert Variant.nominal().foul_eta_ratio == 0.7 and Variant.nominal().foul_pr_ratio == 0.6


def test_fouling_ratio_of_the_unit_acts_on_the_plant(nominal):
    """A unit whose fouling costs more efficiency per flow loss runs hotter and burns more
    fuel at the same load; without fouling both units are the same."""
    from dataclasses import replace

    hi = VariantEngine(replace(Variant.nominal(), foul_eta_ratio=1.0))
    lo = VariantEngine(replace(Variant.nominal(), foul_eta_ratio=0.3))
    assert abs(_load_point(hi).T7 - _load_point(lo).T7) < 1e-9
    fh, fl = _load_point(hi, Mods(foul_dW=0.03)), _load_point(lo, Mods(foul_dW=0.03))
    assert fh.T7 > fl.T7 + 1.0 and fh.Wf > fl.Wf
