"""The likely effect of the calibrator's diagnosis on the twin's active alarms (issue 15),
ROS-free: a reference monitor streamed over a synthetic hour with a +0.4 % T7 step from
1800 s (test_reference_monitor's data), alarm times from origin 0 (plant time s)."""

from __future__ import annotations

import json

import pytest
from test_reference_monitor import _model, _stream, synth

from gt_twin.twin import reference_monitor as RM
from gt_twin.twin.health import Diagnostic
from gt_twin.twin.likely_effect import LikelyEffect
from gt_twin.twin.monitoring import WARN

NAME = "/unit1/twin_node"


def diagnosis(start: float, end: float, verdict: str = "compressor_fouling",
              code: str = "diagnosed") -> str:
    return json.dumps({"code": code, "level": "WARN", "verdict": verdict, "reason": "...",
                       "effect": verdict, "params": {"dW0": 0.0175, "dW_rate": 0.015},
                       "shrinkage": 1.0, "alternatives": [], "coverage": {"outside": 0.0},
                       "window": {"start": start, "end": end},
                       "reference": {"bags": "bags", "start": -7200.0, "end": -3600.0},
                       "wall_s": 40.0, "time": "2024-06-03T12:00:00+00:00"})


@pytest.fixture(scope="module")
def monitor() -> RM.ReferenceMonitor:
    bag, R = synth(10, hours=1.0, step=(2, 1800.0, 4e-3))
    mon = _stream(_model(), bag, R)
    assert "T7" in mon.alarms.active and mon.origin_s == 0.0
    return mon


def statuses(mon: RM.ReferenceMonitor) -> list[Diagnostic]:
    return [Diagnostic(f"{NAME}: residual {c}", mon.views[c].level, mon.message(c), "unit1")
            for c in mon.channels]


def test_effect_attached_only_to_alarms_overlapping_the_window(monitor):
    since = monitor.origin_s + monitor.alarms.active["T7"].since_s
    le = LikelyEffect()
    assert le.update(diagnosis(since - 600.0, since + 600.0)) == ""
    out = {d.name: d for d in le.annotate(statuses(monitor), monitor, NAME)}
    t7 = out[f"{NAME}: residual T7"]
    assert t7.level >= WARN
    assert "likely effect: compressor_fouling" in t7.message
    assert "dW0 = 1.750 %" in t7.message and t7.values["likely_effect"] == "compressor_fouling"
    quiet = [d for n, d in out.items() if not n.endswith("T7") and n.split()[-1]
             not in monitor.alarms.active]
    assert quiet and all("likely effect" not in d.message for d in quiet)
    body = json.loads(le.alarms_json(RM.alarms_message(monitor, NAME, "unit1")[1], monitor))
    t7a = next(a for a in body["active"] if a["source"] == "T7")
    assert t7a["likely_effect"]["effect"] == "compressor_fouling"
    assert t7a["likely_effect"]["params"] == {"dW0": 0.0175, "dW_rate": 0.015}
    assert t7a["likely_effect"]["window"] == {"start": since - 600.0, "end": since + 600.0}

    # a window that ended before the alarm began: nothing attached
    assert le.update(diagnosis(since - 1200.0, since - 1.0)) == ""
    assert all("likely effect" not in d.message
               for d in le.annotate(statuses(monitor), monitor, NAME))
    body = json.loads(le.alarms_json(RM.alarms_message(monitor, NAME, "unit1")[1], monitor))
    assert all(a["likely_effect"] is None for a in body["active"])


@pytest.mark.parametrize("verdict,code", [("none", "diagnosed"), ("model_form", "diagnosed"),
                                          ("unexplained", "diagnosed"), (None, "failed"),
                                          (None, "too_short")])
def test_a_diagnosis_naming_no_effect_clears_it(monitor, verdict, code):
    since = monitor.origin_s + monitor.alarms.active["T7"].since_s
    le = LikelyEffect()
    le.update(diagnosis(since - 600.0, since + 600.0))
    v0 = le.version
    assert le.update(diagnosis(since - 600.0, since + 600.0, verdict, code)) == ""
    assert le.diagnosis is None and le.version == v0 + 1
    assert all("likely effect" not in d.message
               for d in le.annotate(statuses(monitor), monitor, NAME))


@pytest.mark.parametrize("text", ["not json", "[1, 2]",
                                  json.dumps({"code": "diagnosed", "verdict": "tc_lag"}),
                                  diagnosis(float("nan"), 1.0).replace("NaN", "\"x\"")])
def test_a_bad_message_is_one_line_and_keeps_the_last(text):
    le = LikelyEffect()
    le.update(diagnosis(0.0, 100.0))
    why = le.update(text)
    assert why.startswith("calibrator/diagnosis ignored") and "\n" not in why
    assert le.diagnosis is not None and le.diagnosis["verdict"] == "compressor_fouling"


def test_no_monitor_or_no_diagnosis_changes_nothing(monitor):
    le = LikelyEffect()
    base = statuses(monitor)
    assert le.annotate(base, monitor, NAME) == base
    le.update(diagnosis(0.0, 4000.0))
    assert le.annotate(base, None, NAME) == base
