"""Managed (lifecycle) twin_node and calibrator_node, driven through their lifecycle services.

A client node calls ``<node>/change_state`` and ``<node>/get_state`` (lifecycle_msgs) as a
lifecycle manager (nav2's) would, and checks after each transition what the node does on
the wire: plant subscriptions (the data path) only while active, twin/* only while active,
/diagnostics in every state with the state named, the calibration file re-read on a new
configure, the calibrator's ~/recalibrate refused unless active.
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from twin_helpers import plant_series  # noqa: E402

from gt_twin.nodes.twin_node import LATCHED_QOS, OUTPUT_QOS, PLANT_QOS, TwinNode  # noqa: E402

_ids = itertools.count()
NS = "/unit5"
FAST = [Parameter("diagnostics_period", value=0.1), Parameter("settle_time", value=0.0),
        Parameter("detector.learn_samples", value=20)]
WARN, ERROR = b"\x01", b"\x02"


def _domain_id() -> int:
    return 1 + (os.getpid() * 11 + next(_ids) * 29 + 50) % 100


@pytest.fixture
def ros():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=_domain_id())
    ex = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    yield ctx, ex, nodes
    ex.shutdown()
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


class Manager(Node):
    """A lifecycle manager's client side plus a plant publisher and a listener."""

    def __init__(self, ctx, ex, ns: str, target: str) -> None:
        super().__init__("manager", context=ctx)
        self.ex = ex
        self.change = self.create_client(ChangeState, f"{ns}/{target}/change_state")
        self.get = self.create_client(GetState, f"{ns}/{target}/get_state")
        self.pub_in = self.create_publisher(JointState, f"{ns}/plant/inputs", PLANT_QOS)
        self.pub_meas = self.create_publisher(JointState, f"{ns}/plant/measurements",
                                              PLANT_QOS)
        self.meas: list[JointState] = []
        self.corr: list[JointState] = []
        self.create_subscription(JointState, f"{ns}/twin/measurements", self.meas.append,
                                 OUTPUT_QOS)
        self.create_subscription(JointState, f"{ns}/twin/correction", self.corr.append,
                                 LATCHED_QOS)
        self.cal_status: list[DiagnosticStatus] = []
        self.create_subscription(DiagnosticStatus, f"{ns}/calibrator/status",
                                 self.cal_status.append, LATCHED_QOS)
        self.diag: list = []
        self.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: self.diag.extend(m.status), OUTPUT_QOS)

    def spin_until(self, pred, timeout: float = 20.0, what: str = "condition") -> None:
        end = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < end, f"timed out waiting for {what}"
            self.ex.spin_once(timeout_sec=0.05)

    def call(self, client, request, timeout: float = 120.0):
        self.spin_until(client.service_is_ready, 20.0, f"service {client.srv_name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"answer of {client.srv_name}")
        return future.result()

    def transition(self, tid: int) -> bool:
        return self.call(self.change, ChangeState.Request(
            transition=Transition(id=tid))).success

    def state(self) -> str:
        return self.call(self.get, GetState.Request()).current_state.label

    def status(self, name: str, pred=lambda s: True):
        """Wait for a fresh /diagnostics status ``name`` satisfying ``pred``."""
        self.diag.clear()
        found: list = []

        def seen() -> bool:
            found[:] = [s for s in self.diag if s.name == name and pred(s)]
            return bool(found)

        self.spin_until(seen, 10.0, f"/diagnostics {name}")
        return found[-1]

    def play(self, u, y, ks) -> None:
        for k in ks:
            self.pub_meas.publish(_msg(y.stamps_ns[k], y.names, y.values[k]))
            self.pub_in.publish(_msg(u.stamps_ns[k], u.names, u.values[k]))
            self.ex.spin_once(timeout_sec=0.01)


def _msg(stamp_ns: int, names, values) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    m.name = list(names)
    m.position = [float(v) for v in values]
    return m


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_twin_lifecycle_through_the_services(ros, tmp_path: Path):
    ctx, ex, nodes = ros
    cal = tmp_path / "cal.yaml"
    cal.write_text("factors:\n  Com_eta: 1.004\n")
    twin = TwinNode(context=ctx, namespace=NS, parameter_overrides=[
        *FAST, Parameter("autostart", value=False),
        Parameter("calibration_file", value=str(cal))])
    mgr = Manager(ctx, ex, NS, "twin_node")
    nodes += [twin, mgr]
    ex.add_node(twin)
    ex.add_node(mgr)
    model = f"{NS}/twin_node: model"
    u, y = plant_series(duration=4.0, rate=50.0, seed=3, mode="grid")

    # autostart false: unconfigured, no model, no data path, diagnostics say so
    assert mgr.state() == "unconfigured" and twin.runtime is None
    st = mgr.status(model)
    assert st.level == WARN and "unconfigured" in st.message
    assert _values(st)["lifecycle_state"] == "unconfigured"
    assert mgr.pub_in.get_subscription_count() == 0
    refused = twin.set_parameters([Parameter("correction.Com_eta", value=1.001)])[0]
    assert not refused.successful and "unconfigured" in refused.reason

    # configure: the model is loaded, still no data path
    assert mgr.transition(Transition.TRANSITION_CONFIGURE)
    assert mgr.state() == "inactive" and twin.runtime is not None
    assert twin.runtime.factors.Com_eta == 1.004  # from the calibration file
    st = mgr.status(model, lambda s: "inactive" in s.message)
    assert st.level == WARN and _values(st)["state"] == "inactive"
    mgr.spin_until(lambda: True)
    assert mgr.pub_in.get_subscription_count() == 0
    assert not mgr.corr  # twin/correction is a lifecycle publisher: silent until active

    # activate: subscribed, the plant's samples come back as twin/measurements
    assert mgr.transition(Transition.TRANSITION_ACTIVATE)
    assert mgr.state() == "active"
    mgr.spin_until(lambda: mgr.pub_in.get_subscription_count() == 1
                   and mgr.pub_meas.get_subscription_count() == 1, 10.0, "subscriptions")
    mgr.spin_until(lambda: bool(mgr.corr), 10.0, "twin/correction")
    assert dict(zip(mgr.corr[-1].name, mgr.corr[-1].position, strict=True))["Com_eta"] \
        == 1.004
    mgr.play(u, y, range(0, 50))
    mgr.spin_until(lambda: twin.runtime.counters["inputs"] == 50, 20.0, "50 inputs")
    mgr.spin_until(lambda: len(mgr.meas) >= 40, 10.0, "twin/measurements")
    assert _values(mgr.status(model)).get("lifecycle_state") is None  # the running status

    # deactivate: unsubscribed, nothing is processed or published
    assert mgr.transition(Transition.TRANSITION_DEACTIVATE)
    assert mgr.state() == "inactive"
    mgr.spin_until(lambda: mgr.pub_in.get_subscription_count() == 0, 10.0, "unsubscribed")
    n_meas = len(mgr.meas)
    mgr.play(u, y, range(50, 100))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert twin.runtime.counters["inputs"] == 50 and len(mgr.meas) == n_meas
    assert "inactive" in mgr.status(model).message

    # activate again: the data path resumes with the same model
    assert mgr.transition(Transition.TRANSITION_ACTIVATE)
    mgr.spin_until(lambda: mgr.pub_in.get_subscription_count() == 1, 10.0, "resubscribed")
    mgr.play(u, y, range(100, 150))
    mgr.spin_until(lambda: twin.runtime.counters["inputs"] == 100, 20.0, "50 more inputs")
    mgr.spin_until(lambda: len(mgr.meas) > n_meas, 10.0, "twin/measurements again")

    # deactivate + cleanup: model released; a new configure re-reads the calibration file
    assert mgr.transition(Transition.TRANSITION_DEACTIVATE)
    assert mgr.transition(Transition.TRANSITION_CLEANUP)
    assert mgr.state() == "unconfigured" and twin.runtime is None
    cal.write_text("factors:\n  Com_eta: 0.996\n  Gt_eta: 1.002\n")
    assert mgr.transition(Transition.TRANSITION_CONFIGURE)
    assert twin.runtime.factors.Com_eta == 0.996 and twin.runtime.factors.Gt_eta == 1.002
    assert twin.get_parameter("correction.Com_eta").value == 0.996

    # shutdown: finalized
    assert mgr.transition(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert mgr.state() == "finalized" and twin.runtime is None


def test_twin_autostart_is_active_and_a_bad_configure_is_reported(ros):
    ctx, ex, nodes = ros
    twin = TwinNode(context=ctx, namespace=NS, parameter_overrides=FAST)  # autostart
    bad = TwinNode("bad_twin", context=ctx, namespace=NS, parameter_overrides=[
        *FAST, Parameter("autostart", value=False), Parameter("mode", value="nosuch")])
    mgr = Manager(ctx, ex, NS, "twin_node")
    bad_mgr = Manager(ctx, ex, NS, "bad_twin")
    nodes += [twin, bad, mgr, bad_mgr]
    for n in (twin, bad, mgr, bad_mgr):
        ex.add_node(n)
    assert mgr.state() == "active" and twin.started
    mgr.spin_until(lambda: mgr.pub_in.get_subscription_count() == 1, 10.0, "subscription")
    # a failing configure: the transition fails, the node stays unconfigured, ERROR says why
    assert not bad_mgr.transition(Transition.TRANSITION_CONFIGURE)
    assert bad_mgr.state() == "unconfigured" and bad.runtime is None
    st = bad_mgr.status(f"{NS}/bad_twin: model")
    assert st.level == ERROR and "configure failed" in st.message and "nosuch" in st.message
    # an invalid transition from the current state is refused, the state unchanged
    assert not bad_mgr.transition(Transition.TRANSITION_ACTIVATE)
    assert bad_mgr.state() == "unconfigured"


def test_calibrator_lifecycle_gates_runs(ros, tmp_path: Path):
    from gt_twin.nodes.calibrator_node import CalibratorNode

    ctx, ex, nodes = ros
    cal = CalibratorNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter("autostart", value=False), Parameter("period", value=0.0),
        Parameter("bag_path", value=str(tmp_path / "bags")),
        Parameter("record_path", value=str(tmp_path / "rec.yaml")),
        Parameter("diagnostics_period", value=0.1), Parameter("service_timeout", value=0.5)])
    mgr = Manager(ctx, ex, NS, "calibrator_node")
    nodes += [cal, mgr]
    ex.add_node(cal)
    ex.add_node(mgr)
    trigger = mgr.create_client(Trigger, f"{NS}/calibrator_node/recalibrate")
    name = f"{NS}/calibrator_node: calibration"
    assert mgr.state() == "unconfigured"
    refused = mgr.call(trigger, Trigger.Request())
    assert not refused.success and "unconfigured" in refused.message
    st = mgr.status(name)
    assert st.level == WARN and _values(st)["lifecycle_state"] == "unconfigured"

    assert mgr.transition(Transition.TRANSITION_CONFIGURE)
    assert mgr.state() == "inactive" and cal.engine is not None  # the engine is loaded
    refused = mgr.call(trigger, Trigger.Request())
    assert not refused.success and "inactive" in refused.message

    assert mgr.transition(Transition.TRANSITION_ACTIVATE)
    # calibrator/status (latched), published by on_activate, names the state it leads to
    mgr.spin_until(lambda: any(_values(m)["lifecycle_state"] == "active"
                               for m in mgr.cal_status), 10.0, "calibrator/status")
    assert mgr.cal_status[-1].level == b"\x00"
    started = mgr.call(trigger, Trigger.Request())
    assert started.success and "started run 1" in started.message
    assert cal.wait_idle(60.0)
    # no twin here: the run ends as target_unavailable (it ran, the lifecycle let it)
    st = mgr.status(name, lambda s: _values(s).get("result") == "target_unavailable")
    assert _values(st)["lifecycle_state"] == "active"

    assert mgr.transition(Transition.TRANSITION_DEACTIVATE)
    refused = mgr.call(trigger, Trigger.Request())
    assert not refused.success and "inactive" in refused.message
    assert mgr.transition(Transition.TRANSITION_CLEANUP)
    assert mgr.state() == "unconfigured" and cal.engine is None
    assert mgr.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert mgr.state() == State(id=State.PRIMARY_STATE_FINALIZED, label="finalized").label


