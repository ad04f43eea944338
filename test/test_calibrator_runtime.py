"""CalibratorRuntime (ROS-free): bags made from the dynamic model with known factors.

The plant is the ICV model with non-default factors (``TRUTH``) run through eight steady
load levels (inputs 5 Hz, measurements 1 Hz, sensor noise), written as a folder of two
bags the way a recorder splits them. The optimizer is kept tiny so the module runs in
seconds; tests that only need *some* accepted fit replace the optimizer by a stub that
returns the true factors (a perfect optimizer) to stay fast.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import gt_twin.calibration.calibrate as calibrate_mod
from gt_twin.bagio import NamedSeries, write_plant_bag
from gt_twin.calibration.points import INPUTS, MEASURED, to_si
from gt_twin.calibration.runtime import (
    CalibratorConfig,
    CalibratorRuntime,
    factors_from_values,
    reference_of_record,
    split_indices,
)
from gt_twin.calibration.synthetic import DEMO_TRUTH, make_synthetic_points
from gt_twin.errors import ConfigError
from gt_twin.model.correction import CorrectionFactors
from gt_twin.model.dynamics import make_model, simulate
from gt_twin.twin.monitoring import ERROR, OK, WARN

TRUTH = DEMO_TRUTH  # the plant's factors (non-default)
T_START = 1.76e9  # plant time of the first sample (epoch s, as a recorder stamps)
HOLD = 240.0  # s per load level
INPUT_HZ = 5  # input samples per s; measurements at 1 Hz
TINY = {"iters": 3, "pop": 8, "max_points": 12}  # optimizer settings of the accepted run
NOISE_Y = np.array([5e-4, 5e-4, 5e-4, 3e-4, 5e-5])  # relative 1-sigma: T3 P3 T7 P7 n
NOISE_U = np.array([1e-4, 1e-4, 1e-3, 1e-3, 1e-3])  # T0 P0 Wf Ngen IGV


_DATA: dict[str, tuple[np.ndarray, ...]] = {}


def plant_data(levels: int = 8, seed: int = 3) -> tuple[np.ndarray, ...]:
    """(t_inputs, inputs, t_measurements, measurements), SI, stamps from T_START (cached)."""
    key = f"{levels}/{seed}"
    if key not in _DATA:
        _DATA[key] = _simulate_plant(levels, seed)
    return _DATA[key]


def shared_engine():
    """One sized engine for the data and the tests of this module (sizing takes ~2 s)."""
    if "engine" not in _DATA:
        from gt_twin.model.engine import Engine

        _DATA["engine"] = Engine()
    return _DATA["engine"]


@pytest.fixture(scope="module")
def engine():
    return shared_engine()


@pytest.fixture(scope="module")
def shared_bags(tmp_path_factory) -> Path:
    """The two-bag folder, written once; tests must not modify it."""
    return bag_folder(tmp_path_factory.mktemp("shared") / "bags")


def _simulate_plant(levels: int, seed: int) -> tuple[np.ndarray, ...]:
    eng = shared_engine()
    pts = make_synthetic_points(levels, TRUTH, noise=0.0, seed=seed, engine=eng)
    levels_si, _ = to_si(pts)
    levels_si = levels_si[np.argsort(levels_si[:, 3])]  # rising load
    t = np.arange(0.0, HOLD * levels, 1.0 / INPUT_HZ)
    U = levels_si[(t // HOLD).astype(int)]
    sim = simulate(make_model("icv", eng, factors=TRUTH), t, U, channels=MEASURED)
    rng = np.random.default_rng(seed)
    Y = np.column_stack([sim[c] for c in MEASURED])[::INPUT_HZ]
    Y = Y * (1.0 + NOISE_Y * rng.standard_normal(Y.shape))
    Un = U * (1.0 + NOISE_U * rng.standard_normal(U.shape))
    return t + T_START, Un, t[::INPUT_HZ] + T_START, Y


def write_bag(path: Path, t0: float = -math.inf, t1: float = math.inf,
              namespace: str = "unit1") -> Path:
    """The plant data with stamps in [t0, t1) as one bag at ``path``."""
    ti, U, tm, Y = plant_data()
    si, sm = (ti >= t0) & (ti < t1), (tm >= t0) & (tm < t1)
    return write_plant_bag(path, NamedSeries.from_seconds(ti[si], INPUTS, U[si]),
                           NamedSeries.from_seconds(tm[sm], MEASURED, Y[sm]), namespace)


def bag_folder(root: Path) -> Path:
    """A folder of two bags (the recording split in the middle)."""
    mid = T_START + 4 * HOLD
    write_bag(root / "rec_0", t1=mid)
    write_bag(root / "rec_1", t0=mid)
    return root


def truncate(bag: Path, fraction: float) -> Path:
    """What a crash leaves: metadata.yaml gone, the .mcap cut to ``fraction`` of its bytes."""
    (bag / "metadata.yaml").unlink()
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * fraction)])
    return bag


def runtime(tmp_path: Path, bags: Path, engine, **kw) -> CalibratorRuntime:
    cfg = {"bag_path": str(bags), "record_path": str(tmp_path / "cal" / "record.yaml"),
           **kw}
    return CalibratorRuntime(cfg, engine=engine)


def perfect_optimizer(monkeypatch) -> None:
    """Replace calibrate_multipoint by one returning the plant's true factors at once."""
    def fake(points, **kw):
        return {"factors": TRUTH.as_dict(), "optimizer": kw["method"], "seed": kw["seed"],
                "runs": kw["runs"], "iters": kw["iters"], "pop": kw["pop"], "wall_s": 0.0,
                "objective_fit": 0.0, "rel_error_after": dict.fromkeys(MEASURED, 0.0)}
    monkeypatch.setattr(calibrate_mod, "calibrate_multipoint", fake)


