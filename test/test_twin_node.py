"""twin_node over DDS (rclpy directly): residuals, diagnostics, parameters, namespaces.

Each test has its own rclpy Context on its own ROS_DOMAIN_ID (discovery limited to this
host) and spins a SingleThreadedExecutor until a condition holds or a deadline passes.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from twin_helpers import GRID_CHANNELS, plant_series  # noqa: E402

from gt_twin.nodes.twin_node import LATCHED_QOS, OUTPUT_QOS, PLANT_QOS, TwinNode  # noqa: E402
from gt_twin.twin.monitoring import DetectorConfig  # noqa: E402
from gt_twin.twin.runtime import TOPIC_RESIDUALS, RuntimeConfig, TwinRuntime  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
_ids = itertools.count()
FAST = [Parameter("diagnostics_period", value=0.1), Parameter("settle_time", value=0.0),
        Parameter("detector.learn_samples", value=20)]


def _domain_id() -> int:
    return 1 + (os.getpid() * 13 + next(_ids) * 17) % 100


@pytest.fixture
def ros(request):
    """(context, executor, nodes list); nodes appended are destroyed at the end."""
    args = getattr(request, "param", None)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=_domain_id(), args=args)
    ex = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    yield ctx, ex, nodes
    ex.shutdown()
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, pred, timeout=10.0, what="condition"):
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        ex.spin_once(timeout_sec=0.05)


class PlantClient(Node):
    """Plays plant messages into ``ns`` and records everything the twins publish."""

    def __init__(self, ctx, ns: str, listen: tuple[str, ...] = ()) -> None:
        super().__init__("tester", context=ctx)
        self.pub_in = self.create_publisher(JointState, f"{ns}/plant/inputs", PLANT_QOS)
        self.pub_meas = self.create_publisher(JointState, f"{ns}/plant/measurements",
                                              PLANT_QOS)
        self.got: dict[str, list] = {}
        for topic in (f"{ns}/twin/measurements", f"{ns}/twin/residuals", *listen):
            self.got[topic] = []
            self.create_subscription(JointState, topic,
                                     lambda m, t=topic: self.got[t].append(m), OUTPUT_QOS)
        self.diag: list[DiagnosticArray] = []
        self.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append,
                                 OUTPUT_QOS)

    @staticmethod
    def msg(stamp_ns: int, names, values) -> JointState:
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.name = list(names)
        m.position = [float(v) for v in values]
        return m

    def status(self, name: str):
        """The newest DiagnosticStatus called ``name``."""
        for arr in reversed(self.diag):
            for st in arr.status:
                if st.name == name:
                    return st
        return None


def _wire(ex, tester, *twins):
    for n in (tester, *twins):
        ex.add_node(n)
    spin_until(ex, lambda: tester.pub_in.get_subscription_count() == 1
               and tester.pub_meas.get_subscription_count() == 1
               and all(tester.count_publishers(t) >= 1 for t in tester.got), 10.0,
               "discovery")


def _play(ex, tester, ns, u, y, n, start=0):
    """Measurement then input per stamp, each input answered before the next (ping-pong)."""
    acks = tester.got[f"{ns}/twin/measurements"]
    for k in range(start, start + n):
        have = len(acks)
        tester.pub_meas.publish(tester.msg(y.stamps_ns[k], y.names, y.values[k]))
        tester.pub_in.publish(tester.msg(u.stamps_ns[k], u.names, u.values[k]))
        spin_until(ex, lambda h=have: len(acks) > h, 5.0, f"twin/measurements #{k}")


@pytest.fixture(scope="module")
def series():
    """A grid-connected plant (the node's default mode)."""
    return plant_series(duration=2.0, rate=50.0, seed=2, mode="grid")


def test_residuals_equal_the_runtime_and_diagnostics_report(ros, series):
    ctx, ex, nodes = ros
    u, y = series
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    tester = PlantClient(ctx, "/unit1")
    nodes += [twin, tester]
    _wire(ex, tester, twin)
    _play(ex, tester, "/unit1", u, y, 40)
    res = tester.got["/unit1/twin/residuals"]
    spin_until(ex, lambda: len(res) == 40, 5.0, "40 residuals")
    rt = TwinRuntime(RuntimeConfig(settle_time=0.0,
                                   detector=DetectorConfig(learn_samples=20)))
    ref = {}
    for k in range(40):
        ref.update({s.stamp_ns: s.values for s in
                    rt.on_measurements(int(y.stamps_ns[k]), y.names, y.values[k])
                    + rt.on_inputs(int(u.stamps_ns[k]), u.names, u.values[k])
                    if s.topic == TOPIC_RESIDUALS})
    got = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: tuple(m.position)
           for m in res}
    assert got.keys() == ref.keys()
    assert max(np.max(np.abs(np.subtract(got[s], ref[s]))) for s in ref) <= 1e-12
    assert list(res[0].name) == list(GRID_CHANNELS)
    # a NaN input: reported, held, and nothing NaN goes out
    bad = list(u.values[40])
    bad[2] = math.nan
    tester.pub_in.publish(tester.msg(u.stamps_ns[40], u.names, bad))
    spin_until(ex, lambda: len(tester.got["/unit1/twin/measurements"]) == 41, 5.0, "ack")
    assert all(math.isfinite(v) for v in tester.got["/unit1/twin/measurements"][-1].position)

    def model_status_reports_rejection():
        st = tester.status("/unit1/twin_node: model")
        return st is not None and "rejected" in st.message

    spin_until(ex, model_status_reports_rejection, 5.0, "a diagnostic naming the bad input")
    st = tester.status("/unit1/twin_node: model")
    assert st.level == b"\x01" and st.hardware_id == "unit1" and "Wf = nan" in st.message
    for ch in GRID_CHANNELS:
        cs = tester.status(f"/unit1/twin_node: residual {ch}")
        assert cs is not None and cs.level == b"\x00", (ch, cs)
    cal = tester.status("/unit1/twin_node: calibration")
    assert cal is not None and {kv.key for kv in cal.values} >= {"source", "factor.Com_eta"}