def test_calibrator_run_timer_only_while_active(ros, tmp_path: Path):
    from gt_twin.nodes.calibrator_node import CalibratorNode

    ctx, ex, nodes = ros
    cal = CalibratorNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter("autostart", value=False), Parameter("period", value=0.2),
        Parameter("bag_path", value=str(tmp_path / "bags")),
        Parameter("record_path", value=str(tmp_path / "rec.yaml")),
        Parameter("diagnostics_period", value=0.1), Parameter("service_timeout", value=0.1)])
    mgr = Manager(ctx, ex, NS, "calibrator_node")
    nodes += [cal, mgr]
    ex.add_node(cal)
    ex.add_node(mgr)
    name = f"{NS}/calibrator_node: calibration"
    assert mgr.transition(Transition.TRANSITION_CONFIGURE)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert _values(mgr.status(name))["runs"] == "0"  # inactive: the timer does not run
    assert mgr.transition(Transition.TRANSITION_ACTIVATE)
    st = mgr.status(name, lambda s: int(_values(s)["runs"]) >= 2)
    assert _values(st)["trigger"] == "timer"
    assert mgr.transition(Transition.TRANSITION_DEACTIVATE)
    assert cal.wait_idle(10.0)
    runs = _values(mgr.status(name))["runs"]
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert _values(mgr.status(name))["runs"] == runs


