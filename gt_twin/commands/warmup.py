"""``gt-twin warmup``: compile the model's numba kernels into the on-disk cache once.

Every jitted function is ``@njit(cache=True)``; the cache lives under
``gt_twin/model/__pycache__/numba-<hash of the model sources>`` (or ``NUMBA_CACHE_DIR``,
see :mod:`gt_twin.model`). Without it the first start of a node after an install or a model
change compiles for ~30-60 s; after it the start loads the kernels in well under a second
(docs/twin.md, "Cold start"). ``make`` (the Makefile's install step) and a colcon build
(setup.py) run it; after a plain ``pip install`` run ``gt-twin warmup`` once.

What it exercises: the engine sizing and steady solver, the twin runtime's start-up and
step kernels for every model (icv, cmf) and mode (grid, island), and the calibration
objective's serial and parallel batch solves in both modes (the calibrator's runs).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from gt_twin.commands._common import progress

NAME = "warmup"
HELP = ("compile and cache the model kernels (numba) so that the nodes start in seconds; "
        "run once after an install (make and colcon do)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine-config", default=None,
                   help="engine YAML (default: the packaged pg9171e.yaml)")


def cache_files(cache_dir: str | Path) -> int:
    """Number of compiled-kernel files (``*.nbc``) under ``cache_dir``."""
    root = Path(cache_dir)
    return sum(1 for _ in root.rglob("*.nbc")) if root.is_dir() else 0


def warm_up(engine_config: str | None = None) -> dict[str, float]:
    """Load (first time: compile) every kernel the nodes and the CLI start with; returns
    the seconds each part took."""
    import numpy as np

    from gt_twin.calibration.objective import PARALLEL_MIN_ROWS, CalibrationObjective
    from gt_twin.calibration.points import table7_point
    from gt_twin.model.correction import CorrectionFactors
    from gt_twin.model.engine import Engine
    from gt_twin.twin.runtime import RuntimeConfig, TwinRuntime

    took: dict[str, float] = {}
    t = time.perf_counter()
    engine = Engine(engine_config)
    took["engine"] = time.perf_counter() - t
    for model in ("icv", "cmf"):
        for mode in ("grid", "island"):
            t = time.perf_counter()
            progress(f"warmup: twin {model} {mode}")
            TwinRuntime(RuntimeConfig(model=model, mode=mode, engine_config=engine_config),
                        CorrectionFactors(), engine=engine).warm_up()
            took[f"twin_{model}_{mode}"] = time.perf_counter() - t
    point = table7_point(engine)
    c0 = CorrectionFactors().to_array()
    for mode in ("grid", "island"):
        t = time.perf_counter()
        progress(f"warmup: calibration objective {mode}")
        objective = CalibrationObjective(engine, point, mode=mode)
        for rows in (4, PARALLEL_MIN_ROWS):  # serial and parallel batches
            objective(np.tile(c0, (rows, 1)))
        took[f"calibration_{mode}"] = time.perf_counter() - t
    return took


def run(args: argparse.Namespace) -> dict[str, Any]:
    t0 = time.perf_counter()
    from numba.core import config

    import gt_twin.model  # noqa: F401 - sets numba's cache directory

    before = cache_files(config.CACHE_DIR)
    took = warm_up(args.engine_config)
    after = cache_files(config.CACHE_DIR)
    total = time.perf_counter() - t0
    return {"cache_dir": str(config.CACHE_DIR), "kernel_files_before": before,
            "kernel_files": after, "compiled": after - before, "seconds": took,
            "wall_s": total,
            "summary": f"numba cache {config.CACHE_DIR}: {after} kernel files "
                       f"({after - before} new) in {total:.1f} s"}