def assert_rejected(out, code: str, record: Path, current=None) -> None:
    assert not out.accepted, out.reason
    assert out.code == code, out.reason
    assert out.reason
    assert out.factors == (current or CorrectionFactors())
    assert out.record is None and out.record_path is None
    assert not record.exists()


# ---------------------------------------------------------------------- accepted


def test_accepts_better_calibration_and_writes_record(tmp_path, engine, shared_bags):
    rt = runtime(tmp_path, shared_bags, engine, **TINY)
    out = rt.run_once(None)
    assert out.accepted and out.code == "accepted", out.reason
    assert out.level == OK
    assert out.n_fit + out.n_holdout == out.n_points == TINY["max_points"]
    assert out.n_holdout == round(0.25 * out.n_points)
    # the acceptance rule, on the same held-out points
    assert out.heldout_new <= (1 - rt.config.min_improvement) * out.heldout_current
    assert out.heldout_new < 0.2 * out.heldout_current  # a real improvement over defaults
    assert out.heldout_new <= rt.config.max_holdout_error
    assert out.factors != CorrectionFactors()
    assert out.read_report is not None and out.read_report.ok
    assert len(out.read_report.files_read) == 2
    ti, _, tm, _ = plant_data()
    assert out.data_window == (pytest.approx(tm[0]), pytest.approx(tm[-1]))
    # the record: written atomically at record_path, loadable by the twin
    path = Path(out.record_path)
    assert path == tmp_path / "cal" / "record.yaml" and path.is_file()
    assert CorrectionFactors.load(path) == out.factors
    assert not list(path.parent.glob(".*.tmp"))
    rec = out.record
    assert rec["heldout"]["new"] == out.heldout_new
    assert rec["heldout"]["current"] == out.heldout_current
    assert len(rec["heldout"]["ids"]) == out.n_holdout
    assert rec["previous_factors"] == CorrectionFactors().as_dict()
    assert rec["optimizer"]["method"] == "midbo" and rec["optimizer"]["polish"]
    # grid mode by default (n in, Ngen compared); the record says so and reports the
    # factors' uncertainty and bounds
    assert rt.config.mode == "grid" and rec["mode"] == "grid"
    assert set(rec["rel_error_after"]) == {"T3", "P3", "T7", "P7", "Ngen"}
    assert set(rec["uncertainty"]) == set(TRUTH.as_dict())
    assert isinstance(rec["factors_at_bounds"], list) and rec["fixed"] == ["K3"]
    assert rec["optimizer"]["prior"] == "map"
    # newest split: the held-out points are the last ones in time
    assert rec["heldout"]["ids"] == rec["data"]["point_ids"][-out.n_holdout:]
    assert out.wall_s > 0 and out.time > 1.7e9
    # the window it was fitted on is the reference of the next diagnoses (plant time s)
    assert rec["reference"] == {"bags": str(shared_bags), "namespace": None, "mode": "grid",
                                "start": pytest.approx(tm[0]), "end": pytest.approx(tm[-1])}
    ref, factors = reference_of_record(path)
    assert ref == rec["reference"] and factors == out.factors


