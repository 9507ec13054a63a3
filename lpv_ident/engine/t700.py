"""
T700-GE-700 component-level engine model (NASA TM-100991, Ballin 1988), SI interface.

States: gas-generator speed NG and power-turbine speed NP (rpm), plus the station-4.1 heat-sink
lag temperature (K) when ``T700Params.heat_sink`` is on. The gas path is quasi-steady
(:mod:`lpv_ident.engine.gas_path`). Shaft dynamics, Eqs. 45-47 written with powers:

    dn/dt = (30/pi)^2 * (P_turbine - P_load) / (J * n)      [n rpm, P W, J kg*m^2]

(the seed prints (30/pi)^2 in the denominator; the angular-momentum balance J*omega*domega/dt =
P puts it in the numerator). The PT damping torque of Eq. 41, Kdamp*(omega_p - omega_p,des), is
part of the PT output. Integrator: explicit Heun (trapezoidal predictor-corrector, 2nd order;
option ``integrator='euler'``) on sub-steps of at most ``max_substep_s`` (default 20 ms; the
report's own frame limit is 10 ms, pdf p.38, for its one-pass iteration, which is not needed
here because every call converges).
"""

from dataclasses import dataclass, fields
import math
from typing import Optional, Tuple

from lpv_ident.engine import units as u
from lpv_ident.engine.gas_path import GasPath, GasPathPoint, TIGHT_REL_TOL, WarmStart
from lpv_ident.engine.maps import ComponentMaps
from lpv_ident.utils.validation import as_scalar, InputError
import numpy as np
from scipy.optimize import brentq

RPM2 = (30.0 / math.pi) ** 2
# hot-path unit factors as plain module constants
_LBMPS_PER_KGPS = 1.0 / u.KG_PER_LBM
_R_PER_K = 1.0 / u.K_PER_RANKINE
_PSI_PER_KPA = 1.0 / u.KPA_PER_PSI
_FTLBFPS_PER_KW = 1e3 / u.NM_PER_FTLBF
_SLUGFT2_PER_KGM2 = 1.0 / u.KGM2_PER_SLUGFT2
_K_PER_R = u.K_PER_RANKINE
#: Fuel-flow bracket of the gas-generator balance (kg/s): from near zero to above maximum fuel.
WF_BRACKET_KGPS = (2e-4, 0.25)


@dataclass
class T700Params:
    """
    Engine constants, TM-100991 Table A.1 (pdf p.55) in the report's units, plus model options.

    Names follow the report's symbols (kh2 = K_H2, ...). Only the options at the end are ours.
    """

    hvf_btu_per_lbm: float = 18300.0
    j_gt_slugft2: float = 0.0445
    j_pt_slugft2: float = 0.062
    kb1: float = 0.7826
    kb3: float = 0.0025
    kdamp_ftlbf_s: float = 0.06854
    kdpb: float = 0.03045
    kh2: float = 0.239
    kh31: float = 0.2496
    kh32: float = -8.4
    kh411: float = 0.3010
    kh412: float = -86.905
    kh45: float = 0.9623
    kps3: float = 0.956
    kqc1: float = 0.71
    kqc2: float = 0.29
    kt411: float = 3.322
    kt412: float = 288.7
    kt451: float = 3.519
    kt452: float = 179.1
    kt491: float = 3.516
    kt492: float = 172.3
    kth411: float = 0.0018326
    kth412: float = 0.0856
    kth451: float = 0.0018326
    kth452: float = 0.0856
    kwgt: float = 0.0876
    ng_design_rpm: float = 44700.0
    np_design_rpm: float = 20900.0
    tct41: float = 0.29
    # --- model options (ours) ---
    heat_sink: bool = True          # station 4.1 heat sink, Eqs. 48-53
    far_flameout: float = 0.004     # lean blow-out fuel-air ratio (ours; the report gives none)
    flameout_latch: bool = True     # a flamed-out combustor stays out until set_state/trim
    rel_tol: float = 1e-6           # pressure-iteration convergence rule (gas_path module)
    max_iter: int = 40
    max_substep_s: float = 0.02     # integrator sub-step
    integrator: str = 'heun'        # 'heun' (2nd order, 2 solves/sub-step) or 'euler' (1)

    def __post_init__(self):
        """Validate every constant (finite; positive where physics needs it)."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'integrator':
                if value not in ('heun', 'euler'):
                    raise InputError(f"integrator = {value!r}; allowed: 'heun', 'euler'")
            elif f.name in ('heat_sink', 'flameout_latch'):
                if not isinstance(value, bool):
                    raise InputError(f'{f.name} must be a bool, got {value!r}')
            elif f.name == 'max_iter':
                if not isinstance(value, int) or value < 2:
                    raise InputError(f'max_iter = {value!r} is outside the allowed range [2, inf)')
            elif f.name in ('kh32', 'kh412'):
                as_scalar(f.name, value)
            else:
                as_scalar(f.name, value, low=0.0, low_inclusive=False)


@dataclass
class EngineOutputs:
    """Engine outputs in SI (percent speeds: 100 % = 44,700 rpm NG and 20,900 rpm NP)."""

    ng_rpm: float
    np_rpm: float
    ng_pct: float
    np_pct: float
    p3_kpa: float
    ps3_kpa: float
    t3_k: float
    t41_k: float
    t45_k: float
    wf_kgps: float
    wa2_kgps: float
    gg_power_kw: float
    compressor_power_kw: float
    pt_power_kw: float
    pt_torque_nm: float
    converged: bool
    iterations: int
    flameout: bool
    # extras
    p41_kpa: float = 0.0
    p45_kpa: float = 0.0
    p49_kpa: float = 0.0
    t41_no_sink_k: float = 0.0
    t49_k: float = 0.0
    ngc_pct: float = 0.0
    far: float = 0.0
    load_power_kw: float = 0.0
    ng_dot_rpmps: float = 0.0
    np_dot_rpmps: float = 0.0
    map_extrapolated: Tuple[str, ...] = ()


def _bad(name: str, value, low: float, high: float) -> None:
    """Raise the shared validator's error for an out-of-range input."""
    as_scalar(name, value, low=low, high=high)
    raise InputError(f'{name} = {value!r} is outside the allowed range [{low:g}, {high:g}]')


