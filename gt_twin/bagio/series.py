"""Named time series <-> ``sensor_msgs/JointState`` topics (the twin's stamped named vectors).

A JointState carries channel names in ``name`` and SI values in ``position``; ``header.stamp``
is the time (plant time), falling back to the log time when the stamp is zero. Channels are
matched by name in any order; a message that lacks a channel gives NaN there and is counted
in :attr:`NamedSeries.missing`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gt_twin.bagio.joint_state_cdr import decode_joint_state, encode_joint_state
from gt_twin.bagio.qos import default_kind
from gt_twin.bagio.reader import ReadReport, open_bag
from gt_twin.bagio.topics import normalize_topic, topic_matches
from gt_twin.bagio.writer import BagWriter
from gt_twin.errors import BagError, InputError

JOINT_STATE = "sensor_msgs/msg/JointState"
INPUTS_TOPIC = "plant/inputs"
MEASUREMENTS_TOPIC = "plant/measurements"
# Channel names of contracts.md ("Units and names"); extra channels are carried through.
PLANT_INPUTS: tuple[str, ...] = ("T0", "P0", "Wf", "Ngen", "IGV")
PLANT_MEASURED: tuple[str, ...] = ("T3", "P3", "T7", "P7", "n")
_NS_PER_S = 1_000_000_000


@dataclass(frozen=True, eq=False)
class NamedSeries:
    """Samples of named channels: ``values[i, j]`` is channel ``names[j]`` at ``stamps_ns[i]``."""

    stamps_ns: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    missing: Mapping[str, int] = field(default_factory=dict)  # channel -> messages without it
    topic: str = ""  # the topic it was read from, if any

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if len(set(names)) != len(names):
            raise InputError(f"NamedSeries names must be unique, got {names}")
        stamps = np.asarray(self.stamps_ns)
        if stamps.ndim != 1 or not (stamps.size == 0 or np.issubdtype(stamps.dtype, np.integer)):
            raise InputError("NamedSeries stamps_ns must be a 1-D integer array (nanoseconds)")
        values = np.asarray(self.values, dtype=np.float64)
        if values.size == 0:
            values = values.reshape(stamps.size, len(names))
        if values.shape != (stamps.size, len(names)):
            raise InputError(
                f"NamedSeries values must have shape (N, C) = ({stamps.size}, {len(names)}), "
                f"got {values.shape}"
            )
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "stamps_ns", stamps.astype(np.int64, copy=False))
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "missing", dict(self.missing))

    @classmethod
    def from_seconds(
        cls, t_s: Sequence[float] | np.ndarray, names: Sequence[str], values: Any
    ) -> NamedSeries:
        """Build from times in seconds (rounded to the nanosecond)."""
        stamps = np.round(np.asarray(t_s, dtype=np.float64) * _NS_PER_S).astype(np.int64)
        return cls(stamps, tuple(names), np.asarray(values, dtype=np.float64))

    @classmethod
    def from_joint_states(
        cls,
        messages: Iterable[tuple[int, Any]],
        names: Sequence[str] = (),
        *,
        topic: str = "",
    ) -> NamedSeries:
        """Build from ``(log_time_ns, JointState)`` pairs (decoded objects or dicts).

        Columns: ``names`` first, then every other channel in order of first appearance.
        """
        columns: dict[str, int] = {str(n): i for i, n in enumerate(dict.fromkeys(names))}
        stamps: list[int] = []
        # messages grouped by their (names, number of positions): a topic's messages almost
        # always share one name list, so the name -> column map is built once per group and
        # the values are filled with one array assignment per group
        groups: dict[tuple[tuple[str, ...], int], tuple[list[int], list[Any], Any, Any]] = {}
        for k, (log_time_ns, msg) in enumerate(messages):
            stamps.append(joint_state_stamp_ns(msg, log_time_ns))
            positions = _get(msg, "position")
            if positions is None:
                positions = ()
            key = (tuple(str(n) for n in _sequence(_get(msg, "name"))), len(positions))
            group = groups.get(key)
            if group is None:
                first: dict[int, int] = {}  # column -> index of its first occurrence
                for i, name in enumerate(key[0][: key[1]]):
                    first.setdefault(columns.setdefault(name, len(columns)), i)
                group = groups[key] = ([], [], np.fromiter(first, dtype=np.intp),
                                       np.fromiter(first.values(), dtype=np.intp))
            group[0].append(k)
            group[1].append(positions)
        values = np.full((len(stamps), len(columns)), np.nan)
        present = np.zeros((len(stamps), len(columns)), dtype=bool)
        for rows, positions_list, cols, src in groups.values():
            if cols.size:
                at = np.asarray(rows, dtype=np.intp)[:, None]
                block = np.asarray(positions_list, dtype=np.float64)  # (messages, positions)
                values[at, cols] = block[:, src]
                present[at, cols] = True
        absent = (~present).sum(axis=0)
        missing = {name: int(absent[j]) for name, j in columns.items() if absent[j]}
        return cls(np.asarray(stamps, dtype=np.int64), tuple(columns), values, missing, topic)

    def __len__(self) -> int:
        return int(self.stamps_ns.size)

    def column(self, name: str) -> np.ndarray:
        """The values of one channel (a view)."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no channel {name!r} in series {self.names}") from None

    def to_seconds(self) -> np.ndarray:
        """Stamps in seconds (float64)."""
        return self.stamps_ns.astype(np.float64) / _NS_PER_S

    def to_joint_states(self) -> list[dict[str, Any]]:
        """One JointState dict per sample (name = channels, position = values)."""
        names = list(self.names)
        return [
            joint_state_dict(int(stamp), names, row)
            for stamp, row in zip(self.stamps_ns, self.values, strict=True)
        ]


