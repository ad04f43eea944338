"""Blind benchmark of the gap diagnosis on plant-simulator cases (``gt-twin gap-benchmark``).

Case k of seed S (reproducible): its class is drawn from the library effects, ``none`` and
the out-of-library effects, balanced by a seeded permutation in every block of
``len(CLASSES)`` cases; the magnitude from the effect's blind range
(:func:`gt_twin.plant.effects.draw_magnitude`), the operating profile from all profiles.
The plant simulator writes the bag; the truth goes to a separate file. The diagnosis is given
the bag's path and nothing else (:func:`gt_twin.gap.diagnosis.diagnose_bag`); its result is
written next to, never into, the truth. Only :func:`score` joins the two.

After each diagnosis an *oracle* figure is computed from the truth (the twin with the true
effect and its true parameters, on the diagnosis's own noise model): its training
likelihood-ratio gain and materiality. A case whose oracle gain is below the significance
level (for the noise-trading candidates: below ``KAPPA`` times what the same candidate gains
on effect-free replicates), or whose effect changes no channel by ``MATERIAL`` noise levels,
cannot be told from noise with these residuals; the score reports accuracy on all cases and
on the detectable ones.

The twin runs in ``mode`` (``grid`` default, ``island``); the plant is the grid-connected
one (``plant_mode`` ``grid``: shaft speed following a wandering grid frequency, load
control) unless told ``island`` (the speed-governed plant of the island-mode figures).

Layout of the output folder: ``truth/case_NNNNN.json``, ``results/case_NNNNN.json``,
``oracle/case_NNNNN.json``, ``bags/case_NNNNN/`` (removed unless ``keep_bags``).
Runnable in pieces: cases already in ``results/`` are skipped, ``--start`` and ``--cases``
choose the range, :func:`score` reads whatever is there.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections import Counter, defaultdict
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gt_twin.gap.stats import proportion_interval, proportion_upper
from gt_twin.jsonio import to_jsonable
from gt_twin.plant import effects as E
from gt_twin.plant.profiles import PROFILES

CLASSES: tuple[str, ...] = (*E.EFFECTS, "none", *E.OUT_OF_LIBRARY)
TARGETS = {"top1_accuracy": 0.90, "false_alarm_rate": 0.05, "median_shrinkage": 0.80}
# issue 10's targets for --plant variant: top-1 on oracle-detectable cases, false alarms on
# at least VARIANT_NONE_CASES effect-free variants, median held-out shrinkage, every fitted
# magnitude within MAGNITUDE_TOL of the truth
VARIANT_TARGETS = {"top1_accuracy_detectable": 0.90, "false_alarm_rate": 0.02,
                   "median_shrinkage": 0.80, "magnitude_within": 0.20}
VARIANT_NONE_CASES = 150


@dataclass(frozen=True)
class CaseSpec:
    """What the plant simulator is told for one case (the truth)."""

    case: int
    seed: int
    effect: str
    magnitude: float | None
    profile: str
    duration_s: float
    rate_hz: float
    params: dict
    options: dict

    @property
    def name(self) -> str:
        return f"case_{self.case:05d}"

    @property
    def expected(self) -> str:
        """The right verdict: the effect, ``none``, or ``unexplained`` (out of library)."""
        if self.effect == "none" or self.effect in E.EFFECTS:
            return self.effect
        return "unexplained"


def _draw_class(seed: int, case: int, classes: tuple[str, ...], allowed: tuple[str, ...],
                salt: int, what: str) -> tuple[str, np.random.Generator]:
    """The class of ``case`` (balanced: every block of len(classes) cases holds each class
    once, in a seeded order) and the case's own generator (seeded ``[seed, salt + 1, case]``)."""
    unknown = set(classes) - set(allowed)
    if not classes or unknown:
        raise ValueError(f"{what} classes must be a non-empty subset of {allowed}; "
                         f"unknown: {sorted(unknown)}")
    block = case // len(classes)
    perm = np.random.default_rng([seed, salt, block]).permutation(len(classes))
    return classes[int(perm[case % len(classes)])], np.random.default_rng([seed, salt + 1, case])


def case_spec(seed: int, case: int, duration_s: float, rate_hz: float,
              classes: tuple[str, ...] = CLASSES) -> CaseSpec:
    """The reproducible truth of case ``case`` of benchmark seed ``seed``, its class drawn
    from ``classes`` (default all; e.g. ``("none",)`` for a false-alarm run)."""
    effect, rng = _draw_class(seed, case, classes, CLASSES, 901, "benchmark")
    profile = str(rng.choice(PROFILES))
    mag = None
    params: dict = {}
    options: dict = {}
    if effect != "none":
        mag = E.draw_magnitude(effect, rng)
        eff = E.make_effect(effect, mag, seed=int(rng.integers(2 ** 31)))
        params, options = dict(eff.values), dict(eff.options)
    return CaseSpec(case=case, seed=int(rng.integers(2 ** 31)), effect=effect, magnitude=mag,
                    profile=profile, duration_s=duration_s, rate_hz=rate_hz, params=params,
                    options=options)


