"""The gap analysis on the UCI data: calibrate on 2011-2013, diagnose 2014-2015.

1. The twin is re-designed from the training years' base-load medians
   (:func:`gt_twin.gap.uci.design_engine`).
2. The part-load structure of this unit is not that of the PG9171E's generic maps: the IGV
   flow and pressure-rise coefficients, the turbine's efficiency fall-off and the scale
   between the controller's TIT (a calculated value) and the model's T41 below the firing
   limit are fitted on the training years (:data:`OFF_DESIGN`). This is the "fitted twin",
   the null model.
3. Candidate effects, each driven by what the data records, are fitted on the training years
   and scored on the held-out years (residual RMS of CDP, TAT, TEY, shrinkage, BIC with the
   hour-to-hour residual variation as the noise level):
   - ``inlet_filter_dp``: the intake loss follows the recorded filter dP (AFDP) with gain k;
   - ``ambient_humidity``: the air carries the recorded humidity (AH -> kg/kg) with gain k;
   - ``exhaust_back_pressure``: the exhaust area per row makes the twin's back-pressure the
     recorded GTEP (to first order), gain k;
   - ``compressor_degradation``: compressor flow capacity and efficiency fall (2:1) linearly
     in fired hours (rows), level a and rate b per 1000 h;
   - ``turbine_degradation``: turbine efficiency falls linearly in fired hours.
4. A combined model by forward selection (the best candidate, then the next one that lowers
   the held-out BIC further, all parameters refitted together).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from gt_twin.gap import uci as U
from gt_twin.model import layout as L

Builder = Callable[[np.ndarray, U.UciData, dict], U.Variation]


@dataclass(frozen=True)
class UciCandidate:
    name: str
    params: tuple[str, ...]
    x0: tuple[float, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    build: Builder
    doc: str
    reads: tuple[str, ...] = ()  # data columns the candidate is driven by


def _filter(x, D, ref):
    T0, P0, _ = U.ambient_si(D)
    d = (D["AFDP"] - ref["AFDP"]) * 100.0
    return U.Variation(sigma0=1.0 - x[0] * d / (ref["sigma0"] * P0))


def _humidity(x, D, ref):
    h = U.humidity_row(D)
    return U.Variation(humidity=ref["humidity"] + x[0] * (h - ref["humidity"]))


def _back(x, D, ref):
    dp_model = np.maximum(ref["dp_model"][ref["index"](D)], 100.0)
    dp_meas = np.maximum(D["GTEP"] * 100.0, 100.0)
    return U.Variation(a7=(dp_model / dp_meas) ** (0.5 * x[0]))


def _comp(x, D, ref):
    d = x[0] + x[1] * U.fired_kh(D)
    return U.Variation(p={L.P_CM_SF_W: 1.0 - d, L.P_CM_SF_ETA: 1.0 - 0.5 * d})


def _turb(x, D, ref):
    d = x[0] + x[1] * U.fired_kh(D)
    return U.Variation(p={L.P_TM_SF_ETA: 1.0 - d})


CANDIDATES: tuple[UciCandidate, ...] = (
    UciCandidate("inlet_filter_dp", ("gain",), (1.0,), (-5.0,), (10.0,), _filter,
                 "intake loss = recorded AFDP x gain (1 = physical)", ("AFDP",)),
    UciCandidate("ambient_humidity", ("gain",), (1.0,), (-3.0,), (5.0,), _humidity,
                 "air humidity = recorded AH x gain (1 = physical)"),
    UciCandidate("exhaust_back_pressure", ("gain",), (1.0,), (-3.0,), (5.0,), _back,
                 "back-pressure = recorded GTEP x gain (1 = physical)", ("GTEP",)),
    UciCandidate("compressor_degradation", ("level", "per_1000h"), (0.0, 0.0),
                 (-0.1, -0.02), (0.1, 0.02), _comp,
                 "compressor flow and efficiency (2:1) lower by level + rate x fired kh"),
    UciCandidate("turbine_degradation", ("level", "per_1000h"), (0.0, 0.0),
                 (-0.1, -0.02), (0.1, 0.02), _turb,
                 "turbine efficiency lower by level + rate x fired kh"),
)


def _offdesign(x, D, ref):
    return U.Variation(p={L.P_IGV_KW: x[0], L.P_IGV_KP: x[1], L.P_TM_ANU: x[2]},
                       tit_scale=x[3])


OFF_DESIGN = UciCandidate(
    "off_design", ("igv_kW_mult", "igv_kP_mult", "turbine_a_nu_mult", "tit_scale"),
    (1.0, 1.0, 1.0, 1.0), (0.2, 0.2, 0.0, 0.3), (4.0, 4.0, 6.0, 2.0), _offdesign,
    "part-load structure of this unit: IGV flow and pressure-rise authority, turbine "
    "efficiency fall-off with blade-speed ratio, and the scale between the controller's TIT "
    "and the model's T41 below the firing limit")


@dataclass
class Model:
    """A set of candidates with their fitted parameters on top of the calibration."""

    parts: tuple[UciCandidate, ...]
    x: np.ndarray

    @property
    def k(self) -> int:
        return int(self.x.size)

    def variation(self, D: U.UciData, ref: dict, base: U.Variation) -> U.Variation:
        var = base
        i = 0
        for c in self.parts:
            n = len(c.params)
            var = var.combine(c.build(self.x[i:i + n], D, ref))
            i += n
        return var

    def params(self) -> dict[str, dict[str, float]]:
        out = {}
        i = 0
        for c in self.parts:
            out[c.name] = {p: float(v) for p, v in zip(c.params, self.x[i:i + len(c.params)],
                                                       strict=True)}
            i += len(c.params)
        return out


def fit(parts: tuple[UciCandidate, ...], des: U.Design, D: U.UciData, Ym: np.ndarray,
        sig: np.ndarray, ref: dict, base: U.Variation, x0: np.ndarray | None = None
        ) -> tuple[Model, int]:
    """Least-squares fit of the parts' parameters on rows D (measured Ym, noise sig)."""
    lo = np.concatenate([c.lo for c in parts])
    hi = np.concatenate([c.hi for c in parts])
    x0 = np.concatenate([c.x0 for c in parts]) if x0 is None else x0
    nfev = 0

    def fun(x: np.ndarray) -> np.ndarray:
        nonlocal nfev
        nfev += 1
        Ys, _ = U.simulate(des, D, Model(parts, x).variation(D, ref, base))
        r = U.residuals(Ym, Ys) / sig
        return np.where(np.isfinite(r), r, 10.0).ravel()

    scale = np.maximum(np.abs(hi - lo) / 20.0, 1e-6)
    res = least_squares(fun, np.clip(x0, lo, hi), bounds=(lo, hi), x_scale=scale,
                        diff_step=1e-3, max_nfev=12, xtol=1e-6, ftol=1e-8)
    return Model(parts, res.x), nfev


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def evaluate(R0: np.ndarray, R: np.ndarray, sig: np.ndarray, test: np.ndarray, k: int
             ) -> dict:
    """Held-out RMS per channel before / after, shrinkage, BIC (noise sig per channel)."""
    n = int(test.sum()) * R.shape[1]

    def ssq(X: np.ndarray) -> float:  # unsolved rows cost as in the fit (10 noise levels)
        z = X[test] / sig
        return float(np.sum(np.where(np.isfinite(z), z, 10.0) ** 2))

    ss, ss0 = ssq(R), ssq(R0)
    ch = {}
    for j, c in enumerate(U.CHANNELS):
        b, a = _rms(R0[test, j]), _rms(R[test, j])
        ch[c] = {"rms_before": b, "rms_after": a, "shrinkage": 1.0 - a / b if b > 0 else None,
                 "mean_before": float(np.nanmean(R0[test, j])),
                 "mean_after": float(np.nanmean(R[test, j]))}
    tot_b = math.sqrt(sum(v["rms_before"] ** 2 / s ** 2 for v, s in zip(ch.values(), sig,
                                                                          strict=True)))
    tot_a = math.sqrt(sum(v["rms_after"] ** 2 / s ** 2 for v, s in zip(ch.values(), sig,
                                                                         strict=True)))
    return {"per_channel": ch, "shrinkage": 1.0 - tot_a / tot_b if tot_b > 0 else None,
            "unsolved_rows": int((~np.all(np.isfinite(R[test]), axis=1)).sum()),
            "bic": ss + k * math.log(max(n, 2)), "dbic": ss - ss0 + k * math.log(max(n, 2))}