def test_write_false_leaves_the_record_to_the_caller(tmp_path, engine, shared_bags, monkeypatch):
    perfect_optimizer(monkeypatch)
    rt = runtime(tmp_path, shared_bags, engine)
    out = rt.run_once(CorrectionFactors(), write=False)
    assert out.accepted, out.reason
    assert out.record_path is None and not Path(rt.config.record_path).exists()
    path = rt.write_record(out, {"applied": {"target_node": "twin_node"}})
    assert CorrectionFactors.load(path) == TRUTH
    assert "applied" in path.read_text()


# ---------------------------------------------------------------------- rejected


def test_result_worse_than_current_is_rejected(tmp_path, engine, shared_bags):
    """The calibration in use is the truth; a one-iteration search cannot beat it."""
    rt = runtime(tmp_path, shared_bags, engine, iters=1, pop=4,
                 polish=False)
    out = rt.run_once(TRUTH)
    assert_rejected(out, "not_better", Path(rt.config.record_path), current=TRUTH)
    assert out.heldout_new > out.heldout_current
    assert out.level == OK  # keeping a good calibration is normal operation
    assert "not better" in out.reason


def test_holdout_error_above_limit_is_rejected(tmp_path, engine, shared_bags, monkeypatch):
    perfect_optimizer(monkeypatch)
    rt = runtime(tmp_path, shared_bags, engine, max_holdout_error=1e-6)
    out = rt.run_once(None)
    assert_rejected(out, "holdout_too_large", Path(rt.config.record_path))
    assert out.heldout_new < out.heldout_current  # better, but not good enough
    assert out.level == WARN


def test_bag_being_written_is_not_read(tmp_path, engine):
    bags = tmp_path / "bags"
    live = write_bag(bags / "rec_0")
    (live / "metadata.yaml").unlink()
    live.rename(bags / "rec_0.partial")
    rt = runtime(tmp_path, bags, engine)
    out = rt.run_once(None)
    assert_rejected(out, "partial_only", Path(rt.config.record_path))
    assert "rec_0.partial" in out.reason and out.read_report is None


def test_partial_bag_beside_finished_ones_is_skipped_and_listed(tmp_path, engine):
    bags = tmp_path / "bags"
    write_bag(bags / "rec_0", t1=T_START + 4 * HOLD)
    write_bag(bags / "rec_1.partial", t0=T_START + 4 * HOLD)
    rt = runtime(tmp_path, bags, engine, min_points=1000, max_points=0)
    out = rt.run_once(None)
    assert_rejected(out, "too_few_points", Path(rt.config.record_path))
    assert out.read_report.skipped and "rec_1.partial" in out.read_report.skipped[0]
    assert out.data_window[1] < T_START + 4 * HOLD  # nothing of the partial bag used
    assert 0 < out.n_points <= 4 * HOLD / 60


def test_truncated_bag_intact_part_too_short(tmp_path, engine):
    bags = tmp_path / "bags"
    truncate(write_bag(bags / "rec_0"), 0.12)
    rt = runtime(tmp_path, bags, engine)
    out = rt.run_once(None)
    assert_rejected(out, "too_few_points", Path(rt.config.record_path))
    assert out.read_report.truncated and out.read_report.bytes_unread > 0
    assert "truncated" in out.reason
    assert out.n_points < rt.config.min_points


