"""Bag I/O without ROS: layout, round trip, interop with rosbags and rclpy, damaged bags."""

from __future__ import annotations

import functools
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import require_module, require_path
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from gt_twin.bagio import (
    BagWriter,
    NamedSeries,
    msgdefs,
    normalize_topic,
    open_bag,
    read_joint_state_series,
    read_plant_series,
    topic_matches,
    write_plant_bag,
    write_series,
)
from gt_twin.errors import BagError, InputError

JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
INPUTS = ("T0", "P0", "Wf", "Ngen", "IGV")
MEASURED = ("T3", "P3", "T7", "P7", "n")
T0_NS = 1_700_000_000_000_000_000  # an epoch-like plant time
SEP = "=" * 80 + "\n"


def plant_series(n: int = 50, seed: int = 0, t0_ns: int = T0_NS) -> tuple[NamedSeries, ...]:
    rng = np.random.default_rng(seed)
    stamps = t0_ns + np.arange(n, dtype=np.int64) * 100_000_000
    base_u = np.array([288.15, 101325.0, 8.1, 3000.0, 1.4])
    base_y = np.array([620.0, 1.2e6, 810.0, 104000.0, 314.16])
    inputs = NamedSeries(stamps, INPUTS, base_u * (1 + 0.01 * rng.standard_normal((n, 5))))
    meas = NamedSeries(
        stamps + 50_000_000, MEASURED, base_y * (1 + 0.01 * rng.standard_normal((n, 5)))
    )
    return inputs, meas


@functools.cache
def jazzy_typestore() -> Any:  # rosbags.typesys.store.Typestore
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def share_text(msgtype: str) -> str:
    """The installed .msg file (ROS message packages: required in CI, else skipped)."""
    pkg, _, name = msgtype.split("/")
    path = Path(sys.prefix) / "share" / pkg / "msg" / f"{name}.msg"
    return require_path(path, f"the ROS message package {pkg}").read_text()


def rihs01(msgtype: str) -> str:
    """The RIHS01 hash by rosbags (an implementation independent of the installed .json)."""
    return jazzy_typestore().hash_rihs01(msgtype)