def _effects(cs: CaseSpec) -> list[E.Effect]:
    if cs.effect == "none":
        return []
    return [E.build_effect(cs.effect, cs.params, **cs.options)]


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(to_jsonable(data), indent=1, allow_nan=False))
    os.replace(tmp, path)


def make_case_bag(cs: CaseSpec, out: Path, pre_roll_s: float = 120.0,
                  plant_mode: str = "grid") -> Path:
    """Simulate the plant (``plant_mode``) for case ``cs`` and write its (label-free) bag
    under ``out``."""
    from gt_twin.bagio import write_plant_bag
    from gt_twin.plant.profiles import make_profile
    from gt_twin.plant.simulator import PlantSimulator

    prof = make_profile(cs.profile, cs.duration_s, cs.seed)
    sim = PlantSimulator(prof, _effects(cs), seed=cs.seed, rate_hz=cs.rate_hz,
                         pre_roll_s=pre_roll_s, mode=plant_mode)
    inputs, meas = sim.run()
    path = out / "bags" / cs.name
    if path.exists():
        shutil.rmtree(path)
    return write_plant_bag(path, inputs, meas, namespace="unit1", overwrite=True)


def oracle(d: Any, cs: CaseSpec, bag_path: Path) -> dict:
    """The true effect's training likelihood-ratio gain on the diagnosis's noise model."""
    from gt_twin.gap.candidates import FitContext
    from gt_twin.gap.diagnosis import CALIBRATED
    from gt_twin.gap.scoring import ALPHA, KAPPA, MATERIAL, sums_of_squares
    from gt_twin.gap.stats import chi2_sf
    from gt_twin.gap.twin import run_twin

    ctx: FitContext = d.context
    if cs.effect == "none":
        return {"lr": 0.0, "detectable": False}
    run = run_twin(ctx.spec, ctx.bag.tu, ctx.bag.U, _effects(cs))
    R, _ = ctx.residuals_of(run)
    R0 = d.series["R0"]
    S = sums_of_squares(R, ctx.noise, ctx.train, ctx.test)
    S0 = sums_of_squares(R0, ctx.noise, ctx.train, ctx.test)
    lr = S0[0] - S[0]
    k = max(len(E.spec(cs.effect).params), 1)
    dR = np.where(np.isfinite(R - R0), R - R0, 0.0)[ctx.test]
    material = max(float(np.sqrt(np.mean(dR[:, j] ** 2))) / ctx.noise.total[c]
                   for j, c in enumerate(ctx.bag.channels))
    det = bool(chi2_sf(lr, k) < ALPHA / 15 and material >= MATERIAL)
    lr_null = max((s.lr_null for s in d.ranking if s.effect == cs.effect
                   and s.lr_null is not None), default=None)
    if cs.effect in CALIBRATED and lr_null is not None:
        det = det and lr + (S0[1] - S[1]) >= KAPPA * max(lr_null, 0.0)
    return {"lr": lr, "lr_test": S0[1] - S[1], "material": material, "lr_null": lr_null,
            "detectable": det}


def _failed_case(case: int, exc: Exception, wall_s: float, sim_s: float) -> dict[str, Any]:
    """The result row of a case whose diagnosis raised (scored as verdict ``error``)."""
    return {"case": case, "verdict": "error", "reason": f"{type(exc).__name__}: {exc}",
            "ranking": [], "how_far": {}, "wall_s": wall_s, "sim_s": sim_s}


def run_case(cs: CaseSpec, out: Path, keep_bags: bool = False, workers: int = 1,
             mode: str = "grid", plant_mode: str = "grid") -> dict:
    """Simulate, diagnose (blind, twin in ``mode``), then the oracle; writes results/ and
    oracle/ files."""
    from gt_twin.gap.diagnosis import Options, diagnose_bag

    t0 = time.perf_counter()
    _write_json(out / "truth" / f"{cs.name}.json", {**asdict(cs), "expected": cs.expected})
    bag = make_case_bag(cs, out, plant_mode=plant_mode)
    t_sim = time.perf_counter() - t0
    try:
        d = diagnose_bag(bag, options=Options(workers=workers, mode=mode))  # the bag path only
    except Exception as exc:  # noqa: BLE001 - a failed case is scored as such
        d = None
        res = _failed_case(cs.case, exc, time.perf_counter() - t0 - t_sim, t_sim)
    else:
        res = {"case": cs.case, "verdict": d.verdict, "reason": d.reason,
               "alternatives": d.alternatives,
               "ranking": [s.brief() for s in d.ranking[:6]], "how_far": d.how_far(),
               "wall_s": d.info["wall_s"], "sim_s": t_sim}
    _write_json(out / "results" / f"{cs.name}.json", res)
    orc = oracle(d, cs, bag) if d is not None else {"lr": None, "detectable": False}
    _write_json(out / "oracle" / f"{cs.name}.json", {"case": cs.case, **orc})
    if not keep_bags:
        shutil.rmtree(bag, ignore_errors=True)
    return {"case": cs.case, "verdict": res["verdict"], "expected": cs.expected,
            "detectable": bool(orc.get("detectable")), "wall_s": time.perf_counter() - t0}


