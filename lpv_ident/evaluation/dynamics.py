"""
Are the identified dynamics physically right? Eigenvalues and gain against the simulator.

Ground truth is the simulator's own linearization (:func:`lpv_ident.engine.linearize.
linearize_plant`): engine plus rotor load at a trim of the flight, fuel flow the only input,
governor open, i.e. the plant the identifier sees (paper Eq. 3). From it: the continuous-time
eigenvalue of the NG mode (the eigenvector with the largest NG share), that of the NP mode,
and the steady-state gain d(NG)/d(Wf) = -C A^-1 B in % per kg/s (NP free, settling too).

From an identified model (physical units, sample period T): the continuous-time eigenvalues
log(eig(A_p))/T, the NG mode picked the same way, and the gain (I - A_p)^-1 B_p. With the
default heat-sink model the plant has a third state (the T4.1 lag, TM-100991 Eq. 50) that a
two-state LPV model cannot hold: the identified NG pole is then an effective pole between the
true NG mode and the lag; ``heat_sink=False`` gives the two-state plant of the paper's Eq. 2.
"""

from functools import lru_cache
from typing import NamedTuple, Sequence

from lpv_ident.engine.linearize import linearize_plant, LinearModel
from lpv_ident.engine.scenario import Scenario
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.identification.lpv_model import LPVModel, PhysicalLPVModel
import numpy as np


class Dynamics(NamedTuple):
    """NG and NP mode eigenvalues (1/s, real parts) and the NG gain (% per kg/s)."""

    ng_eig: float
    np_eig: float
    ng_gain: float


def _ng_mode(eigenvalues: np.ndarray, vectors: np.ndarray, ng_row: np.ndarray,
             np_row: np.ndarray) -> int:
    """Index of the mode whose eigenvector shows most in NG relative to NP."""
    share = np.abs(ng_row @ vectors) / (np.abs(np_row @ vectors) + 1e-300)
    return int(np.argmax(share))


@lru_cache(maxsize=256)
def plant_linearization(altitude_m: float, speed_mps: float,
                        heat_sink: bool = True) -> LinearModel:
    """Return the linearization at the level-flight trim (altitude, speed), governor open."""
    scenario = Scenario([0.0, 10.0], [speed_mps, speed_mps], [altitude_m, altitude_m])
    sim = EngineSimulator(SimulatorConfig(altitude_m=altitude_m, heat_sink=heat_sink), scenario)
    state = sim.state
    return linearize_plant(sim.engine, sim.rotor, state.t2_k, state.p2_kpa,
                           state.ambient.p_amb_kpa, sim.wf_kgps)


@lru_cache(maxsize=256)
def plant_truth(altitude_m: float, speed_mps: float, heat_sink: bool = True) -> Dynamics:
    """Return the true dynamics at the level-flight trim (altitude, speed), governor open."""
    model = plant_linearization(altitude_m, speed_mps, heat_sink)
    values, vectors = np.linalg.eig(model.A)
    ng = _ng_mode(values, vectors, model.C[0], model.C[1])
    others = [i for i in range(values.size) if i != ng]
    # the NP mode: of the others, the one showing most in NP
    np_index = others[int(np.argmax([abs(model.C[1] @ vectors[:, i]) /
                                     (np.linalg.norm(model.C @ vectors[:, i]) + 1e-300)
                                     for i in others]))]
    gain = float(-(model.C[0] @ np.linalg.solve(model.A, model.B[:, 0])) + model.D[0, 0])
    return Dynamics(float(values[ng].real), float(values[np_index].real), gain)


def identified(model: LPVModel, sample_period_s: float) -> Dynamics:
    """Return the dynamics of an identified model (its physical-units A_p, B_p)."""
    phys = model.to_physical()
    values, vectors = np.linalg.eig(phys.A)
    eye = np.eye(phys.A.shape[0])
    ng = _ng_mode(values, vectors, eye[0], eye[1])
    np_index = 1 - ng if values.size == 2 else ng
    with np.errstate(divide='ignore', invalid='ignore'):
        continuous = np.log(values.astype(complex)) / sample_period_s
        try:
            gain = float(np.linalg.solve(eye - phys.A, phys.B[:, 0])[0])
        except np.linalg.LinAlgError:
            gain = float('nan')
    return Dynamics(float(continuous[ng].real), float(continuous[np_index].real), gain)


