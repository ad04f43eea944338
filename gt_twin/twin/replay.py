"""Replay a plant bag through the twin in-process (``gt-twin replay``), without ROS.

The bag's ``plant/inputs`` and ``plant/measurements`` messages are fed in log-time order
through a :class:`~gt_twin.twin.runtime.TwinRuntime` (the same code the node runs), the
twin's messages are written into an output bag (``twin/measurements``, ``twin/residuals``,
``twin/state``, ``twin/correction``, ``/diagnostics``) and a PNG report shows measured vs
simulated vs residual per channel with the detectors' WARN / ERROR spans.

Messages are taken in windows of ``diagnostics_period`` s of log time (cut before any input
that goes back in time or jumps beyond ``max_gap``): in grid mode the shaft speed n of the
window's measurements first (the boundary condition, held by stamp), then the window's
inputs (one jitted run), then its measurements. Because a measurement is answered with the
model at its stamp whatever the arrival order, and n is looked up by stamp, this gives the
same residuals as one message at a time (the ``--ros`` check compares them with what a live
twin node publishes). Times in the JSON (``first_warn_s``, spans) are seconds from the
bag's first plant stamp.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gt_twin.bagio import JOINT_STATE, BagWriter, open_bag
from gt_twin.bagio.joint_state_cdr import decode_joint_state, encode_joint_state
from gt_twin.bagio.series import INPUTS_TOPIC, MEASUREMENTS_TOPIC, joint_state_stamp_ns
from gt_twin.bagio.topics import normalize_topic
from gt_twin.errors import BagError
from gt_twin.twin.monitoring import ERROR, LEVEL_NAMES, WARN
from gt_twin.twin.runtime import (
    NS_PER_S,
    TOPIC_CORRECTION,
    TOPIC_MEASUREMENTS,
    TOPIC_RESIDUALS,
    TOPIC_STATE,
    CalibrationInfo,
    Diagnostic,
    RuntimeConfig,
    Stamped,
    TwinRuntime,
    load_calibration,
)

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
OUTPUT_TOPICS = (TOPIC_MEASUREMENTS, TOPIC_RESIDUALS, TOPIC_STATE, TOPIC_CORRECTION)


@dataclass
class PlantMessages:
    """The plant messages of a bag in log-time order: ``kind`` 0 input, 1 measurement."""

    log_ns: np.ndarray
    kind: np.ndarray
    stamp_ns: np.ndarray
    names: list[Sequence[str]]
    values: list[np.ndarray]
    namespace: str  # of the plant topics ("" = root)
    report: Any = None

    def __len__(self) -> int:
        return int(self.log_ns.size)


def read_plant_messages(path: str | Path, namespace: str | None = None) -> PlantMessages:
    """Both plant topics of a bag, decoded, sorted by log time (stable).

    A plant topic of another type than JointState is one BagError line (nothing is guessed
    from it); what the read lost is in ``report`` (see :func:`read_warning`).
    """
    bag = open_bag(path)
    rows: list[tuple[int, int, int, Sequence[str], np.ndarray]] = []
    topics: dict[int, set[str]] = {0: set(), 1: set()}
    wrong: dict[str, str] = {}  # plant topic -> its type, when not JointState
    wanted = (INPUTS_TOPIC, MEASUREMENTS_TOPIC)
    for m in bag.iter_messages(list(wanted), namespace,
                               decoders={JOINT_STATE: decode_joint_state}):
        kind = 0 if m.topic.endswith("/" + INPUTS_TOPIC) else 1
        topics[kind].add(m.topic)
        msg = m.msg
        names, position = _field(msg, "name"), _field(msg, "position")
        if names is None or position is None:  # not a JointState
            wrong.setdefault(m.topic, type(msg).__name__)
            continue
        rows.append((m.log_time_ns, kind, joint_state_stamp_ns(msg, m.log_time_ns),
                     list(names), np.asarray(position, dtype=np.float64)))
    report = bag.report
    for topic in topics[0] | topics[1]:
        msgtype = report.topics.get(topic, "")
        if msgtype and msgtype != JOINT_STATE:
            wrong[topic] = msgtype
    if wrong:
        raise BagError(f"{path}: plant topic(s) of the wrong type: "
                       + ", ".join(f"{t} is {k}, not {JOINT_STATE}"
                                   for t, k in sorted(wrong.items())))
    for kind, found in topics.items():
        if len(found) > 1:
            raise BagError(f"{path}: {wanted[kind]} matches several topics {sorted(found)}; "
                           "pass a namespace")
    if not rows:
        lost = report.loss_note()
        raise BagError(f"{path}: no messages on {INPUTS_TOPIC} or {MEASUREMENTS_TOPIC}; "
                       f"topics found: {sorted(report.topics) or 'none'}"
                       + (f"; read lost: {lost}" if lost else ""))
    order = sorted(range(len(rows)), key=lambda i: rows[i][0])
    rows = [rows[i] for i in order]
    topic = next(iter(topics[0] or topics[1]))
    ns = topic.rsplit("/plant/", 1)[0].strip("/")
    return PlantMessages(np.array([r[0] for r in rows], dtype=np.int64),
                         np.array([r[1] for r in rows], dtype=np.int8),
                         np.array([r[2] for r in rows], dtype=np.int64),
                         [r[3] for r in rows], [r[4] for r in rows], ns, report)


def _field(msg: Any, name: str) -> Any:
    if isinstance(msg, dict):
        return msg.get(name)
    return getattr(msg, name, None)


def read_warning(report: Any) -> str:
    """'' when the whole bag was read, else one line saying what was not."""
    lost = report.loss_note() if report is not None else ""
    return f"bag partly read: {lost} - replayed what was intact" if lost else ""


def diagnostic_array_dict(stamp_ns: int, statuses: Sequence[Diagnostic]) -> dict[str, Any]:
    """A diagnostic_msgs/DiagnosticArray as the dict BagWriter.write takes."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    return {"header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": ""},
            "status": [{"level": d.level, "name": d.name, "message": d.message,
                        "hardware_id": d.hardware_id,
                        "values": [{"key": k, "value": v} for k, v in d.values.items()]}
                       for d in statuses]}


