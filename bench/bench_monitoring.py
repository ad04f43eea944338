"""Monitoring benchmark: false alarms per healthy day and detection delays on variant plants.

    PYTHONPATH=. nice -n 10 .venv/bin/python bench/bench_monitoring.py [--units 5]
        [--days-per-unit 6] [--effect-units 3] [--effect-hours 3] [--workers 2]
        [--out monitoring_bench.json]

Plants that are not the twin: ``gt_twin.variant`` units (``Variant.draw(unit)``), simulated
at 1 Hz (control and recording; ``--control-hz 10`` for the 10 Hz loop, ~6x slower).
Per unit: ``--ref-days`` healthy reference days of ``--ref-hours`` each, other seeds than
every test day and no effect: with ``--ref-design span`` the ``mixed`` profile's
day (ambient over the day, grid) with the load program of the gap benchmark's spanning
reference (``gt_twin.gap.benchmark.span_load_program`` over ``--span-mw``: holds, ramps,
1 MW/s steps at both ends of the range), as a plant engineer picks healthy days that contain
the unit's kinds of operation; ``--ref-design span-soak`` (default) the same with every 3rd
hold stretched to 20-45 min (:func:`soaked_holds`: soaked steady running across the range,
which the ``span`` program's 60-150 s holds never reach); ``--ref-design daily`` the
earlier design (profile ``daily``)
-> the twin (default factors, grid mode, ICV, dstep ``--dstep``) replayed on them by
``gt_twin.gap.twin.run_twin`` -> the reference (``reference_monitor.learn_model``; with two
or more reference days the discrepancy's variance is calibrated leave-one-day-out and the
day-to-day offset is measured). Then healthy test days of the same unit (profiles cycled,
fresh seeds; the day's mean ambient within ``--season-k`` of the reference's: a reference
of the same season) and, on the first ``--effect-units`` units, one case per library
effect at the small end of its blind range (start after ``--effect-start-h``). The
detectors (EWMA, CUSUM per channel with the Sidak correction; MEWMA for the unit) run on
the 5 s blocks as the twin runtime's monitor does (``run_blocks``).

The coverage gate (``reference_monitor.ReferenceModel.gate``; ``--no-gate`` to switch it
off) holds the detectors on blocks outside the reference's load, load-change and ambient
range: ``availability`` is the monitored fraction of the healthy time (held time is neither
an alarm nor a detection).

Every false raise on a healthy day is logged (``days[].raises``, columns ``raise_cols``) and
summarised per channel x profile (``raise_summary``). ``--cache DIR`` keeps the simulated
days and the twin's residuals: other monitor settings on the same days cost minutes.

Prints one JSON object: healthy days, false alarms per day per unit (WARN and ERROR raises;
for the per-channel methods a unit alarm is the first channel to raise while none is in
alarm), and per effect the detection delays (minutes from the start to the first WARN;
median and 90th percentile over the cases that were not in alarm before the effect began,
non-detections counted as infinite; the others are counted as ``in_alarm_before_start``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gt_twin.gap.benchmark import span_load_program  # noqa: E402
from gt_twin.gap.data import from_series  # noqa: E402
from gt_twin.gap.twin import TwinSpec, at_measurements, run_twin, widened  # noqa: E402
from gt_twin.model.correction import CorrectionFactors  # noqa: E402
from gt_twin.model.engine import Engine  # noqa: E402
from gt_twin.twin import detectors as DET  # noqa: E402
from gt_twin.twin import reference_monitor as RM  # noqa: E402
from gt_twin.variant import EFFECTS, Variant, VariantPlant, make_effect  # noqa: E402
from gt_twin.variant.profiles import make_profile  # noqa: E402

PROFILES = ("daily", "mixed", "load_steps", "load_ramp", "daily", "steady")
METHODS = ("ewma", "cusum", "mewma")
SETTLE_S = 60.0  # s after the twin's first trim not used


def _day_seed(unit: int, k: int, t0_ref: float, season_k: float, profile: str,
              base: int = 0) -> int:
    """The first seed from base + unit*1000 + 100 + 10 k whose day-mean ambient is within
    season_k."""
    s = base + unit * 1000 + 100 + 10 * k
    while True:
        p = make_profile(profile, 86400.0, s, 60.0)
        if abs(float(np.mean(p.T0)) - t0_ref) <= season_k:
            return s
        s += 1


def _cached(args, key: str, make):
    """``make()`` (a bag), or its pickle under ``--cache DIR`` (the simulated plant only:
    every monitor setting can be measured on the same days without re-simulating them)."""
    if not args.cache:
        return make()
    import pickle

    tag = f"{key}_r{args.rate:g}_c{args.control_hz:g}" + ("_hum" if args.humidity else "")
    f = Path(args.cache) / f"{tag}.pkl"
    if f.exists():
        return pickle.loads(f.read_bytes())
    bag = make()
    bag.source = tag  # the key of its twin residuals' cache (:func:`_residuals`)
    f.parent.mkdir(parents=True, exist_ok=True)
    tmp = f.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(bag, protocol=pickle.HIGHEST_PROTOCOL))
    tmp.replace(f)
    return bag


def _residuals(bag, spec, args):
    """The twin's residuals on ``bag`` (cached beside the bag under ``--cache``)."""
    if not (args.cache and bag.source):
        return RM.twin_residuals(bag, spec, run_twin, at_measurements)
    import pickle

    f = Path(args.cache) / f"{bag.source}_twin_d{spec.dstep:g}_{spec.mode}.pkl"
    if f.exists():
        return pickle.loads(f.read_bytes())
    R = RM.twin_residuals(bag, spec, run_twin, at_measurements)
    tmp = f.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(R, protocol=pickle.HIGHEST_PROTOCOL))
    tmp.replace(f)
    return R


