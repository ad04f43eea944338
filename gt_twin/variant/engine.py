"""The variant's gas path: sizing to Table 7, the quasi-steady point solve, steady modes.

Stations: 0 ambient, 2 compressor face (after filter house and duct), 3 compressor exit,
b interstage bleed, 4 combustor exit, 41 HP-section inlet (after NGV1 cooling and the
working share of rotor-1 cooling), 45 LP-section inlet (after the rest of rotor-1 cooling
and the stage 2-3 cooling from the bleed), 5 turbine exit, 7 exhaust (after the seal
leakage and the diffuser). At fixed shaft speed (the grid's) the state of the gas path
is algebraic in one unknown, the compressor's beta: the turbine's ellipse laws give the
exhaust pressure that the compressor point delivers, which must equal what the exhaust
system needs (P0 + back-pressure). ``solve`` finds that beta (secant, bracketed).

Every equation is in docs/variant.md with its source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from gt_twin.errors import InputError, SolverError
from gt_twin.variant.gas import GasTables
from gt_twin.variant.maps import (
    CLEAN,
    CompressorShape,
    FoulingShape,
    TurbineSection,
    compressor_unscaled,
    ellipse_capacity,
)
from gt_twin.variant.params import Variant

# Table 7 of Ma et al. (Energies 2026): the sizing point (SI)
TABLE7 = {"T0": 284.78, "P0": 102893.0, "Wf": 7.549, "Ngen": 120.0e6, "IGV": 77.79,
          "T3": 606.17, "P3": 1228.40e3, "T7": 825.27, "P7": 105.32e3, "n": 3000.0}
LHV_NOMINAL = 49736.5e3  # J/kg, Table 2 baseline natural gas
IGV_MIN, IGV_MAX = math.radians(57.0), math.radians(86.0)
IGV_SPAN = IGV_MAX - IGV_MIN


@dataclass(frozen=True)
class Mods:
    """Physical changes acting on the gas path (effects.py builds them; 0/1 = none)."""

    foul_dW: float = 0.0  # compressor fouling: flow-capacity loss
    dp_filter: float = 0.0  # Pa, extra filter loss at the sizing flow
    turb_cap: float = 1.0  # HP-section capacity multiplier (erosion)
    turb_eta: float = 1.0  # turbine efficiency multiplier
    dp_back: float = 0.0  # Pa, extra exhaust back-pressure at the sizing flow
    lhv: float = 1.0  # fuel LHV multiplier (fuel composition change)
    dzeta_b: float = 0.0  # extra combustor total-pressure loss (fraction of P3)
    eta_c: float = 1.0  # compressor efficiency multiplier at unchanged flow (seal wear)


NO_MODS = Mods()


@dataclass
class Point:
    """A solved gas-path point (SI)."""

    beta: float
    Wf: float
    W2: float
    P2: float
    T3: float
    P3: float
    T4: float
    P4: float
    T41: float
    T45: float
    T5: float
    P5: float
    T7: float
    P7: float
    W7: float
    Wcool: float
    P_comp: float
    P_turb: float
    P_shaft: float
    Ngen: float  # W, static (without the rotor's inertia term)
    loss_mech: float
    loss_gen: float
    T_metal_gas: float  # K, gas temperature the hot-section metal sees (T41 + T5)/2
    h_exh: float  # W, exhaust enthalpy flow (sensible, 298.15 K basis)
    h_in: float  # W, intake air enthalpy flow
    fuel_power: float  # W, Wf LHV (true LHV; before combustion efficiency)
    Nc: float
    u_igv: float
    residual: float


class VariantEngine:
    """The variant's engine, sized so that it passes through Table 7 (noise-free)."""

    def __init__(self, variant: Variant | None = None) -> None:
        self.v = v = variant if variant is not None else Variant.nominal()
        self.gas = GasTables()
        self.shape = CompressorShape(
            a=v.map_a, c=v.map_c, kc=v.map_kc, ks=v.map_ks, d_s=v.map_d_s, kps=v.map_kps,
            N_pk=v.map_N_pk, b_pk=v.map_b_des + v.map_db_pk, A_N=v.map_A_N, A_b=v.map_A_b,
            A_x=v.map_A_x, b_des=v.map_b_des, kw1=v.igv_kw1, kw2=v.igv_kw2, kp=v.igv_kp,
            ke1=v.igv_ke1, ke2=v.igv_ke2)
        self.lhv = LHV_NOMINAL
        self._size()

    # --- sizing ---------------------------------------------------------------------------
    def _size(self) -> None:
        v, g, t7 = self.v, self.gas, TABLE7
        self.T2d = T2 = t7["T0"]
        self.P0d = t7["P0"]
        self.T0d = t7["T0"]
        self.n_des = t7["n"]
        self.igv_des = math.radians(t7["IGV"])
        self.omega_d = v.humidity_des
        ya = g.stream(v.humidity_des)
        self.gR_d, self.g_d = self._gamma_R(T2, ya)
        self.P2d = P2 = t7["P0"] - v.dp_in
        self.PRd = PR = t7["P3"] / P2
        T3s = g.isentropic_T(T2, ya, PR)
        h2 = g.h(T2, ya)
        h3 = g.h(t7["T3"], ya)
        self.eta_cd = (g.h(T3s, ya) - h2) / (h3 - h2)
        w_u, pr_u, eta_u = compressor_unscaled(self.shape, 1.0, v.map_b_des, 0.0)
        self._w_u, self._pr_u, self._eta_u = w_u, pr_u, eta_u
        P5 = t7["P7"] / (1.0 - v.zeta_d)
        self.p_rated = v.p_rated

        def forward(W2: float, eta_t: float, final: bool = False) -> tuple[float, float]:
            self.W2d = W2
            P3, T3 = t7["P3"], t7["T3"]
            Tb = g.T_from_h(h2 + v.x_lp * (h3 - h2), ya, T3 - 100.0)
            Pb = P2 * PR ** v.x_lp
            s3 = P3 / math.sqrt(T3)
            sb = Pb / math.sqrt(Tb)
            self.A_ngv = v.eps_ngv * W2 / s3
            self.A_r1 = v.eps_r1 * W2 / s3
            self.A_leak = v.eps_leak * W2 / s3
            self.A_lp = v.eps_lp * W2 / sb
            self.q3d = 1.0  # placeholders so the combustor law is neutral during sizing
            self.t43d = 1.0
            self.q5d = 1.0
            self.zeta_bd = v.zeta_b
            self.hp = TurbineSection(K=1.0, e=v.e_hp, eta_des=eta_t, psi_des=1.0,
                                     phi_des=1.0, r_psi=v.r_psi_hp, r_phi=v.r_phi_hp,
                                     a_psi=v.a_psi, a_phi=v.a_phi)
            self.lp = TurbineSection(K=1.0, e=v.e_lp, eta_des=eta_t + v.d_eta_lp,
                                     psi_des=1.0, phi_des=1.0, r_psi=v.r_psi_lp,
                                     r_phi=v.r_phi_lp, a_psi=v.a_psi, a_phi=v.a_phi)
            pt = self._path_design(W2, P5)
            return pt.T7 - t7["T7"], pt.Ngen - t7["Ngen"]

        x = [430.0, 0.89]
        for _ in range(30):
            f = forward(*x)
            if abs(f[0]) < 1e-7 and abs(f[1]) < 1e-3:
                break
            h = (1e-4 * x[0], 1e-6)
            cols = []
            for j in range(2):
                xp = list(x)
                xp[j] += h[j]
                fp = forward(*xp)
                cols.append(((fp[0] - f[0]) / h[j], (fp[1] - f[1]) / h[j]))
            a, c = cols[0]
            b, d = cols[1]
            det = a * d - b * c
            dx0 = (-f[0] * d + b * f[1]) / det
            dx1 = (-a * f[1] + c * f[0]) / det
            x = [x[0] + dx0, x[1] + dx1]
        else:
            raise SolverError("variant sizing to Table 7 did not converge")
        forward(*x)
        if not (0.80 < x[1] < 0.95 and 300.0 < x[0] < 520.0):
            raise InputError(f"variant sizing gives W2 {x[0]:.1f} kg/s, turbine efficiency "
                             f"{x[1]:.4f}: outside a plausible 9E")
        self.eta_td = x[1]
        # the design references of the flow-dependent laws
        self._finish_design(x[0], P5)

    def _path_design(self, W2: float, P5: float) -> Point:
        """Gas path at Table 7 with the section outlet pressures imposed (sizing)."""
        return self._path(self.v.map_b_des, TABLE7["T0"], TABLE7["P0"], self.omega_d,
                          TABLE7["Wf"], self.igv_des, TABLE7["n"], 0.0, 0.0, NO_MODS,
                          design=(W2, P5))

    def _finish_design(self, W2: float, P5: float) -> None:
        pt = self._path_design(W2, P5)
        d = self._design_refs
        self.hp = replace(self.hp, K=d["K1"], psi_des=d["psi1"], phi_des=d["phi1"])
        self.lp = replace(self.lp, K=d["K2"], psi_des=d["psi2"], phi_des=d["phi2"])
        self.q3d = d["q3"]
        self.t43d = d["t43"]
        self.q5d = d["q5"]
        self.W7d = pt.W7
        self.T7d = pt.T7
        self.P7d = pt.P7
        self.dp_back_d = pt.P7 - TABLE7["P0"]
        self.design_point = pt
        self.W_scale = W2 / self._w_u
        check = self.solve(TABLE7["T0"], TABLE7["P0"], self.omega_d, TABLE7["Wf"],
                           self.igv_des, TABLE7["n"])
        if abs(check.beta - self.v.map_b_des) > 1e-6:
            raise SolverError(f"variant sizing inconsistent: beta {check.beta:.6f} vs "
                              f"{self.v.map_b_des:.6f}")

    def _gamma_R(self, T: float, y: tuple) -> tuple[float, float]:
        """(gamma R, gamma) of composition y at T."""
        R = self.gas.gas_constant(y)
        cp = self.gas.cp(T, y)
        gam = cp / (cp - R)
        return gam * R, gam

    # --- the gas path ---------------------------------------------------------------------
    def _path(self, beta: float, T0: float, P0: float, omega: float, Wf: float, igv: float,
              n: float, Q1: float, Q2: float, m: Mods, design: tuple | None = None
              ) -> Point | float:
        v, g, s = self.v, self.gas, self.shape
        ya = g.stream(omega)
        T2 = T0
        nrel = n / self.n_des
        # corrected speed and flow with the gas's gamma R (humid air; Kurzke 96-GT-164):
        # N ~ n / sqrt(gamma R T), W ~ P sqrt(gamma / (R T)) x the map's dimensionless flow
        gR, gam = self._gamma_R(T2, ya)
        N = nrel * math.sqrt(self.T2d * self.gR_d / (T2 * gR))
        u = (self.igv_des - igv) / IGV_SPAN
        foul = FoulingShape(dW=m.foul_dW, pr_ratio=v.foul_pr_ratio,
                            eta_ratio=v.foul_eta_ratio) if m.foul_dW else CLEAN
        w_n, pr1_n, eta_n = compressor_unscaled(s, N, beta, u, foul)
        if design is None:
            # W2 = c P2: corrected flow from the map; inlet loss quadratic in flow (rho u^2)
            c = self.W_scale * w_n * math.sqrt(self.T2d / T2 * (gam / self.g_d) *
                                               (self.gR_d / self.g_d) / (gR / gam)) / self.P2d
            k = (v.dp_in + m.dp_filter) / (self.W2d * self.W2d) * (T0 / self.T0d) * \
                (self.P0d / P0)
            kc2 = k * c * c
            P2 = (-1.0 + math.sqrt(1.0 + 4.0 * kc2 * P0)) / (2.0 * kc2)
            W2 = c * P2
            PR = 1.0 + (self.PRd - 1.0) * pr1_n / self._pr_u
            eta_c = self.eta_cd * eta_n / self._eta_u * m.eta_c
        else:
            W2 = design[0]
            P2 = self.P2d
            PR = self.PRd
            eta_c = self.eta_cd
        P3 = P2 * PR
        h2 = g.h(T2, ya)
        T3s = g.isentropic_T(T2, ya, PR)
        h3 = h2 + (g.h(T3s, ya) - h2) / eta_c
        T3 = g.T_from_h(h3, ya, T3s + 25.0)
        hb = h2 + v.x_lp * (h3 - h2)
        Tb = g.T_from_h(hb, ya, 0.5 * (T2 + T3))
        Pb = P2 * PR ** v.x_lp
        s3 = P3 / math.sqrt(T3)
        W_ngv = self.A_ngv * s3
        W_r1 = self.A_r1 * s3
        W_leak = self.A_leak * s3
        W_lp = self.A_lp * Pb / math.sqrt(Tb)
        Wcool = W_ngv + W_r1 + W_leak + W_lp
        P_comp = (W2 - W_lp) * (h3 - h2) + W_lp * (hb - h2)
        # combustor: energy (sensible basis + LHV) and a cold + hot pressure loss
        W3 = W2 - Wcool
        far = Wf * (1.0 + omega) / W3
        y4 = g.stream(omega, far)
        W4 = W3 + Wf
        lhv = self.lhv * (1.0 + v.lhv_err) * m.lhv
        h4 = (W3 * h3 + Wf * lhv * v.eta_b) / W4
        T4 = g.T_from_h(h4, y4, T3 + 700.0)
        if not 200.0 < T4 < 2400.0:
            return -1.0 if T4 > 0.0 else 1.0
        q3 = W3 * math.sqrt(T3) / P3
        r3 = q3 / self.q3d if design is None else 1.0
        hot = (T4 / T3 - 1.0) / self.t43d if design is None else 1.0
        zeta = self.zeta_bd * r3 * r3 * (v.cold_share + (1.0 - v.cold_share) * hot) + m.dzeta_b
        P4 = P3 * (1.0 - zeta)
        # HP section: NGV1 cooling and the working share of rotor-1 cooling mix in first
        wc1 = W_ngv + v.k_r1 * W_r1
        W41 = W4 + wc1
        y41 = g.mix(W4, y4, wc1, ya)
        h41 = (W4 * h4 + wc1 * h3 - Q1) / W41
        T41 = g.T_from_h(h41, y41, T4 - 60.0)
        P41 = P4
        q41 = W41 * math.sqrt(T41) / P41
        if design is None:
            P45 = self.hp.exit_pressure(q41, P41, m.turb_cap)
            if P45 <= 0.0:
                return P45 / P0 - 1.0  # over capacity: negative residual, no point
        else:
            P45 = P41 * (design[1] / P41) ** v.x_hp
        T45s = g.isentropic_T(T41, y41, P45 / P41, T41 * (P45 / P41) ** 0.25)
        dh1 = h41 - g.h(T45s, y41)
        psi1 = dh1 / (nrel * nrel)
        phi1 = W41 * g.gas_constant(y41) * T45s / (P45 * nrel)
        eta1 = self.hp.efficiency(psi1, phi1, m.turb_eta) if design is None else \
            self.hp.eta_des
        h45 = h41 - eta1 * dh1
        P_hp = W41 * eta1 * dh1
        # LP section: the rest of rotor-1 cooling and the interstage bleed mix in
        wr = (1.0 - v.k_r1) * W_r1
        W45 = W41 + wr + W_lp
        y45 = g.mix(W41, y41, wr + W_lp, ya)
        h45m = (W41 * h45 + wr * h3 + W_lp * hb) / W45
        T45 = g.T_from_h(h45m, y45, T41 - 250.0)
        if not T45 > 150.0:  # nonsense inputs (e.g. a wild secant step): no point here
            return -1.0
        q45 = W45 * math.sqrt(T45) / P45
        if design is None:
            P5 = self.lp.exit_pressure(q45, P45)
            if P5 < 0.8 * P0:  # far below the exhaust's pressure: beta far too low
                return P5 / P0 - 1.5
        else:
            P5 = design[1]
        T5s = g.isentropic_T(T45, y45, P5 / P45, T45 * (P5 / P45) ** 0.25)
        dh2 = h45m - g.h(T5s, y45)
        psi2 = dh2 / (nrel * nrel)
        phi2 = W45 * g.gas_constant(y45) * T5s / (P5 * nrel)
        eta2 = self.lp.efficiency(psi2, phi2, m.turb_eta) if design is None else \
            self.lp.eta_des
        h5 = h45m - eta2 * dh2
        P_lp = W45 * eta2 * dh2
        T5 = g.T_from_h(h5, y45, T5s + 20.0)
        # exhaust: seal leakage mixes in; the exhaust casing soaks heat Q2; diffuser loss
        W7 = W45 + W_leak
        y7 = g.mix(W45, y45, W_leak, ya)
        h7 = (W45 * h5 + W_leak * h3 - Q2) / W7
        T7 = g.T_from_h(h7, y7, T5)
        q5 = W7 * math.sqrt(T7) / P5
        r5 = q5 / self.q5d if design is None else 1.0
        P7 = P5 * (1.0 - v.zeta_d * r5 * r5)
        P_shaft = P_hp + P_lp - P_comp
        loss_mech = v.p_mech * nrel * nrel
        L = self.p_rated * (1.0 / v.eta_gen - 1.0)
        L0 = v.noload_share * L
        a2 = (1.0 - v.noload_share) * L / (self.p_rated * self.p_rated)
        b = P_shaft - loss_mech - L0
        ngen = (-1.0 + math.sqrt(1.0 + 4.0 * a2 * b)) / (2.0 * a2) if b > 0.0 else b
        if design is not None:
            self._design_refs = {
                "K1": ellipse_capacity(q41, P41, P45, v.e_hp),
                "K2": ellipse_capacity(q45, P45, P5, v.e_lp),
                "psi1": psi1, "phi1": phi1, "psi2": psi2, "phi2": phi2,
                "q3": q3, "t43": T4 / T3 - 1.0, "q5": q5}
            residual = 0.0
        else:
            rw = W7 / self.W7d
            dp = (self.dp_back_d + m.dp_back) * rw * rw * (T7 / self.T7d) * (self.P7d / P7)
            residual = (P7 - (P0 + dp)) / P0
        return Point(
            beta=beta, Wf=Wf, W2=W2, P2=P2, T3=T3, P3=P3, T4=T4, P4=P4, T41=T41, T45=T45, T5=T5,
            P5=P5, T7=T7, P7=P7, W7=W7, Wcool=Wcool, P_comp=P_comp, P_turb=P_hp + P_lp,
            P_shaft=P_shaft, Ngen=ngen, loss_mech=loss_mech,
            loss_gen=L0 + a2 * ngen * ngen,
            T_metal_gas=0.5 * (T41 + T5), h_exh=W7 * h7, h_in=W2 * h2,
            fuel_power=Wf * lhv, Nc=N, u_igv=u, residual=residual)

    # --- solves ---------------------------------------------------------------------------
    def solve(self, T0: float, P0: float, omega: float, Wf: float, igv: float, n: float,
              Q1: float = 0.0, Q2: float = 0.0, mods: Mods = NO_MODS,
              beta0: float | None = None, tol: float = 1e-10) -> Point:
        """The quasi-steady point at these boundary conditions (beta solved).

        Newton from ``beta0`` with the slope of the previous solve, then secant; a
        bracketed Illinois search over the whole speed line if that leaves [0, 1].
        Raises SolverError when no beta matches (beyond choke or surge).
        """
        def r(b: float):
            try:
                pt = self._path(b, T0, P0, omega, Wf, igv, n, Q1, Q2, mods)
            except (ValueError, ZeroDivisionError, OverflowError):
                return None, -1.0  # no physical state (far outside the map): "too low"
            return (pt, pt.residual) if isinstance(pt, Point) else (None, pt)

        b0 = self.v.map_b_des if beta0 is None else beta0
        p0, f0 = r(b0)
        if p0 is not None and abs(f0) < tol:
            return p0
        b1 = b0 - f0 / self._slope if p0 is not None else b0 - 0.01
        if not 0.0 <= b1 <= 1.0:
            b1 = min(max(b1, 0.0), 1.0)
        for _ in range(12):
            p1, f1 = r(b1)
            if p1 is not None and abs(f1) < tol:
                if b1 != b0:
                    self._slope = (f1 - f0) / (b1 - b0)
                return p1
            if f1 == f0:
                break
            slope = (f1 - f0) / (b1 - b0)
            b2 = b1 - f1 / slope
            if not 0.0 <= b2 <= 1.0:
                break
            b0, f0, b1 = b1, f1, b2
        return self._bracketed(r, T0, P0, Wf, igv, tol)

    _slope = 190.0  # d residual / d beta near the sizing point (updated by every solve)

    def _bracketed(self, r, T0: float, P0: float, Wf: float, igv: float, tol: float
                   ) -> Point:
        lo, hi = 0.0, 1.0
        _, flo = r(lo)
        _, fhi = r(hi)
        if flo > 0.0 or fhi < 0.0:
            where = "choke (beta 0)" if flo > 0.0 else "surge (beta 1)"
            raise SolverError(f"variant gas path: no match on the speed line, beyond {where} "
                              f"(T0 {T0:.1f} K, Wf {Wf:.3f} kg/s, IGV "
                              f"{math.degrees(igv):.2f} deg)")

        def g(x: float):
            p, f = r(x)
            return f, p

        x, p = illinois(g, lo, hi, flo, fhi, tol)
        if p is None:
            raise SolverError("variant gas path: bracketed search ended over capacity")
        return p

    def steady_load(self, T0: float, P0: float, omega: float, ngen: float, igv: float,
                    n: float = 3000.0, mods: Mods = NO_MODS, wf0: float = 7.5) -> Point:
        """Steady point delivering ngen (W) at fixed IGV (rad) and speed: Wf solved."""
        def f(wf: float) -> tuple[float, Point]:
            p = self.solve(T0, P0, omega, wf, igv, n, mods=mods)
            return p.Ngen - ngen, p

        w0, w1 = wf0, wf0 * 1.01
        f0, _ = f(w0)
        f1, p = f(w1)
        for _ in range(30):
            if abs(f1) < 1.0 or abs(w1 - w0) < 1e-10:
                return p
            w2 = w1 - f1 * (w1 - w0) / (f1 - f0)
            w0, f0 = w1, f1
            w1 = min(max(w2, 0.5), 15.0)
            f1, p = f(w1)
        raise SolverError(f"variant steady load solve did not converge at {ngen / 1e6:.1f} MW")

    def steady_wf_for_t7(self, T0: float, P0: float, omega: float, t7: float, igv: float,
                         n: float = 3000.0, mods: Mods = NO_MODS, wf0: float = 8.0) -> Point:
        """Steady point with exhaust temperature t7 (K) at fixed IGV: Wf solved (base load)."""
        def f(wf: float) -> tuple[float, Point]:
            p = self.solve(T0, P0, omega, wf, igv, n, mods=mods)
            return p.T7 - t7, p

        w0, w1 = wf0, wf0 * 0.99
        f0, _ = f(w0)
        f1, p = f(w1)
        for _ in range(30):
            if abs(f1) < 1e-5 or abs(w1 - w0) < 1e-10:
                return p
            w2 = w1 - f1 * (w1 - w0) / (f1 - f0)
            w0, f0 = w1, f1
            w1 = min(max(w2, 0.5), 15.0)
            f1, p = f(w1)
        raise SolverError(f"variant base-load solve did not converge at T7 {t7:.1f} K")

    def steady_t7(self, T0: float, P0: float, omega: float, ngen: float, t7_set: float,
                  n: float = 3000.0, mods: Mods = NO_MODS) -> tuple[Point, float]:
        """(point, IGV rad) at ngen with the IGVs holding T7 = t7_set within 57-86 deg."""
        def t7(igv: float) -> tuple[float, Point]:
            p = self.steady_load(T0, P0, omega, ngen, igv, n, mods)
            return p.T7 - t7_set, p

        flo, plo = t7(IGV_MIN)
        if flo <= 0.0:
            return plo, IGV_MIN
        fhi, phi = t7(IGV_MAX)
        if fhi >= 0.0:
            return phi, IGV_MAX
        x, p = illinois(t7, IGV_MIN, IGV_MAX, flo, fhi, 1e-4)
        return p, x


def illinois(f, lo: float, hi: float, flo: float, fhi: float, tol: float):
    """Root of f (returning (value, payload)) in [lo, hi] with f(lo) f(hi) < 0."""
    side = 0
    x, p = lo, None
    for _ in range(100):
        x = (lo * fhi - hi * flo) / (fhi - flo)
        fx, p = f(x)
        if abs(fx) < tol:
            break
        if (fx > 0.0) == (flo > 0.0):
            lo, flo = x, fx
            if side == -1:
                fhi *= 0.5
            side = -1
        else:
            hi, fhi = x, fx
            if side == 1:
                flo *= 0.5
            side = 1
    return x, p
