"""The bundled bags are what bags/README.md says: the healthy reference of case_a is
case_a's make-bag command without the effect, reproduced here and compared sample by sample.
"""

from pathlib import Path

import numpy as np

from gt_twin.bagio import read_plant_series
from gt_twin.cli import main

BAGS = Path(__file__).resolve().parents[1] / "bags"
REF_ARGS = ["make-bag", "--profile", "load_ramp", "--seed", "4", "--duration", "1200",
            "--rate", "10", "--namespace", "unit1"]


def test_case_a_ref_is_what_its_command_makes(tmp_path: Path) -> None:
    readme = (BAGS / "README.md").read_text()
    assert "gt-twin " + " ".join(REF_ARGS) + " --out bags/case_a_ref" in \
        " ".join(readme.split())  # the README documents this very command
    assert main([*REF_ARGS, "--out", str(tmp_path / "case_a_ref")]) == 0
    made = read_plant_series(tmp_path / "case_a_ref", "unit1")
    bundled = read_plant_series(BAGS / "case_a_ref", "unit1")
    for a, b in zip(made[:2], bundled[:2], strict=True):  # inputs, measurements
        assert a.names == b.names
        np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
        np.testing.assert_array_equal(a.values, b.values)
    # the same day as case_a: the same stamps, other values (the effect)
    case_a = read_plant_series(BAGS / "case_a", "unit1")
    np.testing.assert_array_equal(case_a[1].stamps_ns, bundled[1].stamps_ns)
    assert not np.array_equal(case_a[1].values, bundled[1].values)
