"""``gt-twin steady``: one steady-state CMF solve (Eqs. 3-5), default the Table 7 case."""

from __future__ import annotations

import argparse
import math
from typing import Any

from gt_twin.commands._common import (
    TABLE7_INPUTS_SI,
    TABLE7_TARGETS_SI,
    add_engine_arguments,
    add_input_arguments,
    engine_from_args,
    inputs_from_args,
)
from gt_twin.errors import SolverError
from gt_twin.model.layout import measured_for
from gt_twin.model.steady import SteadySolver
from gt_twin.units import fmt, inputs_to_si, pct, quantity_arg, rad_s_to_rpm, rpm_to_rad_s

NAME = "steady"
HELP = "steady-state CMF solve (default: the paper's Table 7 inputs)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_input_arguments(p)
    add_engine_arguments(p)
    p.add_argument("--mode", choices=("grid", "island", "speed", "load"), default="grid",
                   help="grid (default): n and Wf given, Ngen simulated (a unit on the grid); "
                        "island (alias speed, the paper's): Wf and Ngen given, n solved; "
                        "load: n and Ngen given, Wf solved (default: %(default)s)")
    p.add_argument("--n", type=quantity_arg("speed"), default=None, metavar="VALUE[UNIT]",
                   help="shaft speed, rad/s or rpm (grid and load modes; default: Table 7's "
                        "3000 rpm = 314.16 rad/s)")
    p.add_argument("--tol", type=_tolerance, default=1e-10,
                   help="residual tolerance on max |eps| (finite, 1e-15 <= tol <= 1e-3)")


def _tolerance(text: str) -> float:
    """A Newton tolerance: finite, in [1e-15, 1e-3] (smaller never converges in float64)."""
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--tol {text!r} is not a number") from exc
    if not (math.isfinite(v) and 1e-15 <= v <= 1e-3):
        raise argparse.ArgumentTypeError(f"--tol {text} must be finite, in [1e-15, 1e-3]")
    return v


def stations_si(st: dict[str, float]) -> dict[str, float]:
    """Station dict with the shaft speed converted to rad/s (everything else is SI)."""
    out = dict(st)
    out["n"] = rpm_to_rad_s(st["n"])
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    engine, factors = engine_from_args(args)
    inputs, is_table7 = inputs_from_args(args)
    solver = SteadySolver(engine, tol=args.tol)
    mode = "island" if args.mode == "speed" else args.mode
    n = rad_s_to_rpm(args.n) if args.n is not None else TABLE7_TARGETS_SI["n"] * 30 / math.pi
    r = solver.solve(inputs, factors, mode=mode, n=n, warm=False)
    channels = measured_for(mode) if mode != "load" else measured_for("island")
    outputs = r.outputs() if r.converged else {k: None for k in channels}
    targets = None
    if is_table7 and mode != "load":
        targets = {k: TABLE7_TARGETS_SI[k] if k != "Ngen" else TABLE7_INPUTS_SI["Ngen"]
                   for k in channels}
    rel = None
    if targets and r.converged:
        rel = {k: (targets[k] - outputs[k]) / targets[k] for k in channels}
    res: dict[str, Any] = {
        "converged": r.converged, "status": r.status, "iterations": r.iterations,
        "max_abs_residual": r.max_abs_residual, "residuals": r.residuals,
        "outputs": outputs, "targets": targets, "rel_error": rel,
        "inputs": inputs_to_si(r.inputs), "mode": mode, "calls": r.calls,
        "factors": factors.as_dict(),
        "stations": stations_si(r.stations) if r.converged else None,
    }
    lines = [f"steady ({mode} mode): {r.status} in {r.iterations} iterations, "
             f"max|eps| = {r.max_abs_residual:.2e} (relative)"]
    given = inputs_to_si(r.inputs)
    solved = {"island": "n", "load": "Wf"}.get(mode)
    if mode in ("grid", "load"):
        given["n"] = rpm_to_rad_s(n)
    lines.append("  given: " + ", ".join(f"{k} {fmt(k, v)}" for k, v in given.items()
                                         if k != solved and not (mode == "grid" and k == "Ngen")
                                         and not (mode == "island" and k == "n")))
    if r.converged and solved == "Wf":
        lines.append(f"  Wf   = {fmt('Wf', r.inputs['Wf']):>14s}  (solved)")
    if r.converged:
        for k in channels:
            if k in given and k != solved:
                continue  # load mode: n is given
            err = (f"  rel.err {pct(rel[k], 3, sign=True)} (Table 7: {fmt(k, targets[k])})"
                   if rel else "")
            tag = "  (solved)" if k in ("Ngen", "n") else ""
            lines.append(f"  {k:4s} = {fmt(k, outputs[k]):>14s}{tag}{err}")
    else:
        lines.append("  last residuals: " + ", ".join(f"{k} {pct(v, 3, sign=True)}"
                                                      for k, v in r.residuals.items()))
    res["summary"] = "\n".join(lines)
    if not r.converged:
        raise SolverError(f"steady ({mode} mode) did not converge: {r.status}, max |eps| = "
                          f"{r.max_abs_residual:.3g} after {r.iterations} iterations", res)
    return res
