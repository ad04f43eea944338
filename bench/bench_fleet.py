"""Fleet in one process: how many 50 Hz units one core sustains without dropping a sample.

Run: .venv/bin/python bench/bench_fleet.py [--units 1 2 4 8 12 16] [--duration 20] [--json]

For each N: ``twin_fleet --units N`` (N twin_nodes on one SingleThreadedExecutor, one
process, grid mode, ICV, default parameters) pinned to one core (``taskset -c 1`` when
there is more than one core and taskset exists), in its own ROS domain. When all N twins
are active, a plant process (this script with ``--plant``, on core 0) publishes for each
unit ``plant/inputs`` (Table 7 inputs with n = 3000 rpm, Wf +-1 % sine of 20 s period)
and ``plant/measurements`` at 50 Hz (plant stamps 20 ms apart, absolute deadlines) for
``--duration`` s. Then the twins' own /diagnostics counters are read once they stop
moving, per unit:

- ``received``: the twin's ``inputs`` and ``measurements`` against the plant's ``sent``;
- ``lost``: the sum of the twin's loss counters (inputs_rejected, inputs_missing,
  measurements_missing, queue_dropped, late_dropped, reset_dropped, dds_lost_inputs,
  dds_lost_measurements, input_gaps, measurement_gaps);

and the fleet process's CPU time (/proc/PID/stat utime+stime) over the publishing window:
``cpu_core`` (fraction of one core) and ``cpu_per_unit`` (core fraction per unit).
``sustained``: every unit received every sample and nothing was lost. The machine is shared:
other jobs on core 1 lower the figure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

RATE = 50.0
LOSS_KEYS = ("inputs_rejected", "inputs_missing", "measurements_missing", "queue_dropped",
             "late_dropped", "reset_dropped", "dds_lost_inputs", "dds_lost_measurements",
             "input_gaps", "measurement_gaps")


def _names(n: int) -> list[str]:
    from gt_twin.nodes.fleet import unit_names

    return unit_names("", n)


# ---------------------------------------------------------------------- plant process
def plant(units: int, duration: float, domain: int) -> None:
    """Publish every unit's plant topics at 50 Hz; print START, then one JSON line."""
    import rclpy
    from sensor_msgs.msg import JointState

    from gt_twin.model.engine import TABLE7_INPUTS, TABLE7_TARGETS
    from gt_twin.nodes.twin_node import PLANT_QOS

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("fleet_plant", context=ctx)
    pubs = [(node.create_publisher(JointState, f"/{u}/plant/inputs", PLANT_QOS),
             node.create_publisher(JointState, f"/{u}/plant/measurements", PLANT_QOS))
            for u in _names(units)]
    end = time.monotonic() + 30.0
    while time.monotonic() < end and not all(
            a.get_subscription_count() >= 1 and b.get_subscription_count() >= 1
            for a, b in pubs):
        time.sleep(0.05)
    in_names = ["T0", "P0", "Wf", "Ngen", "IGV", "n"]
    u0 = [TABLE7_INPUTS["T0"], TABLE7_INPUTS["P0"], TABLE7_INPUTS["Wf"],
          TABLE7_INPUTS["Ngen"], math.radians(TABLE7_INPUTS["IGV"]), 3000.0 * math.pi / 30]
    y_names = ["T3", "P3", "T7", "P7", "n"]
    y0 = [TABLE7_TARGETS["T3"], TABLE7_TARGETS["P3"], TABLE7_TARGETS["T7"],
          TABLE7_TARGETS["P7"], 3000.0 * math.pi / 30]
    n_steps = int(round(duration * RATE))
    stamp0 = time.time_ns()
    print("START", flush=True)
    t0 = time.monotonic()
    late = 0.0
    for k in range(n_steps):
        due = t0 + k / RATE
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        else:
            late = max(late, -wait)
        sec, nsec = divmod(stamp0 + k * 20_000_000, 1_000_000_000)
        wf = 1.0 + 0.01 * math.sin(2.0 * math.pi * k / (20.0 * RATE))
        for a, b in pubs:
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            m.name, m.position = y_names, y0
            b.publish(m)
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            m.name = in_names
            m.position = [u0[0], u0[1], u0[2] * wf, u0[3], u0[4], u0[5]]
            a.publish(m)
    wall = time.monotonic() - t0
    print(json.dumps({"sent": n_steps, "wall_s": wall, "max_late_s": late}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


# ---------------------------------------------------------------------- one fleet size
def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pin(core: int) -> list[str]:
    if shutil.which("taskset") and (os.cpu_count() or 1) > 1:
        return ["taskset", "-c", str(core)]
    return []


def one_fleet(units: int, duration: float, domain: int) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from gt_twin.nodes.twin_node import OUTPUT_QOS

    names = _names(units)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("fleet_bench", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    last: dict[str, dict[str, str]] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            unit = st.name.split("/")[1] if st.name.count("/") >= 2 else ""
            if unit in names and st.name.endswith("twin_node: model"):
                last[unit] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, OUTPUT_QOS)

    def spin_for(seconds: float, until=lambda: False) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until():
                return True
            ex.spin_once(timeout_sec=0.05)
        return until()

    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "PYTHONPATH": str(REPO)}
    fleet = subprocess.Popen([*_pin(1), sys.executable, "-m", "gt_twin.nodes.fleet",
                              "--units", str(units)], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    t_start = time.monotonic()
    out: dict = {"units": units}
    try:
        running = spin_for(300.0, lambda: len(last) == units and all(
            "lifecycle_state" not in v and "state" not in v for v in last.values()))
        out["start_s"] = time.monotonic() - t_start
        if not running:
            out["error"] = f"only {len(last)} of {units} twins came up"
            return out
        plant_p = subprocess.Popen(
            [*_pin(0), sys.executable, __file__, "--plant", str(units), "--duration",
             str(duration), "--domain", str(domain)], env=env, stdout=subprocess.PIPE,
            text=True)
        assert plant_p.stdout is not None
        line = plant_p.stdout.readline()  # START (after discovery)
        cpu0, w0 = _cpu_s(fleet.pid), time.monotonic()
        if line.strip() != "START":
            out["error"] = f"plant did not start: {line!r}"
            return out
        while plant_p.poll() is None:
            ex.spin_once(timeout_sec=0.05)
        cpu1, w1 = _cpu_s(fleet.pid), time.monotonic()
        report = json.loads(plant_p.stdout.readline())
        sent = report["sent"]

        def settled() -> bool:
            return all(int(v.get("inputs", 0)) >= sent for v in last.values())

        spin_for(15.0, settled)  # let a backlog drain, then one more period
        spin_for(1.5)
        received_in = [int(last[u].get("inputs", 0)) for u in names]
        received_meas = [int(last[u].get("measurements", 0)) for u in names]
        lost = {k: sum(int(last[u].get(k, 0)) for u in names) for k in LOSS_KEYS}
        cpu_core = (cpu1 - cpu0) / (w1 - w0)
        out.update(sent_per_unit=sent, plant_wall_s=report["wall_s"],
                   plant_max_late_s=report["max_late_s"],
                   received_inputs_min=min(received_in),
                   received_measurements_min=min(received_meas),
                   dropped=sum(sent - r for r in received_in)
                   + sum(sent - r for r in received_meas),
                   lost=sum(lost.values()), lost_by_counter={k: v for k, v in lost.items()
                                                             if v},
                   cpu_core=cpu_core, cpu_per_unit=cpu_core / units,
                   realtime_factor_min=min(float(last[u].get("realtime_factor_total", "nan"))
                                           for u in names))
        out["sustained"] = out["dropped"] == 0 and out["lost"] == 0
        return out
    finally:
        fleet.send_signal(signal.SIGINT)
        try:
            fleet.wait(timeout=60)
        except subprocess.TimeoutExpired:
            fleet.kill()
            fleet.wait()
        out["fleet_rc"] = fleet.returncode
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--units", type=int, nargs="+", default=[1, 2, 4, 8, 12, 16])
    ap.add_argument("--duration", type=float, default=20.0, help="s of plant data per size")
    ap.add_argument("--keep-going", action="store_true",
                    help="run every size even after one was not sustained")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plant", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--domain", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.plant:
        plant(args.plant, args.duration, args.domain)
        return
    domain = 100 + os.getpid() % 60
    rows = []
    for n in args.units:
        row = one_fleet(n, args.duration, domain)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
        if not row.get("sustained") and not args.keep_going:
            break
    best = max((r["units"] for r in rows if r.get("sustained")), default=0)
    if args.json:
        print(json.dumps({"rows": rows, "units_sustained": best, "pinned": bool(_pin(1))}))
        return
    print(f"fleet on one core ({'taskset -c 1' if _pin(1) else 'not pinned'}), 50 Hz per "
          f"unit, {args.duration:g} s of plant data per size")
    print(f"{'units':>5} {'sent/unit':>9} {'recv min':>8} {'dropped':>7} {'lost':>5} "
          f"{'cpu core':>8} {'cpu/unit':>8} {'rtf min':>8} {'start s':>7} sustained")
    for r in rows:
        if "error" in r:
            print(f"{r['units']:5d} error: {r['error']}")
            continue
        print(f"{r['units']:5d} {r['sent_per_unit']:9d} {r['received_inputs_min']:8d} "
              f"{r['dropped']:7d} {r['lost']:5d} {r['cpu_core']:8.2f} "
              f"{r['cpu_per_unit']:8.3f} {r['realtime_factor_min']:8.1f} "
              f"{r['start_s']:7.1f} {r['sustained']}")
    print(f"units sustained on one core with no sample dropped: {best}")


if __name__ == "__main__":
    main()