def yearly(D: U.UciData, R: np.ndarray) -> dict[int, dict[str, float]]:
    out = {}
    for y in sorted(set(D.year.tolist())):
        m = D.year == y
        out[int(y)] = {c: float(np.nanmean(R[m, j])) for j, c in enumerate(U.CHANNELS)} | {
            "rows": int(m.sum())}
    return out


LOAD_BANDS_MW = (100.0, 120.0, 140.0, 160.0, 200.0)
AT_BANDS_C = (-10.0, 10.0, 20.0, 30.0, 40.0)


def bands(D: U.UciData, R: np.ndarray, sel: np.ndarray) -> dict[str, list[dict]]:
    """Mean residual per load band (TEY, MW) and ambient-temperature band (AT, degC)."""
    out: dict[str, list[dict]] = {"load_MW": [], "AT_degC": []}
    for key, col, edges in (("load_MW", "TEY", LOAD_BANDS_MW), ("AT_degC", "AT", AT_BANDS_C)):
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            m = sel & (D[col] >= a) & (D[col] < b)
            if m.sum() < 50:
                continue
            out[key].append({"band": [a, b], "rows": int(m.sum()),
                             **{c: float(np.nanmean(R[m, j])) for j, c in
                                enumerate(U.CHANNELS)}})
    return out