def test_truncated_bag_refused_when_not_allowed(tmp_path, engine):
    bags = tmp_path / "bags"
    truncate(write_bag(bags / "rec_0"), 0.95)
    rt = runtime(tmp_path, bags, engine, allow_truncated=False)
    out = rt.run_once(None)
    assert_rejected(out, "truncated", Path(rt.config.record_path))
    assert "bytes unread" in out.reason and out.read_report.truncated


def test_truncated_newest_bag_uses_the_intact_part(tmp_path, engine, monkeypatch):
    """What a live `ros2 bag record` folder looks like: the newest file has no footer yet."""
    perfect_optimizer(monkeypatch)
    bags = tmp_path / "bags"
    write_bag(bags / "rec_0", t1=T_START + 4 * HOLD)
    truncate(write_bag(bags / "rec_1", t0=T_START + 4 * HOLD), 0.5)
    rt = runtime(tmp_path, bags, engine, max_points=0)
    out = rt.run_once(None)
    assert out.accepted, out.reason
    assert out.read_report.truncated
    assert out.record["read_report"]["truncated"] is True
    _, _, tm, _ = plant_data()
    assert T_START + 4 * HOLD < out.data_window[1] < tm[-1] - HOLD


def test_no_steady_point(tmp_path, engine):
    """A continuous load ramp: every window drifts."""
    ti, U, tm, Y = plant_data()
    t = np.arange(0.0, 600.0, 0.1)
    ramp = np.linspace(0.0, 1.0, t.size)[:, None]
    Ur = U[0] + ramp * (U[-1] - U[0])
    sim = simulate(make_model("icv", engine, factors=TRUTH), t, Ur, channels=MEASURED)
    Yr = np.column_stack([sim[c] for c in MEASURED])[::10]
    bags = tmp_path / "bags"
    write_plant_bag(bags / "ramp", NamedSeries.from_seconds(t + T_START, INPUTS, Ur),
                    NamedSeries.from_seconds(t[::10] + T_START, MEASURED, Yr))
    rt = runtime(tmp_path, bags, engine)
    out = rt.run_once(None)
    assert_rejected(out, "no_steady_point", Path(rt.config.record_path))
    assert out.level == WARN and "no usable steady window" in out.reason


@pytest.mark.parametrize("layout", ["missing", "empty", "not_a_bag"])
def test_no_bags(tmp_path, engine, layout):
    bags = tmp_path / "bags"
    if layout != "missing":
        bags.mkdir()
    if layout == "not_a_bag":
        (bags / "notes.txt").write_text("hello")
    rt = runtime(tmp_path, bags, engine)
    out = rt.run_once(None)
    assert_rejected(out, "no_bags", Path(rt.config.record_path))


def test_window_reads_only_the_newest_data(tmp_path, engine, shared_bags):
    rt = runtime(tmp_path, shared_bags, engine, window=700.0,
                 min_points=1000, max_points=0)
    out = rt.run_once(None)
    assert_rejected(out, "too_few_points", Path(rt.config.record_path))
    _, _, tm, _ = plant_data()
    assert out.data_window[1] == pytest.approx(tm[-1])
    assert out.data_window[1] - out.data_window[0] <= 700.0
    assert 0 < out.n_points <= 700 // 60


def test_optimizer_failure_is_an_outcome(tmp_path, engine, shared_bags, monkeypatch):
    def broken(points, **kw):
        raise FloatingPointError("solver diverged")

    monkeypatch.setattr(calibrate_mod, "calibrate_multipoint", broken)
    rt = runtime(tmp_path, shared_bags, engine)
    out = rt.run_once(None)
    assert_rejected(out, "optimizer_failed", Path(rt.config.record_path))
    assert "solver diverged" in out.reason and out.level == ERROR


def test_optimizer_returning_invalid_factors_is_rejected(tmp_path, engine, shared_bags,
                                                         monkeypatch):
    perfect_optimizer(monkeypatch)
    fake = calibrate_mod.calibrate_multipoint

    def out_of_bounds(points, **kw):
        return {**fake(points, **kw), "factors": {**TRUTH.as_dict(), "K24": 0.5}}

    monkeypatch.setattr(calibrate_mod, "calibrate_multipoint", out_of_bounds)
    rt = runtime(tmp_path, shared_bags, engine)
    assert_rejected(rt.run_once(None), "optimizer_failed", Path(rt.config.record_path))


