"""calibrator_node: recalibrates the twin from recorded plant bags (docs/calibrator.md).

Every ``period`` seconds and on ``~/recalibrate`` (std_srvs/Trigger) a run starts on a
worker thread (one at a time; the executor keeps serving services, timers and diagnostics):
it reads the correction factors in use from ``<target_node>/get_parameters``, runs
:class:`gt_twin.calibration.runtime.CalibratorRuntime` (incremental: a :class:`BagCache`
shared by the runs remembers what was read), and on acceptance pushes the new factors in
one ``<target_node>/set_parameters_atomically`` call (``correction.<factor>``), waits until
the twin's latched ``twin/correction`` shows them, and only then writes the calibration
record. The outcome of the last run: ``calibrator/status`` (latched
diagnostic_msgs/DiagnosticStatus) and ``/diagnostics``.

After each run (accepted or not; ``diagnose`` true) the same worker thread diagnoses the
newest ``diagnosis_window`` s against the last accepted reference (the window the record in
force at the run's start was fitted on, with its factors):
:meth:`CalibratorRuntime.diagnose_newest`; the verdict goes to ``calibrator/diagnosis``
(latched std_msgs/String, JSON) and to a second status ``<node>: diagnosis`` on
``/diagnostics``. The next run waits until the diagnosis is done.

A managed (lifecycle) node: ``configure`` loads the engine and reads the calibration record
and creates the clients of the twin, ``activate`` starts the run timer and lets
``~/recalibrate`` start runs (refused otherwise), ``deactivate`` stops them (a run in
progress finishes but pushes nothing), ``cleanup`` releases the engine and the bag cache.
``autostart`` (default true) configures and activates at start. See docs/calibrator.md.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    Parameter,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
    SetParametersResult,
)
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.validate_topic_name import validate_topic_name
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gt_twin.calibration.runtime import (
    CHANNELS,
    MODES,
    OPTIMIZERS,
    PRIORS,
    SPLITS,
    BagCache,
    CalibrationOutcome,
    CalibratorConfig,
    CalibratorRuntime,
    DiagnosisOutcome,
    factors_from_values,
    loss_note,
    one_line,
    reference_of_record,
)
from gt_twin.errors import ConfigError, GtTwinError, InputError
from gt_twin.model.correction import FACTOR_NAMES, CorrectionFactors
from gt_twin.nodes.lifecycle import guard_change_state, lifecycle_state, reported_state
from gt_twin.security import signing as sec
from gt_twin.twin.monitoring import ERROR, LEVEL_NAMES, OK, WARN

RuntimeFactory = Callable[[CalibratorConfig, Any], CalibratorRuntime]
_D = ParameterType.PARAMETER_DOUBLE
_I = ParameterType.PARAMETER_INTEGER
_S = ParameterType.PARAMETER_STRING
_B = ParameterType.PARAMETER_BOOL
BIG = 1.0e9

# name -> (default, type, description, range (lo, hi) or None)
PARAMETERS: dict[str, tuple[Any, int, str, tuple[float, float] | None]] = {
    "autostart": (True, _B, "configure and activate at start (lifecycle); false: stay "
                  "unconfigured until ~/change_state (a lifecycle manager) says so", None),
    "bag_path": ("bags", _S, "folder that `ros2 bag record -s mcap` writes into (or one bag)",
                 None),
    "bag_namespace": ("*", _S, "namespace of the plant topics in the bags; '*' any", None),
    "period": (3600.0, _D, "s between automatic runs; 0 disables the timer", (0.0, BIG)),
    "window": (21600.0, _D, "s of the newest plant data read", (1.0, BIG)),
    "allow_truncated": (True, _B, "use the intact part of truncated or damaged bags", None),
    "steady_window": (60.0, _D, "s averaged into one steady operating point", (1.0, 3600.0)),
    "steady_min_samples": (5, _I, "measurements a steady window needs", (2, 100000)),
    "min_points": (8, _I, "steady points required for a run", (3, 100000)),
    "max_points": (60, _I, "cap on the points used (evenly thinned); 0 no cap", (0, 100000)),
    "holdout": (0.25, _D, "fraction of the points held out for the acceptance test",
                (0.01, 0.5)),
    "split": ("newest", _S, "held-out selection: " + " | ".join(SPLITS), None),
    "split_seed": (0, _I, "seed of split=random", (0, 2**31 - 1)),
    "mode": ("grid", _S, "grid: n in, T3 P3 T7 P7 Ngen compared | island: the paper's, n "
             "compared (" + " | ".join(MODES) + ")", None),
    "prior": ("map", _S, "MAP prior in the polish: " + " | ".join(PRIORS), None),
    "optimizer": ("midbo", _S, "global search: " + " | ".join(OPTIMIZERS), None),
    "iters": (50, _I, "optimizer iterations", (1, 100000)),
    "pop": (40, _I, "optimizer population", (4, 100000)),
    "runs": (1, _I, "independent optimizer runs (best kept)", (1, 1000)),
    "seed": (0, _I, "optimizer seed", (0, 2**31 - 1)),
    "polish": (True, _B, "bounded least-squares polish after the search", None),
    "min_improvement": (0.05, _D, "required relative held-out improvement", (0.0, 0.99)),
    "max_holdout_error": (0.01, _D, "largest accepted held-out objective F (fraction)",
                          (1e-9, 1.0)),
    "record_path": ("calibration/record.yaml", _S, "calibration record (YAML, atomic)", None),
    "engine_config": ("", _S, "engine YAML; '' the packaged default", None),
    "target_node": ("twin_node", _S, "twin node receiving correction.<factor>", None),
    "service_timeout": (5.0, _D, "s to wait for the twin's parameter services",
                        (0.1, 600.0)),
    "verify_timeout": (60.0, _D, "s to wait for the twin's twin/correction to show pushed "
                       "factors (it announces them at its next model step)", (0.1, 3600.0)),
    "diagnostics_period": (1.0, _D, "s between /diagnostics messages", (0.05, 3600.0)),
    "hardware_id": ("", _S, "DiagnosticStatus.hardware_id; '' the unit namespace (as "
                    "twin_node: the target's or this node's namespace)", None),
    # who may change the twin (docs/security.md)
    "signing_key": ("", _S, "Ed25519 private key (PEM, mode 0600, gt-twin keygen) that "
                    "signs every record; '' unsigned records", None),
    "push": ("parameters", _S, "how accepted factors reach the twin: parameters (the 12 "
             "correction.* in one atomic set) | record (the signed record as the twin's "
             "calibration_record; for a twin with factor_source signed_records)", None),
    "unit_id": ("", _S, "unit named in the record's identity; '' the target's namespace "
                "(twin_node's unit_id rule)", None),
    # what changed since the last accepted reference (docs/calibrator.md "Diagnosis")
    "diagnose": (True, _B, "after each run diagnose the newest window against the last "
                 "accepted reference (calibrator/diagnosis); false: off", None),
    "diagnosis_window": (1800.0, _D, "s of the newest data diagnosed", (1.0, BIG)),
    "diagnosis_min_window": (600.0, _D, "s of data since the reference a diagnosis needs",
                             (1.0, BIG)),
    "diagnosis_workers": (1, _I, "processes of the diagnosis's candidate fits (1: the "
                          "worker thread)", (1, 64)),
}
for _ch in CHANNELS:
    PARAMETERS[f"steady_tol.{_ch}"] = (
        0.0, _D, f"peak-to-peak/mean limit of {_ch} in a steady window; 0 the default",
        (0.0, 1.0))
_CONFIG_KEYS = ("window", "allow_truncated", "steady_window", "steady_min_samples",
                "min_points", "max_points", "holdout", "split", "split_seed", "optimizer",
                "iters", "pop", "runs", "seed", "polish", "min_improvement",
                "max_holdout_error", "record_path", "engine_config", "bag_path", "mode",
                "prior", "diagnose", "diagnosis_window", "diagnosis_min_window",
                "diagnosis_workers")


def _descriptor(name: str, ptype: int, text: str, rng: tuple[float, float] | None
                ) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, type=ptype, description=text)
    if rng is not None and ptype == _D:
        d.floating_point_range = [FloatingPointRange(from_value=float(rng[0]),
                                                     to_value=float(rng[1]))]
    elif rng is not None and ptype == _I:
        d.integer_range = [IntegerRange(from_value=int(rng[0]), to_value=int(rng[1]))]
    return d


@dataclass(frozen=True)
class RunStatus:
    """What /diagnostics reports about the last run."""

    run: int = 0
    trigger: str = ""
    started: float = 0.0  # UTC epoch s
    finished: float = 0.0
    code: str = "none"
    reason: str = "no run yet"
    level: int = OK
    accepted: bool = False
    applied: bool = False
    heldout_current: float = math.nan
    heldout_new: float = math.nan
    n_points: int = 0
    n_fit: int = 0
    n_holdout: int = 0
    wall_s: float = 0.0
    data_lost: str = "none"
    record_path: str = ""
    verified: bool = False
    factors: tuple[tuple[str, float], ...] = ()  # the twin's factors after the run
    files: tuple[tuple[str, int], ...] = ()  # BagCache counts: files read / reused / ...
    data_window: tuple[float, float] | None = None  # plant time s of the data used


LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _iso(t: float) -> str:
    if not t:
        return ""
    return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec="seconds")


def _record_time(path: Path) -> float | None:
    """UTC epoch of an existing calibration record (its 'applied' or creation time)."""
    try:
        data = yaml.safe_load(path.read_text())
        stamp = (data.get("applied") or {}).get("time_utc") or data.get("time_utc") \
            or data.get("created")
        return datetime.fromisoformat(str(stamp)).timestamp()
    except (OSError, yaml.YAMLError, AttributeError, TypeError, ValueError):
        return None


def check_record(path: Path) -> tuple[float | None, str]:
    """(calibration time, '') of an existing record, (None, '') when there is none, or
    (None, one-line reason) when it is unreadable (not YAML, not UTF-8, no valid factors)."""
    if not path.exists():
        return None, ""
    try:
        CorrectionFactors.load(path)
    except (ConfigError, InputError, OSError, UnicodeDecodeError, ValueError,
            TypeError) as exc:
        why = " ".join(str(exc).split())
        return None, (f"calibration record {path} is unreadable ({why[:300]}); starting "
                      "from defaults (no calibration time; the next accepted run rewrites it)")
    return _record_time(path), ""


def _correction_topic(target: str) -> str:
    """``twin/correction`` beside ``target`` (a relative or absolute node name)."""
    ns, _, _ = target.rstrip("/").rpartition("/")
    return f"{ns}/twin/correction" if ns or target.startswith("/") else "twin/correction"


SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class CalibratorNode(LifecycleNode):
    """Runs recalibrations off the executor thread and pushes accepted factors to the twin.

    ``runtime_factory(config, engine)`` builds the runtime of a run (tests inject one; the
    engine is then not loaded at configure); ``**kwargs`` go to :class:`rclpy.node.Node`
    (context, namespace, parameter_overrides). Lifecycle: see the module docstring.
    """

    def __init__(self, node_name: str = "calibrator_node", *,
                 runtime_factory: RuntimeFactory | None = None, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        guard_change_state(self)
        for name, (default, ptype, text, rng) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(name, ptype, text, rng))
        try:
            self._config()  # fail fast on an invalid parameter set
            self._signing_key()
        except ConfigError:
            super().destroy_node()
            raise
        self._factory: RuntimeFactory | None = runtime_factory
        self._cache = BagCache()  # what earlier runs read (incremental; docs/calibrator.md)
        self._engine: tuple[str, Any] | None = None  # (engine_config, Engine)
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._runs = 0
        self._last = RunStatus()  # the last finished run
        self._active: RunStatus | None = None  # the run in progress
        self._diag: DiagnosisOutcome | None = None  # the last diagnosis of the newest window
        self._diag_run = 0  # the run whose diagnosis is in progress (0: none)
        self._closing = False
        self._calibrated_at: float | None = None
        self.configure_error = ""
        self._starting = False
        # twin/correction of the target as last received: (sequence number, {factor: value})
        self._corr = threading.Condition()
        self._corr_seq, self._corr_values = 0, {}
        self._corr_sub = None

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos)
        self._status_pub = self.create_publisher(
            DiagnosticStatus, "calibrator/status", LATCHED,
            qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self._diag_json_pub = self.create_publisher(
            String, "calibrator/diagnosis", LATCHED,
            qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_service(Trigger, "~/recalibrate", self._on_recalibrate)
        self._get_client = self._set_client = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)  # timers: not sim time
        self._run_timer = self._diag_timer = None
        self._reset_timers()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._parameters_set)
        if self.get_parameter("autostart").value:
            self._starting = True  # a failure is raised (main: one line), not logged
            try:
                ok = self.trigger_configure() == SUCCESS
            finally:
                self._starting = False
            if not ok:
                super().destroy_node()
                raise ConfigError(self.configure_error or "configure failed")
            self.trigger_activate()
        else:
            self._publish_status()

    @property
    def lifecycle_state(self) -> str:
        """The lifecycle state's label: unconfigured, inactive, active, finalized, ..."""
        return lifecycle_state(self)

    @property
    def engine(self) -> Any:
        """The engine loaded at configure (None when unconfigured or a factory is used)."""
        return self._engine[1] if self._engine else None

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read the calibration record, load the engine, create the twin's clients."""
        self.configure_error = ""
        record = Path(self.get_parameter("record_path").value)
        self._calibrated_at, note = check_record(record)
        if note:
            self.get_logger().error(note)
            self._last = RunStatus(code="record_unreadable", level=WARN, reason=note,
                                   record_path=str(record))
        if self._factory is None and self._engine is None:
            cfg = self._config()
            try:
                from gt_twin.model.engine import Engine

                self._engine = (cfg.engine_config, Engine(cfg.engine_config or None))
            except (GtTwinError, OSError, ValueError) as exc:
                self.configure_error = f"engine_config: {exc}"
                if not self._starting:
                    self.get_logger().error(f"configure failed: {self.configure_error}")
                return FAILURE
        self._make_clients(self.get_parameter("target_node").value)
        self._publish_status()
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the run timer; ~/recalibrate starts runs from now on."""
        ret = super().on_activate(state)
        self._reset_timers(activating=True)
        self._publish_status()
        self.get_logger().info(
            f"calibrating {self.get_parameter('target_node').value} from "
            f"{self.get_parameter('bag_path').value} every "
            f"{self.get_parameter('period').value:g} s (0: on ~/recalibrate only)")
        return ret

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the run timer; a run in progress finishes without pushing anything."""
        ret = super().on_deactivate(state)
        self._reset_timers()
        self._publish_status()
        self.get_logger().info("inactive: no runs (a run in progress pushes nothing)")
        return ret

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the engine, the bag cache and the twin's clients."""
        self._release()
        self._publish_status()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS  # -> unconfigured

    def _release(self) -> None:
        for client in (self._get_client, self._set_client):
            if client is not None:
                self.destroy_client(client)
        if self._corr_sub is not None:
            self.destroy_subscription(self._corr_sub)
        self._get_client = self._set_client = self._corr_sub = None
        self._engine = None
        self._cache = BagCache()
        self._reset_timers()

    # ------------------------------------------------------------------ parameters
    def _config(self, overrides: Sequence[Any] = ()) -> CalibratorConfig:
        """The run configuration from the parameters (``overrides``: rclpy Parameters)."""
        values = {n: self.get_parameter(n).value for n in PARAMETERS}
        values.update({p.name: p.value for p in overrides if p.name in PARAMETERS})
        ns = str(values["bag_namespace"])
        tol = {ch: float(values[f"steady_tol.{ch}"]) for ch in CHANNELS
               if float(values[f"steady_tol.{ch}"]) > 0.0}
        target = str(values["target_node"]).rstrip("/")
        try:
            validate_topic_name(f"{target}/set_parameters", is_service=True)
        except Exception as exc:  # noqa: BLE001 - rclpy's InvalidTopicNameException
            raise ConfigError(f"target_node {target!r} is not a valid node name: {exc}") \
                from exc
        return CalibratorConfig(namespace=None if ns == "*" else ns, steady_rel_tol=tol,
                                **{k: values[k] for k in _CONFIG_KEYS})

    def _validate_parameters(self, params: list[Any]) -> SetParametersResult:
        active = self._active
        if active is not None and any(p.name == "target_node" for p in params):
            return SetParametersResult(successful=False, reason=(
                f"run {active.run} is in progress with target_node "
                f"{self.get_parameter('target_node').value!r}; change it when the run has "
                "finished (calibrator/status shows state idle)"))
        try:
            self._config(params)
            self._signing_key(params)
        except (ConfigError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _parameters_set(self, params: list[Any]) -> None:
        names = {p.name for p in params}
        if "target_node" in names and self._get_client is not None:  # configured
            self._make_clients(self.get_parameter("target_node").value)
        if names & {"period", "diagnostics_period"}:
            self._reset_timers()

    def _make_clients(self, target: str) -> None:
        for client in (self._get_client, self._set_client):
            if client is not None:
                self.destroy_client(client)
        if self._corr_sub is not None:
            self.destroy_subscription(self._corr_sub)
        target = target.rstrip("/")
        self._get_client = self.create_client(GetParameters, f"{target}/get_parameters")
        self._set_client = self.create_client(SetParametersAtomically,
                                              f"{target}/set_parameters_atomically")
        with self._corr:
            self._corr_values = {}
        self._corr_sub = self.create_subscription(JointState, _correction_topic(target),
                                                  self._on_correction, LATCHED)
        # no qos_overriding_options here: the subscription is re-created when target_node
        # changes, and override parameters are declared once per topic (read-only)

    def _on_correction(self, msg: JointState) -> None:
        with self._corr:
            self._corr_seq += 1
            self._corr_values = dict(zip(msg.name, msg.position, strict=False))
            self._corr.notify_all()

    def _reset_timers(self, activating: bool = False) -> None:
        for timer in (self._run_timer, self._diag_timer):
            if timer is not None:
                self.destroy_timer(timer)
        period = float(self.get_parameter("period").value)
        active = activating or self.lifecycle_state == "active"
        self._run_timer = (self.create_timer(period, lambda: self.start_run("timer"),
                                             clock=self._steady)
                           if period > 0.0 and active else None)
        self._diag_timer = self.create_timer(
            float(self.get_parameter("diagnostics_period").value), self.publish_diagnostics,
            clock=self._steady)

    # ------------------------------------------------------------------ runs
    @property
    def busy(self) -> bool:
        """True while a run is in progress."""
        worker = self._worker
        return worker is not None and worker.is_alive()

    def start_run(self, trigger: str) -> tuple[bool, str]:
        """Start a run on the worker thread; (False, why) when busy or misconfigured."""
        state = self.lifecycle_state
        if state != "active":
            return False, (f"not started: the calibrator is {state} (lifecycle); activate "
                           "it through ~/change_state")
        with self._lock:
            active = self._active
            if (self.busy and active is not None) or self._diag_run:
                msg = (f"busy: run {active.run} ({active.trigger}) in progress since "
                       f"{_iso(active.started)}" if active is not None else
                       f"busy: diagnosing the newest window after run {self._diag_run}")
                self.get_logger().debug(f"{trigger} request ignored, {msg}")
                return False, msg
            try:
                cfg = self._config()
            except ConfigError as exc:
                return False, f"not started: {exc}"
            self._runs += 1
            self._active = RunStatus(run=self._runs, trigger=trigger, started=time.time(),
                                     code="running", reason="run in progress",
                                     record_path=cfg.record_path)
            args = (self._active, cfg, str(self.get_parameter("target_node").value),
                    float(self.get_parameter("service_timeout").value),
                    float(self.get_parameter("verify_timeout").value))
            self._worker = threading.Thread(target=self._work, args=args, daemon=True,
                                            name=f"calibration-run-{self._runs}")
            self._worker.start()
        self.get_logger().info(f"run {self._runs} started ({trigger}): newest {cfg.window:g} s "
                               f"of {cfg.bag_path}")
        self.publish_diagnostics()
        return True, f"started run {self._runs}"

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Join the running run's thread (for shutdown and tests); True when idle."""
        worker = self._worker
        if worker is not None:
            worker.join(timeout)
        return not self.busy

    def _on_recalibrate(self, request: Trigger.Request,
                        response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.start_run("service")
        return response

    def _work(self, status: RunStatus, cfg: CalibratorConfig, target: str,
              timeout: float, verify_timeout: float) -> None:
        """Worker thread: current factors -> runtime -> push -> record -> status, then the
        diagnosis of the newest window against the reference in force at the start."""
        prior = reference_of_record(cfg.record_path) if cfg.diagnose else None
        runtime: CalibratorRuntime | None = None
        try:
            current, why = self._fetch_current(timeout)
            if current is None:
                status = replace(status, code="target_unavailable", level=ERROR,
                                 reason=f"{target}: {why}; no run")
            else:
                runtime = self._runtime(cfg)
                outcome = runtime.run_once(current, write=False)
                status = self._status_of(status, outcome)
                status = replace(status, factors=tuple(current.as_dict().items()))
                if outcome.accepted and self.lifecycle_state != "active":
                    status = replace(status, code="inactive", level=WARN, accepted=False,
                                     reason="the node was deactivated during the run: "
                                            "factors not pushed, no record written")
                elif outcome.accepted:
                    status = self._apply(status, runtime, outcome, current, target, timeout,
                                         verify_timeout)
        except Exception as exc:  # noqa: BLE001 - the worker must always report
            status = replace(status, code="internal_error", level=ERROR,
                             accepted=False, reason=f"{type(exc).__name__}: {exc}")
        status = replace(status, finished=time.time())
        with self._lock:
            self._last, self._active = status, None
            self._diag_run = status.run if cfg.diagnose else 0
        if self._closing:
            return
        self._log(status.level, f"run {status.run}: {status.code}: {status.reason}")
        with contextlib.suppress(Exception):  # the node may be destroyed meanwhile
            self.publish_diagnostics()
            self._publish_status()
        if cfg.diagnose:
            self._diagnose(runtime if runtime is not None else self._runtime(cfg), prior,
                           status)

    def _log(self, level: int, text: str) -> None:
        # one call site per severity (rclpy fixes a call site's severity at its first call)
        if level == OK:
            self.get_logger().info(text)
        elif level == ERROR:
            self.get_logger().error(text)
        else:
            self.get_logger().warning(text)

    def _diagnose(self, runtime: CalibratorRuntime,
                  prior: tuple[dict[str, Any], CorrectionFactors] | None,
                  status: RunStatus) -> None:
        """Worker thread: the diagnosis of the newest window; publishes its verdict."""
        try:
            try:
                out = runtime.diagnose_newest(*(prior or (None, None)))
            except Exception as exc:  # noqa: BLE001 - a stub runtime; never a traceback
                out = DiagnosisOutcome("failed", f"diagnosis not run: {one_line(exc)}", WARN,
                                       time=time.time())
            if out.code == "no_reference" and status.applied:
                out = replace(out, reason=f"run {status.run} is the first accepted "
                              "calibration with a reference: its window is the reference "
                              "from now on; the next run diagnoses against it")
            with self._lock:
                self._diag = out
        finally:
            with self._lock:
                self._diag_run = 0
        if self._closing:
            return
        self._log(out.level, f"diagnosis after run {status.run}: {out.verdict or out.code}: "
                             f"{out.reason}")
        with contextlib.suppress(Exception):  # the node may be destroyed meanwhile
            self._diag_json_pub.publish(String(data=json.dumps(out.as_dict(),
                                                               allow_nan=False)))
            self.publish_diagnostics()

    def _runtime(self, cfg: CalibratorConfig) -> CalibratorRuntime:
        engine = self._engine[1] if self._engine and self._engine[0] == cfg.engine_config \
            else None
        if self._factory is None:
            runtime = CalibratorRuntime(cfg, engine, cache=self._cache)
        else:
            runtime = self._factory(cfg, engine)
            if isinstance(runtime, CalibratorRuntime):
                runtime.cache = self._cache
        if engine is None:
            self._engine = (cfg.engine_config, runtime.engine)
        return runtime

    @staticmethod
    def _status_of(status: RunStatus, o: CalibrationOutcome) -> RunStatus:
        return replace(status, code=o.code, reason=o.reason, level=o.level,
                       accepted=o.accepted, heldout_current=o.heldout_current,
                       heldout_new=o.heldout_new, n_points=o.n_points, n_fit=o.n_fit,
                       n_holdout=o.n_holdout, wall_s=o.wall_s,
                       data_lost=loss_note(o.read_report) or "none",
                       files=tuple((o.files or {}).items()), data_window=o.data_window)

    def _apply(self, status: RunStatus, runtime: CalibratorRuntime,
               outcome: CalibrationOutcome, current: CorrectionFactors, target: str,
               timeout: float, verify_timeout: float) -> RunStatus:
        """Hand the accepted factors to the twin in one atomic call (``push``: its
        ``correction.<f>`` parameters, or the signed record as its ``calibration_record``),
        wait until twin/correction shows them, then write the record. A push the twin took
        but did not show is undone (the previous factors, pushed the same way); no record."""
        as_record = self.get_parameter("push").value == "record"
        new = outcome.factors.as_dict()
        assert outcome.record is not None
        now = time.time()
        topic = _correction_topic(target)
        applied = {"applied": {"target_node": target, "time_utc": _iso(now),
                               "pushed_as": "calibration_record" if as_record
                               else "parameters",
                               "verified_on": self.resolve_topic_name(topic)}}
        try:
            record = self._signed({**outcome.record, **applied}, runtime.config.engine_config)
        except ConfigError as exc:
            return replace(status, code="signing_failed", level=ERROR, accepted=False,
                           reason=f"record not signed: {exc}; nothing pushed")
        if as_record:
            what = "the signed record"
            undo_record = {"factors": current.as_dict(), "restores": "previous factors after "
                           "an unverified push", "created": datetime.now(
                               timezone.utc).isoformat(timespec="seconds")}

            def push() -> tuple[bool, str]:
                return self._push_record(record, timeout)

            def undo() -> tuple[bool, str]:
                return self._push_record(self._signed(undo_record,
                                                      runtime.config.engine_config), timeout)
        else:
            what = "the new factors"

            def push() -> tuple[bool, str]:
                return self._push(new, timeout)

            def undo() -> tuple[bool, str]:
                return self._push(current.as_dict(), timeout)
        with self._corr:
            seq0 = self._corr_seq
        pushed, why = push()
        if not pushed:
            return replace(status, code="push_failed", level=ERROR, accepted=False,
                           reason=f"{what} not applied by {target}: {why}; nothing "
                                  "changed (atomic set); no record written")
        seen = self._wait_correction(new, seq0, verify_timeout)
        if seen is not None:
            back, why_back = undo()
            note = ("previous factors restored" if back else
                    f"restoring the previous factors failed: {why_back}")
            return replace(status, code="not_verified", level=ERROR, accepted=False,
                           reason=f"{target} took {what} but its {topic} did not show "
                                  f"them within {verify_timeout:g} s ({seen}); {note}; no "
                                  "record written")
        self._calibrated_at = now
        status = replace(status, verified=True, factors=tuple(new.items()))
        from gt_twin.calibration.calibrate import write_record

        try:
            path = write_record(runtime.config.record_path, record)
        except OSError as exc:
            return replace(status, applied=True, code="record_write_failed", level=ERROR,
                           reason=f"applied to {target}, but writing "
                                  f"{runtime.config.record_path} failed: {exc}")
        return replace(status, applied=True, record_path=str(path),
                       reason=f"{outcome.reason}; {what} applied to {target} and verified "
                              f"on {topic}")

    # ------------------------------------------------------------------ signed records
    def _signing_key(self, overrides: Sequence[Any] = ()) -> Any:
        """The private key of ``signing_key`` (None: unsigned); checks ``push`` too.
        ConfigError (one line) when the key file is unreadable or too open."""
        values = {n: self.get_parameter(n).value for n in ("signing_key", "push")}
        values.update({p.name: p.value for p in overrides if p.name in values})
        if values["push"] not in ("parameters", "record"):
            raise ConfigError(f"push {values['push']!r}: use 'parameters' or 'record'")
        return sec.load_private_key(values["signing_key"]) if values["signing_key"] else None

    def _unit_id(self) -> str:
        unit = str(self.get_parameter("unit_id").value).strip()
        if unit:
            return unit
        target = str(self.get_parameter("target_node").value)
        ns = target.rpartition("/")[0] if target.startswith("/") else self.get_namespace()
        return ns.strip("/")

    def _signed(self, record: dict[str, Any], engine_config: str) -> dict[str, Any]:
        """``record`` with its identity (unit, engine), signed when signing_key is set."""
        key = self._signing_key()
        out = {**record, "identity": sec.identity(self._unit_id(), engine_config or None)} \
            if key is not None or self._unit_id() else dict(record)
        return sec.sign_record(out, key) if key is not None else out

    def _push_record(self, record: dict[str, Any], timeout: float) -> tuple[bool, str]:
        """Hand ``record`` to the twin as its calibration_record (one atomic set)."""
        text = yaml.safe_dump(record, sort_keys=False)
        param = Parameter(name="calibration_record",
                          value=ParameterValue(type=_S, string_value=text))
        resp = self._call(self._set_client,
                          SetParametersAtomically.Request(parameters=[param]), timeout)
        if resp is None:
            return False, f"set_parameters_atomically not answered within {timeout:g} s"
        return bool(resp.result.successful), resp.result.reason or (
            "" if resp.result.successful else "refused")

    def _wait_correction(self, factors: dict[str, float], seq0: int, timeout: float
                         ) -> str | None:
        """None once a twin/correction received after ``seq0`` equals ``factors``; else
        what was seen instead (after ``timeout`` s)."""
        def close(values: dict[str, float], k: str, v: float) -> bool:
            return k in values and abs(values[k] - v) <= 1e-12 * max(1.0, abs(v))

        def matches(values: dict[str, float]) -> bool:
            return all(close(values, k, v) for k, v in factors.items())

        deadline = time.monotonic() + timeout
        with self._corr:
            while not (self._corr_seq > seq0 and matches(self._corr_values)):
                left = deadline - time.monotonic()
                if left <= 0 or self._closing:
                    if self._corr_seq == seq0:
                        return "no new message"
                    got = self._corr_values
                    return "last message differs: " + ", ".join(
                        f"{k}={got.get(k, math.nan):.9g} (pushed {v:.9g})"
                        for k, v in factors.items() if not close(got, k, v))
                self._corr.wait(min(left, 0.5))
        return None

    # ------------------------------------------------------------------ twin services
    def _call(self, client: Any, request: Any, timeout: float) -> Any:
        """Service call from the worker thread; the executor delivers the response."""
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            return None
        return future.result()

    def _fetch_current(self, timeout: float) -> tuple[CorrectionFactors | None, str]:
        names = [f"correction.{f}" for f in FACTOR_NAMES]
        resp = self._call(self._get_client, GetParameters.Request(names=names), timeout)
        if resp is None:
            return None, f"get_parameters not answered within {timeout:g} s"
        values: dict[str, float] = {}
        for name, v in zip(names, resp.values, strict=False):
            if v.type == _D:
                values[name] = v.double_value
            elif v.type == _I:
                values[name] = float(v.integer_value)
        try:
            return factors_from_values(values), ""
        except ConfigError as exc:
            return None, f"no usable correction.* parameters ({exc})"

    def _push(self, factors: dict[str, float], timeout: float) -> tuple[bool, str]:
        """Set every ``correction.<f>`` on the twin in one SetParametersAtomically call
        (one parameter callback, one twin/correction): (True, '') or (False, why). An
        unanswered call is resolved by reading the parameters back (all or none)."""
        params = [Parameter(name=f"correction.{k}",
                            value=ParameterValue(type=_D, double_value=float(v)))
                  for k, v in factors.items()]
        resp = self._call(self._set_client,
                          SetParametersAtomically.Request(parameters=params), timeout)
        if resp is not None:
            return bool(resp.result.successful), resp.result.reason or (
                "" if resp.result.successful else "refused")
        now, _ = self._fetch_current(timeout)
        if now is not None and all(abs(getattr(now, k) - v) <= 1e-12 * max(1.0, abs(v))
                                   for k, v in factors.items()):
            return True, ""
        return False, f"set_parameters_atomically not answered within {timeout:g} s"

    # ------------------------------------------------------------------ diagnostics
    def _hardware_id(self) -> str:
        hw = str(self.get_parameter("hardware_id").value)
        if hw:
            return hw
        target = str(self.get_parameter("target_node").value)
        ns = target.rpartition("/")[0] if target.startswith("/") else self.get_namespace()
        return ns.strip("/") or "gt_twin"  # twin_node's rule, so both report one unit

    def _status(self) -> DiagnosticStatus:
        """The last (or running) run as one DiagnosticStatus (SI figures as strings)."""
        with self._lock:
            s, active = self._last, self._active
        age = time.time() - self._calibrated_at if self._calibrated_at else math.nan
        window = s.data_window or (math.nan, math.nan)
        kv = {
            "state": "running" if active is not None else "idle",
            "runs": str(self._runs),
            "running_since": _iso(active.started) if active is not None else "",
            "run": str(s.run),
            "trigger": s.trigger,
            "last_run_time": _iso(s.started),
            "last_run_finished": _iso(s.finished),
            "last_run_wall_s": f"{s.wall_s:.2f}",
            "result": s.code,
            "level_name": LEVEL_NAMES[s.level],
            "accepted": str(s.accepted),
            "applied": str(s.applied),
            "verified": str(s.verified),
            "reason": s.reason,
            "heldout_current": f"{s.heldout_current:.4e}",
            "heldout_new": f"{s.heldout_new:.4e}",
            "n_points": str(s.n_points),
            "n_fit": str(s.n_fit),
            "n_holdout": str(s.n_holdout),
            "data_lost": s.data_lost,
            "data_start_s": f"{window[0]:.3f}",
            "data_end_s": f"{window[1]:.3f}",
            **{f"files_{k}": str(v) for k, v in s.files},
            **{f"factor.{k}": f"{v:.9g}" for k, v in s.factors},
            "calibration_time": _iso(self._calibrated_at or 0.0),
            "calibration_age_s": f"{age:.0f}" if math.isfinite(age) else "unknown",
            "record_path": s.record_path,
            "target_node": str(self.get_parameter("target_node").value),
            "bag_path": str(self.get_parameter("bag_path").value),
            "mode": str(self.get_parameter("mode").value),
            "push": str(self.get_parameter("push").value),
            "signing_key": str(self.get_parameter("signing_key").value) or "none (unsigned)",
        }
        message = s.reason if active is None else f"run {active.run} running; last: {s.reason}"
        state = reported_state(self)
        kv["lifecycle_state"] = state
        level = s.level
        if state != "active":  # the lifecycle state first, then the last run
            level = max(level, WARN)
            message = (f"{state} (lifecycle): no runs until activated through "
                       f"~/change_state; last: {message}")
            if self.configure_error:
                level, message = ERROR, f"configure failed: {self.configure_error}"
        return DiagnosticStatus(level=bytes([level]),
                                name=f"{self.get_fully_qualified_name()}: calibration",
                                message=message, hardware_id=self._hardware_id(),
                                values=[KeyValue(key=k, value=v) for k, v in kv.items()])

    def _diagnosis_status(self) -> DiagnosticStatus:
        """The last diagnosis of the newest window (or the one running) as a status."""
        from gt_twin.units import effect_param, shrinkage_text

        with self._lock:
            d, running = self._diag, self._diag_run
        name = f"{self.get_fully_qualified_name()}: diagnosis"
        hw = self._hardware_id()
        if d is None:
            on = bool(self.get_parameter("diagnose").value)
            msg = (f"diagnosing the newest window after run {running}" if running else
                   "no diagnosis yet (after the next run)" if on else
                   "diagnosis switched off (diagnose false)")
            return DiagnosticStatus(level=bytes([OK]), name=name, message=msg, hardware_id=hw,
                                    values=[KeyValue(key="state", value="running" if running
                                                     else "idle")])
        ref, win, cov = d.reference or {}, d.window or (math.nan, math.nan), d.coverage or {}
        params = ", ".join(effect_param(k, v) for k, v in (d.params or {}).items())
        if d.code != "diagnosed":
            msg = d.reason
        elif d.verdict in ("none", "model_form"):
            msg = f"{d.verdict}: no change since the reference ({d.reason})"
        elif d.verdict == "unexplained":
            msg = f"unexplained change since the reference: {d.reason}"
        else:
            msg = (f"likely {d.verdict} since the reference ({params}; "
                   f"{shrinkage_text(d.shrinkage)} of the change explained)")
        kv = {"state": "running" if running else "idle", "code": d.code,
              "verdict": d.verdict or "", "effect": d.effect or "", "fitted": params,
              "shrinkage": shrinkage_text(d.shrinkage) if d.shrinkage is not None else "",
              "alternatives": ", ".join(d.alternatives),
              "outside_reference_range": (f"{cov['outside']:.0%}" if isinstance(
                  cov.get("outside"), float) else ""),
              "window_start": _iso(win[0]) if math.isfinite(win[0]) else "",
              "window_end": _iso(win[1]) if math.isfinite(win[1]) else "",
              "reference_bags": str(ref.get("bags", "")),
              "reference_start": _iso(float(ref.get("start") or 0.0)),
              "reference_end": _iso(float(ref.get("end") or 0.0)),
              "diagnosed_at": _iso(d.time), "wall_s": f"{d.wall_s:.1f}", "reason": d.reason}
        if running:
            msg = f"diagnosing the newest window after run {running}; last: {msg}"
        return DiagnosticStatus(level=bytes([d.level]), name=name, message=msg,
                                hardware_id=hw,
                                values=[KeyValue(key=k, value=v) for k, v in kv.items()])

    def publish_diagnostics(self) -> None:
        """Publish the DiagnosticStatus of the last (or running) run and of the last
        diagnosis of the newest window."""
        msg = DiagnosticArray(status=[self._status(), self._diagnosis_status()])
        msg.header.stamp = Clock(clock_type=ClockType.SYSTEM_TIME).now().to_msg()
        self._diag_pub.publish(msg)

    def _publish_status(self) -> None:
        """calibrator/status (latched): the outcome of the last finished run."""
        self._status_pub.publish(self._status())

    def destroy_node(self) -> None:
        self._closing = True
        with self._corr:
            self._corr.notify_all()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = CalibratorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        raise SystemExit(f"calibrator_node: invalid parameters: {exc}") from exc
    finally:
        if node is not None:
            with contextlib.suppress(Exception):  # lifecycle shutdown (on_shutdown)
                if node.lifecycle_state in ("unconfigured", "inactive", "active"):
                    node.trigger_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
