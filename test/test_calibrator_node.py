"""calibrator_node over DDS with rclpy directly: a fresh Context and ROS_DOMAIN_ID per test,
spinning with deadlines; runs are observed through services, parameters and /diagnostics.

The end-to-end test uses the real twin_node and the real runtime on bags made from the
model (test_calibrator_runtime); a gate holds the run at its start so that "busy" is
observed deterministically, then the heavy work runs while the test keeps calling the
node's service. The other tests inject a fake runtime (no optimizer) to stay fast.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from test_calibrator_runtime import TINY, TRUTH, bag_folder, shared_engine  # noqa: E402

from gt_twin.bagio import ReadReport  # noqa: E402
from gt_twin.calibration.runtime import CalibrationOutcome, CalibratorRuntime  # noqa: E402
from gt_twin.model.correction import FACTOR_NAMES, CorrectionFactors  # noqa: E402
from gt_twin.nodes.calibrator_node import CalibratorNode  # noqa: E402
from gt_twin.twin.monitoring import ERROR, OK  # noqa: E402

try:
    from gt_twin.nodes.twin_node import TwinNode
except ImportError:  # the twin node is not there yet: a stand-in with the same parameters
    TwinNode = None

_DOMAINS = itertools.count((os.getpid() * 7) % 90)


class Ros:
    """One test's ROS world: context, executor, a helper node, /diagnostics collected."""

    def __init__(self) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=120 + next(_DOMAINS) % 90)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.helper = rclpy.create_node("calibrator_test", context=self.ctx)
        self.diagnostics: list[dict[str, str]] = []  # the "<node>: calibration" statuses
        self.diagnoses: list[dict[str, str]] = []  # the "<node>: diagnosis" statuses
        self.helper.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.executor.add_node(self.helper)
        self.nodes: list[Node] = []

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if "calibrator_node" in s.name:
                d = {kv.key: kv.value for kv in s.values}
                d.update(_level=str(s.level[0]), _message=s.message)
                (self.diagnoses if s.name.endswith(": diagnosis")
                 else self.diagnostics).append(d)

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, pred: Callable[[], bool], timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def call(self, client, request, timeout: float = 10.0):
        assert self.spin_until(client.service_is_ready, timeout), "service not found"
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout), "no response"
        return future.result()

    def diag(self, pred: Callable[[dict[str, str]], bool], timeout: float = 30.0) -> dict:
        found: list[dict] = []

        def check() -> bool:
            found[:] = [d for d in self.diagnostics if pred(d)]
            return bool(found)

        assert self.spin_until(check, timeout), (
            f"no matching /diagnostics; last: {self.diagnostics[-1:]}")
        return found[-1]

    def close(self) -> None:
        for node in self.nodes:
            if isinstance(node, CalibratorNode):
                node.wait_idle(60.0)
        for node in self.nodes + [self.helper]:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def ros():
    world = Ros()
    yield world
    world.close()


class StandInTwin(Node):
    """Declares correction.<factor>; optionally refuses changes of some of them."""

    def __init__(self, refuse: tuple[str, ...] = (), **kw) -> None:
        super().__init__("twin_node", **kw)
        for name, value in CorrectionFactors().as_dict().items():
            self.declare_parameter(f"correction.{name}", value)
        self.refuse = refuse
        self.add_on_set_parameters_callback(self._check)

    def _check(self, params) -> SetParametersResult:
        for p in params:
            if p.name.removeprefix("correction.") in self.refuse:
                return SetParametersResult(successful=False, reason="read-only in this test")
        return SetParametersResult(successful=True)


def twin_factors(twin: Node) -> CorrectionFactors:
    return CorrectionFactors(**{f: twin.get_parameter(f"correction.{f}").value
                                for f in FACTOR_NAMES})


def overrides(tmp_path: Path, **kw) -> list[Parameter]:
    values = {"bag_path": str(tmp_path / "bags"), "record_path": str(tmp_path / "rec.yaml"),
              "period": 0.0, "diagnostics_period": 0.1, "service_timeout": 10.0, **kw}
    return [Parameter(k, value=v) for k, v in values.items()]