# -- layout ------------------------------------------------------------------------------------
def test_plant_bag_round_trip_and_layout(tmp_path: Path) -> None:
    inputs, meas = plant_series()
    bag_dir = write_plant_bag(tmp_path / "run1", inputs, meas)
    assert sorted(p.name for p in bag_dir.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    assert not (tmp_path / "run1.partial").exists()

    got_u, got_y, report = read_plant_series(bag_dir)
    assert got_u.names == INPUTS and got_y.names == MEASURED
    assert np.array_equal(got_u.stamps_ns, inputs.stamps_ns)
    assert np.array_equal(got_u.values, inputs.values)
    assert np.array_equal(got_y.stamps_ns, meas.stamps_ns)
    assert np.array_equal(got_y.values, meas.values)
    assert got_u.missing == {} and got_y.missing == {}
    assert report.ok and report.messages_read == 100 and report.expected_messages == 100

    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert list(info) == [
        "version",
        "storage_identifier",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "relative_file_paths",
        "files",
        "custom_data",
        "ros_distro",
    ]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy" and info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["message_count"] == 100
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0_NS
    assert info["duration"]["nanoseconds"] == int(meas.stamps_ns[-1] - T0_NS)
    assert info["files"][0]["path"] == "run1_0.mcap" and info["files"][0]["message_count"] == 100
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert set(topics) == {"/plant/inputs", "/plant/measurements"}
    meta = topics["/plant/inputs"]["topic_metadata"]
    assert topics["/plant/inputs"]["message_count"] == 50
    assert meta["type"] == JOINT_STATE and meta["serialization_format"] == "cdr"
    assert meta["type_description_hash"] == rihs01(JOINT_STATE)
    (qos,) = meta["offered_qos_profiles"]  # a YAML list of profile dicts, as Jazzy writes
    assert qos["reliability"] == "reliable" and qos["history"] == "keep_last"
    assert qos["depth"] == 100 and qos["durability"] == "volatile"
    assert qos["deadline"] == {"sec": 9223372036, "nsec": 854775807}


def test_mcap_records_are_what_rosbag2_writes(tmp_path: Path) -> None:
    inputs, meas = plant_series(n=5)
    bag_dir = write_plant_bag(tmp_path / "b", inputs, meas)
    with (bag_dir / "b_0.mcap").open("rb") as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        summary = reader.get_summary()
        (meta_record,) = list(reader.iter_metadata())
    assert header.profile == "ros2" and header.library.startswith("gt_twin/")
    (schema,) = summary.schemas.values()
    assert schema.name == JOINT_STATE and schema.encoding == "ros2msg"
    expected = (
        share_text(JOINT_STATE)
        + "\n"
        + SEP
        + "MSG: std_msgs/Header\n"
        + share_text("std_msgs/msg/Header")
        + "\n"
        + SEP
        + "MSG: builtin_interfaces/Time\n"
        + share_text("builtin_interfaces/msg/Time")
    )
    assert schema.data.decode() == expected
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert channel.metadata["topic_type_hash"] == rihs01(JOINT_STATE)
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["depth"] == 100
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert meta_record.name == "rosbag2"
    stored = yaml.safe_load(meta_record.metadata["serialized_metadata"])
    on_disk = yaml.safe_load((bag_dir / "metadata.yaml").read_text())
    assert stored == on_disk["rosbag2_bagfile_information"]


def test_diagnostic_array_definition_order() -> None:
    text = msgdefs.full_definition(DIAGNOSTIC_ARRAY)
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert headers == [
        "MSG: diagnostic_msgs/DiagnosticStatus",
        "MSG: diagnostic_msgs/KeyValue",
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]
    assert text.startswith(share_text(DIAGNOSTIC_ARRAY) + "\n" + SEP)
    assert msgdefs.type_hash(DIAGNOSTIC_ARRAY) == rihs01(DIAGNOSTIC_ARRAY)


def test_fallback_definitions_without_installed_msg_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without share/<pkg>/msg the schema comes from rosbags: same hash, same decoded fields."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from gt_twin.bagio.joint_state_cdr import encode_joint_state

    installed = msgdefs.full_definition(JOINT_STATE)
    for fn in (msgdefs.msg_text, msgdefs.full_definition, msgdefs.type_hash):
        fn.cache_clear()
    monkeypatch.setattr(msgdefs, "share_dirs", lambda: [])
    try:
        fallback = msgdefs.full_definition(JOINT_STATE)
        assert msgdefs.type_hash(JOINT_STATE) == rihs01(JOINT_STATE)
        with pytest.raises(BagError, match="no message definition"):
            msgdefs.full_definition("gt_twin_msgs/msg/Nothing")
    finally:
        for fn in (msgdefs.msg_text, msgdefs.full_definition, msgdefs.type_hash):
            fn.cache_clear()
    assert "MSG: std_msgs/Header" in fallback and "MSG: builtin_interfaces/Time" in fallback
    data = encode_joint_state(7, 9, ["T0", "Wf"], [288.0, 8.5], frame_id="f")
    decoded = []
    for text in (installed, fallback):
        schema = Schema(id=1, name=JOINT_STATE, encoding="ros2msg", data=text.encode())
        msg = DecoderFactory().decoder_for("cdr", schema)(data)
        decoded.append((msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id,
                        list(msg.name), list(msg.position), list(msg.velocity)))
    assert decoded[0] == decoded[1] == (7, 9, "f", ["T0", "Wf"], [288.0, 8.5], [])


# -- interop -----------------------------------------------------------------------------------
def test_rosbags_reads_our_bag(tmp_path: Path) -> None:
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    typestore = jazzy_typestore()
    inputs, meas = plant_series(n=20)
    path = tmp_path / "ours"
    with BagWriter(path) as bag:
        bag.add_topic("/unit1/plant/inputs", JOINT_STATE, qos="plant")
        bag.add_topic("/unit1/twin/correction", JOINT_STATE, qos="latched")
        bag.add_topic("/diagnostics", DIAGNOSTIC_ARRAY)
        for msg, stamp in zip(inputs.to_joint_states(), inputs.stamps_ns, strict=True):
            bag.write("/unit1/plant/inputs", msg, int(stamp))
        bag.write("/unit1/twin/correction", {"name": ["fWc"], "position": [1.02]}, T0_NS)
        status = {
            "level": 1,
            "name": "residual T7",
            "message": "WARN",
            "hardware_id": "unit1",
            "values": [{"key": "value", "value": "0.031"}],
        }
        bag.write(
            "/diagnostics",
            {"header": {"stamp": {"sec": 5, "nanosec": 7}}, "status": [status]},
            T0_NS + 1,
        )

    got: dict[str, list] = {}
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, _, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            got.setdefault(conn.topic, []).append(msg)
            # byte-identical to rosbags' own CDR (zero padding, same layout)
            assert bytes(typestore.serialize_cdr(msg, conn.msgtype)) == bytes(raw)
    assert conns["/unit1/plant/inputs"].digest == typestore.hash_rihs01(JOINT_STATE)
    assert conns["/diagnostics"].digest == typestore.hash_rihs01(DIAGNOSTIC_ARRAY)
    (qos,) = conns["/unit1/plant/inputs"].ext.offered_qos_profiles
    assert qos.depth == 100 and qos.reliability == QosReliability.RELIABLE
    (latched,) = conns["/unit1/twin/correction"].ext.offered_qos_profiles
    assert latched.depth == 1 and latched.durability == QosDurability.TRANSIENT_LOCAL

    values = np.array([m.position for m in got["/unit1/plant/inputs"]])
    stamps = [
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got["/unit1/plant/inputs"]
    ]
    assert np.array_equal(values, inputs.values) and stamps == inputs.stamps_ns.tolist()
    assert all(list(m.name) == list(INPUTS) for m in got["/unit1/plant/inputs"])
    (diag,) = got["/diagnostics"]
    assert diag.header.stamp.sec == 5 and diag.status[0].level == 1
    assert diag.status[0].values[0].value == "0.031"


def _rosbags_plant_bag(path: Path, namespace: str, n: int = 30) -> tuple[NamedSeries, ...]:
    """A bag as `ros2 bag record -s mcap <ns>/plant/inputs <ns>/plant/measurements` leaves it."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    typestore = jazzy_typestore()
    types = typestore.types
    inputs, meas = plant_series(n=n, seed=3)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {
            rel: writer.add_connection(f"{namespace}/{rel}", JOINT_STATE, typestore=typestore)
            for rel in ("plant/inputs", "plant/measurements")
        }
        for rel, series in (("plant/inputs", inputs), ("plant/measurements", meas)):
            for stamp, row in zip(series.stamps_ns, series.values, strict=True):
                sec, nanosec = divmod(int(stamp), 10**9)
                names = list(series.names)[::-1]  # a different order than ours
                msg = types[JOINT_STATE](
                    header=types["std_msgs/msg/Header"](
                        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                        frame_id="",
                    ),
                    name=names,
                    position=row[::-1].copy(),
                    velocity=np.empty(0),
                    effort=np.empty(0),
                )
                writer.write(
                    conns[rel], int(stamp) + 1000, typestore.serialize_cdr(msg, JOINT_STATE)
                )
    return inputs, meas


def test_we_read_a_rosbags_written_bag(tmp_path: Path) -> None:
    path = tmp_path / "recorded"
    inputs, meas = _rosbags_plant_bag(path, "/unit1")
    for namespace in (None, "unit1", "/unit1"):
        got_u, got_y, report = read_plant_series(path, namespace=namespace)
        assert report.ok and report.messages_read == 60
        assert got_u.topic == "/unit1/plant/inputs" and got_u.names == INPUTS
        assert np.array_equal(got_u.values, inputs.values)
        assert np.array_equal(got_u.stamps_ns, inputs.stamps_ns)  # header.stamp, not log time
        assert np.array_equal(got_y.values, meas.values)
    with pytest.raises(BagError, match="no messages on plant/inputs"):
        read_plant_series(path, namespace="unit2")
    # without metadata.yaml (a recorder killed before closing) the .mcap is still found
    (path / "metadata.yaml").unlink()
    got_u, _, report = read_plant_series(path)
    assert np.array_equal(got_u.values, inputs.values) and report.expected_messages is None


def test_rclpy_deserializes_our_cdr(tmp_path: Path) -> None:
    deserialize_message = require_module("rclpy.serialization").deserialize_message
    JointState = require_module("sensor_msgs.msg").JointState
    inputs, meas = plant_series(n=10)
    bag_dir = write_plant_bag(tmp_path / "b", inputs, meas)
    raws = list(open_bag(bag_dir).iter_raw(["plant/inputs"]))
    assert len(raws) == 10
    for raw, stamp, row in zip(raws, inputs.stamps_ns, inputs.values, strict=True):
        assert raw.msgtype == JOINT_STATE
        msg = deserialize_message(raw.data, JointState)
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
        assert msg.header.frame_id == "" and list(msg.name) == list(INPUTS)
        assert list(msg.position) == row.tolist()
        assert len(msg.velocity) == 0 and len(msg.effort) == 0


# -- damaged bags ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chunked_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list, list]:
    """A finished bag of many small chunks: (file bytes, messages, [(chunk end, end time)])."""
    path = tmp_path_factory.mktemp("ref") / "ref"
    with BagWriter(path, chunk_size=1500) as bag:
        bag.add_topic("plant/inputs", JOINT_STATE, qos="plant")
        for i in range(200):
            msg = {
                "header": {"stamp": {"sec": 1000 + i, "nanosec": i}},
                "name": ["T0", "Wf"],
                "position": [288.0 + i, 0.5 * i],
            }
            bag.write("plant/inputs", msg, (1000 + i) * 10**9)
    data = (path / "ref_0.mcap").read_bytes()
    with (path / "ref_0.mcap").open("rb") as handle:
        summary = make_reader(handle).get_summary()
    chunks = sorted(
        (c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in summary.chunk_indexes
    )
    messages = [
        (m.topic, m.log_time_ns, list(m.msg.position)) for m in open_bag(path).iter_messages()
    ]
    assert len(chunks) > 10 and len(messages) == 200
    return data, messages, chunks


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
@example(fraction=0.0)
@example(fraction=0.999999)
def test_truncated_file_reads_every_intact_message(
    tmp_path: Path, chunked_bag: tuple[bytes, list, list], fraction: float
) -> None:
    data, messages, chunks = chunked_bag
    cut = int(len(data) * fraction)
    bag_dir = tmp_path / "crashed"
    shutil.rmtree(bag_dir, ignore_errors=True)
    bag_dir.mkdir()
    (bag_dir / "crashed_0.mcap").write_bytes(data[:cut])

    bag = open_bag(bag_dir)
    got = [(m.topic, m.log_time_ns, list(m.msg.position)) for m in bag.iter_messages()]
    report = bag.report
    assert report.truncated and len(report.truncated_files) == 1
    assert got == messages[: len(got)]  # an intact prefix, values unchanged
    # every message of every chunk written completely before the cut is read, nothing more
    last_time = max((t for end, t in chunks if end <= cut), default=-1)
    assert len(got) == sum(1 for _, t, _ in messages if t <= last_time)
    assert report.messages_read == len(got) and report.errors == []
    assert 0 <= report.bytes_unread <= cut


def test_cuts_in_the_header_and_around_chunk_ends(tmp_path: Path, chunked_bag) -> None:
    data, messages, chunks = chunked_bag
    # (cut, bytes that must be left unread): inside the magic, inside the Header record,
    # and just before / at / after the end of a chunk record
    cuts = [(0, 0), (3, 3), (8, 0), (9, 1), (20, 12)]
    cuts += [(end + d, unread) for end, _ in chunks[:3] for d, unread in ((0, 0), (1, 1))]
    cuts += [(end - 1, None) for end, _ in chunks[:3]]
    for cut, unread in cuts:
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(data[:cut])
        bag = open_bag(path)
        n = sum(1 for _ in bag.iter_messages())
        last_time = max((t for end, t in chunks if end <= cut), default=-1)
        assert n == sum(1 for _, t, _ in messages if t <= last_time), cut
        assert bag.report.truncated and bag.report.errors == [], cut
        if unread is not None:
            assert bag.report.bytes_unread == unread, cut


def test_crashed_writer_leaves_a_readable_partial_bag(tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import os
        from gt_twin.bagio import BagWriter
        bag = BagWriter({str(tmp_path / "live")!r}, flush_interval_s=1e9).open()
        bag.add_topic("plant/inputs", "{JOINT_STATE}")
        for i in range(60):
            bag.write("plant/inputs", {{"name": ["T0"], "position": [float(i)]}}, 10**9 + i)
            if i == 49:
                bag.flush()
        os._exit(3)  # dies without closing: the last 10 messages were never flushed
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert not (tmp_path / "live").exists()
    partial = tmp_path / "live.partial"
    assert sorted(p.name for p in partial.iterdir()) == ["live_0.mcap"]
    bag = open_bag(partial)
    got = [m.msg.position[0] for m in bag.iter_messages()]
    assert got == [float(i) for i in range(50)]
    assert bag.report.truncated and bag.report.expected_messages is None
    # a folder holding the unfinished bag skips it instead of mixing it in
    with pytest.raises(BagError, match="neither a bag directory"):
        open_bag(tmp_path)


def test_exception_while_writing_leaves_no_complete_bag(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), BagWriter(tmp_path / "b") as bag:
        bag.add_topic("plant/inputs", JOINT_STATE)
        bag.write("plant/inputs", {"name": ["T0"], "position": [1.0]}, 5)
        raise RuntimeError("simulated failure")
    assert not (tmp_path / "b").exists()
    bag = open_bag(tmp_path / "b.partial")
    assert [m.log_time_ns for m in bag.iter_messages()] == [5] and bag.report.ok
    with pytest.raises(BagError, match="did not finish"):
        BagWriter(tmp_path / "b").open()


def test_garbage_file_raises_bag_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(BagError, match="not an MCAP"):
        open_bag(junk)
    bag_dir = tmp_path / "bag"
    bag_dir.mkdir()
    shutil.copy(junk, bag_dir / "bag_0.mcap")
    with pytest.raises(BagError, match="not an MCAP"):
        open_bag(bag_dir)
    text = tmp_path / "notes.txt"
    text.write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(BagError, match="not an MCAP"):
        open_bag(text)
    fake_magic = tmp_path / "fake.mcap"
    fake_magic.write_bytes(b"\x89MCAP0\r\n" + b"\x07" * 100)  # magic, but no Header record
    with pytest.raises(BagError, match="not an MCAP"):
        open_bag(fake_magic)
    with pytest.raises(BagError, match="does not exist"):
        open_bag(tmp_path / "nowhere")


def test_garbage_beside_good_file_is_reported_not_raised(tmp_path: Path) -> None:
    inputs, meas = plant_series(n=10)
    good = write_plant_bag(tmp_path / "good", inputs, meas)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(good / "good_0.mcap", mixed / "mixed_0.mcap")
    (mixed / "mixed_1.mcap").write_bytes(b"this is not a bag" * 100)
    got_u, _, report = read_plant_series(mixed)
    assert np.array_equal(got_u.values, inputs.values)
    assert any("mixed_1.mcap" in e and "not an MCAP" in e for e in report.errors)
    assert not report.ok


def test_corrupt_chunk_is_skipped_and_reported(tmp_path: Path, chunked_bag) -> None:
    data, messages, chunks = chunked_bag
    damaged = bytearray(data)
    middle = (chunks[4][0] + chunks[5][0]) // 2  # inside the sixth chunk's compressed data
    damaged[middle : middle + 16] = bytes(16)
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(damaged))
    bag = open_bag(path)
    got = [(m.topic, m.log_time_ns, list(m.msg.position)) for m in bag.iter_messages()]
    assert bag.report.errors and "corrupt" in bag.report.errors[0]
    assert not bag.report.truncated
    assert 0 < len(got) < len(messages) and all(m in messages for m in got)
    assert got[0] == messages[0] and got[-1] == messages[-1]


# -- layouts accepted --------------------------------------------------------------------------
def test_folder_of_bags_in_start_time_order(tmp_path: Path) -> None:
    early_u, early_y = plant_series(n=10, seed=1, t0_ns=T0_NS)
    late_u, late_y = plant_series(n=10, seed=2, t0_ns=T0_NS + 10**12)
    write_plant_bag(tmp_path / "a_late", late_u, late_y)  # sorts first by name
    write_plant_bag(tmp_path / "b_early", early_u, early_y)
    (tmp_path / "c.partial").mkdir()
    shutil.copy(tmp_path / "a_late" / "a_late_0.mcap", tmp_path / "c.partial" / "c_0.mcap")
    got_u, got_y, report = read_plant_series(tmp_path)
    assert np.array_equal(got_u.values, np.vstack([early_u.values, late_u.values]))
    assert np.array_equal(got_y.stamps_ns, np.concatenate([early_y.stamps_ns, late_y.stamps_ns]))
    assert [Path(f).parent.name for f in report.files_read] == ["b_early", "a_late"]
    assert len(report.skipped) == 1 and "c.partial" in report.skipped[0]


def test_bare_mcap_file(tmp_path: Path) -> None:
    inputs, meas = plant_series(n=7)
    bag_dir = write_plant_bag(tmp_path / "b", inputs, meas, namespace="unit3")
    bare = tmp_path / "copy.mcap"
    shutil.copy(bag_dir / "b_0.mcap", bare)
    got_u, got_y, report = read_plant_series(bare, namespace="unit3")
    assert np.array_equal(got_u.values, inputs.values) and len(got_y) == 7
    assert report.files_read == [str(bare)] and report.ok


def test_missing_names_give_nan_and_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "gaps"
    with BagWriter(path) as bag:
        bag.add_topic("/unit1/plant/inputs", JOINT_STATE, qos="plant")
        bag.add_topic("/unit1/plant/measurements", JOINT_STATE, qos="plant")
        for i in range(6):
            names = ["IGV", "Ngen", "Wf", "P0", "T0", "humidity"]  # any order, one extra
            values = [1.4, 3000.0, 8.0 + i, 101325.0, 288.0, 0.6]
            if i % 3 == 0:  # no Wf in messages 0 and 3
                del names[2], values[2]
            stamp = {"sec": 0, "nanosec": 0} if i == 5 else {"sec": 100 + i, "nanosec": 0}
            bag.write(
                "/unit1/plant/inputs",
                {"header": {"stamp": stamp}, "name": names, "position": values},
                7 * 10**9,
            )
        bag.write("/unit1/plant/measurements", {"name": ["T3"], "position": [600.0]}, 10**9)
    inputs, meas, _ = read_plant_series(path)
    assert inputs.names == INPUTS + ("humidity",)
    wf = inputs.column("Wf")
    assert np.isnan(wf[[0, 3]]).all() and wf[[1, 2, 4, 5]].tolist() == [9.0, 10.0, 12.0, 13.0]
    assert inputs.missing == {"Wf": 2}
    assert inputs.column("T0").tolist() == [288.0] * 6 and inputs.column("humidity")[0] == 0.6
    # a zero header.stamp falls back to the log time
    assert inputs.stamps_ns.tolist() == [(100 + i) * 10**9 for i in range(5)] + [7 * 10**9]
    assert meas.missing == {"P3": 1, "T7": 1, "P7": 1, "n": 1}
    assert meas.column("T3").tolist() == [600.0] and np.isnan(meas.column("n")).all()


def test_namespaced_topics(tmp_path: Path) -> None:
    u1, y1 = plant_series(n=5, seed=1)
    u2, y2 = plant_series(n=5, seed=2)
    write_series(
        tmp_path / "two",
        {
            "/unit1/plant/inputs": u1,
            "/unit1/plant/measurements": y1,
            "/unit2/plant/inputs": u2,
            "/unit2/plant/measurements": y2,
        },
    )
    with pytest.raises(BagError, match="several topics"):
        read_plant_series(tmp_path / "two")
    got_u, got_y, _ = read_plant_series(tmp_path / "two", namespace="unit2")
    assert np.array_equal(got_u.values, u2.values) and got_y.topic == "/unit2/plant/measurements"
    got_u, _, _ = read_plant_series(tmp_path / "two", namespace="/unit1/")
    assert np.array_equal(got_u.values, u1.values)

    assert topic_matches("/unit1/plant/inputs", "plant/inputs")
    assert topic_matches("/plant/inputs", "plant/inputs")
    assert not topic_matches("/unit1/xplant/inputs", "plant/inputs")
    assert not topic_matches("/unit1/plant/inputs", "plant/inputs", namespace="")
    assert topic_matches("/a/b/plant/inputs", "plant/inputs", namespace="a/b")
    assert topic_matches("/diagnostics", "/diagnostics", namespace="unit1")
    assert not topic_matches("/unit1/diagnostics", "/diagnostics")
    assert normalize_topic("twin/state", "unit1") == "/unit1/twin/state"
    with pytest.raises(BagError):
        normalize_topic("bad topic")


def test_write_series_for_twin_outputs(tmp_path: Path) -> None:
    u, y = plant_series(n=8)
    state = NamedSeries(u.stamps_ns, ("W2", "T3", "piC"), np.arange(24.0).reshape(8, 3))
    factors = NamedSeries(u.stamps_ns[:1], ("fWc", "fEc"), [[1.01, 0.99]])
    out = write_series(
        tmp_path / "twin",
        {
            "twin/measurements": y,
            "twin/residuals": y,
            "twin/state": state,
            "twin/correction": factors,
        },
        namespace="unit1",
    )
    series, report = read_joint_state_series(
        out, {"twin/state": (), "twin/correction": (), "twin/residuals": MEASURED}
    )
    assert report.ok and report.messages_read == 8 + 1 + 8  # twin/measurements not asked for
    assert series["twin/state"].names == ("W2", "T3", "piC")
    assert np.array_equal(series["twin/state"].values, state.values)
    assert series["twin/correction"].column("fEc").tolist() == [0.99]
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    depth = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
        for t in info["topics_with_message_count"]
    }
    assert depth["/unit1/twin/state"]["depth"] == 10
    assert depth["/unit1/twin/correction"]["durability"] == "transient_local"
    # messages of all topics interleave in stamp order
    stamps = [m.log_time_ns for m in open_bag(out).iter_messages()]
    assert stamps == sorted(stamps)


def test_writer_refuses_to_overwrite_unless_asked(tmp_path: Path) -> None:
    u, y = plant_series(n=3)
    write_plant_bag(tmp_path / "b", u, y)
    with pytest.raises(BagError, match="exists already"):
        write_plant_bag(tmp_path / "b", u, y)
    u2, y2 = plant_series(n=4, seed=9)
    write_plant_bag(tmp_path / "b", u2, y2, overwrite=True)
    got_u, _, _ = read_plant_series(tmp_path / "b")
    assert np.array_equal(got_u.values, u2.values)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
    with BagWriter(tmp_path / "c") as bag, pytest.raises(BagError, match="add_topic first"):
        bag.write("plant/inputs", {}, 0)


# -- NamedSeries -------------------------------------------------------------------------------
def test_named_series_conversions() -> None:
    series = NamedSeries.from_seconds([0.5, 1.25], ("a", "b"), [[1.0, 2.0], [3.0, np.nan]])
    assert series.stamps_ns.dtype == np.int64
    assert series.stamps_ns.tolist() == [500_000_000, 1_250_000_000]
    assert series.to_seconds().tolist() == [0.5, 1.25] and len(series) == 2
    msgs = series.to_joint_states()
    assert msgs[1]["header"] == {"stamp": {"sec": 1, "nanosec": 250_000_000}, "frame_id": ""}
    assert msgs[0]["name"] == ["a", "b"] and msgs[0]["velocity"] == [] and msgs[0]["effort"] == []
    back = NamedSeries.from_joint_states([(0, m) for m in msgs])
    assert back.names == series.names and np.array_equal(back.values, series.values, equal_nan=True)
    with pytest.raises(KeyError, match="no channel"):
        series.column("c")
    with pytest.raises(InputError, match="shape"):
        NamedSeries(np.arange(3), ("a",), np.zeros((2, 1)))
    with pytest.raises(InputError, match="unique"):
        NamedSeries(np.arange(1), ("a", "a"), np.zeros((1, 2)))


_NAMES = st.lists(st.sampled_from(["T0", "P0", "Wf", "n", "x"]), max_size=6)
_MESSAGE = _NAMES.flatmap(lambda names: st.tuples(
    st.just(names), st.lists(st.floats(-1e6, 1e6), min_size=max(len(names) - 2, 0),
                             max_size=len(names) + 1)))


@settings(max_examples=150, deadline=None)
@given(st.lists(_MESSAGE, max_size=12), st.lists(st.sampled_from(["P0", "T0", "y"]),
                                                  max_size=2))
def test_from_joint_states_matches_a_per_message_reading(messages, leading) -> None:
    """Names in any order, repeated, missing, without a position, or more positions than
    names: the series equals a plain per-message reading (first occurrence of a name wins,
    columns in order of first appearance after ``leading``)."""
    msgs = [(k, {"header": {"stamp": {"sec": k + 1, "nanosec": 0}}, "name": names,
                 "position": pos}) for k, (names, pos) in enumerate(messages)]
    got = NamedSeries.from_joint_states(msgs, leading)
    cols = list(dict.fromkeys(leading))
    rows = []
    for names, pos in messages:
        row: dict[str, float] = {}
        for name, value in zip(names, pos, strict=False):
            if name not in cols:
                cols.append(name)
            row.setdefault(name, value)
        rows.append(row)
    want = np.array([[row.get(c, np.nan) for c in cols] for row in rows]).reshape(len(rows),
                                                                             len(cols))
    assert list(got.names) == cols
    assert np.array_equal(got.values, want, equal_nan=True)
    assert got.stamps_ns.tolist() == [(k + 1) * 1_000_000_000 for k in range(len(messages))]
    assert got.missing == {c: int(np.isnan(want[:, j]).sum()) for j, c in enumerate(cols)
                           if np.isnan(want[:, j]).any()}


def test_bagio_does_not_import_rclpy() -> None:
    code = "import sys, gt_twin.bagio; sys.exit(1 if 'rclpy' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    sources = Path(msgdefs.__file__).parent.glob("*.py")
    assert not [
        p.name for p in sources if re.search(r"^\s*(import|from) rclpy", p.read_text(), re.M)
    ]


def test_schema_ids_are_per_file(tmp_path: Path) -> None:
    u, y = plant_series(n=3)
    write_plant_bag(tmp_path / "a", u, y)  # JointState is schema 1 here
    with BagWriter(tmp_path / "b") as bag:  # ... and DiagnosticArray is schema 1 here
        bag.add_topic("/diagnostics", DIAGNOSTIC_ARRAY)
        bag.add_topic("plant/inputs", JOINT_STATE)
        bag.write("/diagnostics", {"status": [{"level": 2, "name": "solver"}]}, T0_NS + 10**12)
        bag.write("plant/inputs", {"name": ["T0"], "position": [300.0]}, T0_NS + 10**12 + 1)
    got = {(m.topic, type(m.msg).__name__) for m in open_bag(tmp_path).iter_messages()}
    assert got == {
        ("/plant/inputs", "JointState"),
        ("/plant/measurements", "JointState"),
        ("/diagnostics", "DiagnosticArray"),
    }


def test_unreadable_metadata_falls_back_to_the_mcap_files(tmp_path: Path) -> None:
    u, y = plant_series(n=4)
    bag_dir = write_plant_bag(tmp_path / "b", u, y)
    text = (bag_dir / "metadata.yaml").read_text()
    (bag_dir / "metadata.yaml").write_text(text[: len(text) // 2] + "\n  - [unclosed")
    got_u, _, report = read_plant_series(bag_dir)
    assert np.array_equal(got_u.values, u.values)
    assert any("metadata.yaml" in e for e in report.errors) and not report.truncated


_names = st.lists(st.text(max_size=6), max_size=5)
_floats = st.lists(st.floats(allow_nan=False), max_size=4)


@settings(max_examples=60, deadline=None)
@given(names=_names, position=_floats, velocity=_floats, effort=_floats, frame=st.text(max_size=5))
def test_fast_joint_state_codec_matches_generic_encoders(
    names: list[str], position: list[float], velocity: list[float], effort: list[float], frame: str
) -> None:
    from mcap_ros2._dynamic import serialize_dynamic

    from gt_twin.bagio.joint_state_cdr import decode_joint_state, encode_joint_state

    sec, nanosec = 1_700_000_123, 456_789
    ours = encode_joint_state(sec, nanosec, names, position, velocity, effort, frame_id=frame)
    generic = serialize_dynamic(JOINT_STATE, msgdefs.full_definition(JOINT_STATE))[JOINT_STATE]
    header = {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}
    msg = {"header": header, "name": names, "position": position, "velocity": velocity,
           "effort": effort}  # fmt: skip
    assert ours == bytes(generic(msg))
    ts = jazzy_typestore()
    theirs = ts.deserialize_cdr(ours, JOINT_STATE)
    assert bytes(ts.serialize_cdr(theirs, JOINT_STATE)) == ours
    back = decode_joint_state(ours)
    assert back["header"] == header and back["name"] == names
    assert back["position"].tolist() == position and back["effort"].tolist() == effort
    assert back["velocity"].tolist() == velocity
    with pytest.raises(ValueError):
        decode_joint_state(ours[: max(len(ours) - 9, 4)])


def test_unchunked_mcap_cut_mid_message(tmp_path: Path) -> None:
    """``ros2 bag record --storage-preset-profile fastwrite`` writes messages unchunked."""
    from mcap.writer import Writer

    from gt_twin.bagio.joint_state_cdr import encode_joint_state

    path = tmp_path / "fastwrite.mcap"
    with path.open("wb") as handle:
        writer = Writer(handle, use_chunking=False)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(
            JOINT_STATE, "ros2msg", msgdefs.full_definition(JOINT_STATE).encode()
        )
        channel = writer.register_channel("/unit1/plant/measurements", "cdr", schema)
        for i in range(20):
            data = encode_joint_state(100 + i, 0, ["T7"], [800.0 + i])
            writer.add_message(channel, (100 + i) * 10**9, data, (100 + i) * 10**9)
        writer.finish()
    data = path.read_bytes()
    full = [m.msg.position[0] for m in open_bag(path).iter_messages()]
    assert full == [800.0 + i for i in range(20)]
    for cut in range(len(data) // 2, len(data) - 1, 7):
        path.write_bytes(data[:cut])
        bag = open_bag(path)
        got = [m.msg.position[0] for m in bag.iter_messages()]
        assert got == full[: len(got)] and bag.report.truncated and bag.report.errors == []
    _, meas, _ = read_plant_series(path, namespace="unit1")
    assert meas.column("T7").tolist() == full[: len(meas)] and meas.missing["T3"] == len(meas)


def test_message_compressed_bag(tmp_path: Path) -> None:
    """`ros2 bag record --compression-mode message`: every message a zstd frame (by rosbags)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    from gt_twin.bagio.joint_state_cdr import encode_joint_state

    inputs, meas = plant_series(n=12)
    path = tmp_path / "compressed"
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        typestore = jazzy_typestore()
        for rel, series in (("plant/inputs", inputs), ("plant/measurements", meas)):
            conn = writer.add_connection(f"/unit1/{rel}", JOINT_STATE, typestore=typestore)
            for stamp, row in zip(series.stamps_ns, series.values, strict=True):
                sec, nanosec = divmod(int(stamp), 10**9)
                writer.write(conn, int(stamp), encode_joint_state(sec, nanosec, series.names, row))
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["compression_mode"] == "message" and info["compression_format"] == "zstd"
    for _ in range(2):  # with metadata.yaml, then without (the zstd frames are recognised)
        got_u, got_y, report = read_plant_series(path)
        assert report.undecodable == 0 and report.errors == [] and not report.truncated
        assert report.message_compressed == 24 and report.messages_read == 24
        assert np.array_equal(got_u.values, inputs.values)
        assert np.array_equal(got_y.stamps_ns, meas.stamps_ns)
        (path / "metadata.yaml").unlink(missing_ok=True)


def test_corrupt_compressed_message_is_counted(tmp_path: Path) -> None:
    import zstandard

    from gt_twin.bagio.joint_state_cdr import encode_joint_state

    good = zstandard.ZstdCompressor().compress(encode_joint_state(1, 0, ["T0"], [300.0]))
    bad = good[:6] + bytes(len(good) - 6)  # a zstd frame header, then zeros
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic("plant/inputs", JOINT_STATE)
        bag.write_raw("plant/inputs", good, 10)
        bag.write_raw("plant/inputs", bad, 20)
    reader = open_bag(tmp_path / "b")
    got = [(m.log_time_ns, list(m.msg.position)) for m in reader.iter_messages()]
    assert got == [(10, [300.0])]
    assert reader.report.undecodable == 1 and "cannot be decoded" in reader.report.errors[0]