def test_correction_parameters_through_the_parameter_service(ros, series):
    ctx, ex, nodes = ros
    u, y = series
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    tester = PlantClient(ctx, "/unit1")
    corr = []
    tester.create_subscription(JointState, "/unit1/twin/correction", corr.append, LATCHED_QOS)
    nodes += [twin, tester]
    _wire(ex, tester, twin)
    spin_until(ex, lambda: len(corr) == 1, 5.0, "the latched twin/correction")
    assert dict(zip(corr[0].name, corr[0].position, strict=True))["Com_eta"] == 1.0
    _play(ex, tester, "/unit1", u, y, 3)
    client = AsyncParameterClient(tester, "/unit1/twin_node")
    spin_until(ex, lambda: client.services_are_ready(), 10.0, "parameter services")

    def call(future):
        spin_until(ex, future.done, 10.0, "a parameter service reply")
        return future.result()

    desc = call(client.describe_parameters(["correction.Com_eta"])).descriptors[0]
    assert (desc.floating_point_range[0].from_value,
            desc.floating_point_range[0].to_value) == (0.98, 1.02)
    ok = call(client.set_parameters([Parameter("correction.Com_eta", value=1.01)]))
    assert ok.results[0].successful, ok.results[0].reason
    assert twin.runtime.factors.Com_eta == 1.0  # not yet: at the next step boundary
    ex.spin_once(timeout_sec=0.2)
    assert len(corr) == 1  # twin/correction announces factors in use, not requested ones
    _play(ex, tester, "/unit1", u, y, 1, start=3)
    assert twin.runtime.factors.Com_eta == 1.01 and twin.runtime.counters["resets"] == 0
    spin_until(ex, lambda: len(corr) == 2, 5.0, "republished twin/correction")
    assert dict(zip(corr[1].name, corr[1].position, strict=True))["Com_eta"] == 1.01
    # one time base: the node clock at publication (not the plant stamp of the step)
    stamp = corr[1].header.stamp.sec + corr[1].header.stamp.nanosec * 1e-9
    assert abs(stamp - time.time()) < 60.0 and abs(stamp - u.stamps_ns[3] * 1e-9) > 3600
    for name, value in (("correction.Com_eta", 1.5), ("model", "cmf"),
                        ("correction.K24", 0.2)):
        r = call(client.set_parameters([Parameter(name, value=value)])).results[0]
        assert not r.successful, name
    values = call(client.get_parameters(["correction.Com_eta", "correction.K24"])).values
    assert [v.double_value for v in values] == [1.01, 0.09]


