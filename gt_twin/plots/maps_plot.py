"""Compressor and turbine map figures with the design point and an operating line."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gt_twin.model.engine import Engine  # noqa: E402
from gt_twin.model.maps import compressor_map_at_beta, turbine_map  # noqa: E402
from gt_twin.model.steady import SteadyResult  # noqa: E402

SPEEDS = (0.80, 0.85, 0.90, 0.95, 1.00, 1.05, 1.10)
BETAS = np.linspace(0.0, 1.0, 41)


def compressor_lines(engine: Engine, speeds=SPEEDS, igv: float | None = None,
                     betas=BETAS) -> dict[float, np.ndarray]:
    """Speed lines: N -> array of (Wc kg/s, pi, eta, beta) along beta."""
    igv = engine.design["IGV"] if igv is None else igv
    out = {}
    for N in speeds:
        rows = []
        for b in betas:
            pi, wc, eta = compressor_map_at_beta(N, b, igv, engine.p)
            rows.append((wc, pi, eta, b))
        out[N] = np.array(rows)
    return out


def plot_compressor_map(engine: Engine, path: Path, operating: list[SteadyResult] = (),
                        trajectories: dict[str, np.ndarray] | None = None) -> Path:
    """PR vs corrected flow with speed lines, beta lines, efficiency colour and the design point.

    ``trajectories``: label -> array of (Wc, pi) points drawn as lines (dynamic runs).
    """
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    lines = compressor_lines(engine)
    allpts = np.vstack(list(lines.values()))
    sc = ax.scatter(allpts[:, 0], allpts[:, 1], c=allpts[:, 2], s=4, cmap="viridis")
    igv = engine.design["IGV"]
    for k, (N, arr) in enumerate(lines.items()):
        ax.plot(arr[:, 0], arr[:, 1], "k-", lw=0.8,
                label="speed line (number: corrected speed / design)" if k == 0 else None)
        ax.annotate(f"{N:.2f}", arr[-1, :2], fontsize=7, xytext=(3, 3),
                    textcoords="offset points")
    surge = np.array([arr[-1, :2] for arr in lines.values()])
    ax.plot(surge[:, 0], surge[:, 1], "r--", lw=1.2, label="surge line (beta = 1)")
    for k, b_idx in enumerate((10, 20, 30)):
        pts = np.array([arr[b_idx, :2] for arr in lines.values()])
        ax.plot(pts[:, 0], pts[:, 1], ":", color="grey", lw=0.7,
                label="constant beta 0.25 / 0.5 / 0.75 (map coordinate)" if k == 0 else None)
    ax.plot(engine.design["W2"], engine.design["piC"], "r*", ms=12, label="design point")
    if operating:
        op = np.array([(r.stations["Wc2"], r.stations["piC"]) for r in operating
                       if r.converged])
        ax.plot(op[:, 0], op[:, 1], "o-", color="tab:orange", ms=4,
                label=f"part-load operating line (IGV closing from {igv:.2f} deg;\n"
                      "the speed lines are those of the design IGV)")
    for label, tr in (trajectories or {}).items():
        ax.plot(tr[:, 0], tr[:, 1], lw=1.5, label=label)
    fig.colorbar(sc, ax=ax, label="isentropic efficiency [-]")
    ax.set_xlabel("corrected mass flow W2 sqrt(T2/T2des)/(P2/P2des) [kg/s]")
    ax.set_ylabel("pressure ratio piC [-]")
    ax.set_title(f"PG9171E compressor map, scaled; speed lines at the design IGV {igv:.2f} deg")
    ax.legend(fontsize=7.5, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_turbine_map(engine: Engine, path: Path, operating: list[SteadyResult] = ()) -> Path:
    """Turbine flow capacity and efficiency vs pressure ratio for relative corrected speeds."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    pis = np.linspace(2.0, 16.0, 120)
    for Nt in (0.9, 0.95, 1.0, 1.05, 1.1):
        vals = np.array([turbine_map(Nt, pi, engine.p) for pi in pis])
        a1.plot(pis, vals[:, 0], label=f"Nt={Nt:.2f}")
        a2.plot(pis, vals[:, 1], label=f"Nt={Nt:.2f}")
    d = engine.design_solution
    a1.plot(d["piG"], turbine_map(1.0, d["piG"], engine.p)[0], "r*", ms=12, label="design")
    a2.plot(d["piG"], turbine_map(1.0, d["piG"], engine.p)[1], "r*", ms=12)
    if operating:
        op = np.array([(r.stations["piG"], r.stations["Wc41"], r.stations["etaG"])
                       for r in operating if r.converged])
        a1.plot(op[:, 0], op[:, 1], "o-", color="tab:orange", ms=4, label="operating line")
        a2.plot(op[:, 0], op[:, 2], "o-", color="tab:orange", ms=4)
    a1.set_xlabel("pressure ratio piG [-]")
    a1.set_ylabel("corrected flow W41 sqrt(T41/T41des)/(P41/P41des) [kg/s]")
    a2.set_xlabel("pressure ratio piG [-]")
    a2.set_ylabel("isentropic efficiency [-]")
    a1.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.suptitle("PG9171E turbine map (Stodola ellipse, blade-speed-ratio efficiency)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_sweeps(engine: Engine, part: list[SteadyResult], ambient: list[tuple[float, SteadyResult]],
                path: Path) -> Path:
    """Part-load efficiency and base-load output vs ambient temperature."""
    from gt_twin.model.sweeps import thermal_efficiency

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    loads = [r.inputs["Ngen"] / 1e6 for r in part if r.converged]
    effs = [100 * thermal_efficiency(r, engine) for r in part if r.converged]
    a1.plot(loads, effs, "o-")
    a1.set_xlabel("load [MW]")
    a1.set_ylabel("thermal efficiency (LHV) [%]")
    a1.set_title("part load (grid mode, IGV schedule)")
    t = [T0 - 273.15 for T0, r in ambient if r.converged]
    p = [r.inputs["Ngen"] / 1e6 for _, r in ambient if r.converged]
    a2.plot(t, p, "o-", color="tab:red")
    a2.set_xlabel("ambient temperature [°C]")
    a2.set_ylabel("base-load output [MW]")
    a2.set_title("ambient sweep (constant firing temperature)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
