"""The twin's logic without ROS: what ``twin_node`` and ``gt-twin replay`` both run.

A :class:`TwinRuntime` coordinates the parts of ``gt_twin.twin``: the input gate
(:mod:`~gt_twin.twin.inputs`), the model clock (:mod:`~gt_twin.twin.clock`), the sample
history, measurement queue and residuals (:mod:`~gt_twin.twin.answers`), the correction
factors (:mod:`~gt_twin.twin.factors`), the counters and diagnostics
(:mod:`~gt_twin.twin.health`) and one :class:`~gt_twin.twin.monitoring.ResidualDetector`
per compared channel. Callers hand it plant messages as ``(stamp_ns, names, values)`` (a
JointState's ``header.stamp``, ``name``, ``position``; SI) and publish what it returns:
:class:`Stamped` named vectors for ``twin/*`` and :class:`Diagnostic` records for
``/diagnostics``. Nothing here imports rclpy. docs/twin.md is the user-facing description.

- Zero-order hold: the input sample stamped t_k is held over [t_k, t_k+1). When the next
  sample (t_k+1) arrives, the model is integrated from t_k to t_k+1 with u_k, in steps of at
  most ``dstep``; its outputs there (the state at t_k+1, evaluated with u_k, i.e. just before
  u_k+1 takes effect) are the twin's sample at t_k+1. The first sample trims the model
  (steady state at u_0). This is the convention of :func:`gt_twin.model.dynamics.simulate`.
- An invalid input sample still advances the clock to its stamp, with the last good input
  held, and is counted and reported; the held input stays in force afterwards.
- Input staleness: no valid input for ``stale_timeout`` on the caller's clock (``now_s``):
  the node passes its steady wall clock (a stopped plant or paused bag is stale), the
  in-process replay passes plant time.
- New factors: the detectors pause for the ramp and ``settle_time`` and their learned mean
  moves by the change of the steady residual, so a calibration does not look like a fault.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gt_twin.errors import ConfigError
from gt_twin.model import layout as L
from gt_twin.model.correction import FACTOR_NAMES, CorrectionFactors
from gt_twin.model.dynamics import MAX_DT, STATUS_NAMES, DynamicModel, make_model, simulate
from gt_twin.model.engine import Engine
from gt_twin.twin.answers import (
    STATION_INDEX,
    STATIONS,
    MeasurementQueue,
    ResidualMaker,
    SampleHistory,
)
from gt_twin.twin.clock import NS_PER_S, ModelClock
from gt_twin.twin.factors import (
    CalibrationInfo,
    FactorSchedule,
    SteadyCheck,
    load_calibration,
)
from gt_twin.twin.health import (
    Diagnostic,
    Health,
    StreamGaps,
    calibration_status,
    channel_status,
    model_status,
    unit_status,
)
from gt_twin.twin.inputs import InputGate, StampedHold, as_dict
from gt_twin.twin.monitoring import DetectorConfig, ResidualDetector
from gt_twin.units import RPM_PER_RAD_S

__all__ = ["CHANNELS", "GRID_CHANNELS", "GRID_INPUTS", "INPUTS", "NS_PER_S", "STATIONS",
           "TOPIC_CORRECTION", "TOPIC_MEASUREMENTS", "TOPIC_RESIDUALS", "TOPIC_STATE",
           "CalibrationInfo", "Diagnostic", "RuntimeConfig", "Stamped", "TwinRuntime",
           "load_calibration"]

INPUTS: tuple[str, ...] = L.INPUT_NAMES  # T0 P0 Wf Ngen IGV (island mode)
CHANNELS: tuple[str, ...] = L.MEASURED  # T3 P3 T7 P7 n (island mode)
GRID_INPUTS: tuple[str, ...] = L.GRID_INPUT_NAMES  # T0 P0 Wf IGV n
GRID_CHANNELS: tuple[str, ...] = L.MEASURED_GRID  # T3 P3 T7 P7 Ngen
TOPIC_MEASUREMENTS = "twin/measurements"
TOPIC_RESIDUALS = "twin/residuals"
TOPIC_STATE = "twin/state"
TOPIC_CORRECTION = "twin/correction"
_OK_STATUS = ("ok", "substepped")


@dataclass(frozen=True)
class RuntimeConfig:
    """Settings of a :class:`TwinRuntime` (node parameters of the same names)."""

    model: str = "icv"  # "icv" | "cmf"
    mode: str = "grid"  # "grid" (n in, Ngen simulated) | "island" (the paper's: Ngen in, n out)
    dstep: float | None = None  # s; None: engine config (dynamics.dstep)
    J: float | None = None  # kg m^2; None: engine config
    V4: float | None = None  # m^3
    V42: float | None = None  # m^3
    engine_config: str | None = None  # engine YAML; None: config/pg9171e.yaml
    stale_timeout: float = 2.0  # s without a valid input -> STALE (caller's clock)
    settle_time: float = 5.0  # s of plant time after a (re)trim / ramp before detectors run
    max_gap: float = 5.0  # s; a larger forward jump of the input stamps re-trims
    factor_ramp: float = 2.0  # s of plant time over which new factors are blended in
    history: int = 3000  # twin samples kept to answer late measurements
    queue: int = 1000  # measurements kept waiting for the model
    detector: DetectorConfig = field(default_factory=DetectorConfig)

    def __post_init__(self) -> None:
        if self.model not in ("icv", "cmf"):
            raise ConfigError(f"model {self.model!r}: use 'icv' or 'cmf'")
        if self.mode not in L.MODES:
            raise ConfigError(f"mode {self.mode!r}: use 'grid' or 'island'")
        for name in ("stale_timeout", "settle_time", "max_gap", "factor_ramp"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"{name}={v!r} must be a finite number >= 0")
        if not 0.0 < self.max_gap < MAX_DT:
            raise ConfigError(f"max_gap={self.max_gap} must be in (0, {MAX_DT}) s")
        if self.history < 2 or self.queue < 1:
            raise ConfigError("history must be >= 2 and queue >= 1")


@dataclass(frozen=True)
class Stamped:
    """One named vector to publish (a JointState): ``topic`` relative, SI values."""

    topic: str
    stamp_ns: int
    names: tuple[str, ...]
    values: tuple[float, ...]

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.names, self.values, strict=True))


class TwinRuntime:
    """Model + detectors + time handling of one twin (see the module docstring).

    ``name`` prefixes the diagnostic names (the node passes its fully qualified name) and
    ``hardware_id`` identifies the unit. ``factors``/``calibration``: the initial correction.
    """

    def __init__(self, config: RuntimeConfig | None = None,
                 factors: CorrectionFactors | None = None, *, engine: Engine | None = None,
                 model: Any | None = None, name: str = "twin", hardware_id: str = "gt_twin",
                 calibration: CalibrationInfo | None = None) -> None:
        self.config = config or RuntimeConfig()
        cfg = self.config
        self.engine = engine if engine is not None else Engine(cfg.engine_config)
        self.model = model if model is not None else make_model(
            cfg.model, self.engine, dstep=cfg.dstep, J=cfg.J, V4=cfg.V4, V42=cfg.V42,
            mode=cfg.mode)
        self.mode = getattr(self.model, "mode", "island")
        if self.mode != cfg.mode:
            raise ConfigError(f"model in {self.mode} mode given to a {cfg.mode}-mode runtime")
        self.name = name
        self.hardware_id = hardware_id
        self.grid = self.mode == "grid"
        # boundary conditions of the model (u) and compared channels, per mode
        self.inputs: tuple[str, ...] = GRID_INPUTS if self.grid else INPUTS
        self.channels: tuple[str, ...] = GRID_CHANNELS if self.grid else CHANNELS
        self.schedule = FactorSchedule(
            factors if factors is not None else CorrectionFactors(),
            calibration or CalibrationInfo(source="default" if factors is None else "given"),
            cfg.factor_ramp)
        if factors is not None:
            self.model.set_factors(factors)
        self._dstep_ns = max(1, int(round(float(self.model.dstep) * NS_PER_S)))
        self.steady = SteadyCheck(self.engine, self.mode)
        if self.grid:  # n from plant/inputs when there, else from plant/measurements
            self.gate = InputGate(self.engine.envelope.ranges, ("T0", "P0", "Wf", "IGV"),
                                  optional=("n",))
        else:
            self.gate = InputGate(self.engine.envelope.ranges, self.inputs)
        self.speed = StampedHold(cfg.history)  # grid: measured n (rad/s), held
        self.ngen = StampedHold(cfg.history)  # grid: Ngen of plant/inputs (W), NaN if absent
        self.clock = ModelClock(self.model, cfg.settle_time, cfg.max_gap)
        self.history = SampleHistory(cfg.history)
        self.queue = MeasurementQueue(cfg.queue)
        self.answers = ResidualMaker(self.channels, boundary=("n",) if self.grid else ())
        self.health = Health()
        self.input_gaps = StreamGaps(reset_s=0.0)  # samples lost before the twin
        self.measurement_gaps = StreamGaps(reset_s=cfg.max_gap)
        self.detectors: dict[str, Any] = {ch: ResidualDetector(cfg.detector)
                                          for ch in self.channels}
        self.monitor: Any = None  # a ReferenceMonitor once use_reference() is called
        self._u: dict[str, float] | None = None  # held input (SI; grid: n may be absent)
        self._u_stamp = 0  # stamp of the held input sample
        self._u_used: dict[str, float] = {}  # input the last sample was computed with
        self._extra_in: dict[str, float] = {}
        self._state_names: dict[tuple[str, ...], tuple[str, ...]] = {}

    # ------------------------------------------------------------------ properties
    @property
    def counters(self) -> dict[str, int]:
        return self.health.counters

    @property
    def factors(self) -> CorrectionFactors:
        return self.schedule.factors

    @property
    def calibration(self) -> CalibrationInfo:
        return self.schedule.calibration

    @property
    def factor_error(self) -> str:
        return self.schedule.error

    @property
    def last_report(self) -> Any:
        return self.health.last_report

    @property
    def last_input_error(self) -> str:
        return self.health.input_error

    @property
    def last_reset_reason(self) -> str:
        return self.health.reset_reason

    @property
    def last_residual(self) -> dict[str, float]:
        return self.answers.last_residual

    @property
    def last_measured(self) -> dict[str, float]:
        return self.answers.last_measured

    @property
    def invalid_channel(self) -> dict[str, int]:
        return self.answers.invalid_channel

    @property
    def trimmed(self) -> bool:
        return self.clock.trimmed

    @property
    def stamp_ns(self) -> int | None:
        """Stamp of the twin's newest sample (None before the first trim)."""
        return self.clock.last_ns if self.clock.trimmed else None

    @property
    def held_inputs(self) -> dict[str, float] | None:
        return None if self._u is None else dict(self._u)

    def settling(self, stamp_ns: int) -> bool:
        return self.clock.settling(stamp_ns)

    def warm_up(self) -> float:
        """Load the model's jitted kernels now (a scratch model, one step); returns s taken.

        Without it the first plant sample waits for numba's cache to load (~0.1-0.5 s).
        """
        t0 = time.perf_counter()
        kind = getattr(self.model, "kind", "")
        if kind:
            m = make_model(kind, self.engine, dstep=self.model.dstep,
                           mode=getattr(self.model, "mode", "island"))
            u = self._design_inputs()
            m.trim(0.0, u)
            m.advance(2.0 * m.dstep, u)
            simulate(m, np.array([m.t, m.t + m.dstep]),
                     np.array([[u[k] for k in m.input_names]] * 2), trim=False)
            self._steady(u, self.factors)
        return time.perf_counter() - t0

    def _design_inputs(self) -> dict[str, float]:
        """The engine's design inputs in SI (all of T0 P0 Wf Ngen IGV n)."""
        arr = self.engine.inputs_array(self.engine.design_inputs)
        u = {k: float(arr[i]) for i, k in enumerate(L.ALL_INPUT_NAMES) if i < len(arr)}
        u["IGV"] = math.radians(u["IGV"])
        u["n"] = float(self.engine.design["n"]) * math.pi / 30.0
        return u

    # ------------------------------------------------------------------ inputs
    def parse_inputs(self, names: Sequence[str], values: Sequence[float]
                     ) -> tuple[dict[str, float] | None, dict[str, float], str]:
        """``(required inputs or None, extra channels, error)`` of one input message."""
        return self.gate.parse(names, values)

    def _take_input(self, names: Sequence[str], values: Sequence[float], stamp_ns: int,
                    now_s: float | None) -> dict[str, float] | None:
        """Parse and count one input sample; the valid input or None."""
        h = self.health
        c = h.counters
        c["inputs"] += 1
        gaps, missing = self.input_gaps.see(stamp_ns)
        if gaps or missing:
            c["input_gaps"] += gaps
            c["inputs_missing"] += missing
        u, extra, err = self.gate.parse(names, values)
        if u is None:
            h.counters["inputs_rejected"] += 1
            h.input_error = err
            if self.grid:
                self.ngen.add(stamp_ns, math.nan)
            return None
        h.last_good_input_s = now_s if now_s is not None else stamp_ns / NS_PER_S
        self._extra_in = extra
        if self.monitor is not None:  # the operating point of the reference detectors
            self.monitor.add_input(stamp_ns, u["T0"], u.get("Ngen", extra.get("Ngen", math.nan)),
                                   u["IGV"], u.get("P0", math.nan),
                                   extra.get("humidity", math.nan))
        if self.grid:  # the measured generator power of this sample (W)
            self.ngen.add(stamp_ns, extra.get("Ngen", math.nan))
        return u

    def _effective(self, u: dict[str, float], start_ns: int) -> dict[str, float]:
        """The model's input over an interval from ``start_ns``: grid mode adds the held n."""
        if not self.grid or "n" in u:
            return u
        n = self.speed.at(start_ns)
        return {**u, "n": n if n is not None else math.nan}

    @property
    def waiting_for(self) -> str:
        """What the twin waits for before it can trim ('' once trimmed)."""
        if self.clock.trimmed:
            return ""
        if self._u is None:
            return "plant/inputs"
        if self.grid and "n" not in self._u and not len(self.speed):
            return "the shaft speed n on plant/measurements (grid mode: n is a boundary condition)"
        return ""

    def note_speed(self, stamp_ns: int, names: Sequence[str], values: Sequence[float],
                   count: bool = False) -> bool:
        """Grid mode: take the measured n of a plant/measurements sample (held until the
        next one). Returns whether it was taken; a bad n is counted when ``count``."""
        if not self.grid:
            return False
        try:  # the first "n" (as as_dict takes it), without parsing the whole message
            v = float(values[list(names).index("n")])
        except (ValueError, IndexError, TypeError):
            return False
        return self._take_speed(int(stamp_ns), v, count)

    def _take_speed(self, stamp_ns: int, v: float, count: bool) -> bool:
        err = self.gate.check("n", v)
        if err:
            if count:
                self.health.counters["speed_rejected"] += 1
                self.health.measurement_error = "measured " + err.removeprefix("input ")
            return False
        self.speed.add(stamp_ns, v)
        return True

    def on_inputs(self, stamp_ns: int, names: Sequence[str], values: Sequence[float],
                  now_s: float | None = None) -> list[Stamped]:
        """One plant/inputs message; returns the messages to publish."""
        stamp_ns = int(stamp_ns)
        u = self._take_input(names, values, stamp_ns, now_s)
        out: list[Stamped] = []
        clock = self.clock
        if not clock.trimmed:
            if u is None and self._u is None:
                return out
            if u is not None:
                if self._u is not None:
                    self.health.counters["inputs_superseded"] += 1
                self._u, self._u_stamp = u, stamp_ns
            if self.waiting_for:  # grid mode before the first n: hold the input, wait
                return out
            self._retrim(stamp_ns, self._u, "initial trim", backwards=False, out=out)
            return out
        why = clock.jump(stamp_ns)
        if why:
            self._retrim(stamp_ns, u or self._u, why, backwards=stamp_ns < clock.last_ns,
                         out=out)
            return out
        if stamp_ns == clock.last_ns:  # a second sample at the same stamp: new hold, no step
            self.health.counters["duplicate_stamps"] += 1
            if u is not None:
                self._u, self._u_stamp = u, stamp_ns
            return out
        self._apply_pending(out)
        self._integrate(stamp_ns)
        self._emit_sample(out)
        if u is not None:
            self._u, self._u_stamp = u, stamp_ns
        self._answer_queue(out)
        return out

    def on_inputs_many(self, messages: Sequence[tuple[int, Sequence[str], Sequence[float]]],
                       now_s: Sequence[float] | None = None) -> list[Stamped]:
        """Several input messages in order; the same result as :meth:`on_inputs` for each.

        Runs of strictly increasing stamps without gaps, resets or factor changes are
        integrated by one jitted call (:func:`gt_twin.model.dynamics.simulate`), which is
        bit-identical to stepping them one by one.
        """
        out: list[Stamped] = []
        if not isinstance(self.model, DynamicModel):
            for i, (s, n, v) in enumerate(messages):
                out += self.on_inputs(s, n, v, None if now_s is None else now_s[i])
            return out
        i = 0
        N = len(messages)
        gap = self.config.max_gap * NS_PER_S
        clock = self.clock
        while i < N:
            if not clock.trimmed or self.schedule.changing:
                s, n, v = messages[i]
                out += self.on_inputs(s, n, v, None if now_s is None else now_s[i])
                i += 1
                continue
            stamps: list[int] = []
            last = clock.last_ns
            j = i
            while j < N:
                s = int(messages[j][0])
                if s <= last or s - last > gap:
                    break
                stamps.append(s)
                last = s
                j += 1
            if not stamps:  # backwards / duplicate / gap: the one-by-one path handles it
                s, n, v = messages[i]
                out += self.on_inputs(s, n, v, None if now_s is None else now_s[i])
                i += 1
                continue
            held = self._u
            assert held is not None
            rows: list[dict[str, float]] = []
            extras: list[dict[str, float]] = []
            for k in range(i, j):
                u = self._take_input(messages[k][1], messages[k][2], int(messages[k][0]),
                                     None if now_s is None else now_s[k])
                if u is not None:
                    held = u
                rows.append(held)
                extras.append(self._extra_in)
            self._integrate_batch(stamps, rows, extras, out)
            i = j
        return out

    # ------------------------------------------------------------------ measurements
    def on_measurements(self, stamp_ns: int, names: Sequence[str], values: Sequence[float],
                        now_s: float | None = None) -> list[Stamped]:
        """One plant/measurements message; returns the residuals it can answer now."""
        stamp_ns = int(stamp_ns)
        c = self.health.counters
        c["measurements"] += 1
        gaps, missing = self.measurement_gaps.see(stamp_ns)
        if gaps or missing:
            c["measurement_gaps"] += gaps
            c["measurements_missing"] += missing
        out: list[Stamped] = []
        meas = as_dict(names, values)
        if self.grid:
            if "n" in meas:
                self._take_speed(stamp_ns, meas["n"], True)
            if not self.clock.trimmed and self._u is not None and not self.waiting_for:
                # the first n: trim at the held input's stamp (as if n had come first)
                self._retrim(self._u_stamp, self._u, "initial trim (first n sample)",
                             backwards=False, out=out)
        if not self.clock.trimmed or stamp_ns > self.clock.last_ns:
            self.health.counters["queued"] += 1
            self.health.counters["queue_dropped"] += self.queue.put(stamp_ns, meas)
            return out
        self._answer(stamp_ns, meas, out)
        return out

    def _answer_queue(self, out: list[Stamped]) -> None:
        for stamp, _, meas in self.queue.due(self.clock.last_ns):
            self._answer(stamp, meas, out)

    def _answer(self, stamp_ns: int, meas: dict[str, float], out: list[Stamped]) -> None:
        """Residuals of one measurement (name -> value, SI) at its stamp, if in the history."""
        sim = self.history.at(stamp_ns)
        if sim is None:
            self.health.counters["late_dropped"] += 1
            self.health.measurement_error = (
                f"measurement at {stamp_ns / NS_PER_S:.9g} s is older than the twin's history")
            return
        if self.grid:  # Ngen measured = the Ngen of plant/inputs in force at the stamp
            ng = self.ngen.at(stamp_ns)
            if ng is not None:
                meas["Ngen"] = ng
        c = self.health.counters
        c["measurements_answered"] += 1
        before = self.answers.rejected
        rn, rv, core = self.answers.residuals(meas, sim.tolist())
        if self.answers.rejected != before:
            c["values_rejected"] += self.answers.rejected - before
        if not self.clock.settling(stamp_ns):
            if self.monitor is not None:
                self.monitor.add_residual(stamp_ns, core, meas)
            else:
                det = self.detectors
                for ch, r in core:
                    det[ch].update(r)
        if rn:
            self.health.counters["residuals"] += 1
            out.append(Stamped(TOPIC_RESIDUALS, stamp_ns, tuple(rn), tuple(rv)))

    # ------------------------------------------------------------------ model stepping
    def _retrim(self, stamp_ns: int, u: dict[str, float], why: str, *, backwards: bool,
                out: list[Stamped]) -> None:
        sch, h, clock = self.schedule, self.health, self.clock
        if backwards:
            self.speed.rewind(stamp_ns)
            self.ngen.rewind(stamp_ns)
        pending = sch.take_pending()  # a re-trim is a step boundary too
        if pending is not None:
            self._set_factors_now(*pending)
        sch.finish_ramp(self.model)
        first = not clock.trimmed and h.counters["trims"] == 0
        w0 = time.perf_counter()
        ue = self._effective(u, stamp_ns)
        rep = clock.trim(stamp_ns, ue)
        h.model_wall += time.perf_counter() - w0
        h.last_report = rep
        if not rep.ok:
            h.counters["trim_failures"] += 1
            h.reset_reason = f"{why}: trim failed: {rep.message}"
            return
        h.counters["trims"] += 1
        if not first:
            h.counters["resets"] += 1
        h.reset_reason = why
        self._u, self._u_stamp = u, stamp_ns
        self._u_used = ue
        h.consecutive_rejects = 0
        self.history.clear()
        h.counters["reset_dropped"] += (self.queue.clear() if backwards
                                        else self.queue.drop_before(stamp_ns))
        for det in self.detectors.values():
            det.reset(relearn=False)
        clock.settle(stamp_ns, why)
        self._emit_sample(out)
        self._answer_queue(out)

    def _integrate(self, stamp_ns: int) -> None:
        """Advance from the last sample to ``stamp_ns`` with the held input (ramp pieces)."""
        assert self._u is not None
        model, sch, clock = self.model, self.schedule, self.clock
        u = self._effective(self._u, clock.last_ns)
        self._u_used = u
        t0 = model.t
        w0 = time.perf_counter()
        rep = None
        for p in sch.pieces(clock.last_ns, stamp_ns, self._dstep_ns):
            sch.apply_at(model, p)
            rep = model.advance(clock.t(p), u)
            if not rep.ok:
                break
        sch.after_advance(model, stamp_ns)
        self.health.model_wall += time.perf_counter() - w0
        self.health.model_plant += max(0.0, model.t - t0)
        self._after_step(stamp_ns, rep.status if rep else "ok", rep)

    def _after_step(self, stamp_ns: int, status: str, rep: Any) -> None:
        h, clock = self.health, self.clock
        if status in _OK_STATUS:
            h.consecutive_rejects = 0
        elif status == "reset":  # the model re-trimmed itself (dt beyond its max_dt)
            h.counters["resets"] += 1
            h.reset_reason = "model re-trimmed (dt beyond its max_dt)"
            self.history.clear()
            clock.model_reset(stamp_ns)
            for det in self.detectors.values():
                det.reset(relearn=False)
            clock.settle(stamp_ns, h.reset_reason)
        else:
            h.counters["steps_rejected"] += 1
            h.consecutive_rejects += 1
        if rep is not None:
            h.last_report = rep
        clock.stepped(stamp_ns)

    def _integrate_batch(self, stamps: list[int], rows: list[dict[str, float]],
                         extras: list[dict[str, float]], out: list[Stamped]) -> None:
        model = self.model
        names = self.inputs
        T = np.empty(len(stamps) + 1)
        T[0] = model.t
        T[1:] = (np.asarray(stamps, dtype=np.int64) - self.clock.origin_ns) / NS_PER_S
        eff = [self._effective(self._u, self.clock.last_ns)]
        eff += [self._effective(row, s) for row, s in zip(rows, stamps, strict=True)]
        U = np.array([[e[k] for k in names] for e in eff])
        w0 = time.perf_counter()
        t0 = model.t
        res = simulate(model, T, U, trim=False)
        self.health.model_wall += time.perf_counter() - w0
        self.health.model_plant += max(0.0, model.t - t0)
        S = np.column_stack([res[name] for name in STATIONS])
        status = res["status"]
        for r, stamp in enumerate(stamps, start=1):
            self._u_used = eff[r - 1]
            self._extra_in = extras[r - 1]
            st = STATUS_NAMES.get(int(status[r]), "error")
            self._after_step(stamp, st, None)
            self._emit_sample(out, S[r])
            if rows[r - 1] is not self._u:
                self._u, self._u_stamp = rows[r - 1], stamp
            self._answer_queue(out)

    def _stations_now(self) -> np.ndarray:
        """The model's station vector now, SI (n and dNdt_power in rad/s, rad/s^2)."""
        raw = getattr(self.model, "_s", None)
        if isinstance(self.model, DynamicModel) and isinstance(raw, np.ndarray):
            v = raw.copy()  # the model's own vector (rpm inside): as state() converts it
            v[L.S_N] /= RPM_PER_RAD_S
            v[L.S_DNDT_POWER] /= RPM_PER_RAD_S
            return v
        st = self.model.state()
        return np.array([st[k] for k in STATIONS])

    def _emit_sample(self, out: list[Stamped], stations: np.ndarray | None = None) -> None:
        """Record the twin's sample at the clock's stamp and return it as messages."""
        if stations is None:
            stations = self._stations_now()
        stamp = self.clock.last_ns
        self.health.counters["samples"] += 1
        self.history.add(stamp, stations)
        sv = stations.tolist()
        ans = self.answers
        y = [sv[k] for k in ans.columns]
        if not math.isfinite(math.fsum(y)):  # never publish NaN
            return
        if ans.extra_out:
            out.append(Stamped(TOPIC_MEASUREMENTS, stamp, self.channels + tuple(ans.extra_out),
                               tuple(y + [sv[STATION_INDEX[k]] for k in ans.extra_out])))
        else:
            out.append(Stamped(TOPIC_MEASUREMENTS, stamp, self.channels, tuple(y)))
        u = self._u_used
        ex = self._extra_in
        if ex:
            keys = tuple(k for k, v in ex.items()
                         if k not in STATION_INDEX and k not in u and math.isfinite(v))
        else:
            keys = ()
        if math.isfinite(sum(sv)):
            sn = self._state_names.get(keys)
            if sn is None:  # names of twin/state for this set of extra channels (cached)
                sn = self._state_names[keys] = STATIONS + self.inputs + keys
        else:
            keep = [math.isfinite(v) for v in sv]
            sn = tuple(n for n, g in zip(STATIONS, keep, strict=True) if g) + self.inputs + keys
            sv = [v for v, g in zip(sv, keep, strict=True) if g]
        sv += [u[k] for k in self.inputs]
        if keys:
            sv += [ex[k] for k in keys]
        out.append(Stamped(TOPIC_STATE, stamp, sn, tuple(sv)))

    # ------------------------------------------------------------------ factors
    def _steady(self, u: Mapping[str, float], factors: CorrectionFactors
                ) -> dict[str, float] | None:
        """Steady outputs (SI) at inputs ``u`` with ``factors``; None: no steady state."""
        return self.steady.outputs(u, factors)

    def check_factors(self, factors: CorrectionFactors) -> str | None:
        """Why ``factors`` cannot be used at the current inputs (None: they can)."""
        if self._u is None or self.waiting_for:
            return None
        u = self._effective(self._u, self.clock.last_ns)
        if self._steady(u, factors) is None:
            return (f"the model ({self.mode} mode) has no steady state with these factors at "
                    "the current inputs "
                    f"({', '.join(f'{k}={v:.6g}' for k, v in u.items())})")
        return None

    def request_factors(self, factors: CorrectionFactors, source: str = "parameter",
                        now_s: float | None = None) -> None:
        """Use ``factors`` from the next step boundary on (blended over ``factor_ramp``)."""
        info = CalibrationInfo(source=source, applied_s=now_s)
        if source == self.calibration.source:
            info.created_unix = self.calibration.created_unix
            info.quality = dict(self.calibration.quality)
        self.set_calibration(factors, info)

    def set_calibration(self, factors: CorrectionFactors, info: CalibrationInfo) -> None:
        """Factors from a calibration record (``load_calibration``), with its provenance."""
        if not self.clock.trimmed:
            self._set_factors_now(factors, info)
        else:
            self.schedule.pending = (factors, info)

    def _set_factors_now(self, factors: CorrectionFactors, info: CalibrationInfo) -> None:
        self.schedule.adopt(factors, info)
        self.model.set_factors(factors)
        self.health.counters["factor_changes"] += 1

    def _apply_pending(self, out: list[Stamped]) -> None:
        sch = self.schedule
        pending = sch.take_pending()
        if pending is None:
            return
        f, info = pending
        stamp = self.clock.last_ns
        a0 = sch.current_array(stamp)
        old = CorrectionFactors.from_array(a0)
        u = self._effective(self._u, stamp) if self._u is not None else {}
        y0, y1 = self._steady(u, old), self._steady(u, f)
        if y1 is None:  # the model would run away: keep the factors in use
            self.health.counters["factors_rejected"] += 1
            sch.error = (f"factors from {info.source} rejected at {stamp / NS_PER_S:.9g} s: "
                         "no steady state at the current inputs")
            out.append(self.correction_message(stamp))
            return
        sch.error = ""
        sch.adopt(f, info)
        self.health.counters["factor_changes"] += 1
        if y0 is not None:  # keep the detectors' reference consistent
            for ch, det in self.detectors.items():
                ref = self.last_measured.get(ch, y0[ch])
                if det.learning:
                    det.reset(relearn=True)
                elif ref:
                    det.mean -= (y1[ch] - y0[ch]) / ref
        sch.start_ramp(self.model, stamp, a0, f)
        pause = stamp + sch.ramp_ns + int(self.config.settle_time * NS_PER_S)
        if self.monitor is not None:  # the reference was the old twin's: learn it again
            self.monitor.schedule_relearn(pause / NS_PER_S, f"new factors from {info.source}")
        self.clock.pause_until(pause, f"new correction factors from {info.source}")
        out.append(self.correction_message(stamp))

    def correction_message(self, stamp_ns: int | None = None) -> Stamped:
        """twin/correction: the factors in use (the target of a ramp in progress)."""
        f = self.schedule.announced
        return Stamped(TOPIC_CORRECTION, int(stamp_ns if stamp_ns is not None else
                                             self.clock.last_ns), FACTOR_NAMES,
                       tuple(float(x) for x in f.to_array()))

    def use_reference(self, model: Any = None, cfg: Any = None) -> Any:
        """Judge residuals against a reference (:mod:`gt_twin.twin.reference_monitor`):
        ``model`` a ReferenceModel, or None to learn one on the first window."""
        from gt_twin.twin.reference_monitor import ReferenceMonitor

        self.monitor = ReferenceMonitor(self.channels, model, cfg)
        self.detectors = dict(self.monitor.views)
        return self.monitor

    def set_detector_config(self, cfg: DetectorConfig) -> None:
        """New thresholds for all detectors (learned noise levels are kept)."""
        self.config = replace(self.config, detector=cfg)
        for det in self.detectors.values():
            det.config = cfg

    # ------------------------------------------------------------------ diagnostics
    def realtime_factor(self) -> float:
        """Plant time integrated per wall second spent in the model, since creation."""
        return self.health.realtime_factor()

    def diagnostics(self, now_s: float) -> list[Diagnostic]:
        """Model health, one status per residual channel, calibration (docs/twin.md)."""
        out = [model_status(self, now_s)]
        stamp = self.clock.last_ns if self.clock.trimmed else None
        for ch in self.channels:
            out.append(channel_status(self, ch, stamp))
        if self.monitor is not None:
            out.append(unit_status(self, stamp))
        out.append(calibration_status(self, now_s))
        self.health.mark()
        return out

    def input_age(self, now_s: float) -> float | None:
        return self.health.input_age(now_s)
