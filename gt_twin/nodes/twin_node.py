"""``twin_node``: the gas-turbine digital twin as a ROS 2 node (a thin rclpy wrapper).

Subscribes ``plant/inputs`` and ``plant/measurements`` (sensor_msgs/JointState), publishes
``twin/measurements``, ``twin/residuals``, ``twin/state``, ``twin/correction`` (transient
local) and ``/diagnostics``; all logic lives in :class:`gt_twin.twin.runtime.TwinRuntime`,
which the in-process ``gt-twin replay`` runs too. It also subscribes the calibrator's
latched ``calibrator/diagnosis`` and names its effect on the active alarms that overlap the
diagnosed window (:mod:`gt_twin.twin.likely_effect`). Topic names are relative, so one twin
per unit runs under its namespace::

    ros2 run gt_twin twin_node --ros-args -r __ns:=/unit1 --params-file config/twin.yaml

A managed (lifecycle) node, the nav2 way: ``configure`` loads the engine, the calibration
and the model kernels; ``activate`` subscribes to the plant and enables the twin/* publishers;
``deactivate`` stops that data path; ``cleanup`` releases the model. ``autostart`` (default
true) runs configure + activate at start. See docs/twin.md for topics, QoS, parameters,
lifecycle and diagnostics.
"""

from __future__ import annotations

import array
import contextlib
import threading
import time
from collections.abc import Callable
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
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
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
from gt_twin.nodes.lifecycle import guard_change_state, lifecycle_state, reported_state
from gt_twin.security import publishers as sec_pub
from gt_twin.security import signing as sec
from gt_twin.twin.detectors import MonitorConfig
from gt_twin.twin.likely_effect import LikelyEffect
from gt_twin.twin.monitoring import ERROR, OK, STALE, WARN, DetectorConfig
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
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


def _exit_text(exc: BaseException) -> str:
    """The one-line message of a configuration error (SystemExit carries it as ``code``)."""
    return str(exc.code if isinstance(exc, SystemExit) else exc)


