"""Real plant data: the UCI gas-turbine data set (id 551) as steady operating points.

Data: Kaya H., Tüfekci P., Uzun E. (2019), "Predicting CO and NOx emissions from gas
turbines: novel data and a benchmark PEMS", Turk. J. Elec. Eng. & Comp. Sci. 27:4783-4796;
UCI Machine Learning Repository, DOI 10.24432/C5WC95, CC BY 4.0. 36 733 hourly means of
one E-class gas turbine in a combined-cycle plant in north-west Turkey, 2011-2015, one CSV
per year, rows in time order without timestamps, hours below ~100 MWh removed. The files are
read from ``data_dir`` (never copied); download them from UCI (dataset 551).

Columns used (units as given by UCI and the data set's SOURCE.md): AT degC, AP mbar, AH %
(relative humidity), AFDP mbar (air-filter pressure drop), GTEP mbar (exhaust pressure,
gauge: the back-pressure), TIT degC (turbine inlet temperature, a controller value), TAT
degC (exhaust temperature), TEY MWh (hourly energy, ~ mean MW), CDP (compressor discharge
pressure; 9.9-15.2, i.e. bar; taken as absolute).

Each row is a steady point (:mod:`gt_twin.gap.uci_solver`): n = 3000 rpm (50 Hz grid), the
firing temperature T41 = TIT fixes the fuel, the IGVs hold T7 at the exhaust set point
(the data's TAT ceiling) or sit on a stop; rows at the firing limit (TIT >= 1099 degC, base
load) run with the IGVs open and T7 free. The twin's outputs compared with the data are
CDP (P3), TAT (T7) and TEY (net power). See :func:`design_engine` for the re-designed twin.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import least_squares

from gt_twin.errors import ConfigError, InputError
from gt_twin.gap import uci_solver as S
from gt_twin.model import layout as L
from gt_twin.model.correction import CorrectionFactors
from gt_twin.model.engine import Engine, config_path
from gt_twin.model.gas import GasTables
from gt_twin.plant.profiles import specific_humidity

REPO = Path(__file__).resolve().parents[2]
DEFAULT_DATA = Path(os.environ.get("GT_TWIN_UCI_DATA",
                                   REPO.parent / "shared" / "data" / "uci_gas_turbine_emissions"))
COLUMNS = ("AT", "AP", "AH", "AFDP", "GTEP", "TIT", "TAT", "TEY", "CDP")
EXTRA_COLUMNS = ("CO", "NOX")  # read when present (evidence only, never a twin input)
# the data a withheld channel names (``--withhold``): the column the diagnosis must not see
WITHHOLD = {"dP_filter": "AFDP", "P_back": "GTEP"}
# design values used instead of a withheld column's medians (assumptions, docs/uci.md)
ASSUMED = {"AFDP": 4.0, "GTEP": 30.0}  # mbar
CHANNELS = ("CDP", "TAT", "TEY")  # the compared outputs
TRAIN_YEARS = (2011, 2012, 2013)
TEST_YEARS = (2014, 2015)
BASE_LOAD_TIT = 1099.0  # degC: rows at the firing-temperature limit are base-load rows
TIT_LIMIT = 1100.0  # degC, the firing-temperature limit (the data's TIT ceiling)
DUCT_LOSS_PA = 300.0  # Pa, inlet duct + silencer loss besides the filter (assumption)
T7SET_QUANTILE = 0.9  # the exhaust set point: this quantile of TAT (the ceiling holds most)
FIT_EVERY = 3  # fit candidates on every 3rd training row (evaluation uses all rows)


@dataclass
class UciData:
    """Columns as float arrays (data set units) plus year, row-in-year, cumulative hours."""

    cols: dict[str, np.ndarray]
    year: np.ndarray
    hours: np.ndarray  # fired-hour proxy: rows (hours) since the first row of the data
    files: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.year.size)

    def __getitem__(self, k: str) -> np.ndarray:
        return self.cols[k]

    def subset(self, sel: np.ndarray) -> UciData:
        return UciData({k: v[sel] for k, v in self.cols.items()}, self.year[sel],
                       self.hours[sel], self.files)


def load(data_dir: str | Path | None = None) -> UciData:
    """Read gt_2011.csv ... gt_2015.csv from ``data_dir`` (default :data:`DEFAULT_DATA`)."""
    d = Path(data_dir) if data_dir is not None else DEFAULT_DATA
    files = sorted(d.glob("gt_20*.csv"))
    if not files:
        raise InputError(f"no gt_20*.csv in {d}: download the UCI 'Gas Turbine CO and NOx "
                         "Emission Data Set' (id 551, DOI 10.24432/C5WC95) there")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in COLUMNS}
    years = []
    for f in files:
        a = np.genfromtxt(f, delimiter=",", names=True)
        missing = [k for k in COLUMNS if k not in (a.dtype.names or ())]
        if missing:
            raise InputError(f"{f}: columns {missing} missing (header {a.dtype.names})")
        for k in COLUMNS:
            cols[k].append(np.asarray(a[k], dtype=float))
        for k in EXTRA_COLUMNS:
            if k in (a.dtype.names or ()):
                cols.setdefault(k, []).append(np.asarray(a[k], dtype=float))
        years.append(np.full(a.size, int(f.stem.split("_")[1])))
    out = {k: np.concatenate(v) for k, v in cols.items() if len(v) == len(files)}
    year = np.concatenate(years)
    order = np.argsort(year, kind="stable")
    out = {k: v[order] for k, v in out.items()}
    return UciData(out, year[order], np.arange(year.size, dtype=float),
                   [str(f) for f in files])


# ---------------------------------------------------------------------- SI conversions
def ambient_si(D: UciData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """T0 (K), P0 (Pa) and specific humidity (kg/kg, Magnus formula) per row."""
    T0 = D["AT"] + 273.15
    P0 = D["AP"] * 100.0
    h = specific_humidity(T0, P0, np.clip(D["AH"], 0.0, 100.0) / 100.0)
    return T0, P0, h


def measured_si(D: UciData) -> np.ndarray:
    """CDP (Pa, absolute), TAT (K), TEY (W) per row."""
    return np.column_stack([D["CDP"] * 1e5, D["TAT"] + 273.15, D["TEY"] * 1e6])


# ---------------------------------------------------------------------- the re-designed twin
@dataclass
class Design:
    """The re-designed twin for the UCI unit and how its design point was obtained."""

    engine: Engine
    reference: dict[str, float]  # the base-load medians (data units)
    design: dict[str, float]  # the config's design block (SI / rpm / deg)
    t7_set: float  # K, the exhaust-temperature set point
    notes: list[str]


def reference_point(D: UciData) -> dict[str, float]:
    """Medians of the base-load rows (TIT at its limit) of the data given."""
    sel = D["TIT"] >= BASE_LOAD_TIT
    if sel.sum() < 50:
        raise InputError("fewer than 50 base-load rows (TIT >= 1099 degC) to design from")
    return {k: float(np.median(D[k][sel])) for k in COLUMNS} | {"rows": int(sel.sum())}


def _config(ref: dict[str, float], W2: float, Wf: float) -> dict:
    cfg = copy.deepcopy(yaml.safe_load(config_path().read_text()))
    T0, P0 = ref["AT"] + 273.15, ref["AP"] * 100.0
    sigma0 = 1.0 - (ref["AFDP"] * 100.0 + DUCT_LOSS_PA) / P0
    P3 = ref["CDP"] * 1e5
    hum = float(specific_humidity(T0, P0, ref["AH"] / 100.0))
    cfg["design"].update({"T0": T0, "P0": P0, "n": 3000.0, "W2": W2,
                          "piC": P3 / (sigma0 * P0), "Ngen": ref["TEY"] * 1e6, "Wf": Wf,
                          "dP_exhaust": ref["GTEP"] * 100.0, "IGV": 86.0, "humidity": hum})
    cfg["losses"]["sigma0"] = sigma0
    cfg["envelope"].update({"Wf": [0.5, 25.0], "Ngen": [0.0, 260.0e6],
                            "T0": [233.15, 333.15]})
    return cfg


def design_engine(D: UciData, withhold: tuple[str, ...] = ()) -> Design:
    """Re-design the twin for the UCI unit from base-load medians of ``D``.

    Kept from the PG9171E config: map shapes, IGV model and range, losses except the intake
    (sigma0 from the median filter dP plus an assumed duct loss), bleeds, LHV and fuel,
    eta_C = 0.87. From the data: ambient (T0, P0, humidity), n = 3000 rpm, output, pressure
    ratio (CDP absolute / P2), exhaust back-pressure (GTEP), IGV fully open at base load.
    Estimated (two equations, two unknowns): the air flow W2 and the fuel flow Wf such that
    the sized engine (turbine efficiency from the power balance) has T41 = TIT and
    T7 = TAT at the reference point. Without a fuel meter the split between air flow and
    efficiency rests on the assumed eta_C and losses. A column in ``withhold`` (AFDP,
    GTEP) is not read: its design value is :data:`ASSUMED`.
    """
    ref = reference_point(D)
    for col in withhold:
        ref[col] = ASSUMED[col]
    tit, tat = ref["TIT"] + 273.15, ref["TAT"] + 273.15

    def resid(z: np.ndarray) -> np.ndarray:
        try:
            eng = Engine(_config(ref, float(z[0]), float(z[1])))
        except ConfigError:
            return np.array([1.0, 1.0])
        s = eng.evaluate(eng.x_design, eng.design_inputs)
        return np.array([(s[L.S_T41] - tit) / tit, (s[L.S_T7] - tat) / tat])

    W2_0 = 397.7 * ref["TEY"] / 120.0
    Wf_0 = ref["TEY"] * 1e6 / (0.34 * 49.7365e6)
    sol = least_squares(resid, [W2_0, Wf_0], x_scale=[W2_0, Wf_0], bounds=([200, 3], [900, 20]),
                        xtol=1e-10, ftol=1e-12)
    W2, Wf = (float(v) for v in sol.x)
    cfg = _config(ref, W2, Wf)
    eng = Engine(cfg)
    t7set = float(np.quantile(D["TAT"][D["TIT"] < BASE_LOAD_TIT], T7SET_QUANTILE)) + 273.15
    notes = [f"design from {ref['rows']} base-load rows (TIT >= {BASE_LOAD_TIT:g} degC)",
             f"W2 = {W2:.1f} kg/s and Wf = {Wf:.3f} kg/s solved for T41 = TIT and T7 = TAT "
             f"(residual {np.max(np.abs(sol.fun)):.1e}); turbine efficiency "
             f"{eng.design_solution['etaG']:.3f}",
             f"exhaust set point {t7set - 273.15:.1f} degC ({T7SET_QUANTILE:.0%} quantile "
             "of TAT below the firing limit)"]
    return Design(eng, ref, dict(cfg["design"]), t7set, notes)


# ---------------------------------------------------------------------- the row model
@dataclass
class Variation:
    """Per-row changes to the designed twin: intake recovery, exhaust area, humidity, factors."""

    sigma0: np.ndarray | None = None  # multiplier on p[sigma0]
    a7: np.ndarray | None = None  # multiplier on p[A7]
    humidity: np.ndarray | None = None  # kg/kg (absolute)
    factors: dict[str, np.ndarray | float] = field(default_factory=dict)  # multipliers
    p: dict[int, np.ndarray | float] = field(default_factory=dict)  # multipliers on p[idx]
    tit_scale: float = 1.0  # T41 = TIT_LIMIT + tit_scale (TIT - TIT_LIMIT) + tit_offset
    tit_offset: float = 0.0  # K
    t7_offset: float = 0.0  # K, on the exhaust-temperature set point

    def combine(self, other: Variation) -> Variation:
        """Both variations applied (multipliers multiply; the other's humidity wins)."""
        def mul(a, b):
            out = dict(a)
            for k, v in b.items():
                out[k] = out.get(k, 1.0) * v
            return out

        def m2(a, b):
            return b if a is None else (a if b is None else a * b)

        return Variation(m2(self.sigma0, other.sigma0), m2(self.a7, other.a7),
                         other.humidity if other.humidity is not None else self.humidity,
                         mul(self.factors, other.factors), mul(self.p, other.p),
                         self.tit_scale * other.tit_scale, self.tit_offset + other.tit_offset,
                         self.t7_offset + other.t7_offset)


def _gas(h: np.ndarray, fuel: dict) -> np.ndarray:
    """Gas tables per row; (1 + h) G_air(h) is linear in h, so two tables suffice."""
    g0 = GasTables(humidity=0.0, fuel=fuel).G
    h1 = 0.02
    g1 = GasTables(humidity=h1, fuel=fuel).G
    G = np.repeat(g0[None], h.size, axis=0)
    a = ((1.0 + h1) * g1[0] - g0[0]) / h1
    G[:, 0] = (g0[0][None] + h[:, None, None] * a[None]) / (1.0 + h)[:, None, None]
    return G


def simulate(des: Design, D: UciData, var: Variation | None = None,
             factors: CorrectionFactors | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Twin outputs per row (CDP Pa, TAT K, TEY W, P7 Pa) and the solver status."""
    eng = des.engine
    var = var or Variation()
    n = len(D)
    T0, P0, h_row = ambient_si(D)
    P = np.repeat(eng.p[None], n, axis=0)
    if var.sigma0 is not None:
        P[:, L.P_SIGMA0] *= var.sigma0
    if var.a7 is not None:
        P[:, L.P_A7] *= var.a7
    for idx, m in var.p.items():
        P[:, idx] *= m
    C = np.repeat((factors or CorrectionFactors()).to_array()[None], n, axis=0)
    from gt_twin.model.correction import FACTOR_NAMES

    for k, m in var.factors.items():
        C[:, FACTOR_NAMES.index(k)] *= m
    h = var.humidity if var.humidity is not None else np.full(n, eng.gas.humidity)
    G = _gas(np.clip(h, 0.0, 0.05), eng.gas.fuel)
    xd = eng.x_design
    ref = np.array([xd[0], xd[1], eng.design_inputs["Wf"], eng.design["IGV"]])
    lo, hi = eng.envelope.ranges["IGV"]
    base = D["TIT"] >= BASE_LOAD_TIT
    t41 = TIT_LIMIT + var.tit_scale * (D["TIT"] - TIT_LIMIT) + var.tit_offset + 273.15
    Y, st = S.solve_rows(T0, P0, t41, base, P, C, G, ref, des.t7_set + var.t7_offset, lo, hi,
                         1e-10, 40)
    return Y[:, [0, 1, 2, 3]], st


def residuals(Ym: np.ndarray, Ys: np.ndarray) -> np.ndarray:
    """(measured - simulated) / measured of CDP, TAT, TEY."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return (Ym - Ys[:, :3]) / Ym


def humidity_row(D: UciData) -> np.ndarray:
    return ambient_si(D)[2]


def fired_kh(D: UciData) -> np.ndarray:
    """Fired-hour proxy in thousands of hours (each row is one hour above ~100 MWh)."""
    return D.hours / 1000.0


def noise_levels(R: np.ndarray) -> np.ndarray:
    """Row-to-row (hour-to-hour) variation of residuals: robust std of differences / sqrt 2."""
    from gt_twin.gap.stats import highpass_std

    return np.array([highpass_std(R[np.isfinite(R[:, k]), k]) for k in range(R.shape[1])])


def _as_float(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