STEP_ROWS = 1000  # rows (hours) each side of the train / test boundary for the step


def drift(D: U.UciData, R: np.ndarray, train: np.ndarray, test: np.ndarray) -> dict:
    """Step of the mean residual at the 2013/2014 boundary and the trends per 1000 h."""
    itr, ite = np.flatnonzero(train), np.flatnonzero(test)
    out: dict[str, dict] = {"step": {}, "trend_train_per_kh": {}, "trend_test_per_kh": {}}
    for j, c in enumerate(U.CHANNELS):
        a = np.nanmean(R[itr[-STEP_ROWS:], j])
        b = np.nanmean(R[ite[:STEP_ROWS], j])
        out["step"][c] = float(b - a)
        for key, idx in (("trend_train_per_kh", itr), ("trend_test_per_kh", ite)):
            x, y = D.hours[idx] / 1000.0, R[idx, j]
            ok = np.isfinite(y)
            out[key][c] = float(np.polyfit(x[ok], y[ok], 1)[0]) if ok.sum() > 10 else None
    return out


@dataclass
class Calibrated:
    """The fitted twin (null model) of the UCI unit and the data it was made from."""

    D: U.UciData
    des: U.Design
    cal: Model
    base: U.Variation
    Ym: np.ndarray
    ref: dict
    R_design: np.ndarray
    hidden: dict[str, np.ndarray]  # withheld columns, read only after the diagnosis
    nfev: int


def calibrated(data_dir=None, withhold: tuple[str, ...] = (), say=None) -> Calibrated:
    """Load, re-design the twin on 2011-2013 and fit its off-design structure there.

    ``withhold``: data columns (AFDP, GTEP) the analysis must not read: they are replaced by
    NaN (any use would show as failed rows) and the design uses
    :data:`gt_twin.gap.uci.ASSUMED` for them; the originals are kept in ``hidden``."""
    say = say or (lambda s: None)
    D = U.load(data_dir)
    hidden = {c: D.cols[c] for c in withhold}
    for c in withhold:
        D.cols[c] = np.full(len(D), np.nan)
    train = np.isin(D.year, U.TRAIN_YEARS)
    des = U.design_engine(D.subset(train), withhold)
    say("uci: design point " + "; ".join(des.notes))
    Ym = U.measured_si(D)
    Ys_design, _ = U.simulate(des, D)
    R_design = U.residuals(Ym, Ys_design)
    sig_design = U.noise_levels(R_design[train])
    ref = {"AFDP": des.reference["AFDP"], "sigma0": float(des.engine.p[L.P_SIGMA0]),
           "humidity": float(des.engine.gas.humidity)}
    cal_rows = np.flatnonzero(train)[::2 * U.FIT_EVERY]
    cal, nf = fit((OFF_DESIGN,), des, D.subset(cal_rows), Ym[cal_rows], sig_design, ref,
                  U.Variation())
    base = cal.variation(D, ref, U.Variation())
    say(f"uci: off-design calibration {cal.params()['off_design']} ({nf} evaluations)")
    return Calibrated(D, des, cal, base, Ym, ref, R_design, hidden, nf)


