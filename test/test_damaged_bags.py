"""Damaged-bag corpus (issue 13): every reader entry point reads the intact part and says what
was lost (JSON and stderr), or fails with one clear line; never a traceback, never silent loss.

The corpus is generated here from the first 120 s of ``bags/steps`` (10 Hz, 2 x 1201
JointState messages) written with 16 KiB chunks (~20 chunks): truncations at many offsets,
flipped bytes in chunks and in the summary, missing / garbage metadata, plant topics of the
wrong type, per-chunk compression zstd / lz4 / none, per-message zstd frames, split files
(one missing, the last cut), a bag still being written. The reader-level properties run on
every damage (cheap); the CLI entry points (``replay``, ``calibrate --bag``, ``diagnose``)
and the calibrator's read (:class:`~gt_twin.calibration.runtime.CalibratorRuntime`) run on a
representative subset (each costs a twin run).
"""

from __future__ import annotations

import json
import random
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gt_twin import cli
from gt_twin.bagio import BagWriter, NamedSeries, read_plant_series
from gt_twin.bagio.joint_state_cdr import encode_joint_state
from gt_twin.bagio.series import INPUTS_TOPIC, JOINT_STATE, MEASUREMENTS_TOPIC
from gt_twin.errors import BagError

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "bags" / "steps"
SECONDS = 120.0
CHUNK = 16 * 1024
NS = "unit1"
TOPICS = (f"/{NS}/{INPUTS_TOPIC}", f"/{NS}/{MEASUREMENTS_TOPIC}")


# ------------------------------------------------------------------ corpus
def _source_rows() -> list[tuple[str, int, list[str], np.ndarray]]:
    inp, meas, report = read_plant_series(SOURCE)
    assert report.ok, report.loss_note()
    rows = []
    for topic, s in zip(TOPICS, (inp, meas), strict=True):
        t0 = int(s.stamps_ns[0])
        keep = s.stamps_ns <= t0 + int(SECONDS * 1e9)
        for stamp, row in zip(s.stamps_ns[keep], s.values[keep], strict=True):
            rows.append((topic, int(stamp), list(s.names), row))
    rows.sort(key=lambda r: (r[1], r[0]))
    return rows


def _write(path: Path, rows: list, *, compression: str = "zstd", atomic: bool = True,
           max_bag_size: int = 0, close: bool = True, msgtype: str = JOINT_STATE,
           message_zstd: bool = False) -> BagWriter:
    w = BagWriter(path, compression=compression, chunk_size=CHUNK, atomic=atomic,
                  max_bag_size=max_bag_size, overwrite=True).open()
    for topic in TOPICS:
        w.add_topic(topic, msgtype, qos="plant")
    for topic, stamp, names, values in rows:
        if msgtype == JOINT_STATE:
            sec, nsec = divmod(stamp, 1_000_000_000)
            data = encode_joint_state(sec, nsec, names, values)
            if message_zstd:
                import zstandard

                data = zstandard.ZstdCompressor().compress(data)
            w.write_raw(topic, data, stamp)
        else:
            w.write(topic, {"data": f"{names} {values.tolist()}"}, stamp)
    if close:
        w.close()
    else:
        w.flush()
    return w


def _mcap(bag: Path) -> Path:
    return sorted(bag.glob("*.mcap"))[0]


def _summary_start(path: Path) -> int:
    """Byte offset of the summary section (from the footer), 0 when there is none."""
    data = path.read_bytes()
    # footer: opcode 0x02, length 20, summary_start u64, summary_offset_start u64, crc u32
    footer = data[-8 - 29:-8]
    assert footer[0] == 0x02
    return int.from_bytes(footer[9:17], "little")


def _truncate(frac: float) -> Callable[[Path], None]:
    def f(bag: Path) -> None:
        p = _mcap(bag)
        data = p.read_bytes()
        p.write_bytes(data[: int(len(data) * frac)])
    return f