def _run_case_task(a: tuple) -> dict:
    return run_case(*a)


def run(out: str | Path, seed: int, start: int, cases: int, *, duration_s: float = 600.0,
        rate_hz: float = 10.0, workers: int = 2, keep_bags: bool = False,
        classes: tuple[str, ...] = CLASSES, progress=None, mode: str = "grid",
        plant_mode: str = "grid") -> list[dict]:
    """Run cases start .. start + cases - 1 (skipping finished ones), ``workers`` at a time;
    the twin in ``mode``, the plant in ``plant_mode``."""
    out = Path(out)
    (out / "results").mkdir(parents=True, exist_ok=True)
    meta = out / "benchmark.json"
    classes = tuple(classes)
    info = {"seed": seed, "duration_s": duration_s, "rate_hz": rate_hz, "classes": classes,
            "mode": mode, "plant_mode": plant_mode}
    if meta.exists():
        old = json.loads(meta.read_text())
        # folders written before grid mode: island twin, island plant
        om, opm = old.get("mode", "island"), old.get("plant_mode", "island")
        was = (old["seed"], old["duration_s"], old["rate_hz"], tuple(old["classes"]), om, opm)
        if was != (seed, duration_s, rate_hz, classes, mode, plant_mode):
            raise ValueError(f"{out} holds a benchmark with seed {old['seed']}, duration "
                             f"{old['duration_s']} s, rate {old['rate_hz']} Hz, classes "
                             f"{','.join(old['classes'])}, twin {om} mode, plant {opm}: "
                             "use another --out")
    else:
        _write_json(meta, info)
    todo = [case_spec(seed, k, duration_s, rate_hz, classes)
            for k in range(start, start + cases)]
    todo = [c for c in todo if not (out / "results" / f"{c.name}.json").exists()]
    done: list[dict] = []
    if workers <= 1 or len(todo) <= 1:
        for c in todo:
            done.append(run_case(c, out, keep_bags, 1, mode, plant_mode))
            if progress:
                progress(done[-1])
        return done
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        for r in ex.map(_run_case_task, [(c, out, keep_bags, 1, mode, plant_mode)
                                         for c in todo]):
            done.append(r)
            if progress:
                progress(r)
    return done


# ---------------------------------------------------------------------- variant plant
VARIANT_CLASSES: tuple[str, ...] = ("compressor_fouling", "inlet_filter_dp", "turbine_erosion",
                                    "exhaust_back_pressure", "t7_bias", "p3_drift",
                                    "fuel_lhv_drift", "igv_offset", "tc_lag", "none",
                                    "combustor_dp", "compressor_seal_wear", "p3_oscillation")
VARIANT_PROFILES = ("load_ramp", "load_steps", "mixed", "daily")
REFERENCE_S = 1200.0  # s of healthy operation before the effect: the case's reference bag
# how a variant case's references are chosen: "span" (default) the head of the case's day
# plus a healthy day of the unit that spans the case's load range at its ambient; "head"
# only the head of the case's own day (the earlier design: it need not span the case)
REFERENCE_DESIGNS = ("span", "head")
SPAN_S = 1200.0  # s, the spanning reference day's recorded length
SPAN_MARGIN_W = 5e6  # W, the spanning reference covers the case's set points by this much
SPAN_T0_K = 0.3  # K, amplitude of the slow swing added to the case's ambient trace


@dataclass(frozen=True)
class VariantCase:
    """A case on the variant plant (gt_twin.variant): one unit drawn per case, a healthy
    reference period of ``reference_s`` and the case bag after it, the effect starting at
    the case bag's start."""

    case: int
    seed: int
    variant_seed: int
    effect: str
    magnitude: float | None
    profile: str
    reference_s: float
    duration_s: float
    rate_hz: float
    reference: str = "head"  # REFERENCE_DESIGNS

    @property
    def name(self) -> str:
        return f"case_{self.case:05d}"

    @property
    def expected(self) -> str:
        from gt_twin.variant.effects import EFFECTS as VE

        if self.effect == "none":
            return "none"
        d = VE[self.effect]
        return d.library if d.in_library else "unexplained"


def variant_case(seed: int, case: int, duration_s: float, rate_hz: float,
                 classes: tuple[str, ...] = VARIANT_CLASSES,
                 reference_s: float = REFERENCE_S, reference: str = "span") -> VariantCase:
    """The reproducible truth of variant case ``case`` of benchmark seed ``seed``: class
    balanced per block as :func:`case_spec`, magnitude uniform in the effect's range (sign
    random when signed), profile, unit and day seeded; the references by ``reference``
    (REFERENCE_DESIGNS; it changes neither the draws nor the case bag)."""
    from gt_twin.variant.effects import EFFECTS as VE

    if reference not in REFERENCE_DESIGNS:
        raise ValueError(f"reference design {reference!r}: use one of {REFERENCE_DESIGNS}")

    effect, rng = _draw_class(seed, case, classes, VARIANT_CLASSES, 911, "variant")
    profile = str(rng.choice(VARIANT_PROFILES))
    mag = None
    if effect != "none":
        lo, hi = VE[effect].magnitude_range
        mag = float(rng.uniform(lo, hi))
        if VE[effect].signed and rng.random() < 0.5:
            mag = -mag
    return VariantCase(case=case, seed=int(rng.integers(2 ** 31)),
                       variant_seed=int(rng.integers(2 ** 31)), effect=effect, magnitude=mag,
                       profile=profile, reference_s=reference_s, duration_s=duration_s,
                       rate_hz=rate_hz, reference=reference)


