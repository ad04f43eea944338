"""Events in time on the UCI plant data: when did the unit change, and what changed.

1. **Residuals relative to a reference.** The fitted twin of :func:`gt_twin.gap.uci_fit.analyse`
   (re-designed, off-design calibrated on 2011-2013) is run on every row with the recorded
   humidity (AH) as an input. Its remaining model-form error is learned on the reference
   window (:data:`REF_YEARS`) as a function of the operating point
   (:func:`gt_twin.gap.discrepancy.fit_channel`, Bayesian ridge, held-out calibrated;
   features: TIT, TIT^2, AT, AT^2, AT TIT, AH, AP, the base-load flag - the twin's inputs,
   never an output or a withheld column); r = R - delta(x).
2. **Event finder** (:mod:`gt_twin.gap.changepoint`, PELT + BIC on the long-run variance):
   on r jointly (CDP, TAT, TEY) and per channel, minimum segment :data:`MIN_ROWS` rows;
   steps (mean cost) and, separately, changes of slope (piecewise-linear cost, minimum
   segment :data:`SLOPE_MIN_ROWS`; kind ``"slope"`` events beside the ``"step"`` ones).
3. **What changed at each event**: every library effect visible in hourly means, as a step
   of its parameter at the event, linearised per row (the twin run with a unit step:
   J_k(t), fraction per unit), fitted to the step of the mean residual across the event
   (windows of up to :data:`WINDOW` rows inside the adjacent segments), weighted by the
   step's variance (long-run noise + the discrepancy's prediction error between the two
   windows' operating points). Ranked by chi^2; confidence = the Akaike weight.
   Verdict: ``model_form`` when the step is within that variance (chi^2 tail > ALPHA: an
   operating-point change the reference-relative model cannot tell from the twin's own
   error), the best effect when it removes >= SHRINK_MIN of the step (noise-weighted), is
   not at its plausible bound and leaves a chi^2 within the noise, else ``unexplained``;
   then excursion pairs (:func:`excursions`) of two different effects become
   ``model_form``. A slope event is fitted the same way with each effect as a ramp of its
   parameter from the change on (:func:`fit_slope`, bounds :data:`PLAUSIBLE_RATE`).
4. **Gaps** in the record (outages, restarts: the hours below 100 MWh were removed) are rows
   where an ambient channel jumps from the previous row by more than :data:`GAP_Z` robust
   sd of its hour-to-hour change; events within :data:`MATCH_ROWS` of one are marked.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from gt_twin.gap import changepoint as CP
from gt_twin.gap import discrepancy as DZ
from gt_twin.gap import uci as U
from gt_twin.gap.stats import chi2_sf, robust_std
from gt_twin.model import layout as L

REF_YEARS = (2011, 2012, 2013)  # the reference window (the calibration years)
REF_BLOCK = 24  # rows, block means the discrepancy is fitted on
MIN_ROWS = 48  # rows (hours), shortest segment between change points
WINDOW = 336  # rows each side of an event for its step fit (two weeks of hours)
LOCAL_ROWS = 48  # rows each side of a witness step for its local size
MATCH_ROWS = 48  # rows, time tolerance of a match with the withheld channel's steps
GAP_Z = 8.0  # robust sd of the hour-to-hour ambient change that marks a gap
SHRINK_MIN = 0.5  # noise-weighted share of the step the named effect must remove
ALPHA = 0.01  # chi^2 tail: step within noise (model_form) / remainder within noise
FILTER_CHANGE_MBAR = 1.0  # an AFDP drop at least this large is a filter change
REFERENCE_STEPS_PCT = (0.5, 1.0, 2.0, 4.0)  # power-meter steps for the finder's power
SLOPE_MIN_ROWS = 720  # rows (a month of fired hours), shortest segment of the slope search
N_INJECT = 20  # event-free positions per injected step (detectability)
SLOPE_RATES_PCT = (2.0, 5.0, 10.0, 20.0)  # power-meter drifts injected, % per year of rows
SLOPE_HALF = 4000  # rows each side of an injected drift's start (the window searched)
SLOPE_MATCH = 2000  # rows: a slope change this close to the injected start is a detection
N_SLOPE_INJECT = 10  # positions per injected drift
INJECT_HALF = 500  # rows each side of an injection position (the window segmented)

# The library's effects (gt_twin.plant.effects) as steps visible in hourly means, plus the
# two controller set points a control change moves. Unit step per effect.
STEP_EFFECTS = {
    "inlet_filter_dp": ("intake", "mbar", "filter pressure drop +1 mbar"),
    "compressor_fouling": ("compressor", "%", "compressor flow -1 %, efficiency -0.5 %"),
    "turbine_erosion": ("turbine", "%", "turbine efficiency -1 %"),
    "exhaust_back_pressure": ("exhaust", "mbar", "exhaust back-pressure +1 mbar"),
    "ambient_humidity": ("ambient sensor", "g/kg", "air humidity +1 g/kg over the recorded"),
    "firing_temperature": ("combustor / firing-temperature control", "K",
                           "firing temperature +1 K at the same controller TIT"),
    "t7_setpoint": ("exhaust-temperature control", "K", "exhaust set point +1 K"),
    "sensor_bias[CDP]": ("sensor", "%", "CDP reads +1 %"),
    "sensor_bias[TAT]": ("sensor", "%", "TAT reads +1 %"),
    "sensor_bias[TEY]": ("sensor", "%", "power meter reads +1 %"),
}
# plausible step sizes (|value| in the effect's unit): a fit beyond is not named
PLAUSIBLE = {"inlet_filter_dp": 5.0, "compressor_fouling": 5.0, "turbine_erosion": 5.0,
             "exhaust_back_pressure": 20.0, "ambient_humidity": 5.0,
             "firing_temperature": 20.0, "t7_setpoint": 10.0, "sensor_bias[CDP]": 3.0,
             "sensor_bias[TAT]": 3.0, "sensor_bias[TEY]": 3.0}
# plausible rates of change per 1000 rows (fired hours) of a parameter that drifts (the
# slope events' fits; assumptions: filter loading and fouling a few units per 1000 h at
# most, set points and sensors drifting a fraction of their step bounds)
PLAUSIBLE_RATE = {"inlet_filter_dp": 2.0, "compressor_fouling": 2.0, "turbine_erosion": 1.0,
                  "exhaust_back_pressure": 5.0, "ambient_humidity": 1.0,
                  "firing_temperature": 5.0, "t7_setpoint": 3.0, "sensor_bias[CDP]": 1.0,
                  "sensor_bias[TAT]": 1.0, "sensor_bias[TEY]": 1.0}
NOT_OBSERVABLE = {
    "fuel_lhv_drift": "no fuel flow: at the controller's TIT a heating-value change moves only "
                      "the fuel flow",
    "igv_offset": "no IGV angle: the exhaust-temperature loop absorbs it at part load",
    "tc_lag": "dynamic, averaged out in hourly means",
    "heat_soakage": "dynamic, averaged out in hourly means",
    "wrong_J": "dynamic (rotor inertia), averaged out in hourly means",
    "wrong_V4": "dynamic (volume), averaged out in hourly means",
}
# the step effect a withheld channel's own change is named as
WITHHELD_EFFECT = {"AFDP": "inlet_filter_dp", "GTEP": "exhaust_back_pressure"}
WITHHELD_NAME = {v: k for k, v in U.WITHHOLD.items()}


# ---------------------------------------------------------------------- twin pieces
def features(D: U.UciData) -> np.ndarray:
    """Operating-point features of the discrepancy model (the twin's inputs only)."""
    tit = (D["TIT"] - 1050.0) / 50.0
    at = (D["AT"] - 15.0) / 10.0
    return np.column_stack([tit, tit * tit, at, at * at, at * tit, (D["AH"] - 75.0) / 20.0,
                            (D["AP"] - 1013.0) / 10.0,
                            (D["TIT"] >= U.BASE_LOAD_TIT).astype(float)])


@dataclass
class Reference:
    mu: np.ndarray
    sd: np.ndarray
    models: list[DZ.ChannelModel]

    def z(self, X: np.ndarray) -> np.ndarray:
        return (X - self.mu) / self.sd

    def predict(self, X: np.ndarray) -> np.ndarray:
        Z = self.z(X)
        return np.column_stack([m.fit.mean(Z) for m in self.models])

    def step_var(self, xb: np.ndarray, xa: np.ndarray) -> np.ndarray:
        """Calibrated variance of delta(mean xa) - delta(mean xb) per channel."""
        dz = np.concatenate([[0.0], (xa - xb) / self.sd])
        return np.array([m.c2 * m.fit.s2 * float(dz @ m.fit.A_inv @ dz) for m in self.models])


def learn_reference(X: np.ndarray, R: np.ndarray, rows: np.ndarray) -> Reference:
    """The discrepancy per channel on block means (:data:`REF_BLOCK` rows) of the reference
    rows (4 contiguous time folds); hourly rows are too correlated to fit on one by one."""
    use = rows & np.all(np.isfinite(R), axis=1)
    idx = np.flatnonzero(use).astype(float)
    B, _ = DZ.block_means(idx, np.column_stack([X[use], R[use]]), float(REF_BLOCK))
    Xr, Rr = B[:, :X.shape[1]], B[:, X.shape[1]:]
    mu, sd = Xr.mean(axis=0), Xr.std(axis=0)
    sd = np.where(sd < 1e-9, 1.0, sd)
    Z = (Xr - mu) / sd
    k = np.minimum((np.arange(Z.shape[0]) * DZ.FOLDS) // Z.shape[0], DZ.FOLDS - 1)
    folds = [k == j for j in range(DZ.FOLDS)]
    return Reference(mu, sd, [DZ.fit_channel(Z, Rr[:, c], folds) for c in range(R.shape[1])])


def signatures(des: U.Design, D: U.UciData, base: U.Variation, Ym: np.ndarray,
               Ys0: np.ndarray) -> dict[str, np.ndarray]:
    """Residual change per unit step of each :data:`STEP_EFFECTS` effect, per row (n, 3).

    A plant change moves the measured outputs as the twin's outputs move under it, so the
    residual (measured - twin) / measured changes by (Y_k - Y_0) / Y_m."""
    T0, P0, _ = U.ambient_si(D)
    s0 = float(des.engine.p[L.P_SIGMA0])
    dp = np.maximum(Ys0[:, 3] - P0, 100.0)
    h = U.humidity_row(D)
    var = {
        "inlet_filter_dp": U.Variation(sigma0=1.0 - 100.0 / (s0 * P0)),
        "compressor_fouling": U.Variation(p={L.P_CM_SF_W: 0.99, L.P_CM_SF_ETA: 0.995}),
        "turbine_erosion": U.Variation(p={L.P_TM_SF_ETA: 0.99}),
        "exhaust_back_pressure": U.Variation(a7=np.sqrt(dp / (dp + 100.0))),
        "ambient_humidity": U.Variation(humidity=h + 0.001),
        "firing_temperature": U.Variation(tit_offset=1.0),
        "t7_setpoint": U.Variation(t7_offset=1.0),
    }
    out = {}
    for k, v in var.items():
        Ys, _ = U.simulate(des, D, base.combine(v))
        with np.errstate(invalid="ignore", divide="ignore"):
            out[k] = (Ys[:, :3] - Ys0[:, :3]) / Ym
    for j, c in enumerate(U.CHANNELS):
        e = np.zeros((len(D), 3))
        e[:, j] = 0.01
        out[f"sensor_bias[{c}]"] = e
    return out


# ---------------------------------------------------------------------- step fits
def fit_step(r: np.ndarray, J: dict[str, np.ndarray], X: np.ndarray, ref: Reference,
             lr_var: np.ndarray, tau: int, before: tuple[int, int], after: tuple[int, int],
             cap: int = WINDOW) -> dict:
    """Every step effect fitted to the step of r across row ``tau`` (see module doc)."""
    b0, a1 = max(before[0], tau - cap), min(after[1], tau + cap)
    rb, ra = r[b0:tau], r[tau:a1]
    nb = np.maximum(np.sum(np.isfinite(rb), axis=0), 1)
    na = np.maximum(np.sum(np.isfinite(ra), axis=0), 1)
    d = np.nanmean(ra, axis=0) - np.nanmean(rb, axis=0)
    var_noise = lr_var * (1.0 / na + 1.0 / nb)
    var_model = ref.step_var(X[b0:tau].mean(axis=0), X[tau:a1].mean(axis=0))
    S = {k: np.nanmean(Jk[tau:a1], axis=0) for k, Jk in J.items()}
    return {"step": d.tolist(), "step_sd_noise": np.sqrt(var_noise).tolist(),
            "step_sd_model": np.sqrt(var_model).tolist(),
            **rank_effects(d, var_noise, var_model, S, PLAUSIBLE, ""),
            "windows": [[b0, tau], [tau, a1]]}


def rank_effects(d: np.ndarray, var_noise: np.ndarray, var_model: np.ndarray,
                 S: dict[str, np.ndarray], bounds: dict[str, float], per: str) -> dict:
    """Every effect's signature S[k] (residual change per unit) fitted to the change d
    (per channel), weighted by 1 / (var_noise + var_model); ranking, confidence, verdict
    (module doc). ``per``: suffix of the value's unit (e.g. "/1000 rows")."""
    w = 1.0 / (var_noise + var_model)
    chi0 = float(np.sum(d * d * w))
    fits = []
    for k, s in S.items():
        sws = float(np.sum(s * s * w))
        if not np.isfinite(sws) or sws <= 0:
            continue
        th_free = float(np.sum(s * w * d)) / sws
        th = min(max(th_free, -bounds[k]), bounds[k])  # 1-D constrained least squares
        e = d - th * s
        chi = float(np.sum(e * e * w))
        fits.append({"effect": k, "value": th, "se": 1.0 / math.sqrt(sws),
                     "unit": STEP_EFFECTS[k][1] + per, "chi2": chi,
                     "at_plausible_bound": bool(th != th_free),
                     "shrinkage": 1.0 - math.sqrt(chi / chi0) if chi0 > 0 else 0.0})
    fits.sort(key=lambda f: f["chi2"])
    if fits:
        wts = np.exp(-(np.array([f["chi2"] for f in fits]) - fits[0]["chi2"]) / 2.0)
        for f, c in zip(fits, wts / wts.sum(), strict=True):
            f["confidence"] = float(c)
    p_step = chi2_sf(chi0, d.size)
    best = fits[0] if fits else None
    if p_step > ALPHA:
        verdict = "model_form"
    elif best and best["shrinkage"] >= SHRINK_MIN and not best["at_plausible_bound"] \
            and chi2_sf(best["chi2"], d.size - 1) > ALPHA:
        verdict = best["effect"]
    else:
        verdict = "unexplained"
    return {"chi2_step": chi0, "p_step_within_model": p_step, "verdict": verdict,
            "ranking": fits}


def fit_slope(r: np.ndarray, J: dict[str, np.ndarray], X: np.ndarray, ref: Reference,
              c: CP.TrendChange) -> dict:
    """Every effect as a ramp of its parameter starting at the change (rate per 1000 rows)
    fitted to the change of the residual's slope across it (the adjacent segments): a ramp
    of rate q changes the residual's slope by q mean(J_k) over the later segment. Variance:
    the slopes' long-run noise + the discrepancy's error for the change of the operating
    point's slope (the features' slopes before / after)."""
    d = 1000.0 * c.slope_change
    var_noise = (1000.0 * c.slope_se) ** 2
    xb, _, _, _ = CP.line_fit(X, *c.before, c.index)
    xa, _, _, _ = CP.line_fit(X, *c.after, c.index)
    var_model = ref.step_var(1000.0 * xb, 1000.0 * xa)
    S = {k: np.nanmean(Jk[c.after[0]:c.after[1]], axis=0) for k, Jk in J.items()}
    return {"slope_change_sd_noise_per_1000_rows": np.sqrt(var_noise).tolist(),
            "slope_change_sd_model_per_1000_rows": np.sqrt(var_model).tolist(),
            **rank_effects(d, var_noise, var_model, S, PLAUSIBLE_RATE, "/1000 rows"),
            "windows": [list(c.before), list(c.after)]}


# ---------------------------------------------------------------------- data helpers
def gaps(D: U.UciData) -> np.ndarray:
    """Rows i whose ambient (AT, AP, AH) jumps from row i-1 by > GAP_Z robust sd."""
    flag = np.zeros(len(D), dtype=bool)
    for k in ("AT", "AP", "AH"):
        d = np.abs(np.diff(D[k]))
        flag[1:] |= d > GAP_Z * robust_std(np.diff(D[k]))
    return np.flatnonzero(flag)


def load_corrected(y: np.ndarray, D: U.UciData) -> tuple[np.ndarray, dict]:
    """A recorded channel with its operating-point dependence taken off: y - X b, b from
    the hour-to-hour changes (dy on dX: the rare steps do not bias it; |dy| beyond 5
    robust sd left out). X: TEY, TEY^2, AT (data units)."""
    X = np.column_stack([D["TEY"], D["TEY"] ** 2 / 100.0, D["AT"]])
    dy, dX = np.diff(y), np.diff(X, axis=0)
    ok = np.abs(dy - np.median(dy)) < 5.0 * robust_std(dy)
    b, *_ = np.linalg.lstsq(dX[ok], dy[ok], rcond=None)
    yc = y - (X - X.mean(axis=0)) @ b
    return yc, {"regressors": ["TEY", "TEY^2/100", "AT"], "coef": b.tolist()}


def row_date(D: U.UciData, i: int) -> dict:
    """Year, row in the year and an approximate date (row position x 365 d: hours below
    100 MWh are missing, so this is a rough guide, not a timestamp)."""
    y = int(D.year[i])
    r0 = int(np.searchsorted(D.year, y))
    ny = int(np.sum(D.year == y))
    day = int(365 * (i - r0) / max(ny, 1))
    m = np.cumsum([0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])
    mon = int(np.searchsorted(m, day, side="right"))
    return {"row": int(i), "year": y, "row_in_year": int(i - r0),
            "approx_date": f"{y}-{mon:02d}-{day - m[mon - 1] + 1:02d}"}


def near(i: int, rows: np.ndarray, tol: int = MATCH_ROWS) -> bool:
    return bool(rows.size) and bool(np.min(np.abs(rows - i)) <= tol)


def _change_json(D: U.UciData, c: CP.Change, names: list[str], gap_rows: np.ndarray) -> dict:
    return {**row_date(D, c.index), "interval_rows": list(c.interval),
            "size": dict(zip(names, c.size.tolist(), strict=True)),
            "z": dict(zip(names, c.z.tolist(), strict=True)),
            "at_gap": near(c.index, gap_rows)}


# ---------------------------------------------------------------------- the analysis
def analyse_events(state: dict, withhold: tuple[str, ...] = (), progress=None) -> dict:
    """Events, their effects, the withheld-channel score, detectability, noise (JSON)."""
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    D, des, base, Ym = state["D"], state["des"], state["base"], state["Ym"]
    base_h = base.combine(U.Variation(humidity=U.humidity_row(D)))
    Ys0, st = U.simulate(des, D, base_h)
    R = U.residuals(Ym, Ys0)
    X = features(D)
    refrows = np.isin(D.year, REF_YEARS)
    ref = learn_reference(X, R, refrows)
    r = R - ref.predict(X)
    J = signatures(des, D, base_h, Ym, Ys0)
    say(f"uci events: residuals and {len(J)} step signatures ({time.perf_counter() - t0:.0f} s)")
    gap_rows = gaps(D)
    # ---- the event finder, jointly and per channel
    seg = CP.segment(r, MIN_ROWS)
    per_channel = {}
    for j, c in enumerate(U.CHANNELS):
        s1 = CP.segment(r[:, j:j + 1], MIN_ROWS)
        t1 = CP.segment_trend(r[:, j:j + 1], SLOPE_MIN_ROWS, scale=s1.scale)
        per_channel[c] = {"changes": len(s1.changes), "rows": [x.index for x in s1.changes],
                          "slope_changes": len(t1.slopes),
                          "slope_rows": [x.index for x in t1.slopes],
                          "slope_change_pct_per_year": [
                              float(100 * x.slope_change[0] * rows_per_year(D, x.index))
                              for x in t1.slopes],
                          "noise": s1.scale.summary()}
    say(f"uci events: {len(seg.changes)} joint change points "
        f"({time.perf_counter() - t0:.0f} s)")
    events = []
    for c in seg.changes:
        f = fit_step(r, J, X, ref, seg.scale.lr_var, c.index, c.before, c.after)
        ev = {"kind": "step", **_change_json(D, c, list(U.CHANNELS), gap_rows)}
        tey = float(np.nanmean(D["TEY"][c.after[0]:c.after[1]]))
        ev["size_TEY_MW"] = float(c.size[2] * tey)
        ev.update(f)
        events.append(ev)
    excursions(events)
    verdicts: dict[str, int] = {}
    for e in events:
        verdicts[e["verdict"]] = verdicts.get(e["verdict"], 0) + 1
    # ---- changes of slope (the same PELT on the piecewise-linear cost, same noise scale)
    tseg = CP.segment_trend(r, SLOPE_MIN_ROWS, scale=seg.scale)
    step_rows = np.array([e["row"] for e in events], dtype=int)
    slopes = [slope_json(D, c, r, J, X, ref, gap_rows, step_rows) for c in tseg.slopes]
    slope_verdicts: dict[str, int] = {}
    for e in slopes:
        slope_verdicts[e["verdict"]] = slope_verdicts.get(e["verdict"], 0) + 1
    say(f"uci events: {len(slopes)} joint slope changes ({time.perf_counter() - t0:.0f} s)")
    stable = [{"start": row_date(D, a), "end": row_date(D, b - 1), "rows": b - a}
              for a, b in seg.stable_stretches(5)]
    out = {
        "method": {"finder": "PELT (Killick, Fearnhead & Eckley 2012), BIC penalty "
                             "(d + 1) log n on the long-run variance",
                   "slope_finder": "the same PELT on the discontinuous piecewise-linear "
                                   "cost, BIC penalty (2 d + 1) log n; kind 'slope' when the "
                                   "slope change pays d log n and a kink fits better than a "
                                   "step",
                   "slope_min_rows": SLOPE_MIN_ROWS, "slope_penalty": tseg.beta,
                   "slope_changes_all_kinds": len(tseg.changes),
                   "min_rows": MIN_ROWS, "penalty": seg.beta, "window_rows": WINDOW,
                   "reference_years": list(REF_YEARS), "humidity_input": True,
                   "noise": seg.scale.summary(), "channels": list(U.CHANNELS)},
        "reference": {c: m.summary() for c, m in zip(U.CHANNELS, ref.models, strict=True)},
        "unsolved_rows": int((st == U.S.ST_FAIL).sum()),
        "gaps": {"rows": gap_rows.tolist(), "count": int(gap_rows.size)},
        "events": sorted(events + slopes, key=lambda e: (e["row"], e["kind"])),
        "verdicts": verdicts, "slope_verdicts": slope_verdicts, "per_channel": per_channel,
        "stable_stretches": stable, "not_observable": NOT_OBSERVABLE,
        "step_2013_2014": step_2013_2014(D, r, J, X, ref, seg, state),
        "noise_vs_baselines": noise_vs_baselines(D, r, refrows, gap_rows),
    }
    # the finder's power on this record: power-meter steps injected at event-free positions
    pos = free_positions(seg, gap_rows, len(D))
    out["detectability_reference"] = {
        "effect": "sensor_bias[TEY]", "positions": int(pos.size),
        "false_positive_rate": _detect(r, J, X, ref, seg, pos, None, "sensor_bias[TEY]")["found"],
        "steps": [{"size_pct": a, "size_MW_median": float(a / 100 * np.median(D["TEY"])),
                   **_detect(r, J, X, ref, seg, pos, a, "sensor_bias[TEY]")}
                  for a in REFERENCE_STEPS_PCT]}
    out["slope_detectability_reference"] = slope_detectability(D, r, seg, tseg)
    hidden = state.get("hidden", {})
    witness = {}
    for col in WITHHELD_EFFECT:  # after the diagnosis: the recorded channels' own steps
        y = hidden.get(col, D.cols[col])
        say(f"uci events: scoring against {col} ({time.perf_counter() - t0:.0f} s)")
        witness[col] = score_withheld(D, y, col, r, J, X, ref, seg, events, gap_rows)
        witness[col]["withheld_from_diagnosis"] = col in withhold
    out["witness"] = witness
    out["withheld"] = {WITHHELD_NAME[c]: witness[c] for c in withhold} or None
    out["series"] = {"r": r, "R": R}
    out["wall_s"] = time.perf_counter() - t0
    return out


def rows_per_year(D: U.UciData, i: int) -> int:
    """Rows (fired hours above 100 MWh) in the year of row i: the per-year scale of a slope."""
    return int(np.sum(D.year == D.year[i]))


def slope_json(D: U.UciData, c: CP.TrendChange, r, J, X, ref, gap_rows: np.ndarray,
               step_rows: np.ndarray) -> dict:
    """A slope event: slopes before / after per channel (fraction per 1000 rows and per
    year of rows) with standard errors, the jump of the lines, and the ramp fits."""
    names = list(U.CHANNELS)
    ny = rows_per_year(D, c.index)

    def per(v: np.ndarray, k: float) -> dict:
        return dict(zip(names, (k * v).tolist(), strict=True))

    f = fit_slope(r, J, X, ref, c)
    tey = float(np.nanmean(D["TEY"][c.after[0]:c.after[1]]))
    return {"kind": "slope", **row_date(D, c.index), "interval_rows": list(c.interval),
            "size": per(c.slope_change, 1000.0), "size_unit": "fraction per 1000 rows",
            "z": per(c.slope_z, 1.0),
            "slope_before_per_1000_rows": per(c.slope_before, 1000.0),
            "slope_after_per_1000_rows": per(c.slope_after, 1000.0),
            "slope_se_before_per_1000_rows": per(c.slope_se_before, 1000.0),
            "slope_se_after_per_1000_rows": per(c.slope_se_after, 1000.0),
            "slope_before_per_year": per(c.slope_before, ny),
            "slope_after_per_year": per(c.slope_after, ny),
            "slope_change_se_per_year": per(c.slope_se, ny), "rows_per_year": ny,
            "size_TEY_MW_per_1000_rows": float(1000.0 * c.slope_change[2] * tey),
            "jump": per(c.jump, 1.0), "jump_z": per(c.jump_z, 1.0),
            "at_gap": near(c.index, gap_rows), "at_step_event": near(c.index, step_rows),
            "excursion": False, **f}


def excursions(events: list[dict]) -> None:
    """Mark pairs of consecutive events within WINDOW rows whose TEY steps cancel (the sum
    below half of either): a temporary excursion, not a lasting change. A pair named as
    the same effect with opposite signs keeps the name (that effect for a while, e.g. a
    set point changed and restored); any other pair is ``model_form`` (a temporary
    operating mode the twin does not have: two different step effects that happen to
    cancel are not a physical explanation). ``verdict_step`` keeps the per-event verdict."""
    for e in events:
        e["excursion"] = False
        e["verdict_step"] = e["verdict"]
    for a, b in zip(events[:-1], events[1:], strict=True):
        sa, sb = a["size"]["TEY"], b["size"]["TEY"]
        if b["row"] - a["row"] <= WINDOW and sa * sb < 0 and \
                abs(sa + sb) < 0.5 * min(abs(sa), abs(sb)):
            a["excursion"] = b["excursion"] = True
            same = a["verdict_step"] == b["verdict_step"] and a["verdict_step"] in STEP_EFFECTS \
                and a["ranking"][0]["value"] * b["ranking"][0]["value"] < 0
            if not same:
                a["verdict"] = b["verdict"] = "model_form"


def step_2013_2014(D: U.UciData, r, J, X, ref, seg, state) -> dict:
    """The step at the 2013/2014 boundary: effect fits on the twin, raw evidence per channel."""
    b = int(np.searchsorted(D.year, 2014))
    w = 1000
    f = fit_step(r, J, X, ref, seg.scale.lr_var, b, (b - w, b), (b, b + w), cap=w)
    evidence = {}
    hidden = state.get("hidden", {})
    for col in ("AFDP", "GTEP", "CO", "NOX"):
        y = hidden.get(col, D.cols.get(col))
        if y is None or not np.all(np.isfinite(y)):
            continue
        yc, _ = load_corrected(y, D)
        sc = CP.noise_scale(yc[:, None], MIN_ROWS)
        d = float(np.mean(yc[b:b + w]) - np.mean(yc[b - w:b]))
        se = float(np.sqrt(sc.lr_var[0] * 2.0 / w))
        evidence[col] = {"step": d, "z": d / se, "note": "recorded, operating point removed"
                         + (" (withheld: read after the diagnosis)" if col in hidden else "")}
    nearest = min(seg.changes, key=lambda c: abs(c.index - b), default=None)
    top = f["ranking"][:3]
    if f["verdict"] not in ("model_form", "unexplained") and top and \
            top[0]["confidence"] >= 0.9:
        comp = STEP_EFFECTS[top[0]["effect"]][0]
        says = f"{comp} ({top[0]['effect']}, confidence {top[0]['confidence']:.2f})"
    else:
        says = ("cannot tell: " + ", ".join(
            f"{t['effect']} ({STEP_EFFECTS[t['effect']][0]}; shrinkage {t['shrinkage']:.0%},"
            f" weight {t['confidence']:.2f})" for t in top) + f"; verdict {f['verdict']}")
    return {**row_date(D, b), "window_rows": w, "fit": f, "evidence": evidence,
            "nearest_event_row": None if nearest is None else nearest.index,
            "component": says}


def noise_vs_baselines(D: U.UciData, r: np.ndarray, refrows: np.ndarray,
                       gap_rows: np.ndarray) -> dict:
    """Step noise of hourly power (MW): the twin + discrepancy against power given TIT, TAT.

    Baseline: TEY on a full quadratic in TIT and TAT, least squares on the reference rows.
    Step noise at window W: robust sd over positions p (every W rows, none within W of a
    gap) of mean(e[p:p+W]) - mean(e[p-W:p]); also the share of positions where a +0.3 MW
    step would read z > 3 against that sd."""
    tit, tat = D["TIT"] - 1050.0, D["TAT"] - 540.0
    A = np.column_stack([np.ones(len(D)), tit, tat, tit * tit, tat * tat, tit * tat])
    b, *_ = np.linalg.lstsq(A[refrows], D["TEY"][refrows], rcond=None)
    series = {"baseline_power_given_TIT_TAT": D["TEY"] - A @ b,
              "twin_plus_discrepancy": r[:, 2] * D["TEY"]}
    out: dict = {"baseline": "TEY ~ quadratic(TIT, TAT), fitted on the reference years",
                 "windows": {}}
    for W in (24, 168, 336):
        p = np.arange(W, len(D) - W, W)
        if gap_rows.size:
            dist = np.min(np.abs(p[:, None] - gap_rows[None, :]), axis=1)
            p = p[dist > W]
        row = {"positions": int(p.size)}
        for k, e in series.items():
            e = np.where(np.isfinite(e), e, np.nan)
            c = np.concatenate([[0.0], np.cumsum(np.nan_to_num(e))])
            steps = (c[p + W] - c[p]) / W - (c[p] - c[p - W]) / W
            sd = robust_std(steps)
            row[k] = {"step_sd_MW": sd, "hourly_sd_MW": robust_std(e),
                      "found_0.3MW_z3": float(np.mean(np.abs(steps + 0.3) / sd > 3.0))}
        row["ratio_twin_to_baseline"] = (row["twin_plus_discrepancy"]["step_sd_MW"]
                                         / row["baseline_power_given_TIT_TAT"]["step_sd_MW"])
        out["windows"][str(W)] = row
    return out


def score_withheld(D: U.UciData, y: np.ndarray, col: str, r, J, X, ref, seg,
                   events: list[dict], gap_rows: np.ndarray) -> dict:
    """The withheld column's own steps (same finder, after the diagnosis) against the events
    named as its effect; detectability of each of its steps on the twin's residuals; its
    own changes of slope (the slope search, after the diagnosis; e.g. filter loading)."""
    eff = WITHHELD_EFFECT[col]
    yc, corr = load_corrected(y, D)
    sw = CP.segment(yc[:, None], MIN_ROWS)
    steps = []
    for c in sw.changes:  # size: the local level change (LOCAL_ROWS each side; on a
        t = c.index      # sawtooth the segment means understate a filter change)
        loc = float(np.mean(yc[t:t + LOCAL_ROWS]) - np.mean(yc[max(t - LOCAL_ROWS, 0):t]))
        steps.append({**_change_json(D, c, [col], gap_rows), "size_mbar": loc,
                      "size_segment_means_mbar": float(c.size[0])})
    named = [e for e in events if e["verdict"] == eff]
    matches, misses = [], []
    for s in steps:
        cand = [e for e in named if abs(e["row"] - s["row"]) <= MATCH_ROWS]
        hit = None
        for e in sorted(cand, key=lambda e: abs(e["row"] - s["row"])):
            v = e["ranking"][0]["value"]
            if np.sign(v) == np.sign(s["size_mbar"]):
                hit = e
                break
        s["found_any_event_within"] = near(s["row"], np.array([e["row"] for e in events],
                                                               dtype=int))
        if hit:
            v = hit["ranking"][0]["value"]
            matches.append({"step_row": s["row"], "event_row": hit["row"],
                            "timing_error_rows": hit["row"] - s["row"],
                            "size_mbar": s["size_mbar"], "fitted_mbar": v,
                            "size_ratio": v / s["size_mbar"]})
        else:
            misses.append(s["row"])
    step_rows = np.array([s["row"] for s in steps], dtype=int)
    unexplained = [int(e["row"]) for e in named if not near(e["row"], step_rows)]
    # detectability of each step size on the twin's residuals
    pos = free_positions(seg, np.concatenate([step_rows, gap_rows]), len(D))
    fp = _detect(r, J, X, ref, seg, pos, None, eff)
    for s in steps:
        d = _detect(r, J, X, ref, seg, pos, s["size_mbar"], eff)
        s["detectability"] = {"positions": int(pos.size), "detection_rate": d["found"],
                              "named_rate": d["named"], "false_positive_rate": fp["found"],
                              "false_named_rate": fp["named"]}
    tw = CP.segment_trend(yc[:, None], SLOPE_MIN_ROWS, scale=sw.scale)
    slopes = [{**row_date(D, c.index), "interval_rows": list(c.interval),
               "slope_before_mbar_per_1000_rows": float(1000 * c.slope_before[0]),
               "slope_after_mbar_per_1000_rows": float(1000 * c.slope_after[0]),
               "slope_change_se_mbar_per_1000_rows": float(1000 * c.slope_se[0]),
               "at_gap": near(c.index, gap_rows)} for c in tw.slopes]
    filt = [s for s in steps if s["size_mbar"] <= -FILTER_CHANGE_MBAR] if col == "AFDP" else []
    te = [abs(m["timing_error_rows"]) for m in matches]
    return {"column": col, "effect": eff, "correction": corr,
            "steps": steps, "events_named": len(named),
            "matches": matches, "matched": len(matches), "missed": len(misses),
            "missed_rows": misses, "named_not_explained": unexplained,
            "steps_with_any_event": sum(s["found_any_event_within"] for s in steps),
            "timing_error_rows_median": float(np.median(te)) if te else None,
            "filter_changes": None if col != "AFDP" else {
                "threshold_mbar": -FILTER_CHANGE_MBAR, "count": len(filt),
                "matched": sum(1 for s in filt if s["row"] in {m["step_row"] for m in matches}),
                "rows": [s["row"] for s in filt]},
            "slope_changes": slopes, "changes_of_slope_search": len(tw.changes),
            "noise": sw.scale.summary()}


def slope_detectability(D: U.UciData, r: np.ndarray, seg: CP.Segmentation,
                        tseg: CP.TrendSegmentation) -> dict:
    """Share of positions (none within SLOPE_HALF rows of a found slope change) where a
    power-meter drift (TEY residual ramp of the given % per year of rows from the position
    on) is found as a slope change within SLOPE_MATCH rows, windows of SLOPE_HALF rows each
    side searched at the whole record's penalty; and the same share without injection
    (false positives)."""
    n = len(D)
    cand = np.arange(SLOPE_HALF, n - SLOPE_HALF + 1, 97)
    busy = np.array([c.index for c in tseg.slopes], dtype=int)
    if busy.size:  # no found slope change inside the window
        cand = cand[np.min(np.abs(cand[:, None] - busy[None, :]), axis=1) > SLOPE_HALF]
    pos = cand[np.linspace(0, cand.size - 1, min(N_SLOPE_INJECT, cand.size)).astype(int)] \
        if cand.size else cand
    ny = n / len(set(D.year.tolist()))

    def rate(q: float | None) -> float:
        hit = 0
        for p in pos:
            w = r[p - SLOPE_HALF:p + SLOPE_HALF].copy()
            if q is not None:
                w[SLOPE_HALF:, 2] += q / 100.0 * np.arange(SLOPE_HALF) / ny
            s = CP.segment_trend(w, SLOPE_MIN_ROWS, scale=seg.scale, beta=tseg.beta)
            hit += any(abs(c.index - SLOPE_HALF) <= SLOPE_MATCH for c in s.slopes)
        return hit / max(len(pos), 1)

    return {"effect": "sensor_bias[TEY] drift", "positions": int(pos.size),
            "window_rows": 2 * SLOPE_HALF, "match_rows": SLOPE_MATCH,
            "rows_per_year": ny, "false_positive_rate": rate(None),
            "rates": [{"pct_per_year": q, "detection_rate": rate(q)} for q in SLOPE_RATES_PCT]}


def free_positions(seg: CP.Segmentation, busy: np.ndarray, n: int) -> np.ndarray:
    """N_INJECT positions spread over the record, none within WINDOW + MATCH_ROWS rows of a
    found change point or of a row in ``busy`` (witness steps, gaps)."""
    busy = np.concatenate([np.array([c.index for c in seg.changes], dtype=int),
                           busy.astype(int)])
    cand_p = np.arange(INJECT_HALF, n - INJECT_HALF, 97)
    dist = np.min(np.abs(cand_p[:, None] - busy[None, :]), axis=1) if busy.size else \
        np.full(cand_p.size, 10 ** 9)
    free = cand_p[dist > WINDOW + MATCH_ROWS]
    if not free.size:
        return free
    return free[np.linspace(0, free.size - 1, min(N_INJECT, free.size)).astype(int)]


def _detect(r, J, X, ref, seg, pos, size, eff) -> dict:
    """Share of positions where a change is found within MATCH_ROWS (and named ``eff``),
    with a step of ``size`` (effect units) injected at the position, or none."""
    found = named = 0
    for p in pos:
        a, b = p - INJECT_HALF, p + INJECT_HALF
        w = r[a:b].copy()
        if size is not None:
            w[INJECT_HALF:] += size * np.nan_to_num(J[eff][p:b])
        s = CP.segment(w, MIN_ROWS, scale=seg.scale, beta=seg.beta)
        hit = [c for c in s.changes if abs(c.index - INJECT_HALF) <= MATCH_ROWS]
        if hit:
            found += 1
            c = hit[0]
            Jw = {k: v[a:b] for k, v in J.items()}
            f = fit_step(w, Jw, X[a:b], ref, seg.scale.lr_var, c.index, c.before, c.after)
            named += int(f["verdict"] == eff)
    k = max(len(pos), 1)
    return {"found": found / k, "named": named / k}