def discrete_plant_model(altitude_m: float, speed_mps: float,
                         sample_period_s: float) -> PhysicalLPVModel:
    """
    Return the two-state plant's linearization as the identifier's physical model.

    The level-flight trim of :func:`plant_linearization` without the heat-sink lag (the
    two-state plant of the paper's Eq. 2), states in percent, discretized exactly with the
    fuel flow held over a sample (zero-order hold), and affine terms f, g that make the trim
    an equilibrium. What a perfect identifier would publish at that trim: the reference of
    the MPC's ceiling check under noise (bench/bench_mpc.py ``--oracle``).
    """
    from scipy.linalg import expm
    lin = plant_linearization(float(altitude_m), float(speed_mps), False)
    to_pct = np.diag(lin.C[:2, :2].diagonal())          # rpm -> percent (C's speed rows)
    n_x = to_pct.shape[0]
    block = np.zeros((n_x + 1, n_x + 1))
    block[:n_x, :n_x] = to_pct @ lin.A @ np.linalg.inv(to_pct)
    block[:n_x, n_x:] = to_pct @ lin.B
    held = expm(block * sample_period_s)
    A, B = held[:n_x, :n_x], held[:n_x, n_x:]
    C, D = lin.C @ np.linalg.inv(to_pct), lin.D
    x0 = to_pct @ lin.x0
    return PhysicalLPVModel(A, B, C, D, x0 - A @ x0 - B @ lin.u0, lin.y0 - C @ x0 - D @ lin.u0)


def relative_error_pct(value: float, truth: float) -> float:
    """Return (value - truth)/|truth| in percent (NaN for a non-finite value)."""
    return (value - truth) / abs(truth) * 100.0 if np.isfinite(value) else float('nan')


def noise_floor_pct(x_true: np.ndarray, x_meas: np.ndarray, y_true: np.ndarray,
                    speed_mps: np.ndarray, altitude_m: float, horizon: int,
                    sample_period_s: float, heat_sink: bool = True,
                    trims_mps: Sequence[float] = (0.0, 10.0, 20.0, 30.0)) -> np.ndarray:
    """
    Return |k+p error| (%) of a perfect model forecasting from the noisy measured state.

    The error a model with the plant's true sensitivities makes when its forecast starts from
    x_meas(k) instead of x_true(k): the start error of NG and NP (the heat-sink lag is not
    measured, so not perturbed) propagated over ``horizon`` steps through the linearization at
    the nearest trim speed: e(k+p) = C expm(A p T) dx(k), relative to y_true(k+p). Rows are
    the instants k+p (the first ``horizon`` rows are NaN). No model forecasting from the
    measured state (Eq. 20) can do better unless it under-reacts to its start state; a
    filtered start (the predictor's StateObserver) is not bound by it.
    """
    from scipy.linalg import expm
    n = x_true.shape[0]
    out = np.full((n, y_true.shape[1]), np.nan)
    trims = np.asarray(trims_mps)
    nearest = trims[np.argmin(np.abs(speed_mps[:, None] - trims[None, :]), axis=1)]
    for speed in np.unique(nearest):
        model = plant_linearization(float(altitude_m), float(speed), heat_sink)
        scale = np.array([model.x0[0] / model.y0[0], model.x0[1] / model.y0[1]])  # rpm per %
        propagate = model.C @ expm(model.A * horizon * sample_period_s)
        rows = np.flatnonzero(nearest[:n - horizon] == speed)
        start = np.zeros((rows.size, model.A.shape[0]))
        start[:, :2] = (x_meas[rows] - x_true[rows]) * scale
        out[rows + horizon] = np.abs(start @ propagate.T / y_true[rows + horizon]) * 100.0
    return out