def _flip(count: int, where: str, seed: int = 0) -> Callable[[Path], None]:
    """Flip ``count`` bytes in the data section ("chunks"), its middle third ("middle": a
    run of chunks lost, the rest intact) or the summary section."""
    def f(bag: Path) -> None:
        p = _mcap(bag)
        data = bytearray(p.read_bytes())
        summary = _summary_start(p)
        lo, hi = {"chunks": (64, summary),
                  "middle": (summary // 3, 2 * summary // 3),
                  "summary": (summary, len(data) - 8 - 29)}[where]
        rng = random.Random(seed)
        for pos in rng.sample(range(lo, hi), count):
            data[pos] ^= 0xFF
        p.write_bytes(bytes(data))
    return f


def _no_metadata(bag: Path) -> None:
    (bag / "metadata.yaml").unlink()


def _garbage_metadata(bag: Path) -> None:
    (bag / "metadata.yaml").write_bytes(b"\xff\xfe: [unclosed\n")


DAMAGES: dict[str, Callable[[Path], None] | None] = {
    "intact": None,
    **{f"truncated_{int(f * 1000):03d}": _truncate(f)
       for f in (0.0, 0.001, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 0.999)},
    "flip200_chunks": _flip(200, "chunks"),
    "flip200_middle": _flip(200, "middle"),
    "flip1_chunks": _flip(1, "chunks", seed=3),
    "flip20_summary": _flip(20, "summary"),
    "no_metadata": _no_metadata,
    "garbage_metadata": _garbage_metadata,
    "no_metadata_truncated_50": lambda b: (_no_metadata(b), _truncate(0.5)(b)),
}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """name -> damaged bag directory; ``rows`` written: ``corpus['_written']``."""
    base = tmp_path_factory.mktemp("corpus")
    rows = _source_rows()
    out: dict[str, Path] = {}
    intact = base / "intact"
    _write(intact, rows)
    for name, damage in DAMAGES.items():
        if damage is None:
            out[name] = intact
            continue
        bag = base / name
        shutil.copytree(intact, bag)
        damage(bag)
        out[name] = bag
    for comp in ("lz4", "none"):
        _write(base / f"compression_{comp}", rows, compression=comp)
        out[f"compression_{comp}"] = base / f"compression_{comp}"
    _write(base / "message_zstd", rows, message_zstd=True)
    out["message_zstd"] = base / "message_zstd"
    _write(base / "wrong_type", rows, msgtype="std_msgs/msg/String")
    out["wrong_type"] = base / "wrong_type"
    split = base / "split"
    _write(split, rows, atomic=False, max_bag_size=60_000)
    files = sorted(split.glob("*.mcap"))
    assert len(files) >= 3, files
    out["split"] = split
    missing = base / "split_missing_middle"
    shutil.copytree(split, missing)
    (missing / files[1].name).unlink()
    out["split_missing_middle"] = missing
    cut = base / "split_last_cut"
    shutil.copytree(split, cut)
    last = cut / files[-1].name
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    out["split_last_cut"] = cut
    live = base / "being_written"
    writer = _write(live, rows, atomic=False, close=False)
    out["being_written"] = live
    out["_writer"] = writer  # type: ignore[assignment]
    out["_written"] = len(rows)  # type: ignore[assignment]
    yield out
    writer.abort()


ALL = [*DAMAGES, "compression_lz4", "compression_none", "message_zstd", "wrong_type", "split",
       "split_missing_middle", "split_last_cut", "being_written"]
UNDAMAGED = ("intact", "compression_lz4", "compression_none", "message_zstd", "split")


# ------------------------------------------------------------------ reader level
@pytest.fixture(scope="module")
def reference(corpus: dict) -> tuple[NamedSeries, NamedSeries]:
    inp, meas, report = read_plant_series(corpus["intact"])
    assert report.ok and len(inp) + len(meas) == corpus["_written"]
    return inp, meas


def _faithful(got: NamedSeries, ref: NamedSeries) -> None:
    """Every message read is one that was written, with the values written (bit for bit)."""
    pos = np.searchsorted(ref.stamps_ns, got.stamps_ns)
    assert np.all(pos < len(ref)) and np.array_equal(ref.stamps_ns[pos], got.stamps_ns)
    assert got.names == ref.names
    assert np.array_equal(got.values, ref.values[pos], equal_nan=True)


def _read_or_error(bag: Path, reference: tuple[NamedSeries, NamedSeries] | None = None
                   ) -> tuple[int, str, str]:
    """(plant messages read, loss note, error line or ''); checks what was read is intact."""
    try:
        inp, meas, report = read_plant_series(bag)
    except BagError as exc:
        return 0, "", str(exc)
    if reference is not None:
        for got, ref in zip((inp, meas), reference, strict=True):
            if len(got):
                _faithful(got, ref)
    return len(inp) + len(meas), report.loss_note(), ""


@pytest.mark.parametrize("name", ALL)
def test_reader_never_loses_silently(corpus: dict, reference, name: str) -> None:
    """Either one error line, or intact messages only and, when fewer than written, a note.

    (A flipped byte may land in a record the reader does not need, e.g. a MessageIndex:
    then every message is read, intact, and there is nothing to report.)
    """
    written = corpus["_written"]
    got, note, error = _read_or_error(corpus[name],
                                      None if name == "wrong_type" else reference)
    if error:
        assert "\n" not in error and error.strip(), error
        assert name not in UNDAMAGED, f"{name}: {error}"
        return
    if name in UNDAMAGED:
        assert (got, note) == (written, ""), (name, got, note)
    elif name == "being_written":  # flushed: every message is in the file, no footer yet
        assert got == written and "truncated" in note, note
    elif got < written:
        assert note, f"{name}: {got} of {written} messages read and nothing said so"
    cut = name.startswith("truncated") and int(name[-3:]) <= 900  # 99 %: only the summary
    if cut or name in ("flip200_chunks", "flip200_middle", "split_missing_middle",
                                                 "split_last_cut", "no_metadata_truncated_50"):
        assert got < written and note, (name, got, note)  # these do lose messages


@pytest.mark.parametrize("name", [n for n in ALL if n not in ("wrong_type",)])
def test_reader_counts_exactly_what_was_lost(corpus: dict, name: str) -> None:
    """With metadata.yaml listing the counts, the report names the exact number per topic."""
    bag = corpus[name]
    try:
        inp, meas, report = read_plant_series(bag)
    except BagError:
        return  # nothing read: checked by test_reader_never_loses_silently
    if report.expected_topic_messages is None or name == "being_written":
        return  # no (final) counts to compare against: the bytes unread say it
    expected = report.expected_topic_messages
    assert sum(expected.values()) == corpus["_written"]
    read = {TOPICS[0]: len(inp), TOPICS[1]: len(meas)}
    lost = {t: expected[t] - read[t] for t in TOPICS if expected[t] > read[t]}
    assert report.messages_lost() == lost
    for topic, n in lost.items():
        assert f"{topic}: {n} of {expected[topic]} messages lost" in report.loss_note()


@settings(max_examples=40)
@given(frac=st.floats(0.0, 1.0, exclude_max=True), flips=st.integers(0, 50),
       seed=st.integers(0, 2**16))
def test_reader_truncated_and_flipped_anywhere(corpus: dict, reference, tmp_path_factory,
                                               frac: float, flips: int, seed: int) -> None:
    """Any cut offset plus up to 50 flipped bytes anywhere before it: the messages read are
    all intact ones (values as written) and any shortfall is in the loss note."""
    src = _mcap(corpus["intact"])
    data = bytearray(src.read_bytes())
    data = data[: int(len(data) * frac)]
    rng = random.Random(seed)
    for pos in rng.sample(range(len(data)), min(flips, len(data))):
        data[pos] ^= 1 << rng.randrange(8)
    bag = tmp_path_factory.mktemp("hyp")
    shutil.copy(corpus["intact"] / "metadata.yaml", bag / "metadata.yaml")
    (bag / src.name).write_bytes(bytes(data))
    got, note, error = _read_or_error(bag, reference)
    if error:
        assert "\n" not in error
        return
    if got < corpus["_written"]:
        assert note, f"cut at {frac:.3f}, {flips} flips: {got} read, nothing said"


def test_open_bag_reports_the_summary_damage_only(corpus: dict) -> None:
    """Flipped bytes in the summary section lose no message; the report says the file's end
    was unreadable, and the counts say nothing was lost."""
    inp, meas, report = read_plant_series(corpus["flip20_summary"])
    assert len(inp) + len(meas) == corpus["_written"]
    assert report.messages_lost() == {}
    assert not report.ok and report.truncated  # the summary is not trusted silently


# ------------------------------------------------------------------ entry points
ENTRY_BAGS = ("intact", "truncated_100", "flip200_chunks", "flip200_middle", "wrong_type",
              "no_metadata_truncated_50", "split_missing_middle", "being_written",
              "truncated_000")


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, dict, str]:
    rc = cli.main([*argv, "--json"])
    cap = capsys.readouterr()
    lines = [ln for ln in cap.out.splitlines() if ln.strip()]
    assert len(lines) == 1, cap.out  # exactly one JSON object
    assert "Traceback" not in cap.err, cap.err
    return rc, json.loads(lines[0]), cap.err


