"""Cold start of twin_node: process launch -> first /diagnostics -> first twin/measurements.

Run: .venv/bin/python bench/bench_cold_start.py [--runs 5] [--before-runs 1] [--json]

Each run starts ``python -m gt_twin.nodes.twin_node`` (default parameters: autostart,
diagnostics_period 1 s, grid mode, ICV) in its own ROS domain with ``NUMBA_CACHE_DIR`` set,
from a probe process (rclpy) that publishes a steady plant (Table 7 inputs with n =
3000 rpm on plant/inputs, 50 Hz, stamped with the wall clock) from the start and times,
from the ``Popen``:

- ``first_diagnostics_s``: the first /diagnostics status of the node (any state),
- ``ready_diagnostics_s``: the first /diagnostics status of the running model (not
  "warming up", not a lifecycle state),
- ``first_measurements_s``: the first twin/measurements message (the model ran a step),

then sends SIGINT. ``compiled`` is the number of kernel files numba wrote to the cache
during the start (0: every kernel came from the cache). Phases, side by side:

- ``before``: an empty cache (what a first start after an install did before
  `gt-twin warmup`), one fresh cache directory per run;
- ``after``: the same cache directory after one ``gt-twin warmup`` (timed, ``warmup_s``).

Also ``python -X importtime -c "import gt_twin.nodes.twin_node"``: the import cost by
top-level package (cumulative ms, one run). Medians of the runs; a shared, noisy 2-core
machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

NS = "/coldstart"
# node_up_log_s: the node's first log line (imports done, node created, configure begins);
# ready_log_s: its "twin ready" line (configured and active: the node's own readiness);
# the other three: what a peer sees over DDS (includes discovery)
KEYS = ("node_up_log_s", "ready_log_s", "first_diagnostics_s", "ready_diagnostics_s",
        "first_measurements_s")
NODE = f"{NS}/twin_node: model"
PERIOD = 0.02  # s: the plant's 50 Hz


def _cache_files(root: Path) -> int:
    return sum(1 for _ in root.rglob("*.nbc")) if root.is_dir() else 0


def _plant_values() -> tuple[list[str], list[float]]:
    """Table 7 inputs (SI, IGV rad) and n = 3000 rpm (rad/s), as a grid plant sends them."""
    from gt_twin.model.engine import TABLE7_INPUTS

    names = ["T0", "P0", "Wf", "Ngen", "IGV", "n"]
    values = [TABLE7_INPUTS["T0"], TABLE7_INPUTS["P0"], TABLE7_INPUTS["Wf"],
              TABLE7_INPUTS["Ngen"], math.radians(TABLE7_INPUTS["IGV"]),
              3000.0 * math.pi / 30.0]
    return names, [float(v) for v in values]


def one_start(cache: Path, domain: int, timeout: float) -> dict[str, float]:
    """One launch of twin_node timed by an rclpy probe; seconds from the Popen."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from gt_twin.nodes.twin_node import OUTPUT_QOS, PLANT_QOS

    names, values = _plant_values()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("cold_start_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    times: dict[str, float] = {}
    t0 = [0.0]

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name != NODE:
                continue
            now = time.monotonic() - t0[0]
            times.setdefault("first_diagnostics_s", now)
            keys = {kv.key for kv in st.values}
            if "lifecycle_state" not in keys and "state" not in keys:
                times.setdefault("ready_diagnostics_s", now)

    def on_meas(_msg: JointState) -> None:
        times.setdefault("first_measurements_s", time.monotonic() - t0[0])

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, OUTPUT_QOS)
    node.create_subscription(JointState, f"{NS}/twin/measurements", on_meas, OUTPUT_QOS)
    pub = node.create_publisher(JointState, f"{NS}/plant/inputs", PLANT_QOS)

    def tick() -> None:
        m = JointState()
        m.header.stamp = node.get_clock().now().to_msg()
        m.name, m.position = names, values
        pub.publish(m)

    node.create_timer(PERIOD, tick)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "ROS_DOMAIN_ID": str(domain),
           "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH"))
                                         if p)}
    before = _cache_files(cache)
    t0[0] = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-u", "-m", "gt_twin.nodes.twin_node",
                             "--ros-args", "-r", f"__ns:={NS}"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def read_log() -> None:  # the node's own log lines, timed on arrival
        assert proc.stdout is not None
        for line in proc.stdout:
            now = time.monotonic() - t0[0]
            if "loading the model kernels" in line:
                times.setdefault("node_up_log_s", now)
            elif "twin ready" in line:
                times.setdefault("ready_log_s", now)

    reader = threading.Thread(target=read_log, daemon=True)
    reader.start()
    try:
        end = t0[0] + timeout
        while not {"first_measurements_s", "ready_diagnostics_s", "ready_log_s"} <= set(times) \
                and time.monotonic() < end and proc.poll() is None:
            ex.spin_once(timeout_sec=0.01)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        reader.join(10.0)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    out = {k: times.get(k, math.nan) for k in KEYS}
    out["compiled"] = float(_cache_files(cache) - before)
    out["rc"] = float(proc.returncode)
    return out


