"""CalibratorRuntime.diagnose_newest (ROS-free): what changed since the last accepted
reference, on the bundled bags (bags/README.md): the newest 600 s of ``case_a`` (compressor
fouling, dW(t) = 0.015 + 0.015 t/1 h from the bag's start) against its healthy reference
``case_a_ref`` (case_a's command without the effect), default factors (the reference's
calibration: the plant is the twin there).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from gt_twin.bagio import read_plant_series
from gt_twin.calibration.runtime import (
    CalibratorConfig,
    CalibratorRuntime,
    diagnosis_level,
    reference_of_record,
)
from gt_twin.twin.monitoring import ERROR, OK, WARN

BAGS = Path(__file__).resolve().parents[1] / "bags"
WINDOW = 600.0  # s of the newest data diagnosed


def window_of(bag: Path) -> dict:
    _, meas, _ = read_plant_series(bag, "unit1")
    return {"bags": str(bag), "namespace": "unit1", "mode": "grid",
            "start": float(meas.stamps_ns.min()) / 1e9, "end": float(meas.stamps_ns.max()) / 1e9}


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    """A recorder's folder holding case_a."""
    root = tmp_path_factory.mktemp("log") / "bags"
    shutil.copytree(BAGS / "case_a", root / "case_a")
    return root


def rt(bags: Path, **kw) -> CalibratorRuntime:
    return CalibratorRuntime(CalibratorConfig(bag_path=str(bags), namespace="unit1",
                                              diagnosis_window=WINDOW,
                                              diagnosis_min_window=300.0, **kw))


def test_newest_window_against_the_reference_names_the_fouling(log):
    ref = window_of(BAGS / "case_a_ref")
    out = rt(log).diagnose_newest(ref, None)
    assert out.code == "diagnosed", out.reason
    assert out.verdict == "compressor_fouling" and out.effect == "compressor_fouling", out.reason
    assert out.level == WARN  # a library effect named
    end = window_of(log / "case_a")["end"]
    assert out.window[1] == pytest.approx(end)
    assert out.window[1] - out.window[0] == pytest.approx(WINDOW, abs=0.2)
    # fitted magnitudes against the truth at the window's start (600 s into the bag):
    # dW0 0.015 + 0.015 * 600/3600 = 0.0175, rate 0.015 /h (measured 0.01748, 0.01503 /h);
    # the limit, 20 %
    assert out.params["dW0"] == pytest.approx(0.0175, rel=0.2)
    assert out.params["dW_rate"] == pytest.approx(0.015, rel=0.2)
    assert out.shrinkage > 0.9  # measured 1.00
    assert out.coverage["outside"] < 0.05 and not out.coverage["extrapolating"]  # same day
    assert out.reference == ref
    msg = json.loads(json.dumps(out.as_dict(), allow_nan=False))  # the topic's JSON
    assert msg["verdict"] == "compressor_fouling" and msg["level"] == "WARN"
    assert msg["window"]["end"] == pytest.approx(end) and msg["reference"]["bags"] == ref["bags"]


def test_nothing_changed_is_ok(tmp_path):
    """The newest 600 s of the reference day itself (logged in another folder, so not cut
    at the reference's end): nothing changed, no effect named, level OK."""
    shutil.copytree(BAGS / "case_a_ref", tmp_path / "bags" / "case_a_ref")
    out = rt(tmp_path / "bags").diagnose_newest(window_of(BAGS / "case_a_ref"), None)
    assert out.code == "diagnosed", out.reason
    assert out.verdict in ("none", "model_form"), out.reason
    assert out.level == OK and out.effect is None


def test_same_bags_only_the_data_after_the_reference(log):
    """The reference window lies in the logged bags: only what came after it counts."""
    ref = window_of(log / "case_a")
    ref["bags"] = str(log)
    out = rt(log).diagnose_newest(ref, None)
    assert out.code == "too_short" and out.level == OK, out.reason
    assert "0 s of data since the reference" in out.reason


def test_switched_off_and_no_reference(log):
    off = rt(log, diagnose=False).diagnose_newest(window_of(BAGS / "case_a_ref"))
    assert off.code == "disabled" and off.level == OK and off.verdict is None
    none = rt(log).diagnose_newest(None)
    assert none.code == "no_reference" and none.level == OK
    assert "becomes the reference" in none.reason


@pytest.mark.parametrize("case", ["garbage_bag", "missing_reference", "mode", "no_bag_path"])
def test_bad_input_is_one_line_never_a_traceback(tmp_path, log, case):
    ref = window_of(BAGS / "case_a_ref")
    bags = log
    if case == "garbage_bag":
        bags = tmp_path / "bags"
        (bags / "broken").mkdir(parents=True)
        (bags / "broken" / "broken_0.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    elif case == "missing_reference":
        ref["bags"] = str(tmp_path / "gone")
    elif case == "mode":
        ref["mode"] = "island"
    else:
        bags = tmp_path / "nothing_here"
    out = rt(bags).diagnose_newest(ref)
    assert out.code == "failed" and out.level == WARN, out
    assert out.reason and "\n" not in out.reason and "Traceback" not in out.reason
    assert out.verdict is None


def test_levels_of_the_verdicts():
    assert diagnosis_level("none", False) == OK
    assert diagnosis_level("model_form", True) == OK
    assert diagnosis_level("compressor_fouling", False) == WARN
    assert diagnosis_level("unexplained", False) == ERROR
    assert diagnosis_level("unexplained", True) == WARN  # outside the reference's range


def test_reference_of_a_record_without_one(tmp_path):
    rec = tmp_path / "rec.yaml"
    assert reference_of_record(rec) is None  # no record
    rec.write_text("factors: {}\n")
    assert reference_of_record(rec) is None  # gt-twin calibrate's records name no window
