"""Health of the twin: its counters and the /diagnostics statuses they feed.

Every sample the twin refuses or loses is counted here (``Health.counters``) and shows in
the model status (WARN in the period it happened, the totals as key-values): rejected
inputs, dropped or late measurements, gaps in the plant stamps. Statuses follow
diagnostic_msgs/DiagnosticStatus (OK 0, WARN 1, ERROR 2, STALE 3); see docs/twin.md.
"""

from __future__ import annotations

import statistics
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from gt_twin.twin.clock import NS_PER_S
from gt_twin.twin.monitoring import ERROR, LEVEL_NAMES, OK, STALE, WARN

if TYPE_CHECKING:
    from gt_twin.twin.runtime import TwinRuntime

MODEL_ERROR_STEPS = 10  # consecutive rejected steps that make the model status ERROR
LOSS_HOLD_S = 10.0  # s (caller's clock) a loss keeps the model status WARN
RANK = {OK: 0, WARN: 1, STALE: 2, ERROR: 3}  # which level a status shows when several apply
COUNTERS = ("inputs", "inputs_rejected", "duplicate_stamps", "samples", "measurements",
            "residuals", "queued", "queue_dropped", "late_dropped", "reset_dropped",
            "trims", "resets", "trim_failures", "steps_rejected", "factor_changes",
            "factors_rejected", "inputs_superseded", "speed_rejected", "measurements_answered",
            "values_rejected", "input_gaps", "inputs_missing", "measurement_gaps",
            "measurements_missing", "dds_lost_inputs", "dds_lost_measurements")
# counters that make the model status WARN in a period where they grew: (key, text)
LOSS_WARNINGS = (("inputs_rejected", "input samples rejected: {input_error}"),
                 ("queue_dropped", "measurements dropped (queue full)"),
                 ("late_dropped", "measurements older than the history"),
                 ("reset_dropped", "measurements dropped by a reset"),
                 ("speed_rejected", "measured n samples rejected (n held): {measurement_error}"),
                 ("values_rejected", "measured values rejected (no residual): "
                  "{value_error}"),
                 ("inputs_missing", "plant/inputs samples missing (gaps in the stamps; "
                  "the held input integrated over them)"),
                 ("measurements_missing", "plant/measurements samples missing (gaps in the "
                  "stamps)"),
                 ("dds_lost_inputs", "plant/inputs messages lost in the middleware"),
                 ("dds_lost_measurements", "plant/measurements messages lost in the "
                  "middleware"))


def fmt(x: float) -> str:
    return f"{x:.6g}"


@dataclass
class Diagnostic:
    """A diagnostic_msgs/DiagnosticStatus as plain data (level 0 OK .. 3 STALE)."""

    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str] = field(default_factory=dict)

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES[self.level]


class Health:
    """Counters, last errors and model timing; ``mark()`` starts a diagnostics period."""

    def __init__(self) -> None:
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.last_report: Any = None
        self.consecutive_rejects = 0
        self.input_error = ""
        self.measurement_error = ""
        self.reset_reason = ""
        self.last_good_input_s: float | None = None
        self.model_wall = 0.0  # s of wall time spent in the model
        self.model_plant = 0.0  # s of plant time integrated
        self._counter_mark = dict(self.counters)
        self._period_mark = (0.0, 0.0)
        self.recent_loss: dict[str, tuple[float, int]] = {}  # key -> (when, how many)

    def count(self, key: str, k: int = 1) -> None:
        self.counters[key] += k

    def since_mark(self) -> dict[str, int]:
        """Counter increments since the last diagnostics period."""
        mark = self._counter_mark
        return {k: v - mark.get(k, 0) for k, v in self.counters.items()}

    def period_timing(self) -> tuple[float, float]:
        """(wall s, plant s) spent in the model since the last diagnostics period."""
        return (self.model_wall - self._period_mark[0],
                self.model_plant - self._period_mark[1])

    def mark(self) -> None:
        self._counter_mark = dict(self.counters)
        self._period_mark = (self.model_wall, self.model_plant)

    def realtime_factor(self) -> float:
        return self.model_plant / self.model_wall if self.model_wall > 0 else 0.0

    def input_age(self, now_s: float) -> float | None:
        return None if self.last_good_input_s is None else now_s - self.last_good_input_s


