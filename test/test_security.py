"""Who may change the twin (docs/security.md): signed calibration records, the production
profile (factor_source signed_records), the publisher watch and the SROS2 policy.

The ROS tests run the real nodes over DDS in their own domain (localhost discovery): a
twin under the production profile refuses a record signed by another key, a tampered
record, a record of another unit, an old record replayed and a correction.* parameter
write, each with its reason on /diagnostics, and applies a correctly signed record; the
calibrator signs its record and hands it to the twin (push:=record) end to end; the
endpoints the twin, calibrator and recorder nodes open are all allowed by sros2/policy.xml.
"""

from __future__ import annotations

import copy
import datetime as dt
import json
import os
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from gt_twin.calibration.calibrate import write_record
from gt_twin.model.correction import FACTOR_NAMES, CorrectionFactors
from gt_twin.security import publishers as pubw
from gt_twin.security import signing as sec
from gt_twin.security import sros2
from gt_twin.twin.monitoring import ERROR, OK, WARN

REPO = Path(__file__).resolve().parents[1]
POLICY = REPO / "sros2" / "policy.xml"
TRUTH = CorrectionFactors(Com_W=0.985, Com_eta=0.992, Gt_eta=1.004)


def _now_iso(offset_s: float = 0.0) -> str:
    t = dt.datetime.now(dt.timezone.utc) + dt.timedelta(seconds=offset_s)
    return t.isoformat(timespec="seconds")


def _record(unit: str = "unit1", factors: CorrectionFactors = TRUTH, offset_s: float = 0.0,
            engine: str | None = None) -> dict:
    ident = sec.identity(unit)
    if engine is not None:
        ident["engine"] = engine
    return {"factors": factors.as_dict(), "mode": "grid", "objective": {"fit": 1e-4},
            "identity": ident, "created": _now_iso(offset_s)}


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    good = sec.generate_keypair(d, "calibrator")
    other = sec.generate_keypair(d, "other")
    return {"key": sec.load_private_key(good[0]), "key_path": good[0], "pub": good[2],
            "other": sec.load_private_key(other[0])}