def _variant_effects(cs: VariantCase) -> list:
    from gt_twin.variant.effects import make_effect

    if cs.effect == "none":
        return []
    total = cs.reference_s + cs.duration_s
    return [make_effect(cs.effect, cs.magnitude, cs.reference_s, total, seed=cs.seed)]


def _split(series: Any, t_ns: int) -> tuple[Any, Any]:
    from gt_twin.bagio import NamedSeries

    head = series.stamps_ns < t_ns
    return tuple(NamedSeries(series.stamps_ns[m], series.names, series.values[m])
                 for m in (head, ~head))


def span_load_program(lo_w: float, hi_w: float, w_start: float, duration_s: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A healthy reference day's load set point (t s, W) spanning [lo_w, hi_w]: the moves of
    the variant's ``mixed`` profile (holds 60-150 s, ramps at 5-15 MW/min, set-point steps
    of 4-10 MW at 1 MW/s), its ramps aimed alternately at the low and the high end of the
    span (and a random level between) so that the day passes through the whole range."""
    from gt_twin.variant.profiles import STEP_RATE

    t, w = [0.0], [float(np.clip(w_start, lo_w, hi_w))]

    def go(target: float, rate: float) -> None:
        target = float(np.clip(target, lo_w, hi_w))
        dt = abs(target - w[-1]) / rate
        if dt > 0.0:
            t.append(t[-1] + dt)
            w.append(target)

    def hold(dt: float) -> None:
        t.append(t[-1] + dt)
        w.append(w[-1])

    hold(float(rng.uniform(60.0, 120.0)))
    k = 0
    while t[-1] < duration_s:
        target = (lo_w, hi_w, float(rng.uniform(lo_w, hi_w)))[k % 3]
        go(target, float(rng.uniform(5e6, 15e6)) / 60.0)
        hold(float(rng.uniform(60.0, 150.0)))
        dw = float(rng.uniform(4e6, 10e6)) * (1.0 if w[-1] < 0.5 * (lo_w + hi_w) else -1.0)
        go(w[-1] + dw, STEP_RATE)
        hold(float(rng.uniform(60.0, 150.0)))
        k += 1
    return np.asarray(t), np.asarray(w)


def span_reference_run(cs: VariantCase, case_profile: Any) -> Any:
    """A healthy run of the case's unit (``SPAN_S`` s) spanning the case's operating range,
    as a plant engineer picks a healthy reference: the day before at the same hours and the
    case's ambient (its T0, P0, humidity trace over the case, stretched over the day, plus a
    slow swing of ``SPAN_T0_K``), the unit's own grid (another day's frequency stream) and a
    load program over the case's set points +/- ``SPAN_MARGIN_W``
    (:func:`span_load_program`). Uses the case's profile (set points, ambient) only, never
    its effect."""
    from dataclasses import replace

    from gt_twin.variant.params import Variant
    from gt_twin.variant.plant import VariantPlant

    p = case_profile
    tail = p.t >= cs.reference_s
    tc, w = p.t[tail] - cs.reference_s, p.ngen_set[tail]
    rng = np.random.default_rng([cs.seed, 913])
    ref_seed = int(rng.integers(2 ** 31))
    plant = VariantPlant(Variant.draw(cs.variant_seed), "mixed", SPAN_S, ref_seed, (),
                         rate_hz=cs.rate_hz)
    q = plant.profile
    tq = np.maximum(q.t, 0.0)
    lo = max(float(w.min()) - SPAN_MARGIN_W, 50e6)
    hi = min(float(w.max()) + SPAN_MARGIN_W, 135e6)
    lt, lw = span_load_program(lo, hi, float(w[0]), SPAN_S, rng)
    s = tq / SPAN_S * float(tc[-1])  # the case's ambient trace, stretched over the day
    swing = SPAN_T0_K * np.sin(2.0 * math.pi * tq / SPAN_S + float(rng.uniform(0, 2 * math.pi)))
    plant.profile = replace(q, start_hour=p.start_hour - 24.0, ngen_set=np.interp(tq, lt, lw),
                            T0=np.interp(s, tc, p.T0[tail]) + swing,
                            P0=np.interp(s, tc, p.P0[tail]),
                            humidity=np.interp(s, tc, p.humidity[tail]))
    return plant.run()


def make_variant_case_bags(cs: VariantCase, out: Path) -> tuple[tuple[Path, ...], Path]:
    """Simulate the unit over reference + case and write label-free bags: the references
    (the head before the effect starts; with ``cs.reference == "span"`` also
    :func:`span_reference_run`) and the case."""
    from gt_twin.bagio import write_plant_bag
    from gt_twin.variant.params import Variant
    from gt_twin.variant.plant import VariantPlant

    total = cs.reference_s + cs.duration_s
    plant = VariantPlant(Variant.draw(cs.variant_seed), cs.profile, total, cs.seed,
                         _variant_effects(cs), rate_hz=cs.rate_hz)
    r = plant.run()
    t_cut = int(r.inputs.stamps_ns[0] + round(cs.reference_s * 1e9))
    ri, ci = _split(r.inputs, t_cut)
    rm, cm = _split(r.measurements, t_cut)
    parts = [("ref", (ri, rm))]
    if cs.reference == "span":
        sr = span_reference_run(cs, plant.profile)
        parts.append(("span", (sr.inputs, sr.measurements)))
    parts.append(("bag", (ci, cm)))
    paths = []
    for tag, (i, m) in parts:
        path = out / "bags" / f"{cs.name}_{tag}"
        if path.exists():
            shutil.rmtree(path)
        paths.append(write_plant_bag(path, i, m, namespace="unit1", overwrite=True))
    return tuple(paths[:-1]), paths[-1]


def variant_oracle(d: Any, cs: VariantCase) -> dict:
    """Oracle on the variant: the effect's recorded signature (the same unit, day and noise
    with and without it, :func:`gt_twin.variant.oracle.counterfactual`) over the case bag,
    per compared channel in the diagnosis's noise levels; detectable when some channel's
    RMS signature reaches ``MATERIAL`` noise levels (the materiality rule of the verdict)."""
    from gt_twin.gap.scoring import MATERIAL
    from gt_twin.variant.oracle import counterfactual
    from gt_twin.variant.params import Variant

    if cs.effect == "none":
        return {"material": 0.0, "detectable": False}
    total = cs.reference_s + cs.duration_s
    cf = counterfactual(Variant.draw(cs.variant_seed), cs.profile, total, cs.seed,
                        _variant_effects(cs), rate_hz=cs.rate_hz)
    t = cf.clean.measurements.stamps_ns
    tail = t >= t[0] + round(cs.reference_s * 1e9)
    ti = cf.clean.inputs.stamps_ns
    tail_i = ti >= ti[0] + round(cs.reference_s * 1e9)
    per = {}
    for c in d.info["channels"]:
        sig = cf.signature.get(c)
        if sig is None:
            continue
        sel = tail_i if c in cf.clean.inputs.names and c not in cf.clean.measurements.names \
            else tail
        if sel.size != sig.size:
            continue
        per[c] = float(np.sqrt(np.mean(sig[sel] ** 2))) / float(d.noise[c]["total"])
    material = max(per.values(), default=0.0)
    return {"material": material, "per_channel_in_noise": per,
            "detectable": bool(material >= MATERIAL)}


def run_variant_case(cs: VariantCase, out: Path, keep_bags: bool = False, workers: int = 1,
                     mode: str = "grid", fit_band: bool = False) -> dict:
    """Simulate the unit, diagnose the case bag against its reference (blind: two bag
    paths), then the oracle; writes truth/, results/, oracle/. ``fit_band``: the
    diagnosis's ``Options.steady_fit_band``."""
    from gt_twin.gap.diagnosis import Options, diagnose_bag

    t0 = time.perf_counter()
    _write_json(out / "truth" / f"{cs.name}.json",
                {**asdict(cs), "expected": cs.expected, "params": {}, "options": {}})
    refs, bag = make_variant_case_bags(cs, out)
    t_sim = time.perf_counter() - t0
    try:
        d = diagnose_bag(bag, options=Options(workers=workers, mode=mode,
                                              steady_fit_band=fit_band), references=refs)
    except Exception as exc:  # noqa: BLE001 - a failed case is scored as such
        d = None
        res = _failed_case(cs.case, exc, time.perf_counter() - t0 - t_sim, t_sim)
    else:
        ref_d = d.reference or {}
        res = {"case": cs.case, "verdict": d.verdict, "reason": d.reason,
               "alternatives": d.alternatives,
               "ranking": [s.brief() for s in d.ranking[:6]], "how_far": d.how_far(),
               "coverage": ref_d.get("coverage"), "wall_s": d.info["wall_s"], "sim_s": t_sim}
    _write_json(out / "results" / f"{cs.name}.json", res)
    orc = variant_oracle(d, cs) if d is not None else {"detectable": False}
    _write_json(out / "oracle" / f"{cs.name}.json", {"case": cs.case, **orc})
    if not keep_bags:
        for p in (*refs, bag):
            shutil.rmtree(p, ignore_errors=True)
    return {"case": cs.case, "verdict": res["verdict"], "expected": cs.expected,
            "detectable": bool(orc.get("detectable")), "wall_s": time.perf_counter() - t0}