def test_two_namespaced_twins_do_not_cross_talk(ros, series):
    ctx, ex, nodes = ros
    u, y = series
    t1 = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    t2 = TwinNode(context=ctx, namespace="/unit2", parameter_overrides=FAST)
    tester = PlantClient(ctx, "/unit1", listen=("/unit2/twin/residuals",
                                           "/unit2/twin/measurements"))
    nodes += [t1, t2, tester]
    _wire(ex, tester, t1, t2)
    _play(ex, tester, "/unit1", u, y, 10)
    spin_until(ex, lambda: len(tester.got["/unit1/twin/residuals"]) == 10, 5.0, "residuals")
    def both_reported():
        s1 = tester.status("/unit1/twin_node: model")
        return (s1 is not None and "waiting" not in s1.message
                and tester.status("/unit2/twin_node: model") is not None)

    spin_until(ex, both_reported, 5.0, "diagnostics of both twins after the inputs")
    assert tester.got["/unit2/twin/residuals"] == []
    assert tester.got["/unit2/twin/measurements"] == []
    assert t2.runtime.counters["inputs"] == 0 and t2.runtime.counters["measurements"] == 0
    s1 = tester.status("/unit1/twin_node: model")
    s2 = tester.status("/unit2/twin_node: model")
    assert (s1.hardware_id, s2.hardware_id) == ("unit1", "unit2")
    assert s2.level == b"\x03" and "waiting" in s2.message
    assert "waiting" not in s1.message


@pytest.mark.parametrize("ros", [["--ros-args", "--params-file", str(REPO / "config" /
                                                                    "twin.yaml"),
                                  "-p", "detector.warn_sigma:=6.0"]], indirect=True)
def test_params_file_applies_with_the_wildcard(ros):
    ctx, ex, nodes = ros
    twin = TwinNode(context=ctx, namespace="/unit7")
    nodes.append(twin)
    p = twin.get_parameter
    assert p("model").value == "icv" and p("stale_timeout").value == 2.0
    assert p("mode").value == "grid" and twin.runtime.mode == "grid"
    assert p("detector.learn_samples").value == 600
    assert p("detector.warn_sigma").value == 6.0
    assert twin.runtime.config.detector.warn_sigma == 6.0
    assert p("correction.eta_s").value == 0.98


# ---------------------------------------------------------------- issue 13
ISLAND = [*FAST, Parameter("mode", value="island")]