def test_unexpected_error_never_raises(tmp_path, engine, shared_bags, monkeypatch):
    import gt_twin.calibration.runtime as mod

    def boom(*a, **kw):
        raise KeyError("bug")

    monkeypatch.setattr(mod, "steady_windows", boom)
    rt = runtime(tmp_path, shared_bags, engine)
    out = rt.run_once(None)
    assert_rejected(out, "internal_error", Path(rt.config.record_path))
    assert "KeyError" in out.reason


def test_record_write_failure_is_not_accepted(tmp_path, engine, shared_bags, monkeypatch):
    perfect_optimizer(monkeypatch)
    (tmp_path / "blocker").write_text("a file where the record's folder should be")
    rt = CalibratorRuntime({"bag_path": str(shared_bags),
                            "record_path": str(tmp_path / "blocker" / "record.yaml")}, engine)
    out = rt.run_once(None)
    assert not out.accepted and out.code == "record_write_failed", out.reason
    assert out.factors == CorrectionFactors()


def test_invalid_current_factors(tmp_path, engine):
    rt = runtime(tmp_path, tmp_path, engine)
    out = rt.run_once({"Com_pi": 5.0})
    assert out.code == "bad_current" and not out.accepted


# ---------------------------------------------------------------------- pieces


@pytest.mark.parametrize("mode", ["newest", "interleaved", "random"])
@pytest.mark.parametrize("n", [3, 8, 33])
def test_split_indices(mode, n):
    fit, held = split_indices(n, 0.25, mode, seed=4)
    assert len(held) == max(1, round(0.25 * n)) and len(fit) == n - len(held)
    assert sorted(np.concatenate([fit, held]).tolist()) == list(range(n))
    if mode == "newest":
        assert held.tolist() == list(range(n - len(held), n))
    if mode == "interleaved":
        assert 0 not in held and n - 1 not in held
    again = split_indices(n, 0.25, mode, seed=4)
    assert all(np.array_equal(a, b) for a, b in zip((fit, held), again, strict=True))


def test_island_mode_runs_the_papers_objective(tmp_path, engine, shared_bags):
    rt = runtime(tmp_path, shared_bags, engine, mode="island", **TINY)
    out = rt.run_once(None)
    assert out.accepted, out.reason
    assert out.record["mode"] == "island"
    assert set(out.record["rel_error_after"]) == set(MEASURED)
    assert out.heldout_new < 0.5 * out.heldout_current


@pytest.mark.parametrize("bad", [{"optimizer": "pso"}, {"holdout": 0.9}, {"split": "x"},
                                 {"mode": "speed"}, {"prior": "flat"},
                                 {"min_points": 2}, {"pop": 2}, {"window": -1.0},
                                 {"steady_rel_tol": {"Q": 0.1}}, {"nonsense": 1}])
def test_config_validation(bad):
    with pytest.raises(ConfigError):
        CalibratorConfig.from_mapping(bad)


def test_factors_from_parameter_values():
    vals = {f"correction.{k}": v for k, v in TRUTH.as_dict().items()}
    assert factors_from_values(vals) == TRUTH
    with pytest.raises(ConfigError, match="missing"):
        factors_from_values({"correction.Com_pi": 1.0})


# ---------------------------------------------------------------------- incremental reading


def _counting_reads(monkeypatch) -> list[str]:
    """Record every file the runtime parses (gt_twin.calibration.runtime.read_plant_series)."""
    import gt_twin.calibration.runtime as runtime_mod

    calls: list[str] = []
    real = runtime_mod.read_plant_series

    def counted(path, namespace=None):
        calls.append(Path(path).name)
        return real(path, namespace)

    monkeypatch.setattr(runtime_mod, "read_plant_series", counted)
    return calls


