"""Where the reference detectors' healthy reference comes from (docs/monitoring.md).

A reference is given (``gt-twin replay --reference``, the twin node's ``reference``
parameter) as

- a healthy **bag** (directory, ``.mcap`` or folder of bags): the whole bag;
- a **calibration record the calibrator wrote** (YAML / JSON with ``reference: {bags,
  namespace, mode, start, end}``, plant time s): the window of the logged bags the accepted
  calibration was fitted on, with that record's factors — the same reference the
  calibrator's periodic diagnosis uses (docs/calibrator.md "Diagnosis");
- any other **record** naming the bag it was made from under one of
  ``REFERENCE_BAG_KEYS``, with its factors: the whole bag.

ROS-free; errors are one-line :class:`~gt_twin.errors.InputError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gt_twin.errors import GtTwinError, InputError

REFERENCE_BAG_KEYS = ("reference_bag", "bag", "source_bag", "bags")


@dataclass(frozen=True)
class ReferenceSource:
    """A resolved reference: the bag, the record's factors (None: the runtime's), and for a
    calibrator record its window (plant time s), namespace and mode."""

    bag: str
    factors: Any = None
    window: tuple[float, float] | None = None
    namespace: str | None = None
    mode: str | None = None

    @property
    def label(self) -> str:
        """The bag, with the window when there is one (as the detectors name it)."""
        if self.window is None:
            return self.bag
        from gt_twin.calibration.runtime import _iso_utc

        return f"{self.bag} [{_iso_utc(self.window[0])} .. {_iso_utc(self.window[1])}]"


def _bag_path(record: Path, v: str) -> str:
    """A bag named in a record: relative to the record's folder if it exists there."""
    cand = Path(v) if Path(v).is_absolute() else (record.parent / v)
    return str(cand if cand.exists() else Path(v))


def resolve_reference(path: str) -> ReferenceSource:
    """Resolve a reference bag or record (module docstring); one-line InputError when it
    does not exist or a record names no bag that exists."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"reference {path}: no such bag or record")
    if p.is_dir() or p.suffix == ".mcap":
        return ReferenceSource(str(p))
    from gt_twin.calibration.runtime import reference_of_record
    from gt_twin.twin.factors import _read_yaml, load_calibration

    window = reference_of_record(p)
    if window is not None:
        ref, factors = window
        bag = _bag_path(p, str(ref["bags"]))
        if not Path(bag).exists():
            raise InputError(f"reference {path}: the record's reference window lies in "
                             f"{ref['bags']}, which does not exist")
        start, end = float(ref["start"]), float(ref["end"])
        if not end > start:
            raise InputError(f"reference {path}: the record's reference window is empty "
                             f"(start {start:.3f} s, end {end:.3f} s)")
        ns = ref.get("namespace")
        return ReferenceSource(bag, factors, (start, end), str(ns) if ns else None,
                               str(ref["mode"]) if ref.get("mode") else None)
    data = _read_yaml(p)
    bag = None
    if isinstance(data, dict):
        for k in REFERENCE_BAG_KEYS:
            v = data.get(k)
            if isinstance(v, list) and v:
                v = v[0]
            if isinstance(v, str) and v:
                bag = _bag_path(p, v)
                break
    if bag is None or not Path(bag).exists():
        raise InputError(f"reference {path}: a calibration record must name the bag it "
                         f"was made from ({' / '.join(REFERENCE_BAG_KEYS)}, or the "
                         f"calibrator's reference window); found {bag or 'none'}")
    factors, _ = load_calibration(p)
    return ReferenceSource(bag, factors)


def load_reference_data(src: ReferenceSource, engine: Any, mode: str,
                        namespace: str | None = None) -> Any:
    """The reference's plant data as :class:`gt_twin.gap.data.BagData` for the twin's
    ``mode``: the whole bag, or the record's window read from its bags (the calibrator's
    reader, :meth:`gt_twin.calibration.runtime.BagCache.between`). A record made in the
    other mode is refused (its factors were fitted for that mode)."""
    from gt_twin.gap.data import from_series, load_bag

    if src.mode is not None and src.mode != mode:
        raise InputError(f"reference {src.bag}: the calibration record's reference was "
                         f"fitted in {src.mode} mode, the twin runs in {mode} mode")
    ns = namespace if namespace is not None else src.namespace
    if src.window is None:
        return load_bag(src.bag, engine, ns, mode=mode)
    from gt_twin.calibration.runtime import BagCache

    start, end = src.window
    try:
        inp, meas, report = BagCache().between(Path(src.bag), ns, start, end)
        bag = from_series(inp, meas, engine, mode=mode, source=src.label)
    except GtTwinError as exc:
        raise InputError(f"reference {src.label}: {exc}") from exc
    bag.read = report
    return bag