def test_factor_set_without_steady_state_is_refused_atomically(ros):
    """issue 13: Com_eta 0.98, Gt_eta 0.98, eta_b 0.95 set together were each accepted,
    then refused by the runtime: the parameters read the new values while twin/correction
    kept the old. Now the set is checked in the callback and refused with a reason."""
    ctx, ex, nodes = ros
    u, y = plant_series(duration=2.0, rate=50.0, seed=2)  # island plant, 120 MW
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=ISLAND)
    tester = PlantClient(ctx, "/unit1")
    corr = []
    tester.create_subscription(JointState, "/unit1/twin/correction", corr.append, LATCHED_QOS)
    nodes += [twin, tester]
    _wire(ex, tester, twin)
    _play(ex, tester, "/unit1", u, y, 3)
    client = AsyncParameterClient(tester, "/unit1/twin_node")
    spin_until(ex, lambda: client.services_are_ready(), 10.0, "parameter services")

    def call(future):
        spin_until(ex, future.done, 10.0, "a parameter service reply")
        return future.result()

    bad = [Parameter("correction.Com_eta", value=0.98), Parameter("correction.Gt_eta",
                                                                  value=0.98),
           Parameter("correction.eta_b", value=0.95)]
    r = call(client.set_parameters_atomically(bad)).result
    assert not r.successful and "no steady state" in r.reason and "none applied" in r.reason
    names = ["correction.Com_eta", "correction.Gt_eta", "correction.eta_b"]
    assert [v.double_value for v in call(client.get_parameters(names)).values] == \
        [1.0, 1.0, 0.99]
    _play(ex, tester, "/unit1", u, y, 2, start=3)
    spin_until(ex, lambda: len(corr) >= 1, 5.0, "twin/correction")
    last = dict(zip(corr[-1].name, corr[-1].position, strict=True))
    assert (last["Com_eta"], last["Gt_eta"], last["eta_b"]) == (1.0, 1.0, 0.99)
    assert twin.runtime.counters["factors_rejected"] == 0  # refused before, not at a step
    # one by one (plain SetParameters): whatever is accepted is applied, the rest refused;
    # parameters, twin/correction and the runtime agree afterwards
    results = call(client.set_parameters(bad)).results
    _play(ex, tester, "/unit1", u, y, 2, start=5)
    spin_until(ex, lambda: twin.runtime.schedule.pending is None, 5.0, "the step boundary")
    values = [v.double_value for v in call(client.get_parameters(names)).values]
    used = twin.runtime.factors
    assert values == [used.Com_eta, used.Gt_eta, used.eta_b]
    assert any(not x.successful for x in results)
    spin_until(ex, lambda: dict(zip(corr[-1].name, corr[-1].position, strict=True))[
        "eta_b"] == used.eta_b, 5.0, "twin/correction = the factors in use")


def test_non_utf8_calibration_file_is_one_error_line(tmp_path):
    """issue 13: a non-UTF-8 calibration_file gave a UnicodeDecodeError traceback."""
    import subprocess
    import sys

    bad = tmp_path / "cal.yaml"
    bad.write_bytes(b"factors:\n  Com_eta: 1.0\n\xff\xfe\x00garbage\n")
    env = {**os.environ, "ROS_DOMAIN_ID": str(_domain_id())}
    p = subprocess.run([sys.executable, "-m", "gt_twin.nodes.twin_node", "--ros-args", "-p",
                        f"calibration_file:={bad}"], capture_output=True, text=True,
                       env=env, timeout=120)
    assert p.returncode != 0
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in p.stderr and len(lines) == 1, p.stderr
    assert lines[0].startswith("twin_node: calibration_file:") and "UTF-8" in lines[0]


