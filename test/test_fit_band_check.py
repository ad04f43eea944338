"""bench/fit_band_check.py answers bad arguments with one line and exit status 2."""

import importlib.util
from pathlib import Path

SPEC = importlib.util.spec_from_file_location(
    "fit_band_check", Path(__file__).resolve().parents[1] / "bench" / "fit_band_check.py")
FB = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(FB)


def test_bad_arguments_are_one_line_errors(capsys, tmp_path):
    assert FB.main([]) == 2
    assert FB.main(["x.pkl", "fuel_lhv_drift", "0.1,fast"]) == 2
    assert "BANDS are numbers" in capsys.readouterr().err
    assert FB.main(["x.pkl", "fuel_lhv_drift", "--values", "{bad"]) == 2
    assert "--values needs a JSON object" in capsys.readouterr().err
    assert FB.main([str(tmp_path / "missing.pkl"), "fuel_lhv_drift"]) == 2
    assert "is not a pickle of rediagnose_variant_case.py" in capsys.readouterr().err
    (tmp_path / "bad.pkl").write_bytes(b"not a pickle")
    assert FB.main([str(tmp_path / "bad.pkl"), "fuel_lhv_drift"]) == 2
    assert "is not a pickle" in capsys.readouterr().err
