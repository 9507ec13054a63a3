"""The ground truth of the dynamics study and of the MPC's ceiling check."""

from lpv_ident.engine.scenario import Scenario
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.evaluation.dynamics import discrete_plant_model, plant_truth
import numpy as np
import pytest


@pytest.mark.parametrize('altitude_m', [0.0, 3000.0])
def test_discrete_plant_model_is_the_simulator_about_its_trim(altitude_m):
    """Its poles are the linearization's; a small fuel step moves it as the simulator moves."""
    dt = 0.02
    model = discrete_plant_model(altitude_m, 0.0, dt)
    truth = plant_truth(altitude_m, 0.0, heat_sink=False)
    poles = np.sort(np.log(np.linalg.eigvals(model.A)).real / dt)
    np.testing.assert_allclose(poles, np.sort([truth.ng_eig, truth.np_eig]), rtol=1e-9)
    scenario = Scenario([0.0, 10.0], [0.0, 0.0], [altitude_m, altitude_m])
    sim = EngineSimulator(SimulatorConfig(altitude_m=altitude_m, heat_sink=False,
                                          mode='external'), scenario)
    start = sim.current
    x = np.array([start.ng_pct, start.np_pct])
    u = start.wf_kgps * 1.01                      # +1 % fuel, governor open, for 1 s
    sim.set_fuel_command(u)
    for _ in range(50):
        sample = sim.step()
        x, _ = model.step(x, [u])
    _, y = model.step(x, [u])
    moved = np.array([sample.ng_pct, sample.np_pct, sample.p3_kpa, sample.t44_k])
    change = moved - [start.ng_pct, start.np_pct, start.p3_kpa, start.t44_k]
    assert np.all(np.abs(change) > [0.1, 0.1, 1.0, 1.0])     # the step did move the plant
    assert np.all(np.abs(y - moved) < 0.05 * np.abs(change))  # linear to 5 % of the change
