"""Units: the one place for conversions, human-facing formatting and unit-tagged inputs.

The convention (README, "Units"): JSON, topics and bags are SI (K, Pa, kg/s, W, rad, rad/s,
s) with residuals as fractions of the measured value; every number a person reads (command
line text, report.md, plots) is in engineering units with the unit printed: °C, kPa, kg/s,
MW, rpm, deg, %, and seconds from the bag's start. The model itself works in the paper's
units for two quantities: shaft speed in rpm and IGV angle in degrees.

Command-line values take an explicit unit (``77.79deg``, ``1.358rad``, ``15degC``,
``101.3kPa``, ``120MW``, ``3000rpm``); :func:`parse_quantity` refuses a bare number where it
is ambiguous (any bare angle; a bare temperature that reads as °C, a pressure that reads as
kPa or bar, a power that reads as MW, a speed that reads as rpm) and says why.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from datetime import datetime, timezone

RPM_PER_RAD_S = 30.0 / math.pi
ZERO_C_K = 273.15


def rpm_to_rad_s(n_rpm: float) -> float:
    """Shaft speed rpm -> rad/s."""
    return n_rpm / RPM_PER_RAD_S


def rad_s_to_rpm(w: float) -> float:
    """Shaft speed rad/s -> rpm."""
    return w * RPM_PER_RAD_S


def deg_to_rad(a: float) -> float:
    return math.radians(a)


def rad_to_deg(a: float) -> float:
    return math.degrees(a)


def inputs_from_si(u: dict[str, float]) -> dict[str, float]:
    """SI inputs (IGV in rad, n in rad/s) -> model inputs (IGV deg, n rpm); others unchanged."""
    out = dict(u)
    if "IGV" in out:
        out["IGV"] = rad_to_deg(out["IGV"])
    if "n" in out:
        out["n"] = rad_s_to_rpm(out["n"])
    return out


def inputs_to_si(u: dict[str, float]) -> dict[str, float]:
    """Model inputs (IGV in deg, n in rpm) -> SI inputs (IGV in rad, n in rad/s)."""
    out = dict(u)
    if "IGV" in out:
        out["IGV"] = deg_to_rad(out["IGV"])
    if "n" in out:
        out["n"] = rpm_to_rad_s(out["n"])
    return out


# ---------------------------------------------------------------------- display (SI -> eng.)
# quantity -> (engineering unit, SI -> engineering, digits after the point)
_DISPLAY = {
    "temperature": ("°C", lambda x: x - ZERO_C_K, 2),
    "pressure": ("kPa", lambda x: x / 1e3, 2),
    "power": ("MW", lambda x: x / 1e6, 3),
    "speed": ("rpm", lambda x: x * RPM_PER_RAD_S, 2),
    "angle": ("deg", math.degrees, 2),
    "mass_flow": ("kg/s", lambda x: x, 4),
    "fraction": ("%", lambda x: 100.0 * x, 3),
    "ratio": ("-", lambda x: x, 4),
    "humidity": ("kg/kg", lambda x: x, 5),
}
# channel / station name -> quantity (SI value)
QUANTITY = {
    **{k: "temperature" for k in ("T0", "T2", "T3", "T4", "T42", "T7")},
    **{k: "pressure" for k in ("P0", "P2", "P3", "P4", "P42", "P7")},
    **{k: "mass_flow" for k in ("Wf", "W2", "W3", "W4", "W42", "Wc2")},
    "Ngen": "power", "n": "speed", "IGV": "angle", "piC": "ratio", "beta_c": "ratio",
    "humidity": "humidity",
}


def unit_of(name: str) -> str:
    """Engineering unit of a channel (``T3`` -> ``°C``; unknown names: ``-``)."""
    return _DISPLAY[QUANTITY.get(name, "ratio")][0]


def to_display(name: str, si: float) -> float:
    """An SI value of channel ``name`` in its engineering unit (K -> °C, Pa -> kPa, ...)."""
    return _DISPLAY[QUANTITY.get(name, "ratio")][1](si)


def fmt(name: str, si: float | None, digits: int | None = None) -> str:
    """``'350.21 °C'`` for an SI value of channel ``name``; ``'n/a'`` for None/non-finite."""
    if si is None or not math.isfinite(si):
        return "n/a"
    unit, conv, d = _DISPLAY[QUANTITY.get(name, "ratio")]
    d = d if digits is None else digits
    return f"{conv(si):.{d}f} {unit}" if unit != "-" else f"{conv(si):.{d}f}"


def axis_label(name: str) -> str:
    """Plot axis label with the engineering unit: ``'T3 [°C]'``."""
    return f"{name} [{unit_of(name)}]"


def pct(x: float | None, digits: int = 2, sign: bool = False) -> str:
    """A fraction as a percentage with the unit: 0.01234 -> ``'1.23 %'``; None -> ``'n/a'``."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{100.0 * x:{'+' if sign else ''}.{digits}f} %"


def shrinkage_text(s: float | None, digits: int = 0) -> str:
    """A shrinkage (fraction of the systematic RMS removed) in words when it is not one:
    below -0.5 % -> ``'worse than no effect'`` (the fit raised the held-out RMS); a value
    within 0.5 % of zero reads 0 %, one above 1 reads 100 %."""
    if s is None or not math.isfinite(s):
        return "n/a (no systematic part)"
    if s < -0.005:
        return "worse than no effect"
    return pct(min(max(s, 0.0), 1.0), digits)


