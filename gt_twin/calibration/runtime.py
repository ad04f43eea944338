"""One recalibration of the twin from recorded plant bags (ROS-free; used by calibrator_node).

:meth:`CalibratorRuntime.run_once` reads the newest ``window`` seconds of plant data from the
MCAP bags under ``bag_path``, averages the steady windows into operating points
(:func:`gt_twin.calibration.points.steady_windows`), splits them into fit and held-out
points, fits the correction factors on the fit points (:func:`calibrate_multipoint`: DE, DBO
or MIDBO, then the local polish) and compares the held-out error of the new factors with
that of the factors in use. It accepts only by the acceptance rule (:meth:`CalibratorConfig`
``min_improvement``, ``max_holdout_error``) and then writes the calibration record
atomically. Every failure gives an outcome with ``accepted`` False, a ``code`` and a
``reason``; ``run_once`` never raises. An accepted record names its data window as the
``reference`` (``{bags, namespace, mode, start, end}``, plant time s).

:meth:`CalibratorRuntime.diagnose_newest` asks what changed since such a reference: the
newest ``diagnosis_window`` s of the logged bags go through the gap diagnosis
(:func:`gt_twin.gap.diagnosis.diagnose`) against the reference window, with the reference's
accepted factors and its model-form (discrepancy) model (:func:`learn_reference`, cached
per reference in the :class:`BagCache`). It never raises either: a
:class:`DiagnosisOutcome` with a ``code`` and a one-line ``reason``. See docs/calibrator.md.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from gt_twin.bagio import NamedSeries, ReadReport, open_bag, read_plant_series
from gt_twin.calibration.points import (
    INPUTS,
    MEASURED,
    OperatingPoints,
    from_si,
    speed_from_inputs,
    steady_windows,
)
from gt_twin.errors import BagError, ConfigError, InputError
from gt_twin.model.correction import FACTOR_NAMES, CorrectionFactors
from gt_twin.twin.monitoring import ERROR, LEVEL_NAMES, OK, WARN

OPTIMIZERS = ("midbo", "dbo", "de")
MODES = ("grid", "island")
PRIORS = ("map", "none")
SPLITS = ("newest", "interleaved", "random")
CHANNELS = INPUTS + MEASURED
MAX_INPUT_GAP_S = 2.0  # a measurement farther than this from any input sample gets no inputs

# outcome codes -> diagnostic level (gt_twin.twin.monitoring levels)
LEVELS: dict[str, int] = {
    "accepted": OK, "not_better": OK,
    "holdout_too_large": WARN, "no_bags": WARN, "partial_only": WARN, "no_plant_data": WARN,
    "truncated": WARN, "no_steady_point": WARN, "too_few_points": WARN,
    "read_error": ERROR, "bad_current": ERROR, "optimizer_failed": ERROR,
    "solver_failed": ERROR, "record_write_failed": ERROR, "internal_error": ERROR,
}


@dataclass(frozen=True)
class CalibratorConfig:
    """Settings of one run (the calibrator node's parameters; SI, seconds)."""

    bag_path: str = "bags"
    namespace: str | None = None  # topics' namespace; None: any (must be unambiguous)
    window: float = 21600.0  # s of the newest plant data used
    allow_truncated: bool = True  # use the intact part of truncated / damaged bags
    steady_window: float = 60.0  # s, length of one averaged steady window
    steady_min_samples: int = 5
    steady_rel_tol: Mapping[str, float] = field(default_factory=dict)  # overrides per channel
    min_points: int = 8
    max_points: int = 60  # evenly thinned to this many (0: no cap)
    holdout: float = 0.25  # held-out fraction (at least one point)
    split: str = "newest"  # newest | interleaved | random
    split_seed: int = 0
    optimizer: str = "midbo"
    iters: int = 50
    pop: int = 40
    runs: int = 1
    seed: int = 0
    polish: bool = True
    min_improvement: float = 0.05  # relative held-out improvement required
    max_holdout_error: float = 0.01  # held-out objective F (fraction) must not exceed this
    record_path: str = "calibration/record.yaml"
    engine_config: str = ""  # engine YAML ("" = packaged default)
    mode: str = "grid"  # grid: n in, T3 P3 T7 P7 Ngen compared; island: the paper's (n compared)
    prior: str = "map"  # MAP prior in the polish (docs/calibration.md); none: plain LSQ
    # diagnosis of the newest window against the last accepted reference (diagnose_newest)
    diagnose: bool = True
    diagnosis_window: float = 1800.0  # s of the newest data diagnosed
    diagnosis_min_window: float = 600.0  # s; less data since the reference: not diagnosed
    diagnosis_workers: int = 1  # processes of the candidate fits (1: in the calling thread)

    def __post_init__(self) -> None:
        bad: list[str] = []
        if self.mode not in MODES:
            bad.append(f"mode {self.mode!r} not one of {MODES}")
        if self.prior not in PRIORS:
            bad.append(f"prior {self.prior!r} not one of {PRIORS}")
        if self.optimizer not in OPTIMIZERS:
            bad.append(f"optimizer {self.optimizer!r} not one of {OPTIMIZERS}")
        if self.split not in SPLITS:
            bad.append(f"split {self.split!r} not one of {SPLITS}")
        for name in ("window", "steady_window", "max_holdout_error"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad.append(f"{name}={v!r} must be a positive number")
        for name in ("diagnosis_window", "diagnosis_min_window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad.append(f"{name}={v!r} must be a positive number")
        if (isinstance(self.diagnosis_window, (int, float))
                and isinstance(self.diagnosis_min_window, (int, float))
                and self.diagnosis_min_window > self.diagnosis_window):
            bad.append(f"diagnosis_min_window={self.diagnosis_min_window} must not exceed "
                       f"diagnosis_window={self.diagnosis_window}")
        if not (isinstance(self.diagnosis_workers, int) and self.diagnosis_workers >= 1):
            bad.append(f"diagnosis_workers={self.diagnosis_workers!r} must be >= 1")
        if not 0.0 <= self.min_improvement < 1.0:
            bad.append(f"min_improvement={self.min_improvement} must be in [0, 1)")
        if not 0.0 < self.holdout <= 0.5:
            bad.append(f"holdout={self.holdout} must be in (0, 0.5]")
        if self.min_points < 3:
            bad.append(f"min_points={self.min_points} must be >= 3")
        if self.max_points and self.max_points < self.min_points:
            bad.append(f"max_points={self.max_points} must be 0 or >= min_points")
        if self.iters < 1 or self.pop < 4 or self.runs < 1 or self.steady_min_samples < 2:
            bad.append("need iters >= 1, pop >= 4, runs >= 1, steady_min_samples >= 2")
        unknown = set(self.steady_rel_tol) - set(CHANNELS)
        if unknown:
            bad.append(f"steady_rel_tol: unknown channels {sorted(unknown)}")
        if any(not (math.isfinite(v) and v > 0) for v in self.steady_rel_tol.values()):
            bad.append("steady_rel_tol values must be positive")
        if not str(self.record_path):
            bad.append("record_path must not be empty")
        if bad:
            raise ConfigError("calibrator config: " + "; ".join(bad))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> CalibratorConfig:
        """Build from a mapping (unknown keys raise ConfigError)."""
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ConfigError(f"calibrator config: unknown keys {sorted(unknown)}")
        return cls(**dict(data))


@dataclass(frozen=True)
class CalibrationOutcome:
    """Result of :meth:`CalibratorRuntime.run_once`.

    ``factors`` are the new factors when accepted, else the current ones. ``heldout_*`` are
    the objective F (RMS relative error, fraction) on the same held-out points (NaN when
    not evaluated). ``record`` is the calibration record (plain data) when accepted.
    """

    accepted: bool
    code: str
    reason: str
    factors: CorrectionFactors
    heldout_current: float = math.nan
    heldout_new: float = math.nan
    n_fit: int = 0
    n_holdout: int = 0
    n_points: int = 0
    record_path: str | None = None
    read_report: ReadReport | None = None
    data_window: tuple[float, float] | None = None  # plant time (s) of the data used
    record: dict[str, Any] | None = None
    wall_s: float = 0.0
    time: float = 0.0  # start of the run, UTC epoch seconds
    files: dict[str, int] | None = None  # files read / reused / outside the window (BagCache)

    @property
    def level(self) -> int:
        """Diagnostic level (gt_twin.twin.monitoring OK / WARN / ERROR) of this outcome."""
        return LEVELS.get(self.code, ERROR)


class _RejectError(Exception):
    """Internal: stop the run with an outcome code and reason."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(reason)
        self.code, self.reason = code, reason


class _Unique:
    """A plant/inputs series restricted to its unique stamps (rows ``idx``)."""

    def __init__(self, series: Any, idx: np.ndarray) -> None:
        self.names = tuple(series.names)
        self._s, self._i = series, idx

    def to_seconds(self) -> np.ndarray:
        return self._s.to_seconds()[self._i]

    def column(self, name: str) -> np.ndarray:
        return self._s.column(name)[self._i]


@dataclass
class _FileEntry:
    """What the calibrator knows of one MCAP file (log times in ns)."""

    size: int
    mtime_ns: int
    t_first: int | None  # log time of the first message; None: no message / unknown
    t_last: int | None
    complete: bool  # footer seen: the file will not grow
    inputs: NamedSeries | None = None  # None: not read (only its time range is known)
    meas: NamedSeries | None = None
    report: ReadReport | None = None


def _summary_range(path: Path) -> tuple[int, int] | None:
    """(first, last) log time of a finished MCAP file from its summary section (reads only
    the footer and the statistics record); None when it has none (unfinished, or no
    statistics)."""
    from mcap.reader import make_reader

    try:
        with path.open("rb") as handle:
            summary = make_reader(handle).get_summary()
    except Exception:  # noqa: BLE001 - no (valid) summary: the file must be scanned
        return None
    stats = summary.statistics if summary is not None else None
    if stats is None or not stats.message_count:
        return None
    return int(stats.message_start_time), int(stats.message_end_time)


def _concat(parts: list[NamedSeries], names: tuple[str, ...]) -> NamedSeries:
    """Rows of ``parts`` in order, columns the union (``names`` first; NaN where absent)."""
    cols = list(dict.fromkeys([*names, *(n for p in parts for n in p.names)]))
    if not parts:
        return NamedSeries(np.empty(0, np.int64), tuple(cols), np.empty((0, len(cols))))
    blocks = []
    for p in parts:
        block = np.full((len(p), len(cols)), np.nan)
        for j, n in enumerate(p.names):
            block[:, cols.index(n)] = p.values[:, j]
        blocks.append(block)
    missing: dict[str, int] = {}
    for p in parts:
        for n in cols:
            gap = p.missing.get(n, 0) if n in p.names else len(p)
            if gap:
                missing[n] = missing.get(n, 0) + gap
    return NamedSeries(np.concatenate([p.stamps_ns for p in parts]), tuple(cols),
                       np.vstack(blocks), missing, parts[0].topic)


def _missing_files(bag: Any) -> list[str]:
    """Files a bag's metadata.yaml lists that are not on disk (a split lost from the
    archive: what it held is lost whatever the window, so say so)."""
    from gt_twin.bagio.metadata import listed_files

    out = []
    for unit in getattr(bag, "units", []):
        info = unit.metadata or {}
        for rel in listed_files(info):
            if not ((unit.root / rel).exists() or (unit.root / Path(rel).name).exists()):
                n = next((f.get("message_count") for f in info.get("files", []) or []
                          if f.get("path") == rel), None)
                out.append(f"{unit.root / rel}: listed in metadata.yaml but missing"
                           + (f" ({n} messages lost)" if n is not None else ""))
    return out


def _merge_reports(reports: list[ReadReport], skipped: list[str], notes: list[str]
                   ) -> ReadReport:
    out = ReadReport(skipped=list(skipped), errors=list(notes))
    for r in reports:
        out.files_read += r.files_read
        out.messages_read += r.messages_read
        out.errors += r.errors
        out.bytes_unread += r.bytes_unread
        out.truncated = out.truncated or r.truncated
        out.truncated_files += r.truncated_files
        out.undecodable += r.undecodable
        out.message_compressed += r.message_compressed
        for k, v in r.topics.items():
            out.topics.setdefault(k, v)
    return out


class BagCache:
    """What earlier runs read, per MCAP file: size, modification time, first and last log
    time and, for the files inside the window, the plant series. A file whose size and
    mtime are unchanged is not read again; a finished file outside the window is known from
    its summary alone (footer + statistics); the file still being written (its size
    changes) is read again, which costs at most one split. Not thread-safe (one run at a
    time)."""

    def __init__(self) -> None:
        self.files: dict[str, _FileEntry] = {}
        self.last: dict[str, int] = {}  # counts of the last run
        self.reference: tuple[Any, Any] | None = None  # (key, learned gap Reference)

    def series(self, root: Path, namespace: str | None, window_s: float
               ) -> tuple[NamedSeries, NamedSeries, ReadReport]:
        """Plant inputs and measurements of the files under ``root`` whose log times reach
        into the newest ``window_s`` (every other file is skipped unread)."""
        bag = open_bag(root)  # raises BagError when nothing there is a bag
        paths = bag.files
        seen = {str(p) for p in paths}
        for key in [k for k in self.files if k not in seen]:
            del self.files[key]
        counts = {"files": len(paths), "read": 0, "reused": 0, "outside_window": 0}
        fresh: set[str] = set()  # read in this run
        entries: list[tuple[Path, _FileEntry]] = []
        for path in paths:
            try:
                st = path.stat()
            except OSError:
                continue  # removed meanwhile
            old = self.files.get(str(path))
            if old is not None and (old.size, old.mtime_ns) == (st.st_size, st.st_mtime_ns):
                entries.append((path, old))
                continue
            rng = _summary_range(path)
            entry = (_FileEntry(st.st_size, st.st_mtime_ns, rng[0], rng[1], True)
                     if rng is not None else self._read_file(path, namespace, st))
            if rng is None:
                fresh.add(str(path))
            self.files[str(path)] = entry
            entries.append((path, entry))
        ends = [e.t_last for _, e in entries if e.t_last is not None]
        cutoff = max(ends) - int((window_s + MAX_INPUT_GAP_S) * 1e9) if ends else None
        used: list[_FileEntry] = []
        for path, e in entries:
            if cutoff is not None and e.t_last is not None and e.t_last < cutoff:
                e.inputs = e.meas = e.report = None  # drop the data, keep the range
                counts["outside_window"] += 1
                continue
            if e.inputs is None:
                e = self.files[str(path)] = self._read_file(path, namespace, path.stat())
                fresh.add(str(path))
            elif str(path) not in fresh:
                counts["reused"] += 1
            used.append(e)
        counts["read"] = len(fresh)
        self.last = counts
        from gt_twin.bagio.series import PLANT_INPUTS, PLANT_MEASURED

        reports = [e.report for e in used if e.report is not None]
        return (_concat([e.inputs for e in used if e.inputs is not None], PLANT_INPUTS),
                _concat([e.meas for e in used if e.meas is not None], PLANT_MEASURED),
                _merge_reports(reports, bag.skipped, bag.notes + _missing_files(bag)))

    def between(self, root: Path, namespace: str | None, t0_s: float, t1_s: float
                ) -> tuple[NamedSeries, NamedSeries, ReadReport]:
        """Plant inputs and measurements stamped in [t0_s - MAX_INPUT_GAP_S, t1_s] (plant
        time s) of the files under ``root`` (cached series reused; files whose summary lies
        outside skipped unread; nothing is kept for the files read here)."""
        from gt_twin.bagio.series import PLANT_INPUTS, PLANT_MEASURED

        bag = open_bag(root)
        lo, hi = int((t0_s - MAX_INPUT_GAP_S) * 1e9), int(t1_s * 1e9)
        ins, ms, reports = [], [], []
        for path in bag.files:
            try:
                st = path.stat()
            except OSError:
                continue
            e = self.files.get(str(path))
            if e is None or e.inputs is None or (e.size, e.mtime_ns) != (st.st_size,
                                                                         st.st_mtime_ns):
                rng = _summary_range(path)
                if rng is not None and (rng[1] < lo or rng[0] > hi):
                    continue
                e = self._read_file(path, namespace, st)
            if e.inputs is None or e.meas is None:
                continue
            if e.report is not None:
                reports.append(e.report)
            for src, dst in ((e.inputs, ins), (e.meas, ms)):
                keep = (src.stamps_ns >= lo) & (src.stamps_ns <= hi)
                if keep.any():
                    dst.append(NamedSeries(src.stamps_ns[keep], src.names, src.values[keep],
                                           {}, src.topic))
        return (_concat(ins, PLANT_INPUTS), _concat(ms, PLANT_MEASURED),
                _merge_reports(reports, bag.skipped, bag.notes))

    @staticmethod
    def _read_file(path: Path, namespace: str | None, st: Any) -> _FileEntry:
        """Read one file's plant series (its intact part when cut short)."""
        from gt_twin.bagio.series import PLANT_INPUTS, PLANT_MEASURED

        try:
            inp, meas, report = read_plant_series(path, namespace)
        except BagError as exc:
            if "no messages on" not in str(exc):
                raise
            inp = NamedSeries(np.empty(0, np.int64), PLANT_INPUTS,
                              np.empty((0, len(PLANT_INPUTS))))
            meas = NamedSeries(np.empty(0, np.int64), PLANT_MEASURED,
                               np.empty((0, len(PLANT_MEASURED))))
            # a file with no plant message left: keep what the read lost (a damaged file
            # is not an empty one), so the run reports it
            lost = str(exc).split("read lost: ", 1)
            report = ReadReport(files_read=[str(path)],
                                errors=[f"{path.name}: {lost[1]}"] if len(lost) == 2 else [])
        stamps = [s for s in (inp.stamps_ns, meas.stamps_ns) if len(s)]
        t_first = min(int(s.min()) for s in stamps) if stamps else None
        t_last = max(int(s.max()) for s in stamps) if stamps else None
        complete = not report.truncated
        return _FileEntry(st.st_size, st.st_mtime_ns, t_first, t_last, complete, inp, meas,
                          report)


def split_indices(n: int, holdout: float, mode: str, seed: int = 0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(fit, held-out) indices of ``n`` time-ordered points; at least one of each.

    ``newest``: the newest ``round(holdout * n)`` points are held out (validation forward in
    time); ``interleaved``: evenly spaced points over the window; ``random``: seeded.
    """
    k = min(max(1, int(round(holdout * n))), n - 1)
    if mode == "newest":
        held = np.arange(n - k, n)
    elif mode == "interleaved":
        held = np.unique(np.round(np.linspace(0, n - 1, k + 2)[1:-1]).astype(np.int64))
    elif mode == "random":
        held = np.sort(np.random.default_rng(seed).permutation(n)[:k])
    else:
        raise InputError(f"split {mode!r} not one of {SPLITS}")
    fit = np.setdiff1d(np.arange(n), held)
    return fit, held


def loss_note(report: ReadReport | None) -> str:
    """Human summary of what a read lost ('' when nothing)."""
    return "" if report is None else report.loss_note()


class CalibratorRuntime:
    """Runs recalibrations with one :class:`CalibratorConfig`; not thread-safe (one run at a
    time). ``engine`` is created on first use when not given (sizing takes ~2 s)."""

    def __init__(self, config: CalibratorConfig | Mapping[str, Any] | None = None,
                 engine: Any = None, cache: BagCache | None = None) -> None:
        if config is None:
            config = CalibratorConfig()
        elif isinstance(config, Mapping):
            config = CalibratorConfig.from_mapping(config)
        self.config: CalibratorConfig = config
        self._engine = engine
        self.cache = cache if cache is not None else BagCache()  # share it across runs

    @property
    def engine(self) -> Any:
        """The sized engine model (created lazily)."""
        if self._engine is None:
            from gt_twin.model.engine import Engine

            self._engine = Engine(self.config.engine_config or None)
        return self._engine

    # ------------------------------------------------------------------ the run
    def run_once(self, current_factors: CorrectionFactors | Mapping[str, float] | None = None,
                 *, write: bool = True) -> CalibrationOutcome:
        """One recalibration against ``current_factors`` (the calibration in use; None: the
        defaults). With ``write`` an accepted record is written to ``record_path`` at once;
        otherwise the caller commits it with :meth:`write_record`. Never raises."""
        t_start, wall0 = time.time(), time.perf_counter()
        ctx: dict[str, Any] = {}
        try:
            current = (current_factors if isinstance(current_factors, CorrectionFactors)
                       else CorrectionFactors.from_mapping(current_factors or {}))
        except (InputError, ConfigError) as exc:
            return CalibrationOutcome(False, "bad_current", f"current factors invalid: {exc}",
                                      CorrectionFactors(), wall_s=time.perf_counter() - wall0,
                                      time=t_start)
        try:
            out = self._run(current, ctx, write)
        except _RejectError as rej:
            out = {"accepted": False, "code": rej.code, "reason": rej.reason}
        except Exception as exc:  # noqa: BLE001 - run_once never raises
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            out = {"accepted": False, "code": "internal_error",
                   "reason": f"{type(exc).__name__}: {exc} (at {Path(tb.filename).name}:"
                             f"{tb.lineno})"}
        merged = {**ctx, **out}
        merged.setdefault("factors", current)
        if not merged["accepted"]:
            merged["factors"] = current
            merged["record"] = None
        return CalibrationOutcome(**merged, wall_s=time.perf_counter() - wall0, time=t_start)

    # ------------------------------------------------------------------ the diagnosis
    def diagnose_newest(self, reference: Mapping[str, Any] | None,
                        factors: CorrectionFactors | None = None) -> DiagnosisOutcome:
        """Diagnose the newest ``diagnosis_window`` s of ``bag_path`` against the reference
        window (a record's ``reference``) with its accepted ``factors`` (None: defaults).
        When the reference lies in the same bags, only the data after its end are
        diagnosed. Never raises (a bad bag: code ``failed``, a one-line reason)."""
        cfg, t_start, wall0 = self.config, time.time(), time.perf_counter()
        ref = dict(reference) if reference else None

        def done(code: str, reason: str, **kw: Any) -> DiagnosisOutcome:
            level = kw.pop("level", WARN if code == "failed" else OK)
            return DiagnosisOutcome(code, reason, level, reference=ref, time=t_start,
                                    wall_s=time.perf_counter() - wall0, **kw)

        if not cfg.diagnose:
            return done("disabled", "diagnosis switched off (diagnose false)")
        if ref is None:
            return done("no_reference", "no accepted calibration names a reference window "
                        "yet; the next accepted run's window becomes the reference")
        try:
            return self._diagnose(ref, factors or CorrectionFactors(), done)
        except Exception as exc:  # noqa: BLE001 - never a traceback on a bad bag
            return done("failed", f"diagnosis not run: {one_line(exc)}")

    def _diagnose(self, ref: dict[str, Any], factors: CorrectionFactors, done: Any
                  ) -> DiagnosisOutcome:
        from gt_twin.gap.data import from_series
        from gt_twin.gap.diagnosis import Options, diagnose, learn_reference

        cfg = self.config
        if str(ref.get("mode", cfg.mode)) != cfg.mode:
            return done("failed", f"reference calibrated in {ref.get('mode')} mode, the "
                        f"calibrator runs in {cfg.mode} mode")
        root = Path(cfg.bag_path)
        if not root.exists():
            return done("failed", f"diagnosis not run: bag_path {root} does not exist")
        try:
            # the calibration's window too (a pure cache hit after a run; a shorter one would
            # drop the cached series the next run needs)
            inp, meas, _ = self.cache.series(root, cfg.namespace, max(
                cfg.window, cfg.diagnosis_window) + cfg.steady_window)
        except BagError as exc:
            return done("failed", f"diagnosis not run: {one_line(exc)}")
        if not len(meas) or not len(inp):
            return done("failed", f"diagnosis not run: {root} has no plant data")
        end = float(meas.stamps_ns.max()) / 1e9
        start = end - cfg.diagnosis_window
        same = Path(str(ref["bags"])).resolve() == root.resolve()
        if same:
            start = max(start, float(ref["end"]))
        if end - start < cfg.diagnosis_min_window:
            return done("too_short", f"{max(end - start, 0.0):.0f} s of data since the "
                        f"reference (ends {_iso_utc(float(ref['end']))}); "
                        f"diagnosis_min_window is {cfg.diagnosis_min_window:g} s",
                        window=(start, end))
        opt = Options(mode=cfg.mode, workers=cfg.diagnosis_workers, seed=cfg.seed)
        key = (str(ref["bags"]), ref.get("namespace"), float(ref["start"]),
               float(ref["end"]), tuple(factors.to_array().tolist()), cfg.mode)
        if self.cache.reference is not None and self.cache.reference[0] == key:
            learned = self.cache.reference[1]
        else:
            r_in, r_meas, _ = self.cache.between(Path(str(ref["bags"])), ref.get("namespace"),
                                                 float(ref["start"]), float(ref["end"]))
            rbag = from_series(r_in, r_meas, self.engine, mode=cfg.mode,
                               source=f"{ref['bags']} [{_iso_utc(float(ref['start']))} .. "
                                      f"{_iso_utc(float(ref['end']))}]")
            learned = learn_reference([rbag], self.engine, factors, opt)
            self.cache.reference = (key, learned)
        def since(x: NamedSeries, t_s: float) -> NamedSeries:
            k = x.stamps_ns >= int(t_s * 1e9)
            return NamedSeries(x.stamps_ns[k], x.names, x.values[k], {}, x.topic)

        bag = from_series(since(inp, start - MAX_INPUT_GAP_S), since(meas, start),
                          self.engine, mode=cfg.mode,
                          source=f"{root} [{_iso_utc(start)} .. {_iso_utc(end)}]")
        d = diagnose(bag, self.engine, factors, opt, reference=learned)
        best = d.how_far()
        cov = (d.reference or {}).get("coverage") or {}
        cover = {"outside": cov.get("outside"), "extrapolating": cov.get("extrapolating"),
                 **{k: v for k, v in cov.items() if k.startswith("outside_")}}
        return done("diagnosed", d.reason, verdict=d.verdict,
                    level=diagnosis_level(d.verdict, bool(cov.get("extrapolating"))),
                    effect=best.get("label"), params=dict(best.get("params") or {}) or None,
                    shrinkage=best.get("shrinkage"), alternatives=tuple(d.alternatives),
                    coverage=cover, window=(float(bag.origin_ns / 1e9 + bag.ty[0]), end))

    def write_record(self, outcome: CalibrationOutcome,
                     extra: Mapping[str, Any] | None = None) -> Path:
        """Write an accepted outcome's record (plus ``extra`` keys) atomically to record_path."""
        from gt_twin.calibration.calibrate import write_record

        if not outcome.accepted or outcome.record is None:
            raise InputError("only an accepted outcome has a record to write")
        return write_record(self.config.record_path, {**outcome.record, **(extra or {})})

    def _run(self, current: CorrectionFactors, ctx: dict[str, Any], write: bool
             ) -> dict[str, Any]:
        cfg = self.config
        t, U, Y, report = self._read(ctx)
        points = self._points(t, U, Y, report, ctx)
        fit_idx, held_idx = split_indices(len(points), cfg.holdout, cfg.split, cfg.split_seed)
        fit, held = points.subset(fit_idx), points.subset(held_idx)
        ctx.update(n_fit=len(fit), n_holdout=len(held))
        result = self._fit(fit)
        try:
            new = CorrectionFactors.from_mapping(result["factors"])
        except (InputError, ConfigError) as exc:
            raise _RejectError("optimizer_failed", f"optimizer returned invalid factors: {exc}") \
                from exc
        F_new, F_cur = self._heldout(held, new, current)
        ctx.update(heldout_new=F_new, heldout_current=F_cur)
        need = (1.0 - cfg.min_improvement) * F_cur
        if not F_new <= need:
            raise _RejectError("not_better",
                               f"held-out error {F_new:.3e} not better than the current "
                               f"{F_cur:.3e} by {cfg.min_improvement:.0%} (needs <= {need:.3e}); "
                               "current calibration kept")
        if not F_new <= cfg.max_holdout_error:
            raise _RejectError("holdout_too_large",
                               f"held-out error {F_new:.3e} (current {F_cur:.3e}) exceeds "
                               f"max_holdout_error {cfg.max_holdout_error:.3e}; not accepted")
        record = self._record(result, points, held, current, F_cur, F_new, report, ctx)
        out: dict[str, Any] = {"accepted": True, "code": "accepted", "factors": new,
                               "record": record,
                               "reason": f"held-out error {F_cur:.3e} -> {F_new:.3e} on "
                                         f"{len(held)} point(s) ({len(fit)} fitted)"}
        if write:
            try:
                from gt_twin.calibration.calibrate import write_record

                out["record_path"] = str(write_record(cfg.record_path, record))
            except OSError as exc:
                raise _RejectError("record_write_failed",
                                   f"accepted, but writing {cfg.record_path} failed: {exc}; "
                                   "calibration not used") from exc
        return out

    # ------------------------------------------------------------------ steps
    def _read(self, ctx: dict[str, Any]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, ReadReport]:
        """Newest ``window`` of measurements (t s, (N, 5) SI) with inputs interpolated."""
        cfg = self.config
        root = Path(cfg.bag_path)
        if not root.exists():
            raise _RejectError("no_bags", f"bag_path {root} does not exist")
        try:
            inp, meas, report = self.cache.series(root, cfg.namespace,
                                                  cfg.window + cfg.steady_window)
        except BagError as exc:
            partial = sorted(p.name for p in root.iterdir()
                             if p.is_dir() and p.name.endswith(".partial")) \
                if root.is_dir() else []
            if partial and "neither a bag directory" in str(exc):
                raise _RejectError("partial_only", f"{root}: only bag(s) still being written "
                                   f"({', '.join(partial)}); nothing finished to read") from exc
            if "neither a bag directory" in str(exc) or "does not exist" in str(exc):
                raise _RejectError("no_bags", f"no bags under {root}: {exc}") from exc
            if "no messages on" in str(exc):
                raise _RejectError("no_plant_data", str(exc)) from exc
            raise _RejectError("read_error", str(exc)) from exc
        ctx["read_report"] = report
        ctx["files"] = dict(self.cache.last)
        lost = loss_note(report)
        if (report.truncated or report.errors) and not cfg.allow_truncated:
            raise _RejectError("truncated", f"{root}: {lost}; allow_truncated is false, "
                               "no data used")
        if not len(inp) or not len(meas):
            raise _RejectError("no_plant_data", f"{root}: needs both plant/inputs "
                               f"({len(inp)} messages) and plant/measurements ({len(meas)})")
        ti, oi = np.unique(inp.to_seconds(), return_index=True)
        tm, om = np.unique(meas.to_seconds(), return_index=True)
        keep = tm >= tm[-1] - cfg.window
        tm, om = tm[keep], om[keep]
        ctx["data_window"] = (float(tm[0]), float(tm[-1]))
        near = np.searchsorted(ti, tm).clip(1, len(ti) - 1) if len(ti) > 1 else None
        U = np.column_stack([np.interp(tm, ti, inp.column(k)[oi], left=np.nan, right=np.nan)
                             for k in INPUTS])
        if near is not None:  # no inputs across a recording gap
            gap = np.minimum(np.abs(tm - ti[near - 1]), np.abs(ti[near] - tm))
            U[gap > MAX_INPUT_GAP_S] = np.nan
        Y = np.column_stack([meas.column(k)[om] for k in MEASURED])
        Y = speed_from_inputs(tm, Y, _Unique(inp, oi), cfg.mode)
        return tm, U, Y, report

    def _points(self, t: np.ndarray, U: np.ndarray, Y: np.ndarray, report: ReadReport,
                ctx: dict[str, Any]) -> OperatingPoints:
        """Steady windows -> validated operating points (invalid ones dropped)."""
        cfg = self.config
        Uw, Yw, ids = steady_windows(t, U, Y, window_s=cfg.steady_window,
                                     rel_tol=dict(cfg.steady_rel_tol),
                                     min_samples=cfg.steady_min_samples)
        good, dropped = [], []
        for j in range(len(ids)):
            try:
                from_si(Uw[j:j + 1], Yw[j:j + 1], [ids[j]], self.engine)
                good.append(j)
            except InputError as exc:
                dropped.append(str(exc))
        lost = loss_note(report)
        tail = (f" ({len(dropped)} steady window(s) invalid, first: {dropped[0]})"
                if dropped else "") + (f"; data lost: {lost}" if lost else "")
        span = t[-1] - t[0] if len(t) else 0.0
        if not good:
            raise _RejectError("no_steady_point", f"no usable steady window of "
                               f"{cfg.steady_window:g} s in {span:.0f} s of data ({len(t)} "
                               f"measurements){tail}")
        if cfg.max_points and len(good) > cfg.max_points:  # thin evenly, keep the newest
            pick = np.unique(np.round(np.linspace(0, len(good) - 1, cfg.max_points)))
            good = [good[int(i)] for i in pick]
        ctx["n_points"] = len(good)
        if len(good) < cfg.min_points:
            raise _RejectError("too_few_points", f"{len(good)} steady point(s) in {span:.0f} s of "
                               f"data, min_points is {cfg.min_points}{tail}")
        sel = np.array(good)
        return from_si(Uw[sel], Yw[sel], [ids[j] for j in good], self.engine)

    def _fit(self, fit: OperatingPoints) -> dict[str, Any]:
        from gt_twin.calibration.calibrate import calibrate_multipoint

        cfg = self.config
        try:
            return calibrate_multipoint(fit, engine=self.engine, method=cfg.optimizer,
                                        runs=cfg.runs, iters=cfg.iters, pop=cfg.pop,
                                        seed=cfg.seed, do_polish=cfg.polish, holdout=0.0,
                                        mode=cfg.mode, prior=cfg.prior)
        except Exception as exc:  # noqa: BLE001 - any solver/optimizer failure
            raise _RejectError("optimizer_failed",
                               f"{cfg.optimizer} on {len(fit)} points failed: "
                               f"{type(exc).__name__}: {exc}") from exc

    def _heldout(self, held: OperatingPoints, new: CorrectionFactors,
                 current: CorrectionFactors) -> tuple[float, float]:
        """Objective F (Eq. 14 RMS, in the configured mode) of the new and the current factors
        on the held-out points."""
        from gt_twin.calibration.objective import CalibrationObjective

        obj = CalibrationObjective(self.engine, held, max_iter=50, mode=self.config.mode)
        E, ok, _ = obj.errors(np.array([new.to_array(), current.to_array()]), None, 1e-12)
        F = obj.value_from_errors(E)
        if not ok[0].all():
            bad = [held.ids[j] for j in np.flatnonzero(~ok[0])]
            raise _RejectError("solver_failed", f"steady solve with the new factors fails at "
                               f"held-out point(s) {bad}; not accepted")
        if not np.all(np.isfinite(F)):
            raise _RejectError("solver_failed", f"non-finite held-out error {F.tolist()}")
        return float(F[0]), float(F[1])

    def _record(self, result: Mapping[str, Any], points: OperatingPoints,
                held: OperatingPoints, current: CorrectionFactors, F_cur: float, F_new: float,
                report: ReadReport, ctx: Mapping[str, Any]) -> dict[str, Any]:
        from gt_twin.calibration.calibrate import make_record

        cfg = self.config
        res = {**result, "objective_holdout": F_new, "holdout_ids": list(held.ids)}
        record = make_record(res, source=str(cfg.bag_path), point_ids=list(points.ids),
                             window=list(ctx.get("data_window") or ()))
        record["mode"] = cfg.mode
        record["heldout"] = {"current": F_cur, "new": F_new, "split": cfg.split,
                             "fraction": cfg.holdout, "ids": list(held.ids)}
        record["acceptance"] = {"min_improvement": cfg.min_improvement,
                                "max_holdout_error": cfg.max_holdout_error}
        record["previous_factors"] = current.as_dict()
        window = ctx.get("data_window")
        if window:  # the window this calibration was fitted on: the next diagnoses' reference
            record["reference"] = {"bags": str(cfg.bag_path), "namespace": cfg.namespace,
                                   "mode": cfg.mode, "start": float(window[0]),
                                   "end": float(window[1])}
        record["read_report"] = report.as_dict()
        record["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        return record


# ---------------------------------------------------------------------- the diagnosis
# verdict of the newest window -> diagnostic level (docs/calibrator.md "Diagnosis"): nothing
# changed since the reference (none / model_form) is OK; a library effect named is WARN (the
# unit changed in a known way: a wash, a sensor check); a change no library effect explains is
# ERROR (the twin's predictions are not to be trusted for this unit until someone looks),
# WARN instead when the window lies outside the reference's range (then the reference, not
# the unit, is the likely cause). A diagnosis that could not run is WARN; skipped (switched
# off, no reference yet, too little data since it) is OK.
DIAGNOSIS_CODES = ("diagnosed", "disabled", "no_reference", "too_short", "failed")


@dataclass(frozen=True)
class DiagnosisOutcome:
    """Result of :meth:`CalibratorRuntime.diagnose_newest` (plant times in UTC epoch s)."""

    code: str  # one of DIAGNOSIS_CODES
    reason: str
    level: int = OK
    verdict: str | None = None  # none | model_form | <effect> | unexplained
    effect: str | None = None  # the named effect's label (e.g. compressor_fouling)
    params: dict[str, float] | None = None  # its fitted magnitudes (SI / fractions)
    shrinkage: float | None = None  # held-out systematic residual removed (fraction)
    alternatives: tuple[str, ...] = ()  # effects the data do not tell apart from it
    coverage: dict[str, Any] | None = None  # rows outside the reference's range, ...
    window: tuple[float, float] | None = None  # the diagnosed data
    reference: dict[str, Any] | None = None  # {bags, namespace, mode, start, end}
    wall_s: float = 0.0
    time: float = 0.0  # start of the diagnosis, UTC epoch s

    def as_dict(self) -> dict[str, Any]:
        """The JSON of ``calibrator/diagnosis`` (docs/calibrator.md)."""
        def fin(x: Any) -> Any:
            return x if not isinstance(x, float) or math.isfinite(x) else None

        return {"code": self.code, "level": LEVEL_NAMES[self.level], "verdict": self.verdict,
                "reason": self.reason, "effect": self.effect,
                "params": {k: fin(v) for k, v in (self.params or {}).items()} or None,
                "shrinkage": fin(self.shrinkage), "alternatives": list(self.alternatives),
                "coverage": self.coverage,
                "window": ({"start": self.window[0], "end": self.window[1]}
                           if self.window else None),
                "reference": self.reference, "wall_s": round(self.wall_s, 3),
                "time": _iso_utc(self.time)}


def _iso_utc(t: float) -> str:
    return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec="seconds") if t else ""


def diagnosis_level(verdict: str, extrapolating: bool) -> int:
    """Diagnostic level of a verdict (see DIAGNOSIS_CODES' comment)."""
    if verdict in ("none", "model_form"):
        return OK
    if verdict == "unexplained":
        return WARN if extrapolating else ERROR
    return WARN


def reference_of_record(path: str | Path) -> tuple[dict[str, Any], CorrectionFactors] | None:
    """(reference window, its accepted factors) named by a calibration record, or None when
    there is no record or it names no reference (e.g. one of ``gt-twin calibrate``)."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
        ref = data.get("reference") if isinstance(data, dict) else None
        if not isinstance(ref, dict) or not {"bags", "start", "end"} <= set(ref):
            return None
        ref = {**ref, "start": float(ref["start"]), "end": float(ref["end"])}
        return ref, CorrectionFactors.load(path)
    except (OSError, yaml.YAMLError, UnicodeDecodeError, ValueError, TypeError,
            InputError, ConfigError):
        return None


def one_line(exc: BaseException) -> str:
    """``Type: message`` on one line (at most 400 characters)."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:400]


def factors_from_values(values: Mapping[str, float]) -> CorrectionFactors:
    """``{"correction.<f>": v}`` or ``{"<f>": v}`` (all of FACTOR_NAMES) -> factors."""
    plain = {k.removeprefix("correction."): float(v) for k, v in values.items()}
    missing = [f for f in FACTOR_NAMES if f not in plain]
    if missing:
        raise ConfigError(f"correction factors missing: {missing}")
    return CorrectionFactors.from_mapping({f: plain[f] for f in FACTOR_NAMES})
