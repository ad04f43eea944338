"""The gap scorer states the targets of the plant it scored (issue 6's for the twin plant,
issue 10's for the variant), on folders of hand-written results (no simulation)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gt_twin.gap import benchmark as B


def _folder(tmp: Path, plant: str, n_none: int, alarms: int, effects: list[tuple] = ()
            ) -> Path:
    """A benchmark folder: ``n_none`` effect-free cases, the first ``alarms`` of them named
    an effect; ``effects``: (effect, expected, verdict, rel. magnitude error or None)."""
    (tmp / "truth").mkdir(parents=True)
    (tmp / "results").mkdir()
    (tmp / "oracle").mkdir()
    (tmp / "benchmark.json").write_text(json.dumps({"plant": plant, "mode": "grid",
                                                    "plant_mode": "grid"}))
    k = 0
    for i in range(n_none):
        (tmp / "truth" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "effect": "none", "expected": "none", "profile": "steady"}))
        v = "ambient_humidity" if i < alarms else ("model_form" if i % 2 else "none")
        (tmp / "results" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "verdict": v, "wall_s": 1.0}))
        k += 1
    for eff, exp, got, err in effects:
        # exhaust back-pressure: the twin-plant magnitude row is dP fitted vs true
        (tmp / "truth" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "effect": eff, "expected": exp, "profile": "steady",
             "params": {"dP": 1000.0}}))
        hf = {"effect": got, "label": got, "shrinkage": 0.9,
              "params": {"dP": 1000.0 * (1.0 + err)}} if err is not None else {}
        (tmp / "results" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "verdict": got, "how_far": hf, "wall_s": 1.0}))
        (tmp / "oracle" / f"case_{k:05d}.json").write_text(json.dumps(
            {"case": k, "detectable": True}))
        k += 1
    return tmp


@pytest.mark.parametrize("plant,n_none,alarms,passes", [
    ("variant", 150, 3, True),     # 2.0 %
    ("variant", 150, 4, False),    # 2.7 %
    ("variant", 149, 0, False),    # too few effect-free cases to state the target
    ("twin", 150, 7, True),        # 4.7 % <= issue 6's 5 %
    ("twin", 150, 8, False),       # 5.3 %
])
def test_false_alarm_target_is_the_plants(tmp_path, plant, n_none, alarms, passes) -> None:
    sc = B.score(_folder(tmp_path, plant, n_none, alarms))
    fa = sc["targets"]["false_alarm_rate"]
    assert fa["target"] == (0.02 if plant == "variant" else 0.05)
    assert fa["pass"] is passes
    table = B.markdown_table(sc)
    assert ("<= 2% on >= 150 effect-free" in table) is (plant == "variant")
    assert ("<= 5%" in table) is (plant == "twin")
    if plant == "variant":  # effect-free cases only: no top-1 to state (it printed 98 %)
        top1 = sc["targets"]["top1_accuracy_detectable"]
        assert top1["value"] is None and top1["pass"] is False
        assert "no effect case here" in top1["text"]


def test_variant_targets_detectable_accuracy_and_magnitudes(tmp_path) -> None:
    # 10 right back-pressure names (9 within 20 %, one 25 % off) and 1 miss
    eff = [("exhaust_back_pressure", "exhaust_back_pressure", "exhaust_back_pressure", e)
           for e in (0.0, 0.05, -0.1, 0.15, -0.19, 0.1, 0.02, -0.05, 0.12, 0.25)]
    eff.append(("exhaust_back_pressure", "exhaust_back_pressure", "unexplained", None))
    sc = B.score(_folder(tmp_path / "v", "variant", 0, 0, eff))
    t = sc["targets"]
    assert set(t) == {"top1_accuracy_detectable", "false_alarm_rate", "median_shrinkage",
                      "magnitude_within"}
    assert t["top1_accuracy_detectable"]["value"] == pytest.approx(10 / 11)
    assert t["top1_accuracy_detectable"]["pass"] is True
    assert t["magnitude_within"]["value"] == pytest.approx(0.9)
    assert t["magnitude_within"]["pass"] is False  # one of 10 beyond 20 %
    assert t["false_alarm_rate"]["value"] is None and t["false_alarm_rate"]["pass"] is False
    # the twin plant keeps issue 6's: top-1 over all cases, and the classes count
    tw = B.score(_folder(tmp_path / "t", "twin", 0, 0, eff))["targets"]
    assert set(tw) == {"top1_accuracy", "false_alarm_rate", "median_shrinkage", "classes"}
    assert tw["top1_accuracy"]["value"] == pytest.approx(10 / 11)
