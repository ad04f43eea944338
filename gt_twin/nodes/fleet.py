"""``twin_fleet``: the twins of N units in one process, served by one executor.

One :class:`~gt_twin.nodes.twin_node.TwinNode` per unit, each in its namespace
(``/unit1`` ... or the names given), all on one SingleThreadedExecutor on one thread, one
sized :class:`~gt_twin.model.engine.Engine` shared by all (the model state is per node).
Every node is the normal managed twin (its own parameters, lifecycle services,
/diagnostics); ``--ros-args`` (``-p``, ``--params-file``) apply to every unit::

    twin_fleet --units 8                                  # /unit1 ... /unit8
    ros2 run gt_twin twin_fleet --names gt11,gt12 --ros-args -p mode:=island

How many 50 Hz units one core sustains: bench/bench_fleet.py, docs/twin.md ("Fleet").
"""

from __future__ import annotations

import argparse
import sys

from gt_twin.nodes.twin_node import TwinNode, run_twins


def unit_names(names: str, units: int, prefix: str = "unit") -> list[str]:
    """``names`` (comma separated) when given, else ``<prefix>1`` .. ``<prefix><units>``."""
    given = [n.strip().strip("/") for n in names.split(",") if n.strip().strip("/")]
    if given:
        if len(set(given)) != len(given):
            raise ValueError(f"--names: duplicate namespaces in {names!r}")
        return given
    if units < 1:
        raise ValueError(f"--units must be >= 1, got {units}")
    return [f"{prefix}{i}" for i in range(1, units + 1)]


def make_fleet(names: list[str], engine_config: str | None = None,
               **kwargs) -> list[TwinNode]:
    """One deferred-start TwinNode per namespace in ``names``, sharing one Engine;
    ``kwargs`` go to every node (context, parameter_overrides, ...)."""
    from gt_twin.model.engine import Engine

    engine = Engine(engine_config or None)
    return [TwinNode(namespace=f"/{name}", defer_start=True, engine=engine, **kwargs)
            for name in names]


def main(argv: list[str] | None = None) -> None:
    """Parse ``--units/--names/--prefix`` (before ``--ros-args``) and run the fleet."""
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else ["twin_fleet", *argv]
    ap = argparse.ArgumentParser(prog="twin_fleet", description=__doc__.split("\n")[0])
    ap.add_argument("--units", type=int, default=2, help="number of units (default 2)")
    ap.add_argument("--names", default="", help="comma-separated unit namespaces "
                    "(default: <prefix>1..<prefix>N)")
    ap.add_argument("--prefix", default="unit", help="namespace prefix (default unit)")
    ap.add_argument("--engine-config", default="",
                    help="engine YAML shared by all units; must equal the engine_config "
                         "parameter (default: the packaged pg9171e.yaml)")
    args = ap.parse_args(remove_ros_args(argv)[1:])
    if any("__ns:=" in a for a in argv):
        raise SystemExit("twin_fleet: __ns remapping would put every unit in one "
                         "namespace; use --names")
    try:
        names = unit_names(args.names, args.units, args.prefix)
    except ValueError as exc:
        raise SystemExit(f"twin_fleet: {exc}") from None
    run_twins(lambda: make_fleet(names, args.engine_config), argv)


if __name__ == "__main__":
    main()
