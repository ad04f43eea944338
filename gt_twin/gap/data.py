"""A plant bag as arrays for the gap diagnosis: input and measurement series in SI.

:func:`load_bag` reads ``plant/inputs`` and ``plant/measurements`` with
:func:`gt_twin.bagio.read_plant_series` and keeps

- the input stamps and the boundary conditions the twin is driven with (zero-order hold
  between input stamps, as the twin runtime does), in the mode's order
  (:func:`gt_twin.model.layout.inputs_for`): island ``T0 P0 Wf Ngen IGV``, grid
  ``T0 P0 Wf IGV n`` with n the measured speed of ``plant/measurements`` held between its
  samples (or ``plant/inputs``' own ``n`` channel when it has one);
- the measurement stamps and the compared channels (SI): island ``T3 P3 T7 P7 n``, grid
  ``T3 P3 T7 P7 Ngen`` with Ngen the recorded ``plant/inputs`` Ngen held at the measurement
  stamps (the contract of docs/contracts "Operating mode");
- the recorded Ngen at the input stamps (``ngen``, both modes: regimes and load bands);
- any extra input channels (``humidity``, ``dP_filter``, ``P_back``, ...) for signatures.

**Residuals** (:meth:`BagData.residuals`) are fractions of :attr:`BagData.scale`, a
centred moving mean of each channel's readings over :data:`SCALE_S`, not of the reading
itself: divided by the noisy reading, (y - y_twin) / y carries the noise n as
(n / y)(y_twin / y), so any candidate that lowers the twin's prediction by a fraction b also
shrinks the residual's noise by b and gains about 2 b of the whitened noise sum of squares
(docs/gap.md §10, session 10: on the variant plant a -0.84 % T7 bias was fitted as -3.8 %,
a -0.89 % fuel-LHV step as -3.4 %; with the 10 s scale -1.19 % and -1.59 %). The 10 s mean
carries about a tenth of the noise's amplitude at 10 Hz and does not depend on the
candidate.

Times are seconds since the first input stamp (``origin_ns``). Inputs outside the engine's
envelope are counted per channel (``outside``); they are not clipped (clipping the IGV noise
at a vane stop biases the input), the diagnosis runs the twin on an envelope widened by
:data:`gt_twin.gap.twin.ENVELOPE_MARGIN` instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from gt_twin.bagio import NamedSeries, ReadReport, read_plant_series
from gt_twin.errors import BagError
from gt_twin.model import layout as L
from gt_twin.model.engine import Engine
from gt_twin.units import RPM_PER_RAD_S

INPUTS = L.INPUT_NAMES  # the plant's input channels (island order)
MEASURED = L.MEASURED  # the plant's measured channels (island order)
MODES = L.MODES
SCALE_S = 10.0  # s, window of the measurement scale residuals are fractions of


def measurement_scale(ty: np.ndarray, Y: np.ndarray, window_s: float = SCALE_S
                      ) -> np.ndarray:
    """Centred moving mean (N, C) of each channel's finite readings over ``window_s``
    (edges: shorter windows; NaN where a window holds no finite reading)."""
    dt = float(np.median(np.diff(ty))) if ty.size > 1 else 1.0
    w = max(int(round(window_s / dt)) | 1, 1) if dt > 0 else 1
    fin = np.isfinite(Y)
    c = np.concatenate([np.zeros((1, Y.shape[1])), np.cumsum(np.where(fin, Y, 0.0), axis=0)])
    k = np.concatenate([np.zeros((1, Y.shape[1])), np.cumsum(fin, axis=0)])
    i = np.arange(Y.shape[0])
    lo, hi = np.clip(i - w // 2, 0, Y.shape[0]), np.clip(i - w // 2 + w, 0, Y.shape[0])
    n = k[hi] - k[lo]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), np.nan)


@dataclass
class BagData:
    """Arrays of one bag (SI). ``U`` (Nu, 5) at ``tu`` in ``inputs`` order; ``Y`` (Ny, 5)
    at ``ty`` (s) in ``channels`` order (both per ``mode``)."""

    tu: np.ndarray
    U: np.ndarray
    ty: np.ndarray
    Y: np.ndarray
    mode: str = "island"
    ngen: np.ndarray | None = None  # recorded Ngen (W) at tu; None: U's Ngen column
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # at tu
    origin_ns: int = 0
    source: str = ""
    outside: dict[str, int] = field(default_factory=dict)  # samples outside the envelope
    dropped: int = 0  # measurement rows without a finite value in any channel
    igv_pinned: int = 0  # IGV readings set to the stop angle (see pin_igv_stops)
    read: ReadReport | None = None  # what the bag reader read and lost

    @cached_property
    def scale(self) -> np.ndarray:
        """(Ny, 5) the readings' 10 s moving mean: residuals are fractions of it (module
        doc)."""
        return measurement_scale(self.ty, self.Y)

    def residuals(self, Ys: np.ndarray, rows: np.ndarray | slice = slice(None)
                  ) -> np.ndarray:
        """(Y - Ys) / scale on ``rows`` (fractions; non-finite where either is)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return (self.Y[rows] - Ys) / self.scale[rows]

    @property
    def read_warning(self) -> str:
        """'' when the whole bag was read, else what was not."""
        lost = self.read.loss_note() if self.read is not None else ""
        return f"bag partly read: {lost} - diagnosed what was intact" if lost else ""

    @property
    def duration_s(self) -> float:
        return float(max(self.tu[-1], self.ty[-1]) - min(self.tu[0], self.ty[0]))

    @property
    def input_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.tu))) if self.tu.size > 1 else math.nan

    @property
    def measurement_rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.ty))) if self.ty.size > 1 else math.nan

    @property
    def inputs(self) -> tuple[str, ...]:
        """Names of the columns of ``U`` (the twin's boundary conditions in this mode)."""
        return L.inputs_for(self.mode)

    @property
    def channels(self) -> tuple[str, ...]:
        """Names of the columns of ``Y`` (the compared channels in this mode)."""
        return L.measured_for(self.mode)

    def input(self, name: str) -> np.ndarray:
        """Input column ``name`` at tu; ``Ngen`` is the recorded power in both modes."""
        if name == "Ngen" and "Ngen" not in self.inputs:
            assert self.ngen is not None
            return self.ngen
        return self.U[:, self.inputs.index(name)]

    def measured(self, name: str) -> np.ndarray:
        return self.Y[:, self.channels.index(name)]

    def ngen_at(self, t: np.ndarray) -> np.ndarray:
        """Recorded Ngen (W) at times t (zero-order hold)."""
        k = np.searchsorted(self.tu, t, side="right") - 1
        return self.input("Ngen")[np.clip(k, 0, self.tu.size - 1)]

    def inputs_at(self, t: np.ndarray) -> np.ndarray:
        """Zero-order-hold inputs at times t (s): the last input stamped at or before t."""
        k = np.searchsorted(self.tu, t, side="right") - 1
        return self.U[np.clip(k, 0, self.tu.size - 1)]

    def window(self, t0: float, t1: float) -> BagData:
        """The part of the bag with stamps in [t0, t1] (s)."""
        su = (self.tu >= t0) & (self.tu <= t1)
        sy = (self.ty >= t0) & (self.ty <= t1)
        return replace(self, tu=self.tu[su], U=self.U[su], ty=self.ty[sy], Y=self.Y[sy],
                       ngen=None if self.ngen is None else self.ngen[su],
                       extras={k: v[su] for k, v in self.extras.items()},
                       source=f"{self.source} [{t0 - self.tu[0]:.0f}-{t1 - self.tu[0]:.0f} s]")


