"""Correction factors of the twin: where they come from, and how a change is brought in.

New factors (:meth:`FactorSchedule.request`) wait for the next step boundary and are then
blended in linearly over ``factor_ramp`` s of plant time in pieces of at most ``dstep``, so
that no output steps by more than a small fraction of the change of the model's steady
state (a plain switch can jump by several times that change: the algebraic part of the
model answers at once, the states lag). :func:`load_calibration` reads a factors YAML or a
calibration record with its provenance (:class:`CalibrationInfo`).
"""

from __future__ import annotations

import datetime as dt
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gt_twin.errors import ConfigError
from gt_twin.model.correction import CorrectionFactors
from gt_twin.units import inputs_from_si


@dataclass
class CalibrationInfo:
    """Where the factors in use come from: ``source`` (default | file path | parameter)."""

    source: str = "default"
    applied_s: float | None = None  # caller's clock when they were requested
    created_unix: float | None = None  # the calibration record's time stamp, if it has one
    quality: dict[str, str] = field(default_factory=dict)  # record keys (objective, ...)

    def age_s(self, now_unix: float | None = None) -> float | None:
        """Seconds since the record's time stamp (None when the record has none)."""
        if self.created_unix is None:
            return None
        return (time.time() if now_unix is None else now_unix) - self.created_unix


_TIME_KEYS = ("created", "timestamp", "time", "time_utc", "created_unix")  # first found wins


