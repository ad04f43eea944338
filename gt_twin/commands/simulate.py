"""``gt-twin simulate``: a dynamic run (ICV or CMF) with input steps from the Table 7 trim.

``--mode grid`` (default): the unit on the grid, n held at the design speed (a boundary
condition, steppable as ``n:+0.1%``), Ngen simulated; ``--mode island`` (the paper's): the
load Ngen is an input and n is integrated. ``response`` gives, per channel, the value
before the step and at the end, the change and the times to 63 % and 95 % of it.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np

from gt_twin.errors import InputError

NAME = "simulate"
HELP = "dynamic run of the ICV or CMF model with input steps (series with --series or --out)"

_STEP = re.compile(r"^\s*(\w+)\s*:\s*([+-]?\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)\s*(\S*)\s*$")
SERIES = ("n", "T3", "P3", "T7", "P7", "piC", "Wc2", "W2", "T4", "P4", "P42", "beta_c")
RESPONSE = ("T3", "P3", "T7", "P7")  # + n (island) or Ngen (grid)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", choices=("icv", "cmf"), default="icv",
                        help="dynamic model (default icv)")
    parser.add_argument("--mode", choices=("grid", "island"), default="grid",
                        help="grid (default): n fixed at the design speed, Ngen simulated; "
                             "island (the paper's): Ngen an input, n integrated")
    parser.add_argument("--step", action="append", default=None, metavar="CH:+10%",
                        help="input step, relative (Wf:+10%%) or absolute with a unit "
                             "(IGV:-2deg, Ngen:-5MW, T0:+5K; a bare number is SI, but an "
                             "angle needs its unit); repeatable (default Wf:+10%%)")
    parser.add_argument("--step-time", type=float, default=1.0,
                        help="time of the steps, s (default 1)")
    parser.add_argument("--duration", type=float, default=60.0,
                        help="simulated time, s (default 60)")
    parser.add_argument("--dstep", type=float, default=None,
                        help="integration step, s (default: engine config, 0.01)")
    parser.add_argument("--J", type=float, default=None, help="rotor inertia, kg m2")
    parser.add_argument("--V4", type=float, default=None, help="combustor volume, m3 (ICV)")
    parser.add_argument("--V42", type=float, default=None,
                        help="turbine-outlet volume, m3 (ICV)")
    parser.add_argument("--every", type=int, default=1,
                        help="keep every N-th sample in the output series (default 1)")
    parser.add_argument("--plot", default=None, metavar="FILE",
                        help="PNG of Ngen (grid) or n (island), T7 and the input steps")
    parser.add_argument("--series", action="store_true",
                        help="put the time series (SI) into the JSON (left out by default: "
                             "~1.8 MB for 60 s at 0.01 s)")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="write the time series (SI) to FILE: .csv (one column per "
                             "channel, unit in the header) or .json")


def parse_step(spec: str, mode: str = "island") -> tuple[str, float, bool]:
    """'Wf:+10%' -> ('Wf', 0.10, True); 'Ngen:-5MW' or 'Ngen:-5e6' -> ('Ngen', -5e6, False).

    Absolute steps are returned in SI (:func:`gt_twin.units.parse_quantity`, a change: a
    bare number is SI except for an angle, which needs ``deg`` or ``rad``). The channel must
    be an input of ``mode`` (grid: T0 P0 Wf IGV n; island: T0 P0 Wf Ngen IGV).
    """
    from gt_twin.model.layout import inputs_for
    from gt_twin.units import QUANTITY, parse_quantity

    names = inputs_for(mode)
    m = _STEP.match(spec)
    if not m:
        raise InputError(f"--step {spec!r}: expected CHANNEL:+10% or CHANNEL:+VALUE[UNIT]")
    ch, val, unit = m.group(1), float(m.group(2)), m.group(3)
    if ch not in names:
        raise InputError(f"--step {spec!r}: channel {ch} is not an input of {mode} mode "
                         f"{names}")
    if unit == "%":
        return ch, val / 100.0, True
    if ch not in QUANTITY or QUANTITY[ch] not in ("angle", "temperature", "pressure",
                                                  "power", "speed", "mass_flow"):
        if unit:
            raise InputError(f"--step {spec!r}: {ch} takes no unit")
        return ch, val, False
    try:
        return ch, parse_quantity(m.group(2) + unit, QUANTITY[ch], delta=True), False
    except ValueError as exc:
        raise InputError(f"--step {spec!r}: {exc}") from None


def step_response(t: np.ndarray, y: np.ndarray, t_step: float) -> dict:
    """Before / final value, change and the times (s after the step) to 63 % / 95 % of it.

    A time is the first sample after which |y - y_before| stays at or above that fraction
    of |change| (None when the change is below 1e-9 of the value).
    """
    k0 = int(np.searchsorted(t, t_step - 1e-9))
    y0 = float(y[max(k0 - 1, 0)]) if k0 > 0 else float(y[0])
    y1 = float(y[-1])
    d = y1 - y0
    out = {"before": y0, "final": y1, "change": d,
           "rel_change": d / y0 if y0 else None, "t63_s": None, "t95_s": None}
    if abs(d) <= 1e-9 * max(abs(y0), 1.0):
        return out
    frac = (y[k0:] - y0) / d
    for key, level in (("t63_s", 0.632), ("t95_s", 0.95)):
        below = np.nonzero(frac < level)[0]
        idx = 0 if below.size == 0 else int(below[-1]) + 1
        if idx < frac.size:
            out[key] = float(t[k0 + idx] - t_step)
    return out


def run(args: argparse.Namespace) -> dict:
    from gt_twin.model.dynamics import make_model, simulate
    from gt_twin.model.engine import TABLE7_INPUTS, Engine
    from gt_twin.model.steady import SteadySolver
    from gt_twin.units import fmt, inputs_from_si, inputs_to_si

    if not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError("--duration must be a positive number of seconds")
    if not 0.0 <= args.step_time < args.duration:
        raise InputError("--step-time must lie in [0, duration)")
    if args.every < 1:
        raise InputError("--every must be >= 1")
    if args.out and Path(args.out).suffix.lower() not in (".csv", ".json"):
        raise InputError(f"--out {args.out}: use a .csv or .json file")
    grid = args.mode == "grid"
    steps = [parse_step(s, args.mode) for s in (args.step or ["Wf:+10%"])]
    eng = Engine()
    model = make_model(args.model, eng, dstep=args.dstep, J=args.J, V4=args.V4, V42=args.V42,
                       mode=args.mode)
    dstep = model.dstep
    t = np.arange(int(math.floor(args.duration / dstep + 1e-9)) + 1) * dstep
    base = inputs_to_si(TABLE7_INPUTS)
    if grid:  # synchronised at the design speed; the load is what the model computes
        base.pop("Ngen", None)
        base["n"] = float(eng.design["n"]) * math.pi / 30.0
    U = {k: np.full(t.size, v) for k, v in base.items()}
    after = dict(base)
    for ch, val, pct in steps:
        after[ch] = after[ch] * (1.0 + val) if pct else after[ch] + val
        U[ch] = np.where(t >= args.step_time - 1e-9, after[ch], base[ch])
    print(f"simulate: {args.model} ({args.mode} mode), {t.size - 1} intervals of {dstep:g} s",
          file=sys.stderr)
    series_names = SERIES + (("Ngen",) if grid else ())
    out = simulate(model, t, U, channels=series_names)
    if grid:
        ui = inputs_from_si(after)
        n_rpm = ui.pop("n")
        steady = SteadySolver(eng).solve(ui, mode="grid", n=n_rpm, warm=False)
    else:
        steady = SteadySolver(eng).solve(inputs_from_si(after), warm=False)
    final = model.measurements()
    status = out["status"]
    k = args.every
    series = {"t": out["t"][::k]}
    series.update({name: out[name][::k] for name in series_names})
    series.update({name: v[::k] for name, v in out["inputs"].items()})
    response = {ch: step_response(out["t"], out[ch], args.step_time)
                for ch in RESPONSE + (("Ngen",) if grid else ("n",))}
    eig = model.eigenvalues()
    res = {
        "model": args.model, "mode": args.mode, "dstep": dstep, "J": model.J, "V4": model.V4,
        "V42": model.V42,
        "duration": args.duration, "step_time": args.step_time,
        "step_inputs": [{"channel": ch, "value": v, "relative": p} for ch, v, p in steps],
        "inputs_before": base, "inputs_after": after,
        "steps": out["steps"], "substeps": out["substeps"], "calls": out["calls"],
        "calls_per_step": out["calls_per_step"], "wall_s": out["wall_s"],
        "realtime_factor": out["realtime_factor"], "rejected": out["rejected"],
        "resets": out["resets"],
        "status_counts": {out["status_names"][int(c)]: int(np.sum(status == c))
                          for c in np.unique(status)},
        "eigenvalues_final": [[float(e.real), float(e.imag)] for e in eig],
        "time_constants_s": sorted(-1.0 / float(e.real) for e in eig if e.real < 0.0),
        "response": response,
        "final": final,
        "steady_at_final_inputs": steady.outputs() if steady.converged else None,
    }
    if args.series:
        res["series"] = series
    if args.out:
        res["series_file"] = _write_series(args.out, series)
    if steady.converged:
        ref = steady.outputs()
        res["final_rel_to_steady"] = {c: final[c] / ref[c] - 1.0 for c in final}
    if args.plot:
        res["plot"] = _plot(args.plot, out, args.model, steps)
    res["summary"] = (f"{args.model} ({args.mode} mode): {out['steps']} steps, "
                      f"{out['calls_per_step']:.2f} calls/step, {out['wall_s']:.3f} s wall, "
                      f"{out['realtime_factor']:.0f}x real time; ")
    if grid:
        r_ng, r_t7 = response["Ngen"], response["T7"]
        res["summary"] += (
            f"Ngen {r_ng['before'] / 1e6:.2f} -> {final['Ngen'] / 1e6:.2f} MW "
            f"({100 * (r_ng['rel_change'] or 0.0):+.1f} %, t63 {_s(r_ng['t63_s'])}), "
            f"T7 {r_t7['change']:+.1f} K (t63 {_s(r_t7['t63_s'])}), n held at "
            f"{base['n'] * 30.0 / math.pi:.0f} rpm")
    else:
        r_n = response["n"]
        res["summary"] += (f"n {fmt('n', r_n['before'])} -> {fmt('n', final['n'])} "
                           f"(t63 {_s(r_n['t63_s'])}), T7 {fmt('T7', final['T7'])} "
                           f"({response['T7']['change']:+.1f} K)")
    if args.out:
        res["summary"] += f"; series in {res['series_file']}"
    return res


def _write_series(path: str, series: dict) -> str:
    """The series (SI) as CSV (unit in each column's header) or JSON, by the extension."""
    import json

    from gt_twin.units import QUANTITY

    si = {"temperature": "K", "pressure": "Pa", "mass_flow": "kg/s", "power": "W",
          "speed": "rad/s", "angle": "rad"}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".json":
        p.write_text(json.dumps({k: np.asarray(v).tolist() for k, v in series.items()},
                                allow_nan=False))
        return str(p)
    if p.suffix.lower() != ".csv":
        raise InputError(f"--out {path}: use a .csv or .json file")
    names = list(series)
    head = [("t [s]" if k == "t" else f"{k} [{si.get(QUANTITY.get(k, ''), '-')}]")
            for k in names]
    cols = np.column_stack([np.asarray(series[k], dtype=float) for k in names])
    np.savetxt(p, cols, delimiter=",", header=",".join(head), comments="", fmt="%.10g")
    return str(p)


def _s(x: float | None) -> str:
    return f"{x:.2f} s" if x is not None else "n/a"


def _plot(path: str, out: dict, kind: str, steps: list) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gt_twin.units import axis_label, to_display

    top = "Ngen" if "Ngen" in out else "n"  # grid mode: n is held, the power responds
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    ax[0].plot(out["t"], to_display(top, out[top]))
    ax[0].set_ylabel(axis_label(top))
    ax[1].plot(out["t"], to_display("T7", out["T7"]))
    ax[1].set_ylabel(axis_label("T7"))
    for ch, _, _ in steps:
        u = out["inputs"][ch]
        ax[2].plot(out["t"], 100.0 * (u / u[0] - 1.0), label=ch)
    ax[2].set_ylabel("input change from the trim [%]")
    ax[2].set_xlabel("t [s]")
    ax[2].legend()
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].set_title(f"{kind.upper()} step response from the Table 7 trim")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