def _run_variant_task(a: tuple) -> dict:
    return run_variant_case(*a)


def dask_client(scheduler: str | None, workers: int) -> Any:
    """A dask.distributed Client: of the scheduler at ``scheduler``, else of a LocalCluster
    of ``workers`` single-threaded processes; None when dask.distributed is not installed
    and no scheduler was asked for (the cases then run in a process pool)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        if scheduler:
            raise ValueError("--scheduler needs dask.distributed (pip install "
                             "'dask[distributed]')") from None
        return None
    if scheduler:
        return Client(scheduler)
    # no dashboard: by default it listens on every interface (port 8787)
    return Client(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None))


def run_variant(out: str | Path, seed: int, start: int, cases: int, *,
                duration_s: float = 600.0, rate_hz: float = 10.0, workers: int = 2,
                keep_bags: bool = False, classes: tuple[str, ...] = VARIANT_CLASSES,
                progress=None, mode: str = "grid", scheduler: str | None = None,
                reference_s: float = REFERENCE_S, reference: str = "span",
                fit_band: bool = False) -> list[dict]:
    """Variant-plant cases start .. start + cases - 1 (skipping finished ones) as tasks on
    Dask (``scheduler`` address, or a LocalCluster of ``workers``); references by
    ``reference`` (REFERENCE_DESIGNS, default ``span``); ``fit_band``: the diagnosis's
    steady-state fit band (``Options.steady_fit_band``)."""
    out = Path(out)
    (out / "results").mkdir(parents=True, exist_ok=True)
    meta = out / "benchmark.json"
    classes = tuple(classes)
    info = {"seed": seed, "duration_s": duration_s, "rate_hz": rate_hz, "classes": classes,
            "mode": mode, "plant_mode": "grid", "plant": "variant",
            "reference_s": reference_s, "reference": reference, "fit_band": fit_band}
    if meta.exists():
        old = json.loads(meta.read_text())
        old.setdefault("reference", "head")  # folders written before the span design
        old.setdefault("fit_band", False)  # folders written before the option
        if {k: old.get(k) for k in info} != {**info, "classes": list(classes)}:
            raise ValueError(f"{out} holds another benchmark ({old}): use another --out")
    else:
        _write_json(meta, info)
    todo = [variant_case(seed, k, duration_s, rate_hz, classes, reference_s, reference)
            for k in range(start, start + cases)]
    todo = [c for c in todo if not (out / "results" / f"{c.name}.json").exists()]
    tasks = [(c, out, keep_bags, 1, mode, fit_band) for c in todo]
    done: list[dict] = []
    client = dask_client(scheduler, workers) if tasks and (workers > 1 or scheduler) else None
    if client is not None:
        from distributed import as_completed

        try:
            futs = client.map(_run_variant_task, tasks, pure=False)
            for f in as_completed(futs):
                done.append(f.result())
                if progress:
                    progress(done[-1])
        finally:
            client.close()
        return done
    if workers <= 1 or len(tasks) <= 1:
        for a in tasks:
            done.append(run_variant_case(*a))
            if progress:
                progress(done[-1])
        return done
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        for r in ex.map(_run_variant_task, tasks):
            done.append(r)
            if progress:
                progress(r)
    return done


# ---------------------------------------------------------------------- scoring
def _load(folder: Path) -> dict[int, dict]:
    out = {}
    for p in sorted(folder.glob("case_*.json")):
        d = json.loads(p.read_text())
        out[int(d["case"])] = d
    return out


def _magnitude_rows(truth: dict, res: dict) -> list[dict]:
    hf = res.get("how_far") or {}
    rows = []
    for k, v in (truth.get("params") or {}).items():
        f = (hf.get("params") or {}).get(k)
        if f is None:
            continue
        rel = (f - v) / abs(v) if v else None
        rows.append({"case": truth["case"], "effect": truth["effect"], "param": k,
                     "true": v, "fitted": f, "rel_error": rel,
                     "channel_ok": (truth.get("options") or {}) ==
                     (res["ranking"][0].get("options") if res.get("ranking") else {})})
    return rows


def fitted_level(effect: str, params: dict[str, float], t_s: float) -> float | None:
    """The level a fitted library effect (either time shape) reaches at ``t_s`` s after the
    bag's start, in the variant effect's unit: fouling flow loss, filter / back-pressure Pa,
    erosion capacity, sensor factor - 1, LHV factor - 1, IGV offset rad, lag s."""
    p, h = params, t_s / 3600.0
    sat = -math.expm1(-t_s / p["tau_s"]) if "tau_s" in p else 0.0
    if effect == "compressor_fouling":
        return p["dW0"] + (p["dW_inf"] * sat if "dW_inf" in p else p["dW_rate"] * h)
    if effect == "inlet_filter_dp":
        return p["dP0"] + p["dP_inf"] * sat if "dP0" in p else p["dP"]
    if effect == "sensor_bias":
        return p["bias"] + p.get("drift", 0.0) * h
    if effect == "fuel_lhv_drift":
        return p["dLHV"] + p["dLHV_rate"] * h
    key = {"turbine_erosion": "dW", "exhaust_back_pressure": "dP", "igv_offset": "offset",
           "tc_lag": "tau"}.get(effect)
    return p.get(key) if key else None


def _variant_magnitude_rows(truth: dict, res: dict) -> list[dict]:
    """Fitted vs true level of a variant case's effect at the end of the case bag (the
    variant's effect law, :func:`gt_twin.variant.effects.make_effect`, against
    :func:`fitted_level`)."""
    from gt_twin.variant.effects import make_effect

    hf = res.get("how_far") or {}
    if truth["effect"] == "none" or not hf.get("params"):
        return []
    total = truth["reference_s"] + truth["duration_s"]
    eff = make_effect(truth["effect"], truth["magnitude"], truth["reference_s"], total,
                      seed=truth["seed"])
    true = float(eff.level(np.array([total]))[0])
    fit = fitted_level(hf["effect"], hf["params"], truth["duration_s"])
    if fit is None:
        return []
    return [{"case": truth["case"], "effect": truth["effect"], "param": "level_at_end",
             "label": hf.get("label"), "true": true, "fitted": fit,
             "rel_error": (fit - true) / abs(true) if true else None}]


def is_right(verdict: str, expected: str) -> bool:
    """A verdict the benchmark counts right: the expected one, or ``model_form`` where
    ``none`` is expected (the change since the reference is nothing)."""
    return verdict == expected or (expected == "none" and verdict == "model_form")


def score(folder: str | Path | Sequence[str | Path]) -> dict[str, Any]:
    """Join results with the truth: confusion, accuracies, false alarms, shrinkage, magnitude.

    ``folder`` one benchmark folder, or several (e.g. one per seed) scored together: their
    cases are told apart by folder, so equal case numbers of two seeds do not collide.
    """
    folders = [Path(folder)] if isinstance(folder, (str, Path)) else [Path(f) for f in folder]
    if not folders:
        raise ValueError("no benchmark folder to score")
    truth: dict = {}
    res: dict = {}
    orc: dict = {}
    for k, f in enumerate(folders):
        for dest, sub in ((truth, "truth"), (res, "results"), (orc, "oracle")):
            dest.update({(k, i): d for i, d in _load(f / sub).items()})
    folder = folders[0]
    ids = sorted(set(truth) & set(res))
    if not ids:
        raise ValueError(f"{', '.join(map(str, folders))}: no finished cases (results/ and "
                         "truth/ are joined)")
    conf: dict[str, Counter] = defaultdict(Counter)
    correct = []
    per_class: dict[str, list[bool]] = defaultdict(list)
    per_profile: dict[str, list[bool]] = defaultdict(list)
    detectable: list[bool] = []
    shrink, mags, walls = [], [], []
    for i in ids:
        t, r = truth[i], res[i]
        exp, got = t["expected"], r["verdict"]
        cls = t["effect"]
        conf[cls][got] += 1
        ok = is_right(got, exp)
        correct.append(ok)
        per_class[cls].append(ok)
        per_profile[t.get("profile", "?")].append(ok)
        det = orc.get(i, {}).get("detectable", cls in ("none",) or exp == "unexplained")
        detectable.append(bool(det) or cls == "none" or exp == "unexplained")
        walls.append(r.get("wall_s", math.nan) + r.get("sim_s", 0.0))
        if ok and exp in E.EFFECTS and r.get("how_far"):
            shrink.append(r["how_far"]["shrinkage"])
            mags += (_variant_magnitude_rows(t, r) if "variant_seed" in t
                     else _magnitude_rows(t, r))
    correct_a = np.array(correct)
    det_a = np.array(detectable)
    none_ids = [k for k, i in enumerate(ids) if truth[i]["effect"] == "none"]
    fa = [res[ids[k]]["verdict"] not in ("none", "model_form") for k in none_ids]
    mag_summary: dict[str, dict] = {}
    for m in mags:
        if m["rel_error"] is None:
            continue
        mag_summary.setdefault(f"{m['effect']}.{m['param']}", []).append(abs(m["rel_error"]))
    meta_p = folder / "benchmark.json"
    meta = json.loads(meta_p.read_text()) if meta_p.exists() else {}
    out = {
        "mode": meta.get("mode", "island"), "plant_mode": meta.get("plant_mode", "island"),
        "plant": meta.get("plant", "twin"),
        "cases": len(ids), "classes": len(per_class),
        "confusion": {k: dict(v) for k, v in sorted(conf.items())},
        "top1_accuracy": float(correct_a.mean()),
        "top1_accuracy_ci95": proportion_interval(int(correct_a.sum()), correct_a.size),
        "top1_accuracy_detectable": float(correct_a[det_a].mean()) if det_a.any() else None,
        "top1_accuracy_detectable_ci95": proportion_interval(
            int(correct_a[det_a].sum()), int(det_a.sum())) if det_a.any() else None,
        "detectable_cases": int(det_a.sum()),
        "per_class_accuracy": {k: float(np.mean(v)) for k, v in sorted(per_class.items())},
        "per_class_cases": {k: len(v) for k, v in sorted(per_class.items())},
        "per_class_detectable": {k: int(sum(det_a[j] for j, i in enumerate(ids)
                                            if truth[i]["effect"] == k))
                                 for k in sorted(per_class)},
        "per_profile_accuracy": {k: float(np.mean(v)) for k, v in sorted(per_profile.items())},
        "false_alarm_rate": float(np.mean(fa)) if fa else None,
        "false_alarm_upper95": proportion_upper(int(sum(fa)), len(fa)) if fa else None,
        "none_cases": len(fa),
        "median_shrinkage": float(np.median(shrink)) if shrink else None,
        "magnitude": mags,
        "magnitude_median_abs_rel_error": {k: float(np.median(v))
                                           for k, v in sorted(mag_summary.items())},
        "median_case_wall_s": float(np.nanmedian(walls)) if walls else None,
        "total_case_wall_s": float(np.nansum(walls)),
    }
    out["targets"] = targets(out, per_class)
    return out


def targets(sc: dict[str, Any], per_class: dict[str, list[bool]]) -> dict[str, dict]:
    """The targets of the plant ``sc`` scored (``sc["plant"]``): issue 6's for the twin
    plant (:data:`TARGETS`), issue 10's for the variant (:data:`VARIANT_TARGETS`). Each:
    target, value, pass and ``text`` (the target in words)."""
    def at_least(v: float | None, t: float) -> bool:
        return v is not None and v >= t

    fa = sc["false_alarm_rate"]
    shr = {"target": TARGETS["median_shrinkage"], "value": sc["median_shrinkage"],
           "pass": at_least(sc["median_shrinkage"], TARGETS["median_shrinkage"]),
           "text": f">= {TARGETS['median_shrinkage']:.0%}"}
    if sc.get("plant") != "variant":
        return {
            "top1_accuracy": {"target": TARGETS["top1_accuracy"], "value": sc["top1_accuracy"],
                              "pass": sc["top1_accuracy"] >= TARGETS["top1_accuracy"],
                              "text": f">= {TARGETS['top1_accuracy']:.0%}"},
            "false_alarm_rate": {"target": TARGETS["false_alarm_rate"], "value": fa,
                                 "pass": fa is not None and fa <= TARGETS["false_alarm_rate"],
                                 "text": f"<= {TARGETS['false_alarm_rate']:.0%}"},
            "median_shrinkage": shr,
            "classes": {"target": "≥ 10 effect classes + none", "value": len(per_class),
                        "pass": len([c for c in per_class if c in E.EFFECTS]) >= 10 and
                        "none" in per_class, "text": "≥ 10 effect classes + none"},
        }
    VT = VARIANT_TARGETS
    tol = VT["magnitude_within"]
    errs = [abs(m["rel_error"]) for m in sc["magnitude"] if m.get("rel_error") is not None]
    within = float(np.mean([e <= tol for e in errs])) if errs else None
    n_none = sc["none_cases"]
    # effect-free cases count as detectable (their right verdict is none / model_form); a run
    # of effect-free cases only measures the false alarms, not the top-1
    top1 = sc["top1_accuracy_detectable"] if sc["detectable_cases"] > n_none else None
    return {
        "top1_accuracy_detectable": {
            "target": VT["top1_accuracy_detectable"], "value": top1,
            "pass": at_least(top1, VT["top1_accuracy_detectable"]),
            "text": f">= {VT['top1_accuracy_detectable']:.0%} on oracle-detectable cases"
                    + ("" if top1 is not None else " (no effect case here)")},
        "false_alarm_rate": {
            "target": VT["false_alarm_rate"], "value": fa, "cases": n_none,
            "pass": fa is not None and fa <= VT["false_alarm_rate"]
            and n_none >= VARIANT_NONE_CASES,
            "text": f"<= {VT['false_alarm_rate']:.0%} on >= {VARIANT_NONE_CASES} effect-free "
                    f"cases ({n_none} here)"},
        "median_shrinkage": {**shr, "target": VT["median_shrinkage"],
                             "pass": at_least(sc["median_shrinkage"], VT["median_shrinkage"]),
                             "text": f">= {VT['median_shrinkage']:.0%}"},
        "magnitude_within": {
            "target": tol, "value": within, "pass": within is not None and within >= 1.0,
            "text": f"every fitted magnitude within {tol:.0%} of the truth (value: the share "
                    f"of {len(errs)} right names)"},
    }


def markdown_table(sc: dict) -> str:
    """The per-class table and the targets as Markdown (for docs/gap.md)."""
    L = ["| class | cases | detectable (oracle) | accuracy | verdicts |",
         "|---|---|---|---|---|"]
    for k, n in sc["per_class_cases"].items():
        v = ", ".join(f"{a} {b}" for a, b in sorted(sc["confusion"][k].items(),
                                                    key=lambda x: -x[1]))
        det = sc["per_class_detectable"][k]
        acc = f"{sc['per_class_accuracy'][k]:.0%}" + (
            " (no case detectable)" if det == 0 and k != "none" else "")
        L.append(f"| {k} | {n} | {det} | {acc} | {v} |")
    L += ["", "| target | value | pass |", "|---|---|---|"]
    for k, t in sc["targets"].items():
        v = t["value"]
        vs = f"{v:.1%}" if isinstance(v, float) else ("not measured" if v is None else str(v))
        ok = "n/a" if v is None else ("yes" if t["pass"] else "NO")
        L.append(f"| {k} ({t['text']}) | {vs} | {ok} |")
    return "\n".join(L)