def _check_entry(rc: int, out: dict, err: str, command: str, name: str, lost_key: str) -> None:
    """rc 2 with one error line, or rc 0 with the loss in the JSON and on stderr."""
    if rc != 0:
        assert rc == 2, (rc, out)
        errors = [ln for ln in err.splitlines() if ln.startswith(f"gt-twin {command}: error:")]
        assert len(errors) == 1 and out["error"] in errors[0], err
        assert name not in UNDAMAGED, out["error"]
        if name.startswith(("flip", "truncated")):  # the line says the bag was damaged
            assert "read lost:" in out["error"], out["error"]
        return
    note = out[lost_key]
    if name in UNDAMAGED:
        assert not note, note
        return
    assert note, f"{command} {name}: rc 0 and nothing says what was lost"
    assert note in err, err  # and said on stderr


@pytest.mark.parametrize("name", ENTRY_BAGS)
def test_replay_entry_point(corpus: dict, capsys, tmp_path: Path, name: str) -> None:
    rc, out, err = _run(capsys, ["replay", str(corpus[name]), "--no-report",
                                 "--out", str(tmp_path)])
    _check_entry(rc, out, err, "replay", name, "read_warning")
    if rc == 0:
        assert name != "wrong_type", "a String plant topic was replayed"
        read = out["read"]
        assert read["loss"] == out["read_warning"].removeprefix("bag partly read: ").split(
            " - replayed")[0]
    elif name == "wrong_type":
        assert "is std_msgs/msg/String, not sensor_msgs/msg/JointState" in out["error"]


