"""
Numerical linearization of the T700 model about a trim: x_dot = A dx + B du, dy = C dx + D du.

Central differences as the report extracts its Appendix B models (pdf p.28: each state and
control perturbed in both directions about the trim); the step is ``rel_step`` of each
variable's trim value (default 0.1 %, smaller than the report's 2 % because the quasi-steady
model has no rotor dynamics to average out). States are the engine's (``ng_rpm``, ``np_rpm``
and, with the heat sink, ``t41_lag_k``); inputs ``wf_kgps`` and ``load_power_kw``; outputs as
in ``OUTPUT_NAMES``. Units are SI except speeds (rpm), so A(NG, NG) in 1/s compares directly
with the report's.
"""

from dataclasses import dataclass
from typing import Tuple

from lpv_ident.engine.gas_path import TIGHT_REL_TOL
from lpv_ident.engine.t700 import EngineOutputs, T700Engine
from lpv_ident.utils.validation import as_scalar
import numpy as np

INPUT_NAMES = ('wf_kgps', 'load_power_kw')
OUTPUT_NAMES = ('ng_rpm', 'np_rpm', 'p3_kpa', 'ps3_kpa', 't41_k', 't45_k', 'pt_power_kw',
                'pt_torque_nm')


@dataclass
class LinearModel:
    """A, B, C, D about ``x0``, ``u0``, ``y0`` with names, and the eigenvalues of A."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    state_names: Tuple[str, ...]
    input_names: Tuple[str, ...]
    output_names: Tuple[str, ...]

    @property
    def eigenvalues(self) -> np.ndarray:
        """Return the eigenvalues of A sorted by real part (most negative first)."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.argsort(ev.real)]


def _eval(engine: T700Engine, x: np.ndarray, u: np.ndarray, inlet: Tuple[float, float, float]):
    """Return (x_dot, y) at state x and input u."""
    xdot, pt = engine.derivatives(x, u[0], *inlet, u[1], 0.0, warm=False,
                                  rel_tol=TIGHT_REL_TOL)
    out: EngineOutputs = engine.outputs(pt, float(x[1]), float(u[1]), xdot)
    y = np.array([getattr(out, n) for n in OUTPUT_NAMES])
    return np.array(xdot), y


def linearize(engine: T700Engine, trim: EngineOutputs, t2_k: float, p2_kpa: float,
              pamb_kpa: float, rel_step: float = 1e-3) -> LinearModel:
    """Linearize ``engine`` about its current state (a trim) with inputs of ``trim``."""
    rel_step = as_scalar('rel_step', rel_step, low=1e-7, high=0.05)
    inlet = (t2_k, p2_kpa, pamb_kpa)
    x0 = engine.x.copy()
    u0 = np.array([trim.wf_kgps, trim.load_power_kw])
    _, y0 = _eval(engine, x0, u0, inlet)
    nx, nu, ny = len(x0), len(u0), len(OUTPUT_NAMES)
    a, b = np.zeros((nx, nx)), np.zeros((nx, nu))
    c, d = np.zeros((ny, nx)), np.zeros((ny, nu))
    for j in range(nx):
        h = rel_step * max(abs(x0[j]), 1.0)
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        fp, yp = _eval(engine, xp, u0, inlet)
        fm, ym = _eval(engine, xm, u0, inlet)
        a[:, j] = (fp - fm) / (2.0 * h)
        c[:, j] = (yp - ym) / (2.0 * h)
    scale = (max(abs(u0[0]), 1e-3), max(abs(u0[1]), 10.0))
    for j in range(nu):
        h = rel_step * scale[j]
        up, um = u0.copy(), u0.copy()
        up[j] += h
        um[j] -= h
        fp, yp = _eval(engine, x0, up, inlet)
        fm, ym = _eval(engine, x0, um, inlet)
        b[:, j] = (fp - fm) / (2.0 * h)
        d[:, j] = (yp - ym) / (2.0 * h)
    engine.x[:] = x0
    return LinearModel(a, b, c, d, x0, u0, y0, tuple(engine.state_names), INPUT_NAMES,
                       OUTPUT_NAMES)


#: Outputs of the engine-and-rotor linearization, in the identifier's units.
PLANT_OUTPUT_NAMES = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k')


def linearize_plant(engine: T700Engine, rotor, t2_k: float, p2_kpa: float, pamb_kpa: float,
                    wf_kgps: float, rel_step: float = 1e-4) -> LinearModel:
    """
    Linearize engine plus rotor load about the present engine state with the governor open.

    The identifier's view of the plant (paper Eq. 3): fuel flow ``wf_kgps`` is the only input,
    the rotor's shaft power follows the power-turbine speed (``rotor.shaft_power_kw``, the
    frozen flight condition of ``rotor.set_flight``) and its inertia is reflected to the
    power-turbine shaft (Eq. 47 with the load's inertia). States are the engine's (speeds in
    rpm, plus the heat-sink lag in K when modelled); outputs NG and NP in percent, P3 in kPa
    and T4.5 (the identifier's T44) in K. Central differences of ``rel_step``.
    """
    rel_step = as_scalar('rel_step', rel_step, low=1e-7, high=0.05)
    prm = engine.params
    inertia = rotor.inertia_per_engine_kgm2
    x0 = engine.x.copy()
    to_pct = np.array([100.0 / prm.ng_design_rpm, 100.0 / prm.np_design_rpm])

    def evaluate(x, wf):
        load = rotor.shaft_power_kw(100.0 * x[1] / prm.np_design_rpm)
        xdot, pt = engine.derivatives(x, wf, t2_k, p2_kpa, pamb_kpa, load, inertia, warm=False,
                                      rel_tol=TIGHT_REL_TOL)
        out = engine.outputs(pt, float(x[1]), load, xdot)
        return np.array(xdot), np.array([out.ng_pct, out.np_pct, out.p3_kpa, out.t45_k])

    _, y0 = evaluate(x0, wf_kgps)
    nx = x0.size
    a, c = np.zeros((nx, nx)), np.zeros((len(PLANT_OUTPUT_NAMES), nx))
    for j in range(nx):
        h = rel_step * max(abs(x0[j]), 1.0)
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        fp, yp = evaluate(xp, wf_kgps)
        fm, ym = evaluate(xm, wf_kgps)
        a[:, j] = (fp - fm) / (2.0 * h)
        c[:, j] = (yp - ym) / (2.0 * h)
    h = rel_step * max(abs(wf_kgps), 1e-3)
    fp, yp = evaluate(x0, wf_kgps + h)
    fm, ym = evaluate(x0, wf_kgps - h)
    b = ((fp - fm) / (2.0 * h))[:, None]
    d = ((yp - ym) / (2.0 * h))[:, None]
    engine.x[:] = x0
    del to_pct
    return LinearModel(a, b, c, d, x0, np.array([wf_kgps]), y0, tuple(engine.state_names),
                       ('wf_kgps',), PLANT_OUTPUT_NAMES)
