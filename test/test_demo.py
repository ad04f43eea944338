"""The README's main job (`make demo` = `gt-twin demo`), end to end on the bundled bag.

bags/case_a is a unit whose compressor fouls (bags/README.md): the calibration must lower
every residual and the gap diagnosis must name the fouling.
"""

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

from gt_twin.cli import main
from gt_twin.model.layout import MEASURED_GRID


def test_demo_replays_calibrates_and_diagnoses(tmp_path: Path) -> None:
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["demo", "--out", str(tmp_path / "demo"), "--json"])
    assert rc == 0
    out = json.loads(buf.getvalue())
    report = Path(out["report"])
    text = report.read_text()
    assert out["calibration"]["accepted"], out["calibration"]["reason"]
    before, after = out["before"]["residual_rms"], out["after"]["residual_rms"]
    assert out["mode"] == "grid"
    for c in MEASURED_GRID:  # the demo runs in grid mode: T3 P3 T7 P7 Ngen
        assert after[c] < before[c], c
    # the diagnosis asks what changed since the bundled healthy reference of the same unit
    assert Path(out["gap"]["reference"]).name == "case_a_ref"
    assert out["gap"]["verdict"] == "compressor_fouling", out["gap"]["reason"]
    assert out["gap"]["how_far"]["shrinkage"] > 0.8
    assert out["gap"]["coverage"]["outside"] < 0.05  # same day: inside the reference's range
    assert "## What changed since the reference" in text and "compressor_fouling" in text
    assert "cannot separate" in text  # what a diagnosis without a reference cannot do
    # the fouling is there from t = 0: the first warning is at the first blocks (measured
    # 9.9 s, the first 5 s block after the settling; margin to 60 s), on P3 or T7
    warn = out["first_warning"]
    assert warn is not None and warn["t_s"] < 60.0, warn
    assert any(" P3 " in t or " T7 " in t for t in warn["texts"]), warn
    assert "first fault warning against the reference" in text
    for name in ("report.md", "residuals.png", "ranking.png", "signatures.png"):
        assert (report.parent / "gap" / name).stat().st_size > 0
    for f in out["files"]:
        assert Path(f).exists()
