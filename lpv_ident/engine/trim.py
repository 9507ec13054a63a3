"""
Equilibrium (trim) solver of the T700 model.

A trim is the state with dNG/dt = 0 (GG turbine power = compressor power, Eq. 45) and
dNP/dt = 0 (PT power = load power at the given NP, Eq. 47); the heat-sink lag then equals
T41 without heat sink. Solved as two nested monotone 1-D problems with Brent's method:
for a trial NG, the fuel flow that balances the gas generator; over NG, the PT power that
matches the load. Tolerances: NG to 1e-6 rpm relative 1e-10, fuel to 1e-12 relative.
"""

from typing import Tuple

from lpv_ident.engine import units as u
from lpv_ident.engine.gas_path import TIGHT_REL_TOL
from lpv_ident.engine.t700 import EngineOutputs, T700Engine
from lpv_ident.utils.validation import as_scalar, InputError
from scipy.optimize import brentq

NG_BRACKET_FRAC = (0.6, 1.04)


def _pt_excess_kw(engine: T700Engine, ng_rpm: float, np_rpm: float, load_power_kw: float,
                  t2_k: float, p2_kpa: float, pamb_kpa: float) -> Tuple[float, float]:
    """Return (PT power - load power in kW, balancing fuel) at gas-generator speed ``ng_rpm``."""
    wf = engine.balance_fuel(ng_rpm, t2_k, p2_kpa, pamb_kpa)
    pt = engine.solve_point(ng_rpm, wf, t2_k, p2_kpa, pamb_kpa, None, rel_tol=TIGHT_REL_TOL)
    p_pt = pt.pt_power_ftlbfps - engine.damping_power(np_rpm)
    return p_pt * u.KW_PER_FTLBF_PER_S - load_power_kw, wf


def trim_engine(engine: T700Engine, np_rpm: float, load_power_kw: float, t2_k: float,
                p2_kpa: float, pamb_kpa: float) -> EngineOutputs:
    """Set ``engine.x`` to the trim at ``np_rpm`` and ``load_power_kw``; return its outputs."""
    prm = engine.params
    np_rpm = as_scalar('np_rpm', np_rpm, low=0.5 * prm.np_design_rpm,
                       high=1.3 * prm.np_design_rpm)
    engine.check_inputs(0.0, t2_k, p2_kpa, pamb_kpa, load_power_kw, 0.0)
    lo, hi = (f * prm.ng_design_rpm for f in NG_BRACKET_FRAC)
    e_lo, _ = _pt_excess_kw(engine, lo, np_rpm, load_power_kw, t2_k, p2_kpa, pamb_kpa)
    e_hi, _ = _pt_excess_kw(engine, hi, np_rpm, load_power_kw, t2_k, p2_kpa, pamb_kpa)
    if e_lo > 0.0 or e_hi < 0.0:
        raise InputError(
            f'load_power_kw = {load_power_kw:g} is outside the attainable range '
            f'[{load_power_kw + e_lo:.1f}, {load_power_kw + e_hi:.1f}] kW at np_rpm = '
            f'{np_rpm:g}, t2_k = {t2_k:g}, p2_kpa = {p2_kpa:g}')
    ng = brentq(lambda n: _pt_excess_kw(engine, n, np_rpm, load_power_kw, t2_k, p2_kpa,
                                        pamb_kpa)[0], lo, hi, xtol=1e-6, rtol=1e-12)
    _, wf = _pt_excess_kw(engine, ng, np_rpm, load_power_kw, t2_k, p2_kpa, pamb_kpa)
    engine.flamed_out = False
    engine.x[0], engine.x[1] = ng, np_rpm
    if prm.heat_sink:
        pt = engine.solve_point(ng, wf, t2_k, p2_kpa, pamb_kpa, None, rel_tol=TIGHT_REL_TOL)
        engine.x[2] = pt.t41_no_sink_r * u.K_PER_RANKINE
    return engine.evaluate(wf, t2_k, p2_kpa, pamb_kpa, load_power_kw)


def gg_balance_speed(engine: T700Engine, wf_kgps: float, t2_k: float, p2_kpa: float,
                     pamb_kpa: float) -> float:
    """Return the gas-generator speed (rpm) at which fuel flow ``wf_kgps`` holds it steady."""
    wf_kgps = as_scalar('wf_kgps', wf_kgps, low=0.0, low_inclusive=False, high=1.0)
    lo, hi = (f * engine.params.ng_design_rpm for f in NG_BRACKET_FRAC)
    r_lo = engine.gg_residual(lo, wf_kgps, t2_k, p2_kpa, pamb_kpa)
    r_hi = engine.gg_residual(hi, wf_kgps, t2_k, p2_kpa, pamb_kpa)
    if r_lo * r_hi > 0.0:
        raise InputError(f'wf_kgps = {wf_kgps:g}: no gas-generator speed in [{lo:g}, {hi:g}] '
                         'rpm is in equilibrium at these inlet conditions')
    return brentq(lambda n: engine.gg_residual(n, wf_kgps, t2_k, p2_kpa, pamb_kpa),
                  lo, hi, xtol=1e-6, rtol=1e-12)