def encode_diagnostic_array(stamp_ns: int, statuses: Sequence[Diagnostic]) -> bytes:
    """CDR (XCDR1, little endian) of a diagnostic_msgs/DiagnosticArray, like rosbag2's.

    Byte-identical to mcap_ros2's generic encoder (test_replay checks), ~50x faster.
    """
    buf = bytearray(b"\x00\x01\x00\x00")
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    buf += struct.pack("<iI", sec, nsec)

    def string(text: str) -> None:
        buf.extend(b"\x00" * (-(len(buf) - 4) % 4))
        data = text.encode("utf-8")
        buf.extend(struct.pack("<I", len(data) + 1))
        buf.extend(data)
        buf.append(0)

    def count(n: int) -> None:
        buf.extend(b"\x00" * (-(len(buf) - 4) % 4))
        buf.extend(struct.pack("<I", n))

    string("")  # header.frame_id
    count(len(statuses))
    for d in statuses:
        buf.append(d.level & 0xFF)
        string(d.name)
        string(d.message)
        string(d.hardware_id)
        count(len(d.values))
        for k, v in d.values.items():
            string(k)
            string(v)
    return bytes(buf)


class _Outputs:
    """Output bag (optional) plus the residual / level record for the JSON and report."""

    def __init__(self, path: Path | None, namespace: str, channels: tuple[str, ...]) -> None:
        self.channels = channels
        self.learned_ns: dict[str, int | None] = dict.fromkeys(channels)
        self.writer = BagWriter(path, overwrite=True).open() if path is not None else None
        self.topics = {}
        if self.writer is not None:
            for t in OUTPUT_TOPICS:
                self.topics[t] = self.writer.add_topic(normalize_topic(t, namespace),
                                                       JOINT_STATE)
            self.writer.add_topic(DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY)
        self.res_ns: list[int] = []
        self.res: list[list[float]] = []  # per residual message: channels (NaN if absent)
        self.meas: list[list[float]] = []
        self.levels: list[list[int]] = []  # detector levels after the residual (-1 paused)
        self.counts = dict.fromkeys(OUTPUT_TOPICS, 0)
        self.diagnostics: list[tuple[int, list[Diagnostic]]] = []

    def write(self, items: Sequence[Stamped]) -> None:
        w = self.writer
        for s in items:
            self.counts[s.topic] += 1
            if w is not None:
                sec, nsec = divmod(s.stamp_ns, NS_PER_S)
                w.write_raw(self.topics[s.topic],
                            encode_joint_state(sec, nsec, s.names, s.values), s.stamp_ns)

    def diag(self, stamp_ns: int, statuses: list[Diagnostic]) -> None:
        self.diagnostics.append((stamp_ns, statuses))
        if self.writer is not None:
            self.writer.write_raw(DIAGNOSTICS_TOPIC,
                                  encode_diagnostic_array(stamp_ns, statuses), stamp_ns)

    def close(self) -> Path | None:
        return self.writer.close() if self.writer is not None else None