def test_a_burst_is_never_lost_silently(ros):
    """issue 13: 5,000 + 5,000 messages in 0.9 s: 703 inputs reached the model and no
    diagnostic said so. Now every sample is either processed or counted missing (holes in
    the plant stamps) and the model status is WARN."""
    ctx, ex, nodes = ros
    u, y = plant_series(duration=100.0, rate=50.0, seed=2, mode="grid")
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    tester = PlantClient(ctx, "/unit1")
    nodes += [twin, tester]
    _wire(ex, tester, twin)
    _play(ex, tester, "/unit1", u, y, 20)  # the twin runs and knows the 50 Hz period
    t0 = time.monotonic()
    ins = [tester.msg(u.stamps_ns[k], u.names, u.values[k]) for k in range(20, 5000)]
    ms = [tester.msg(y.stamps_ns[k], y.names, y.values[k]) for k in range(20, 5000)]
    for a, b in zip(ms, ins, strict=True):
        tester.pub_meas.publish(a)
        tester.pub_in.publish(b)
    burst_s = time.monotonic() - t0
    last = int(u.stamps_ns[4999])
    spin_until(ex, lambda: twin.runtime.stamp_ns == last, 30.0, "the last input")
    c = twin.runtime.counters
    got, missing = c["inputs"], c["inputs_missing"]
    print(f"burst of 2 x {len(ins)} messages in {burst_s:.2f} s: {got} inputs reached the "
          f"twin, {missing} counted missing, {c['measurements']} measurements, "
          f"{c['measurements_missing']} counted missing, middleware lost "
          f"{c['dds_lost_inputs']} / {c['dds_lost_measurements']}")
    assert got + missing == 5000
    assert c["measurements"] + c["measurements_missing"] >= 5000 - 100  # the tail may lag
    if missing:
        def warned():
            st = tester.status("/unit1/twin_node: model")
            return st is not None and "plant/inputs samples missing" in st.message
        spin_until(ex, warned, 5.0, "a WARN naming the missing inputs")
        assert tester.status("/unit1/twin_node: model").level == b"\x01"


# ---------------------------------------------------------------- issue 12
def test_atomic_factor_set_gives_one_twin_correction(ros):
    """Three factors in one SetParametersAtomically: one callback pair, one message."""
    ctx, ex, nodes = ros
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    tester = PlantClient(ctx, "/unit1")
    corr = []
    tester.create_subscription(JointState, "/unit1/twin/correction", corr.append, LATCHED_QOS)
    nodes += [twin, tester]
    _wire(ex, tester, twin)
    spin_until(ex, lambda: len(corr) == 1, 5.0, "the latched twin/correction")
    client = AsyncParameterClient(tester, "/unit1/twin_node")
    spin_until(ex, lambda: client.services_are_ready(), 10.0, "parameter services")
    fut = client.set_parameters_atomically([Parameter("correction.Com_eta", value=1.01),
                                            Parameter("correction.Gt_eta", value=0.99),
                                            Parameter("correction.K24", value=0.1)])
    spin_until(ex, fut.done, 10.0, "the reply")
    assert fut.result().result.successful
    spin_until(ex, lambda: len(corr) == 2, 5.0, "twin/correction")
    for _ in range(10):
        ex.spin_once(timeout_sec=0.05)
    assert len(corr) == 2  # one message for the set, not one per factor
    got = dict(zip(corr[1].name, corr[1].position, strict=True))
    assert (got["Com_eta"], got["Gt_eta"], got["K24"]) == (1.01, 0.99, 0.1)
    assert twin.runtime.factors.Com_eta == 1.01  # untrimmed: used at once


@pytest.mark.parametrize("ros", [["--ros-args", "-p", "use_sim_time:=true"]], indirect=True)
def test_diagnostics_come_with_sim_time_and_no_clock(ros):
    ctx, ex, nodes = ros
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    tester = PlantClient(ctx, "/unit1")
    nodes += [twin, tester]
    _wire(ex, tester, twin)
    assert twin.get_parameter("use_sim_time").value is True
    assert twin.get_clock().now().nanoseconds == 0  # no /clock
    spin_until(ex, lambda: len(tester.diag) >= 3, 20.0, "/diagnostics without /clock")
    assert tester.diag[-1].header.stamp.sec > 1.7e9  # stamped with the system clock
    st = tester.status("/unit1/twin_node: model")
    assert st is not None and st.level == b"\x03"  # STALE: no plant data


