"""The unit convention (README, "Units"), command by command.

Each subcommand runs once with ``--json`` on cheap settings. Its JSON must be SI with
residuals as fractions (temperatures in K ranges, pressures in Pa, n in rad/s, IGV in rad,
power in W, residual magnitudes below 1); its human-facing text (the ``summary`` the
command prints without ``--json``; ``report.md`` of ``diagnose``) must print engineering
units with the unit: °C, kPa, MW, rpm, deg, %, and times from the bag's start with the
start in UTC. The ranges are physical bounds of a 9E (K: 200-2500, Pa: 5e3-5e6, n:
200-400 rad/s, IGV: 0.9-1.6 rad), far from the engineering-unit values (°C, kPa, rpm, deg)
a mixed-up unit would give.

Commands not run here: ``demo`` (test_demo.py), ``bench`` and ``sensitivity`` (minutes;
bench's summary is checked through ``missed_targets`` below), ``record`` (needs DDS,
test_recorder.py), ``uci`` (needs the UCI data), ``make-variant-bag`` (as ``make-bag``).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from gt_twin.cli import main

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / "bags"
SCI = re.compile(r"(?<![\w.])[+-]?\d\.\d+e[+-]\d\d(?![\w])")  # 1.166e-03: a bare fraction
UNIX_TIME = re.compile(r"\b1[5-9]\d{8}(?:\.\d+)?\b")  # an epoch stamp in seconds
RANGES = {"T": (200.0, 2500.0), "P": (5e3, 5e6), "n": (200.0, 400.0), "IGV": (0.9, 1.6),
          "Ngen": (1e6, 4e8), "Wf": (0.5, 20.0)}


def _json(argv: list[str], capsys) -> dict:
    rc = main([*argv, "--json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    return json.loads(out)


def _physical(name: str, v: float) -> None:
    """A named SI value in its physical range (K, Pa, rad/s, rad, W, kg/s)."""
    key = "T" if re.fullmatch(r"T\d+", name) else ("P" if re.fullmatch(r"P\d+", name)
                                                    else name)
    lo, hi = RANGES[key]
    assert lo <= v <= hi, (name, v)


def _si_channels(d: dict) -> None:
    for k, v in d.items():
        if v is not None and (re.fullmatch(r"[TP]\d+", k) or k in RANGES):
            _physical(k, v)


def _fractions(d: dict, limit: float = 1.0) -> None:
    for k, v in d.items():
        if v is not None:
            assert abs(v) < limit, (k, v)


def test_steady(capsys):
    for mode in ("grid", "island", "load"):
        extra = ["--Ngen", "100MW"] if mode == "load" else []
        r = _json(["steady", "--mode", mode, *extra], capsys)
        _si_channels(r["outputs"])
        _si_channels(r["inputs"])
        _si_channels(r["stations"])
        if r["rel_error"]:
            _fractions(r["rel_error"], 0.05)
        text = r["summary"]
        for unit in ("°C", "kPa", "kg/s", "deg", "rpm"):
            assert unit in text, (mode, unit)
        assert "MW" in text or mode == "island"
        assert not SCI.search(text.split("\n", 1)[1]), text  # only the header's max|eps|
        if mode == "grid":  # the solved Ngen and the Wf given
            assert re.search(r"Ngen = +\d+\.\d+ MW +\(solved\)", text)
            assert re.search(r"given: .*Wf \d+\.\d+ kg/s", text)
    # the IGV as given: deg or rad, the same engine state
    a = _json(["steady", "--IGV", "77.79deg"], capsys)
    b = _json(["steady", "--IGV", f"{math.radians(77.79)!r}rad"], capsys)
    assert a["inputs"]["IGV"] == pytest.approx(math.radians(77.79), rel=1e-12)
    assert a["outputs"] == pytest.approx(b["outputs"], rel=1e-9)
    c = _json(["steady", "--T0", "11.63degC", "--P0", "102.893kPa"], capsys)
    assert c["inputs"]["T0"] == pytest.approx(284.78) and c["inputs"]["P0"] == 102893.0


def test_simulate(capsys, tmp_path):
    r = _json(["simulate", "--duration", "3", "--step", "IGV:-1deg"], capsys)
    assert "series" not in r  # only with --series or --out
    _si_channels(r["inputs_before"])
    _si_channels(r["inputs_after"])
    assert r["inputs_before"]["IGV"] - r["inputs_after"]["IGV"] == pytest.approx(
        math.radians(1.0), rel=1e-9)
    _si_channels(r["final"])
    assert "MW" in r["summary"] and "rpm" in r["summary"]
    r = _json(["simulate", "--duration", "2", "--mode", "island", "--series",
               "--out", str(tmp_path / "s.csv")], capsys)
    assert set(r["series"]) >= {"t", "n", "T7", "IGV"}
    for k in ("n", "T3", "P3", "T7", "P7", "IGV", "Wf"):
        _physical(k, min(r["series"][k]))
        _physical(k, max(r["series"][k]))
    head = (tmp_path / "s.csv").read_text().splitlines()[0]
    assert "T7 [K]" in head and "n [rad/s]" in head and "IGV [rad]" in head
    assert "rpm" in r["summary"] and "°C" in r["summary"]


def test_replay(capsys, tmp_path):
    r = _json(["replay", str(BAGS / "steps"), "--out", str(tmp_path), "--no-report"], capsys)
    _fractions(r["residual_rms"], 0.05)
    for det in r["detectors"].values():
        for key in ("first_warn_s", "first_error_s", "learned_s"):
            if det[key] is not None:
                assert 0.0 <= det[key] <= r["duration_s"] + 1.0, (key, det[key])
    text = r["summary"]
    assert re.search(r"bag start \d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", text)
    assert not UNIX_TIME.search(text) and not SCI.search(text), text
    rms_lines = [x for x in text.splitlines() if "residual RMS" in x]
    assert len(rms_lines) == len(r["channels"])
    assert all(re.search(r"residual RMS +\d+\.\d+ %", x) for x in rms_lines), rms_lines


@pytest.fixture(scope="module")
def diagnosis(tmp_path_factory):
    out = tmp_path_factory.mktemp("diag")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["diagnose", str(BAGS / "case_b"), "--workers", "1", "--candidates",
                   "tc_lag,compressor_fouling,sensor_bias", "--report", str(out / "r"),
                   "--json"])
    assert rc == 0
    return json.loads(buf.getvalue()), (out / "r" / "report.md").read_text()


def test_diagnose_json_is_fractions(diagnosis):
    r, _ = diagnosis
    for v in r["how_far"]["per_channel"].values():
        _fractions({k: v[k] for k in ("rms_before", "rms_after", "noise")}, 0.05)
    for s in r["ranking"]:
        assert s["shrinkage"] <= 1.0 and s["shrinkage_raw"] <= 1.0
        for v in s["per_channel"].values():
            _fractions({"b": v["rms_before"], "a": v["rms_after"]}, 0.5)
    for c, n in r["noise"].items():
        if isinstance(n, dict) and "total" in n:
            assert 0.0 < n["total"] < 0.05, c
    assert r["where"]["regimes"]["steady"]


def test_diagnose_text_and_report_label_units(diagnosis):
    r, md = diagnosis
    text = r["summary"]
    assert not SCI.search(text), text
    assert re.search(r"held-out residual RMS +\d+\.\d+ % -> +\d+\.\d+ %", text)
    assert "tau = " in text and " s" in text
    # report.md: verdict first, words instead of cryptic columns, % in every residual table
    assert md.index("## Verdict") < md.index("## How far") < md.index("## Significant")
    assert md.index("## Significant") < md.index("## The other candidates")
    assert "Why:" in md and "Do the analyses agree?" in md
    assert "LR effect-free" not in md and not re.search(r"\bnan\b", md, re.IGNORECASE)
    assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", md)
    for title in ("## How far", "Transient fraction", "## Noise model"):
        table = _table_after(md, title)
        assert table, title
        for row in table:
            cells = [c.strip() for c in row.strip("|").split("|")][1:]
            numeric = [c for c in cells if re.search(r"\d", c)]
            assert all(c.endswith("%") or c.endswith("%/h") or "%" in c
                       or re.fullmatch(r"\d+\.\d", c) for c in numeric), (title, row)
    assert not SCI.search(_section(md, "## How far", "## Significant")), md
    for row in _table_after(md, "## The other candidates"):  # why not, in words
        why = row.strip("|").split("|")[-1]
        assert any(w in why for w in ("needs", "worse", "higher", "fits input noise",
                                      "unchanged")), row


def _section(md: str, start: str, end: str) -> str:
    return md[md.index(start):md.index(end)]


def _table_after(md: str, title: str) -> list[str]:
    """Body rows of the first Markdown table after the line containing ``title``."""
    lines = md[md.index(title):].splitlines()
    rows, inside = [], False
    for x in lines:
        if x.startswith("|"):
            inside = True
            if not x.startswith("|---"):
                rows.append(x)
        elif inside:
            break
    return rows[1:]  # without the header


def test_maps(capsys, tmp_path):
    r = _json(["maps", "--out", str(tmp_path)], capsys)
    for row in r["part_load"]:
        _physical("Ngen", row["Ngen"])
        assert 0.0 < row["efficiency"] < 1.0  # a fraction
    for row in r["ambient"]:
        _physical("T0", row["T0"])


def test_make_bag(capsys, tmp_path):
    r = _json(["make-bag", "--profile", "load_steps", "--duration", "60", "--seed", "1",
               "--out", str(tmp_path / "b")], capsys)
    assert r["duration_s"] == pytest.approx(60.0)
    assert "s" in r["summary"]


def test_gap_benchmark_reports_undetectable_cases_in_words(tmp_path, capsys):
    """Scored folder without effect-free cases, one case the oracle calls undetectable:
    no 'nan %', no 'BAD'; the undetectable case is said to be so."""
    from gt_twin.commands.gap_benchmark import case_mark

    f = tmp_path / "gb"
    for sub in ("truth", "results", "oracle"):
        (f / sub).mkdir(parents=True)
    cases = [(0, "compressor_fouling", "compressor_fouling", True),
             (1, "wrong_J", "none", False)]
    for k, eff, got, det in cases:
        name = f"case_{k:05d}.json"
        (f / "truth" / name).write_text(json.dumps(
            {"case": k, "expected": eff, "effect": eff, "profile": "load_steps",
             "params": {}}))
        (f / "results" / name).write_text(json.dumps(
            {"case": k, "verdict": got, "wall_s": 1.0, "ranking": [], "how_far": {}}))
        (f / "oracle" / name).write_text(json.dumps({"case": k, "detectable": det}))
    r = _json(["gap-benchmark", "--score", str(f)], capsys)
    assert r["false_alarm_rate"] is None and 0.0 <= r["top1_accuracy"] <= 1.0
    assert "nan" not in r["summary"].lower() and "BAD" not in r["summary"]
    assert "not measured" in r["summary"]
    assert case_mark({"verdict": "none", "expected": "wrong_J", "detectable": False}) == \
        "undetectable"
    assert case_mark({"verdict": "none", "expected": "wrong_J", "detectable": True}) == "MISS"
    assert case_mark({"verdict": "tc_lag", "expected": "none"}) == "FALSE ALARM"


def test_bench_summary_names_missed_targets():
    """bench's one-line summary lists the targets a run misses (figures made up here: the
    function under test only compares them with the targets)."""
    from gt_twin.commands.bench import missed_targets

    res = {"steady": {"steady_cold_ms": 12.0, "steady_warm_ms": 0.05,
                      "targets": {"steady_cold_ms": 10.0, "steady_warm_ms": 1.0}},
           "midbo_run_s": 2.0,
           "twin": {"runtime_margin_at_50hz": 300.0, "node_margin_at_50hz": 10.0,
                    "latency_ms_median": 1.0, "replay_realtime_factor_10hz_with_bag": 900.0,
                    "replay_realtime_factor_50hz_with_bag": 400.0,
                    "targets": {"input_rate_margin": 20.0, "latency_ms_median": 5.0,
                                "replay_realtime_factor": 500.0}}}
    miss = missed_targets(res)
    assert [m.split(" ")[0:2] for m in miss] == [["steady", "cold"], ["twin", "node"],
                                                   ["replay", "50"]]
    assert "(<= 10 ms)" in miss[0] and "(>= 20 x)" in miss[1]


@pytest.mark.parametrize("text,quantity,si", [
    ("77.79deg", "angle", math.radians(77.79)), ("1.358rad", "angle", 1.358),
    ("15degC", "temperature", 288.15), ("288.15K", "temperature", 288.15),
    ("101.3kPa", "pressure", 101300.0), ("1.013bar", "pressure", 101300.0),
    ("120MW", "power", 120e6), ("3000rpm", "speed", 3000 * math.pi / 30),
    ("288.15", "temperature", 288.15), ("101325", "pressure", 101325.0),
])
def test_parse_quantity(text, quantity, si):
    from gt_twin.units import parse_quantity

    assert parse_quantity(text, quantity) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("text,quantity,why", [
    ("1.0", "angle", "needs its unit"), ("77.79", "angle", "needs its unit"),
    ("15", "temperature", "°C"), ("101.3", "pressure", "kPa"), ("120", "power", "MW"),
    ("3000", "speed", "rpm"), ("5furlong", "angle", "unknown unit"),
])
def test_ambiguous_bare_numbers_refused(text, quantity, why):
    from gt_twin.units import parse_quantity

    with pytest.raises(ValueError, match=why):
        parse_quantity(text, quantity)