class TwinNode(LifecycleNode):
    """The twin node; ``**kwargs`` go to :class:`rclpy.node.Node` (context, namespace, ...).

    Lifecycle (docs/twin.md): the constructor declares the parameters, creates the twin/*
    publishers (lifecycle publishers: silent unless active), ``/diagnostics`` (reports in
    every state) and the lifecycle services ``~/change_state``, ``~/get_state``, ...;
    ``on_configure`` loads the engine, the calibration and the model kernels (the first
    time after an install: compiles them), ``on_activate`` subscribes to the plant.

    :meth:`start` = configure + activate; the constructor calls it when the ``autostart``
    parameter is true (default) unless ``defer_start``: :func:`main` then calls it in a
    worker thread while the executor already spins, so /diagnostics flows during the
    compilation and SIGINT at any moment ends cleanly. ``engine``: a sized
    :class:`Engine` of the node's ``engine_config`` to share (the fleet process sizes one
    for all its units); None: configure sizes one.
    """

    def __init__(self, node_name: str = "twin_node", *, defer_start: bool = False,
                 engine: Engine | None = None, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.runtime: TwinRuntime | None = None
        self.engine: Engine | None = None
        self._shared_engine = engine
        self._subs: list[Any] = []
        self._configuring_since: float | None = None  # monotonic s, while on_configure runs
        self.configure_error = ""  # why the last configure failed ('' none)
        self._starting = False  # start() is configuring
        guard_change_state(self)
        self._declare_parameters()
        self._factors = CorrectionFactors(**{n: self._p(f"correction.{n}")
                                             for n in FACTOR_NAMES})
        self._qos_events: dict[str, str] = {}  # topic -> what was incompatible (last)
        self._qos_lock = threading.Lock()
        opts = QoSOverridingOptions.with_default_policies
        self._pub = {
            topic: self.create_lifecycle_publisher(
                JointState, topic, qos, qos_overriding_options=opts(),
                event_callbacks=PublisherEventCallbacks(
                    incompatible_qos=lambda st, t=topic: self._incompatible(t, st, "offered")))
            for topic, qos in ((TOPIC_MEASUREMENTS, OUTPUT_QOS), (TOPIC_RESIDUALS, OUTPUT_QOS),
                               (TOPIC_STATE, OUTPUT_QOS), (TOPIC_CORRECTION, LATCHED_QOS))
        }
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", OUTPUT_QOS)
        # reference detectors (docs/monitoring.md): latched alarms, operator re-learn
        self._alarms_pub = self.create_publisher(String, "twin/alarms", LATCHED_QOS)
        self._alarms_version: Any = -1
        self.create_service(Trigger, "~/relearn", self._on_relearn)
        # the calibrator's diagnosis names the likely effect behind active alarms (issue 15)
        self._likely = LikelyEffect()
        self.create_subscription(String, "calibrator/diagnosis", self._on_diagnosis,
                                 LATCHED_QOS)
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
        if not defer_start and self._p("autostart"):
            self.start()

    @property
    def started(self) -> bool:
        """True once the node is active (the model runs, the plant is subscribed)."""
        return self.lifecycle_state == "active"

    @property
    def lifecycle_state(self) -> str:
        """The lifecycle state's label: unconfigured, inactive, active, finalized, ..."""
        return lifecycle_state(self)

    def start(self) -> None:
        """What ``autostart`` does: configure (unless configured) and activate. A failed
        transition raises SystemExit with the one-line reason."""
        if self.lifecycle_state == "unconfigured":
            self._configuring_since = time.monotonic()
            self._starting = True
            try:
                ok = self.trigger_configure() == SUCCESS
            finally:
                self._starting = False
            if not ok:
                raise SystemExit(self.configure_error or "twin_node: configure failed")
        if self.lifecycle_state == "inactive" and self.trigger_activate() != SUCCESS:
            raise SystemExit("twin_node: activate failed")

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the engine, the calibration and the model kernels (no plant data yet)."""
        t0 = time.monotonic()
        self._configuring_since = self._configuring_since or t0
        self.configure_error = ""
        self.get_logger().info("loading the model kernels (the first start after an install "
                               "or a model change compiles them unless `gt-twin warmup` "
                               "ran: ~30-60 s)")
        try:
            self._reload_calibration()
            self._declare_engine_parameters()
            runtime = self._make_runtime()
            if self._p("reference"):
                method = self._p("reference_method")
                if method not in ("mewma", "ewma", "cusum"):
                    raise SystemExit(f"twin_node: reference_method {method!r}: use 'mewma', "
                                     "'ewma' or 'cusum'")
                try:
                    learn_for_runtime(runtime, self._p("reference"),
                                      MonitorConfig(method=method))
                except (GtTwinError, OSError, ValueError) as exc:  # one line, no traceback
                    raise SystemExit(f"twin_node: reference: {exc}") from None
            runtime.warm_up()
        except (SystemExit, GtTwinError, OSError, ValueError) as exc:
            self.configure_error = _exit_text(exc)
            if not self._starting:  # start() raises it as the process's one error line
                self.get_logger().error(f"configure failed: {self.configure_error}")
            self.engine = None
            return FAILURE
        finally:
            self._configuring_since = None
        self.warm_up_s = time.monotonic() - t0
        self._seen = dict(runtime.counters)
        self.runtime = runtime
        self.get_logger().info(
            f"configured: {type(runtime.model).__name__} model loaded in "
            f"{self.warm_up_s:.1f} s")
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the twin/* publishers, then subscribe to the plant."""
        ret = super().on_activate(state)  # the lifecycle publishers
        if ret != SUCCESS:
            return ret
        self._subscribe()
        self._publish_correction()
        rt = self.runtime
        self.get_logger().info(
            f"{type(rt.model).__name__} twin ready ({rt.mode} mode, dstep "
            f"{rt.model.dstep:g} s, factors from {rt.calibration.source}; model kernels "
            f"loaded in {self.warm_up_s:.1f} s); waiting for plant/inputs"
            + (" and the shaft speed n on plant/measurements" if rt.grid else ""))
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the data path: unsubscribe from the plant, silence twin/*."""
        self._unsubscribe()
        self.get_logger().info("inactive: plant unsubscribed, twin/* silent (model kept)")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the runtime and the engine (a new configure reloads the calibration)."""
        self._release()
        self.get_logger().info("cleaned up: model released")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._timer.cancel()  # finalized: no more /diagnostics from this node
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error(f"lifecycle error from state {state.label}; model released")
        self._release()
        return SUCCESS  # -> unconfigured

    def _release(self) -> None:
        self._unsubscribe()
        self.runtime = None
        self.engine = None

    def _subscribe(self) -> None:
        """The plant subscriptions (the data path)."""
        # messages the middleware reports lost (where the RMW supports the event) are
        # counted; the runtime also counts holes in the plant stamps (docs/twin.md).
        # qos_overriding_options: e.g. -p qos_overrides./unit1/plant/inputs.subscription.
        # reliability:=best_effort matches a SensorDataQoS plant publisher.
        opts = QoSOverridingOptions.with_default_policies
        for topic, cb, lost in (("plant/inputs", self._on_inputs, "dds_lost_inputs"),
                                ("plant/measurements", self._on_measurements,
                                 "dds_lost_measurements")):
            self._subs.append(self.create_subscription(
                JointState, topic, cb, PLANT_QOS, qos_overriding_options=opts(),
                event_callbacks=SubscriptionEventCallbacks(
                    message_lost=lambda st, k=lost: self._lost(k, st),
                    incompatible_qos=lambda st, t=topic: self._incompatible(t, st,
                                                                           "requested"))))

    def _unsubscribe(self) -> None:
        subs, self._subs = self._subs, []
        for sub in subs:
            self.destroy_subscription(sub)

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        dp = self.declare_parameter
        dp("autostart", True, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, read_only=True, description=(
                "configure and activate at start (lifecycle); false: stay unconfigured "
                "until ~/change_state (a lifecycle manager) says so")))
        dp("model", "icv", _str("dynamic model: 'icv' (inter-component volumes) or 'cmf'",
                                constraints="icv | cmf"))
        dp("mode", "grid", _str(
            "operating mode: 'grid' (default; a grid-connected unit: the measured shaft speed "
            "n of plant/measurements, or of plant/inputs when there, is the boundary "
            "condition, the generator power Ngen is simulated and compared with plant/inputs' "
            "Ngen; twin/residuals carry T3 P3 T7 P7 Ngen) or 'island' (the paper's: Ngen in, "
            "n integrated and compared; T3 P3 T7 P7 n)", constraints="grid | island"))
        dp("engine_config", "", _str("engine YAML; empty: the installed pg9171e.yaml"))
        self._declare_security_parameters()
        dp("calibration_file", "", _str("correction factors YAML or calibration record; "
                                        "empty: defaults (or correction.* parameters)"))
        cal = self.get_parameter("calibration_file").value
        self._calibration = CalibrationInfo()
        base = CorrectionFactors()
        if cal:
            try:
                base, self._calibration = self._load_calibration_file(cal)
            except (GtTwinError, OSError, ValueError) as exc:  # one line, no traceback
                raise SystemExit(f"twin_node: calibration_file: {exc}") from None
        self._file_factors = base
        for name in FACTOR_NAMES:
            lo, hi = BOUNDS[name]
            dp(f"correction.{name}", getattr(base, name),
               _float(f"correction factor {name} (Table 4 range; effective at the next "
                      "step boundary, blended over factor_ramp)", lo, hi))
        dp("reference", "", _str("healthy reference bag, or a calibration record (the "
                                 "calibrator's: its reference window and factors): "
                                 "residuals judged against it "
                                 "(docs/monitoring.md); empty: the detectors learn as before"))
        dp("reference_method", "mewma", _str(
            "with a reference: the detector that raises the alarms: 'mewma' (default; the "
            "unit's MEWMA, naming the channels that carry it: one false-alarm rate for the "
            "unit), 'ewma' or 'cusum' (per channel); all three are in the status",
            constraints="mewma | ewma | cusum"))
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

    def _reload_calibration(self) -> None:
        """Re-read ``calibration_file`` at configure: the factors whose parameters still
        hold the file's previous values follow the file; parameters set since stay."""
        cal = self.get_parameter("calibration_file").value
        if not cal:
            return
        try:
            base, info = load_calibration(cal)
        except (GtTwinError, OSError, ValueError) as exc:
            raise SystemExit(f"twin_node: calibration_file: {exc}") from None
        follow = [Parameter(f"correction.{n}", value=float(getattr(base, n)))
                  for n in FACTOR_NAMES
                  if self._p(f"correction.{n}") == getattr(self._file_factors, n)
                  and getattr(base, n) != getattr(self._file_factors, n)]
        self._file_factors, self._calibration = base, info
        if follow:
            self._reverting = True  # not a user change: no runtime request, no check
            try:
                self.set_parameters(follow)
            finally:
                self._reverting = False
        self._factors = CorrectionFactors(**{n: self._p(f"correction.{n}")
                                             for n in FACTOR_NAMES})

    def _declare_engine_parameters(self) -> None:
        """Size the engine (its first use compiles numba kernels) and declare the parameters
        whose defaults come from it (once); called by :meth:`on_configure`."""
        try:
            self.engine = self._shared_engine or Engine(
                self.get_parameter("engine_config").value or None)
        except GtTwinError as exc:
            raise SystemExit(f"twin_node: engine_config: {exc}") from exc
        e = self.engine

        def dp(name: str, value: float, desc: ParameterDescriptor) -> None:
            if not self.has_parameter(name):
                self.declare_parameter(name, value, desc)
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
        self._security_startup_check(factors)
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
        if not self._reverting:
            why = self._security_check(params)
            if why:
                return SetParametersResult(successful=False, reason=why)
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
            if self._configuring_since is not None:
                return SetParametersResult(successful=False, reason=(
                    "the twin is starting (loading the model kernels); try again when "
                    "/diagnostics no longer reports 'warming up'"))
            return SetParametersResult(successful=False, reason=(
                f"the twin is {self.lifecycle_state} (no model loaded); configure it "
                "first (lifecycle ~/change_state)"))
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
        if not self._reverting:
            self._apply_record(params)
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
        if self.runtime is None:  # released under a callback already queued
            return
        out = self.runtime.on_inputs(self._stamp(msg), msg.name, msg.position,
                                     time.monotonic())
        self._publish(out)
        self._log_events()

    def _on_measurements(self, msg: JointState) -> None:
        if self.runtime is None:
            return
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

    def _lifecycle_status(self) -> DiagnosticStatus | None:
        """The single ``<node>: model`` status when the data path does not run (warming up,
        unconfigured, configure failed, inactive); None when active."""
        state = reported_state(self)
        since = self._configuring_since
        if since is not None:  # on_configure is loading / compiling the model kernels
            level, key = STALE, "warming_up"
            text = (f"warming up: loading the model kernels for "
                    f"{time.monotonic() - since:.0f} s (the first start after an install or "
                    "a model change compiles them, ~30 s, unless `gt-twin warmup` ran)")
        elif state == "active" and self.runtime is not None:
            return None
        elif self.configure_error:
            level, key = ERROR, "configure_failed"
            text = f"unconfigured: configure failed: {self.configure_error}"
        elif state == "inactive":
            level, key = WARN, "inactive"
            text = ("inactive (lifecycle): model loaded, data path stopped (plant not "
                    "subscribed, twin/* silent); activate it through ~/change_state")
        else:
            level, key = WARN, state
            text = (f"{state} (lifecycle): no model loaded; configure and activate it "
                    "through ~/change_state")
        ns = self.get_namespace().strip("/")
        values = [KeyValue(key="state", value=key), KeyValue(key="lifecycle_state",
                                                              value=state)]
        if self.runtime is not None:
            values += [KeyValue(key=k, value=str(v)) for k, v in self.runtime.counters.items()]
        return DiagnosticStatus(
            level=bytes([level]), name=f"{self.get_fully_qualified_name()}: model",
            message=text, hardware_id=self._p("hardware_id") or ns or "gt_twin",
            values=values)

    def _on_relearn(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        """``~/relearn``: the reference detectors take the last window as the reference."""
        rt = self.runtime
        ok, text = relearn_request(rt.monitor if rt is not None else None)
        response.success, response.message = ok, text
        self.get_logger().info(f"relearn: {text}")
        return response

    def _on_diagnosis(self, msg: String) -> None:
        """``calibrator/diagnosis``: keep the likely effect it names (or none)."""
        why = self._likely.update(msg.data)
        if why:
            self.get_logger().warning(why)

    def _on_timer(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._wall.now().to_msg()
        rt = self.runtime
        idle = self._lifecycle_status()
        if idle is not None or rt is None:
            msg.status = [idle] if idle is not None else []
            self._diag_pub.publish(msg)
            return
        now = time.monotonic()
        diags = self._likely.annotate(rt.diagnostics(now), rt.monitor, rt.name)
        msg.status = [diagnostic_status(d) for d in diags] + [
            self._qos_status(), self._security_status(now)]
        self._diag_pub.publish(msg)
        alarms = alarms_message(rt.monitor, rt.name, rt.hardware_id)
        if alarms is not None and (alarms[0], self._likely.version) != self._alarms_version:
            self._alarms_version = (alarms[0], self._likely.version)
            self._alarms_pub.publish(String(data=self._likely.alarms_json(alarms[1],
                                                                          rt.monitor)))
        age = rt.input_age(now)
        stale = rt.trimmed and (age is None or age > rt.config.stale_timeout)
        if stale and not self._was_stale:
            self.get_logger().warning(
                "inputs stale: no valid plant/inputs for "
                + (f"{age:.3g} s" if age is not None else "ever"))
        self._was_stale = stale

    # ------------------------------------------------------------------ security
    # Who may change the twin (docs/security.md); the logic is in gt_twin.security.
    def _declare_security_parameters(self) -> None:
        """factor_source, trusted_public_key, unit_id, allowed_publishers,
        calibration_record; builds the record policy and the publisher watch."""
        dp = self.declare_parameter
        dp("factor_source", "parameters", _str(
            "who may change the correction factors: 'parameters' (lab: correction.* "
            "parameters and calibration_record) or 'signed_records' (plant network: only "
            "calibration records signed by trusted_public_key, for this unit and engine)",
            constraints="parameters | signed_records"))
        dp("trusted_public_key", "", _str(
            "the calibrator's public key, 'ed25519:<base64>' (gt-twin keygen); required by "
            "signed_records; when set, records are verified in the lab profile too"))
        dp("unit_id", "", _str("unit a record must be for (its identity.unit_id); empty: "
                               "the namespace, e.g. unit1"))
        dp("allowed_publishers", [""], ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True, description=(
                "fully qualified node names allowed to publish plant/inputs and "
                "plant/measurements (e.g. /unit1/plant_bridge); [''] (default): any, each "
                "topic's publisher set is still watched on /diagnostics")))
        dp("calibration_record", "", _str(
            "YAML text of a calibration record to apply (what calibrator_node pushes with "
            "push:=record); verified before use, refused with the reason otherwise",
            read_only=False))
        if self._p("calibration_record"):
            raise SystemExit("twin_node: calibration_record is for records pushed at run "
                             "time; give a record at start as calibration_file")
        source = self._p("factor_source")
        if source not in ("parameters", "signed_records"):
            raise SystemExit(f"twin_node: factor_source {source!r}: use 'parameters' or "
                             "'signed_records'")
        key_text = str(self._p("trusted_public_key")).strip()
        unit = str(self._p("unit_id")).strip() or self.get_namespace().strip("/")
        try:
            key = sec.parse_public_key(key_text) if key_text else None
            engine = sec.engine_identity(self._p("engine_config") or None)
        except GtTwinError as exc:
            raise SystemExit(f"twin_node: {exc}") from None
        if source == "signed_records" and (key is None or not unit):
            raise SystemExit("twin_node: factor_source signed_records needs "
                             "trusted_public_key and a unit_id (or a namespace)")
        self._production = source == "signed_records"
        self._policy = sec.RecordPolicy(public_key=key, unit_id=unit, engine=engine)
        self._sec_log = sec_pub.SecurityLog()
        self._sec_profile = {"factor_source": source, "unit_id": unit, "engine": engine,
                             "trusted_key_id": sec.key_id(key) if key is not None else "none"}
        self._record_pending: tuple[str, Any] | None = None
        allowed = [a for a in self._p("allowed_publishers") if str(a).strip()]
        self._pub_watch = sec_pub.PublisherWatch(
            [self.resolve_topic_name(t) for t in ("plant/inputs", "plant/measurements")],
            allowed)

    def _load_calibration_file(self, path: str) -> tuple[CorrectionFactors, CalibrationInfo]:
        """calibration_file: as before in the lab profile without a trusted key; verified
        (signature, unit, engine) under signed_records or with trusted_public_key."""
        if not self._policy.signed:
            return load_calibration(path)
        data = sec.read_record(path)
        factors, info, kid = sec.verified_calibration(data, self._policy, path)
        self._policy.accepted(data)
        self._sec_log.applied(f"{path} (key {kid})")
        return factors, info

    def _security_startup_check(self, factors: CorrectionFactors) -> None:
        """signed_records: correction.* from a params file / overrides are refused too."""
        if self._production and factors != self._file_factors:
            raise SystemExit("twin_node: factor_source signed_records: correction.* "
                             "parameters may not be set; the factors come from a signed "
                             "calibration_file or calibration_record")

    def _security_check(self, params: list[Parameter]) -> str:
        """'' when the set may go on; else why it is refused (logged, on /diagnostics)."""
        factor = [p.name for p in params if p.name.startswith("correction.")]
        record = next((p for p in params if p.name == "calibration_record"), None)
        why = ""
        if factor and self._production:
            why = (f"factor_source is signed_records: {', '.join(factor)} refused; factors "
                   "change only through a signed calibration record (calibration_record)")
        elif factor and record is not None and record.value:
            why = "calibration_record and correction.* in one set; send one or the other"
        elif record is not None and record.value:
            if self.runtime is None:
                return ("the twin is starting (loading the model kernels); try again when "
                        "/diagnostics no longer reports 'warming up'")
            try:
                data = sec.parse_record_text(str(record.value))
                factors, info, kid = sec.verified_calibration(data, self._policy,
                                                              "calibration_record")
                bad = self.runtime.check_factors(factors)
                if bad:
                    raise sec.RecordRefusedError(f"record factors refused: {bad}")
            except sec.RecordRefusedError as exc:
                why = f"calibration record refused: {exc}"
            else:
                self._record_pending = (str(record.value), (data, factors, info, kid))
        if why:
            self._sec_log.refuse(why, time.monotonic())
            self.get_logger().error(why)
        return why

    def _apply_record(self, params: list[Parameter]) -> None:
        """Use an accepted calibration_record (verified in :meth:`_security_check`); the
        correction.* parameters follow it."""
        record = next((p for p in params if p.name == "calibration_record"), None)
        pending, self._record_pending = self._record_pending, None
        rt = self.runtime
        if record is None or not record.value or pending is None or rt is None \
                or pending[0] != record.value:
            return
        data, factors, info, kid = pending[1]
        info.source = f"calibration_record ({'key ' + kid if kid else 'unsigned'})"
        info.applied_s = time.monotonic()
        rt.set_calibration(factors, info)
        self._policy.accepted(data)
        self._sec_log.applied(f"record created {data.get('created', '?')} "
                              f"({'key ' + kid if kid else 'unsigned'})")
        self._reverting = True
        try:
            self.set_parameters([Parameter(f"correction.{k}", value=float(v))
                                 for k, v in factors.as_dict().items()])
        finally:
            self._reverting = False
        self._factors = factors
        if not rt.trimmed:
            self._publish_correction()
        self.get_logger().info(f"calibration record applied ({info.source}; effective at "
                               "the next step boundary)")

    def _security_status(self, now: float) -> DiagnosticStatus:
        """``<node>: security``: profile, refused writes, publishers of the plant topics."""
        for topic in self._pub_watch.topics:
            try:
                infos = self.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - graph query during shutdown
                continue
            names = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]
            self._pub_watch.update(topic, names, now)
        ns = self.get_namespace().strip("/")
        return diagnostic_status(sec_pub.security_status(
            f"{self.get_fully_qualified_name()}: security", self._p("hardware_id") or ns
            or "gt_twin", self._sec_profile, self._sec_log, self._pub_watch, now))


def main(args: list[str] | None = None) -> None:
    """Run one twin (:func:`run_twins`)."""
    run_twins(lambda: [TwinNode(defer_start=True)], args)


def run_twins(make_nodes: Callable[[], list[TwinNode]], args: list[str] | None = None
              ) -> None:
    """``rclpy.init(args)``, ``make_nodes()`` (``defer_start=True`` nodes), then spin them
    on one SingleThreadedExecutor on this thread from the start (/diagnostics says "warming
    up") while a worker thread configures and activates, one after the other, those with
    ``autostart`` (:meth:`TwinNode.start`; the others wait for a lifecycle manager). SIGINT
    at any moment after ``rclpy.init`` exits 0 without a traceback; a failed start exits
    with its one-line reason."""
    import os
    import sys

    from rclpy._rclpy_pybind11 import RCLError

    nodes: list[TwinNode] = []
    executor = worker = None
    failure: list[BaseException] = []

    def start() -> None:
        try:
            for node in nodes:
                if node.get_parameter("autostart").value:
                    node.start()
        except BaseException as exc:  # noqa: BLE001 - re-raised on the main thread
            failure.append(exc)

    try:
        rclpy.init(args=args)
        nodes.extend(make_nodes())
        executor = SingleThreadedExecutor()
        for node in nodes:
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
        for node in nodes:
            with contextlib.suppress(Exception):  # lifecycle shutdown (on_shutdown)
                if node.lifecycle_state in ("unconfigured", "inactive", "active"):
                    node.trigger_shutdown()
            with contextlib.suppress(Exception):
                node.destroy_node()
        rclpy.try_shutdown()
        if worker is not None and worker.is_alive():  # interrupted while compiling:
            sys.stdout.flush()  # do not finalise the interpreter under numba's compiler
            sys.stderr.flush()
            os._exit(0)


if __name__ == "__main__":
    main()
