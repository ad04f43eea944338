"""bench/compare_benchmark_runs.py: gained / lost cases between two benchmark runs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location(
    "compare_benchmark_runs",
    Path(__file__).resolve().parents[1] / "bench" / "compare_benchmark_runs.py")
CB = importlib.util.module_from_spec(spec)
spec.loader.exec_module(CB)

CASES = [("compressor_fouling", "compressor_fouling", True),
         ("none", "none", False), ("combustor_dp", "unexplained", True),
         ("tc_lag", "tc_lag", False)]


def _folder(root: Path, verdicts: list[str]) -> Path:
    for sub in ("results", "truth", "oracle"):
        (root / sub).mkdir(parents=True)
    for k, ((eff, exp, det), v) in enumerate(zip(CASES, verdicts, strict=True)):
        name = f"case_{k:05d}.json"
        (root / "results" / name).write_text(json.dumps({"case": k, "verdict": v}))
        (root / "truth" / name).write_text(json.dumps(
            {"case": k, "effect": eff, "expected": exp, "magnitude": 0.01 * k}))
        (root / "oracle" / name).write_text(json.dumps({"case": k, "detectable": det}))
    return root


def test_counts_as_the_score_and_lists_the_changes(tmp_path):
    old = _folder(tmp_path / "old", ["unexplained", "model_form", "unexplained", "tc_lag"])
    new = _folder(tmp_path / "new", ["compressor_fouling", "inlet_filter_dp", "unexplained",
                                     "none"])
    out = CB.compare(old, new)
    # detectable: the fouling (oracle), the effect-free and the out-of-library case
    assert out["right_detectable"] == {"old": 2, "new": 2, "detectable": 3}
    assert [g["case"] for g in out["gained"]] == [0]
    assert [(g["case"], g["new"]) for g in out["lost"]] == [(1, "inlet_filter_dp"),
                                                           (3, "none")]
    assert out["lost"][1]["detectable"] is False


def test_other_cases_or_folders_are_one_line_errors(tmp_path, capsys):
    old = _folder(tmp_path / "old", ["none"] * 4)
    new = _folder(tmp_path / "new", ["none"] * 4)
    t = new / "truth" / "case_00001.json"
    t.write_text(json.dumps({**json.loads(t.read_text()), "effect": "t7_bias"}))
    with pytest.raises(ValueError, match="different effects"):
        CB.compare(old, new)
    assert CB.main([str(old), str(new)]) == 2
    assert CB.main([str(tmp_path), str(new)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("compare_benchmark_runs: ") for e in err)
