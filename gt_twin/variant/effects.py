"""Effects on the variant plant, written against its own physics (docs/variant.md).

Each effect has a magnitude m (in ``unit``), a start time t_s and a time shape seen in
service; its level x(t) (0 before t_s) acts on the plant's own components:

- compressor_fouling (exp): the compressor map: flow x (1 - x), (PR - 1) x (1 - r_pr x),
  peak efficiency x (1 - r_eta x) (the unit's drawn ``foul_pr_ratio``, ``foul_eta_ratio``),
  island fall-off x (1 + 3 x)
- inlet_filter_dp (exp): extra filter-house loss x (Pa at the sizing flow), ~ flow^2 / rho
- turbine_erosion (step): HP ellipse capacity x (1 + x), turbine efficiency x (1 - 0.5 x)
- exhaust_back_pressure (step): extra back-pressure x (Pa at the sizing flow)
- t7_bias (step): the T7 electronics' average x (1 + x), after the probe lags, before noise
- p3_drift (ramp): the P3 transmitter's reading x (1 + x), x = m (t - t_s) / 1 h
- fuel_lhv_drift (step): the fuel's true LHV x (1 + x) (the meter reads mass: unaffected)
- igv_offset (step): actual vane angle = indicated + x (rad; the LVDT reads indicated)
- tc_lag (step): an extra first-order lag x (s) on the rake average (before bias, noise)
- out of the library (the right diagnosis is "unexplained"): combustor_dp (step): extra
  combustor loss x (fraction of P3); compressor_seal_wear (exp): compressor efficiency
  x (1 - x) at unchanged flow; p3_oscillation (osc): P3 reading x (1 + x),
  x = m sin(2 pi f (t - t_s) + phase), f in 0.02-0.1 Hz and phase by seed

Shapes: ``step`` x = m; ``exp`` x = m (1 - exp(-(t - t_s)/tau)), tau = 0.4 (D - t_s) (at least
60 s), so fouling and filter loading grow nonlinearly towards m (Tarabrin et al. 1998,
J. Eng. Gas Turbines Power 120:256: asymptotic fouling; time-compressed to the bag);
``ramp`` x = m (t - t_s) / 3600 s (m per hour).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gt_twin.errors import InputError

FIELDS = ("foul_dW", "dp_filter", "turb_cap", "turb_eta", "dp_back", "lhv", "dzeta_b",
          "eta_c", "igv_offset", "t7_bias", "p3_drift", "p3_osc", "t7_lag")
MULTIPLICATIVE = ("turb_cap", "turb_eta", "lhv", "eta_c")
MODEL_FIELDS = ("foul_dW", "dp_filter", "turb_cap", "turb_eta", "dp_back", "lhv", "dzeta_b",
                "eta_c")


@dataclass(frozen=True)
class EffectDef:
    """What a variant effect is and the library effect the diagnosis should name."""

    name: str
    shape: str  # step | exp | ramp
    unit: str
    magnitude_range: tuple[float, float]
    signed: bool
    library: str  # the gt_twin library effect name that describes it
    library_options: tuple[tuple[str, str], ...] = ()
    doc: str = ""
    source: str = ""
    in_library: bool = True  # False: the diagnosis's right answer is "unexplained"


EFFECTS: dict[str, EffectDef] = {e.name: e for e in (
    EffectDef("compressor_fouling", "exp", "fraction", (0.01, 0.04), False,
              "compressor_fouling", (), "map flow-capacity loss, asymptotic",
              "Kurz & Brun 2001 J. Eng. GT Power 123:70; Tarabrin et al. 1998"),
    EffectDef("inlet_filter_dp", "exp", "Pa", (300.0, 1500.0), False, "inlet_filter_dp", (),
              "extra filter-house loss at the sizing flow", "GE GER-3567H"),
    EffectDef("turbine_erosion", "step", "fraction", (0.01, 0.04), False, "turbine_erosion",
              (), "HP capacity increase; efficiency loss half of it",
              "Zwebek & Pilidis 2003 J. Eng. GT Power 125:651"),
    EffectDef("exhaust_back_pressure", "step", "Pa", (500.0, 2500.0), False,
              "exhaust_back_pressure", (), "extra back-pressure at the sizing flow",
              "GE GER-3567H"),
    EffectDef("t7_bias", "step", "fraction", (0.005, 0.02), True, "sensor_bias",
              (("channel", "T7"), ("kind", "bias")), "T7 electronics bias step",
              "ASTM E230 (type K class 2: 0.75 %)"),
    EffectDef("p3_drift", "ramp", "fraction per hour", (0.005, 0.02), True, "sensor_bias",
              (("channel", "P3"), ("kind", "drift")), "P3 transmitter drift",
              "IEC 60770 (transmitter stability)"),
    EffectDef("fuel_lhv_drift", "step", "fraction", (0.005, 0.015), True, "fuel_lhv_drift",
              (), "fuel composition change: LHV step", "GE GEI-41040 (Wobbe +/-5 %)"),
    EffectDef("igv_offset", "step", "rad", (math.radians(0.5), math.radians(2.0)), True,
              "igv_offset", (), "IGV linkage/LVDT offset",
              "Kim et al. 2001 J. Eng. GT Power 123:589"),
    EffectDef("tc_lag", "step", "s", (2.0, 8.0), False, "tc_lag", (),
              "extra first-order lag of the rake average (sheath deposits, all probes)",
              "Kulikov & Thompson 2004; Saravanamuttoo ch. 9"),
    EffectDef("combustor_dp", "step", "fraction", (0.01, 0.03), False, "combustor_dp", (),
              "extra combustor pressure loss (liner / transition-piece damage)",
              "Saravanamuttoo (combustor loss 2-8 %)", in_library=False),
    EffectDef("compressor_seal_wear", "exp", "fraction", (0.01, 0.03), False,
              "compressor_seal_wear", (), "compressor efficiency loss at unchanged flow",
              "Kurz & Brun 2001", in_library=False),
    EffectDef("p3_oscillation", "osc", "fraction", (0.002, 0.008), False, "p3_oscillation",
              (), "P3 reading oscillates (impulse-line resonance), 0.02-0.1 Hz by seed",
              "field experience (impulse lines)", in_library=False),
)}


@dataclass(frozen=True)
class VariantEffect:
    """One effect case: definition, magnitude, start (s), and the level law's tau."""

    d: EffectDef
    magnitude: float
    start_s: float
    tau_s: float
    freq_hz: float = 0.0  # osc shape only
    phase: float = 0.0  # osc shape only

    def level(self, t: np.ndarray) -> np.ndarray:
        """Level x(t) (in ``unit``; 0 before the start)."""
        dt = np.maximum(np.asarray(t, float) - self.start_s, 0.0)
        on = np.asarray(t, float) >= self.start_s
        if self.d.shape == "step":
            x = np.full(dt.shape, self.magnitude)
        elif self.d.shape == "exp":
            x = self.magnitude * (1.0 - np.exp(-dt / self.tau_s))
        elif self.d.shape == "osc":
            x = self.magnitude * np.sin(2.0 * math.pi * self.freq_hz * dt + self.phase)
        else:
            x = self.magnitude * dt / 3600.0
        return np.where(on, x, 0.0)

    def truth(self, duration_s: float) -> dict:
        end = float(self.level(np.array([duration_s]))[0])
        return {"effect": self.d.name, "magnitude": self.magnitude, "unit": self.d.unit,
                "shape": self.d.shape, "start_s": self.start_s,
                "tau_s": self.tau_s if self.d.shape == "exp" else None,
                "level_at_end": end, "library_effect": self.d.library,
                "library_options": dict(self.d.library_options),
                "in_library": self.d.in_library,
                "freq_hz": self.freq_hz if self.d.shape == "osc" else None,
                "phase": self.phase if self.d.shape == "osc" else None,
                "doc": self.d.doc, "source": self.d.source}


