"""The command line's one-JSON-object contract on errors (issue 13) and clean --help."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gt_twin.cli import _command_modules, build_parser, main


def _run(argv, capsys):
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("argv", [
    ["steady", "--json", "--Ngen", "-5e6"],          # argparse: looks like a flag
    ["steady", "--json", "--mode", "island", "--Ngen=-5e6"],   # envelope
    ["calibrate", "--point", "nosuchpoint", "--json"],
    ["steady", "--json", "--tol", "0"],
    ["steady", "--json", "--tol", "-1"],
    ["steady", "--json", "--tol", "nan"],
    ["steady", "--json", "--nosuchflag"],
    ["steady", "--json", "--IGV", "1.0"],            # degrees or radians? (a unit is needed)
    ["steady", "--json", "--T0", "15"],              # reads as degC, not K
    ["steady", "--json", "--IGV", "77.79furlong"],   # unknown unit
    ["simulate", "--json", "--step", "IGV:-2"],      # a bare angle step
])
def test_errors_keep_one_json_object(argv, capsys):
    rc, out, err = _run(argv, capsys)
    assert rc == 2
    obj = json.loads(out)  # exactly one JSON object, nothing else on stdout
    assert obj["error"] and obj["command"] in ("steady", "calibrate", "simulate")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_nonconvergence_exits_3_with_partial_result(capsys):
    rc, out, err = _run(["steady", "--json", "--mode", "island", "--IGV", "1.0rad"], capsys)
    assert rc == 3
    obj = json.loads(out)
    assert obj["converged"] is False and "did not converge" in obj["error"]
    assert obj["max_abs_residual"] > 1e-6


def test_help_is_plain_text_with_defaults():
    parser = build_parser()
    top = parser.format_help()
    assert ":mod:" not in top and "``" not in top
    sub = parser._subparsers._group_actions[0].choices  # noqa: SLF001 - argparse internals
    for mod in _command_modules():
        text = sub[mod.NAME].format_help()
        assert ":mod:" not in text and "``" not in text, mod.NAME
    steady = sub["steady"].format_help()
    assert "(default: 1e-10)" in steady and "(default: grid)" in steady


def test_console_script_usage_error_is_one_line():
    r = subprocess.run([sys.executable, "-m", "gt_twin.cli", "steady", "--json", "--bogus"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert json.loads(r.stdout)["command"] == "steady"
    assert "Traceback" not in r.stderr
