"""The variant's parameters: nominal values, stated uncertainty ranges and their sources.

``Variant.nominal()`` is the reference unit; ``Variant.draw(seed)`` draws every ranged
parameter uniformly from its range (independent draws, seeded), the way one unit of a fleet
differs from another and from any model of it. Each range is listed in ``RANGES`` with its
source (docs/variant.md prints the table). Sizing (engine.py) then fits the drawn unit to
the Table 7 point, so every variant passes through the same calibration point while its
off-design behaviour differs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from gt_twin.errors import InputError

# name: (low, high, source). Nominal values are the dataclass defaults.
WF = "Walsh & Fletcher, Gas Turbine Performance, 2nd ed. 2004"
SAR = "Saravanamuttoo, Rogers, Cohen & Straznicky, Gas Turbine Theory, 7th ed. 2017"
KURZKE = "Kurzke ASME 96-GT-164; Kurzke & Riegler ASME 2000-GT-0006 (map shapes, scaling)"
GER = "GE GER-3567H (Brooks, GE Gas Turbine Performance Characteristics)"
ENTSOE = "ENTSO-E CE frequency quality (SO GL Annex III: standard range +/-50 mHz)"
KUNDUR = "Kundur, Power System Stability and Control 1994, Table 3.2"
TC = "Kulikov & Thompson, Dynamic Modelling of Gas Turbines 2004; ASTM E230 / IEC 60584"
IEC = "IEC 60034-2-1 loss segregation; IEEE C50.13 (large turbine generators)"
RANGES: dict[str, tuple[float, float, str]] = {
    # compressor map shape (CompressorShape)
    "map_a": (1.6, 3.0, KURZKE + ": speed-line curvature near choke"),
    "map_c": (1.2, 1.8, KURZKE + ": roll-over towards surge"),
    "map_kc": (0.85, 1.15, KURZKE + ": choke flow ~ N^0.85-1.15 near design speed"),
    "map_ks": (1.1, 1.5, KURZKE),
    "map_d_s": (0.05, 0.10, WF + " ch. 5: flow range along a heavy-duty speed line"),
    "map_kps": (1.8, 2.4, SAR + " ch. 5: pressure rise ~ blade speed^2"),
    "map_N_pk": (0.92, 1.02, WF + " ch. 5: peak efficiency at 90-100 % corrected speed"),
    "map_db_pk": (-0.15, 0.15, KURZKE + ": island position along the line (vs sizing beta)"),
    "map_A_N": (1.5, 4.0, KURZKE + ": island extent in speed"),
    "map_A_b": (0.3, 1.0, KURZKE + ": island extent along a speed line"),
    "map_A_x": (-0.8, 0.8, KURZKE + ": island tilt"),
    "map_b_des": (0.45, 0.65, WF + " ch. 5: surge margin 15-25 % of industrial units"),
    "igv_kw1": (0.22, 0.30, "assumption: IGV 86->57 deg cuts the air flow by ~20-30 %"),
    "igv_kw2": (-0.04, 0.08, "assumption: curvature of the IGV flow effect"),
    "igv_kp": (0.10, 0.22, WF + " ch. 5 (variable guide vanes)"),
    "igv_ke1": (0.0, 0.02, WF + " ch. 5: efficiency falls as the vanes close"),
    "igv_ke2": (0.01, 0.04, WF + " ch. 5"),
    # losses
    "dp_in": (700.0, 1250.0, "assumption (order: " + GER + "): inlet loss 3-5 inH2O, Pa"),
    "zeta_b": (0.03, 0.05, SAR + " ch. 6 / " + WF + " ch. 5: combustor loss 3-5 %"),
    "cold_share": (0.6, 0.9, WF + " ch. 5: cold (friction) vs hot (Rayleigh) loss"),
    "eta_b": (0.997, 0.9995, WF + " ch. 5: combustion efficiency of a DLN/diffusion can"),
    "zeta_d": (0.005, 0.02, "assumption: exhaust diffuser total-pressure loss 0.5-2 %"),
    # cooling (fractions of the sizing air flow) and where it re-enters
    "eps_ngv": (0.045, 0.065, WF + " ch. 5: NGV1 cooling of a ~1400 K TET industrial unit"),
    "eps_r1": (0.02, 0.04, WF + " ch. 5: rotor-1 cooling"),
    "k_r1": (0.3, 0.7, WF + " ch. 5: share of rotor cooling air doing stage-1 work"),
    "eps_lp": (0.035, 0.055, WF + " ch. 5: stage 2-3 cooling from an interstage bleed"),
    "x_lp": (0.45, 0.65, "9E extraction at stage 11 of 17 (assumption: equal stage work)"),
    "eps_leak": (0.005, 0.015, WF + " ch. 5: seal leakage dumped to the exhaust"),
    # turbine
    "x_hp": (0.35, 0.45, SAR + " ch. 7: stage 1 takes 35-45 % of a 3-stage expansion"),
    "e_hp": (3.0, 6.0, "Cooke 1985: near-choked first nozzle (ellipse exponent)"),
    "e_lp": (1.7, 2.3, "Stodola / Cooke 1985: two-stage section"),
    "d_eta_lp": (-0.01, 0.03, WF + " ch. 5: LP stages uncooled-er, higher efficiency"),
    "r_psi_hp": (0.9, 1.1, "Smith 1965: design loading vs peak-efficiency loading"),
    "r_psi_lp": (0.9, 1.1, "Smith 1965"),
    "r_phi_hp": (0.9, 1.1, "Smith 1965"),
    "r_phi_lp": (0.9, 1.1, "Smith 1965"),
    "a_psi": (0.1, 0.4, "Smith 1965 chart: ~1-2 points for 25 % off-design loading"),
    "a_phi": (0.1, 0.5, "Smith 1965 chart: ~1-2 points for 25 % off-design flow coeff."),
    # shaft, generator, grid
    "p_mech": (0.3e6, 0.8e6, WF + " ch. 5: mechanical efficiency 99.3-99.8 % (W at 3000 rpm)"),
    "eta_gen": (0.983, 0.988, IEC + ": 2-pole air-cooled generator at rated load"),
    "noload_share": (0.35, 0.55, IEC + ": core + windage share of the rated loss"),
    "H": (3.5, 6.0, KUNDUR + ": inertia constant of 2-pole thermal units, s on 150 MVA"),
    "f_sigma": (0.015, 0.025, ENTSOE + ": std of frequency in normal operation, Hz"),
    "f_tau": (60.0, 300.0, ENTSOE + ": correlation time of the frequency wander, s"),
    "f_smooth": (3.0, 10.0, KUNDUR + ": system inertia smooths the frequency, s"),
    "f_dfd": (0.0, 0.05, "ENTSO-E & Eurelectric 2011: deterministic deviations at full hours, Hz"),
    "droop": (0.04, 0.05, ENTSOE + " / GE Mark VI: 4-5 % speed droop"),
    "deadband": (0.010, 0.020, ENTSOE + ": FCR insensitivity / deadband, Hz"),
    # heat soakage (always present)
    "C_turb": (1.0e7, 4.0e7, WF + " ch. 8: hot-section metal heat capacity, J/K"),
    "tau_turb": (100.0, 400.0, WF + " ch. 8: hot-section soak time constant, s"),
    "C_exh": (0.5e7, 2.0e7, WF + " ch. 8: exhaust casing/diffuser heat capacity, J/K"),
    "tau_exh": (300.0, 900.0, WF + " ch. 8"),
    # fuel
    "lhv_err": (-0.008, 0.008, "ISO 6976 from on-line GC: LHV known to +/-0.5-1 %"),
    "tau_fuel": (0.1, 0.4, "GE gas control valve + manifold lag, s (assumption)"),
    "humidity_des": (0.003, 0.0075, "RH 40-90 % at 11.6 degC (Table 7 humidity not given)"),
    # controls
    "t7_set_offset": (-5.0, 5.0, GER + ": IGV temperature-control reference, K"),
    "t7_limit_margin": (10.0, 30.0, GER + ": base-load exhaust limit above the IGV reference, K"),
    # thermocouple rake and sensors
    "rake_sigma": (0.0, 10.0, TC + ": probe-to-probe exhaust spread, K (1 sigma)"),
    "rake_gain_sigma": (0.0, 0.03, "assumption: load-dependent share of the spread"),
    "rake_tau_lo": (2.0, 5.0, TC + ": sheathed TC time constant, s (fastest probe)"),
    "rake_tau_hi": (6.0, 12.0, TC + ": slowest probe, s"),
    "tau_T3": (2.0, 6.0, TC),
    "tau_P": (0.05, 0.3, "impulse-line + transmitter lag, s (assumption)"),
    "tau_T0": (20.0, 60.0, "ambient RTD in its housing, s (assumption)"),
    "tau_Wf": (0.2, 1.0, "fuel flow meter (orifice/Coriolis) damping, s"),
    "tau_Ngen": (0.1, 0.5, "power transducer, s (IEC 60688)"),
    "off_T3": (-1.5, 1.5, "ASTM E230 special-limits type K: +/-1.1 K or 0.4 %, K"),
    "off_P3": (-0.002, 0.002, "transmitter accuracy 0.1-0.2 % (fraction)"),
    "off_P7": (-0.001, 0.001, "transmitter accuracy (fraction)"),
    "off_Wf": (-0.005, 0.005, "fuel meter accuracy 0.5 % (fraction)"),
    "off_Ngen": (-0.002, 0.002, "IEC 60688 class 0.2 power transducer (fraction)"),
    # fouling signature of this unit (drawn from their own stream: the others are unchanged)
    "foul_eta_ratio": (0.3, 1.0, "assumption (Mathioudakis et al. 2024, Energies 17:3409: "
                       "the efficiency / flow-capacity ratio of fouling differs by engine)"),
    "foul_pr_ratio": (0.3, 0.9, "assumption (Saravanamuttoo & Lakshminarasimha 1985, ASME "
                      "85-GT-153: fouled stages lower the pressure ratio), per flow loss"),
}
FOULING_KEYS = ("foul_eta_ratio", "foul_pr_ratio")
RAKE_SIZES = (12, 18, 24)  # 9E exhaust thermocouples (GE Mark VI: 18-27 on 7E/9E)


@dataclass(frozen=True)
class Variant:
    """One plant unit: every parameter of the variant model (SI; fractions)."""

    seed: int | None = None
    map_a: float = 2.2
    map_c: float = 1.5
    map_kc: float = 1.0
    map_ks: float = 1.25
    map_d_s: float = 0.07
    map_kps: float = 2.1
    map_N_pk: float = 0.97
    map_db_pk: float = -0.05
    map_A_N: float = 2.5
    map_A_b: float = 0.6
    map_A_x: float = 0.3
    map_b_des: float = 0.55
    igv_kw1: float = 0.26
    igv_kw2: float = 0.02
    igv_kp: float = 0.16
    igv_ke1: float = 0.01
    igv_ke2: float = 0.025
    dp_in: float = 950.0
    zeta_b: float = 0.04
    cold_share: float = 0.75
    eta_b: float = 0.9985
    zeta_d: float = 0.01
    eps_ngv: float = 0.055
    eps_r1: float = 0.03
    k_r1: float = 0.5
    eps_lp: float = 0.045
    x_lp: float = 0.55
    eps_leak: float = 0.01
    x_hp: float = 0.40
    e_hp: float = 4.0
    e_lp: float = 2.0
    d_eta_lp: float = 0.01
    r_psi_hp: float = 1.0
    r_psi_lp: float = 1.0
    r_phi_hp: float = 1.0
    r_phi_lp: float = 1.0
    a_psi: float = 0.25
    a_phi: float = 0.3
    p_mech: float = 0.5e6
    eta_gen: float = 0.986
    noload_share: float = 0.45
    H: float = 4.5
    f_sigma: float = 0.02
    f_tau: float = 120.0
    f_smooth: float = 5.0
    f_dfd: float = 0.03
    droop: float = 0.04
    deadband: float = 0.015
    C_turb: float = 2.0e7
    tau_turb: float = 200.0
    C_exh: float = 1.0e7
    tau_exh: float = 500.0
    lhv_err: float = 0.0
    tau_fuel: float = 0.2
    humidity_des: float = 0.005
    t7_set_offset: float = 0.0
    t7_limit_margin: float = 20.0
    rake_sigma: float = 0.0
    rake_gain_sigma: float = 0.0
    rake_tau_lo: float = 4.0
    rake_tau_hi: float = 8.0
    tau_T3: float = 3.0
    tau_P: float = 0.1
    tau_T0: float = 30.0
    tau_Wf: float = 0.5
    tau_Ngen: float = 0.2
    off_T3: float = 0.0
    off_P3: float = 0.0
    off_P7: float = 0.0
    off_Wf: float = 0.0
    off_Ngen: float = 0.0
    foul_eta_ratio: float = 0.7
    foul_pr_ratio: float = 0.6
    rake_n: int = 18
    # fixed (not drawn): rated generator output and apparent power
    p_rated: float = 127.5e6  # W (150 MVA at pf 0.85)
    s_rated: float = 150.0e6  # VA

    @classmethod
    def nominal(cls) -> Variant:
        """The reference unit (every parameter at its nominal value)."""
        return cls()

    @classmethod
    def draw(cls, seed: int) -> Variant:
        """A unit drawn from the stated ranges (uniform, independent, seeded)."""
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"variant seed must be a non-negative integer, got {seed!r}")
        rng = np.random.default_rng([int(seed), 9001])
        vals = {k: float(rng.uniform(lo, hi)) for k, (lo, hi, _) in RANGES.items()
                if k not in FOULING_KEYS}
        vals["rake_n"] = int(rng.choice(RAKE_SIZES))
        rng_f = np.random.default_rng([int(seed), 9003])
        vals.update({k: float(rng_f.uniform(*RANGES[k][:2])) for k in FOULING_KEYS})
        return replace(cls(), seed=int(seed), **vals)

    def as_dict(self) -> dict:
        """Every parameter (for the truth file)."""
        return asdict(self)

    def rake(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-probe (tau s, offset K, gain K/K) of the thermocouple rake (seeded)."""
        n = int(self.rake_n)
        rng = np.random.default_rng([0 if self.seed is None else self.seed, 9002])
        if self.seed is None:
            return (np.linspace(self.rake_tau_lo, self.rake_tau_hi, n), np.zeros(n),
                    np.zeros(n))
        tau = rng.uniform(self.rake_tau_lo, self.rake_tau_hi, n)
        off = rng.normal(0.0, self.rake_sigma, n)
        gain = rng.normal(0.0, self.rake_gain_sigma, n)
        return tau, off, gain


def parameter_names() -> tuple[str, ...]:
    return tuple(f.name for f in fields(Variant))


def inertia(v: Variant) -> float:
    """Rotor + generator inertia J (kg m2) from the inertia constant: J = 2 H S / omega^2."""
    return 2.0 * v.H * v.s_rated / (100.0 * math.pi) ** 2