def _read_yaml(path: str | Path) -> Any:
    """YAML of ``path``; ConfigError (one line) when unreadable, not UTF-8 or not YAML."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {exc.start}: "
                          f"{raw[exc.start:exc.start + 1]!r}); expected a factors YAML or a "
                          "calibration record") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"{path}: not valid YAML ({first})") from exc


def load_calibration(path: str | Path) -> tuple[CorrectionFactors, CalibrationInfo]:
    """Factors and provenance from a factors YAML or a calibration record.

    A record's scalar top-level keys other than ``factors`` (objective, rel_error, ...) are
    kept as ``quality``; ``created`` / ``timestamp`` / ``time`` / ``time_utc`` (the key
    ``gt-twin calibrate --record`` writes; unix seconds or ISO 8601) gives the calibration's
    time stamp ``created_unix``, from which the age is reported
    (:meth:`CalibrationInfo.age_s`). Raises ConfigError / InputError with one clear line.
    """
    return calibration_from_data(_read_yaml(path), str(path))


def calibration_from_data(data: Any, source: str) -> tuple[CorrectionFactors, CalibrationInfo]:
    """:func:`load_calibration` of already parsed YAML ``data`` (``source`` names it)."""
    path = source
    factors_map = data["factors"] if isinstance(data, dict) and "factors" in data else data
    if not isinstance(factors_map, dict):
        raise ConfigError(f"{path}: expected a mapping of correction factors")
    factors = CorrectionFactors.from_mapping(factors_map)
    info = CalibrationInfo(source=str(path))
    if isinstance(data, dict) and "factors" in data:
        for key, value in data.items():
            if key in ("factors", "signature", *_TIME_KEYS):
                continue
            if isinstance(value, dict):  # e.g. rel_error: {T3: ..}
                for k, v in value.items():
                    if isinstance(v, (int, float, str, bool)):
                        info.quality[f"{key}.{k}"] = str(v)
            elif isinstance(value, (int, float, str, bool)) or value is None:
                info.quality[str(key)] = str(value)
        for key in _TIME_KEYS:
            if key in data:
                info.created_unix = _unix_time(data[key])
                if info.created_unix is not None:
                    break
    return factors, info


def _unix_time(value: Any) -> float | None:
    if isinstance(value, (int, float)) and math.isfinite(value):
        return float(value)
    if isinstance(value, dt.datetime):
        return value.timestamp()
    if isinstance(value, str):
        try:
            return dt.datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()
        except ValueError:
            return None
    return None


@dataclass
class Ramp:
    """A linear blend of the factor arrays ``a0`` -> ``a1`` from ``start_ns`` (ns)."""

    start_ns: int
    length_ns: int
    a0: np.ndarray
    a1: np.ndarray
    target: CorrectionFactors

    @property
    def end_ns(self) -> int:
        return self.start_ns + self.length_ns

    def at(self, stamp_ns: int) -> np.ndarray:
        f = min(1.0, max(0.0, (stamp_ns - self.start_ns) / self.length_ns))
        return self.a0 + (self.a1 - self.a0) * f


class FactorSchedule:
    """The factors in use, the ones waiting for a step boundary and a ramp in progress."""

    def __init__(self, factors: CorrectionFactors, info: CalibrationInfo,
                 ramp_s: float) -> None:
        self.factors = factors
        self.calibration = info
        self.ramp_ns = int(ramp_s * 1e9)
        self.pending: tuple[CorrectionFactors, CalibrationInfo] | None = None
        self.ramp: Ramp | None = None
        self.error = ""  # why the last pushed factors were rejected ('' = they were not)

    @property
    def changing(self) -> bool:
        """New factors are waiting or being blended in."""
        return self.pending is not None or self.ramp is not None

    @property
    def announced(self) -> CorrectionFactors:
        """What twin/correction shows: the pending factors, else those in use."""
        return self.pending[0] if self.pending is not None else self.factors

    def current_array(self, stamp_ns: int) -> np.ndarray:
        """The factor array the model runs with at ``stamp_ns``."""
        return self.ramp.at(stamp_ns) if self.ramp is not None else self.factors.to_array()

    def take_pending(self) -> tuple[CorrectionFactors, CalibrationInfo] | None:
        p, self.pending = self.pending, None
        return p

    def adopt(self, factors: CorrectionFactors, info: CalibrationInfo) -> None:
        self.factors = factors
        self.calibration = info

    def start_ramp(self, model: Any, stamp_ns: int, a0: np.ndarray,
                   target: CorrectionFactors) -> None:
        """Blend from ``a0`` to ``target`` from ``stamp_ns`` (at once when no ramp)."""
        if self.ramp_ns <= 0:
            model.set_factors(target)
            self.ramp = None
        else:
            self.ramp = Ramp(stamp_ns, self.ramp_ns, a0, target.to_array(), target)

    def finish_ramp(self, model: Any) -> None:
        """Jump to the ramp's exact target (a re-trim is a step boundary too)."""
        if self.ramp is not None:
            model.set_factors(self.ramp.target)
            self.ramp = None

    def pieces(self, last_ns: int, stamp_ns: int, dstep_ns: int) -> list[int]:
        """Stamps to advance through from ``last_ns`` to ``stamp_ns`` (dstep pieces in a ramp)."""
        ramp = self.ramp
        if ramp is None:
            return [stamp_ns]
        first = last_ns + dstep_ns
        return list(range(first, min(stamp_ns, ramp.end_ns), dstep_ns)) + [stamp_ns]

    def apply_at(self, model: Any, stamp_ns: int) -> None:
        """Set the blended factors of ``stamp_ns`` on the model (no-op without a ramp)."""
        if self.ramp is not None:
            model.set_factors(CorrectionFactors.from_array(self.ramp.at(stamp_ns)))

    def after_advance(self, model: Any, stamp_ns: int) -> None:
        """End the ramp once ``stamp_ns`` has passed its end (exact target, no rounding)."""
        if self.ramp is not None and stamp_ns >= self.ramp.end_ns:
            model.set_factors(self.ramp.target)
            self.ramp = None


class SteadyCheck:
    """Whether the model has a steady state with given factors at given inputs (per mode).

    Grid mode: the gas path at the given n (n and Wf in, Ngen out), which exists for nearly
    every factor vector; island mode: the speed-mode point (Wf and Ngen in, n out) with n
    inside the engine envelope.
    """

    def __init__(self, engine: Any, mode: str) -> None:
        self.engine = engine
        self.mode = mode
        self._solver: Any = None

    def outputs(self, u: Mapping[str, float], factors: CorrectionFactors
                ) -> dict[str, float] | None:
        """Steady outputs (SI) at inputs ``u`` (SI) with ``factors``; None: none."""
        from gt_twin.model.steady import SteadySolver

        if self._solver is None:
            self._solver = SteadySolver(self.engine)
        ui = inputs_from_si(dict(u))
        if self.mode == "grid":
            n = ui.pop("n", math.nan)
            if not math.isfinite(n):
                return None
            r = self._solver.solve(ui, factors, mode="grid", n=n, warm=False)
            y = r.outputs()
            return y if r.converged and all(map(math.isfinite, y.values())) else None
        r = self._solver.solve(ui, factors, warm=False)
        if not r.converged:
            return None
        y = r.outputs()
        lo, hi = self.engine.envelope.ranges["n"]
        return y if lo <= y["n"] * 30.0 / math.pi <= hi else None