def _simulate(unit: int, profile: str, seconds: float, seed: int, args, effects=()):
    key = (f"u{unit}_{profile}_{seconds:g}s_{seed}"
           + "".join(f"_{e.d.name}{e.magnitude:g}@{e.start_s:g}" for e in effects))
    return _cached(args, key, lambda: _simulate_now(unit, profile, seconds, seed, args,
                                                    effects))


def _simulate_now(unit: int, profile: str, seconds: float, seed: int, args, effects=()):
    run = VariantPlant(Variant.draw(unit), profile, seconds, seed=seed, rate_hz=args.rate,
                       control_hz=args.control_hz, effects=list(effects),
                       instrumented=args.humidity).run()
    return _bag(run)


def _bag(run):
    """The run as the twin reads it; of the instrumented plant's extra channels only the
    ambient humidity transmitter is kept (``--humidity``: an inlet humidity sensor, as the
    units' performance monitoring has; the filter dp and back-pressure are not given)."""
    bag = from_series(run.inputs, run.measurements, Engine(), mode="grid")
    bag.extras = {k: v for k, v in bag.extras.items() if k == "humidity"}
    return bag


def _span_day(unit: int, seconds: float, seed: int, args):
    lo, hi = args.span_mw
    tag = "spansoak" if args.ref_design == "span-soak" else "span"
    return _cached(args, f"u{unit}_{tag}{lo:g}-{hi:g}_{seconds:g}s_{seed}",
                   lambda: _span_day_now(unit, seconds, seed, args))


SOAK_HOLD_S = (1200.0, 2700.0)  # s, the soaked holds of --ref-design span-soak
SOAK_HOLD_EVERY = 3  # one hold in this many of the span program's is a soaked one


