"""The reference detectors take the calibrator's record (its reference window) as the
reference, not only a whole bag (issue 15: "the twin node's ``reference`` parameter: a bag
or the record the calibrator writes from one")."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gt_twin.bagio import read_plant_series
from gt_twin.errors import InputError
from gt_twin.gap.discrepancy import BLOCK_S
from gt_twin.model.correction import CorrectionFactors
from gt_twin.twin.reference_source import (
    ReferenceSource,
    load_reference_data,
    resolve_reference,
)

BAG = Path(__file__).resolve().parents[1] / "bags" / "case_a_ref"


def _span() -> tuple[float, float]:
    _, meas, _ = read_plant_series(BAG, "unit1")
    return float(meas.stamps_ns.min()) / 1e9, float(meas.stamps_ns.max()) / 1e9


def _record(tmp_path: Path, start: float, end: float, mode: str = "grid",
            bags: str = str(BAG), **factors: float) -> Path:
    """A record as the calibrator writes it (CalibratorRuntime's make_record + reference)."""
    rec = tmp_path / "calibration_0001.yaml"
    f = CorrectionFactors().replace(**factors).as_dict()
    rec.write_text(yaml.safe_dump({"factors": f, "source": bags, "mode": mode,
                                   "reference": {"bags": bags, "namespace": "unit1",
                                                 "mode": mode, "start": start, "end": end}}))
    return rec


def test_a_missing_reference_is_one_input_error(tmp_path):
    with pytest.raises(InputError, match="no such bag"):
        resolve_reference(str(tmp_path / "nope"))
    rec = tmp_path / "rec.yaml"
    rec.write_text("factors: {Com_W: 1.0}\n")
    with pytest.raises(InputError, match="must name the bag"):
        resolve_reference(str(rec))
    t0, t1 = _span()
    with pytest.raises(InputError, match="does not exist"):
        resolve_reference(str(_record(tmp_path, t0, t1, bags=str(tmp_path / "gone"))))
    with pytest.raises(InputError, match="window is empty"):
        resolve_reference(str(_record(tmp_path, t1, t0)))


def test_a_bag_is_the_whole_bag():
    assert resolve_reference(str(BAG)) == ReferenceSource(str(BAG))


def test_the_calibrator_record_is_its_window_with_its_factors(tmp_path):
    t0, t1 = _span()
    a, b = t0 + 100.0, t0 + 400.0
    src = resolve_reference(str(_record(tmp_path, a, b, Com_W=1.01)))
    assert src.window == (a, b) and src.namespace == "unit1" and src.mode == "grid"
    assert src.factors.Com_W == pytest.approx(1.01)  # the record's, not the runtime's
    assert "[" in src.label and src.bag in src.label
    from gt_twin.model.engine import Engine

    bag = load_reference_data(src, Engine(), "grid")
    # the window (plus the reader's 2 s input margin), not the bag's whole span
    first, last = (bag.origin_ns / 1e9 + bag.ty[0], bag.origin_ns / 1e9 + bag.ty[-1])
    assert a - 2.0 - 1e-3 <= first <= a + 1.0 and b - 1.0 <= last <= b + 1e-3, (first, last)
    span = float(bag.ty[-1] - bag.ty[0])
    assert t1 - t0 > 2 * span  # really cut
    with pytest.raises(InputError, match="fitted in grid mode, the twin runs in island"):
        load_reference_data(src, Engine(), "island")


def test_the_twin_learns_the_record_window(tmp_path):
    """The twin node's ``reference`` parameter and ``gt-twin replay --reference`` both call
    ``learn_for_runtime``: given the calibrator's record, the reference holds the window's
    blocks only."""
    from gt_twin.twin.reference_monitor import learn_for_runtime
    from gt_twin.twin.replay import make_runtime

    t0, _ = _span()
    a, b = t0 + 60.0, t0 + 360.0
    rt = make_runtime()
    learn_for_runtime(rt, str(_record(tmp_path, a, b)))
    ref = rt.monitor.model.summary()
    # 300 s window (+ the reader's 2 s margin), first 5 s settle: ~60 blocks of 5 s
    assert abs(ref["blocks"] - (b - a - 5.0) / BLOCK_S) <= 2, ref["blocks"]
    assert "[" in str(ref["source"]) and str(BAG) in str(ref["source"])