def _sorted_unique(stamps: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort by stamp and keep the last sample of duplicated stamps (it replaces the hold)."""
    order = np.argsort(stamps, kind="stable")
    s, v = stamps[order], values[order]
    if s.size:
        keep = np.append(s[1:] != s[:-1], True)
        s, v = s[keep], v[keep]
    return s, v


def count_outside(U: np.ndarray, engine: Engine, names: tuple[str, ...] = INPUTS
                  ) -> dict[str, int]:
    """Samples of each input (SI, columns ``names``) outside the engine's nominal envelope."""
    counts: dict[str, int] = {}
    for j, name in enumerate(names):
        lo, hi = engine.envelope.ranges[name]
        if name == "IGV":
            lo, hi = math.radians(lo), math.radians(hi)
        elif name == "n":
            lo, hi = lo / RPM_PER_RAD_S, hi / RPM_PER_RAD_S
        with np.errstate(invalid="ignore"):
            k = int(np.sum((U[:, j] < lo) | (U[:, j] > hi)))
        if k:
            counts[name] = k
    return counts


STOP_SIGMA = 2.0  # IGV readings within this many noise levels of a stop count as on the stop
STOP_WINDOW_S = 2.0  # s, window of the running median that decides "on the stop"


def pin_igv_stops(t: np.ndarray, U: np.ndarray, engine: Engine,
                  names: tuple[str, ...] = INPUTS) -> tuple[np.ndarray, int]:
    """Set IGV readings on a vane stop to the stop angle; returns (inputs, rows pinned).

    The IGV position feedback is clamped to its calibrated range, so while the vanes sit on
    a stop the reading is stop + |noise| half the time and the stop otherwise: biased by
    ~0.4 sigma into the range, which a twin turns into a small steady T7 / P3 error. Rows
    whose running median lies within ``STOP_SIGMA`` noise levels of a stop are set to it.
    """
    from gt_twin.gap.stats import highpass_std  # local: stats imports nothing from here

    j = names.index("IGV")
    x = U[:, j]
    lo, hi = (math.radians(v) for v in engine.envelope.ranges["IGV"])
    sig = highpass_std(x)
    if not math.isfinite(sig) or x.size < 5:
        return U, 0
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    w = max(int(round(STOP_WINDOW_S / dt)) | 1, 3)
    pad = np.pad(x, w // 2, mode="edge")
    med = np.median(np.lib.stride_tricks.sliding_window_view(pad, w), axis=1)
    tol = STOP_SIGMA * max(sig, 1e-6)
    on_lo = np.abs(med - lo) < tol
    on_hi = np.abs(med - hi) < tol
    if not (on_lo.any() or on_hi.any()):
        return U, 0
    U = U.copy()
    U[on_lo, j] = lo
    U[on_hi, j] = hi
    return U, int(on_lo.sum() + on_hi.sum())


def _hold_fill(col: np.ndarray) -> np.ndarray | None:
    """NaNs replaced by the previous finite value (the first ones by the first); None when
    nothing is finite."""
    bad = ~np.isfinite(col)
    if bad.all():
        return None
    if bad.any():
        idx = np.where(~bad, np.arange(col.size), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(~bad))
        col = col[idx]
        col[:first] = col[first]
    return col


def from_series(inputs: NamedSeries, measurements: NamedSeries, engine: Engine | None = None,
                source: str = "", mode: str = "island") -> BagData:
    """BagData from input and measurement series (as read from a bag or simulated), for the
    twin's operating ``mode`` (``island`` | ``grid``; see the module docstring)."""
    if mode not in MODES:
        raise BagError(f"mode {mode!r} unknown; use one of {list(MODES)}")
    if len(inputs) < 2:
        raise BagError(f"{source or 'bag'}: fewer than two plant/inputs samples")
    if len(measurements) < 2:
        raise BagError(f"{source or 'bag'}: fewer than two plant/measurements samples")
    for name in INPUTS:
        if name not in inputs.names:
            raise BagError(f"{source or 'bag'}: plant/inputs lacks channel {name}")
    for name in MEASURED:
        if name not in measurements.names:
            raise BagError(f"{source or 'bag'}: plant/measurements lacks channel {name}")
    iu = [inputs.names.index(n) for n in INPUTS]
    extra_names = [n for n in inputs.names if n not in INPUTS and n != "n"]
    su, vu = _sorted_unique(inputs.stamps_ns, inputs.values)
    iy = [measurements.names.index(n) for n in MEASURED]
    sy, vy = _sorted_unique(measurements.stamps_ns, measurements.values[:, iy])
    origin = int(su[0])
    U = vu[:, iu].copy()
    # a missing input channel in a message: hold the previous value (the twin keeps its hold)
    for j in range(U.shape[1]):
        col = _hold_fill(U[:, j])
        if col is None:
            raise BagError(f"{source or 'bag'}: input {INPUTS[j]} is never finite")
        U[:, j] = col
    keep = np.isfinite(vy).any(axis=1) & (sy >= su[0])
    Y = vy[keep]
    ty_ns = sy[keep]
    ngen = U[:, INPUTS.index("Ngen")].copy()
    if mode == "grid":
        n_u = None
        if "n" in inputs.names:  # the speed recorded with the inputs
            n_u = _hold_fill(vu[:, inputs.names.index("n")].copy())
        if n_u is None:  # the measured speed, held between its samples
            n_m = vy[:, MEASURED.index("n")]
            fin = np.isfinite(n_m)
            if not fin.any():
                raise BagError(f"{source or 'bag'}: measured n is never finite (grid mode "
                               "needs the shaft speed; try --mode island)")
            sn, vn = sy[fin], n_m[fin]
            k = np.clip(np.searchsorted(sn, su, side="right") - 1, 0, sn.size - 1)
            n_u = vn[k]
        U = np.column_stack([U[:, INPUTS.index(c)] if c != "n" else n_u
                             for c in L.GRID_INPUT_NAMES])
        k = np.clip(np.searchsorted(su, ty_ns, side="right") - 1, 0, su.size - 1)
        Y = np.column_stack([Y[:, :4], ngen[k]])
    names = L.inputs_for(mode)
    outside = count_outside(U, engine, names) if engine is not None else {}
    pinned = 0
    if engine is not None:
        U, pinned = pin_igv_stops((su - origin) / 1e9, U, engine, names)
    extras = {n: vu[:, inputs.names.index(n)] for n in extra_names}
    return BagData(tu=(su - origin) / 1e9, U=U, ty=(ty_ns - origin) / 1e9, Y=Y, mode=mode,
                   ngen=ngen if mode == "grid" else None,
                   extras=extras, origin_ns=origin, source=source, outside=outside,
                   dropped=int((~keep).sum()), igv_pinned=pinned)


def load_bag(path: str | Path, engine: Engine | None = None,
             namespace: str | None = None, mode: str = "grid") -> BagData:
    """Read a plant bag (directory, .mcap or folder of bags) into :class:`BagData` for the
    twin's ``mode`` (default ``grid``)."""
    inputs, measurements, report = read_plant_series(path, namespace)
    bag = from_series(inputs, measurements, engine, source=str(path), mode=mode)
    bag.read = report
    return bag
