"""``twin_node``: the gas-turbine digital twin as a ROS 2 node (a thin rclpy wrapper).

Subscribes ``plant/inputs`` and ``plant/measurements`` (sensor_msgs/JointState), publishes
``twin/measurements``, ``twin/residuals``, ``twin/state``, ``twin/correction`` (transient
local) and ``/diagnostics``; all logic lives in :class:`gt_twin.twin.runtime.TwinRuntime`,
which the in-process ``gt-twin replay`` runs too. Topic names are relative, so one twin per
unit runs under its namespace::

    ros2 run gt_twin twin_node --ros-args -r __ns:=/unit1 --params-file config/twin.yaml

See docs/twin.md for topics, QoS, parameters and diagnostics.
"""

from __future__ import annotations

import array
import contextlib
import threading
import time
from dataclasses import asdict, replace
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSPolicyKind,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gt_twin.errors import GtTwinError
from gt_twin.model.correction import BOUNDS, FACTOR_NAMES, CorrectionFactors
from gt_twin.model.engine import Engine
from gt_twin.model.layout import P_INDEX
from gt_twin.twin.monitoring import ERROR, OK, STALE, DetectorConfig
from gt_twin.twin.reference_monitor import alarms_message, learn_for_runtime, relearn_request
from gt_twin.twin.runtime import (
    NS_PER_S,
    TOPIC_CORRECTION,
    TOPIC_MEASUREMENTS,
    TOPIC_RESIDUALS,
    TOPIC_STATE,
    CalibrationInfo,
    Diagnostic,
    RuntimeConfig,
    Stamped,
    TwinRuntime,
    load_calibration,
)

# contracts.md, Topics: plant topics never drop a sample; outputs keep-last 10
PLANT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

# detector.<field>: (description, range, read_only)
DETECTOR_PARAMS = {
    "method": ("'ewma' or 'cusum' (restart to change)", None, True),
    "learn_samples": ("residual samples of the healthy window that sets mean and noise",
                      (10, 10_000_000), True),
    "ewma_lambda": ("EWMA weight of a new sample", (1e-4, 1.0), True),
    "ewma_clip": ("EWMA: standardised residuals clipped at +- this many sigma (robust to "
                  "spikes); 0: off", (0.0, 1e6), True),
    "warn_sigma": ("EWMA: WARN at this many standard deviations of the EWMA",
                   (0.1, 1000.0), False),
    "error_sigma": ("EWMA: ERROR threshold, standard deviations", (0.1, 1000.0), False),
    "cusum_k": ("CUSUM slack, in noise sigma", (0.0, 100.0), True),
    "cusum_warn": ("CUSUM: WARN decision interval, sigma", (0.1, 10000.0), False),
    "cusum_error": ("CUSUM: ERROR decision interval, sigma", (0.1, 10000.0), False),
    "clear_fraction": ("hysteresis: clear below this fraction of the threshold",
                       (0.0, 1.0), False),
    "clear_samples": ("hysteresis: ... for this many consecutive samples", (1, 1_000_000),
                      False),
    "min_sigma": ("floor of the learned noise level (fraction)", (0.0, 1.0), True),
}


def _float(desc: str, lo: float, hi: float, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE, description=desc, read_only=read_only,
        floating_point_range=[FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                 step=0.0)])


def _int(desc: str, lo: int, hi: int, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, description=desc, read_only=read_only,
        integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi), step=1)])


def _str(desc: str, read_only: bool = True, constraints: str = "") -> ParameterDescriptor:
    return ParameterDescriptor(type=ParameterType.PARAMETER_STRING, description=desc,
                               read_only=read_only, additional_constraints=constraints)


def joint_state(s: Stamped, msg: JointState | None = None) -> JointState:
    """A :class:`Stamped` as sensor_msgs/JointState (velocity and effort empty)."""
    m = msg if msg is not None else JointState()
    sec, nsec = divmod(s.stamp_ns, NS_PER_S)
    m.header.stamp = Time(sec=sec, nanosec=nsec)
    m.name = list(s.names)
    m.position = array.array("d", s.values)
    return m


def diagnostic_status(d: Diagnostic) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([d.level]), name=d.name, message=d.message,
                            hardware_id=d.hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in d.values.items()])