# ---------------------------------------------------------------------- times
def utc(stamp_s: float) -> str:
    """A Unix time in s as ``'2024-06-03 06:31:15 UTC'``."""
    return datetime.fromtimestamp(stamp_s, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def hms(seconds: float | None) -> str:
    """Seconds from the bag's start as ``'812.4 s (0:13:32)'``; None -> ``'n/a'``."""
    if seconds is None or not math.isfinite(seconds):
        return "n/a"
    whole = int(round(seconds))
    h, rest = divmod(abs(whole), 3600)
    m, s = divmod(rest, 60)
    return f"{seconds:.1f} s ({'-' if whole < 0 else ''}{h}:{m:02d}:{s:02d})"


# ---------------------------------------------------------------------- inputs (text -> SI)
# quantity -> {unit suffix: (scale, offset)}: si = value * scale + offset
_UNITS_IN = {
    "angle": {"deg": (math.pi / 180.0, 0.0), "°": (math.pi / 180.0, 0.0), "rad": (1.0, 0.0)},
    "temperature": {"K": (1.0, 0.0), "degC": (1.0, ZERO_C_K), "°C": (1.0, ZERO_C_K),
                    "C": (1.0, ZERO_C_K)},
    "pressure": {"Pa": (1.0, 0.0), "kPa": (1e3, 0.0), "bar": (1e5, 0.0), "MPa": (1e6, 0.0)},
    "power": {"W": (1.0, 0.0), "kW": (1e3, 0.0), "MW": (1e6, 0.0)},
    "speed": {"rad/s": (1.0, 0.0), "rpm": (1.0 / RPM_PER_RAD_S, 0.0)},
    "mass_flow": {"kg/s": (1.0, 0.0)},
}
# quantity -> (test on a bare value that makes it ambiguous, why) ; angle: always
_AMBIGUOUS = {
    "angle": (lambda v: True, "an angle needs its unit (the model's degrees or SI "
              "radians): write e.g. 77.79deg or 1.358rad"),
    "temperature": (lambda v: v < 150.0, "reads as °C, not K: write e.g. 15degC or 288.15K"),
    "pressure": (lambda v: 0.0 < abs(v) < 1000.0,
                 "reads as kPa or bar, not Pa: write e.g. 101.3kPa or 101325Pa"),
    "power": (lambda v: 0.0 < abs(v) < 1000.0,
              "reads as MW, not W: write e.g. 120MW or 120e6W"),
    "speed": (lambda v: abs(v) > 1000.0, "reads as rpm, not rad/s: write e.g. 3000rpm or "
              "314.16rad/s"),
}
_NUMBER = re.compile(r"^\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*(\S*)\s*$")


def parse_quantity(text: str, quantity: str, *, delta: bool = False) -> float:
    """Text with a unit (``'77.79deg'``) -> the SI value; ValueError (one line) otherwise.

    A bare number is taken as SI unless it is ambiguous for ``quantity`` (see the module
    docstring); with ``delta`` (a change, e.g. a step) only a bare angle is refused and
    temperature offsets are not applied (a change of 5 degC is 5 K).
    """
    m = _NUMBER.match(text)
    units = _UNITS_IN[quantity]
    if not m:
        raise ValueError(f"{text!r} is not a number with a unit ({', '.join(units)})")
    v, unit = float(m.group(1)), m.group(2)
    if not math.isfinite(v):
        raise ValueError(f"{text!r} is not finite")
    if unit:
        if unit not in units:
            raise ValueError(f"{text!r}: unknown unit {unit!r} for a {quantity.replace('_', ' ')}"
                             f" (use {', '.join(units)})")
        scale, offset = units[unit]
        return v * scale + (0.0 if delta else offset)
    amb = _AMBIGUOUS.get(quantity)
    if amb is not None and (quantity == "angle" or not delta) and amb[0](v):
        raise ValueError(f"bare {text.strip()}: {amb[1]}")
    return v


def quantity_arg(quantity: str) -> Callable[[str], float]:
    """An argparse ``type=`` that parses a value of ``quantity`` with its unit (to SI)."""
    import argparse

    def parse(text: str) -> float:
        try:
            return parse_quantity(text, quantity)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = quantity  # argparse names the type in its messages
    return parse


# ---------------------------------------------------------------------- effect parameters
# parameter name -> (unit, SI -> shown, digits); rates (``*_rate``, ``drift``) are %/h and
# every other parameter a fraction shown in % (gt_twin.plant.effects: parameter units)
_PARAM = {"tau": ("s", 1.0, 2), "freq": ("Hz", 1.0, 3), "dP": ("kPa", 1e-3, 3),
          "humidity": ("g/kg", 1e3, 2), "offset": ("deg", 180.0 / math.pi, 3),
          "phase": ("deg", 180.0 / math.pi, 1), "ratio": ("x the twin's", 1.0, 3)}


def effect_param(name: str, value: float) -> str:
    """An effect parameter with its unit: ``dW0 = 1.503 %``, ``tau = 5.40 s``."""
    if name in _PARAM:
        unit, k, d = _PARAM[name]
    elif name.endswith("_rate") or name == "drift":
        unit, k, d = "%/h", 100.0, 3
    else:
        unit, k, d = "%", 100.0, 3
    return f"{name} = {value * k:.{d}f} {unit}"