def _sequence(value: Any) -> list[Any]:
    return [] if value is None else list(value)


def _get(msg: Any, name: str) -> Any:
    if isinstance(msg, Mapping):
        return msg.get(name)
    return getattr(msg, name, None)


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of a nanosecond stamp, as ``builtin_interfaces/Time`` holds it."""
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    if not -(2**31) <= sec < 2**31:
        raise BagError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time (int32 sec)")
    return sec, nanosec


def stamp_dict(stamp_ns: int) -> dict[str, int]:
    """``builtin_interfaces/Time`` fields of a nanosecond stamp."""
    sec, nanosec = split_stamp(stamp_ns)
    return {"sec": sec, "nanosec": nanosec}


def joint_state_dict(stamp_ns: int, names: list[str], values: np.ndarray) -> dict[str, Any]:
    """A JointState as a dict: ``name`` = channels, ``position`` = SI values, rest empty."""
    return {
        "header": {"stamp": stamp_dict(stamp_ns), "frame_id": ""},
        "name": names,
        "position": values.tolist(),
        "velocity": [],
        "effort": [],
    }


def joint_state_stamp_ns(msg: Any, log_time_ns: int) -> int:
    """``header.stamp`` in ns, or ``log_time_ns`` when the stamp is zero (unset)."""
    stamp = _get(_get(msg, "header"), "stamp")
    sec = int(_get(stamp, "sec") or 0)
    nanosec = int(_get(stamp, "nanosec") or 0)
    if sec == 0 and nanosec == 0:
        return int(log_time_ns)
    return sec * _NS_PER_S + nanosec


def write_series(
    path: str | os.PathLike[str],
    series: Mapping[str, NamedSeries],
    *,
    namespace: str = "",
    overwrite: bool = False,
    qos: Mapping[str, str] | None = None,
) -> Path:
    """Write ``{topic: NamedSeries}`` as JointState topics into a new bag; returns its path.

    Relative topics go under ``namespace``. Messages of all topics are interleaved by stamp
    (ties keep the order of ``series``); the log time of each message is its stamp. QoS kind
    per topic: ``qos[topic]`` or the contract's default (plant/* plant, twin/correction
    latched, everything else output).
    """
    qos = dict(qos or {})
    parts = list(series.values())
    for name, part in series.items():
        if len(part) and int(part.stamps_ns.min()) < 0:
            raise BagError(f"{name}: negative stamps cannot be MCAP log times")
    with BagWriter(path, overwrite=overwrite) as bag:
        topics = []
        for name in series:
            full = normalize_topic(name, namespace)
            kind = qos.get(name, qos.get(full, default_kind(full)))
            topics.append(bag.add_topic(full, JOINT_STATE, qos=kind))
        empty = [np.empty(0, np.int64)]
        stamps = np.concatenate([p.stamps_ns for p in parts] + empty)
        which = np.concatenate([np.full(len(p), k, np.int64) for k, p in enumerate(parts)] + empty)
        index = np.concatenate([np.arange(len(p), dtype=np.int64) for p in parts] + empty)
        order = np.lexsort((index, which, stamps))
        names = [list(p.names) for p in parts]
        for k in order:
            part_no, row = int(which[k]), int(index[k])
            part = parts[part_no]
            stamp = int(part.stamps_ns[row])
            sec, nanosec = split_stamp(stamp)
            data = encode_joint_state(sec, nanosec, names[part_no], part.values[row])
            bag.write_raw(topics[part_no], data, stamp)
    return Path(path)


def write_plant_bag(
    path: str | os.PathLike[str],
    inputs: NamedSeries,
    measurements: NamedSeries,
    namespace: str = "",
    *,
    overwrite: bool = False,
) -> Path:
    """A plant bag: ``<namespace>/plant/inputs`` and ``<namespace>/plant/measurements``."""
    return write_series(
        path,
        {INPUTS_TOPIC: inputs, MEASUREMENTS_TOPIC: measurements},
        namespace=namespace,
        overwrite=overwrite,
    )


def read_joint_state_series(
    path: str | os.PathLike[str],
    topics: Mapping[str, Sequence[str]],
    namespace: str | None = None,
) -> tuple[dict[str, NamedSeries], ReadReport]:
    """Read JointState topics as series: ``{wanted topic: leading channel names}``.

    A relative wanted topic matching several recorded topics (two namespaces in one bag) is
    ambiguous and raises BagError naming them; pass ``namespace`` to choose.
    """
    bag = open_bag(path)
    collected: dict[str, list[tuple[int, Any]]] = {}
    fast = {JOINT_STATE: decode_joint_state}
    for message in bag.iter_messages(list(topics), namespace, decoders=fast):
        collected.setdefault(message.topic, []).append((message.log_time_ns, message.msg))
    report = bag.report
    result: dict[str, NamedSeries] = {}
    for wanted, names in topics.items():
        matches = sorted(t for t in report.topics if topic_matches(t, wanted, namespace))
        if len(matches) > 1:
            raise BagError(f"{path}: {wanted} matches several topics {matches}; pass a namespace")
        topic = matches[0] if matches else ""
        if topic and report.topics[topic] != JOINT_STATE:
            raise BagError(f"{path}: {topic} is {report.topics[topic]}, not {JOINT_STATE}")
        result[wanted] = NamedSeries.from_joint_states(collected.get(topic, []), names, topic=topic)
    return result, report


def read_plant_series(
    path: str | os.PathLike[str],
    namespace: str | None = None,
    *,
    input_names: Sequence[str] = PLANT_INPUTS,
    measured_names: Sequence[str] = PLANT_MEASURED,
) -> tuple[NamedSeries, NamedSeries, ReadReport]:
    """``(inputs, measurements, report)`` of a plant bag (ours or ``ros2 bag record``'s).

    Raises BagError when neither plant topic has a message (listing the topics found).
    """
    series, report = read_joint_state_series(
        path, {INPUTS_TOPIC: input_names, MEASUREMENTS_TOPIC: measured_names}, namespace
    )
    inputs, measurements = series[INPUTS_TOPIC], series[MEASUREMENTS_TOPIC]
    if not len(inputs) and not len(measurements):
        where = "any namespace" if namespace is None else f"namespace {namespace!r}"
        lost = report.loss_note()
        raise BagError(
            f"{path}: no messages on {INPUTS_TOPIC} or {MEASUREMENTS_TOPIC} in {where}; "
            f"topics found: {sorted(report.topics) or 'none'}"
            + (f"; read lost: {lost}" if lost else "")
        )
    return inputs, measurements, report
