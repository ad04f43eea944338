"""The diagnosis of a bag: residuals, noise model, where, which candidate, how far.

:func:`diagnose_bag` takes only a bag path (and the twin's calibration); nothing about the
effect a bag may contain is visible to it. Steps:

1. the twin (ICV by default, ``dstep`` 0.1 s, calibration from ``factors``; ``mode`` grid by
   default: the measured speed in, T3 P3 T7 P7 Ngen compared; island: Ngen in, T3 P3 T7 P7
   n compared) replays the bag's inputs; residuals (measured - simulated) / measured at the
   measurement stamps;
2. the noise model (:mod:`gt_twin.gap.noise`) and the null model's noise tests;
3. WHERE (:mod:`gt_twin.gap.where`): regimes, bands, trends, signatures, gas-path analysis;
4. WHICH: every library candidate fitted on the first ``train_fraction`` of the bag (time
   ordered), scored on the rest (:mod:`gt_twin.gap.scoring`); candidates run in ``workers``
   processes;
5. HOW FAR: per-channel held-out RMS before / after and the shrinkage of the best one.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gt_twin.errors import InputError
from gt_twin.gap import discrepancy as DM
from gt_twin.gap import where as W
from gt_twin.gap.candidates import (
    DEFAULT_SHAPES,
    Candidate,
    FitContext,
    FitResult,
    fit_candidate,
    library_candidates,
)
from gt_twin.gap.data import MEASURED, BagData, load_bag
from gt_twin.gap.noise import (
    PENALTY,
    add_level,
    augment,
    learn,
    replicate,
    residual_spectrum,
)
from gt_twin.gap.scoring import (
    DBIC_MIN,
    Score,
    block_mean_square,
    noise_tests,
    score,
    significant,
    sums_of_squares,
    verdict,
    within_noise,
)
from gt_twin.gap.stats import rolling_mean
from gt_twin.gap.twin import TwinSpec, at_measurements, run_twin, widened
from gt_twin.model.correction import CorrectionFactors
from gt_twin.model.engine import Engine

# candidates that can trade input noise for fit (filters, inertia, volumes, lags): their
# likelihood ratio is calibrated on an effect-free replicate of the bag
CALIBRATED = ("wrong_J", "wrong_V4", "tc_lag", "heat_soakage", "igv_offset")


@dataclass(frozen=True)
class Options:
    """Settings of one diagnosis (times in s)."""

    kind: str = "icv"
    mode: str = "grid"  # "grid" (n in, Ngen compared) | "island" (the paper's speed mode)
    dstep: float = 0.1
    train_fraction: float = 0.6
    settle_s: float = 30.0
    input_smooth_s: float = 1.0  # zero-phase moving average on the inputs (0 = raw)
    workers: int = 2
    realisations: int = 6  # Monte-Carlo realisations of the propagated input noise
    replicates: int = 2  # effect-free replicates calibrating the CALIBRATED candidates
    min_input_rate_hz: float = 4.0  # slower inputs are linearly interpolated ...
    upsample_to_hz: float = 10.0  # ... onto a grid of about this rate
    seed: int = 0
    candidates: tuple[str, ...] | None = None  # effect names; None = the whole library
    # extra time shapes (candidates.SHAPES) of those effects: saturating fouling / filter
    shapes: tuple[str, ...] = DEFAULT_SHAPES
    calibration_runs: int = 0  # global-search runs of the reference calibration (0: polish)
    discrepancy_draws: int = 8  # realisations of the discrepancy's error in the noise model
    # with a reference: calibrate the sensor-level CALIBRATED candidates on healthy
    # stretches of the references as long as the bag, too (reference_gains)
    reference_windows: bool = True
    # with a reference: fit the steady-state candidates on the frequencies up to the
    # discrepancy model's Nyquist frequency, 0.5 / discrepancy.BLOCK_S (candidates, "Fit
    # band"). Off by default: measured in session 9 it sizes level-type effects better but
    # names fewer effects right on a fresh seed and raises false alarms on effect-free
    # variants (docs/gap.md section 10)
    steady_fit_band: bool = False


NO_REFERENCE = ("no reference: the diagnosis cannot separate model-form error of the twin "
                "from an effect (give --reference BAG, a healthy period of this unit)")


@dataclass
class Reference:
    """What the diagnosis learned on healthy reference bags of the unit (issue 10)."""

    sources: list[str]
    factors: CorrectionFactors
    calibration: dict[str, Any]  # summary of the calibration (or the given correction)
    discrepancy: DM.Discrepancy
    residual_rms: dict[str, float]  # calibrated twin's residual RMS on the references
    # per channel (f Hz, PSD) of the references' residuals after the discrepancy model
    spectra: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    # per channel: variance of that residual per squared input change (transient_model)
    transient: dict[str, np.ndarray] = field(default_factory=dict)
    bags: list[BagData] = field(default_factory=list, repr=False)  # the references read


@dataclass
class Diagnosis:
    """Result of :func:`diagnose`; :meth:`as_dict` gives the JSON of ``gt-twin diagnose``."""

    verdict: str
    reason: str
    ranking: list[Score]
    null: Score
    where: dict[str, Any]
    noise: dict[str, Any]
    tests: dict[str, Any]
    info: dict[str, Any]
    series: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    context: Any = field(default=None, repr=False)  # the FitContext (not part of the JSON)
    identified: Score | None = None  # the candidate the verdict names (scoring.verdict)

    @property
    def best(self) -> Score | None:
        return self.ranking[0] if self.ranking else None

    def is_significant(self, s: Score) -> bool:
        return significant(s, len(self.ranking))

    @property
    def alternatives(self) -> list[str]:
        """Other significant effects whose held-out BIC is within ``DBIC_MIN`` of the
        identified one's: the data do not tell them apart (Kass & Raftery 1995)."""
        best = self.identified
        if best is None:
            return []
        return [s.label for s in self.ranking if s is not best and s.effect != best.effect
                and self.is_significant(s) and s.bic - best.bic < DBIC_MIN]

    def how_far(self) -> dict[str, Any]:
        """Held-out RMS per channel before / after the identified effect."""
        s = self.identified
        if s is None:
            return {}
        return {"effect": s.effect, "label": s.label, "params": s.params,
                "shrinkage": s.shrinkage, "shrinkage_raw": s.shrinkage_raw,
                "per_channel": {c: vars(v) for c, v in s.channels.items()}}

    reference: dict[str, Any] | None = None  # the reference part of the JSON

    def as_dict(self) -> dict[str, Any]:
        ref = {"reference": self.reference}
        if self.reference is None:
            ref["reference_note"] = NO_REFERENCE
        return {"verdict": self.verdict, "reason": self.reason, **ref,
                "alternatives": self.alternatives,
                "ranking": [{**s.brief(), "significant": self.is_significant(s)}
                            for s in self.ranking], "null": self.null.brief(),
                "how_far": self.how_far(), "where": self.where, "noise": self.noise,
                "tests": self.tests, "info": self.info}


