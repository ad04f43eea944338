"""``gt-twin bench``: the performance figures (runs ``bench/run_bench.py`` of a checkout)."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path
from typing import Any

from gt_twin.errors import GtTwinError
from gt_twin.progress import bar as progress_bar

NAME = "bench"
HELP = "performance figures: steady solve, ICV/CMF real-time factors, MIDBO run, twin"
MIDBO_RUN_TARGET_S = 5.0  # one MIDBO calibration run (README, "Correction")
RUN_BENCH = Path(__file__).resolve().parents[2] / "bench" / "run_bench.py"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="shorter runs")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if not RUN_BENCH.exists():
        raise GtTwinError(f"{RUN_BENCH} not found: the benchmarks run from a source checkout")
    spec = importlib.util.spec_from_file_location("run_bench", RUN_BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with progress_bar(total=len(mod.SECTIONS), desc=NAME, unit="section") as bar:
        def section(name: str) -> None:
            if bar.n or name != mod.SECTIONS[0]:
                bar.update(1)
            bar.set_postfix_str(name)

        res = mod.collect(args.quick, section)
        bar.update(1)
    res["targets_missed"] = missed_targets(res)
    tw = res["twin"]
    miss = ", ".join(res["targets_missed"]) or "none"
    res["summary"] = (
        f"steady {res['steady_ms']:.3f} ms cold / {res['steady']['steady_warm_ms']:.3f} ms warm "
        f"| ICV {res['icv_realtime_factor']:.0f}x | CMF {res['cmf_realtime_factor']:.0f}x real "
        f"time (ICV/CMF {res['icv_over_cmf']:.2f}) | MIDBO run {res['midbo_run_s']:.2f} s | "
        f"twin: runtime {tw['runtime_max_input_hz']:.0f} inputs/s "
        f"({tw['runtime_margin_at_50hz']:.0f}x 50 Hz), node {tw['node_margin_at_50hz']:.0f}x "
        f"50 Hz, latency {tw['latency_ms_median']:.2f} ms, replay "
        f"{tw['replay_realtime_factor_10hz_with_bag']:.0f}x (10 Hz) / "
        f"{tw['replay_realtime_factor_50hz_with_bag']:.0f}x (50 Hz) real time | steady state "
        f"for {res['grid_feasible_fraction']:.1%} (grid) / {res['island_feasible_fraction']:.1%} "
        f"(island) of 1,000 random factor vectors | targets missed: {miss}")
    return res



def missed_targets(res: dict[str, Any]) -> list[str]:
    """The performance targets a run misses, each as 'name value vs limit'."""
    st, tw = res["steady"], res["twin"]
    t_st, t_tw = st.get("targets", {}), tw.get("targets", {})
    checks = [
        ("steady cold", st["steady_cold_ms"], t_st.get("steady_cold_ms"), True, "ms"),
        ("steady warm", st["steady_warm_ms"], t_st.get("steady_warm_ms"), True, "ms"),
        ("MIDBO run", res["midbo_run_s"], MIDBO_RUN_TARGET_S, True, "s"),
        ("twin runtime margin", tw["runtime_margin_at_50hz"], t_tw.get("input_rate_margin"),
         False, "x"),
        ("twin node margin", tw["node_margin_at_50hz"], t_tw.get("input_rate_margin"), False,
         "x"),
        ("twin latency", tw["latency_ms_median"], t_tw.get("latency_ms_median"), True, "ms"),
        ("replay 10 Hz", tw["replay_realtime_factor_10hz_with_bag"],
         t_tw.get("replay_realtime_factor"), False, "x"),
        ("replay 50 Hz", tw["replay_realtime_factor_50hz_with_bag"],
         t_tw.get("replay_realtime_factor"), False, "x"),
    ]
    out = []
    for name, v, lim, at_most, unit in checks:
        if lim is None or v is None:
            continue
        if (v > lim) if at_most else (v < lim):
            out.append(f"{name} {v:.3g} {unit} ({'<=' if at_most else '>='} {lim:g} {unit})")
    return out