# ---------------------------------------------------------------------- ROS-free
def test_keygen_cli_writes_0600_key_and_never_overwrites(tmp_path, capsys):
    from gt_twin.cli import main

    assert main(["keygen", "--out", str(tmp_path / "k"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    key, pub = Path(out["private_key"]), Path(out["public_key_file"])
    assert key.stat().st_mode & 0o777 == 0o600 and pub.stat().st_mode & 0o777 == 0o644
    assert pub.read_text().strip() == out["public_key"]
    assert sec.key_id(sec.parse_public_key(out["public_key"])) == out["key_id"]
    before = key.read_bytes()
    assert main(["keygen", "--out", str(tmp_path / "k"), "--json"]) == 2
    err = json.loads(capsys.readouterr().out)["error"]
    assert "exists; not overwritten" in err and key.read_bytes() == before


def test_calibrate_sign_writes_a_record_the_twin_policy_accepts(tmp_path, keys, capsys):
    from gt_twin.cli import main

    rec = tmp_path / "rec.yaml"
    assert main(["calibrate", "--record", str(rec), "--sign", str(keys["key_path"]),
                 "--json"]) == 2  # no --unit: usage error before any fitting
    assert "--sign needs --unit" in json.loads(capsys.readouterr().out)["error"]
    assert main(["calibrate", "--point", "table7-synthetic", "--runs", "1", "--iters", "2",
                 "--pop", "6", "--no-polish", "--record", str(rec), "--sign",
                 str(keys["key_path"]), "--unit", "unit1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    data = sec.read_record(rec)
    policy = sec.RecordPolicy(sec.parse_public_key(keys["pub"]), "unit1",
                              sec.engine_identity())
    factors, _, kid = sec.verified_calibration(data, policy, str(rec))
    assert kid == out["signature_key_id"] and factors.as_dict() == out["factors"]
    with pytest.raises(sec.RecordRefusedError, match="for unit 'unit1'"):
        sec.RecordPolicy(policy.public_key, "unit3", policy.engine).check(data)


def test_private_key_readable_by_others_is_refused_with_one_line(tmp_path):
    key, _, _ = sec.generate_keypair(tmp_path)
    os.chmod(key, 0o644)
    with pytest.raises(sec.ConfigError) as exc:
        sec.load_private_key(key)
    assert "mode 0644" in str(exc.value) and "chmod 600" in str(exc.value)
    assert "\n" not in str(exc.value)
    with pytest.raises(sec.ConfigError, match="not an unencrypted PEM"):
        (tmp_path / "junk.key").write_text("junk")
        os.chmod(tmp_path / "junk.key", 0o600)
        sec.load_private_key(tmp_path / "junk.key")


def test_signature_survives_the_record_file_and_catches_every_change(tmp_path, keys):
    pub = sec.parse_public_key(keys["pub"])
    signed = sec.sign_record(_record(), keys["key"])
    path = write_record(tmp_path / "rec.yaml", signed)  # the calibrator's writer
    assert sec.verify_signature(sec.read_record(path), pub) == signed["signature"]["key_id"]
    # layout, key order and comments do not count: the canonical form is the data
    data = sec.read_record(path)
    (tmp_path / "sorted.yaml").write_text("# a comment\n" + yaml.safe_dump(data,
                                                                          sort_keys=True))
    sec.verify_signature(sec.read_record(tmp_path / "sorted.yaml"), pub)
    # any change of the signed content is caught
    for change in (lambda d: d["factors"].update(Com_W=d["factors"]["Com_W"] + 1e-12),
                   lambda d: d["identity"].update(unit_id="unit2"),
                   lambda d: d.update(extra=1),
                   lambda d: d.pop("objective")):
        tampered = copy.deepcopy(data)
        change(tampered)
        with pytest.raises(sec.RecordRefusedError, match="signature invalid"):
            sec.verify_signature(tampered, pub)
    with pytest.raises(sec.RecordRefusedError, match="signed by another key"):
        sec.verify_signature(sec.sign_record(_record(), keys["other"]), pub)
    with pytest.raises(sec.RecordRefusedError, match="not signed"):
        sec.verify_signature(_record(), pub)


def test_record_policy_identity_replay_and_the_lab_profile(keys):
    policy = sec.RecordPolicy(sec.parse_public_key(keys["pub"]), "unit1",
                              sec.engine_identity())
    assert policy.check(sec.sign_record(_record(), keys["key"]))
    with pytest.raises(sec.RecordRefusedError, match="for unit 'unit2'"):
        policy.check(sec.sign_record(_record("unit2"), keys["key"]))
    with pytest.raises(sec.RecordRefusedError, match="another engine_config"):
        policy.check(sec.sign_record(_record(engine="sha256:0000000000000000"), keys["key"]))
    policy.accepted(_record())
    with pytest.raises(sec.RecordRefusedError, match="replay"):
        policy.check(sec.sign_record(_record(offset_s=-3600.0), keys["key"]))
    # the lab profile without a key: an old unsigned record (no identity) still applies
    old = {"factors": TRUTH.as_dict(), "objective": {"fit": 1e-4}, "time_utc": _now_iso()}
    factors, info, kid = sec.verified_calibration(old, sec.RecordPolicy(), "old.yaml")
    assert factors == TRUTH and kid == "" and info.source == "old.yaml"


def test_publisher_watch_levels():
    w = pubw.PublisherWatch(["/u/plant/inputs"], allowed=["/u/plant_bridge"], hold_s=10.0)
    w.update("/u/plant/inputs", ["/u/plant_bridge"], 0.0)
    assert w.status(0.0)[0] == OK
    w.update("/u/plant/inputs", [], 1.0)  # the bridge restarts under its name: no change
    w.update("/u/plant/inputs", ["/u/plant_bridge"], 2.0)
    assert w.status(2.0)[0] == OK
    w.update("/u/plant/inputs", ["/u/plant_bridge", "/u/intruder"], 3.0)
    level, problems, values = w.status(3.0)
    assert level == ERROR and any("/u/intruder not in allowed_publishers" in p
                                  for p in problems)
    assert any("2 publishers" in p for p in problems) and values[
        "publisher_changes /u/plant/inputs"] == "1"
    open_ = pubw.PublisherWatch(["/u/plant/inputs"], hold_s=10.0)
    open_.update("/u/plant/inputs", ["/u/a"], 0.0)
    open_.update("/u/plant/inputs", ["/u/b"], 1.0)
    assert open_.status(5.0)[0] == WARN and open_.status(11.5)[0] == OK


def test_sros2_policy_structure_and_who_may_write():
    """Structure of the SROS2 policy schema 0.2.0 (no XSD validator in this venv: neither
    lxml nor xmlschema; gt_twin.security.sros2 checks the schema's structure)."""
    assert sros2.policy_problems(POLICY) == []
    rules = sros2.allowed(POLICY)
    plant_writers = {k for k, r in rules.items()
                     if sros2.permits(r.get("publish", set()), "/unit1/plant/inputs")}
    assert plant_writers == {("/unit1", "plant_bridge")}
    setters = {k for k, r in rules.items() if sros2.permits(
        r.get("request", set()), "/unit1/twin_node/set_parameters_atomically")}
    assert setters == {("/unit1", "calibrator_node")}
    # the check can fail: broken copies are reported
    root = ET.parse(POLICY).getroot()
    for breaks, expect in ((lambda r: r.attrib.pop("version"), "missing attribute"),
                           (lambda r: r.find(".//topics").set("publish", "YES"),
                            "expected ALLOW or DENY"),
                           (lambda r: r.find(".//profile").append(ET.Element("params")),
                            "unknown element"),
                           (lambda r: r.find(".//enclave").attrib.pop("path"),
                            "missing attribute 'path'")):
        bad = copy.deepcopy(root)
        breaks(bad)
        problems = sros2.policy_problems_of(bad)
        assert any(expect in p for p in problems), problems


def test_sros2_policy_against_the_installed_schema():
    """Where sros2 and lxml are installed (a ROS 2 Jazzy install), the real XSD."""
    sros2_pkg = pytest.importorskip("sros2.policy", reason="sros2 not installed here")
    etree = pytest.importorskip("lxml.etree", reason="lxml not installed here")
    schema = etree.XMLSchema(etree.parse(sros2_pkg.get_policy_schema("policy.xsd")))
    schema.assertValid(etree.parse(str(POLICY)))


# ---------------------------------------------------------------------- over DDS
rclpy = pytest.importorskip("rclpy")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParametersAtomically  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from gt_twin.calibration.runtime import CalibrationOutcome  # noqa: E402
from gt_twin.nodes.calibrator_node import LATCHED, CalibratorNode  # noqa: E402
from gt_twin.nodes.recorder_node import RecorderNode  # noqa: E402
from gt_twin.nodes.twin_node import LATCHED_QOS, OUTPUT_QOS, PLANT_QOS, TwinNode  # noqa: E402

NS = "/unit1"
SECURITY = f"{NS}/twin_node: security"


class Ros:
    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.nodes: list = []

    def add(self, node):
        self.nodes.append(node)
        self.ex.add_node(node)
        return node

    def spin_until(self, pred, timeout: float, what: str):
        end = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < end, f"timed out ({timeout:g} s) waiting for {what}"
            self.ex.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        for n in self.nodes:
            if isinstance(n, CalibratorNode):
                n.wait_idle(30.0)
        self.ex.shutdown()
        for n in self.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def ros():
    r = Ros(60 + (os.getpid() * 7 + int(time.monotonic() * 10)) % 40)
    yield r
    r.close()


def _production_twin(ros: Ros, pub: str, **extra):
    over = {"factor_source": "signed_records", "trusted_public_key": pub,
            "diagnostics_period": 0.1, "settle_time": 0.0,
            "allowed_publishers": [f"{NS}/plant_bridge"], **extra}
    return ros.add(TwinNode(context=ros.ctx, namespace=NS, parameter_overrides=[
        Parameter(k, value=v) for k, v in over.items()]))


def _string(name: str, text: str) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                        string_value=text))


def test_production_twin_refuses_wrong_writers_and_applies_a_signed_record(ros, keys):
    twin = _production_twin(ros, keys["pub"])
    tester = ros.add(rclpy.create_node("plant_bridge", context=ros.ctx, namespace=NS))
    diag: list[DiagnosticArray] = []
    corr: list[JointState] = []
    tester.create_subscription(DiagnosticArray, "/diagnostics", diag.append, OUTPUT_QOS)
    tester.create_subscription(JointState, "twin/correction", corr.append, LATCHED_QOS)
    tester.create_publisher(JointState, "plant/inputs", PLANT_QOS)
    client = tester.create_client(SetParametersAtomically, "twin_node/set_parameters_atomically")
    ros.spin_until(client.service_is_ready, 30.0, "the twin's parameter service")

    def security() -> DiagnosticStatus | None:
        for arr in reversed(diag):
            for st in arr.status:
                if st.name == SECURITY:
                    return st
        return None

    def set_(params) -> tuple[bool, str]:
        fut = client.call_async(SetParametersAtomically.Request(parameters=params))
        ros.spin_until(fut.done, 30.0, "set_parameters_atomically")
        return fut.result().result.successful, fut.result().result.reason

    def refused_on_diagnostics(reason: str) -> None:
        n = len(diag)
        ros.spin_until(lambda: len(diag) > n + 1 and security() is not None, 10.0,
                       "/diagnostics")
        st = security()
        kv = {k.key: k.value for k in st.values}
        assert st.level == bytes([ERROR]) and kv["last_refusal"] == reason, (st, reason)
        assert reason in st.message

    ros.spin_until(lambda: security() is not None, 30.0, "the security status")
    assert security().level == bytes([OK]), security()
    text = {  # name -> the record's YAML as the calibrator sends it
        "other_key": yaml.safe_dump(sec.sign_record(_record(), keys["other"])),
        "other_unit": yaml.safe_dump(sec.sign_record(_record("unit2"), keys["key"])),
        "good": yaml.safe_dump(sec.sign_record(_record(), keys["key"])),
        "old": yaml.safe_dump(sec.sign_record(_record(offset_s=-600.0), keys["key"])),
    }
    tampered = sec.sign_record(_record(), keys["key"])
    tampered["factors"]["Com_W"] = 0.97
    text["tampered"] = yaml.safe_dump(tampered)
    expect = {"other_key": "signed by another key", "tampered": "signature invalid",
              "other_unit": "record is for unit 'unit2', this twin is unit 'unit1'"}
    for name in ("other_key", "tampered", "other_unit"):
        ok, reason = set_([_string("calibration_record", text[name])])
        assert not ok and expect[name] in reason, (name, reason)
        refused_on_diagnostics(reason)
        assert twin.runtime.factors == CorrectionFactors()
    ok, reason = set_([ParameterMsg(name="correction.Com_W", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=0.99))])
    assert not ok and "factor_source is signed_records" in reason, reason
    refused_on_diagnostics(reason)
    assert twin.get_parameter("correction.Com_W").value == 1.0

    n_corr = len(corr)
    ok, reason = set_([_string("calibration_record", text["good"])])
    assert ok, reason
    ros.spin_until(lambda: len(corr) > n_corr, 10.0, "twin/correction")
    assert dict(zip(corr[-1].name, corr[-1].position, strict=True)) == TRUTH.as_dict()
    assert twin.runtime.factors == TRUTH
    assert {f: twin.get_parameter(f"correction.{f}").value for f in FACTOR_NAMES} == \
        TRUTH.as_dict()
    kv = {}
    ros.spin_until(lambda: kv.update({k.key: k.value for k in security().values}) or
                   kv.get("records_applied") == "1", 10.0, "records_applied 1")
    assert kv["trusted_key_id"] == sec.key_id(sec.parse_public_key(keys["pub"]))
    # the record in use cannot be rolled back by replaying an older signed one
    ok, reason = set_([_string("calibration_record", text["old"])])
    assert not ok and "replay" in reason and twin.runtime.factors == TRUTH

    # a second source on plant/inputs, not in allowed_publishers: ERROR
    intruder = ros.add(rclpy.create_node("intruder", context=ros.ctx, namespace=NS))
    intruder.create_publisher(JointState, "plant/inputs", PLANT_QOS)

    def intruder_seen() -> bool:
        st = security()
        return st is not None and f"{NS}/intruder not in allowed_publishers" in st.message

    ros.spin_until(intruder_seen, 20.0, "the intruder on /diagnostics")
    st = security()
    assert st.level == bytes([ERROR]) and "2 publishers" in st.message
    print(f"\nsecurity status: {st.message}")


def test_production_twin_refuses_an_unsigned_calibration_file(ros, keys, tmp_path):
    path = write_record(tmp_path / "rec.yaml", _record())
    with pytest.raises(SystemExit, match="calibration_file: record is not signed"):
        _production_twin(ros, keys["pub"], calibration_file=str(path))
    with pytest.raises(SystemExit, match="correction.. parameters may not be set"):
        _production_twin(ros, keys["pub"], **{"correction.Com_W": 0.99})


class _Canned:
    """A calibrator runtime returning an accepted outcome at once (no bags, no optimizer)."""

    def __init__(self, config) -> None:
        self.config, self.engine = config, None

    def run_once(self, current, **kw) -> CalibrationOutcome:
        return CalibrationOutcome(True, "accepted", "held-out error 1e-2 -> 1e-4", TRUTH,
                                  1e-2, 1e-4, 9, 3, 12, record={
                                      "factors": TRUTH.as_dict(), "mode": "grid",
                                      "created": _now_iso()})


def test_signed_calibration_loop_over_dds_and_endpoints_in_the_policy(ros, keys, tmp_path):
    twin = _production_twin(ros, keys["pub"])
    cal = _calibrator(ros, tmp_path, signing_key=str(keys["key_path"]))
    rec = ros.add(RecorderNode(context=ros.ctx, namespace=NS, parameter_overrides=[
        Parameter("out_dir", value=str(tmp_path / "bags"))]))
    tester = ros.add(rclpy.create_node("operator", context=ros.ctx, namespace=NS))
    status: list[DiagnosticStatus] = []
    tester.create_subscription(DiagnosticStatus, "calibrator/status", status.append, LATCHED)
    trigger = tester.create_client(Trigger, "calibrator_node/recalibrate")
    ros.spin_until(trigger.service_is_ready, 30.0, "~/recalibrate")
    fut = trigger.call_async(Trigger.Request())
    ros.spin_until(fut.done, 30.0, "the trigger reply")
    assert fut.result().success

    def result() -> dict:
        return {k.key: k.value for k in status[-1].values} if status else {}

    ros.spin_until(lambda: result().get("run") == "1", 60.0, "calibrator/status of run 1")
    kv = result()
    assert kv["result"] == "accepted" and kv["verified"] == "True", kv
    assert "signed record applied" in kv["reason"]
    assert twin.runtime.factors == TRUTH
    on_disk = sec.read_record(tmp_path / "rec.yaml")
    policy = sec.RecordPolicy(sec.parse_public_key(keys["pub"]), "unit1",
                              sec.engine_identity())
    assert sec.verified_calibration(on_disk, policy, "rec.yaml")[0] == TRUTH
    assert on_disk["applied"]["pushed_as"] == "calibration_record"

    # every endpoint the three nodes opened is allowed by the policy
    rules = sros2.allowed(POLICY)
    ros.spin_until(lambda: tester.get_client_names_and_types_by_node(
        "calibrator_node", NS), 10.0, "the graph")
    missing = []
    for node in (twin, cal, rec):
        name, r = node.get_name(), rules[(NS, node.get_name())]
        for rule, query in (("publish", tester.get_publisher_names_and_types_by_node),
                            ("subscribe", tester.get_subscriber_names_and_types_by_node),
                            ("reply", tester.get_service_names_and_types_by_node),
                            ("request", tester.get_client_names_and_types_by_node)):
            for topic, _ in query(name, NS):
                if not sros2.permits(r.get(rule, set()), topic):
                    missing.append(f"{name} {rule} {topic}")
    assert not missing, f"endpoints not in {POLICY.name}: {missing}"


def _calibrator(ros: Ros, tmp_path: Path, **over):
    params = {"push": "record", "period": 0.0, "record_path": str(tmp_path / "rec.yaml"),
              "bag_path": str(tmp_path), "service_timeout": 20.0, "verify_timeout": 20.0,
              **over}
    return ros.add(CalibratorNode(context=ros.ctx, namespace=NS, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()],
        runtime_factory=lambda cfg, eng: _Canned(cfg)))


def test_calibrator_refused_by_the_twin_writes_nothing(ros, keys, tmp_path):
    """A record for another unit: the twin's reason reaches calibrator/status, no file."""
    twin = _production_twin(ros, keys["pub"])
    _calibrator(ros, tmp_path, signing_key=str(keys["key_path"]), unit_id="unit2")
    tester = ros.add(rclpy.create_node("operator", context=ros.ctx, namespace=NS))
    status: list[DiagnosticStatus] = []
    tester.create_subscription(DiagnosticStatus, "calibrator/status", status.append, LATCHED)
    trigger = tester.create_client(Trigger, "calibrator_node/recalibrate")
    ros.spin_until(trigger.service_is_ready, 30.0, "~/recalibrate")
    fut = trigger.call_async(Trigger.Request())
    ros.spin_until(fut.done, 30.0, "the trigger reply")
    ros.spin_until(lambda: status and {k.key: k.value for k in status[-1].values}.get(
        "run") == "1", 60.0, "calibrator/status of run 1")
    kv = {k.key: k.value for k in status[-1].values}
    assert kv["result"] == "push_failed" and status[-1].level == bytes([ERROR])
    assert "record is for unit 'unit2', this twin is unit 'unit1'" in kv["reason"], kv
    assert not (tmp_path / "rec.yaml").exists() and twin.runtime.factors == CorrectionFactors()


def test_calibrator_refuses_a_signing_key_others_can_read(ros, tmp_path):
    key, _, _ = sec.generate_keypair(tmp_path / "k")
    os.chmod(key, 0o640)
    with pytest.raises(sec.ConfigError, match="mode 0640 lets group or others read it"):
        _calibrator(ros, tmp_path, signing_key=str(key))