# ---------------------------------------------------------------------- workers
def make_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool for candidate fits (spawned: safe with numba and threads)."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))


def _fit_task(task: tuple[FitContext, Candidate]) -> FitResult:
    return fit_candidate(*task)


def fit_all(tasks: Sequence[tuple[FitContext, Candidate]], workers: int = 1,
            executor: Executor | None = None) -> list[FitResult]:
    """Fit (context, candidate) pairs; model-level ones first (slow), results in task order."""
    order = sorted(range(len(tasks)), key=lambda i: tasks[i][1].sensor_only)
    todo = [tasks[i] for i in order]
    if executor is not None:
        done = list(executor.map(_fit_task, todo))
    elif workers > 1 and len(todo) > 1:
        with make_pool(workers) as ex:
            done = list(ex.map(_fit_task, todo))
    else:
        done = [_fit_task(t) for t in todo]
    out: list[FitResult | None] = [None] * len(tasks)
    for i, r in zip(order, done, strict=True):
        out[i] = r
    return out  # type: ignore[return-value]


# ---------------------------------------------------------------------- main
def split_rows(ty: np.ndarray, settle_s: float, fraction: float
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """(train, test) masks of measurement rows and the split time (s)."""
    t0, t1 = float(ty[0]), float(ty[-1])
    ts = t0 + fraction * (t1 - t0)
    used = ty >= t0 + settle_s
    return used & (ty < ts), used & (ty >= ts), ts


def twin_spec(bag: BagData, eng: Engine, factors: CorrectionFactors, opt: Options
              ) -> TwinSpec:
    """The diagnosis's twin for ``bag`` (input smoothing and upsampling per its rates)."""
    w = int(round(opt.input_smooth_s * bag.input_rate_hz)) if opt.input_smooth_s > 0 else 1
    rate = bag.input_rate_hz
    up = int(round(opt.upsample_to_hz / rate)) if rate < opt.min_input_rate_hz else 1
    if bag.mode != opt.mode:
        raise ValueError(f"bag read for {bag.mode} mode, diagnosis in {opt.mode} mode")
    return TwinSpec(eng, factors, kind=opt.kind, dstep=opt.dstep, smooth=max(w, 1),
                    upsample=max(up, 1), mode=opt.mode)


def baseline(bag: BagData, spec: TwinSpec) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """The twin as it is on ``bag``: (run, outputs at the measurement rows, valid, R0)."""
    base = run_twin(spec, bag.tu, bag.U)
    Ys, ok = at_measurements(base, bag.ty)
    R0 = bag.residuals(Ys)
    R0[~ok] = PENALTY  # no twin value: a large residual, not a missing one
    return base, Ys, ok, R0


def calibrate_on(paths: Sequence[str | Path], eng: Engine, opt: Options,
                 namespace: str | None = None) -> tuple[CorrectionFactors, dict[str, Any]]:
    """Calibrate the twin on the steady windows of the reference bags with the project's
    calibrator (:func:`gt_twin.calibration.calibrate.calibrate_multipoint`: MAP prior,
    polish from the default factors, ``opt.calibration_runs`` MIDBO runs first, in
    ``opt.mode``); a quarter of the points held out when there are at least 8."""
    from gt_twin.calibration import calibrate as cal
    from gt_twin.calibration import points as pts

    sets = [pts.load_bag(p, eng, mode=opt.mode, namespace=namespace) for p in paths]
    allp = pts.OperatingPoints(np.vstack([s.inputs for s in sets]),
                               np.vstack([s.measured for s in sets]),
                               tuple(f"ref{k}:{i}" for k, s in enumerate(sets) for i in s.ids))
    holdout = 0.25 if len(allp) >= 8 else 0.0
    r = cal.calibrate_multipoint(allp, engine=eng, runs=opt.calibration_runs, mode=opt.mode,
                                 holdout=holdout, seed=opt.seed)
    keep = ("factors", "objective_fit", "objective_fit_default", "rms_rel_error_fit",
            "objective_holdout", "objective_holdout_default", "rms_rel_error_holdout",
            "factors_at_bounds", "uncertainty", "wall_s")
    summ = {k: r[k] for k in keep if k in r}
    summ.update({"method": "calibrate_multipoint", "runs": opt.calibration_runs,
                 "points": len(allp), "holdout_points": len(r.get("holdout_ids", []))})
    return CorrectionFactors.from_mapping(r["factors"]), summ


def learn_reference(paths: Sequence[str | Path | BagData], engine: Engine | None = None,
                    factors: CorrectionFactors | None = None,
                    options: Options | None = None, namespace: str | None = None
                    ) -> Reference:
    """Calibrate on the references (unless ``factors`` are given) and learn the
    discrepancy model on the calibrated twin's residuals of each (after ``settle_s``).
    A reference is a bag path or, with ``factors`` given, :class:`BagData` already read
    (the calibrator's logged window)."""
    opt = options or Options()
    eng = engine if engine is not None else Engine()
    if factors is None:
        if any(isinstance(p, BagData) for p in paths):
            raise InputError("a reference given as data needs its calibration (factors)")
        factors, calib = calibrate_on(paths, eng, opt, namespace)  # type: ignore[arg-type]
    else:
        calib = {"method": "given correction", "factors": factors.as_dict()}
    refs = []
    ms: dict[str, list[float]] = {}
    for p in paths:
        bag = p if isinstance(p, BagData) else load_bag(p, eng, namespace, mode=opt.mode)
        spec = twin_spec(bag, widened(eng), factors, opt)
        _, _, ok, R = baseline(bag, spec)
        rows = ok & (bag.ty >= bag.ty[0] + opt.settle_s)
        refs.append((bag, R, rows))
        for k, c in enumerate(bag.channels):
            ms.setdefault(c, []).append(float(np.mean(R[rows, k] ** 2)) if rows.any()
                                        else math.nan)
    names = [p.source if isinstance(p, BagData) else str(p) for p in paths]
    try:
        disc = DM.learn(refs, refs[0][0].channels)
    except ValueError as exc:
        raise InputError(f"reference {', '.join(names)}: {exc}") from exc
    rms_ = {c: float(math.sqrt(np.nanmean(v))) for c, v in ms.items()}
    spectra: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    after = []
    for bag, R, rows in refs:  # the longest reference's grid; the largest level
        M, _ = disc.predict(disc.features(bag, bag.ty))
        after.append((bag, R - M, rows & np.all(np.isfinite(R), axis=1)))
        dt = float(np.median(np.diff(bag.ty)))
        for k, c in enumerate(bag.channels):
            f, S = residual_spectrum(R[:, k] - M[:, k], rows, dt)
            if c in spectra:
                f0, S0 = spectra[c]
                S = np.maximum(np.interp(f0, f, S), S0) if f0.size >= f.size else \
                    np.maximum(S, np.interp(f, f0, S0))
                f = f0 if f0.size >= f.size else f
            spectra[c] = (f, S)
    return Reference(sources=names, factors=factors, calibration=calib,
                     discrepancy=disc, residual_rms=rms_, spectra=spectra,
                     transient=transient_model(after, refs[0][0].channels),
                     bags=[b for b, _, _ in refs])


def reference_gains(bag: BagData, engine: Engine, opt: Options, ref: Reference,
                    names: Sequence[str]) -> dict[str, Any]:
    """What the candidates ``names`` gain (training likelihood ratio + held-out
    sum-of-squares reduction, as in :func:`gt_twin.gap.scoring.significance_checks`) on
    healthy stretches of the references as long as ``bag``: every full, non-overlapping
    window of each reference, diagnosed against the reference as the bag is. The
    reference is effect-free by definition, so what a candidate gains there is model-form
    structure (dynamics the 5 s discrepancy cannot carry: probe lags, soakage), not an
    effect. Returns {"gains": {label: largest gain}, "windows": n}."""
    span = float(bag.ty[-1] - bag.ty[0]) if bag.ty.size > 1 else 0.0
    sub = replace(opt, candidates=tuple(names), replicates=0, workers=1,
                  reference_windows=False)
    gains: dict[str, float] = {}
    n = 0
    if span <= opt.settle_s or not names:
        return {"gains": gains, "windows": 0}
    for rb in ref.bags:
        t0 = float(rb.ty[0])
        while t0 + span <= float(rb.ty[-1]) + 1e-9:
            try:
                d = diagnose(rb.window(t0, t0 + span), engine, None, sub, reference=ref)
            except (InputError, ValueError):
                t0 += span
                continue
            n += 1
            for sc in d.ranking:
                g = sc.lr_train - sc.dbic + sc.n_params * math.log(max(sc.n_test, 2))
                gains[sc.label] = max(gains.get(sc.label, -math.inf), g)
            t0 += span
    return {"gains": gains, "windows": n}


TRANSIENT_WINDOW_S = 10.0  # s, local mean square of the reference's residual
TRANSIENT_FEATURES = ("dL5", "dI5", "dL30", "dI30")  # input changes (discrepancy features)
TRANSIENT_STEP_S = 1.0  # s, rows of the references the fit uses


def transient_inputs(bag: BagData, t: np.ndarray) -> np.ndarray:
    """Squared changes of load and IGV over the last 5 and 30 s (:data:`TRANSIENT_FEATURES`,
    :func:`gt_twin.gap.discrepancy.operating_point`) at times t, (N, 4)."""
    op = DM.operating_point(bag, t)
    return np.column_stack([op[k] ** 2 for k in TRANSIENT_FEATURES])


def transient_model(refs: Sequence[tuple[BagData, np.ndarray, np.ndarray]],
                    channels: Sequence[str]) -> dict[str, np.ndarray]:
    """How much larger the references' residual after the discrepancy model is in
    transients: per channel the non-negative coefficients b of
    E^2(t) ~ a + sum_k b_k q_k(t) (non-negative least squares, scipy ``nnls``), E^2 the
    local mean square over ``TRANSIENT_WINDOW_S`` and q the squared input changes
    (:func:`transient_inputs`), on rows every ``TRANSIENT_STEP_S`` of every reference
    ``(bag, residual after the model (N, C), rows used)``.

    The discrepancy is fitted on 5 s block means, so dynamics faster than that (a
    thermocouple rake's probe lags, metal heat soakage, the control loops' response to a
    step) are left in its residual, in transients only; a stationary spectrum spreads them
    over the whole bag. ``a`` (the stationary part) is already in the spectrum floor."""
    from scipy.optimize import nnls

    Q, E2 = [], []
    for bag, E, rows in refs:
        dt = float(np.median(np.diff(bag.ty))) if bag.ty.size > 1 else 1.0
        w = max(int(round(TRANSIENT_WINDOW_S / dt)), 1)
        step = max(int(round(TRANSIENT_STEP_S / dt)), 1)
        idx = np.flatnonzero(rows)
        if idx.size < 2 * w:
            continue
        sl = slice(idx[0], idx[-1] + 1)
        e2 = np.column_stack([rolling_mean(np.where(rows[sl], E[sl, k], 0.0) ** 2, w)
                              for k in range(E.shape[1])])
        keep = rows[sl][::step]
        Q.append(transient_inputs(bag, bag.ty[sl][::step])[keep])
        E2.append(e2[::step][keep])
    if not Q:
        return {}
    q = np.vstack(Q)
    e2 = np.vstack(E2)
    scale = np.maximum(q.std(axis=0), 1e-12)
    A = np.column_stack([np.ones(q.shape[0]), q / scale])
    out = {}
    for k, c in enumerate(channels):
        sc = max(float(np.mean(e2[:, k])), 1e-300)
        coef, _ = nnls(A, e2[:, k] / sc)
        out[c] = coef[1:] * sc / scale
    return out


def add_transient(noise: Any, bag: BagData, b: dict[str, np.ndarray]) -> dict[str, Any]:
    """The references' transient excess (:func:`transient_model`) added to the noise
    model's local scale, in place: g(t)^2 + q(t) b / total^2 (the noise level ``total``
    and the spectrum unchanged). Returns per channel the largest added sd (fractions)."""
    if not b:
        return {}
    q = transient_inputs(bag, bag.ty)
    out = {}
    for c, coef in b.items():
        ch = noise.channels.get(c)
        if ch is None or ch.g.size != q.shape[0]:
            continue
        vx = q @ coef
        tot2 = max(noise.total[c] ** 2, 1e-300)
        ch.g = np.sqrt(ch.g ** 2 + vx / tot2)
        out[c] = {"coefficients": [float(v) for v in coef],
                  "max_added_sd": float(math.sqrt(max(float(vx.max()), 0.0)))}
    return out


def level_sd(disc: DM.Discrepancy, noise: Any, rows: np.ndarray) -> dict[str, Any]:
    """The bag-wide level uncertainty per channel (fractions) the noise model needs besides
    the discrepancy draws (:meth:`Discrepancy.draws`).

    The discrepancy's calibrated predictive variance of a 5 s block mean is
    c^2 (x' Sigma_beta x + s^2); the draws carry c^2 x' Sigma_beta x and an offset of
    variance (c^2 - 1) s^2, on the assumption that the in-sample block scatter s^2 is the
    bag's own noise. It is not: the bag's noise realisations have a block-mean variance far
    below s^2 (docs/gap.md §10, session 6), and the held-out block errors the calibration
    measures are slow structure the basis misses, a level over a bag of minutes. The rest,
    s^2 less the noise realisations' own block-mean variance, is added as a level."""
    B = max(int(round(DM.BLOCK_S / max(noise.dt, 1e-9))), 1)
    idx = np.flatnonzero(rows)
    out: dict[str, Any] = {"channels": {}}
    for j, c in enumerate(noise.names):
        m = disc.models[c]
        bm = []
        for Wn in noise.null:
            x = Wn[idx, j]
            x = x[np.isfinite(x)]
            if x.size >= B:
                bm.append(block_mean_square(x, B))
        own = float(np.mean(bm)) if bm else 0.0
        extra = math.sqrt(max(m.fit.s2 - own, 0.0))
        out["channels"][c] = {"block_scatter": math.sqrt(m.fit.s2),
                              "noise_block_rms": math.sqrt(own),
                              "offset_sd_draws": math.sqrt(max(m.c2 - 1.0, 0.0) * m.fit.s2),
                              "added_sd": extra}
    return out


def model_form_where(bag: BagData, M: np.ndarray, V: np.ndarray, rows: np.ndarray,
                     noise: Any, spec: TwinSpec, ref: Reference) -> dict[str, Any]:
    """Where the model-form error (the discrepancy the reference shows) lies on this bag:
    per channel its RMS and mean in noise levels, per load band, and the gas-path
    component its steady mean points to."""
    chans = bag.channels
    per = {}
    for k, c in enumerate(chans):
        m = M[rows, k]
        s = noise.total[c]
        per[c] = {"rms": float(np.sqrt(np.mean(m * m))) if m.size else 0.0,
                  "mean": float(np.mean(m)) if m.size else 0.0,
                  "rms_in_noise": float(np.sqrt(np.mean(m * m)) / s) if m.size else 0.0,
                  "sd_prediction": float(np.sqrt(np.mean(V[rows, k]))) if m.size else 0.0,
                  "reference_residual_rms": ref.residual_rms.get(c)}
    load = bag.ngen_at(bag.ty) / DM.LOAD_REF_W
    lo, hi = ref.discrepancy.ranges["L"]
    edges = np.linspace(lo, hi, 4)
    bands = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = rows & (load >= a) & (load <= b)
        if sel.sum() < 10:
            continue
        bands.append({"load_W": [a * DM.LOAD_REF_W, b * DM.LOAD_REF_W], "rows": int(sel.sum()),
                      "mean": {c: float(np.mean(M[sel, k])) for k, c in enumerate(chans)}})
    worst = max(chans, key=lambda c: per[c]["rms_in_noise"])
    gp = W.gas_path(bag, M, rows, noise, spec)
    comps = gp.get("components") or []
    return {"channels": per, "largest": worst, "load_bands": bands,
            "gas_path": comps[0] if comps else gp.get("note")}


def diagnose(bag: BagData, engine: Engine | None = None,
             factors: CorrectionFactors | None = None, options: Options | None = None,
             executor: Executor | None = None, reference: Reference | None = None
             ) -> Diagnosis:
    """Diagnose the sim-to-real gap of ``bag`` (see the module docstring); with a
    ``reference`` the twin is the reference's calibration and the residuals are taken
    relative to the reference's model-form error (its discrepancy model)."""
    wall0 = time.perf_counter()
    opt = options or Options()
    eng = widened(engine if engine is not None else Engine())
    if reference is not None:
        factors = reference.factors
    spec = twin_spec(bag, eng, factors or CorrectionFactors(), opt)
    base, Ys, ok, R0 = baseline(bag, spec)
    train, test, t_split = split_rows(bag.ty, opt.settle_s, opt.train_fraction)
    rows = train | test
    noise = learn(bag, spec, base, R0, realisations=opt.realisations, seed=opt.seed,
                  mask=rows)
    offset = None
    ref_d: dict[str, Any] | None = None
    tests_raw = None
    if reference is not None:
        disc = reference.discrepancy
        X = disc.features(bag, bag.ty)
        M, V = disc.predict(X)
        tests_raw = noise_tests(bag.ty, R0, noise, rows)  # against pure noise
        draws = disc.draws(X, opt.discrepancy_draws, np.random.default_rng([opt.seed, 68]))
        noise_plain = noise
        noise = augment(noise, draws, rows & ok, note="discrepancy model's prediction error "
                        f"included ({opt.discrepancy_draws} realisations); spectrum at least "
                        "the reference's residual spectrum", floor=reference.spectra)
        transient = add_transient(noise, bag, reference.transient)
        level = level_sd(disc, noise_plain, rows & ok)
        add_level(noise, {c: v["added_sd"] for c, v in level["channels"].items()}, rows & ok)
        offset = np.where(ok[:, None], M, 0.0)
        R0 = np.where(ok[:, None], R0 - offset, R0)
        ref_d = {"bags": reference.sources, "calibration": reference.calibration,
                 "discrepancy": disc.summary(), "level": level, "transient": transient,
                 "coverage": disc.coverage(bag, bag.ty[rows]),
                 "model_form": model_form_where(bag, M, V, rows & ok, noise_plain, spec,
                                                reference),
                 "raw_within_noise": within_noise(tests_raw),
                 "raw_tests": {c: vars(t) for c, t in tests_raw.items()}}
    tests = noise_tests(bag.ty, R0, noise, rows)
    wall_base = time.perf_counter() - wall0
    stop_u = int(min(np.searchsorted(bag.tu, t_split, side="right") + 2, bag.tu.size))
    light = replace(noise, null=[])
    # against a reference, steady-state candidates are fitted up to the discrepancy
    # model's Nyquist frequency (gt_twin.gap.candidates, "Fit band")
    band = 0.5 / DM.BLOCK_S if reference is not None and opt.steady_fit_band else None
    ctx = FitContext(bag=bag, spec=spec, noise=light, base=base, train=train, test=test,
                     stop_u=stop_u, offset=offset, fit_band_hz=band)
    cands = library_candidates(opt.shapes)
    if opt.candidates is not None:
        cands = [c for c in cands if c.name in opt.candidates]
    calib = [c for c in cands if c.name in CALIBRATED]
    tasks = [(ctx, c) for c in cands]
    s0_rep = []
    for k in range(opt.replicates if calib else 0):
        rep = replicate(bag, spec, noise, seed=opt.seed + 17 * k)
        rep_base = run_twin(spec, rep.tu, rep.U)
        ctx_rep = FitContext(bag=rep, spec=spec, noise=light, base=rep_base, train=train,
                             test=test, stop_u=stop_u, fit_band_hz=band)
        R0_rep, _ = ctx_rep.residuals_of(rep_base)
        s0_rep += [sums_of_squares(R0_rep, noise, train, test)] * len(calib)
        tasks += [(ctx_rep, c) for c in calib]
    results = fit_all(tasks, opt.workers, executor)
    fits = results[:len(cands)]
    # gain (training + held-out sums of squares) of each calibrated fit on effect-free data
    lr_null: dict[str, float] = {}
    for f, (s0_tr, s0_te) in zip(results[len(cands):], s0_rep, strict=True):
        lab = f.candidate.label
        s_tr, s_te = sums_of_squares(f.R, noise, train, test)
        lr_null[lab] = max(lr_null.get(lab, -math.inf), (s0_tr - s_tr) + (s0_te - s_te))
    if reference is not None and opt.reference_windows:
        sensor = [c.name for c in calib if c.sensor_only]
        rg = reference_gains(bag, engine if engine is not None else Engine(), opt,
                             reference, sensor)
        for lab, g in rg["gains"].items():
            lr_null[lab] = max(lr_null.get(lab, -math.inf), g)
        ref_d["reference_gains"] = rg  # type: ignore[index]
    S0 = sums_of_squares(R0, noise, train, test)
    null = score("none", "none", {}, {}, 0, R0, R0, S0, noise, train, test)
    ranking = [score(f.candidate.label, f.candidate.name, f.values, dict(f.candidate.options),
                     f.candidate.n_params, f.R, R0, S0, noise, train, test,
                     f.evaluations, f.wall_s, f.status,
                     lr_null=lr_null.get(f.candidate.label)) for f in fits]
    ranking.sort(key=lambda s: s.bic)
    by_label = {f.candidate.label: f for f in fits}

    def after(sc: Score) -> dict:
        return noise_tests(bag.ty, by_label[sc.label].R, noise, rows)

    v, reason, chosen = verdict(ranking, tests, after)
    if ref_d is None:
        reason = f"{reason}; {NO_REFERENCE}"
    else:
        cov = ref_d["coverage"]
        if v == "none" and tests_raw is not None and not within_noise(tests_raw):
            mf = ref_d["model_form"]
            v = "model_form"
            reason = (f"the calibrated twin's residuals are not noise, but they are the "
                      f"reference's at the same operating points (model-form error, largest "
                      f"in {mf['largest']}); nothing changed since the reference")
        elif v == "none":
            reason = f"{reason}; no change since the reference"
        if cov["extrapolating"]:
            reason += (f"; {cov['outside']:.0%} of the rows lie outside the reference's "
                       "load / IGV / ambient range (the discrepancy model extrapolates)")
    tests_d = {c: vars(t) for c, t in tests.items()}
    where, transient = W.analyse(bag, R0, Ys, noise, rows, spec, tests_d)
    info = {
        "source": bag.source, "duration_s": bag.duration_s,
        "bag_read": None if bag.read is None else bag.read.as_dict(),
        "bag_warning": bag.read_warning, "dropped_rows": bag.dropped,
        "input_rate_hz": bag.input_rate_hz, "measurement_rate_hz": bag.measurement_rate_hz,
        "samples": int(bag.ty.size), "split_s": t_split, "train_rows": int(train.sum()),
        "test_rows": int(test.sum()), "model": opt.kind, "mode": opt.mode,
        "channels": list(bag.channels), "inputs": list(bag.inputs), "dstep": opt.dstep,
        "input_smooth_samples": spec.smooth, "input_upsample": spec.upsample,
        "factors": spec.factors.as_dict(), "inputs_outside_envelope": bag.outside,
        "igv_pinned_to_stop": bag.igv_pinned,
        "twin_invalid_rows": int((~ok).sum()), "crashed_chunks": base.crashed_chunks,
        "wall_baseline_s": wall_base, "wall_s": time.perf_counter() - wall0,
        "workers": opt.workers, "within_noise": within_noise(tests),
        "candidates": len(cands), "cpu_count": os.cpu_count(),
    }
    series = {"t": bag.ty, "R0": R0, "Y": bag.Y, "Ys": Ys,
              "train": train, "test": test, "transient": transient}
    d = Diagnosis(verdict=v, reason=reason, ranking=ranking, null=null, where=where,
                  noise=noise.summary(), tests=tests_d, info=info, series=series, context=ctx,
                  identified=chosen, reference=ref_d)
    shown = d.identified or d.best  # the residuals "after": the identified effect, else the best
    series["R_best"] = by_label[shown.label].R if shown is not None else R0
    return d


def diagnose_bag(path: str | Path, correction: str | Path | None = None,
                 options: Options | None = None, engine: Engine | None = None,
                 namespace: str | None = None, executor: Executor | None = None,
                 references: Sequence[str | Path] = ()) -> Diagnosis:
    """Diagnose the bag at ``path`` (the only thing about the case the diagnosis sees), in
    ``options.mode`` (default grid). With ``references`` (healthy bags of the same unit)
    the twin is calibrated on them (or takes ``correction``) and the diagnosis asks what
    changed since (:func:`learn_reference`)."""
    eng = engine if engine is not None else Engine()
    factors = CorrectionFactors.load(correction) if correction else None
    ref = None
    if references:
        ref = learn_reference(references, eng, factors, options, namespace)
    bag = load_bag(path, eng, namespace, mode=(options or Options()).mode)
    return diagnose(bag, eng, factors or CorrectionFactors(), options, executor,
                    reference=ref)


def finite_or_none(x: float) -> float | None:
    return x if isinstance(x, float) and math.isfinite(x) else None


__all__ = ["Diagnosis", "Options", "Reference", "diagnose", "diagnose_bag",
           "learn_reference", "MEASURED"]