_OVERRIDE = """
import time, rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from twin_helpers import plant_series
from gt_twin.nodes.twin_node import OUTPUT_QOS, TwinNode
u, y = plant_series(duration=2.0, rate=50.0, seed=2, mode="grid")
rclpy.init()
override = [Parameter(f"qos_overrides./unit1/plant/{t}.subscription.reliability",
                      value="best_effort") for t in ("inputs", "measurements")]
twin = TwinNode(namespace="/unit1", parameter_overrides=override)
tester = Node("sensor_plant")
pub_in = tester.create_publisher(JointState, "/unit1/plant/inputs", qos_profile_sensor_data)
pub_meas = tester.create_publisher(JointState, "/unit1/plant/measurements",
                                   qos_profile_sensor_data)
qos = []
tester.create_subscription(DiagnosticArray, "/diagnostics", lambda m: qos.extend(
    s for s in m.status if s.name == "/unit1/twin_node: qos"), OUTPUT_QOS)
ex = SingleThreadedExecutor()
ex.add_node(twin)
ex.add_node(tester)
end = time.monotonic() + 60.0
while time.monotonic() < end and not (pub_in.get_subscription_count() == 1
                                      and pub_meas.get_subscription_count() == 1):
    ex.spin_once(timeout_sec=0.1)
def msg(stamp, names, values):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
    m.name, m.position = list(names), [float(v) for v in values]
    return m
for k in range(5):
    pub_meas.publish(msg(y.stamps_ns[k], y.names, y.values[k]))
    pub_in.publish(msg(u.stamps_ns[k], u.names, u.values[k]))
while time.monotonic() < end and not (twin.runtime.counters["inputs"] >= 1 and qos):
    ex.spin_once(timeout_sec=0.1)
print("OVERRIDE", twin.runtime.counters["inputs"], qos[-1].level[0] if qos else "none")
"""


def test_best_effort_publisher_matched_by_a_qos_override():
    """A SensorDataQoS plant publisher and qos_overrides...reliability:=best_effort on the
    twin's plant subscriptions: the samples reach the model, the 'qos' status is OK.
    In a fresh process (see the next test)."""
    import subprocess
    import sys

    env = {**os.environ, "ROS_DOMAIN_ID": str(_domain_id()),
           "PYTHONPATH": f"{REPO}{os.pathsep}{REPO / 'test'}"}
    p = subprocess.run([sys.executable, "-c", _OVERRIDE], capture_output=True, text=True,
                       env=env, timeout=180)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("OVERRIDE")]
    assert p.returncode == 0 and line, p.stdout + p.stderr
    inputs, level = line[0].split()[1:]
    assert int(inputs) >= 1 and level == "0", line[0]


_INCOMPATIBLE = """
import sys, time, rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from gt_twin.nodes.twin_node import OUTPUT_QOS, TwinNode
rclpy.init()
twin = TwinNode(namespace="/unit2")
tester = Node("sensor_plant")
pub = tester.create_publisher(JointState, "/unit2/plant/inputs", qos_profile_sensor_data)
found = []
def on_diag(msg):
    found.extend(s for s in msg.status if s.name == "/unit2/twin_node: qos" and s.level == b"\\x02")
tester.create_subscription(DiagnosticArray, "/diagnostics", on_diag, OUTPUT_QOS)
ex = SingleThreadedExecutor()
ex.add_node(twin)
ex.add_node(tester)
end = time.monotonic() + 60.0
while not found and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.1)
print("QOS-STATUS", found[0].message if found else "none", twin.runtime.counters["inputs"])
"""


def test_incompatible_publisher_is_an_error_diagnostic():
    """A best-effort (SensorDataQoS) plant publisher and the default reliable subscription:
    an ERROR 'qos' status naming the topic, the policy and the override. Both QoS tests run
    in a fresh process: after a best-effort test in one pytest process, later rclpy
    Contexts there saw neither this event nor discovery (a Fast DDS test artefact; one
    twin per process in use)."""
    import subprocess
    import sys

    env = {**os.environ, "ROS_DOMAIN_ID": str(_domain_id()), "PYTHONPATH": str(REPO)}
    p = subprocess.run([sys.executable, "-c", _INCOMPATIBLE], capture_output=True, text=True,
                       env=env, timeout=180)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("QOS-STATUS")]
    assert p.returncode == 0 and line, p.stdout + p.stderr
    assert "/unit2/plant/inputs" in line[0] and "RELIABILITY" in line[0], line[0]
    assert "qos_overrides./unit2/plant/inputs.subscription.reliability" in line[0]
    assert line[0].endswith(" 0")  # nothing reached the model