def model_status(rt: TwinRuntime, now_s: float) -> Diagnostic:
    """``<name>: model``: solver, clock, inputs, counters (docs/twin.md)."""
    h, clock, cfg = rt.health, rt.clock, rt.config
    c = h.counters
    d = h.since_mark()
    age = h.input_age(now_s)
    rep = h.last_report
    wall, plant = h.period_timing()
    u = rt.held_inputs
    values = {
        "model": type(rt.model).__name__, "mode": rt.mode, "dstep_s": fmt(rt.model.dstep),
        "solver_status": rep.status if rep is not None else "none",
        "solver_message": rep.message if rep is not None else "",
        "model_time_s": fmt(clock.last_ns / NS_PER_S) if clock.trimmed else "none",
        "input_age_s": fmt(age) if age is not None else "never",
        "stale_timeout_s": fmt(cfg.stale_timeout),
        "realtime_factor": fmt(plant / wall) if wall > 0 else "n/a",
        "realtime_factor_total": fmt(h.realtime_factor()),
        "queue_length": str(len(rt.queue)),
        "held_inputs": ("none" if u is None else
                        " ".join(f"{k}={v:.6g}" for k, v in u.items())),
        "last_input_error": h.input_error,
        "last_measurement_error": h.measurement_error or rt.answers.last_error,
        "last_reset": h.reset_reason,
        "input_period_s": fmt(rt.input_gaps.period_s) if rt.input_gaps.period_s else "n/a",
        "longest_input_gap_s": fmt(rt.input_gaps.longest_s),
        "longest_measurement_gap_s": fmt(rt.measurement_gaps.longest_s),
    }
    values.update({k: str(v) for k, v in c.items()})
    issues: list[tuple[int, str]] = []
    if not clock.trimmed:
        if c["trim_failures"]:
            issues.append((ERROR, "trim failed: " + h.reset_reason))
        else:
            issues.append((STALE, "waiting for " + (rt.waiting_for or "plant/inputs")))
    else:
        if age is None or age > cfg.stale_timeout:
            issues.append((STALE, f"no valid input for {age:.3g} s" if age is not None
                           else "no valid input yet"))
        if clock.stale_model:
            issues.append((STALE, f"settling after {clock.settle_reason}"))
        newest_n = rt.speed.newest_ns() if rt.grid else None
        if newest_n is not None:
            held = (clock.last_ns - newest_n) / NS_PER_S
            values["speed_held_s"] = fmt(max(held, 0.0))
            if held > cfg.stale_timeout and "n" not in (u or {}):
                issues.append((WARN, f"shaft speed n held for {held:.3g} s of plant time "
                               "(no valid n on plant/measurements)"))
        if h.consecutive_rejects >= MODEL_ERROR_STEPS:
            issues.append((ERROR, f"{h.consecutive_rejects} consecutive steps "
                           f"rejected: {rep.message if rep else ''}"))
        elif d["steps_rejected"]:
            issues.append((WARN, f"{d['steps_rejected']} steps rejected"))
    for key, text in LOSS_WARNINGS:  # WARN from the loss on, for LOSS_HOLD_S
        inc = d.get(key, 0)
        when, n = h.recent_loss.get(key, (None, 0))
        if inc:
            n = inc + (n if when is not None and now_s - when <= LOSS_HOLD_S else 0)
            when = now_s
            h.recent_loss[key] = (when, n)
        if when is not None and now_s - when <= LOSS_HOLD_S:
            ago = "" if inc else f" (last {now_s - when:.3g} s ago)"
            issues.append((WARN, f"{n} " + text.format(
                input_error=h.input_error, measurement_error=h.measurement_error,
                value_error=rt.answers.last_error) + ago))
    level = max((lvl for lvl, _ in issues), key=RANK.__getitem__, default=OK)
    msgs = [m for _, m in issues]
    if rt.schedule.changing:
        msgs.append("blending in new correction factors")
    return Diagnostic(f"{rt.name}: model", level, "; ".join(msgs) or "running",
                      rt.hardware_id, values)


def channel_status(rt: TwinRuntime, ch: str, stamp: int | None) -> Diagnostic:
    """``<name>: residual <ch>``: the detector's level, paused while settling."""
    det = rt.detectors[ch]
    ans = rt.answers
    values = det.describe()
    monitor = getattr(rt, "monitor", None)
    r = ans.last_residual.get(ch)
    values["residual"] = fmt(r) if r is not None else "none"
    values["invalid_measurements"] = str(ans.invalid_channel[ch])
    if stamp is None or ch not in ans.last_residual:
        level, msg = STALE, "no residual yet"
    elif rt.settling(stamp):
        level, msg = STALE, f"paused: {rt.clock.settle_reason}"
    elif monitor is not None:  # reference detectors: the alarm says what and since when
        level, msg = (OK if det.learning else det.level), monitor.message(ch)
    elif det.learning:
        level = OK
        msg = f"learning the noise level ({det.n_learn}/{det.config.learn_samples})"
    else:
        level = det.level
        msg = {OK: "residual within the noise", WARN: "residual drifting (WARN)",
               ERROR: "residual far outside the noise (ERROR)"}[level]
    return Diagnostic(f"{rt.name}: residual {ch}", level, msg, rt.hardware_id, values)


