"""gt-twin replay: in-process vs through a live twin_node over DDS, outputs, CLI JSON."""

from __future__ import annotations

import functools
import json
import os

import numpy as np
import pytest
from conftest import require_module
from twin_helpers import GRID_CHANNELS, plant_bag

from gt_twin import cli
from gt_twin.bagio import open_bag, read_joint_state_series
from gt_twin.twin.replay import compare_residuals, read_plant_messages, replay
from gt_twin.twin.runtime import CHANNELS  # island mode's


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A grid-connected plant (the default mode of replay)."""
    return plant_bag(tmp_path_factory.mktemp("bags") / "short", duration=8.0, rate=50.0,
                     seed=4, namespace="unit3", mode="grid")


@pytest.fixture(scope="module")
def island_bag(tmp_path_factory):
    return plant_bag(tmp_path_factory.mktemp("bags") / "island", duration=8.0, rate=50.0,
                     seed=4, namespace="unit3")


def test_replay_writes_the_twin_bag_and_report(bag, tmp_path):
    res = replay(bag, out=tmp_path)
    s = res.summary()
    assert s["samples"] == 400 and s["residuals"] == 400 and s["namespace"] == "unit3"
    assert s["mode"] == "grid" and list(s["residual_rms"]) == list(GRID_CHANNELS)
    assert all(abs(v - 5e-4) < 1.5e-4 for v in s["residual_rms"].values())
    assert s["realtime_factor"] > 0  # its speed is bench/bench_bagio.py --replay's to check
    assert os.path.getsize(s["report"]) > 10_000
    series, report = read_joint_state_series(s["output_bag"],
                                             {"twin/residuals": GRID_CHANNELS})
    assert report.ok
    r = series["twin/residuals"]
    assert r.topic == "/unit3/twin/residuals" and len(r) == 400
    assert np.array_equal(r.values, res.residuals)
    topics = open_bag(s["output_bag"]).iter_messages()
    counts = {}
    for m in topics:
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts["/unit3/twin/measurements"] == 400 and counts["/unit3/twin/state"] == 400
    assert counts["/unit3/twin/correction"] == 1 and counts["/diagnostics"] >= 7


def test_in_process_and_ros_residuals_equal(bag):
    require_module("rclpy")
    from gt_twin.nodes.replay_player import ros_replay

    msgs = read_plant_messages(bag)
    res = replay(bag, messages=msgs, report=False)
    pr = ros_replay(msgs, expected_residuals=len(res.residual_ns),
                    expected_acks=res.outputs["twin/measurements"])
    assert res.mode == "grid"
    cmp = compare_residuals(res.residual_map(), pr.residuals)
    assert cmp["compared"] == 400 and not cmp["only_ros"] and not cmp["only_in_process"]
    assert cmp["max_abs_diff"] <= 1e-9


def test_cli_json(bag, tmp_path, capsys):
    assert cli.main(["replay", str(bag), "--out", str(tmp_path), "--no-report",
                     "--model", "cmf", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["samples"] == 400 and out["model"] == "cmf" and out["report"] is None
    assert out["mode"] == "grid" and set(out["residual_rms"]) == set(GRID_CHANNELS)
    assert out["realtime_factor"] > 0 and set(out["detectors"]) == set(GRID_CHANNELS)
    assert set(out["alarm_s"]) == set(GRID_CHANNELS)
    assert all(set(v) == {"WARN", "ERROR"} for v in out["alarm_s"].values())
    assert cli.main(["replay", str(tmp_path / "nope"), "--json"]) == 2


def test_island_mode_replays_the_same_bag(island_bag, tmp_path, capsys):
    assert cli.main(["replay", str(island_bag), "--out", str(tmp_path), "--no-report",
                     "--mode", "island", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "island" and list(out["residual_rms"]) == list(CHANNELS)
    assert all(abs(v - 5e-4) < 1.5e-4 for v in out["residual_rms"].values())


def test_alarm_times_are_seconds_from_the_bag_start(tmp_path):
    """issue 13: first_warn_s and the spans were epoch stamps; now seconds from the start.

    A 0.3 % T7 bias from 50 s into a 90 s grid bag (noise 0.05 %: 6 sigma) whose stamps
    start at 1.7e9 s (an epoch date): WARN within 2 s of the onset, ERROR after it.
    """
    from gt_twin.twin.monitoring import DetectorConfig
    from gt_twin.twin.runtime import RuntimeConfig

    b = plant_bag(tmp_path / "bias", duration=90.0, rate=10.0, seed=3, mode="grid",
                  bias={"T7": 0.003}, bias_t=50.0, t0=1.7e9)
    cfg = RuntimeConfig(detector=DetectorConfig(learn_samples=300))
    res = replay(b, config=cfg, report=False)
    det = res.summary()["detectors"]["T7"]
    assert 50.0 <= det["first_warn_s"] <= 52.0
    assert all(50.0 <= a <= b <= 90.0 for a, b, _ in det["spans"])
    s = res.summary()["alarm_s"]["T7"]
    assert s["WARN"] + s["ERROR"] == pytest.approx(det["alarm_s"])
    assert 35.0 < det["alarm_s"] <= 40.0
    assert all(res.summary()["alarm_s"][c] == {"WARN": 0.0, "ERROR": 0.0}
               for c in GRID_CHANNELS if c != "T7")


def test_fast_diagnostic_array_codec_matches_the_generic_encoder():
    from mcap_ros2._dynamic import serialize_dynamic

    from gt_twin.bagio.msgdefs import full_definition
    from gt_twin.twin.replay import DIAGNOSTIC_ARRAY, diagnostic_array_dict, encode_diagnostic_array
    from gt_twin.twin.runtime import Diagnostic

    enc = serialize_dynamic(DIAGNOSTIC_ARRAY, full_definition(DIAGNOSTIC_ARRAY))[
        DIAGNOSTIC_ARRAY]
    for statuses in ([], [Diagnostic("a", 0, "", "", {})],
                     [Diagnostic("/u1/twin_node: model", 3, "settling ü", "unit1",
                                 {"k": "v", "long key": "x" * 7}),
                      Diagnostic("b", 2, "m", "hw", {"": ""})]):
        stamp = 1_700_000_000_123_456_789
        assert encode_diagnostic_array(stamp, statuses) == bytes(
            enc(diagnostic_array_dict(stamp, statuses)))


@pytest.mark.parametrize("mode", ["grid", "island"])
def test_simulate_fuel_step_per_mode(mode, capsys):
    """``gt-twin simulate --step Wf:+10%`` from the Table 7 trim (ICV, dstep 0.01 s, 60 s).

    Grid (measured once: Ngen 119.78 -> 134.66 MW, +12.42 %, T7 +43.78 K, t63 0.38 s /
    0.70 s, n held): the grid unit's answer; island (the paper's speed mode, unchanged:
    n 2983.1 -> 3385.1 rpm, T7 +0.76 K with the 0.2 physics). Tolerances: the measured value
    +- 0.5 % / 1 K / 0.5 rpm.
    """
    assert cli.main(["simulate", "--mode", mode, "--step", "Wf:+10%", "--series", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    r = out["response"]
    assert out["mode"] == mode
    if mode == "grid":
        assert r["Ngen"]["rel_change"] == pytest.approx(0.1242, abs=0.005)
        assert r["T7"]["change"] == pytest.approx(43.8, abs=1.0)
        assert 0.2 < r["Ngen"]["t63_s"] < 0.6 and 0.4 < r["T7"]["t63_s"] < 1.0
        n = np.asarray(out["series"]["n"])
        assert np.ptp(n) < 1e-9 * n[0]  # the shaft stays at the grid's speed
        assert "n" not in r
    else:
        rpm = 30.0 / np.pi
        assert r["n"]["before"] * rpm == pytest.approx(2983.1, abs=0.5)
        assert r["n"]["final"] * rpm == pytest.approx(3385.1, abs=0.5)
        assert abs(r["T7"]["change"]) < 1.0 and "Ngen" not in r
    assert cli.main(["simulate", "--mode", mode, "--step",
                     "Ngen:+1e6" if mode == "grid" else "n:+1", "--json"]) == 2


# measured once on the 0.2 bags (grid plant, engine physics of 0.2; `gt-twin replay
# bags/NAME --json`, key alarm_s): seconds in WARN per channel, grid mode, default factors.
# (The 0.1 bags, made by the island plant with the older physics, put Ngen in ERROR for
# 20 s / 460 s on steps / ramp_day once the physics changed: the bags were regenerated.)
HEALTHY_WARN_S = {"steps": {"P3": 425.0, "T7": 29.0, "Ngen": 64.0},
                  "ramp_day": {"P3": 107.0, "Ngen": 104.0}, "day_1hz": {"P3": 112.0}}


@functools.cache
def _healthy(name):
    """The replay summary of a bundled bag (one replay per bag for both tests)."""
    from pathlib import Path

    bag = Path(__file__).resolve().parents[1] / "bags" / name
    s = replay(bag, report=False).summary()
    assert s["mode"] == "grid" and s["counters"]["inputs_missing"] == 0
    return s


@pytest.mark.parametrize("name", sorted(HEALTHY_WARN_S))
def test_healthy_sample_bags_raise_no_error_in_grid_mode(name):
    """The bundled healthy bags (plant simulator, recorded sensor and input noise), grid
    mode, default factors: no channel in ERROR after the learning window (nor before: the
    detectors learn first, so nothing can alarm before)."""
    s = _healthy(name)
    for ch, d in s["detectors"].items():
        assert d["learned_s"] is not None and d["learned_s"] < 0.2 * s["duration_s"], (ch, d)
        assert s["alarm_s"][ch]["ERROR"] == 0.0 and d["first_error_s"] is None, (ch, d)


@pytest.mark.parametrize("name", sorted(HEALTHY_WARN_S))
def test_healthy_sample_bags_warn_only_as_documented(name):
    """WARN only on the measured channels and at most the measured seconds + 60 s (cause:
    the recorded fuel-flow noise through the fast gas path makes the P3 and Ngen residuals
    autocorrelated, docs/twin.md)."""
    s = _healthy(name)
    for ch, a in s["alarm_s"].items():
        assert a["WARN"] <= HEALTHY_WARN_S[name].get(ch, 0.0) + (
            60.0 if ch in HEALTHY_WARN_S[name] else 0.0), (ch, a)