class T700Engine:
    """
    T700 engine: ``x`` = [ng_rpm, np_rpm(, t41_lag_k)], ``trim``, ``set_state``, ``step``.

    ``params`` (default :class:`T700Params`) and ``maps`` (default shipped Appendix A tables)
    are injected so that each can be swapped. The hot path works on a snapshot of ``params``:
    call :meth:`refresh` after changing a field of it.
    """

    def __init__(self, params: Optional[T700Params] = None,
                 maps: Optional[ComponentMaps] = None):
        self.params = T700Params() if params is None else params
        self.maps = ComponentMaps() if maps is None else maps
        self.gas_path = GasPath(self.params, self.maps)
        self.refresh()
        if self.params.heat_sink:
            self.state_names = ('ng_rpm', 'np_rpm', 't41_lag_k')
        else:
            self.state_names = ('ng_rpm', 'np_rpm')
        self.x = np.zeros(len(self.state_names))
        self.x[0] = 0.9 * self.params.ng_design_rpm
        self.x[1] = self.params.np_design_rpm
        if self.params.heat_sink:
            self.x[2] = 1200.0
        self.flamed_out = False
        self.hold_np = False  # True suppresses the NP integration (as for TM-100991 Figs. 9-10)
        self.warm_start = True  # warm-start the pressure iterations from the previous point
        self.t_s = 0.0
        self._warm = WarmStart()  # predictor of the pressure iterations' starting points
        self._end_cache = None  # (x, inputs, x_dot, point) of the last step's end point
        self.last_point: Optional[GasPathPoint] = None

    # ------------------------------------------------------------------ inputs
    @staticmethod
    def check_inputs(wf_kgps: float, t2_k: float, p2_kpa: float, pamb_kpa: float,
                     load_power_kw: float = 0.0, load_inertia_kgm2: float = 0.0) -> None:
        """Raise InputError naming the first bad input and its allowed range."""
        if not 0.0 <= wf_kgps <= 1.0:
            _bad('wf_kgps', wf_kgps, 0.0, 1.0)
        if not 150.0 <= t2_k <= 400.0:
            _bad('t2_k', t2_k, 150.0, 400.0)
        if not 10.0 <= p2_kpa <= 150.0:
            _bad('p2_kpa', p2_kpa, 10.0, 150.0)
        if not 10.0 <= pamb_kpa <= 150.0:
            _bad('pamb_kpa', pamb_kpa, 10.0, 150.0)
        if not -5000.0 <= load_power_kw <= 5000.0:
            _bad('load_power_kw', load_power_kw, -5000.0, 5000.0)
        if not 0.0 <= load_inertia_kgm2 <= 1e6:
            _bad('load_inertia_kgm2', load_inertia_kgm2, 0.0, 1e6)

    # ------------------------------------------------------------------ model
    def solve_point(self, ng_rpm: float, wf_kgps: float, t2_k: float, p2_kpa: float,
                    pamb_kpa: float, t41_lag_k: Optional[float] = None,
                    warm: bool = True, rel_tol: Optional[float] = None) -> GasPathPoint:
        """Solve the quasi-steady gas path (report units inside) at one state and input."""
        return self.gas_path.solve(
            ng_rpm, wf_kgps / u.KG_PER_LBM, t2_k / u.K_PER_RANKINE, p2_kpa / u.KPA_PER_PSI,
            pamb_kpa / u.KPA_PER_PSI, None if t41_lag_k is None else t41_lag_k / u.K_PER_RANKINE,
            rel_tol=rel_tol, warm=self._warm if warm and self.warm_start else None)

    def refresh(self) -> None:
        """Snapshot the constants of ``params`` for the hot path (call after changing them)."""
        prm = self.params
        self.gas_path.refresh()
        self._dyn = (prm.heat_sink, 0.05 * prm.ng_design_rpm, 0.05 * prm.np_design_rpm,
                     RPM2 / prm.j_gt_slugft2, prm.j_pt_slugft2,
                     prm.kdamp_ftlbf_s / u.RPM_PER_RAD_PER_S ** 2, prm.np_design_rpm)

    def derivatives(self, x, wf_kgps: float, t2_k: float, p2_kpa: float, pamb_kpa: float,
                    load_power_kw: float, load_inertia_kgm2: float = 0.0,
                    warm: bool = True,
                    rel_tol: Optional[float] = None) -> Tuple[Tuple[float, ...], GasPathPoint]:
        """Return (dx/dt as a tuple, gas-path point) at state ``x`` (Eqs. 45-47, 50)."""
        heat_sink, ng_min, np_min, rpm2_over_jgt, j_pt, kdamp_rpm2, np_des = self._dyn
        ng, np_rpm = float(x[0]), float(x[1])
        lag = float(x[2]) if heat_sink else None
        pt = self.gas_path.solve(
            ng, 0.0 if self.flamed_out else wf_kgps * _LBMPS_PER_KGPS, t2_k * _R_PER_K,
            p2_kpa * _PSI_PER_KPA, pamb_kpa * _PSI_PER_KPA,
            None if lag is None else lag * _R_PER_K,
            None, -1.0, None, -1.0, rel_tol, self._warm if warm and self.warm_start else None)
        # Eq. 45: dNG/dt = (30/pi)^2 (P_GT - P_C) / (J_GT NG)
        ng_dot = rpm2_over_jgt * (pt.gg_power_ftlbfps - pt.compressor_power_ftlbfps) / (
            ng if ng > ng_min else ng_min)
        if self.hold_np:
            np_dot = 0.0
        else:
            # Eq. 47 with the Eq. 41 damping: P_PT = W45 dH_PT - Kdamp (wp - wp_des) wp
            p_pt = pt.pt_power_ftlbfps - kdamp_rpm2 * (np_rpm - np_des) * np_rpm
            np_dot = RPM2 * (p_pt - load_power_kw * _FTLBFPS_PER_KW) / (
                (j_pt + load_inertia_kgm2 * _SLUGFT2_PER_KGM2)
                * (np_rpm if np_rpm > np_min else np_min))
        if lag is None:
            return (ng_dot, np_dot), pt
        # lag state dT/dt = (T41nhs - T)/tau2 (Eq. 50), in K
        return (ng_dot, np_dot, (pt.t41_no_sink_r * _K_PER_R - lag) / pt.tau2_s), pt

    def damping_power(self, np_rpm: float) -> float:
        """Return the Eq. 41 PT damping loss Kdamp*(wp - wp_des)*wp, ft*lbf/s."""
        prm = self.params
        omega = np_rpm / u.RPM_PER_RAD_PER_S
        return prm.kdamp_ftlbf_s * (np_rpm - prm.np_design_rpm) / u.RPM_PER_RAD_PER_S * omega

    def gg_residual(self, ng_rpm: float, wf_kgps: float, t2_k: float, p2_kpa: float,
                    pamb_kpa: float) -> float:
        """Return (GG power - compressor power)/compressor power at a steady point (Eq. 45)."""
        pt = self.solve_point(ng_rpm, wf_kgps, t2_k, p2_kpa, pamb_kpa, None,
                              rel_tol=TIGHT_REL_TOL)
        return (pt.gg_power_ftlbfps - pt.compressor_power_ftlbfps) / pt.compressor_power_ftlbfps

    def balance_fuel(self, ng_rpm: float, t2_k: float, p2_kpa: float, pamb_kpa: float) -> float:
        """Return the fuel flow (kg/s) that holds the gas generator steady at ``ng_rpm``."""
        lo, w_max = WF_BRACKET_KGPS
        r_lo = self.gg_residual(ng_rpm, lo, t2_k, p2_kpa, pamb_kpa)
        hi = 0.01
        r_hi = self.gg_residual(ng_rpm, hi, t2_k, p2_kpa, pamb_kpa)
        while r_lo * r_hi > 0.0 and hi < w_max:  # expand the upper bracket from 0.01 kg/s
            lo, r_lo = hi, r_hi
            hi = min(2.0 * hi, w_max)
            r_hi = self.gg_residual(ng_rpm, hi, t2_k, p2_kpa, pamb_kpa)
        if r_lo * r_hi > 0.0:
            raise InputError(f'ng_rpm = {ng_rpm:g}: no fuel flow in [{lo:g}, {hi:g}] kg/s '
                             'balances the gas generator at these inlet conditions')
        return brentq(lambda w: self.gg_residual(ng_rpm, w, t2_k, p2_kpa, pamb_kpa),
                      lo, hi, xtol=1e-12, rtol=1e-12)

    def outputs(self, pt: GasPathPoint, np_rpm: float, load_power_kw: float = 0.0,
                xdot=(0.0, 0.0)) -> EngineOutputs:
        """Convert a gas-path point to :class:`EngineOutputs` (SI)."""
        prm = self.params
        kpa, kr, kg = u.KPA_PER_PSI, u.K_PER_RANKINE, u.KG_PER_LBM
        kw = u.KW_PER_FTLBF_PER_S
        p_pt = pt.pt_power_ftlbfps - self.damping_power(np_rpm)
        omega_p = max(np_rpm, 1.0) / u.RPM_PER_RAD_PER_S
        rng = self.maps.check_range(
            pt.ps3_psia / pt.p2_psia, pt.ngc_pct, pt.wa2c_lbmps, pt.far,
            pt.p45_psia / pt.p41_psia, pt.p49_psia / pt.p45_psia, pt.pamb_psia / pt.p45_psia)
        return EngineOutputs(
            ng_rpm=pt.ng_rpm, np_rpm=np_rpm,
            ng_pct=100.0 * pt.ng_rpm / prm.ng_design_rpm,
            np_pct=100.0 * np_rpm / prm.np_design_rpm,
            p3_kpa=pt.p3_psia * kpa, ps3_kpa=pt.ps3_psia * kpa, t3_k=pt.t3_r * kr,
            t41_k=pt.t41_r * kr, t45_k=pt.t45_r * kr, wf_kgps=pt.wf_lbmps * kg,
            wa2_kgps=pt.wa2_lbmps * kg, gg_power_kw=pt.gg_power_ftlbfps * kw,
            compressor_power_kw=pt.compressor_power_ftlbfps * kw, pt_power_kw=p_pt * kw,
            pt_torque_nm=p_pt * u.NM_PER_FTLBF / omega_p, converged=pt.converged,
            iterations=pt.iterations, flameout=bool(pt.flameout or self.flamed_out),
            p41_kpa=pt.p41_psia * kpa, p45_kpa=pt.p45_psia * kpa, p49_kpa=pt.p49_psia * kpa,
            t41_no_sink_k=pt.t41_no_sink_r * kr, t49_k=pt.t49_r * kr, ngc_pct=pt.ngc_pct,
            far=pt.far, load_power_kw=load_power_kw, ng_dot_rpmps=float(xdot[0]),
            np_dot_rpmps=float(xdot[1]), map_extrapolated=rng.names)

    # ------------------------------------------------------------------ API
    def set_state(self, ng_rpm: float, np_rpm: float, wf_kgps: Optional[float] = None,
                  t2_k: float = 288.15, p2_kpa: float = 101.325,
                  pamb_kpa: float = 101.325) -> None:
        """
        Set NG and NP; the heat-sink lag (if any) goes to its quasi-steady value.

        The quasi-steady lag temperature is T41 without heat sink at that NG and ``wf_kgps``
        (default: the fuel flow that balances the gas generator at that NG, :meth:`balance_fuel`).
        """
        ng = as_scalar('ng_rpm', ng_rpm, low=0.3 * self.params.ng_design_rpm,
                       high=1.2 * self.params.ng_design_rpm)
        npr = as_scalar('np_rpm', np_rpm, low=0.0, high=1.5 * self.params.np_design_rpm)
        self.flamed_out = False
        self.x[0], self.x[1] = ng, npr
        if self.params.heat_sink:
            if wf_kgps is None:
                wf_kgps = self.balance_fuel(ng, t2_k, p2_kpa, pamb_kpa)
            pt = self.solve_point(ng, wf_kgps, t2_k, p2_kpa, pamb_kpa, None, warm=False,
                                  rel_tol=TIGHT_REL_TOL)
            self.x[2] = pt.t41_no_sink_r * u.K_PER_RANKINE

    def step(self, dt_s: float, wf_kgps: float, t2_k: float, p2_kpa: float, pamb_kpa: float,
             load_power_kw: float, load_inertia_kgm2: float = 0.0) -> EngineOutputs:
        """
        Advance ``x`` by ``dt_s`` with fuel flow and load held; return outputs at the new state.

        Heun (or Euler) sub-steps of at most ``params.max_substep_s``; outputs are the gas path
        at the end state with the step's inputs. When a step starts from the previous step's
        end state with the same inputs, that end point is reused as its first stage.
        """
        if not 0.0 < dt_s <= 10.0:
            _bad('dt_s', dt_s, 0.0, 10.0)
        self.check_inputs(wf_kgps, t2_k, p2_kpa, pamb_kpa, load_power_kw, load_inertia_kgm2)
        n_sub = max(1, int(math.ceil(dt_s / self.params.max_substep_s - 1e-9)))
        h = dt_s / n_sub
        x = [float(v) for v in self.x]
        nx = len(x)
        args = (wf_kgps, t2_k, p2_kpa, pamb_kpa, load_power_kw, load_inertia_kgm2)
        key = (args, self.hold_np, self.warm_start)
        cache = self._end_cache
        if cache is not None and cache[0] == x and cache[1] == key:
            k1, pt = cache[2], cache[3]  # same state and inputs as the last end point (FSAL)
        else:
            k1, pt = self.derivatives(x, *args)
        heun = self.params.integrator == 'heun'
        rng = range(nx)
        for _ in range(n_sub):
            if heun:
                xp = [xi + h * ki for xi, ki in zip(x, k1)]
                k2, _pt2 = self.derivatives(xp, *args)
                hh = 0.5 * h
                x = [x[i] + hh * (k1[i] + k2[i]) for i in rng]
            else:
                x = [xi + h * ki for xi, ki in zip(x, k1)]
            k1, pt = self.derivatives(x, *args)
        if pt.flameout and self.params.flameout_latch:  # lean blow-out or fuel cut
            self.flamed_out = True
        self.x[:] = x
        self._end_cache = None if self.flamed_out else (x, key, k1, pt)
        self.t_s += dt_s
        self.last_point = pt
        return self.outputs(pt, x[1], load_power_kw, k1)

    def evaluate(self, wf_kgps: float, t2_k: float, p2_kpa: float, pamb_kpa: float,
                 load_power_kw: float = 0.0, load_inertia_kgm2: float = 0.0) -> EngineOutputs:
        """Return outputs and derivatives at the current state without advancing it."""
        self.check_inputs(wf_kgps, t2_k, p2_kpa, pamb_kpa, load_power_kw, load_inertia_kgm2)
        xdot, pt = self.derivatives(self.x, wf_kgps, t2_k, p2_kpa, pamb_kpa, load_power_kw,
                                    load_inertia_kgm2, rel_tol=TIGHT_REL_TOL)
        return self.outputs(pt, float(self.x[1]), load_power_kw, xdot)