@pytest.mark.parametrize("name", ENTRY_BAGS)
def test_calibrate_bag_entry_point(corpus: dict, capsys, name: str) -> None:
    rc, out, err = _run(capsys, ["calibrate", "--bag", str(corpus[name]), "--window", "20",
                                 "--runs", "1", "--iters", "1", "--pop", "4", "--no-polish"])
    _check_entry(rc, out, err, "calibrate", name, "read_warning")


@pytest.mark.filterwarnings("error::RuntimeWarning")   # no inf/empty-slice arithmetic inside
@pytest.mark.parametrize("name", ["intact", "truncated_500", "flip200_middle", "wrong_type",
                                  "truncated_000"])
def test_diagnose_entry_point(corpus: dict, capsys, name: str) -> None:
    rc, out, err = _run(capsys, ["diagnose", str(corpus[name]), "--workers", "1",
                                 "--candidates", "compressor_fouling"])
    if rc == 0:
        out = {"bag_warning": out["info"]["bag_warning"]}
    _check_entry(rc, out, err, "diagnose", name, "bag_warning")


@pytest.mark.parametrize(("name", "allow"), [
    *[(n, a) for n in ("truncated_100", "flip200_chunks", "flip200_middle",
                       "split_missing_middle", "wrong_type", "truncated_000")
      for a in (True, False)]])
def test_calibrator_runtime_read(corpus: dict, tmp_path: Path, name: str, allow: bool) -> None:
    """The calibrator's read (gt_twin.calibration.runtime, called as the node calls it)."""
    from gt_twin.calibration.runtime import CalibratorConfig, CalibratorRuntime

    cfg = CalibratorConfig(bag_path=str(corpus[name]), allow_truncated=allow,
                           steady_window=20.0, min_points=3, iters=1, pop=4, polish=False,
                           record_path=str(tmp_path / "rec.yaml"))
    out = CalibratorRuntime(cfg).run_once()
    assert "\n" not in out.reason and "Traceback" not in out.reason
    if out.read_report is None:  # nothing read at all: one clear reason
        assert out.code in ("read_error", "no_plant_data", "no_bags"), (out.code, out.reason)
        return
    lost = out.read_report.loss_note()
    assert lost, f"{name}: the calibrator's read report says nothing was lost"
    if out.code == "accepted":
        assert out.record is not None and out.record["read_report"]["errors"] == \
            out.read_report.errors
    elif not allow:
        assert out.code == "truncated" and lost in out.reason, (out.code, out.reason)


def test_diagnose_flat_noise_free_bag_is_one_line(corpus: dict, capsys, tmp_path: Path
                                                  ) -> None:
    """A bag whose every sample equals the first (no noise at all) used to raise
    ZeroDivisionError in gap/scoring.py; now one clear line, rc 2."""
    rows = _source_rows()
    first: dict[str, np.ndarray] = {}
    flat = []
    for topic, stamp, names, values in rows:
        flat.append((topic, stamp, names, first.setdefault(topic, values)))
    _write(tmp_path / "flat", flat)
    rc, out, err = _run(capsys, ["diagnose", str(tmp_path / "flat"), "--workers", "1",
                                 "--candidates", "compressor_fouling"])
    assert rc == 2 and "no measurement noise in T3, P3, T7, P7, Ngen" in out["error"], out
    assert [ln for ln in err.splitlines() if "error:" in ln] == [
        f"gt-twin diagnose: error: {out['error']}"]
