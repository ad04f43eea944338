"""All performance figures side by side in one run (the ``gt-twin bench`` keys).

    .venv/bin/python bench/run_bench.py [--quick]

Prints one JSON object: steady_ms (cold solve), icv_realtime_factor and
cmf_realtime_factor (dstep 0.02 s), midbo_run_s (T = 100, pop = 100, Table 7), plus the
twin node / replay figures and the raw blocks of each benchmark. The machines are noisy:
each figure is a median of repeats taken in this one process; compare ratios.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH.parent))
sys.path.insert(0, str(BENCH.parent / "test"))  # bench_twin uses the test bag helper


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


SECTIONS = ("steady solve", "feasible factor vectors", "ICV/CMF dynamics", "MIDBO run",
            "twin runtime, node and replay")


def collect(quick: bool = False, section=None) -> dict:
    """All figures; ``section(name)`` (optional) is called before each of ``SECTIONS``."""
    from gt_twin.studies.benchmarking import feasible_fractions, steady_figures

    tell = section or (lambda name: None)
    tell(SECTIONS[0])
    steady = steady_figures()
    tell(SECTIONS[1])
    feasible = feasible_fractions(n_vectors=1000)
    tell(SECTIONS[2])
    dyn = _load("bench_dynamics").dynamics_figures(duration=60.0 if quick else 120.0,
                                                   repeats=3)
    tell(SECTIONS[3])
    cal = _load("bench_calibration").calibration_figures(repeats=1 if quick else 3)
    tell(SECTIONS[4])
    twin = _load("bench_twin").twin_figures(quick=quick)
    return {
        "steady_ms": steady["steady_cold_ms"],
        "icv_realtime_factor": dyn["icv_realtime_factor"],
        "cmf_realtime_factor": dyn["cmf_realtime_factor"],
        "icv_over_cmf": dyn["icv_realtime_factor"] / dyn["cmf_realtime_factor"],
        "midbo_run_s": cal["midbo_run_s"],
        "grid_feasible_fraction": feasible["grid_feasible_fraction"],
        "island_feasible_fraction": feasible["island_feasible_fraction"],
        "steady": steady, "dynamics": dyn, "calibration": cal, "twin": twin,
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    a = ap.parse_args()
    print(json.dumps(collect(a.quick), indent=2, default=float))