def test_incremental_reads_each_file_once_and_only_the_window(tmp_path, engine, monkeypatch):
    """Six finished bags of 320 s; window 700 s: only the newest three are parsed (the rest
    are known from their MCAP summary), and a second run parses nothing."""
    bags = tmp_path / "bags"
    edges = T_START + 320.0 * np.arange(7)
    for k in range(6):
        write_bag(bags / f"rec_{k}", t0=edges[k], t1=edges[k + 1])
    calls = _counting_reads(monkeypatch)
    rt = runtime(tmp_path, bags, engine, window=700.0, min_points=1000, max_points=0)
    first = rt.run_once(None)
    assert first.code == "too_few_points", first.reason
    assert sorted(calls) == ["rec_3_0.mcap", "rec_4_0.mcap", "rec_5_0.mcap"], calls
    assert first.files == {"files": 6, "read": 3, "reused": 0, "outside_window": 3}
    calls.clear()
    second = rt.run_once(None)
    assert calls == [] and second.files == {"files": 6, "read": 0, "reused": 3,
                                            "outside_window": 3}
    # the same data as a fresh runtime reading everything
    fresh = runtime(tmp_path, bags, engine, window=700.0, min_points=1000, max_points=0)
    ref = fresh.run_once(None)
    assert (second.data_window, second.n_points) == (ref.data_window, ref.n_points)
    assert (first.data_window, first.n_points) == (ref.data_window, ref.n_points)
    assert 0 < ref.n_points <= 700 // 60


def test_growing_file_is_read_again_and_finished_ones_are_not(tmp_path, engine, monkeypatch):
    """A live recording: metadata.yaml not written yet, the newest file cut mid-record."""
    bags = tmp_path / "bags"
    write_bag(bags / "rec_0", t1=T_START + 4 * HOLD)
    full = write_bag(tmp_path / "full", t0=T_START + 4 * HOLD)
    live = bags / "rec_1"
    live.mkdir()
    data = next(full.glob("*.mcap")).read_bytes()
    (live / "rec_1_0.mcap").write_bytes(data[: len(data) // 2])
    calls = _counting_reads(monkeypatch)
    rt = runtime(tmp_path, bags, engine, min_points=1000, max_points=0)
    first = rt.run_once(None)
    assert first.read_report.truncated and first.files["read"] == 2
    calls.clear()
    (live / "rec_1_0.mcap").write_bytes(data)  # the recorder wrote the rest and closed
    second = rt.run_once(None)
    assert calls == ["rec_1_0.mcap"] and second.files == {"files": 2, "read": 1,
                                                          "reused": 1, "outside_window": 0}
    assert not second.read_report.truncated
    _, _, tm, _ = plant_data()
    assert first.data_window[1] < tm[-1] - HOLD
    assert second.data_window[1] == pytest.approx(tm[-1])
    assert second.n_points > first.n_points


def test_message_compressed_bags_are_calibrated(tmp_path, engine, monkeypatch):
    """`ros2 bag record --compression-mode message` bags (written by rosbags): every
    message decoded, and the run accepts as on the uncompressed bags."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from gt_twin.bagio.joint_state_cdr import encode_joint_state

    perfect_optimizer(monkeypatch)
    ti, U, tm, Y = plant_data()
    bags = tmp_path / "bags"
    bags.mkdir()
    writer = Writer(bags / "compressed", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    store = get_typestore(Stores.ROS2_JAZZY)
    with writer:
        for rel, t, names, V in (("plant/inputs", ti, INPUTS, U),
                                 ("plant/measurements", tm, MEASURED, Y)):
            conn = writer.add_connection(f"/unit1/{rel}", "sensor_msgs/msg/JointState",
                                         typestore=store)
            for stamp, row in zip(np.round(t * 1e9).astype(np.int64), V, strict=True):
                sec, nanosec = divmod(int(stamp), 10**9)
                writer.write(conn, int(stamp), encode_joint_state(sec, nanosec, list(names), row))
    out = runtime(tmp_path, bags, engine, max_points=0).run_once(None)
    assert out.accepted, out.reason
    rep = out.read_report
    assert rep.message_compressed == len(ti) + len(tm) == rep.messages_read
    assert rep.undecodable == 0 and rep.errors == []
    plain = tmp_path / "plain"
    write_bag(plain / "rec")
    ref = runtime(tmp_path / "r", plain, engine, max_points=0).run_once(None)
    assert (out.n_points, out.data_window) == (ref.n_points, ref.data_window)