def test_fleet_serves_each_unit_from_one_executor(ros):
    """twin_fleet's nodes: one executor, one shared engine, each unit only its own data."""
    from gt_twin.nodes.fleet import make_fleet, unit_names

    ctx, ex, nodes = ros
    assert unit_names("", 3) == ["unit1", "unit2", "unit3"]
    assert unit_names(" /gt11, gt12/ ", 5) == ["gt11", "gt12"]
    for bad in (("a,a", 1), ("", 0)):
        with pytest.raises(ValueError):
            unit_names(*bad)
    fleet = make_fleet(["fa", "fb"], context=ctx, parameter_overrides=FAST)
    nodes += fleet
    for twin in fleet:
        ex.add_node(twin)
        twin.start()
    assert all(t.started for t in fleet) and fleet[0].engine is fleet[1].engine
    mgr = Manager(ctx, ex, "/fa", "twin_node")
    nodes.append(mgr)
    ex.add_node(mgr)
    mgr.spin_until(lambda: mgr.pub_in.get_subscription_count() == 1, 10.0, "discovery")
    u, y = plant_series(duration=1.0, rate=50.0, seed=4, mode="grid")
    mgr.play(u, y, range(50))
    mgr.spin_until(lambda: fleet[0].runtime.counters["inputs"] == 50, 20.0, "unit fa")
    mgr.spin_until(lambda: len(mgr.meas) >= 40, 10.0, "fa's twin/measurements")
    assert fleet[1].runtime.counters["inputs"] == 0  # fb saw nothing of fa's plant