def stamp_ns(msg: JointState) -> int:
    st = msg.header.stamp
    return st.sec * NS_PER_S + st.nanosec


STEADY = ClockType.STEADY_TIME
_POLICY_NAMES = {int(k): k.name for k in QoSPolicyKind}


class TwinNode(Node):
    """The twin node; ``**kwargs`` go to :class:`rclpy.node.Node` (context, namespace, ...).

    With ``defer_start`` the constructor only declares parameters, sizes the engine and
    starts the publishers and the /diagnostics timer (STALE "warming up"); :meth:`start`
    then builds the runtime, loads (first time: compiles) the model kernels and subscribes
    to the plant. :func:`main` calls :meth:`start` on the main thread while the executor
    already spins in another, so /diagnostics flows during the compilation and SIGINT at
    any moment ends cleanly. Without ``defer_start`` the constructor calls :meth:`start`.
    """

    def __init__(self, node_name: str = "twin_node", *, defer_start: bool = False,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.runtime: TwinRuntime | None = None
        self._starting_since = time.monotonic()
        self._declare_parameters()
        self._factors = CorrectionFactors(**{n: self._p(f"correction.{n}")
                                             for n in FACTOR_NAMES})
        self._qos_events: dict[str, str] = {}  # topic -> what was incompatible (last)
        self._qos_lock = threading.Lock()
        opts = QoSOverridingOptions.with_default_policies
        self._pub = {
            topic: self.create_publisher(
                JointState, topic, qos, qos_overriding_options=opts(),
                event_callbacks=PublisherEventCallbacks(
                    incompatible_qos=lambda st, t=topic: self._incompatible(t, st, "offered")))
            for topic, qos in ((TOPIC_MEASUREMENTS, OUTPUT_QOS), (TOPIC_RESIDUALS, OUTPUT_QOS),
                               (TOPIC_STATE, OUTPUT_QOS), (TOPIC_CORRECTION, LATCHED_QOS))
        }
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", OUTPUT_QOS)
        # reference detectors (docs/monitoring.md): latched alarms, operator re-learn
        self._alarms_pub = self.create_publisher(String, "twin/alarms", LATCHED_QOS)
        self._alarms_version = -1
        self.create_service(Trigger, "~/relearn", self._on_relearn)
        self._reverting = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        # /diagnostics on the steady clock: it keeps coming with use_sim_time and no /clock
        # (a paused bag shows STALE); stamped with the system clock
        self._wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self._timer = self.create_timer(self._p("diagnostics_period"), self._on_timer,
                                        clock=Clock(clock_type=STEADY))
        self._was_stale = False
        self._seen: dict[str, int] = {}
        self.warm_up_s = float("nan")
        if not defer_start:
            self.start()

    @property
    def started(self) -> bool:
        """True once :meth:`start` finished (the model runs, the plant is subscribed)."""
        return self.runtime is not None

    def start(self) -> None:
        """Build the runtime, load (or compile) the model kernels, subscribe to the plant."""
        t0 = time.monotonic()
        self.get_logger().info("loading the model kernels (the first start after an install "
                               "or a model change compiles them: ~30-60 s)")
        self._declare_engine_parameters()
        runtime = self._make_runtime()
        if self._p("reference"):
            try:
                learn_for_runtime(runtime, self._p("reference"))
            except (GtTwinError, OSError, ValueError) as exc:  # one line, no traceback
                raise SystemExit(f"twin_node: reference: {exc}") from None
        runtime.warm_up()
        self.warm_up_s = time.monotonic() - t0
        self._seen = dict(runtime.counters)
        self.runtime = runtime
        # messages the middleware reports lost (where the RMW supports the event) are
        # counted; the runtime also counts holes in the plant stamps (docs/twin.md).
        # qos_overriding_options: e.g. -p qos_overrides./unit1/plant/inputs.subscription.
        # reliability:=best_effort matches a SensorDataQoS plant publisher.
        opts = QoSOverridingOptions.with_default_policies
        for topic, cb, lost in (("plant/inputs", self._on_inputs, "dds_lost_inputs"),
                                ("plant/measurements", self._on_measurements,
                                 "dds_lost_measurements")):
            self.create_subscription(
                JointState, topic, cb, PLANT_QOS, qos_overriding_options=opts(),
                event_callbacks=SubscriptionEventCallbacks(
                    message_lost=lambda st, k=lost: self._lost(k, st),
                    incompatible_qos=lambda st, t=topic: self._incompatible(t, st,
                                                                           "requested")))
        self._publish_correction()
        rt = self.runtime
        self.get_logger().info(
            f"{type(rt.model).__name__} twin ready ({rt.mode} mode, dstep "
            f"{rt.model.dstep:g} s, factors from {rt.calibration.source}; model kernels "
            f"loaded in {self.warm_up_s:.1f} s); waiting for plant/inputs"
            + (" and the shaft speed n on plant/measurements" if rt.grid else ""))

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        dp = self.declare_parameter
        dp("model", "icv", _str("dynamic model: 'icv' (inter-component volumes) or 'cmf'",
                                constraints="icv | cmf"))
        dp("mode", "grid", _str(
            "operating mode: 'grid' (default; a grid-connected unit: the measured shaft speed "
            "n of plant/measurements, or of plant/inputs when there, is the boundary "
            "condition, the generator power Ngen is simulated and compared with plant/inputs' "
            "Ngen; twin/residuals carry T3 P3 T7 P7 Ngen) or 'island' (the paper's: Ngen in, "
            "n integrated and compared; T3 P3 T7 P7 n)", constraints="grid | island"))
        dp("engine_config", "", _str("engine YAML; empty: the installed pg9171e.yaml"))
        dp("calibration_file", "", _str("correction factors YAML or calibration record; "
                                        "empty: defaults (or correction.* parameters)"))
        cal = self.get_parameter("calibration_file").value
        self._calibration = CalibrationInfo()
        base = CorrectionFactors()
        if cal:
            try:
                base, self._calibration = load_calibration(cal)
            except (GtTwinError, OSError, ValueError) as exc:  # one line, no traceback
                raise SystemExit(f"twin_node: calibration_file: {exc}") from None
        self._file_factors = base
        for name in FACTOR_NAMES:
            lo, hi = BOUNDS[name]
            dp(f"correction.{name}", getattr(base, name),
               _float(f"correction factor {name} (Table 4 range; effective at the next "
                      "step boundary, blended over factor_ramp)", lo, hi))
        dp("reference", "", _str("healthy reference bag (or the calibration record made "
                                 "from one): residuals judged against it "
                                 "(docs/monitoring.md); empty: the detectors learn as before"))
        dp("stale_timeout", 2.0, _float("s of wall time without a valid input -> STALE",
                                        0.01, 3600.0))
        dp("settle_time", 5.0, _float("s of plant time after a (re)trim or a factor change "
                                      "before the detectors run", 0.0, 3600.0, True))
        dp("max_gap", 5.0, _float("s; a larger forward jump of input stamps re-trims",
                                  1e-3, 59.0, True))
        dp("factor_ramp", 2.0, _float("s of plant time over which new factors are blended in",
                                      0.0, 600.0, True))
        dp("history", 3000, _int("twin samples kept to answer late measurements", 2,
                                 10_000_000, True))
        dp("queue", 1000, _int("measurements kept waiting for the model", 1, 10_000_000,
                               True))
        dp("diagnostics_period", 1.0, _float("s between /diagnostics messages", 0.01, 60.0,
                                             True))
        dp("hardware_id", "", _str("DiagnosticStatus.hardware_id; empty: the namespace"))
        d = DetectorConfig()
        for key, (desc, rng, ro) in DETECTOR_PARAMS.items():
            default = getattr(d, key)
            if rng is None:
                dp(f"detector.{key}", default, _str(desc, ro, "ewma | cusum"))
            elif isinstance(default, int):
                dp(f"detector.{key}", default, _int(desc, rng[0], rng[1], ro))
            else:
                dp(f"detector.{key}", float(default), _float(desc, rng[0], rng[1], ro))

    def _declare_engine_parameters(self) -> None:
        """Size the engine (its first use compiles numba kernels) and declare the parameters
        whose defaults come from it; called by :meth:`start`."""
        dp = self.declare_parameter
        try:
            self.engine = Engine(self.get_parameter("engine_config").value or None)
        except GtTwinError as exc:
            raise SystemExit(f"twin_node: engine_config: {exc}") from exc
        e = self.engine
        dp("dstep", float(e.dstep), _float("integration step, s", 1e-4, 1.0, True))
        dp("J", float(e.p[P_INDEX["J"]]), _float("rotor inertia, kg m^2", 1.0, 1e6, True))
        dp("V4", float(e.p[P_INDEX["V4"]]), _float("combustor volume (ICV), m^3", 0.01, 1e5,
                                                   True))
        dp("V42", float(e.p[P_INDEX["V42"]]), _float("turbine-outlet volume (ICV), m^3",
                                                     0.01, 1e6, True))

    def _p(self, name: str):
        return self.get_parameter(name).value

    def _detector_config(self, changes: dict | None = None) -> DetectorConfig:
        values = {k: self._p(f"detector.{k}") for k in DETECTOR_PARAMS}
        values.update(changes or {})
        return DetectorConfig(**values)

    def _make_runtime(self) -> TwinRuntime:
        model = self._p("model")
        if model not in ("icv", "cmf"):
            raise SystemExit(f"twin_node: model {model!r}: use 'icv' or 'cmf'")
        mode = self._p("mode")
        if mode not in ("grid", "island"):
            raise SystemExit(f"twin_node: mode {mode!r}: use 'grid' or 'island'")
        try:
            cfg = RuntimeConfig(
                model=model, mode=mode, dstep=self._p("dstep"), J=self._p("J"), V4=self._p("V4"),
                V42=self._p("V42"), engine_config=self._p("engine_config") or None,
                stale_timeout=self._p("stale_timeout"), settle_time=self._p("settle_time"),
                max_gap=self._p("max_gap"), factor_ramp=self._p("factor_ramp"),
                history=self._p("history"), queue=self._p("queue"),
                detector=self._detector_config())
            factors = CorrectionFactors(**{n: self._p(f"correction.{n}") for n in FACTOR_NAMES})
        except (GtTwinError, ValueError) as exc:
            raise SystemExit(f"twin_node: invalid parameters: {exc}") from exc
        info = self._calibration
        if info.source != "default" and factors != self._file_factors:
            info = CalibrationInfo(source="parameters (overriding calibration_file)")
        elif info.source == "default" and factors != CorrectionFactors():
            info = CalibrationInfo(source="parameters")
        ns = self.get_namespace().strip("/")
        hw = self._p("hardware_id") or ns or "gt_twin"
        return TwinRuntime(cfg, factors, engine=self.engine,
                           name=self.get_fully_qualified_name(), hardware_id=hw,
                           calibration=info)

    def _lost(self, key: str, status: Any) -> None:
        if self.runtime is not None:
            self.runtime.counters[key] += int(getattr(status, "total_count_change", 0) or 0)

    def _incompatible(self, topic: str, status: Any, side: str) -> None:
        """A publisher/subscription on ``topic`` cannot match ours (QoS event callback)."""
        kind = _POLICY_NAMES.get(int(getattr(status, "last_policy_kind", 0)), "UNKNOWN")
        what = (f"{self.resolve_topic_name(topic)}: a peer is QoS-incompatible with the "
                f"{side} QoS (policy {kind}; {int(getattr(status, 'total_count', 0))} "
                f"time(s)); override with qos_overrides.{self.resolve_topic_name(topic)}."
                f"{'subscription' if side == 'requested' else 'publisher'}."
                f"{kind.lower()} (docs/twin.md)")
        with self._qos_lock:
            self._qos_events[topic] = what
        self.get_logger().error(what)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate the whole set (factors: a steady state at the current inputs), without
        side effects; accept all or nothing, so the parameters never disagree with
        twin/correction. The changes are applied in :meth:`_post_set_parameters`."""
        factor_changes, detector_changes = {}, {}
        for p in params:
            if p.name.startswith("correction."):
                factor_changes[p.name.split(".", 1)[1]] = p.value
            elif p.name.startswith("detector."):
                detector_changes[p.name.split(".", 1)[1]] = p.value
        if self._reverting or not (factor_changes or detector_changes
                                   or any(p.name == "stale_timeout" for p in params)):
            return SetParametersResult(successful=True)
        if self.runtime is None:
            return SetParametersResult(successful=False, reason=(
                "the twin is starting (loading the model kernels); try again when "
                "/diagnostics no longer reports 'warming up'"))
        try:
            factors = self._factors.replace(**factor_changes) if factor_changes else None
            if detector_changes:
                self._detector_config(detector_changes)
        except (GtTwinError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if factors is not None and factors != self._factors and self.runtime is not None:
            why = self.runtime.check_factors(factors)
            if why:
                self.get_logger().warning(f"correction factors refused: {why}")
                return SetParametersResult(
                    successful=False, reason=f"correction factors {factor_changes} refused, "
                    f"none applied: {why}")
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params: list[Parameter]) -> None:
        """Side effects of an accepted parameter set: one factor request, one log line."""
        rt = self.runtime
        if rt is None:
            return
        names = {p.name for p in params}
        factors = CorrectionFactors(**{n: self._p(f"correction.{n}") for n in FACTOR_NAMES})
        if self._reverting:  # the runtime's own factors, back into the parameters
            self._factors = factors
            return
        if "stale_timeout" in names:
            rt.config = replace(rt.config, stale_timeout=float(self._p("stale_timeout")))
        if any(n.startswith("detector.") for n in names):
            det = self._detector_config()
            rt.set_detector_config(det)
            self.get_logger().info(f"detector thresholds now {asdict(det)}")
        if factors != self._factors:
            changed = {k: v for k, v in factors.as_dict().items()
                       if v != getattr(self._factors, k)}
            self._factors = factors
            rt.request_factors(factors, source="parameter", now_s=time.monotonic())
            if not rt.trimmed:  # used at once; else announced at the next step boundary
                self._publish_correction()
            self.get_logger().info(
                "new correction factors (effective at the next step boundary): "
                + ", ".join(f"{k}={v:.6g}" for k, v in changed.items()))

    # ------------------------------------------------------------------ messages
    def _publish(self, items: list[Stamped]) -> None:
        for s in items:
            if s.topic == TOPIC_CORRECTION:
                self._publish_correction()
            else:
                self._pub[s.topic].publish(joint_state(s))

    def _publish_correction(self) -> None:
        """twin/correction: the factors the runtime uses (the target of a ramp in progress),
        stamped with the node clock (ROS time: plant time under use_sim_time with a bag's
        /clock, else system time) at publication -- one time base for every message."""
        rt = self.runtime
        if rt is None:
            return
        s = rt.correction_message()
        self._pub[TOPIC_CORRECTION].publish(
            joint_state(Stamped(s.topic, self.get_clock().now().nanoseconds, s.names,
                                s.values)))

    def _stamp(self, msg: JointState) -> int:
        ns = stamp_ns(msg)
        return ns if ns else self.get_clock().now().nanoseconds  # unset stamp: receive time

    def _on_inputs(self, msg: JointState) -> None:
        assert self.runtime is not None
        out = self.runtime.on_inputs(self._stamp(msg), msg.name, msg.position,
                                     time.monotonic())
        self._publish(out)
        self._log_events()

    def _on_measurements(self, msg: JointState) -> None:
        assert self.runtime is not None
        self._publish(self.runtime.on_measurements(self._stamp(msg), msg.name, msg.position,
                                                   time.monotonic()))

    def _log_events(self) -> None:
        c, seen, log = self.runtime.counters, self._seen, self.get_logger()
        if c["trims"] != seen["trims"] or c["trim_failures"] != seen["trim_failures"]:
            rt = self.runtime
            if c["trim_failures"] != seen["trim_failures"]:
                log.error(f"trim failed: {rt.last_reset_reason}")
            else:
                log.info(f"model trimmed ({rt.last_reset_reason}); STALE for "
                         f"{rt.config.settle_time:g} s while it settles")
        if c["inputs_rejected"] != seen["inputs_rejected"]:
            log.warning(f"input sample rejected, last good inputs held: "
                        f"{self.runtime.last_input_error}", throttle_duration_sec=5.0)
        if c["factors_rejected"] != seen["factors_rejected"]:
            # refused at the step boundary (the inputs moved since the parameter call):
            # the parameters go back to the factors in use
            log.error(self.runtime.factor_error + "; parameters reverted")
            self._revert_factor_parameters()
        if c["steps_rejected"] != seen["steps_rejected"]:
            rep = self.runtime.last_report
            log.warning(f"model step rejected: {rep.message if rep else ''}",
                        throttle_duration_sec=5.0)
        self._seen = dict(c)

    def _revert_factor_parameters(self) -> None:
        assert self.runtime is not None
        f = self.runtime.factors
        self._reverting = True
        try:
            self.set_parameters([Parameter(f"correction.{k}", value=float(v))
                                 for k, v in f.as_dict().items()])
        finally:
            self._reverting = False
        self._factors = f
        self._publish_correction()

    def _qos_status(self) -> DiagnosticStatus:
        with self._qos_lock:
            events = dict(self._qos_events)
        ns = self.get_namespace().strip("/")
        hw = self._p("hardware_id") or ns or "gt_twin"
        return DiagnosticStatus(
            level=bytes([ERROR if events else OK]), name=f"{self.get_fully_qualified_name()}: qos",
            message="; ".join(events.values()) if events else "no QoS-incompatible peer seen",
            hardware_id=hw, values=[KeyValue(key=k, value=v) for k, v in events.items()])

    def _on_relearn(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        """``~/relearn``: the reference detectors take the last window as the reference."""
        rt = self.runtime
        ok, text = relearn_request(rt.monitor if rt is not None else None)
        response.success, response.message = ok, text
        self.get_logger().info(f"relearn: {text}")
        return response

    def _on_timer(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._wall.now().to_msg()
        rt = self.runtime
        if rt is None:  # start() is loading / compiling the model kernels
            ns = self.get_namespace().strip("/")
            since = time.monotonic() - self._starting_since
            msg.status = [DiagnosticStatus(
                level=bytes([STALE]), name=f"{self.get_fully_qualified_name()}: model",
                message=f"warming up: loading the model kernels for {since:.0f} s (the first "
                        "start after an install or a model change compiles them, ~30 s)",
                hardware_id=self._p("hardware_id") or ns or "gt_twin",
                values=[KeyValue(key="state", value="warming_up")])]
            self._diag_pub.publish(msg)
            return
        now = time.monotonic()
        msg.status = [diagnostic_status(d) for d in rt.diagnostics(now)] + [self._qos_status()]
        self._diag_pub.publish(msg)
        alarms = alarms_message(rt.monitor, rt.name, rt.hardware_id)
        if alarms is not None and alarms[0] != self._alarms_version:
            self._alarms_version = alarms[0]
            self._alarms_pub.publish(String(data=alarms[1]))
        age = rt.input_age(now)
        stale = rt.trimmed and (age is None or age > rt.config.stale_timeout)
        if stale and not self._was_stale:
            self.get_logger().warning(
                "inputs stale: no valid plant/inputs for "
                + (f"{age:.3g} s" if age is not None else "ever"))
        self._was_stale = stale


def main(args: list[str] | None = None) -> None:
    """Run one twin. The executor spins on the main thread from the start (/diagnostics
    says "warming up") while a worker thread loads the model (:meth:`TwinNode.start`), so
    SIGINT at any moment after ``rclpy.init`` exits 0 without a traceback."""
    import os
    import sys

    from rclpy._rclpy_pybind11 import RCLError

    node = executor = worker = None
    failure: list[BaseException] = []

    def start() -> None:
        try:
            node.start()
        except BaseException as exc:  # noqa: BLE001 - re-raised on the main thread
            failure.append(exc)

    try:
        rclpy.init(args=args)
        node = TwinNode(defer_start=True)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        worker = threading.Thread(target=start, daemon=True, name="twin-start")
        worker.start()
        while rclpy.ok() and not failure:
            executor.spin_once(timeout_sec=0.2)
        if failure:
            raise failure[0]
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():  # a real failure, not the context shut down by SIGINT
            raise
    finally:
        with contextlib.suppress(Exception):
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
        with contextlib.suppress(Exception):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown()
        if worker is not None and worker.is_alive():  # interrupted while compiling:
            sys.stdout.flush()  # do not finalise the interpreter under numba's compiler
            sys.stderr.flush()
            os._exit(0)


if __name__ == "__main__":
    main()