class GatedRuntime:
    """A real runtime whose run waits for ``gate`` first (so "busy" is deterministic)."""

    def __init__(self, inner: CalibratorRuntime, gate: threading.Event) -> None:
        self.inner, self.gate = inner, gate
        self.config = inner.config
        self.engine = inner.engine

    def run_once(self, current, **kw) -> CalibrationOutcome:
        assert self.gate.wait(60.0)
        return self.inner.run_once(current, **kw)

    def write_record(self, outcome, extra=None):
        return self.inner.write_record(outcome, extra)


class FakeRuntime:
    """Returns a canned outcome at once; records what it was asked."""

    calls: list[CorrectionFactors] = []

    def __init__(self, outcome: CalibrationOutcome, config) -> None:
        self.outcome, self.config, self.engine = outcome, config, None

    def run_once(self, current, **kw) -> CalibrationOutcome:
        FakeRuntime.calls.append(current)
        return self.outcome

    def write_record(self, outcome, extra=None):
        return CalibratorRuntime(self.config).write_record(outcome, extra)


def fake_factory(outcome: CalibrationOutcome):
    FakeRuntime.calls = []
    return lambda cfg, engine: FakeRuntime(outcome, cfg)


# ---------------------------------------------------------------------- tests


def test_recalibrate_runs_off_the_executor_and_updates_the_twin(ros, tmp_path):
    bag_folder(tmp_path / "bags")
    gate = threading.Event()
    twin = ros.add(TwinNode(context=ros.ctx) if TwinNode else StandInTwin(context=ros.ctx))
    before = twin_factors(twin)
    cal = ros.add(CalibratorNode(
        context=ros.ctx, parameter_overrides=overrides(tmp_path, **TINY),
        runtime_factory=lambda cfg, eng: GatedRuntime(CalibratorRuntime(cfg, shared_engine()),
                                                      gate)))
    trigger = ros.helper.create_client(Trigger, "/calibrator_node/recalibrate")

    first = ros.call(trigger, Trigger.Request())
    assert first.success and "started" in first.message
    second = ros.call(trigger, Trigger.Request())  # the run is held at the gate
    assert not second.success and second.message.startswith("busy")
    ros.diag(lambda d: d["state"] == "running")

    gate.set()  # now the real work runs on the worker thread
    params = ros.helper.create_client(GetParameters, "/calibrator_node/get_parameters")
    latencies = []
    while cal.busy:  # the node's services keep answering while the optimizer runs
        t0 = time.perf_counter()
        resp = ros.call(params, GetParameters.Request(names=["optimizer"]), timeout=30.0)
        if cal.busy:
            latencies.append(time.perf_counter() - t0)
        assert resp.values[0].string_value == "midbo"
    assert latencies, "no service call was answered during the run"
    median = sorted(latencies)[len(latencies) // 2]
    print(f"\nget_parameters answered {len(latencies)} times during the run, max latency "
          f"{max(latencies) * 1e3:.1f} ms, median {median * 1e3:.1f} ms")

    done = ros.diag(lambda d: d["state"] == "idle" and d["result"] != "none", timeout=60.0)
    assert done["result"] == "accepted", done
    assert done["applied"] == "True" and int(done["_level"]) == OK
    assert done["verified"] == "True" and "verified on twin/correction" in done["reason"]
    assert float(done["heldout_new"]) < float(done["heldout_current"])
    assert done["calibration_age_s"] != "unknown"
    # the twin runs the new factors, and the record says so
    record = Path(done["record_path"])
    assert record == tmp_path / "rec.yaml"
    assert ros.spin_until(lambda: twin_factors(twin) != before)
    assert twin_factors(twin) == CorrectionFactors.load(record)
    assert "target_node: twin_node" in record.read_text()


def test_unreachable_target_gives_error_and_no_run(ros, tmp_path):
    cal = ros.add(CalibratorNode(
        context=ros.ctx,
        parameter_overrides=overrides(tmp_path, target_node="/nowhere/twin_node",
                                      service_timeout=0.3),
        runtime_factory=fake_factory(None)))
    trigger = ros.helper.create_client(Trigger, "/calibrator_node/recalibrate")
    assert ros.call(trigger, Trigger.Request()).success
    d = ros.diag(lambda d: d["result"] == "target_unavailable")
    assert int(d["_level"]) == ERROR and "/nowhere/twin_node" in d["reason"]
    assert FakeRuntime.calls == []  # no optimizer run without a twin to update
    assert cal.wait_idle(10.0)
    assert not (tmp_path / "rec.yaml").exists()


def test_twin_refusing_factors_rolls_back_and_writes_no_record(ros, tmp_path):
    accepted = CalibrationOutcome(True, "accepted", "held-out error 1e-2 -> 1e-4", TRUTH,
                                  1e-2, 1e-4, 9, 3, 12, record={"factors": TRUTH.as_dict()})
    twin = ros.add(StandInTwin(refuse=("Com_pi",), context=ros.ctx))
    ros.add(CalibratorNode(context=ros.ctx, parameter_overrides=overrides(tmp_path),
                           runtime_factory=fake_factory(accepted)))
    trigger = ros.helper.create_client(Trigger, "/calibrator_node/recalibrate")
    assert ros.call(trigger, Trigger.Request()).success
    d = ros.diag(lambda d: d["result"] == "push_failed")
    assert int(d["_level"]) == ERROR and "read-only in this test" in d["reason"]
    assert "nothing changed (atomic set)" in d["reason"]
    assert FakeRuntime.calls == [CorrectionFactors()]  # current factors read from the twin
    assert twin_factors(twin) == CorrectionFactors()  # the partial update was undone
    assert not (tmp_path / "rec.yaml").exists()


def test_timer_starts_runs_and_rejections_keep_the_twin(ros, tmp_path):
    lost = ReadReport(truncated=True, truncated_files=["rec_1_0.mcap: ..."], bytes_unread=99)
    kept = CalibrationOutcome(False, "not_better", "held-out error not better", TRUTH,
                              1e-3, 2e-3, 9, 3, 12, read_report=lost)
    twin = ros.add(StandInTwin(context=ros.ctx))
    ros.add(CalibratorNode(context=ros.ctx, parameter_overrides=overrides(tmp_path,
                                                                          period=0.2),
                           runtime_factory=fake_factory(kept)))
    d = ros.diag(lambda d: d["trigger"] == "timer" and d["result"] == "not_better")
    assert int(d["_level"]) == OK and d["heldout_new"] == "2.0000e-03"
    assert d["data_lost"] == "1 truncated file(s), 99 bytes unread"
    assert twin_factors(twin) == CorrectionFactors()
    assert not (tmp_path / "rec.yaml").exists()


def test_parameters_are_validated(ros, tmp_path):
    cal = ros.add(CalibratorNode(context=ros.ctx, parameter_overrides=overrides(tmp_path)))
    bad = cal.set_parameters([Parameter("optimizer", value="pso")])[0]
    assert not bad.successful and "optimizer" in bad.reason
    assert not cal.set_parameters([Parameter("holdout", value=0.9)])[0].successful
    assert cal.set_parameters([Parameter("optimizer", value="de")])[0].successful
    assert cal.get_parameter("optimizer").value == "de"
    assert cal.get_parameter("mode").value == "grid" and cal._config().mode == "grid"
    assert cal.set_parameters([Parameter("mode", value="island")])[0].successful
    assert cal._config().mode == "island"
    assert not cal.set_parameters([Parameter("mode", value="speed")])[0].successful
    with pytest.raises(Exception, match="optimizer"):
        CalibratorNode("bad_calibrator", context=ros.ctx,
                       parameter_overrides=[Parameter("optimizer", value="pso")])
    with pytest.raises(Exception, match="mode"):
        CalibratorNode("bad_mode_calibrator", context=ros.ctx,
                       parameter_overrides=[Parameter("mode", value="speed")])


def test_params_file_loads_and_matches_the_defaults(ros, tmp_path):
    import yaml

    from gt_twin.calibration.runtime import CalibratorConfig
    from gt_twin.nodes.calibrator_node import PARAMETERS

    path = Path(__file__).resolve().parents[1] / "config" / "calibrator.yaml"
    flat: dict = {}
    for key, value in yaml.safe_load(path.read_text())["/**"]["ros__parameters"].items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    assert flat == {name: spec[0] for name, spec in PARAMETERS.items()}
    default = ros.add(CalibratorNode(context=ros.ctx))
    assert default._config() == CalibratorConfig()  # node defaults = runtime defaults
    edited = tmp_path / "calibrator.yaml"  # the file really is read: change two values
    edited.write_text(path.read_text().replace("window: 21600.0", "window: 7200.0")
                      .replace("      T7: 0.0", "      T7: 0.02"))
    cal = ros.add(CalibratorNode("calibrator_from_file", context=ros.ctx,
                                 cli_args=["--ros-args", "--params-file", str(edited)]))
    assert {n: cal.get_parameter(n).value for n in PARAMETERS} == {
        **flat, "window": 7200.0, "steady_tol.T7": 0.02}
    assert cal._config().steady_rel_tol == {"T7": 0.02}


# ---------------------------------------------------------------------- issue 12

ACCEPTED = CalibrationOutcome(True, "accepted", "held-out error 1e-2 -> 1e-4", TRUTH,
                              1e-2, 1e-4, 9, 3, 12, record={"factors": TRUTH.as_dict()})


class GatedFake(FakeRuntime):
    gate = threading.Event()

    def run_once(self, current, **kw) -> CalibrationOutcome:
        assert GatedFake.gate.wait(60.0)
        return super().run_once(current, **kw)


def test_target_node_change_refused_during_a_run(ros, tmp_path):
    GatedFake.gate = threading.Event()
    ros.add(StandInTwin(context=ros.ctx))
    cal = ros.add(CalibratorNode(
        context=ros.ctx, parameter_overrides=overrides(tmp_path, service_timeout=30.0),
        runtime_factory=lambda cfg, eng: GatedFake(
            CalibrationOutcome(False, "not_better", "kept", TRUTH), cfg)))
    ok, why = cal.start_run("test")
    assert ok, why
    assert ros.spin_until(lambda: cal._active is not None and cal.busy)
    r = cal.set_parameters([Parameter("target_node", value="/unit2/twin_node")])[0]
    assert not r.successful and "in progress" in r.reason
    assert cal.get_parameter("target_node").value == "twin_node"
    GatedFake.gate.set()
    ros.diag(lambda d: d["result"] == "not_better")
    assert cal.wait_idle(30.0)
    assert cal.set_parameters([Parameter("target_node", value="/unit2/twin_node")])[0] \
        .successful


def test_twin_not_announcing_factors_is_not_verified_and_restored(ros, tmp_path):
    """The stand-in takes the parameters but never publishes twin/correction."""
    twin = ros.add(StandInTwin(context=ros.ctx))
    ros.add(CalibratorNode(context=ros.ctx,
                           parameter_overrides=overrides(tmp_path, verify_timeout=1.0),
                           runtime_factory=fake_factory(ACCEPTED)))
    trigger = ros.helper.create_client(Trigger, "/calibrator_node/recalibrate")
    assert ros.call(trigger, Trigger.Request()).success
    d = ros.diag(lambda d: d["result"] == "not_verified")
    assert int(d["_level"]) == ERROR and d["verified"] == "False"
    assert "did not show them within 1 s (no new message)" in d["reason"]
    assert "previous factors restored" in d["reason"]
    assert ros.spin_until(lambda: twin_factors(twin) == CorrectionFactors())
    assert not (tmp_path / "rec.yaml").exists()


def test_status_is_latched_and_hardware_id_is_the_unit(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus

    from gt_twin.nodes.calibrator_node import LATCHED

    kept = CalibrationOutcome(False, "not_better", "held-out error not better", TRUTH,
                              1e-3, 2e-3, 9, 3, 12, files={"files": 4, "read": 1,
                                                           "reused": 3})
    ros.add(StandInTwin(context=ros.ctx, namespace="/unit3"))
    cal = ros.add(CalibratorNode(context=ros.ctx, namespace="/unit3",
                                 parameter_overrides=overrides(tmp_path),
                                 runtime_factory=fake_factory(kept)))
    assert cal.start_run("test")[0]
    ros.diag(lambda d: d["result"] == "not_better" and d["state"] == "idle")
    late: list = []  # subscribed after the run: the latched outcome still arrives
    ros.helper.create_subscription(DiagnosticStatus, "/unit3/calibrator/status",
                                   late.append, LATCHED)
    assert ros.spin_until(lambda: any({k.key: k.value for k in m.values}.get("result")
                                      == "not_better" for m in late))
    kv = {k.key: k.value for k in late[-1].values}
    assert late[-1].hardware_id == "unit3" and late[-1].name == \
        "/unit3/calibrator_node: calibration"
    assert (kv["heldout_new"], kv["files_read"], kv["files_reused"]) == \
        ("2.0000e-03", "1", "3")
    assert kv["factor.Com_eta"] == "1"  # the twin's factors (unchanged)
    named = ros.add(CalibratorNode("cal_named", context=ros.ctx, parameter_overrides=overrides(
        tmp_path, hardware_id="gt-7")))
    assert named._status().hardware_id == "gt-7"


def test_unreadable_record_at_start_up_is_one_line_and_a_warning(tmp_path):
    import signal
    import subprocess
    import sys

    record = tmp_path / "rec.yaml"
    record.write_bytes(b"factors: [1, 2\n\xff\xfe garbage: {")
    env = {**os.environ, "ROS_DOMAIN_ID": str(120 + next(_DOMAINS) % 90),
           "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.Popen([sys.executable, "-m", "gt_twin.nodes.calibrator_node", "--ros-args",
                          "-p", f"record_path:={record}", "-p", "period:=0.0",
                          "-p", f"bag_path:={tmp_path}"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(p.stdout), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120.0  # generous: imports on a loaded machine
    while not any("calibrating" in ln for ln in lines) and time.monotonic() < deadline \
            and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    reader.join(10.0)
    text = "".join(lines)
    assert p.returncode == 0, text
    assert "Traceback" not in text
    bad = [ln for ln in lines if "is unreadable" in ln]
    assert len(bad) == 1 and "starting from defaults" in bad[0] and str(record) in bad[0]


def test_unreadable_record_reported_on_diagnostics(ros, tmp_path):
    (tmp_path / "rec.yaml").write_text("- just\n- a list\n")
    ros.add(CalibratorNode(context=ros.ctx, parameter_overrides=overrides(tmp_path)))
    d = ros.diag(lambda d: d["result"] == "record_unreadable")
    assert int(d["_level"]) == 1 and "starting from defaults" in d["_message"]
    assert d["calibration_age_s"] == "unknown"


# ---------------------------------------------------------------------- issue 10: diagnosis



class DiagnosingFake(FakeRuntime):
    """FakeRuntime whose diagnosis returns ``outcome`` (or raises it) and records its
    arguments (the reference in force and its factors)."""

    asked: list = []
    outcome = None

    def diagnose_newest(self, reference, factors=None):
        DiagnosingFake.asked.append((reference, factors))
        if isinstance(DiagnosingFake.outcome, Exception):
            raise DiagnosingFake.outcome
        return DiagnosingFake.outcome


def test_diagnosis_after_a_run_is_latched_and_on_diagnostics(ros, tmp_path):
    import json

    import yaml
    from std_msgs.msg import String

    from gt_twin.calibration.runtime import DiagnosisOutcome
    from gt_twin.nodes.calibrator_node import LATCHED
    from gt_twin.twin.monitoring import WARN

    ref = {"bags": str(tmp_path / "bags"), "namespace": None, "mode": "grid",
           "start": 1.7e9, "end": 1.7e9 + 3600.0}
    (tmp_path / "rec.yaml").write_text(yaml.safe_dump(
        {"factors": TRUTH.as_dict(), "reference": ref}))  # the last accepted calibration
    DiagnosingFake.asked = []
    DiagnosingFake.outcome = DiagnosisOutcome(
        "diagnosed", "compressor_fouling removes 100% of the systematic RMS", WARN,
        verdict="compressor_fouling", effect="compressor_fouling",
        params={"dW0": 0.0175, "dW_rate": 0.015}, shrinkage=1.0,
        coverage={"outside": 0.0, "extrapolating": False},
        window=(1.7e9 + 7200.0, 1.7e9 + 9000.0), reference=ref, wall_s=42.0, time=1.8e9)
    kept = CalibrationOutcome(False, "not_better", "held-out error not better", TRUTH,
                              1e-3, 2e-3, 9, 3, 12)
    ros.add(StandInTwin(context=ros.ctx))
    cal = ros.add(CalibratorNode(context=ros.ctx, parameter_overrides=overrides(tmp_path),
                                 runtime_factory=lambda cfg, eng: DiagnosingFake(kept, cfg)))
    assert cal.start_run("test")[0]
    found: list = []

    def diagnosed() -> bool:
        found[:] = [d for d in ros.diagnoses if d.get("verdict") == "compressor_fouling"]
        return bool(found)

    assert ros.spin_until(diagnosed), ros.diagnoses[-1:]
    d = found[-1]
    assert int(d["_level"]) == WARN
    assert d["_message"].startswith("likely compressor_fouling since the reference")
    assert "dW0 = 1.750 %" in d["_message"] and d["fitted"].startswith("dW0 = 1.750 %")
    assert d["outside_reference_range"] == "0%" and d["reference_bags"] == ref["bags"]
    # the reference in force at the run's start and its accepted factors
    assert DiagnosingFake.asked == [(ref, TRUTH)]
    late: list = []  # subscribed after the diagnosis: the latched JSON still arrives
    ros.helper.create_subscription(String, "/calibrator/diagnosis", late.append, LATCHED)
    assert ros.spin_until(lambda: bool(late))
    msg = json.loads(late[-1].data)
    assert msg["verdict"] == "compressor_fouling" and msg["level"] == "WARN"
    assert msg["params"] == {"dW0": 0.0175, "dW_rate": 0.015}
    assert msg["window"] == {"start": 1.7e9 + 7200.0, "end": 1.7e9 + 9000.0}
    assert msg["reference"] == ref and msg["coverage"]["outside"] == 0.0

    # a diagnosis that blows up: one line on /diagnostics, the node keeps running
    cal.wait_idle(10.0)
    DiagnosingFake.outcome = RuntimeError("boom\nsecond line")
    assert cal.start_run("test")[0]
    assert ros.spin_until(lambda: any(x.get("code") == "failed" for x in ros.diagnoses))
    bad = [x for x in ros.diagnoses if x.get("code") == "failed"][-1]
    assert int(bad["_level"]) == WARN and "boom second line" in bad["_message"]
    assert "Traceback" not in bad["_message"] and "\n" not in bad["_message"]


def test_diagnosis_switched_off(ros, tmp_path):
    kept = CalibrationOutcome(False, "not_better", "held-out error not better", TRUTH,
                              1e-3, 2e-3, 9, 3, 12)
    DiagnosingFake.asked = []
    ros.add(StandInTwin(context=ros.ctx))
    cal = ros.add(CalibratorNode(context=ros.ctx,
                                 parameter_overrides=overrides(tmp_path, diagnose=False),
                                 runtime_factory=lambda cfg, eng: DiagnosingFake(kept, cfg)))
    assert cal.start_run("test")[0]
    ros.diag(lambda d: d["result"] == "not_better" and d["state"] == "idle")
    assert cal.wait_idle(10.0)
    assert DiagnosingFake.asked == []
    assert ros.spin_until(lambda: any("switched off" in x["_message"] for x in ros.diagnoses))