def make_effect(name: str, magnitude: float | None, start_s: float, duration_s: float,
                seed: int = 0) -> VariantEffect:
    """Effect ``name`` of ``magnitude`` (default mid-range) from ``start_s``; ``seed`` picks
    the frequency and phase of an oscillation."""
    if name not in EFFECTS:
        raise InputError(f"variant effect {name!r} unknown; use one of {list(EFFECTS)}")
    d = EFFECTS[name]
    m = 0.5 * sum(d.magnitude_range) if magnitude is None else float(magnitude)
    if not math.isfinite(m):
        raise InputError(f"variant effect {name}: magnitude {m} is not finite")
    lo, hi = d.magnitude_range
    if abs(m) > 3.0 * hi or (not d.signed and m < 0.0):
        raise InputError(f"variant effect {name}: magnitude {m:g} {d.unit} outside "
                         f"{'+/-' if d.signed else ''}[0, {3 * hi:g}]")
    if not (math.isfinite(start_s) and 0.0 <= start_s < duration_s):
        raise InputError(f"variant effect start {start_s} s outside [0, {duration_s} s)")
    tau = max(0.4 * (duration_s - start_s), 60.0)
    if d.shape == "osc":
        rng = np.random.default_rng([int(seed), 7300])
        return VariantEffect(d, m, float(start_s), tau, float(rng.uniform(0.02, 0.1)),
                             float(rng.uniform(0.0, 2.0 * math.pi)))
    return VariantEffect(d, m, float(start_s), tau)


def modifiers(effects: Sequence[VariantEffect], t: np.ndarray) -> dict[str, np.ndarray]:
    """Per-time arrays of every gas-path / sensor modifier (see ``FIELDS``)."""
    t = np.asarray(t, float)
    out = {k: (np.ones(t.shape) if k in MULTIPLICATIVE else np.zeros(t.shape))
           for k in FIELDS}
    for e in effects:
        x = e.level(t)
        n = e.d.name
        if n == "compressor_fouling":
            out["foul_dW"] = out["foul_dW"] + x
        elif n == "inlet_filter_dp":
            out["dp_filter"] = out["dp_filter"] + x
        elif n == "turbine_erosion":
            out["turb_cap"] = out["turb_cap"] * (1.0 + x)
            out["turb_eta"] = out["turb_eta"] * (1.0 - 0.5 * x)
        elif n == "exhaust_back_pressure":
            out["dp_back"] = out["dp_back"] + x
        elif n == "t7_bias":
            out["t7_bias"] = out["t7_bias"] + x
        elif n == "p3_drift":
            out["p3_drift"] = out["p3_drift"] + x
        elif n == "fuel_lhv_drift":
            out["lhv"] = out["lhv"] * (1.0 + x)
        elif n == "igv_offset":
            out["igv_offset"] = out["igv_offset"] + x
        elif n == "tc_lag":
            out["t7_lag"] = out["t7_lag"] + x
        elif n == "combustor_dp":
            out["dzeta_b"] = out["dzeta_b"] + x
        elif n == "compressor_seal_wear":
            out["eta_c"] = out["eta_c"] * (1.0 - x)
        elif n == "p3_oscillation":
            out["p3_osc"] = out["p3_osc"] + x
    return out
