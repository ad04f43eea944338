"""Where the variant units' day-to-day residual offsets come from (session 7, issue 15).

    PYTHONPATH=. .venv/bin/python bench/monitoring_ambient.py days RESULT.json
    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 nice -n 10 .venv/bin/python \\
        bench/monitoring_ambient.py controlled --unit 4 --load-mw 110

``days``: for each unit of a ``bench/bench_monitoring.py`` result, the day-level ambient of
its reference days and healthy test days (the profiles are seeded: day-mean P0 and humidity
ratio from ``gt_twin.variant.profiles.make_profile``, as the plant breathes them), the
correlation of each test day's mean whitened residual z (``days[].z_mean``) with them and
the least-squares fit z = a + b hum + c P0 (the RMS of z before and after), and the
ambient term b hum + c P0 on the reference days (sd) against the test days (RMS about the
references' mean).

``controlled``: the variant unit at a fixed load and T0 (298 K), no sensor noise, nominal
grid, P0 in {100, 101.5, 103} kPa x humidity in {6, 12, 18} g/kg; the twin (the monitoring
benchmark's spec: default factors, grid, dstep 0.1 s) on each 1 h run; the mean residual
per channel over its last 30 min and the linear sensitivities to P0 and humidity.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CH = ("T3", "P3", "T7", "P7", "Ngen")


def _ambient(profile: str, seed: int, seconds: float) -> tuple[float, float]:
    """Day-mean P0 (kPa) and humidity ratio (g/kg) of a seeded profile."""
    from gt_twin.variant.profiles import make_profile

    p = make_profile(profile, seconds, seed, 60.0)
    return float(p.P0.mean()) / 1e3, float(p.humidity.mean()) * 1e3


def days(path: str) -> None:
    import bench_monitoring as B

    from gt_twin.variant.profiles import make_profile

    d = json.loads(Path(path).read_text())
    ref_hours = float(d["args"]["ref_hours"])
    season = float(d["args"]["season_k"])
    for r in d["per_unit"]:
        u = r["unit"]
        first = u * 1000 + 1
        t0_ref = float(np.mean(make_profile("mixed", 86400.0, first, 60.0).T0))
        seeds = [first] + [B._day_seed(u, 90 + j, t0_ref, season, "mixed")
                           for j in range(int(d["args"]["ref_days"]) - 1)]
        ref = np.array([_ambient("mixed", s, ref_hours * 3600.0) for s in seeds])
        te = np.array([_ambient(x["profile"], x["seed"], 86400.0) for x in r["days"]])
        z = np.array([x["z_mean"] for x in r["days"]])
        drier = int(np.sum(te[:, 1] < ref[:, 1].min()))
        higher = int(np.sum(te[:, 0] > ref[:, 0].max()))
        print(f"unit {u}: reference days P0 {ref[:, 0].min():.2f}-{ref[:, 0].max():.2f} kPa, "
              f"humidity {ref[:, 1].min():.1f}-{ref[:, 1].max():.1f} g/kg; test days P0 "
              f"{te[:, 0].min():.2f}-{te[:, 0].max():.2f} kPa, humidity "
              f"{te[:, 1].min():.1f}-{te[:, 1].max():.1f} g/kg ({drier} drier, {higher} at "
              "higher P0 than every reference day)")
        A = np.column_stack([np.ones(len(te)), te[:, 1], te[:, 0]])
        for j, c in enumerate(CH):
            y = z[:, j]
            b, *_ = np.linalg.lstsq(A, y, rcond=None)
            res = y - A @ b
            fr, ft = ref @ b[[2, 1]], te @ b[[2, 1]]
            ch, cp = np.corrcoef(te[:, 1], y)[0, 1], np.corrcoef(te[:, 0], y)[0, 1]
            print(f"  {c:4s} day-mean z: RMS {np.sqrt(np.mean(y * y)):.3f}, corr humidity "
                  f"{ch:+.2f}, P0 {cp:+.2f}; fit {b[1]:+.3f} per g/kg {b[2]:+.3f} per kPa, "
                  f"RMS after {np.sqrt(np.mean(res ** 2)):.3f}; "
                  f"ambient term: reference days sd {fr.std(ddof=1):.3f}, test days RMS about "
                  f"their mean {np.sqrt(np.mean((ft - fr.mean()) ** 2)):.3f}")


def controlled(unit: int, load_mw: float) -> None:
    from gt_twin.gap.data import from_series
    from gt_twin.gap.twin import TwinSpec, at_measurements, run_twin, widened
    from gt_twin.model.correction import CorrectionFactors
    from gt_twin.model.engine import Engine
    from gt_twin.twin import reference_monitor as RM
    from gt_twin.variant import Variant, VariantPlant
    from gt_twin.variant.profiles import F_NOMINAL

    spec = TwinSpec(widened(Engine()), CorrectionFactors(), dstep=0.1, mode="grid")
    rows = []
    for P0 in (100.0e3, 101.5e3, 103.0e3):
        for hum in (0.006, 0.012, 0.018):
            pl = VariantPlant(Variant.draw(unit), "steady", 3600.0, seed=7, rate_hz=1.0,
                              control_hz=1.0, noise=False)
            n = pl.profile.t.size
            pl.profile = replace(pl.profile, ngen_set=np.full(n, load_mw * 1e6),
                                 T0=np.full(n, 298.0), P0=np.full(n, P0),
                                 humidity=np.full(n, hum), freq=np.full(n, F_NOMINAL),
                                 dfreq=np.zeros(n))
            run = pl.run()
            bag = from_series(run.inputs, run.measurements, Engine(), mode="grid")
            R, ok = RM.twin_residuals(bag, spec, run_twin, at_measurements)
            m = R[ok & (bag.ty >= bag.ty[0] + 1800.0)].mean(axis=0) * 1e3
            rows.append([P0 / 1e3, hum * 1e3, *m])
            print(f"P0 {P0 / 1e3:.1f} kPa humidity {hum * 1e3:.0f} g/kg: mean residual (permil) "
                  + " ".join(f"{c} {v:+.3f}" for c, v in zip(CH, m, strict=True)), flush=True)
    P = np.array(rows)
    A = np.column_stack([np.ones(len(P)), P[:, 0], P[:, 1]])
    for j, c in enumerate(CH):
        b, *_ = np.linalg.lstsq(A, P[:, 2 + j], rcond=None)
        res = P[:, 2 + j] - A @ b
        print(f"{c}: {b[1]:+.4f} permil per kPa of P0, {b[2]:+.4f} permil per g/kg of "
              f"humidity (linear fit RMS {np.sqrt(np.mean(res ** 2)):.4f} permil)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("days")
    a.add_argument("result")
    b = sub.add_parser("controlled")
    b.add_argument("--unit", type=int, default=4)
    b.add_argument("--load-mw", type=float, default=110.0)
    args = ap.parse_args()
    if args.cmd == "days":
        days(args.result)
    else:
        controlled(args.unit, args.load_mw)


if __name__ == "__main__":
    main()
