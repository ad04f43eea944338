"""The twin driven by a bag's inputs, optionally with candidate effects from the library.

One function, :func:`run_twin`, serves the baseline residuals and every candidate model:

- input-level effects (``actual_inputs`` hook: LHV drift, IGV offset / lag) map the recorded
  inputs to the inputs the candidate plant sees, once for the whole series;
- model-level effects (``model_changes`` hook: fouling, erosion, losses, humidity, J, V4)
  run inside :class:`gt_twin.plant.effected.EffectedModel`, the class the plant simulator
  uses, applied at chunk boundaries (every ``chunk_s``; 2 s for state-dependent effects);
  between boundaries the jitted :func:`gt_twin.model.dynamics.simulate` integrates with
  zero-order hold, exactly as the twin runtime does;
- sensor-level effects (``measured`` hook: bias, drift, thermocouple lag, heat soakage) act
  on the simulated outputs afterwards, without re-simulation (:func:`apply_measured`).

The twin runs in the spec's ``mode``: ``grid`` (inputs T0 P0 Wf IGV n, the measured speed
the boundary condition; compared T3 P3 T7 P7 Ngen) or ``island`` (the paper's: T0 P0 Wf
Ngen IGV in, n integrated; compared T3 P3 T7 P7 n).
The first trim is taken at the mean input of the first ``trim_window_s`` (a trim at one noisy
sample starts the twin's slow speed mode off by the fuel-meter noise of that sample); where
the island-mode Newton stalls near its fold, it is warm-started from the load-mode root at
3000 rpm (``EffectedModel.trim_at_speed``).
A chunk in which the dynamic kernel raises (seen when the twin's speed collapses far outside
the envelope) is marked failed (NaN) and the model is re-trimmed at the next chunk.
Outputs are SI at the input stamps; :func:`at_measurements` interpolates them linearly to
the measurement stamps, as the runtime answers a measurement between two twin samples.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from gt_twin.model import layout as L
from gt_twin.model.correction import CorrectionFactors
from gt_twin.model.dynamics import simulate
from gt_twin.model.engine import Engine, Envelope
from gt_twin.plant import effects as E
from gt_twin.plant.effected import EffectedModel, apply_measured_series, merge_changes

INPUTS = L.INPUT_NAMES
MEASURED = L.MEASURED
OK_CODES = (0, 1, 5)  # ok, substepped, reset (see gt_twin.model.dynamics.STATUS_NAMES)
ABORT_CHUNK_S = 10.0  # s, chunk length of candidate runs (they stop at the first bad one)
ABORT_SPEED_DEV = 0.15  # a candidate run stops when the twin's speed leaves +-15 % of its trim
ENVELOPE_MARGIN = 0.01  # fraction of each input range added on both sides for the diagnosis


def widened(engine: Engine, margin: float = ENVELOPE_MARGIN) -> Engine:
    """A shallow copy of ``engine`` whose input envelope is wider by ``margin`` of each span.

    Recorded inputs carry sensor noise; at a vane stop half of the IGV samples fall outside
    [57, 86] deg. Rejecting or clipping them would bias the twin; the maps are smooth there.
    """
    ranges = {}
    for k, (lo, hi) in engine.envelope.ranges.items():
        d = 0.0 if k == "n" else margin * (hi - lo)
        ranges[k] = (lo - d, hi + d)
    other = copy.copy(engine)
    other.envelope = Envelope(ranges)
    return other


@dataclass(frozen=True)
class TwinSpec:
    """The twin being diagnosed: engine, calibration, model kind and step (s)."""

    engine: Engine
    factors: CorrectionFactors
    kind: str = "icv"
    dstep: float = 0.1
    chunk_s: float = 60.0  # chunk of one jitted run (crash containment), s
    state_chunk_s: float = 2.0  # chunk for state- or time-dependent model changes, s
    smooth: int = 1  # samples of the zero-phase moving average on the inputs (1 = none)
    trim_window_s: float = 20.0  # the first trim uses the mean input over this window, s
    upsample: int = 1  # linear interpolation of the inputs onto a grid this many times finer
    mode: str = "island"  # "grid": n in, Ngen compared; "island": Ngen in, n compared

    @property
    def inputs(self) -> tuple[str, ...]:
        """The boundary conditions (columns of the input matrix), SI."""
        return L.inputs_for(self.mode)

    @property
    def measured(self) -> tuple[str, ...]:
        """The simulated and compared channels (columns of ``TwinRun.Y``), SI."""
        return L.measured_for(self.mode)


@dataclass
class TwinRun:
    """Simulated sensor-level outputs ``Y`` (N, 5; the spec's ``measured``) SI at the twin's
    stamps ``t``; ``ok``."""

    t: np.ndarray
    Y: np.ndarray
    ok: np.ndarray
    crashed_chunks: int
    wall_s: float


def upsample_inputs(t: np.ndarray, U: np.ndarray, factor: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Inputs linearly interpolated onto a grid ``factor`` times finer (same end points).

    A 1 Hz bag holds snapshots of inputs that the plant's 10 Hz controls changed between
    samples; a zero-order hold of the snapshots makes a transient error the twin would
    show as a residual, the linear interpolation between snapshots much less.
    """
    if factor <= 1 or t.size < 2:
        return t, U
    s = np.arange((t.size - 1) * factor + 1) / factor
    tf = np.interp(s, np.arange(t.size), t)
    Uf = np.column_stack([np.interp(tf, t, U[:, j]) for j in range(U.shape[1])])
    return tf, Uf


def hooks(effect: E.Effect) -> set[str]:
    return set(effect.spec.hooks)


# ---------------------------------------------------------------------- fast filters
@njit(cache=True)
def lag_series(t: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    """First-order lag of u(t) (linear between samples), started at u[0]; as ``lag_step``.

    A non-finite sample gives NaN and leaves the filter where it was (a twin gap does not
    poison the rest of the series).
    """
    n = u.size
    x = np.empty(n)
    if n == 0:
        return x
    if tau <= 0.0:
        x[:] = u
        return x
    xp = np.nan
    up = np.nan
    tp = 0.0
    for i in range(n):
        if not np.isfinite(u[i]):
            x[i] = np.nan
            continue
        if not np.isfinite(xp):
            xp = u[i]
        else:
            h = t[i] - tp
            if h > 0.0:
                a = math.exp(-h / tau)
                s = (u[i] - up) / h
                xp = u[i] - s * tau + (xp - up + s * tau) * a
        x[i] = xp
        up = u[i]
        tp = t[i]
    return x


def apply_measured(effects: Sequence[E.Effect], t: np.ndarray, Y: np.ndarray,
                   names: Sequence[str] = MEASURED) -> np.ndarray:
    """Sensor-level effects on simulated outputs Y (N, 5; columns ``names``) at times t (s
    since origin).

    Vectorised for the library's sensor effects (same arithmetic as their hooks); any other
    effect goes through :func:`gt_twin.plant.effected.apply_measured_series`.
    """
    out = Y.copy()
    for e in effects:
        if isinstance(e, E.TcLag):
            j = list(names).index("T7")
            out[:, j] = lag_series(t, out[:, j], e.values["tau"])
        elif isinstance(e, E.SensorBias) and set(e.values) <= {"bias", "drift"}:
            # the library's bias + drift, or its constant mode (candidates.ConstantBias);
            # other time shapes (a step) go through their own hook below
            j = list(names).index(e.options["channel"])
            out[:, j] *= (1.0 + e.values["bias"]
                          + e.values.get("drift", 0.0) * np.maximum(t, 0) / 3600)
        elif isinstance(e, E.HeatSoakage):
            for ch in e.CHANNELS:
                j = list(names).index(ch)
                m = lag_series(t, out[:, j], e.values["tau"])
                out[:, j] = out[:, j] - e.values["frac"] * (out[:, j] - m)
        else:
            d = apply_measured_series([e], t, {c: out[:, k] for k, c in enumerate(names)})
            out = np.column_stack([d[c] for c in names])
    return out


def apply_inputs(effects: Sequence[E.Effect], t: np.ndarray, U: np.ndarray,
                 names: Sequence[str] = INPUTS) -> np.ndarray:
    """Input-level effects: recorded inputs U (N, 5; columns ``names``) SI -> what the
    candidate plant sees."""
    names = tuple(names)
    out = U.copy()
    for e in effects:
        e.reset()
        if isinstance(e, E.FuelLhvDrift):
            j = names.index("Wf")
            out[:, j] *= 1.0 + e.values["dLHV"] + e.values["dLHV_rate"] * np.maximum(t, 0) / 3600
        elif isinstance(e, E.IgvOffset):
            j = names.index("IGV")
            target = np.clip(out[:, j] + e.values["offset"], E.IGV_MIN_RAD, E.IGV_MAX_RAD)
            out[:, j] = lag_series(t, target, e.values["tau"])
        else:
            for i in range(out.shape[0]):
                u = e.actual_inputs(float(t[i]), dict(zip(names, out[i].tolist(),
                                                          strict=True)))
                out[i] = [u[c] for c in names]
    return out


# ---------------------------------------------------------------------- the run
def smooth_inputs(U: np.ndarray, w: int) -> np.ndarray:
    """Zero-phase (centred) moving average of every input over w samples (odd, edges shorter).

    The recorded inputs carry instrument noise that the twin would turn into output noise
    (and that low-pass candidates could then "explain"); the true inputs are smooth on a
    1 s scale (governor, IGV rate limit, 1 MW/s load steps), so the diagnosis drives the
    twin with the smoothed readings.
    """
    w = int(w)
    if w <= 1:
        return U
    w += 1 - w % 2
    c = np.cumsum(np.vstack([np.zeros((1, U.shape[1])), U]), axis=0)
    n = U.shape[0]
    i = np.arange(n)
    lo = np.clip(i - w // 2, 0, n)
    hi = np.clip(i + w // 2 + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _changes_vary(effects: Sequence[E.Effect], t_end: float) -> bool:
    if any(e.uses_state for e in effects):
        return True
    return merge_changes(effects, 0.0) != merge_changes(effects, t_end)


def _chunks(t: np.ndarray, chunk_s: float) -> list[tuple[int, int]]:
    """Index ranges [i0, i1] (inclusive ends shared by neighbours) of about chunk_s each."""
    edges = [0]
    nxt = t[0] + chunk_s
    for i in range(1, t.size):
        if t[i] >= nxt:
            edges.append(i)
            nxt = t[i] + chunk_s
    if edges[-1] != t.size - 1:
        edges.append(t.size - 1)
    return list(zip(edges[:-1], edges[1:], strict=True))


def _u(row: np.ndarray, names: Sequence[str] = INPUTS) -> dict[str, float]:
    return {c: float(v) for c, v in zip(names, row, strict=True)}


def _trim(em: EffectedModel, t: float, row: np.ndarray, Y: np.ndarray, ok: np.ndarray,
          i: int) -> bool:
    """Trim at the inputs ``row`` (the model's input order); in island mode, where Newton
    stalls near the speed-mode fold (a point the plant does hold at 3000 rpm), warm-start it
    from the load-mode root at 3000 rpm. On success the trim's outputs are row ``i`` of
    ``Y`` (and ``ok[i]``)."""
    if not em.trim(t, _u(row, em.input_names)).ok:
        if em.mode == "grid":  # the speed is given: no fold to step around
            return False
        try:
            rep, _ = em.trim_at_speed(t, _u(row))
        except Exception:  # noqa: BLE001 - no steady point at all: the rows stay invalid
            return False
        if not rep.ok:
            return False
    y = em.true_measurements()
    Y[i] = [y[c] for c in em.measured]
    ok[i] = True
    return True


def run_twin(spec: TwinSpec, t: np.ndarray, U: np.ndarray,
             effects: Sequence[E.Effect] = (), stop: int | None = None,
             abort: bool = False) -> TwinRun:
    """Simulate the twin (+ effects) over input stamps t[:stop] (s since origin), U SI.

    ``U`` columns: ``spec.inputs``; outputs ``spec.measured``.
    ``abort``: give up at the first failed chunk (kernel error, failed trim, or most steps
    rejected) and leave the rest NaN; candidate fits use it (such parameters are hopeless
    and a collapsed twin is slow to step), the baseline re-trims and goes on. Candidate runs
    go in ``ABORT_CHUNK_S`` chunks and (island mode) also stop when the twin's speed leaves
    +-``ABORT_SPEED_DEV`` of its first trim.
    """
    names = spec.inputs
    meas = spec.measured
    wall0 = time.perf_counter()
    n = t.size if stop is None else min(int(stop), t.size)
    Ua = smooth_inputs(U, spec.smooth)[:n]
    t, Ua = upsample_inputs(np.asarray(t[:n], dtype=float), Ua, spec.upsample)
    n = t.size
    inp = [e for e in effects if "inputs" in hooks(e)]
    mod = [e for e in effects if "model" in hooks(e)]
    sen = [e for e in effects if "measured" in hooks(e)]
    Ua = apply_inputs(inp, t, Ua, names) if inp else Ua
    em = EffectedModel(mod, spec.engine, kind=spec.kind, factors=spec.factors,
                       dstep=spec.dstep, t_origin=0.0, mode=spec.mode)
    varying = bool(mod) and _changes_vary(mod, float(t[-1]))
    chunk = spec.state_chunk_s if varying else spec.chunk_s
    if abort:
        chunk = min(chunk, ABORT_CHUNK_S)
    Y = np.full((n, len(meas)), np.nan)
    ok = np.zeros(n, dtype=bool)
    crashed = 0
    first = t <= t[0] + spec.trim_window_s
    trimmed = _trim(em, float(t[0]), Ua[first].mean(axis=0), Y, ok, 0)
    speed = "n" in meas  # island: the twin integrates its speed, which can run away
    n_trim = Y[0, meas.index("n")] if speed else math.nan
    for i0, i1 in _chunks(t, chunk):
        if abort and not trimmed:
            break
        if not trimmed:
            trimmed = _trim(em, float(t[i1]), Ua[i1], Y, ok, i1)
            continue
        if varying:
            em._apply(merge_changes(mod, float(t[i0]), em._state_for_effects()))
        try:
            r = simulate(em.model, t[i0:i1 + 1], Ua[i0:i1 + 1], trim=False, channels=meas)
        except (ZeroDivisionError, FloatingPointError, ValueError):
            crashed += 1
            if abort:
                break
            em = EffectedModel(mod, spec.engine, kind=spec.kind, factors=spec.factors,
                               dstep=spec.dstep, t_origin=0.0, mode=spec.mode)
            trimmed = _trim(em, float(t[i1]), Ua[i1], Y, ok, i1)
            continue
        for k, c in enumerate(meas):
            Y[i0 + 1:i1 + 1, k] = r[c][1:]
        ok[i0 + 1:i1 + 1] = np.isin(r["status"][1:], OK_CODES)
        if abort and not ok[i0 + 1:i1 + 1].mean() >= 0.5:
            Y[i0 + 1:i1 + 1] = np.nan
            break
        if abort and speed and abs(Y[i1, meas.index("n")] / n_trim - 1.0) > ABORT_SPEED_DEV:
            break  # the twin's speed runs away: hopeless parameters (rest stays NaN)
    if sen:
        Y = apply_measured(sen, t, Y, meas)
    return TwinRun(t=t, Y=Y, ok=ok, crashed_chunks=crashed,
                   wall_s=time.perf_counter() - wall0)


def at_measurements(run: TwinRun, ty: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twin outputs and validity at measurement stamps ty (linear between twin samples)."""
    n = run.Y.shape[0]
    tu = run.t
    k = np.clip(np.searchsorted(tu, ty, side="right") - 1, 0, max(n - 2, 0))
    w = np.clip((ty - tu[k]) / np.maximum(tu[k + 1] - tu[k], 1e-12), 0.0, 1.0)[:, None]
    Ys = run.Y[k] * (1.0 - w) + run.Y[k + 1] * w
    exact = w[:, 0] == 0.0
    Ys[exact] = run.Y[k[exact]]
    ok = run.ok[k] & (run.ok[k + 1] | exact) & (ty <= tu[-1] + 1e-9) & (ty >= tu[0])
    return Ys, ok & np.all(np.isfinite(Ys), axis=1)
