"""Candidate effects: each library effect added to the twin, its parameters fitted.

A :class:`Candidate` is one library effect (:data:`gt_twin.plant.effects.EFFECTS`) with its
categorical options fixed (``sensor_bias`` gives one candidate per channel). Fitting
(:func:`fit_candidate`) minimises the whitened sum of squares of the residuals on the
training split (the first part of the bag in time) with bounded trust-region least squares
(:func:`scipy.optimize.least_squares`, finite-difference Jacobian), started from the best of
a few magnitudes across the effect's blind range. Then the twin + effect is run over the
whole bag and scored on the held-out split (:mod:`gt_twin.gap.scoring`).

Sensor-level candidates (``measured`` hook only) post-process the baseline run (no
re-simulation); input- and model-level ones re-simulate the training part per evaluation.

**Time shapes** (:data:`SHAPES`): where the library's form of an effect lacks a time course
seen in service, an extra parameterisation of the same effect is a candidate of its own
(``Candidate.shape``, label ``name[shape]``; same physics, the library class's hooks, one
more parameter for BIC). Compressor fouling and filter loading approach an asymptote
rather than growing linearly (Kurz & Brun 2001, J. Eng. Gas Turbines Power 123:70:
fouling rates fall as deposits build up; Tarabrin et al. 1998, J. Eng. Gas Turbines Power
120:256: asymptotic fouling model; Meher-Homji, Chaker & Bromley 2004, "Gas turbine axial compressor
fouling and washing", Proc. 33rd Turbomachinery Symp.: fouling levels off between washes): ``sat``,
level(t) = x0 + x_inf (1 - exp(-t / tau_s)), tau_s fitted (log scale); the fouling one
also fits its signature (efficiency and pressure-rise loss per flow loss,
:class:`SaturatingFouling`). A sensor bias that
steps in mid-bag (a transmitter re-ranged, a thermocouple junction opening: ASTM E230 /
IEC 60770 faults) is ``step``: reading x (1 + bias r(t - t_on_s)), r a linear rise over
``STEP_RISE_S`` (so that the onset has a gradient), the onset fitted; started at quarter
points of the training span. ``sat`` is on by default, ``step`` on request
(``library_candidates(shapes=("sat", "step"))``): the benchmarks' effects start at the
bag's start, so it is not measured there. ``const`` (on by default) is the library's own
constant-bias mode of a sensor bias (:func:`gt_twin.plant.effects.make_effect` draws a
constant bias or a drift): a junction or electronics offset is a constant (ASTM E230), a
drift a separate fault (IEC 60770). Fitted as bias + drift alone, a constant bias borrows
a drift from the first 60 % of the bag's model-form wander and extrapolates it into the
held-out 40 % (docs/gap.md §10, session 7).

**Fit band** (``FitContext.fit_band_hz``; an option, ``Options.steady_fit_band``, off by
default: measured in session 9 it sizes level-type effects better, but names fewer effects
right on a fresh seed and raises false alarms on effect-free variants, docs/gap.md §10):
against a reference the residuals are taken
relative to the discrepancy model, which is learned on 5 s block means
(:data:`gt_twin.gap.discrepancy.BLOCK_S`) and so describes the model-form error only up to
their Nyquist frequency, 1 / (2 x 5 s) = 0.1 Hz; above it the residual carries the plant's
own fast dynamics (rake probes with lags of seconds, metal soakage, control loops), which
the twin's candidate signatures do not share in shape. A candidate that changes the steady
operating point (every one but :data:`DYNAMIC_ONLY`) is then fitted on the bins up to that
frequency only (band-spectrum regression, Engle 1974, Int. Econ. Rev. 15:1): the
quasi-steady part that gas-path analysis uses. Fitted over every bin, a fuel-LHV step of
-1.3 % on the variant plant was fitted as -5.1 % with a rate (docs/gap.md §10, session 9).
Session 10 found most of that overshoot elsewhere: residuals were fractions of the noisy
reading, so lowering the twin's prediction shrank the residual's noise and the fit gained
from it in every bin (:mod:`gt_twin.gap.data`, "Residuals"); with the fixed scale the full
band and the band give -1.59 % and -1.44 % on a -0.89 % step. Candidates
whose signature exists only in the dynamics (a sensor lag, heat soakage, wrong inertia or
volume) keep every bin. Scores (:mod:`gt_twin.gap.scoring`) keep every bin either way.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from gt_twin.gap.data import BagData
from gt_twin.gap.noise import PENALTY, NoiseModel
from gt_twin.gap.twin import TwinRun, TwinSpec, apply_measured, at_measurements, run_twin
from gt_twin.model import layout as L
from gt_twin.plant import effects as E

LOG_PARAMS = {"ratio", "tau_s"}  # fitted in log space
TAU_BOUNDS_S = (30.0, 86400.0)  # s, the saturating shapes' time constant
TAU_STARTS_S = (300.0, 3000.0)  # s, its start values (minutes to an hour)


class SaturatingFouling(E.CompressorFouling):
    """Compressor fouling dW(t) = dW0 + dW_inf (1 - exp(-t / tau_s)), a saturating time
    course, with the signature fitted: flow capacity x (1 - dW), efficiency
    x (1 - eta_ratio dW), pressure rise (PR - 1) x (1 - pi_ratio dW).

    The library class fixes eta_ratio at 0.5 and leaves PR alone; measured and simulated
    fouling signatures differ from engine to engine (Mathioudakis, Alexiou, Aretakis &
    Romesis 2024, "Signatures of compressor and turbine faults in gas turbine performance
    diagnostics: a review", Energies 17:3409: the efficiency / flow-capacity deviation ratio
    is not unique to the fault), and deposits lower the pressure ratio too (Meher-Homji,
    Chaker & Bromley 2004; Saravanamuttoo & Lakshminarasimha 1985, ASME 85-GT-153, stage
    stacking of fouled stages). Bounds (:data:`FOUL_RATIO_BOUNDS`) are an assumption, wide
    around those sources' values.
    """

    def loss(self, t_s: float) -> float:
        v = self.values
        return v["dW0"] + v["dW_inf"] * -math.expm1(-max(t_s, 0.0) / v["tau_s"])

    def model_changes(self, t_s, state=None):
        d = self.loss(t_s)
        v = self.values
        return {"p": {L.P_CM_SF_W: 1.0 - d, L.P_CM_SF_ETA: 1.0 - v["eta_ratio"] * d,
                      L.P_CM_SF_PI: 1.0 - v["pi_ratio"] * d}}


# efficiency and (PR - 1) loss per unit flow-capacity loss of the ``sat`` fouling candidate
FOUL_RATIO_BOUNDS = {"eta_ratio": (0.1, 1.5), "pi_ratio": (0.0, 1.5)}
FOUL_RATIO_STARTS = {"eta_ratio": E.CompressorFouling.ETA_RATIO, "pi_ratio": 0.0}


class SaturatingFilter(E.InletFilterDp):
    """Inlet filter loss dP(t) = dP0 + dP_inf (1 - exp(-t / tau_s)) (Pa at design flow;
    the library class's flow law)."""

    def reset(self) -> None:
        self._at = E.InletFilterDp(E.EFFECTS["inlet_filter_dp"], {"dP": 0.0})

    def model_changes(self, t_s, state=None):
        v = self.values
        self._at.values["dP"] = v["dP0"] + v["dP_inf"] * -math.expm1(-max(t_s, 0.0)
                                                                    / v["tau_s"])
        return self._at.model_changes(t_s, state)


STEP_RISE_S = 2.0  # s, rise of the fitted bias step
ONSET_BOUNDS_S = (0.0, 7200.0)  # s after the bag's start


class SteppedBias(E.SensorBias):
    """A bias on one channel from ``t_on_s`` (s) on: reading x (1 + bias r), r rising
    linearly from 0 to 1 over ``STEP_RISE_S``."""

    def measured(self, t_s, y_si, dt):
        ch = self.options["channel"]
        r = min(max((t_s - self.values["t_on_s"]) / STEP_RISE_S, 0.0), 1.0)
        return {**y_si, ch: y_si[ch] * (1.0 + self.values["bias"] * r)}


class ConstantBias(E.SensorBias):
    """A constant bias on one channel: reading x (1 + bias)."""

    def measured(self, t_s, y_si, dt):
        ch = self.options["channel"]
        return {**y_si, ch: y_si[ch] * (1.0 + self.values["bias"])}


# (effect, shape): parameters, bounds, class
SHAPES: dict[tuple[str, str], tuple[tuple[str, ...], tuple[tuple[float, float], ...],
                                    type[E.Effect]]] = {
    ("compressor_fouling", "sat"): (("dW0", "dW_inf", "tau_s", "eta_ratio", "pi_ratio"),
                                    ((0.0, 0.08), (0.0, 0.08), TAU_BOUNDS_S,
                                     FOUL_RATIO_BOUNDS["eta_ratio"],
                                     FOUL_RATIO_BOUNDS["pi_ratio"]),
                                    SaturatingFouling),
    ("inlet_filter_dp", "sat"): (("dP0", "dP_inf", "tau_s"),
                                 ((0.0, 3000.0), (0.0, 3000.0), TAU_BOUNDS_S),
                                 SaturatingFilter),
    ("sensor_bias", "step"): (("bias", "t_on_s"), ((-0.05, 0.05), ONSET_BOUNDS_S),
                              SteppedBias),
    ("sensor_bias", "const"): (("bias",), ((-0.05, 0.05),), ConstantBias),
}
DEFAULT_SHAPES = ("sat", "const")
# effects with no steady-state signature: fitted over every frequency bin even in a fit band
DYNAMIC_ONLY = ("tc_lag", "heat_soakage", "wrong_J", "wrong_V4")
MAX_NFEV_MODEL = 8
MAX_NFEV_SENSOR = 40


@dataclass(frozen=True)
class Candidate:
    """One library effect with fixed options; ``label`` names it in the ranking."""

    name: str
    options: tuple[tuple[str, str], ...] = ()
    shape: str = ""  # "" the library's form; else a key of SHAPES (name, shape)

    @property
    def spec(self) -> E.EffectSpec:
        s = E.EFFECTS[self.name]
        if not self.shape:
            return s
        params, bounds, _ = SHAPES[(self.name, self.shape)]
        return replace(s, params=params, bounds=bounds)

    @property
    def label(self) -> str:
        tags = [v for _, v in self.options] + ([self.shape] if self.shape else [])
        return f"{self.name}[{','.join(tags)}]" if tags else self.name

    @property
    def sensor_only(self) -> bool:
        return set(self.spec.hooks) <= {"measured"}

    @property
    def dynamic_only(self) -> bool:
        """The effect changes only the dynamics (no steady-state signature)."""
        return self.name in DYNAMIC_ONLY

    @property
    def n_params(self) -> int:
        """Fitted parameters plus one for a categorical choice (BIC penalty)."""
        return len(self.spec.params) + (1 if self.options else 0)

    def effect(self, values: dict[str, float]) -> E.Effect:
        if self.shape:
            return SHAPES[(self.name, self.shape)][2](self.spec, values, dict(self.options))
        return E.build_effect(self.name, values, **dict(self.options))

    def null_values(self) -> dict[str, float]:
        """Parameter values with no effect (ratio 1, everything else 0 or its bound)."""
        out = {}
        for p, (lo, hi) in self.spec.bounds_dict.items():
            v = 1.0 if p in LOG_PARAMS else 0.0
            out[p] = min(max(v, lo), hi)
        return out

    def starts(self, span_s: float = 0.0) -> list[dict[str, float]]:
        """Start values: the ends of the blind magnitude range (both signs when signed);
        a step's onset at the quarter points of ``span_s`` (s, the training span)."""
        s = self.spec
        mags = list(s.magnitude_range)
        if s.signed:
            mags += [-m for m in mags]
        out = []
        if self.shape == "step":
            return [{"bias": m, "t_on_s": q * span_s} for m in mags for q in (0.25, 0.5, 0.75)]
        if self.shape == "const":
            return [{"bias": m} for m in mags]
        if self.shape:  # the asymptote at the range's ends, tau at its starts
            p0, pinf, ptau = self.spec.params[:3]
            extra = {p: FOUL_RATIO_STARTS[p] for p in self.spec.params[3:]}
            return [{p0: 0.0, pinf: m, ptau: tau, **extra} for m in mags
                    for tau in TAU_STARTS_S]
        for m in mags:
            if self.name == "sensor_bias":
                out.append({"bias": m, "drift": 0.0})
                continue
            try:
                out.append(E.make_effect(self.name, m, seed=0).values)
            except Exception:  # noqa: BLE001 - a start outside the bounds is skipped
                continue
        return out


def library_candidates(shapes: Sequence[str] = DEFAULT_SHAPES) -> list[Candidate]:
    """Every library effect; effects with options expand into one candidate per choice;
    also the extra time ``shapes`` of :data:`SHAPES` (default ``sat``, ``const``; () none)."""
    out = []
    for name, s in E.EFFECTS.items():
        opts: list[tuple[tuple[str, str], ...]] = [()]
        if s.options:
            (opt, choices), = s.options
            opts = [((opt, c),) for c in choices]
        out += [Candidate(name, o) for o in opts]
        out += [Candidate(name, o, sh) for (n, sh) in SHAPES if n == name and sh in shapes
                for o in opts]
    return out


# ---------------------------------------------------------------------- parametrisation
def _to_z(c: Candidate, v: dict[str, float]) -> np.ndarray:
    z = []
    for p, (lo, hi) in c.spec.bounds_dict.items():
        x = min(max(v[p], lo), hi)
        if p in LOG_PARAMS:
            z.append((math.log(x) - math.log(lo)) / (math.log(hi) - math.log(lo)))
        else:
            z.append((x - lo) / (hi - lo))
    return np.array(z)


def _from_z(c: Candidate, z: np.ndarray) -> dict[str, float]:
    v = {}
    for k, (p, (lo, hi)) in enumerate(c.spec.bounds_dict.items()):
        zk = min(max(float(z[k]), 0.0), 1.0)
        if p in LOG_PARAMS:
            v[p] = math.exp(math.log(lo) + zk * (math.log(hi) - math.log(lo)))
        else:
            v[p] = lo + zk * (hi - lo)
    return v


# ---------------------------------------------------------------------- context
@dataclass
class FitContext:
    """Everything a candidate fit needs (picklable, sent to worker processes)."""

    bag: BagData
    spec: TwinSpec
    noise: NoiseModel
    base: TwinRun
    train: np.ndarray  # bool over measurement rows
    test: np.ndarray
    stop_u: int  # input stamps covering the training rows (model-level fits)
    cache: dict = field(default_factory=dict, repr=False)
    # the reference's model-form error at each measurement row (N, C; fractions), taken off
    # every residual (gt_twin.gap.discrepancy); None without a reference
    offset: np.ndarray | None = None
    # Hz: steady-state candidates are fitted on the frequencies up to this (module doc);
    # None: every frequency
    fit_band_hz: float | None = None

    def band_of(self, cand: Candidate) -> float | None:
        """The fit band (Hz) of ``cand``: None (every bin) for dynamic-only effects."""
        return None if cand.dynamic_only else self.fit_band_hz

    def residuals_of(self, run: TwinRun) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (fractions) and validity at the measurement rows the run covers."""
        rows = self.bag.ty <= run.t[-1] + 1e-9
        Ys, ok = at_measurements(run, self.bag.ty[rows])
        R = np.full(self.bag.Y.shape, np.nan)
        R[rows] = self.bag.residuals(Ys, rows)
        okf = np.zeros(self.bag.ty.size, dtype=bool)
        okf[rows] = ok
        if self.offset is not None:
            R[rows] -= self.offset[rows]
        R[rows & ~okf] = PENALTY
        return R, okf

    def run(self, cand: Candidate, values: dict[str, float], full: bool) -> TwinRun:
        eff = cand.effect(values)
        if cand.sensor_only:
            Y = apply_measured([eff], self.base.t, self.base.Y, self.spec.measured)
            return TwinRun(t=self.base.t, Y=Y, ok=self.base.ok,
                           crashed_chunks=self.base.crashed_chunks, wall_s=0.0)
        return run_twin(self.spec, self.bag.tu, self.bag.U, [eff],
                        stop=None if full else self.stop_u, abort=not full)



@dataclass
class FitResult:
    """A fitted candidate: parameters, training cost, full-run residuals, counters."""

    candidate: Candidate
    values: dict[str, float]
    cost_train: float  # whitened sum of squares on the training rows (in the fit band)
    R: np.ndarray  # residuals over the whole bag at the fitted values
    evaluations: int
    wall_s: float
    status: str = "ok"
    message: str = ""


def _cost_vector(ctx: FitContext, cand: Candidate, values: dict[str, float]) -> np.ndarray:
    run = ctx.run(cand, values, full=False)
    R, _ = ctx.residuals_of(run)
    return ctx.noise.whiten(R, ctx.train, ctx.band_of(cand)).ravel()


def fit_candidate(ctx: FitContext, cand: Candidate) -> FitResult:
    """Fit ``cand``'s parameters on the training rows; residuals of the full run."""
    wall0 = time.perf_counter()
    nfev = 0
    cache: dict[tuple, np.ndarray] = {}

    def fun(z: np.ndarray) -> np.ndarray:
        nonlocal nfev
        key = tuple(np.round(z, 12))
        if key not in cache:
            nfev += 1
            cache[key] = _cost_vector(ctx, cand, _from_z(cand, z))
        return cache[key]

    span = float(ctx.bag.ty[ctx.train][-1] - ctx.bag.ty[0]) if ctx.train.any() else 0.0
    starts = [_to_z(cand, v) for v in cand.starts(span)]
    best_z, best_c = None, math.inf
    for z0 in starts:
        c = float(np.sum(fun(z0) ** 2))
        if c < best_c:
            best_z, best_c = z0, c
    if best_z is None:
        best_z = _to_z(cand, cand.null_values())
    status, message = "ok", ""
    try:
        res = least_squares(fun, best_z, bounds=(0.0, 1.0), method="trf", diff_step=1e-3,
                            x_scale=1.0, max_nfev=MAX_NFEV_SENSOR if cand.sensor_only
                            else MAX_NFEV_MODEL, xtol=1e-6, ftol=1e-8)
        z = res.x
        if 2.0 * res.cost > best_c:
            z = best_z
        message = str(res.message)
    except Exception as exc:  # noqa: BLE001 - a failed fit is reported, not fatal
        z, status, message = best_z, "failed", f"{type(exc).__name__}: {exc}"
    values = _from_z(cand, z)
    cost = float(np.sum(fun(z) ** 2))
    full = ctx.run(cand, values, full=True)
    R, _ = ctx.residuals_of(full)
    return FitResult(candidate=cand, values=values, cost_train=cost, R=R, evaluations=nfev + 1,
                     wall_s=time.perf_counter() - wall0, status=status, message=message)