def analyse(data_dir=None, progress=None, withhold: tuple[str, ...] = ()) -> dict:
    """The whole UCI analysis (see the module docstring); JSON-ready, plus series.

    ``withhold``: data columns (AFDP, GTEP) the analysis must not read (:func:`calibrated`);
    candidates driven by them are left out."""
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    C = calibrated(data_dir, withhold, say)
    D, des, cal, base, Ym, ref, R_design = C.D, C.des, C.cal, C.base, C.Ym, C.ref, C.R_design
    train = np.isin(D.year, U.TRAIN_YEARS)
    test = np.isin(D.year, U.TEST_YEARS)
    cands = [c for c in CANDIDATES if not set(c.reads) & set(withhold)]
    fit_rows = np.flatnonzero(train)[::U.FIT_EVERY]
    Dfit = D.subset(fit_rows)
    Yfit = Ym[fit_rows]
    Ys0, st0 = U.simulate(des, D, base)
    R0 = U.residuals(Ym, Ys0)
    sig = U.noise_levels(R0[train])
    # per-row references for the back-pressure candidate: the fitted twin's own dP
    T0, P0, _ = U.ambient_si(D)
    dp_model = Ys0[:, 3] - P0
    ref["dp_model"] = dp_model
    ref["index"] = lambda Dx: np.searchsorted(D.hours, Dx.hours)
    base_fit = cal.variation(Dfit, ref, U.Variation())
    results = []
    for c in cands:
        m, nf = fit((c,), des, Dfit, Yfit, sig, ref, base_fit)
        Ys, _ = U.simulate(des, D, m.variation(D, ref, base))
        R = U.residuals(Ym, Ys)
        ev = evaluate(R0, R, sig, test, m.k)
        results.append({"effect": c.name, "doc": c.doc, "params": m.params()[c.name],
                        "evaluations": nf, **ev, "model": m, "R": R})
        say(f"uci: {c.name}: {m.params()[c.name]}, held-out shrinkage "
            f"{ev['shrinkage']:.1%}, dBIC {ev['dbic']:.0f}")
    results.sort(key=lambda r: r["bic"])
    chosen = [results[0]] if results and results[0]["dbic"] < 0 else []
    combo = chosen[0] if chosen else None
    for r in results[1:]:
        if combo is None:
            break
        parts = combo["model"].parts + r["model"].parts
        x0 = np.concatenate([combo["model"].x, r["model"].x])
        m, nf = fit(parts, des, Dfit, Yfit, sig, ref, base_fit, x0)
        Ys, _ = U.simulate(des, D, m.variation(D, ref, base))
        R = U.residuals(Ym, Ys)
        ev = evaluate(R0, R, sig, test, m.k)
        say(f"uci: + {r['effect']}: held-out shrinkage {ev['shrinkage']:.1%}, "
            f"dBIC {ev['dbic']:.0f}")
        if ev["bic"] < combo["bic"]:
            combo = {"effect": " + ".join(p.name for p in parts), "params": m.params(),
                     "evaluations": nf, **ev, "model": m, "R": R}
    out = {
        "data": {"files": D.files, "rows": len(D), "withheld_columns": list(withhold),
                 "train_years": list(U.TRAIN_YEARS),
                 "test_years": list(U.TEST_YEARS), "train_rows": int(train.sum()),
                 "test_rows": int(test.sum())},
        "design": {"reference": des.reference, "config_design": des.design,
                   "t7_set_K": des.t7_set, "notes": des.notes,
                   "eta_turbine": des.engine.design_solution["etaG"]},
        "calibration": {"off_design": cal.params()["off_design"], "doc": OFF_DESIGN.doc,
                        "evaluations": C.nfev,
                        "design_twin_yearly": yearly(D, R_design),
                        "igv_stop_rows": int((st0 == 1).sum()),
                        "failed_rows": int((st0 == 2).sum())},
        "noise": dict(zip(U.CHANNELS, sig.tolist(), strict=True)),
        "baseline_yearly": yearly(D, R0),
        "ranking": [{k: v for k, v in r.items() if k not in ("model", "R")} for r in results],
        "combined": None if combo is None else
        {k: v for k, v in combo.items() if k not in ("model", "R")},
        "combined_yearly": None if combo is None else yearly(D, combo["R"]),
        "drift": drift(D, R0, train, test),
        "where": {"baseline_test": bands(D, R0, test), "baseline_train": bands(D, R0, train),
                  "combined_test": bands(D, combo["R"] if combo else R0, test)},
        "wall_s": time.perf_counter() - t0,
    }
    out["series"] = {"R0": R0, "R_best": combo["R"] if combo else R0, "year": D.year,
                     "hours": D.hours, "TEY": D["TEY"],
                     "state": {"D": D, "des": des, "base": base, "Ym": Ym,
                               "hidden": C.hidden}}
    return out