def import_costs() -> dict[str, float]:
    """Import ms of ``gt_twin.nodes.twin_node`` (``total``) and, per top-level package,
    its outermost import (cumulative: numba's includes numpy's share it triggered)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    run = subprocess.run([sys.executable, "-X", "importtime", "-c",
                          "import gt_twin.nodes.twin_node"], env=env, capture_output=True,
                         text=True, timeout=300)
    costs: dict[str, float] = {}
    for line in run.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \| (\s*)(\S+)", line)
        if not m:
            continue
        top = m.group(4).split(".")[0]
        costs[top] = max(costs.get(top, 0.0), int(m.group(2)) / 1000.0)
        if m.group(4) == "gt_twin.nodes.twin_node":
            costs["total"] = int(m.group(2)) / 1000.0
    return dict(sorted(costs.items(), key=lambda kv: -kv[1]))


def _median(rows: list[dict[str, float]], key: str) -> float:
    vals = [r[key] for r in rows if math.isfinite(r[key])]
    return statistics.median(vals) if vals else math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="starts after the warm-up")
    ap.add_argument("--before-runs", type=int, default=1,
                    help="starts with an empty cache (each compiles for ~30-120 s)")
    ap.add_argument("--timeout", type=float, default=400.0, help="s per start")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    domain = 150 + os.getpid() % 60
    phases: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
    warm: dict = {}
    with tempfile.TemporaryDirectory(prefix="gt_cold_") as tmp:
        for k in range(args.before_runs):
            cache = Path(tmp) / f"empty{k}"
            cache.mkdir()
            phases["before"].append(one_start(cache, domain, args.timeout))
            print(f"before {k + 1}: {phases['before'][-1]}", file=sys.stderr)
        cache = Path(tmp) / "warm"
        cache.mkdir()
        t = time.monotonic()
        env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(REPO)}
        run = subprocess.run([sys.executable, "-m", "gt_twin.cli", "warmup", "--json"],
                             env=env, capture_output=True, text=True, timeout=1800)
        warm = {"warmup_s": time.monotonic() - t, "rc": run.returncode,
                **(json.loads(run.stdout) if run.returncode == 0 else {})}
        for k in range(args.runs):
            phases["after"].append(one_start(cache, domain, args.timeout))
            print(f"after {k + 1}: {phases['after'][-1]}", file=sys.stderr)
    imports = import_costs()
    keys = KEYS
    result = {
        "phases": {name: {"runs": len(rows), **{k: _median(rows, k) for k in keys},
                          "compiled_max": max((r["compiled"] for r in rows), default=0.0),
                          "rc": sorted({int(r["rc"]) for r in rows}), "all": rows}
                   for name, rows in phases.items()},
        "warmup_s": warm.get("warmup_s"), "warmup_kernel_files": warm.get("kernel_files"),
        "import_ms": imports,
    }
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"gt-twin warmup: {warm.get('warmup_s', math.nan):.1f} s, "
          f"{warm.get('kernel_files')} kernel files")
    print("medians, s from the Popen")
    print(f"{'phase':8} {'runs':>4} {'node up':>8} {'ready log':>9} {'1st /diag':>9} "
          f"{'ready /diag':>11} {'1st twin/meas':>13} {'compiled at start':>18}")
    for name, ph in result["phases"].items():
        print(f"{name:8} {ph['runs']:4d} {ph['node_up_log_s']:8.2f} {ph['ready_log_s']:9.2f} "
              f"{ph['first_diagnostics_s']:9.2f} {ph['ready_diagnostics_s']:11.2f} "
              f"{ph['first_measurements_s']:13.2f} {ph['compiled_max']:18.0f}")
    b, a = result["phases"]["before"], result["phases"]["after"]
    if b["runs"] and a["runs"]:
        print(f"ratio before/after, first twin/measurements: "
              f"{b['first_measurements_s'] / a['first_measurements_s']:.1f}")
    print("import ms (python -X importtime, cumulative): "
          + ", ".join(f"{k} {v:.0f}" for k, v in list(imports.items())[:8]))


if __name__ == "__main__":
    main()