def test_sigint_at_any_moment_of_start_up_exits_cleanly():
    """SIGINT while the model loads, and after 'ready': rc 0, no traceback. (A SIGINT
    before rclpy.init, inside the interpreter's imports, is Python's own: rc -2 = 130.)"""
    import signal
    import subprocess
    import sys
    import threading

    env = {**os.environ, "ROS_DOMAIN_ID": str(_domain_id()),
           "PYTHONPATH": str(REPO)}
    for wait_for in ("warming up", "twin ready"):
        p = subprocess.Popen([sys.executable, "-m", "gt_twin.nodes.twin_node"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env=env)
        lines: list[str] = []
        reader = threading.Thread(target=lambda p=p, lines=lines: lines.extend(p.stdout),
                                  daemon=True)
        reader.start()
        marker = "twin ready" if wait_for == "twin ready" else "loading the model kernels"
        end = time.monotonic() + 120.0
        while not any(marker.lower() in ln.lower() for ln in lines) and p.poll() is None \
                and time.monotonic() < end:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
        reader.join(10.0)
        text = "".join(lines)
        assert p.returncode == 0, (wait_for, p.returncode, text[-2000:])
        assert "Traceback" not in text and "RCLError" not in text, text[-2000:]


def test_likely_effect_of_the_calibrators_diagnosis_on_an_active_alarm(ros):
    """calibrator/diagnosis (latched JSON) -> the T7 alarm's /diagnostics message and its
    twin/alarms entry name the effect (the alarm is set by hand on a learning monitor)."""
    import json

    from std_msgs.msg import String

    from gt_twin.twin.monitoring import WARN

    ctx, ex, nodes = ros
    twin = TwinNode(context=ctx, namespace="/unit1", parameter_overrides=FAST)
    nodes.append(twin)
    mon = twin.runtime.use_reference(None)
    t0 = 1.7e9  # plant time (s) the alarm times count from
    mon.set_origin(int(t0 * 1e9))
    mon.alarms.set("T7", WARN, 100.0, "ewma", 1.6, "K")  # active since t0 + 100 s
    tester = rclpy.create_node("tester", context=ctx, namespace="/unit1")
    nodes.append(tester)
    alarms: list = []
    tester.create_subscription(String, "twin/alarms", alarms.append, LATCHED_QOS)
    diag: list = []
    tester.create_subscription(DiagnosticArray, "/diagnostics", diag.append, OUTPUT_QOS)
    pub = tester.create_publisher(String, "calibrator/diagnosis", LATCHED_QOS)
    for n in (twin, tester):
        ex.add_node(n)
    pub.publish(String(data=json.dumps({
        "code": "diagnosed", "verdict": "compressor_fouling", "effect": "compressor_fouling",
        "params": {"dW0": 0.0175, "dW_rate": 0.015}, "shrinkage": 1.0,
        "window": {"start": t0, "end": t0 + 600.0}, "reference": None})))

    def t7() -> str:
        for arr in reversed(diag):
            for st in arr.status:
                if st.name == "/unit1/twin_node: residual T7":
                    return st.message
        return ""

    spin_until(ex, lambda: "likely effect: compressor_fouling" in t7(), 10.0, "the effect")
    assert "dW0 = 1.750 %" in t7()

    def entry() -> dict:
        body = json.loads(alarms[-1].data) if alarms else {"active": []}
        return next((a for a in body["active"] if a["source"] == "T7"), {})

    spin_until(ex, lambda: bool(entry().get("likely_effect")), 10.0, "twin/alarms")
    assert entry()["likely_effect"]["effect"] == "compressor_fouling"
