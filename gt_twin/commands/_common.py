"""Argument helpers shared by the subcommands (inputs in SI, engine and correction files)."""

from __future__ import annotations

import argparse
import sys

from gt_twin.model.correction import CorrectionFactors
from gt_twin.model.engine import TABLE7_INPUTS, TABLE7_TARGETS, Engine
from gt_twin.units import QUANTITY, deg_to_rad, fmt, inputs_from_si, quantity_arg, rpm_to_rad_s

TABLE7_INPUTS_SI = {**TABLE7_INPUTS, "IGV": deg_to_rad(TABLE7_INPUTS["IGV"])}
TABLE7_TARGETS_SI = {**TABLE7_TARGETS, "n": rpm_to_rad_s(TABLE7_TARGETS["n"])}
_UNITS = {"T0": "K (or degC)", "P0": "Pa (or kPa, bar)", "Wf": "kg/s", "Ngen": "W (or kW, MW)",
          "IGV": "deg or rad (unit required)"}


def add_engine_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine-config", default=None, help="engine YAML (default pg9171e.yaml)")
    p.add_argument("--correction", default=None,
                   help="correction factors YAML or calibration record (default: defaults)")
    p.add_argument("--humidity", type=float, default=None, help="specific humidity, kg/kg")


def add_input_arguments(p: argparse.ArgumentParser) -> None:
    for name, unit in _UNITS.items():
        p.add_argument(f"--{name}", type=quantity_arg(QUANTITY[name]), default=None,
                       metavar="VALUE[UNIT]",
                       help=f"{name}, {unit} (default: Table 7, "
                            f"{fmt(name, TABLE7_INPUTS_SI[name]).replace('%', '%%')})")


def inputs_from_args(args: argparse.Namespace) -> tuple[dict[str, float], bool]:
    """Model inputs (internal units) from SI flags; True when all equal Table 7's."""
    si = {k: (getattr(args, k) if getattr(args, k) is not None else TABLE7_INPUTS_SI[k])
          for k in _UNITS}
    is_table7 = all(getattr(args, k) is None for k in _UNITS)
    return inputs_from_si(si), is_table7


def engine_from_args(args: argparse.Namespace) -> tuple[Engine, CorrectionFactors]:
    engine = Engine(args.engine_config, humidity=args.humidity)
    factors = CorrectionFactors.load(args.correction) if args.correction else CorrectionFactors()
    return engine, factors


def progress(msg: str) -> None:
    """One progress line on stderr (bars: :mod:`gt_twin.progress`)."""
    print(msg, file=sys.stderr, flush=True)