def unit_status(rt: TwinRuntime, stamp: int | None) -> Diagnostic:
    """``<name>: residual unit``: the MEWMA across channels of the reference monitor, and
    the active alarms in one line (docs/monitoring.md)."""
    m = rt.monitor
    values = {"reference": m.source, "blocks": str(m.blocks), "relearns": str(m.relearns),
              "last_relearn": m.last_relearn,
              "active_alarms": "; ".join(a.text() for a in m.alarms.active.values())}
    if m.det is not None:
        thr = m.det.thr.mewma
        values.update({"mewma_t2": fmt(m.det.t2), "mewma_warn_error": f"{thr[0]:.4g} / "
                       f"{thr[1]:.4g}"})
    if stamp is None:
        level, msg = STALE, "no residual yet"
    elif rt.settling(stamp):
        level, msg = STALE, f"paused: {rt.clock.settle_reason}"
    else:
        level = OK if m.learning else m.unit_level
        msg = m.unit_message()
    return Diagnostic(f"{rt.name}: residual unit", level, msg, rt.hardware_id, values)


def calibration_status(rt: TwinRuntime, now_s: float) -> Diagnostic:
    """``<name>: calibration``: source, factors, age, quality; ERROR when pushed ones failed."""
    sch = rt.schedule
    info = sch.calibration
    values = {"source": info.source}
    values.update({f"factor.{k}": fmt(v) for k, v in sch.factors.as_dict().items()})
    if info.created_unix is not None:
        values["age_s"] = fmt(time.time() - info.created_unix)
    elif info.applied_s is not None:
        values["age_s"] = fmt(now_s - info.applied_s)
    values.update({f"quality.{k}": v for k, v in info.quality.items()})
    msg = ("default factors (not calibrated)" if info.source == "default"
           else f"factors from {info.source}")
    if sch.changing:
        msg += "; blending in"
    level = OK
    if sch.error:
        level, msg = ERROR, f"{sch.error}; still using {msg}"
    values["factors_rejected"] = str(rt.health.counters["factors_rejected"])
    return Diagnostic(f"{rt.name}: calibration", level, msg, rt.hardware_id, values)


class StreamGaps:
    """Holes in one plant stream's stamps: samples the plant sent that never arrived.

    The nominal period is the median of the last ``window`` sample intervals (learned after
    8); an interval above ``factor`` x the period is a gap of round(dt / period) - 1
    missing samples. A sample arriving late into a counted gap takes one back; 8 gaps in a
    row are a new sampling rate, not a loss (their count is taken back and the period
    re-learned). Time going back by more than ``reset_s`` restarts the stream (a bag loop).
    Nothing can reveal samples lost after the newest one that arrived.
    """

    def __init__(self, window: int = 64, factor: float = 1.5, reset_s: float = 5.0) -> None:
        self.dts: deque[int] = deque(maxlen=window)
        self.factor = factor
        self.reset_ns = int(reset_s * NS_PER_S)
        self.newest_ns: int | None = None
        self.period_ns: int | None = None
        self.longest_s = 0.0
        self._open: deque[list[int]] = deque(maxlen=16)  # [start, end, missing] of gaps
        self._run: list[tuple[int, int]] = []  # consecutive gaps: (dt, missing)
        self._since = 0

    @property
    def period_s(self) -> float | None:
        return self.period_ns / NS_PER_S if self.period_ns else None

    def see(self, stamp_ns: int) -> tuple[int, int]:
        """One sample's stamp; returns (new gaps, change of the missing count)."""
        last = self.newest_ns
        if last is None or stamp_ns < last - self.reset_ns:
            self.newest_ns = stamp_ns
            self._run.clear()
            return 0, 0
        dt = stamp_ns - last
        if dt <= 0:  # late or duplicate: does it fill a counted gap?
            for g in self._open:
                if g[0] < stamp_ns < g[1] and g[2] > 0:
                    g[2] -= 1
                    return 0, -1
            return 0, 0
        self.newest_ns = stamp_ns
        p = self.period_ns
        if p and dt > self.factor * p:
            missing = max(int(round(dt / p)) - 1, 1)
            self._open.append([last, stamp_ns, missing])
            self._run.append((dt, missing))
            self.longest_s = max(self.longest_s, dt / NS_PER_S)
            if len(self._run) >= 8:  # a new sampling rate, not a loss
                back = sum(m for _, m in self._run)
                self.dts.clear()
                self.dts.extend(d for d, _ in self._run)
                self.period_ns = int(statistics.median(self.dts))
                self._run.clear()
                self._open.clear()
                return -7, -(back - missing)
            return 1, missing
        self._run.clear()
        self.dts.append(dt)
        self._since += 1
        if self.period_ns is None and len(self.dts) >= 8 or self._since >= 16:
            self.period_ns = int(statistics.median(self.dts))
            self._since = 0
        return 0, 0