def test_fleet_refuses_one_namespace_for_all():
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "gt_twin.nodes.fleet", "--units", "2",
                        "--ros-args", "-r", "__ns:=/x"], capture_output=True, text=True,
                       timeout=120)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode != 0 and len(lines) == 1 and "__ns" in lines[0], p.stderr


def test_calibrator_bad_configure_is_reported(ros, tmp_path: Path):
    from gt_twin.nodes.calibrator_node import CalibratorNode

    ctx, ex, nodes = ros
    cal = CalibratorNode(context=ctx, namespace=NS, parameter_overrides=[
        Parameter("autostart", value=False), Parameter("diagnostics_period", value=0.1),
        Parameter("engine_config", value=str(tmp_path / "missing.yaml")),
        Parameter("record_path", value=str(tmp_path / "rec.yaml"))])
    mgr = Manager(ctx, ex, NS, "calibrator_node")
    nodes += [cal, mgr]
    ex.add_node(cal)
    ex.add_node(mgr)
    assert not mgr.transition(Transition.TRANSITION_CONFIGURE)
    assert mgr.state() == "unconfigured" and cal.engine is None
    st = mgr.status(f"{NS}/calibrator_node: calibration")
    assert st.level == ERROR and "configure failed" in st.message
    assert "missing.yaml" in st.message
