"""The residual noise model learned from the bag itself, and effect-free replicates.

Residual noise of a twin driven by recorded inputs has two parts per measured channel:

- **white**: sensor noise (and the fast part of everything else), from the high-pass of the
  residual: robust std of first differences / sqrt 2;
- **propagated input noise**: the recorded inputs are noisy too, and the twin integrates their
  noise (the rotor turns fuel-flow noise into a slow speed wander that T3, P3 and P7 follow).
  Its size and spectrum come from Monte-Carlo: the twin is re-run with the recorded inputs
  plus white noise of the level measured on each input (high-pass std); the output
  difference has the statistics of the real propagated noise (-J eps, to first order).

A realisation of the whole null residual is then r* = -D + w (D the output difference, w
white noise of the residual's high-pass level): exactly what an effect-free bag with this
operating history would give (:func:`replicate` builds such a bag for calibrating
candidates). The noise is modelled per channel as x_t = g(t) z_t: a local scale g(t) (RMS of
the realisations in a moving window of ``SCALE_WINDOW_S``, relative to their overall RMS;
the propagated part depends on the operating point) times a stationary process z with the
power spectrum of the rescaled realisations (periodograms averaged over realisations and
over a +-``PSD_BAND`` relative frequency band). :meth:`NoiseModel.whiten` divides a
contiguous block of residuals by g and by sqrt(PSD) in the frequency domain (a Whittle
GLS on the block's mirror extension): for noise only the result is close to i.i.d.
N(0, 1), and slow wander is weighted by its real low-frequency power (an AR fit at 10 Hz
cannot represent a process with a correlation time of a minute).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gt_twin.gap.data import BagData
from gt_twin.gap.stats import highpass_std, rolling_mean
from gt_twin.gap.twin import TwinRun, TwinSpec, at_measurements, run_twin, smooth_inputs

PENALTY = 0.1  # residual (fraction) used where the twin produced no value
MIN_WHITE_SHARE = 0.2  # floor of the white part, as a fraction of the high-pass level
SCALE_WINDOW_S = 120.0  # s, window of the local noise scale
MIN_SCALE = 0.3  # floor of the local scale (relative)
PSD_BAND = 0.2  # relative half-width of the frequency smoothing of the periodogram
DC_BINS = 3  # the zero-frequency level is the largest of the first DC_BINS smoothed bins
MIN_VALID_ROWS = 100  # fewer valid twin rows than this: white noise from the measurements
TRUTH_SMOOTH_S = 5.0  # s, smoothing that turns recorded inputs into a replicate's truth


def smooth_periodogram(P: np.ndarray, band: float = PSD_BAND) -> np.ndarray:
    """Average a periodogram over bins within [k / (1 + band), k (1 + band)] (at least +-2).

    The zero-frequency level is the largest of the first ``DC_BINS`` smoothed bins: with a
    red spectrum an average would understate it, and an understated low-frequency level
    makes slow noise wander look like a bias or a trend.
    """
    n = P.size
    c = np.concatenate([[0.0], np.cumsum(P)])
    k = np.arange(n)
    lo = np.clip(np.minimum(np.floor(k / (1.0 + band)), k - 2), 1, n - 1).astype(int)
    hi = np.clip(np.maximum(np.ceil(k * (1.0 + band)), k + 2), 1, n - 1).astype(int)
    S = (c[hi + 1] - c[lo]) / (hi + 1 - lo)
    S[0] = S[1:1 + DC_BINS].max() if n > 1 else P[0]
    return S


@dataclass
class ChannelNoise:
    """Spectrum (variance per rfft bin vs frequency, Hz) and local scale of one channel."""

    f: np.ndarray
    S: np.ndarray
    g: np.ndarray  # local scale per measurement row

    def level(self, f: np.ndarray) -> np.ndarray:
        return np.interp(f, self.f, self.S)

    def whiten(self, x: np.ndarray, rows: slice, dt: float,
               f_max: float | None = None) -> np.ndarray:
        """Innovations of x[rows] (a contiguous block): divide by g, then by sqrt(PSD).

        The block is extended by its mirror image before the FFT, so that the implied
        periodic series has no jump at the ends (a jump would put a trend's or an offset's
        energy at high frequencies, where the noise is small, and exaggerate it).
        ``f_max`` (Hz): keep only the bins at or below it (band-spectrum regression:
        Engle 1974, Int. Econ. Rev. 15:1), else every bin.
        """
        z = x[rows] / self.g[rows]
        n = z.size
        if n < 4:
            return z
        X = np.fft.rfft(np.concatenate([z, z[::-1]]))
        f = np.fft.rfftfreq(2 * n, dt)
        W = X / np.sqrt(np.maximum(self.level(f), 1e-300))
        if f_max is not None:
            W[f > f_max] = 0.0
        return np.fft.irfft(W, 2 * n)[:n]


@dataclass
class NoiseModel:
    """Per-channel noise model; ``white``, ``total`` and input levels in SI fractions."""

    channels: dict[str, ChannelNoise]
    white: dict[str, float]
    sensor: dict[str, float]  # white part not explained by propagated input noise
    total: dict[str, float]
    input_sigma: dict[str, float]
    dt: float
    realisations: int = 0
    null: list[np.ndarray] = field(default_factory=list, repr=False)  # r* per realisation
    notes: list[str] = field(default_factory=list)

    @property
    def names(self) -> tuple[str, ...]:
        """The compared channels, in the column order of the residuals."""
        return tuple(self.channels)

    def whiten_channel(self, c: str, x: np.ndarray, rows: np.ndarray,
                       f_max: float | None = None) -> np.ndarray:
        """Whiten one channel's series x on the contiguous rows where ``rows`` is True
        (only the frequencies up to ``f_max``, Hz, when given)."""
        idx = np.flatnonzero(rows)
        if idx.size == 0:
            return np.zeros(0)
        return self.channels[c].whiten(x, slice(idx[0], idx[-1] + 1), self.dt, f_max)

    def whiten(self, R: np.ndarray, rows: np.ndarray, f_max: float | None = None
               ) -> np.ndarray:
        """Residuals R (N, 5) fractions on a contiguous block of rows -> innovations
        (only the frequencies up to ``f_max``, Hz, when given)."""
        R = np.where(np.isfinite(R), R, PENALTY)
        return np.column_stack([self.whiten_channel(c, R[:, k], rows, f_max)
                                for k, c in enumerate(self.names)])

    def summary(self) -> dict:
        out: dict = {}
        for c in self.names:
            ch = self.channels[c]
            out[c] = {"white": self.white[c], "total": self.total[c],
                      "low_frequency_gain": float(math.sqrt(ch.S[0] / max(np.median(ch.S),
                                                                          1e-300))),
                      "scale_range": [float(ch.g.min()), float(ch.g.max())]}
        out["inputs"] = self.input_sigma
        out["realisations"] = self.realisations
        return out


def input_noise(bag: BagData) -> dict[str, float]:
    """High-pass noise level of each recorded input (SI)."""
    return {c: float(highpass_std(bag.U[:, j])) for j, c in enumerate(bag.inputs)}


def _perturbation(bag: BagData, rng: np.random.Generator) -> np.ndarray:
    sig = input_noise(bag)
    vec = np.array([sig[c] if math.isfinite(sig[c]) else 0.0 for c in bag.inputs])
    return rng.standard_normal(bag.U.shape) * vec


def learn(bag: BagData, spec: TwinSpec, base: TwinRun, R: np.ndarray, *,
          realisations: int = 6, seed: int = 0, mask: np.ndarray | None = None) -> NoiseModel:
    """Noise model of residuals R (N, 5) of the baseline run ``base`` (see module doc)."""
    rng = np.random.default_rng([seed, 66])
    chans = bag.channels  # the compared channels of the bag's mode
    Yb, okb = at_measurements(base, bag.ty)
    use = okb if mask is None else (okb & mask)
    dt = float(np.median(np.diff(bag.ty))) if bag.ty.size > 1 else 1.0
    notes: list[str] = []
    if use.sum() < max(MIN_VALID_ROWS, 0.1 * (mask.sum() if mask is not None else use.size)):
        # the twin cannot follow this bag (no steady point, collapse): sensor noise only
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = bag.Y / np.nanmedian(bag.Y, axis=0)
        white = {c: float(highpass_std(rel[:, k])) for k, c in enumerate(chans)}
        realisations = 0
        use = np.ones(bag.ty.size, dtype=bool) if mask is None else mask.copy()
        notes.append("the twin produced too few valid rows: noise model from the "
                     "measurements' own high-pass (white)")
    else:
        white = {c: float(highpass_std(R[use, k])) for k, c in enumerate(chans)}
    diffs: list[np.ndarray] = []
    for _ in range(max(int(realisations), 0)):
        run = run_twin(spec, bag.tu, bag.U + _perturbation(bag, rng))
        Ym, okm = at_measurements(run, bag.ty)
        with np.errstate(divide="ignore", invalid="ignore"):
            D = (Ym - Yb) / bag.scale
        D[~(okm & use)] = np.nan
        diffs.append(D)
    if not diffs:
        diffs = [np.zeros(bag.Y.shape)]
        notes.append("no Monte-Carlo realisation: white noise model")
    nulls = []
    sensor = dict.fromkeys(chans, 0.0)
    for D in diffs:
        W = np.empty_like(D)
        for k, c in enumerate(chans):
            d = D[:, k]
            fin = np.isfinite(d)
            hp = highpass_std(d[fin]) if fin.sum() > 10 else 0.0
            sw = math.sqrt(max(white[c] ** 2 - hp ** 2, (MIN_WHITE_SHARE * white[c]) ** 2))
            W[:, k] = -d + sw * rng.standard_normal(d.size)
            sensor[c] = max(sensor[c], sw)
        nulls.append(W)
    return _from_realisations(nulls, chans, white, sensor, input_noise(bag), dt, use, notes)


def _from_realisations(nulls: list[np.ndarray], chans: tuple[str, ...],
                       white: dict[str, float], sensor: dict[str, float],
                       input_sigma: dict[str, float], dt: float, use: np.ndarray,
                       notes: list[str], dc_raw: bool = False) -> NoiseModel:
    """Local scale and spectrum per channel from null realisations (N, C) on rows ``use``.

    ``dc_raw``: the zero-frequency level is at least the realisations' own mean DC power
    (a component that is a constant offset per realisation, such as the discrepancy
    model's unknown bias, has all its power there, which the smoothed estimate of
    :func:`smooth_periodogram` would drop)."""
    w = max(int(round(SCALE_WINDOW_S / dt)), 1)
    idx = np.flatnonzero(use)
    block = slice(idx[0], idx[-1] + 1) if idx.size else slice(0, use.size)
    model: dict[str, ChannelNoise] = {}
    total: dict[str, float] = {}
    for k, c in enumerate(chans):
        X = np.vstack([W[:, k] for W in nulls])
        fin = np.isfinite(X)
        ms_all = float(np.mean(X[fin] ** 2)) if fin.any() else white[c] ** 2
        sq = np.where(fin, X * X, 0.0).sum(axis=0) / np.maximum(fin.sum(axis=0), 1)
        local = rolling_mean(np.where(fin.any(axis=0), sq, ms_all), w)
        g = np.sqrt(np.maximum(local / max(ms_all, 1e-300), MIN_SCALE ** 2))
        Z = np.where(fin, X, 0.0)[:, block] / g[block]
        n = Z.shape[1]
        P = np.mean(np.abs(np.fft.rfft(Z, axis=1)) ** 2, axis=0) / max(n, 1)
        S = smooth_periodogram(P) if P.size > 2 else np.full(P.size, ms_all)
        if dc_raw and P.size:
            S[0] = max(S[0], P[0])
        model[c] = ChannelNoise(f=np.fft.rfftfreq(n, dt), S=S, g=g)
        total[c] = math.sqrt(ms_all)
    return NoiseModel(channels=model, white=white, sensor=sensor, total=total,
                      input_sigma=input_sigma, dt=dt, realisations=len(nulls),
                      null=nulls, notes=notes)


def residual_spectrum(R: np.ndarray, rows: np.ndarray, dt: float) -> tuple[np.ndarray,
                                                                           np.ndarray]:
    """(f, smoothed periodogram) of one residual series on the contiguous block of
    ``rows`` (non-finite values as 0): the empirical spectrum of a healthy residual."""
    idx = np.flatnonzero(rows)
    x = R[idx[0]:idx[-1] + 1] if idx.size else R[:0]
    x = np.where(np.isfinite(x), x, 0.0)
    n = x.size
    if n < 8:
        return np.zeros(1), np.zeros(1)
    P = np.abs(np.fft.rfft(x - x.mean())) ** 2 / n
    return np.fft.rfftfreq(n, dt), smooth_periodogram(P)


def augment(noise: NoiseModel, extras: list[np.ndarray], use: np.ndarray,
            note: str = "", floor: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
            ) -> NoiseModel:
    """The noise model with additional null components (e.g. the discrepancy model's own
    prediction error, :mod:`gt_twin.gap.discrepancy`): every stored realisation is paired
    with every extra (N, C) realisation, and the local scale, spectrum and total level are
    learned again from the sums (the extras are independent of the bag's noise)."""
    if not extras or not noise.null:
        return noise
    nulls = [W + E for W in noise.null for E in extras]
    out = _from_realisations(nulls, noise.names, dict(noise.white), dict(noise.sensor),
                             dict(noise.input_sigma), noise.dt, use,
                             list(noise.notes) + ([note] if note else []), dc_raw=True)
    out.realisations = len(nulls)
    for c, (f, S) in (floor or {}).items():
        ch = out.channels.get(c)
        if ch is None or f.size < 2:
            continue
        # the null spectrum is at least the healthy reference's (residual after the
        # discrepancy model): dynamics the twin lacks are part of "looks like the reference"
        ref = np.interp(ch.f, f, S) / max(float(np.mean(ch.g[use] ** 2)), 1e-300)
        ch.S = np.maximum(ch.S, np.where(ch.f > 0, ref, 0.0))
        out.total[c] = max(out.total[c], math.sqrt(float(np.mean(S[1:]))))
    return out


def add_level(noise: NoiseModel, sd: dict[str, float], use: np.ndarray) -> NoiseModel:
    """The noise model with an extra bag-wide level offset per channel, standard deviation
    ``sd[c]`` (fractions), in place: its variance goes into the zero-frequency bin of the
    spectrum, where a constant offset has all its power (n sd^2 / mean(g^2) for the block
    of ``use``, the periodogram's normalisation); the noise level ``total`` and the other
    bins are unchanged."""
    idx = np.flatnonzero(use)
    if idx.size == 0:
        return noise
    n = int(idx[-1] - idx[0] + 1)
    for c, v in sd.items():
        ch = noise.channels.get(c)
        if ch is None or not (v > 0.0 and math.isfinite(v)) or ch.S.size == 0:
            continue
        g2 = float(np.mean(ch.g[idx[0]:idx[-1] + 1] ** 2))
        ch.S[0] += n * v * v / max(g2, 1e-300)
    return noise


def replicate(bag: BagData, spec: TwinSpec, noise: NoiseModel, seed: int = 1,
              truth_smooth_s: float = TRUTH_SMOOTH_S) -> BagData:
    """An effect-free bag with this bag's operating history and noise (for calibration).

    The replicate's true inputs are the recorded ones smoothed over ``truth_smooth_s`` (a
    plant's inputs are smooth; the recorded noise must not be part of the replicate's
    truth, or a low-pass candidate could not gain on it as it gains on real data); its
    measurements are the twin's outputs for them times (1 + sensor noise), its recorded
    inputs the true ones plus fresh input noise of the measured level. A replay gives
    residuals with the statistics of an effect-free bag's, errors in the inputs included.
    """
    rng = np.random.default_rng([seed, 67])
    chans = bag.channels  # the compared channels of the bag's mode
    rate = 1.0 / float(np.median(np.diff(bag.tu))) if bag.tu.size > 1 else 1.0
    U_true = smooth_inputs(bag.U, int(round(truth_smooth_s * rate)))
    truth = run_twin(spec, bag.tu, U_true)
    Yb, _ = at_measurements(truth, bag.ty)
    sw = np.array([noise.sensor[c] for c in chans])
    Y = Yb * (1.0 + rng.standard_normal(Yb.shape) * sw)
    Y = np.where(np.isfinite(Y), Y, bag.Y)
    return BagData(tu=bag.tu, U=U_true + _perturbation(bag, rng), ty=bag.ty, Y=Y,
                   mode=bag.mode, ngen=bag.ngen, extras=dict(bag.extras), origin_ns=bag.origin_ns,
                   source=f"{bag.source} (effect-free replicate)", outside={}, dropped=0)
