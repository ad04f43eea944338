"""``gt-twin replay``: a plant bag through the twin, in-process or (``--ros``) over DDS."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gt_twin.commands._common import progress
from gt_twin.errors import GtTwinError, InputError
from gt_twin.units import hms, pct, utc

NAME = "replay"
HELP = "replay a plant bag through the twin (in-process; --ros: through a live twin node)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="bag directory, .mcap file or folder of bags")
    p.add_argument("--model", choices=("icv", "cmf"), default="icv", help="dynamic model")
    p.add_argument("--mode", choices=("grid", "island"), default="grid",
                   help="grid (default): measured n in, Ngen simulated and compared; "
                        "island (the paper's): Ngen in, n simulated and compared")
    p.add_argument("--correction", default=None,
                   help="correction factors YAML or calibration record (default: defaults)")
    p.add_argument("--reference", default=None,
                   help="healthy reference bag (or the calibration record made from one): "
                        "the detectors judge residuals against it (docs/monitoring.md); 'learn': "
                        "learn the reference on the bag's first 600 s")
    p.add_argument("--alarm-method", choices=("mewma", "ewma", "cusum"), default="mewma",
                   help="with --reference: the detector that raises the alarms: mewma "
                        "(default: the unit's MEWMA, naming the channels that carry it), "
                        "ewma or cusum (per channel); all three are reported")
    p.add_argument("--out", default="replay_out",
                   help="output folder: <bag>_twin (bag) and <bag>_report.png")
    p.add_argument("--namespace", default=None,
                   help="namespace of the plant topics when the bag holds several units")
    p.add_argument("--engine-config", default=None, help="engine YAML (default pg9171e.yaml)")
    p.add_argument("--dstep", type=float, default=None, help="integration step, s")
    p.add_argument("--no-report", action="store_true", help="skip the PNG report")
    p.add_argument("--ros", action="store_true",
                   help="also play the bag to a twin_node over DDS (own ROS domain) and "
                        "check its residuals equal the in-process ones")
    p.add_argument("--rate", type=float, default=0.0,
                   help="--ros: playback rate (x recorded timing); 0: as fast as the flow "
                        "control allows")
    p.add_argument("--domain-id", type=int, default=None, help="--ros: ROS_DOMAIN_ID")
    p.add_argument("--tolerance", type=float, default=1e-9,
                   help="--ros: largest allowed |residual difference|")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from gt_twin.twin.detectors import MonitorConfig
    from gt_twin.twin.replay import (
        compare_residuals,
        read_plant_messages,
        read_warning,
        replay,
    )
    from gt_twin.twin.runtime import RuntimeConfig

    if args.rate < 0:
        raise InputError(f"--rate {args.rate}: must be >= 0 (0 = as fast as possible)")
    if args.dstep is not None and not 0.0 < args.dstep <= 1.0:
        raise InputError(f"--dstep {args.dstep}: must be in (0, 1] s")
    cfg = RuntimeConfig(model=args.model, mode=args.mode, dstep=args.dstep,
                        engine_config=args.engine_config)
    progress(f"replay: reading {args.bag}")
    msgs = read_plant_messages(args.bag, args.namespace)
    warning = read_warning(msgs.report)
    if warning:
        progress(f"replay: WARNING {warning}")
    progress(f"replay: {len(msgs)} plant messages; running the {args.model.upper()} twin "
             f"({args.mode} mode)")
    res = replay(args.bag, model=args.model, correction=args.correction, out=Path(args.out),
                 config=cfg, report=not args.no_report, messages=msgs,
                 reference=args.reference, monitor=MonitorConfig(method=args.alarm_method))
    out = res.summary()
    lines = [f"replay {args.bag} ({args.mode} mode): {res.samples} input samples, "
             f"{res.measurements} measurements, {out['residuals']} residuals, real-time "
             f"factor {res.realtime_factor:.0f}x",
             f"  bag start {utc(res.start_ns / 1e9)}, {hms(res.duration_s)} long; times "
             "below are seconds from the bag's start; residual = (measured - simulated) / "
             "measured"]
    for ch, v in out["residual_rms"].items():
        det = out["detectors"][ch]
        lines.append(f"  {ch:4s} residual RMS {pct(v, 3):>9s}  detector max {det['max']}, "
                     f"{det['warn_s']:.0f} s WARN, {det['error_s']:.0f} s ERROR"
                     + (f", first WARN at {hms(det['first_warn_s'])}"
                        if det["first_warn_s"] is not None else ""))
    if res.monitor is not None:
        al = res.monitor["alarms"]
        first = next((h for h in al["history"] if h["event"] == "raised"), None)
        lines.append(f"  reference detectors ({res.monitor['method']}, reference "
                     f"{res.monitor['source']}): "
                     + (f"first alarm: {first['text']}" if first else "no alarm"))
    if warning:
        lines.append(f"  WARNING: {warning}")
    lines.append(f"  output bag {res.output_bag}" + (f", report {res.report}"
                                                     if res.report else ""))
    if args.ros:
        from gt_twin.nodes.replay_player import ros_replay

        progress("replay: playing the bag to a twin_node over DDS")
        params: dict[str, Any] = {"dstep": args.dstep} if args.dstep is not None else {}
        if args.engine_config:
            params["engine_config"] = args.engine_config
        pr = ros_replay(msgs, model=args.model, mode=args.mode, correction=args.correction,
                        rate=args.rate,
                        domain_id=args.domain_id, expected_residuals=out["residuals"],
                        expected_acks=res.outputs["twin/measurements"], parameters=params)
        cmp = compare_residuals(res.residual_map(), pr.residuals)
        equal = (cmp["max_abs_diff"] <= args.tolerance and not cmp["only_in_process"]
                 and not cmp["only_ros"])
        out["ros"] = {**cmp, "equal": equal, "tolerance": args.tolerance,
                      "residuals": len(pr.residuals), "acks": pr.acks, "wall_s": pr.wall_s,
                      "inputs_per_s": res.samples / pr.wall_s if pr.wall_s else None,
                      "realtime_factor": res.duration_s / pr.wall_s if pr.wall_s else None,
                      "rate": args.rate}
        lines.append(f"  --ros: {len(pr.residuals)} residuals from twin_node, max |diff| "
                     f"{cmp['max_abs_diff']:.3g} -> {'EQUAL' if equal else 'DIFFERENT'}")
        if not equal:
            raise GtTwinError(f"--ros residuals differ from the in-process ones: {cmp}")
    out["summary"] = "\n".join(lines)
    return out