def soaked_holds(t: np.ndarray, w: np.ndarray, duration_s: float, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The load program (t s, w W) with every ``SOAK_HOLD_EVERY``-th hold stretched to
    ``SOAK_HOLD_S`` (uniform): the hot section and exhaust casing soak out at that load
    (their time constants are up to 900 s, gt_twin/variant/params.py), so the reference
    holds soaked states across the range as a unit's steady running does; cut at
    ``duration_s``."""
    dt = np.diff(t)
    holds = np.flatnonzero((dt > 0) & (np.diff(w) == 0.0))
    dt = dt.copy()
    for i in holds[SOAK_HOLD_EVERY - 1::SOAK_HOLD_EVERY]:
        dt[i] = rng.uniform(*SOAK_HOLD_S)
    tt = np.concatenate([[t[0]], t[0] + np.cumsum(dt)])
    keep = tt <= duration_s
    tt, ww = tt[keep], w[keep]
    if tt[-1] < duration_s:
        tt, ww = np.append(tt, duration_s), np.append(ww, ww[-1])
    return tt, ww


def _span_day_now(unit: int, seconds: float, seed: int, args):
    """A healthy reference day spanning the unit's operation: the ``mixed`` profile's day
    (ambient, grid) with the load program of the gap benchmark's spanning reference
    (:func:`gt_twin.gap.benchmark.span_load_program`: holds, ramps at 5-15 MW/min and
    1 MW/s set-point steps, aimed alternately at both ends of ``--span-mw``)."""
    from dataclasses import replace

    lo, hi = (x * 1e6 for x in args.span_mw)
    plant = VariantPlant(Variant.draw(unit), "mixed", seconds, seed=seed, rate_hz=args.rate,
                         control_hz=args.control_hz, instrumented=args.humidity)
    q = plant.profile
    tq = np.maximum(q.t, 0.0)
    rng = np.random.default_rng([seed, 913])
    lt, lw = span_load_program(lo, hi, float(q.ngen_set[0]), seconds, rng)
    if args.ref_design == "span-soak":
        lt, lw = soaked_holds(lt, lw, seconds, np.random.default_rng([seed, 914]))
    plant.profile = replace(q, ngen_set=np.interp(tq, lt, lw))
    return _bag(plant.run())


def _reference_days(unit: int, args) -> list:
    """The unit's healthy reference days (other seeds than every test day, no effect)."""
    sec = args.ref_hours * 3600.0
    prof = "daily" if args.ref_design == "daily" else "mixed"
    day = (lambda s: _simulate(unit, "daily", sec, s, args)) if args.ref_design == "daily" \
        else (lambda s: _span_day(unit, sec, s, args))
    first = unit * 1000 + 1
    p = make_profile(prof, 86400.0, first, 60.0)
    t0_ref = float(np.mean(p.T0))
    seeds = [first] + [_day_seed(unit, 90 + j, t0_ref, args.season_k, prof)
                       for j in range(args.ref_days - 1)]
    return [day(s) for s in seeds]


def _levels(model, bag, spec, cfg, args):
    R, ok = _residuals(bag, spec, args)
    rows = ok & (bag.ty >= bag.ty[0] + SETTLE_S)
    X, Y, tb = RM.block_features(bag, bag.ty[rows], R[rows], model.discrepancy)
    T0 = RM.block_t0(bag, bag.ty[rows])
    out = RM.run_blocks(model, X, Y, tb, cfg, T0)
    out["X"], out["T0"] = X, T0
    unit = {"ewma": out["ewma"].max(axis=1), "cusum": out["cusum"].max(axis=1),
            "mewma": out["mewma"]}
    return tb, unit, out


def _raises(level: np.ndarray, at: int) -> int:
    x = level >= at
    return int(np.sum(x[1:] & ~x[:-1]) + (1 if x.size and x[0] else 0))


def _raise_blocks(level: np.ndarray, at: int) -> np.ndarray:
    """Indices of the blocks where ``level`` rises to ``at`` or above (as :func:`_raises`)."""
    x = level >= at
    return np.flatnonzero(x & ~np.concatenate([[False], x[:-1]]))


def _col(model, X: np.ndarray, name: str) -> np.ndarray:
    names = model.discrepancy.names
    return X[:, names.index(name)] if name in names else np.full(X.shape[0], np.nan)


def raise_log(model, X: np.ndarray, tb: np.ndarray, T0: np.ndarray, out: dict, lv: dict,
              prof: str, seed: int, unit: int, start_hour: float) -> list[list]:
    """Every raise of a unit alarm on a healthy day, one compact row each (``RAISE_COLS``):
    the channels at that level at the raise (MEWMA: those with > 20 % of T^2), hours from
    midnight, load (MW), the load changes over 5 / 30 / 180 s (MW), the load's range over
    the previous 15 min (MW), T0 (K), the statistic / its WARN threshold per channel
    (EWMA |E|/se over L, CUSUM over h; MEWMA T^2 over H) and z."""
    det = out["detectors"]
    L = _col(model, X, "L") * RM.LOAD_REF_W_MW
    d = {k: _col(model, X, f"dL{k}s") * RM.LOAD_REF_W_MW for k in (5, 30, 180)}
    w = int(round(900.0 / RM.BLOCK_S))
    ch = model.channels
    rows = []
    for m in METHODS:
        for lvl, at in (("W", 1), ("E", 2)):
            for k in _raise_blocks(lv[m], at):
                if m == "mewma":
                    names = [c for c, x in zip(ch, out["mewma_share"][k], strict=True)
                             if x > 0.2]
                    stat = [round(float(out["t2"][k] / det.thr.mewma[0]), 2)]
                else:
                    names = [c for j, c in enumerate(ch) if out[m][k, j] >= at]
                    thr = [t.ewma[0] if m == "ewma" else t.cusum[0] for t in det.thr_ch]
                    stat = [round(float(out[f"{m}_score"][k, j] / thr[j]), 2)
                            for j in range(len(ch)) if out[m][k, j] >= at]
                lo = max(k - w, 0)
                rows.append([unit, seed, prof, m, lvl, "+".join(names),
                             round((start_hour + tb[k] / 3600.0) % 24.0, 2),
                             round(float(L[k]), 1), *(round(float(d[x][k]), 2)
                                                      for x in (5, 30, 180)),
                             round(float(np.max(L[lo:k + 1]) - np.min(L[lo:k + 1])), 1),
                             round(float(T0[k]), 2), stat,
                             [round(float(x), 2) for x in out["z"][k]]])
    return rows


RAISE_COLS = ["unit", "seed", "profile", "method", "level", "channels", "hour", "load_MW",
              "dL5_MW", "dL30_MW", "dL180_MW", "range15min_MW", "T0_K",
              "stat_over_warn", "z"]


def _log(args, unit: int, kind: str, row: dict) -> None:
    """Append one finished day / case to ``<--log-dir>/unit<unit>.jsonl`` (a partial run
    can be summarised with ``--summarise DIR``)."""
    if args.log_dir:
        d = Path(args.log_dir)
        d.mkdir(parents=True, exist_ok=True)
        with open(d / f"unit{unit}.jsonl", "a") as f:
            f.write(json.dumps({"unit": unit, "kind": kind, **row}, default=str) + "\n")


def run_unit(unit: int, args) -> dict:
    wall0 = time.perf_counter()
    eng = Engine()
    cfg = DET.MonitorConfig(gate=not args.no_gate, offset_confidence=args.offset_confidence,
                           arl_warn_days=args.arl_warn_days,
                           arl_error_days=args.arl_error_days,
                           slow_wander=args.slow_wander)
    refs = _reference_days(unit, args)
    t0_ref = float(np.mean(refs[0].U[:, 0]))
    spec = TwinSpec(widened(eng), CorrectionFactors(), dstep=args.dstep, mode="grid")
    triples = []
    for b in refs:
        R, ok = _residuals(b, spec, args)
        triples.append((b, R, ok & (b.ty >= b.ty[0] + SETTLE_S)))
    model = RM.learn_model(triples, refs[0].channels, lags=args.soak_lags,
                           ambient=args.ambient, ambient_offset=args.ambient_offset,
                           source=f"unit {unit}: {args.ref_days} {args.ref_design} days")
    _log(args, unit, "reference", {"reference": model.summary()})
    days = []
    for k in range(args.days_per_unit):
        prof = PROFILES[k % len(PROFILES)]
        seed = _day_seed(unit, k, t0_ref, args.season_k, prof, args.day_seed_base)
        bag = _simulate(unit, prof, args.day_hours * 3600.0, seed, args)
        tb, lv, out = _levels(model, bag, spec, cfg, args)
        hours = (tb[-1] - tb[0] + RM.BLOCK_S) / 3600.0 if tb.size else 0.0
        held = out["held"]
        sh = make_profile(prof, 3600.0, seed, 60.0).start_hour
        raises = raise_log(model, out["X"], tb, out["T0"], out, lv, prof, seed, unit, sh)
        zm = out["z"][~held] if held.size else out["z"]
        days.append({"profile": prof, "seed": seed, "hours": hours, "raises": raises,
                     "z_mean": np.round(zm.mean(axis=0), 3).tolist() if zm.size else None,
                     "z_sd": np.round(zm.std(axis=0), 3).tolist() if zm.size else None,
                     "held_fraction": float(held.mean()) if held.size else 0.0,
                     "T0_mean_K": float(np.mean(bag.U[:, 0])),
                     **{f"{m}_{lvl}": _raises(lv[m], i) for m in METHODS
                        for lvl, i in (("warn", 1), ("error", 2))}})
        _log(args, unit, "day", days[-1])
    cases = []
    if unit < args.first_unit + args.effect_units:
        dur = args.effect_hours * 3600.0
        start = args.effect_start_h * 3600.0
        for name, d in EFFECTS.items():
            if not d.in_library:
                continue
            seed = _day_seed(unit, 50 + len(cases), t0_ref, args.season_k, "daily")
            eff = make_effect(name, d.magnitude_range[0], start, dur, seed=seed)
            prof = "daily"
            bag = _simulate(unit, prof, dur, seed, args, [eff])
            tb, lv, out = _levels(model, bag, spec, cfg, args)
            delay = {"held_fraction_after_start": float(out["held"][tb >= start].mean())}
            for m in METHODS:
                hit = np.flatnonzero((lv[m] >= 1) & (tb >= start))
                pre = int(np.sum((lv[m] >= 1) & (tb < start)))
                delay[m] = float((tb[hit[0]] - start) / 60.0) if hit.size else None
                delay[f"{m}_alarm_blocks_before_start"] = pre
            cases.append({"effect": name, "magnitude": d.magnitude_range[0], "unit": d.unit,
                          "shape": d.shape, "seed": seed, "delay_min": delay,
                          "T0_range_K": [round(float(bag.U[:, 0].min()), 2),
                                         round(float(bag.U[:, 0].max()), 2)],
                          "case_min_after_start": (dur - start) / 60.0})
            _log(args, unit, "case", cases[-1])
    ref_t0 = np.concatenate([b.U[:, 0] for b, _, _ in triples])
    return {"unit": unit, "reference": model.summary(),
            "reference_T0_range_K": [round(float(ref_t0.min()), 2),
                                     round(float(ref_t0.max()), 2)],
            "days": days, "cases": cases,
            "wall_s": time.perf_counter() - wall0}


def _pct(x: list[float], q: float) -> float | None:
    """q-th percentile of delays (min), non-detections as inf: linear between the order
    statistics (numpy's default); None when it needs a non-detection (JSON has no inf;
    numpy would give inf or NaN from inf - inf) or there are no cases."""
    if not x:
        return None
    xs = sorted(float(v) for v in x)
    pos = q / 100.0 * (len(xs) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    if not math.isfinite(xs[hi]):
        return None
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def raise_summary(raises: list[list], days: list[dict]) -> dict[str, str]:
    """Per method and level: raises per channel x profile (a raise naming two channels
    counts for each), as text rows 'channel: profile n, ...' (healthy days only)."""
    profs = sorted({d["profile"] for d in days})
    out = {}
    for m in METHODS:
        for lvl in ("W", "E"):
            rows = [r for r in raises if r[3] == m and r[4] == lvl]
            tab: dict[str, dict[str, int]] = {}
            for r in rows:
                for c in (r[5].split("+") if r[5] else ["?"]):
                    tab.setdefault(c, dict.fromkeys(profs, 0))[r[2]] += 1
            out[f"{m}_{lvl}"] = "; ".join(
                f"{c}: " + " ".join(f"{p} {n}" for p, n in v.items() if n)
                for c, v in sorted(tab.items())) or "none"
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--units", type=int, default=5)
    ap.add_argument("--first-unit", type=int, default=1)
    ap.add_argument("--days-per-unit", type=int, default=6)
    ap.add_argument("--day-hours", type=float, default=24.0)
    ap.add_argument("--ref-hours", type=float, default=24.0)
    ap.add_argument("--ref-days", type=int, default=2)
    ap.add_argument("--ref-design", choices=("span", "span-soak", "daily"),
                    default="span-soak",
                    help="reference days: span (the load program of the gap benchmark's "
                    "spanning reference over --span-mw, the mixed profile's ambient), "
                    "span-soak (the same with every 3rd hold 20-45 min: soaked states) or "
                    "daily (the profile; the earlier design)")
    ap.add_argument("--span-mw", type=float, nargs=2, default=(50.0, 135.0))
    ap.add_argument("--no-gate", action="store_true", help="detectors never hold")
    ap.add_argument("--offset-confidence", type=float,
                    default=DET.MonitorConfig.offset_confidence,
                    help="upper confidence level of the day-to-day offset sd (0: estimate)")
    ap.add_argument("--arl-warn-days", type=float, default=DET.MonitorConfig.arl_warn_days)
    ap.add_argument("--arl-error-days", type=float,
                    default=DET.MonitorConfig.arl_error_days)
    ap.add_argument("--soak-lags", type=float, nargs="*", default=list(RM.SOAK_LAGS_S),
                    help="time constants (s) of the discrepancy's soak features "
                    "L - lag(L) (none: no soak feature)")
    ap.add_argument("--humidity", action=argparse.BooleanOptionalAction, default=True,
                    help="the plants record the ambient humidity ratio (an inlet humidity "
                    "transmitter; other cache keys)")
    ap.add_argument("--ambient", nargs="*", default=list(RM.AMBIENT_FEATURES),
                    choices=list(RM.AMBIENT_FEATURES),
                    help="day-level ambient features of the discrepancy (none: session 6's "
                    "model)")
    ap.add_argument("--ambient-offset", choices=("max", "fit"), default="max",
                    help="day-offset sd with ambient features: the larger of the "
                    "leave-one-out offsets with and without them (max) or with them (fit)")
    ap.add_argument("--slow-wander", action=argparse.BooleanOptionalAction,
                    default=DET.MonitorConfig.slow_wander,
                    help="the slow within-day wander of z enters the thresholds")
    ap.add_argument("--effect-units", type=int, default=3)
    ap.add_argument("--effect-hours", type=float, default=3.0)
    ap.add_argument("--effect-start-h", type=float, default=1.0)
    ap.add_argument("--season-k", type=float, default=4.0)
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--control-hz", type=float, default=1.0)
    ap.add_argument("--dstep", type=float, default=0.1)
    ap.add_argument("--day-seed-base", type=int, default=0,
                    help="added to every healthy test day's seed (fresh days: e.g. 100000)")
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="keep / reuse the simulated plant days in DIR (pickles)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--log-dir", default=None,
                    help="append every finished day / case to DIR/unit<N>.jsonl")
    ap.add_argument("--summarise", default=None, metavar="DIR",
                    help="only summarise the days / cases logged in DIR (a partial run)")
    args = ap.parse_args()
    wall0 = time.perf_counter()
    units = list(range(args.first_unit, args.first_unit + args.units))
    if args.summarise:
        res = []
        for f in sorted(Path(args.summarise).glob("unit*.jsonl")):
            rows = [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
            res.append({"unit": rows[0]["unit"] if rows else None,
                        "days": [r for r in rows if r["kind"] == "day"],
                        "cases": [r for r in rows if r["kind"] == "case"],
                        "reference": next((r["reference"] for r in rows
                                           if r["kind"] == "reference"), None)})
        units = [r["unit"] for r in res]
    elif args.workers > 1:
        with ProcessPoolExecutor(args.workers) as ex:
            res = list(ex.map(run_unit, units, [args] * len(units)))
    else:
        res = [run_unit(u, args) for u in units]
    days = [d for r in res for d in r["days"]]
    n_days = sum(d["hours"] for d in days) / 24.0
    fa = {f"{m}_{lvl}": sum(d[f"{m}_{lvl}"] for d in days) / n_days if n_days else None
          for m in METHODS for lvl in ("warn", "error")}
    hours = sum(d["hours"] for d in days)
    availability = (1.0 - sum(d["hours"] * d.get("held_fraction", 0.0) for d in days)
                    / hours) if hours else None
    per_effect: dict = {}
    for r in res:
        for c in r["cases"]:
            e = per_effect.setdefault(c["effect"], {"magnitude": c["magnitude"],
                                                    "unit": c["unit"], "cases": 0,
                                                    **{m: [] for m in METHODS}})
            e["cases"] += 1
            for m in METHODS:
                if c["delay_min"].get(f"{m}_alarm_blocks_before_start", 0):
                    e.setdefault(f"{m}_in_alarm_before", 0)
                    e[f"{m}_in_alarm_before"] += 1  # no delay: it alarmed before the effect
                    continue
                v = c["delay_min"][m]
                e[m].append(v if v is not None else math.inf)
    delays = {}
    for name, e in per_effect.items():
        delays[name] = {"magnitude": e["magnitude"], "unit": e["unit"], "cases": e["cases"]}
        for m in METHODS:
            x = e[m]
            delays[name][m] = {"median_min": _pct(x, 50), "p90_min": _pct(x, 90),
                               "detected": int(sum(math.isfinite(v) for v in x)),
                               "clean_cases": len(x),
                               "in_alarm_before_start": e.get(f"{m}_in_alarm_before", 0)}
    raises = [r for d in days for r in d.get("raises", [])]
    cfg = DET.MonitorConfig(arl_warn_days=args.arl_warn_days,
                           arl_error_days=args.arl_error_days)
    out = {"healthy_days": n_days, "units": units, "false_alarms_per_day_per_unit": fa,
           "availability": availability,
           "target": {"arl_warn_days": cfg.arl_warn_days,
                      "arl_error_days": cfg.arl_error_days},
           "thresholds": DET.thresholds(cfg, 5).as_dict(),
           "detection_delay": delays, "raise_summary": raise_summary(raises, days),
           "raise_cols": RAISE_COLS, "args": vars(args),
           "wall_s": time.perf_counter() - wall0, "per_unit": res}
    text = json.dumps(out, indent=1, default=lambda o: None if isinstance(o, float) and
                      not math.isfinite(o) else str(o))
    if args.out:
        Path(args.out).write_text(text)
    print(json.dumps({k: v for k, v in out.items() if k != "per_unit"}, indent=1,
                     default=str))


if __name__ == "__main__":
    main()
