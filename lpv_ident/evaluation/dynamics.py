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
from typing import NamedTuple

from lpv_ident.engine.linearize import linearize_plant
from lpv_ident.engine.scenario import Scenario
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.identification.lpv_model import LPVModel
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
def plant_truth(altitude_m: float, speed_mps: float, heat_sink: bool = True) -> Dynamics:
    """Return the true dynamics at the level-flight trim (altitude, speed), governor open."""
    scenario = Scenario([0.0, 10.0], [speed_mps, speed_mps], [altitude_m, altitude_m])
    sim = EngineSimulator(SimulatorConfig(altitude_m=altitude_m, heat_sink=heat_sink), scenario)
    state = sim.state
    model = linearize_plant(sim.engine, sim.rotor, state.t2_k, state.p2_kpa,
                            state.ambient.p_amb_kpa, sim.wf_kgps)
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


def relative_error_pct(value: float, truth: float) -> float:
    """Return (value - truth)/|truth| in percent (NaN for a non-finite value)."""
    return (value - truth) / abs(truth) * 100.0 if np.isfinite(value) else float('nan')