@dataclass
class ReplayResult:
    """What a replay produced; ``summary()`` is the JSON of ``gt-twin replay``."""

    bag: str
    namespace: str
    model: str
    mode: str
    channels: tuple[str, ...]  # compared channels of the mode (columns of the arrays)
    start_ns: int  # the bag's first plant stamp: times in the JSON count from it
    samples: int
    measurements: int
    duration_s: float
    wall_s: float
    residual_ns: np.ndarray
    residuals: np.ndarray  # (N, 5) in ``channels`` order, NaN where a channel was absent
    measured: np.ndarray  # (N, 5)
    levels: np.ndarray  # (N, 5) detector level after each residual, -1 while paused
    learned_ns: dict[str, int | None]  # stamp of the first residual after learning
    counters: dict[str, int]
    factors: dict[str, float]
    output_bag: str | None = None
    report: str | None = None
    final_diagnostics: list[Diagnostic] = field(default_factory=list)
    outputs: dict[str, int] = field(default_factory=dict)
    read: dict[str, Any] | None = None  # the bag reader's ReadReport (as_dict)
    read_warning: str = ""  # '' when the whole bag was read, else what was lost
    monitor: dict[str, Any] | None = None  # the reference detectors (--reference)

    @property
    def realtime_factor(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf

    def residual_map(self) -> dict[int, dict[str, float]]:
        """stamp_ns -> {channel: residual} of every residual message."""
        out = {}
        for stamp, row in zip(self.residual_ns.tolist(), self.residuals, strict=True):
            out[int(stamp)] = {c: float(v) for c, v in zip(self.channels, row, strict=True)
                               if math.isfinite(v)}
        return out

    def detector_summary(self) -> dict[str, dict[str, Any]]:
        """Per channel: final / max level, first WARN / ERROR, seconds in each, spans.

        Times are seconds from the bag's first plant stamp; ``alarm_s`` is the time at
        WARN or above, ``warn_s`` / ``error_s`` the time at exactly that level.
        """
        t = (self.residual_ns - self.start_ns) / NS_PER_S
        out = {}
        for j, ch in enumerate(self.channels):
            lv = self.levels[:, j] if self.levels.size else np.zeros(0, dtype=int)
            spans = level_spans(t, lv)
            first = {lvl: next((s for s, _, x in spans if x >= lvl), None)
                     for lvl in (WARN, ERROR)}
            learned = self.learned_ns.get(ch)
            out[ch] = {
                "final": LEVEL_NAMES[int(lv[-1])] if lv.size and lv[-1] >= 0 else "STALE",
                "max": LEVEL_NAMES[int(max(lv.max(), 0))] if lv.size else "OK",
                "first_warn_s": first[WARN], "first_error_s": first[ERROR],
                "alarm_s": float(sum(b - a for a, b, x in spans if x >= WARN)),
                "warn_s": float(sum(b - a for a, b, x in spans if x == WARN)),
                "error_s": float(sum(b - a for a, b, x in spans if x == ERROR)),
                "learned_s": (learned - self.start_ns) / NS_PER_S if learned is not None
                else None,
                "spans": [[a, b, LEVEL_NAMES[x]] for a, b, x in spans if x >= WARN],
            }
        return out

    def summary(self) -> dict[str, Any]:
        rms = {}
        for j, ch in enumerate(self.channels):
            col = self.residuals[:, j] if self.residuals.size else np.zeros(0)
            col = col[np.isfinite(col)]
            rms[ch] = float(np.sqrt(np.mean(col ** 2))) if col.size else None
        det = self.detector_summary()
        return {
            "bag": self.bag, "namespace": self.namespace, "model": self.model,
            "mode": self.mode, "channels": list(self.channels),
            "samples": self.samples, "measurements": self.measurements,
            "residuals": int(self.residual_ns.size),
            "residual_rms": rms, "realtime_factor": self.realtime_factor,
            "alarm_s": {ch: {"WARN": d["warn_s"], "ERROR": d["error_s"]}
                        for ch, d in det.items()},
            "duration_s": self.duration_s, "wall_s": self.wall_s,
            "detectors": det, "counters": dict(self.counters),
            "outputs": dict(self.outputs), "factors": self.factors,
            "output_bag": self.output_bag, "report": self.report,
            "diagnostics": [{"name": d.name, "level": d.level_name, "message": d.message}
                            for d in self.final_diagnostics],
            "read": self.read, "read_warning": self.read_warning,
            **({"monitor": self.monitor} if self.monitor is not None else {}),
        }


def monitor_summary(rt: TwinRuntime) -> dict[str, Any]:
    """The reference detectors' part of the replay JSON: reference, thresholds, alarms."""
    m = rt.monitor
    out: dict[str, Any] = {"reference": m.model.summary() if m.model is not None else None,
                           "source": m.source, "method": m.cfg.method, "blocks": m.blocks,
                           "held_blocks": m.held_blocks,  # outside the reference's coverage
                           "monitored_fraction": (m.blocks / (m.blocks + m.held_blocks)
                                                  if m.blocks + m.held_blocks else None),
                           "config": {k: v for k, v in m.cfg.__dict__.items()},
                           "unit_level": LEVEL_NAMES[m.unit_level],
                           "alarms": m.alarms.as_dict()}
    if m.det is not None:
        out["thresholds"] = {c: {"ewma_L": t.ewma, "cusum_k": t.cusum_k, "cusum_h": t.cusum}
                             for c, t in zip(m.channels, m.det.thr_ch, strict=True)}
        out["thresholds"]["unit_mewma_H"] = m.det.thr.mewma
    return out


def level_spans(t: np.ndarray, levels: np.ndarray) -> list[tuple[float, float, int]]:
    """Runs of equal level as ``(start_s, end_s, level)`` (end = next sample's time)."""
    spans: list[tuple[float, float, int]] = []
    n = int(levels.size)
    i = 0
    while i < n:
        j = i
        while j + 1 < n and levels[j + 1] == levels[i]:
            j += 1
        end = float(t[j + 1]) if j + 1 < n else float(t[j])
        spans.append((float(t[i]), end, int(levels[i])))
        i = j + 1
    return spans


def make_runtime(model: str = "icv", correction: str | Path | None = None,
                 config: RuntimeConfig | None = None, name: str = "twin",
                 hardware_id: str = "gt_twin", mode: str | None = None) -> TwinRuntime:
    """A runtime with the factors of a correction / calibration file (or the defaults).

    ``mode`` (grid | island) overrides the config's (default grid).
    """
    cfg = RuntimeConfig(model=model) if config is None else replace(config, model=model)
    if mode is not None:
        cfg = replace(cfg, mode=mode)
    factors, info = (load_calibration(correction) if correction
                     else (None, CalibrationInfo()))
    return TwinRuntime(cfg, factors, name=name, hardware_id=hardware_id, calibration=info)


def replay(bag: str | Path, *, model: str = "icv", correction: str | Path | None = None,
           out: str | Path | None = None, namespace: str | None = None,
           config: RuntimeConfig | None = None, diagnostics_period: float = 1.0,
           report: bool = True, runtime: TwinRuntime | None = None,
           messages: PlantMessages | None = None, mode: str | None = None,
           reference: str | Path | None = None, monitor: Any = None) -> ReplayResult:
    """Replay ``bag`` in-process; write ``<out>/<bag>_twin`` (bag) and ``_report.png``.

    ``mode`` grid | island (default: the config's, grid). ``reference``: a healthy bag (or
    the calibration record made from one) the detectors judge the residuals against
    (:mod:`gt_twin.twin.reference_monitor`; ``monitor`` its MonitorConfig).
    """
    msgs = messages if messages is not None else read_plant_messages(bag, namespace)
    rt = runtime or make_runtime(model, correction, config, mode=mode)
    if reference is not None:
        from gt_twin.twin.reference_monitor import learn_for_runtime

        if str(reference) == "learn":  # learn on the bag's own first window
            rt.use_reference(None, monitor)
        else:
            learn_for_runtime(rt, str(reference), monitor, namespace)
    if rt.monitor is not None and len(msgs):
        rt.monitor.set_origin(int(msgs.stamp_ns.min()))
    channels = rt.channels
    out_dir = Path(out) if out is not None else None
    stem = Path(bag).name.removesuffix(".mcap") or "bag"
    bag_path = out_dir / f"{stem}_twin" if out_dir is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    outs = _Outputs(bag_path, msgs.namespace, channels)
    period_ns = int(diagnostics_period * NS_PER_S)
    gap_ns = int(rt.config.max_gap * NS_PER_S)
    N = len(msgs)
    kind, stamps, logt = msgs.kind, msgs.stamp_ns, msgs.log_ns
    latest = int(stamps[0]) if N else 0
    next_diag = None
    wall0 = time.perf_counter()
    if N:
        outs.write([rt.correction_message(int(stamps[0]))])
    i = 0
    last_in: int | None = None
    while i < N:
        end_log = int(logt[i]) + period_ns
        j = i
        inputs: list[tuple[int, Sequence[str], np.ndarray]] = []
        meas: list[int] = []
        while j < N and int(logt[j]) < end_log:
            if kind[j] == 0:
                s = int(stamps[j])
                if last_in is not None and (s <= last_in or s - last_in > gap_ns) and (
                        inputs or meas):
                    break  # a reset: let the messages before it go first
                inputs.append((s, msgs.names[j], msgs.values[j]))
                last_in = s
            else:
                meas.append(j)
            j += 1
        if rt.grid:  # the window's n first: the boundary condition, looked up by stamp
            for k in meas:
                rt.note_speed(int(stamps[k]), msgs.names[k], msgs.values[k])
        if inputs:
            outs.write(rt.on_inputs_many(inputs))
        for k in meas:
            r = rt.on_measurements(int(stamps[k]), msgs.names[k], msgs.values[k])
            outs.write(r)
            for s in r:
                _record(outs, rt, s, msgs.names[k], msgs.values[k])
        latest = max(latest, int(stamps[i:j].max()))
        if next_diag is None:
            next_diag = latest + period_ns
        if latest >= next_diag or j >= N:
            outs.diag(latest, rt.diagnostics(latest / NS_PER_S))
            next_diag = latest + period_ns
        i = j
    wall = time.perf_counter() - wall0
    out_bag = outs.close()
    duration = float((stamps.max() - stamps.min()) / NS_PER_S) if N else 0.0
    res = ReplayResult(
        bag=str(bag), namespace=msgs.namespace,
        model=str(getattr(rt.model, "kind", type(rt.model).__name__)), mode=rt.mode,
        channels=channels, start_ns=int(stamps.min()) if N else 0,
        learned_ns=dict(outs.learned_ns),
        samples=int(np.sum(kind == 0)), measurements=int(np.sum(kind == 1)), duration_s=duration,
        wall_s=wall, residual_ns=np.asarray(outs.res_ns, dtype=np.int64),
        residuals=np.asarray(outs.res, dtype=float).reshape(-1, len(channels)),
        measured=np.asarray(outs.meas, dtype=float).reshape(-1, len(channels)),
        levels=np.asarray(outs.levels, dtype=int).reshape(-1, len(channels)),
        counters=dict(rt.counters), factors=rt.factors.as_dict(),
        output_bag=str(out_bag) if out_bag is not None else None,
        final_diagnostics=outs.diagnostics[-1][1] if outs.diagnostics else [],
        outputs={k: v for k, v in outs.counts.items()},
        read=msgs.report.as_dict() if msgs.report is not None else None,
        read_warning=read_warning(msgs.report))
    if rt.monitor is not None:
        res.monitor = monitor_summary(rt)
    if report and out_dir is not None:
        res.report = str(plot_report(res, out_dir / f"{stem}_report.png"))
    return res


def _record(outs: _Outputs, rt: TwinRuntime, s: Stamped, names: Sequence[str],
            values: np.ndarray) -> None:
    if s.topic != TOPIC_RESIDUALS:
        return
    d = s.as_dict()
    m = dict(zip(names, values.tolist() if hasattr(values, "tolist") else values,
                 strict=False))
    if rt.grid:
        ng = rt.ngen.at(s.stamp_ns)
        m["Ngen"] = ng if ng is not None else math.nan
    ch = outs.channels
    outs.res_ns.append(s.stamp_ns)
    outs.res.append([d.get(c, math.nan) for c in ch])
    outs.meas.append([float(m.get(c, math.nan)) for c in ch])
    paused = rt.settling(s.stamp_ns)
    outs.levels.append([-1 if paused else rt.detectors[c].level for c in ch])
    for c in ch:
        if outs.learned_ns.get(c) is None and not rt.detectors[c].learning:
            outs.learned_ns[c] = s.stamp_ns


# ---------------------------------------------------------------------- report
def plot_report(res: ReplayResult, path: Path) -> Path:
    """Measured vs simulated (left) and residual with WARN / ERROR spans (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gt_twin.units import axis_label, to_display, utc

    t = (res.residual_ns - res.start_ns) / NS_PER_S  # s from the bag's start, as the JSON
    nch = len(res.channels)
    fig, axes = plt.subplots(nch, 2, figsize=(13, 2.3 * nch),
                             sharex=True, squeeze=False)
    colours = {WARN: ("#f0c419", "WARN"), ERROR: ("#d62728", "ERROR"), -1: ("#bbbbbb",
                                                                            "paused")}
    for j, ch in enumerate(res.channels):
        m = res.measured[:, j] if res.measured.size else np.zeros(0)
        r = res.residuals[:, j] if res.residuals.size else np.zeros(0)
        sim = m * (1.0 - r)
        ax, axr = axes[j]
        ax.plot(t, to_display(ch, m), ".", ms=1.5, color="#1f77b4", label="measured")
        ax.plot(t, to_display(ch, sim), "-", lw=1.0, color="#ff7f0e", label="simulated")
        ax.set_ylabel(axis_label(ch))
        axr.plot(t, 100.0 * r, "-", lw=0.7, color="#2ca02c")
        axr.set_ylabel(f"residual {ch} [%]")
        axr.axhline(0.0, color="k", lw=0.5)
        lv = res.levels[:, j] if res.levels.size else np.zeros(0, dtype=int)
        seen = set()
        for a, b, x in level_spans(t, lv):
            if x in colours:
                c, name = colours[x]
                axr.axvspan(a, max(b, a + 1e-3), color=c, alpha=0.3,
                            label=None if name in seen else name)
                seen.add(name)
        if j == 0:
            ax.legend(loc="best", fontsize=8)
        if seen:
            axr.legend(loc="best", fontsize=8)
    xl = f"time from the bag's start [s] (start {utc(res.start_ns / NS_PER_S)})"
    axes[-1][0].set_xlabel(xl)
    axes[-1][1].set_xlabel(xl)
    fig.suptitle(f"{Path(res.bag).name}: {res.model.upper()} twin ({res.mode} mode), "
                 f"{res.samples} input "
                 f"samples, residual = (measured - simulated) / measured, in %")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def compare_residuals(a: dict[int, dict[str, float]], b: dict[int, dict[str, float]]
                      ) -> dict[str, Any]:
    """Largest |difference| between two residual maps (stamp -> channel -> value)."""
    only_a = sorted(set(a) - set(b))
    only_b = sorted(set(b) - set(a))
    worst = 0.0
    for s in set(a) & set(b):
        if set(a[s]) != set(b[s]):
            worst = math.inf
            continue
        for c, v in a[s].items():
            worst = max(worst, abs(v - b[s][c]))
    return {"max_abs_diff": worst, "only_in_process": len(only_a), "only_ros": len(only_b),
            "compared": len(set(a) & set(b))}
