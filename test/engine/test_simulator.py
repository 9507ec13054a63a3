"""
Engine simulator: Figure 3 closed loop at 0 and 4000 m, reruns, noise law, modes, events, inputs.

Achieved NP band on the Figure 3 scenario (governor closed, 6,500 kg, default vehicle response
vehicle_accel_tau_s = 1.25 s): 99.956-100.085 % at 0 to 4,000 m (99.95-100.12 % with the
profile's acceleration steps, vehicle_accel_tau_s = 0); the tests hold it to [99.8, 100.2] %.
"""

from pathlib import Path

from lpv_ident.engine.rotor_load import RotorLoad, RotorParameters
from lpv_ident.engine.scenario import Scenario, VehicleResponse
from lpv_ident.engine.simulator import EngineSimulator, Sample, SimulatorConfig
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest
from scipy import stats

CONFIG_FILE = Path(__file__).resolve().parents[2] / 'config' / 'engine_simulator.yaml'
SIGNALS = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps')


@pytest.fixture(scope='module', params=[0.0, 4000.0], ids=['sea_level', '4000m'])
def figure3(request):
    sim = EngineSimulator(SimulatorConfig(altitude_m=request.param))
    return sim, sim.run()


def test_figure3_np_band_limits_and_finiteness(figure3):
    sim, out = figure3
    assert out['t_s'][-1] == pytest.approx(180.0) and out['k'][-1] == 9000
    for name in SIGNALS + ('load_kw',):
        assert np.all(np.isfinite(out[name])), name
    assert 99.8 <= out['np_pct'].min() and out['np_pct'].max() <= 100.2
    # Back on 100 % at the end (integral action): within 0.01 % over the last second.
    np.testing.assert_allclose(out['np_pct'][-50:], 100.0, atol=0.01)
    assert out['ng_pct'].max() < 100.0 and out['t44_k'].max() < 1000.0
    assert 0.02 < out['wf_kgps'].min() and out['wf_kgps'].max() < 0.0989  # WFMAX 785 lbm/hr
    assert not out['overspeed'].any() and not out['overtemp'].any()
    assert not out['flameout'].any() and sim.events == []


def test_figure3_load_follows_rotor_model(figure3):
    sim, out = figure3
    alt = out['altitude_m'][0]
    load = RotorLoad(RotorParameters(gross_mass_kg=6500.0))
    rho = sim.atmosphere.state(alt, 0.0).ambient.rho_kgpm3
    # Hover at t = 0 (trim, NP = 100 %): the load is the rotor power per engine.
    np.testing.assert_allclose(out['load_kw'][0], load.power(0.0, rho).per_engine_kw)
    # Hold at 30 m/s (t = 80 s), NP near 100 %: level-flight power, no kinematic term.
    k = int(80.0 / 0.02)
    expected = load.power(30.0, rho).per_engine_kw * (out['np_pct'][k] / 100.0) ** 3
    np.testing.assert_allclose(out['load_kw'][k], expected, rtol=2e-3)
    # Bucket: less power and less gas-generator speed at 30 m/s than in hover.
    assert out['load_kw'][k] < 0.75 * out['load_kw'][0]
    assert out['ng_pct'][k] < out['ng_pct'][0] - 2.0


def test_figure3_flies_the_lagged_profile_with_continuous_load_and_fuel(figure3):
    sim, out = figure3
    alt = out['altitude_m'][0]
    # The samples carry the vehicle's actual (lagged) speed, bit for bit.
    scenario = Scenario.figure3(alt)
    vehicle = VehicleResponse(scenario, sim.config.vehicle_accel_tau_s)
    flown = [vehicle.point] + [vehicle.advance(scenario.at(0.02 * k)) for k in range(1, 9001)]
    np.testing.assert_array_equal(out['speed_mps'], [p.speed_mps for p in flown])
    command = np.interp(out['t_s'], [0.0, 50.0, 110.0, 180.0], [0.0, 30.0, 30.0, 0.0])
    np.testing.assert_allclose(np.abs(command - out['speed_mps']).max(), 0.75, rtol=1e-6)
    # Rounded corners: no load or fuel jump (profile steps: 62-63 kW, 7-9 % Wf per sample).
    load, wf = out['load_kw'], out['wf_kgps']
    assert np.max(np.abs(np.diff(load)) / load[:-1]) < 0.01
    assert np.max(np.abs(np.diff(wf)) / wf[:-1]) < 0.01
    assert np.max(np.abs(wf[5:] - wf[:-5]) / wf[:-5]) < 0.03
    # Load at the actual flight condition: 0.5 s after the end of the acceleration.
    k = int(50.5 / 0.02)
    rho = sim.atmosphere.state(alt, 0.0).ambient.rho_kgpm3
    rotor = RotorLoad(RotorParameters(gross_mass_kg=6500.0))
    power = rotor.power(flown[k].speed_mps, rho, accel_mps2=flown[k].accel_mps2).per_engine_kw
    assert 0.05 < flown[k].accel_mps2 < 0.55
    np.testing.assert_allclose(load[k], power * (out['np_pct'][k] / 100.0) ** 3, rtol=2e-3)


def test_governor_feed_forward_sees_the_actual_flight_condition():
    sim = EngineSimulator(SimulatorConfig())
    for _ in range(int(51.0 / 0.02)):
        sim.step()
    point = sim.point
    assert sim.current.speed_mps == point.speed_mps and 0.0 < point.accel_mps2 < 0.6
    rho = sim.atmosphere.state(0.0, 0.0).ambient.rho_kgpm3
    expected = RotorLoad(RotorParameters(gross_mass_kg=6500.0)).power(
        point.speed_mps, rho, accel_mps2=point.accel_mps2).per_engine_kw
    np.testing.assert_allclose(sim.rotor.demand_kw, expected, rtol=1e-12)


def test_zero_vehicle_tau_reproduces_the_profile_steps():
    # vehicle_accel_tau_s = 0: the flight condition is the profile itself, as before the
    # vehicle response existed; the fuel flows below are that version's output (bit-identical
    # then, commit cb1042a), so the old behaviour is kept exactly.
    sim = EngineSimulator(SimulatorConfig(vehicle_accel_tau_s=0.0, duration_s=50.12))
    out = sim.run()
    scenario = Scenario.figure3()
    np.testing.assert_array_equal(out['speed_mps'], [scenario.at(t).speed_mps
                                                     for t in out['t_s']])
    np.testing.assert_allclose(out['wf_kgps'][[2499, 2500, 2501, 2505]],
                               [0.04303989848590138, 0.04304154285763557,
                                0.04125564788969258, 0.03297369133947959], rtol=1e-12)
    np.testing.assert_allclose(out['load_kw'][[2499, 2500]],
                               [395.0805117578337, 332.78592931005676], rtol=1e-12)


def test_altitude_raises_ng_and_lowers_p3():
    low = EngineSimulator(SimulatorConfig(altitude_m=0.0, duration_s=1.0))
    high = EngineSimulator(SimulatorConfig(altitude_m=4000.0, duration_s=1.0))
    assert high.current.ng_pct > low.current.ng_pct
    assert high.current.p3_kpa < 0.85 * low.current.p3_kpa
    assert high.current.load_kw > low.current.load_kw          # thinner air: more hover power


def test_trim_is_an_equilibrium():
    sim = EngineSimulator(SimulatorConfig(altitude_m=1000.0, scenario='fuel_steps',
                                          mode='open_loop', fuel_step_ratios=(1.0,),
                                          fuel_step_times_s=(0.0,), fuel_step_duration_s=2.0))
    start = sim.current
    assert start.k == 0 and start.t_s == 0.0
    np.testing.assert_allclose(start.np_pct, 100.0, rtol=1e-12)
    out = sim.run()
    for name in ('ng_pct', 'np_pct', 'p3_kpa', 't44_k'):
        np.testing.assert_allclose(out[name], out[name][0], rtol=2e-5, err_msg=name)


def test_bit_identical_reruns_and_seed_dependence():
    cfg = SimulatorConfig(altitude_m=3000.0, noise=True, seed=7, duration_s=4.0)
    first, second = EngineSimulator(cfg).run(), EngineSimulator(cfg).run()
    for name in first:
        assert np.array_equal(first[name], second[name]), name
    other = EngineSimulator(SimulatorConfig(altitude_m=3000.0, noise=True, seed=8,
                                            duration_s=4.0)).run()
    assert np.array_equal(first['ng_pct'], other['ng_pct'])
    assert not np.array_equal(first['ng_pct_meas'], other['ng_pct_meas'])


def test_noise_follows_the_documented_uniform_law():
    magnitude = 0.002
    sim = EngineSimulator(SimulatorConfig(altitude_m=3000.0, noise=True, seed=3,
                                          duration_s=40.0))
    out = sim.run()
    rel = np.stack([out[n + '_meas'] / out[n] - 1.0 for n in SIGNALS])
    assert rel.shape == (5, 2001)
    assert np.abs(rel).max() <= magnitude * (1.0 + 1e-12)
    n = rel.size
    sigma = magnitude / np.sqrt(3.0)
    assert abs(rel.mean()) < 4.0 * sigma / np.sqrt(n)
    np.testing.assert_allclose(rel.std(), sigma, rtol=0.05)
    for row in rel:   # each channel uniform on [-m, m]
        assert stats.kstest(row / magnitude, 'uniform', args=(-1.0, 2.0)).pvalue > 1e-3
    # Channels independent of each other.
    assert np.abs(np.corrcoef(rel)[np.triu_indices(5, 1)]).max() < 0.1
    noiseless = EngineSimulator(SimulatorConfig(altitude_m=3000.0, duration_s=1.0)).run()
    assert np.array_equal(noiseless['np_pct_meas'], noiseless['np_pct'])


def test_step_returns_samples_consistent_with_run():
    cfg = SimulatorConfig(altitude_m=1000.0, noise=True, duration_s=0.2)
    sim = EngineSimulator(cfg)
    samples = [sim.step() for _ in range(10)]
    out = EngineSimulator(cfg).run()
    assert isinstance(samples[0], Sample) and samples[-1].k == 10
    np.testing.assert_array_equal([s.ng_pct for s in samples], out['ng_pct'][1:])
    np.testing.assert_array_equal([s.measured.t44_k for s in samples], out['t44_k_meas'][1:])
    np.testing.assert_allclose(samples[-1].t_s, 0.2)


def test_open_loop_fuel_step_response():
    sim = EngineSimulator(SimulatorConfig(scenario='fuel_steps', mode='open_loop',
                                          fuel_step_ratios=(1.0, 1.1), fuel_step_times_s=(0.0,
                                                                                          1.0),
                                          fuel_step_duration_s=8.0))
    out = sim.run()
    wf0 = out['wf_kgps'][0]
    np.testing.assert_allclose(out['wf_kgps'][out['t_s'] >= 1.0], 1.1 * wf0, rtol=1e-12)
    np.testing.assert_allclose(out['wf_kgps'][out['t_s'] < 1.0], wf0, rtol=1e-12)
    # More fuel: NG up monotonically to a new level; NP rises until the Omega^3 load catches up.
    ng = out['ng_pct'][out['t_s'] >= 1.0]
    assert np.all(np.diff(ng) >= -1e-9) and ng[-1] > ng[0] + 1.0
    assert out['np_pct'][-1] > 101.0 and sim.events == []


def test_external_mode_and_bumpless_handover():
    sim = EngineSimulator(SimulatorConfig(duration_s=60.0))
    sim.run(5.0)
    wf_gov = sim.current.wf_kgps
    sim.set_mode('external')
    first = sim.step()
    assert first.wf_kgps == wf_gov                     # external command starts at the last Wf
    sim.set_fuel_command(wf_gov * 1.05)
    assert sim.step().wf_kgps == wf_gov * 1.05
    sim.run(1.0)
    sim.set_mode('governor')
    back = sim.step()
    np.testing.assert_allclose(back.wf_kgps, wf_gov * 1.05, rtol=5e-3)   # no fuel jump
    out = sim.run(20.0)
    np.testing.assert_allclose(out['np_pct'][-1], 100.0, atol=0.02)  # governor takes NP back


def test_integrators_and_frame_size_agree():
    # Step-size study (docs/simulator.md): the default (AB2, 10 ms) against the engine's own
    # step, against 5 ms frames and against Heun. The states agree closely; the
    # direct-feedthrough outputs T4.5 and P3 differ most where the load changes fastest
    # (a few samples after a load step when vehicle_accel_tau_s = 0), hence an rms criterion.
    base = EngineSimulator(SimulatorConfig(duration_s=60.0)).run()
    ref = EngineSimulator(SimulatorConfig(duration_s=60.0, integrator='engine_step')).run()
    fine = EngineSimulator(SimulatorConfig(duration_s=60.0, internal_dt_s=0.005)).run()
    heun = EngineSimulator(SimulatorConfig(duration_s=60.0, integrator='heun2')).run()
    for other in (ref, fine, heun):
        np.testing.assert_allclose(other['np_pct'], base['np_pct'], atol=0.01)
        np.testing.assert_allclose(other['ng_pct'], base['ng_pct'], atol=0.03)
        for name in ('t44_k', 'p3_kpa'):
            rel = other[name] / base[name] - 1.0
            assert np.sqrt(np.mean(rel ** 2)) < 1e-3, name
            assert np.abs(rel).max() < 0.03, name


def test_limit_events_are_reported_once():
    sim = EngineSimulator(SimulatorConfig(scenario='fuel_steps', mode='open_loop',
                                          fuel_step_ratios=(1.0, 1.2), fuel_step_times_s=(0.0,
                                                                                          1.0),
                                          fuel_step_duration_s=5.0, np_overspeed_pct=101.0,
                                          t45_limit_k=900.0))
    out = sim.run()
    kinds = [e.kind for e in sim.events]
    assert kinds.count('overspeed_np') == 1 and kinds.count('overtemp') == 1
    assert out['overspeed'][-1] and out['overtemp'][-1] and not out['overspeed'][0]
    first = next(e for e in sim.events if e.kind == 'overspeed_np')
    assert first.value > 101.0 and 'NP' in first.message


def test_flameout_is_an_event_not_nan():
    sim = EngineSimulator(SimulatorConfig(scenario='fuel_steps', mode='open_loop',
                                          fuel_step_ratios=(1.0, 0.1), fuel_step_times_s=(0.0,
                                                                                          0.5),
                                          fuel_step_duration_s=1.5))
    out = sim.run()
    assert 'flameout' in [e.kind for e in sim.events] and out['flameout'][-1]
    assert all(np.all(np.isfinite(out[n])) for n in SIGNALS)


def test_large_load_steps_engage_fuel_limits_and_recover(tmp_path):
    # Accelerate 20 -> 30 m/s in 5 s, brake back in 2 s, flown as instantaneous acceleration
    # steps (vehicle_accel_tau_s = 0; load per engine 367 -> 510 -> 20 -> 405 -> 367 kW in
    # steps): the HMU limits act and the governor brings NP back.
    path = tmp_path / 'steps.csv'
    path.write_text('time_s,speed_mps,altitude_m\n0,20,0\n2,20,0\n7,30,0\n12,30,0\n'
                    '14,20,0\n30,20,0\n')
    sim = EngineSimulator(SimulatorConfig(scenario=str(path), vehicle_accel_tau_s=0.0))
    samples = [sim.step() for _ in range(1500)]
    limits = {s.governor_limit for s in samples}
    assert {'accel', 'decel'} <= limits
    np_pct = np.array([s.np_pct for s in samples])
    assert 97.0 < np_pct.min() and np_pct.max() < 105.0
    np.testing.assert_allclose(np_pct[-100:], 100.0, atol=0.05)
    assert not any(e.kind in ('flameout', 'overspeed_np', 'overtemp') for e in sim.events)


def test_map_extrapolation_is_reported():
    # The report's 16,825 lb at 4,000 m: hover drives corrected NG past the compressor map.
    sim = EngineSimulator(SimulatorConfig(altitude_m=4000.0, gross_mass_kg=7632.0))
    first = sim.events[0]
    assert first.kind == 'map_extrapolated' and first.k == 0 and 'f1.ngc' in first.message
    quiet = EngineSimulator(SimulatorConfig(altitude_m=4000.0, gross_mass_kg=7632.0,
                                            map_check_every=0))
    assert quiet.events == []


def test_csv_profile_with_climb(tmp_path):
    path = tmp_path / 'climb.csv'
    path.write_text('time_s,speed_mps,altitude_m\n0,20,500\n4,20,520\n')
    sim = EngineSimulator(SimulatorConfig(scenario=str(path), vehicle_accel_tau_s=0.0))
    out = sim.run()
    np.testing.assert_allclose(out['altitude_m'][[0, -1]], [500.0, 520.0])
    level = EngineSimulator(SimulatorConfig(altitude_m=500.0, scenario='fuel_steps',
                                            mode='open_loop', fuel_step_ratios=(1.0,),
                                            fuel_step_times_s=(0.0,), fuel_step_duration_s=1.0,
                                            fuel_step_speed_mps=20.0))
    assert out['load_kw'][1] > level.current.load_kw + 50.0    # climb power W * 5 m/s / 2
    # With the vehicle response the climb rate builds up (lag tau = 1.25 s): 5 m/s after ~3 s,
    # the altitude 1.25 s x 5 m/s behind the profile at the end.
    lagged = EngineSimulator(SimulatorConfig(scenario=str(path))).run()
    assert lagged['load_kw'][1] < level.current.load_kw + 1.0
    assert lagged['load_kw'][-1] > level.current.load_kw + 50.0
    np.testing.assert_allclose(lagged['altitude_m'][-1], 520.0 - 1.25 * 5.0, atol=0.1)


def test_yaml_defaults_match_dataclass():
    assert SimulatorConfig.from_yaml(CONFIG_FILE) == SimulatorConfig()


def write(tmp_path, text):
    path = tmp_path / 'sim.yaml'
    path.write_text(text)
    return path


@pytest.mark.parametrize('build, match', [
    (lambda p: SimulatorConfig(sample_period_s=0.0), r'sample_period_s = 0 is outside'),
    (lambda p: SimulatorConfig(internal_dt_s=0.03), r'internal_dt_s = 0.03 is outside'),
    (lambda p: SimulatorConfig(internal_dt_s=0.003), r'must be an integer'),
    (lambda p: SimulatorConfig(altitude_m=12000.0),
     r'altitude_m = 12000 is outside the allowed range \[0, 11000\]'),
    (lambda p: SimulatorConfig(altitude_m=float('nan')), r'altitude_m must be finite'),
    (lambda p: SimulatorConfig(peak_speed_mps=-3.0), r'peak_speed_mps = -3 is outside'),
    (lambda p: SimulatorConfig(mode='auto'), r"mode must be one of \('governor'"),
    (lambda p: SimulatorConfig(integrator='rk4'), r'integrator must be one of'),
    (lambda p: SimulatorConfig(n_engines=2.5), r'n_engines must be an integer'),
    (lambda p: SimulatorConfig(n_engines=0), r'n_engines = 0 is outside'),
    (lambda p: SimulatorConfig(map_check_every=1.5), r'map_check_every must be an integer'),
    (lambda p: SimulatorConfig(noise='yes'), r'noise must be true or false'),
    (lambda p: SimulatorConfig(noise_magnitude=0.5), r'noise_magnitude = 0.5 is outside'),
    (lambda p: SimulatorConfig(gross_mass_kg=20000.0), r'gross_mass_kg = 20000 is outside'),
    (lambda p: SimulatorConfig(delta_t_k=100.0), r'delta_t_k = 100 is outside'),
    (lambda p: SimulatorConfig(inlet_recovery=0.5), r'inlet_recovery = 0.5 is outside'),
    (lambda p: SimulatorConfig(vehicle_accel_tau_s=-0.5),
     r'vehicle_accel_tau_s = -0.5 is outside the allowed range \[0, 30\]'),
    (lambda p: SimulatorConfig(vehicle_accel_tau_s=float('nan')),
     r'vehicle_accel_tau_s must be finite'),
    (lambda p: SimulatorConfig.from_dict({'vehicle_accel_tau_s': 'slow'}),
     r"vehicle_accel_tau_s must be a number, got 'slow'"),
    (lambda p: SimulatorConfig(fuel_step_ratios=(1.0,)), r'need the same non-zero length'),
    (lambda p: SimulatorConfig(fuel_step_ratios=(1.0, -1.0), fuel_step_times_s=(0.0, 1.0)),
     r'fuel_step_ratios entry = -1 is outside'),
    (lambda p: SimulatorConfig(scenario='nowhere.csv'), r"scenario must be 'figure3'"),
    (lambda p: SimulatorConfig.from_dict({'altitude': 100.0}),
     r"unknown engine_simulator parameter key\(s\) \['altitude'\]"),
    (lambda p: SimulatorConfig.from_yaml(write(p, 'engine_simulator:\n  ros__parameters:\n'
                                               '    seed: 1\n    noise_sigma: 0.1\n')),
     r"unknown engine_simulator parameter key\(s\) \['noise_sigma'\]"),
    (lambda p: EngineSimulator(SimulatorConfig(mode='open_loop')),
     r"mode 'open_loop' needs a scenario with a wf_kgps column"),
    (lambda p: EngineSimulator(SimulatorConfig(duration_s=1.0)).set_fuel_command(-0.1),
     r'wf_kgps = -0.1 is outside the allowed range \[0, 0.2\]'),
    (lambda p: EngineSimulator(SimulatorConfig(duration_s=1.0)).set_mode('manual'),
     r'mode must be one of'),
    (lambda p: EngineSimulator(SimulatorConfig(duration_s=1.0)).run(-1.0),
     r'duration_s = -1 is outside'),
])
def test_bad_inputs(tmp_path, build, match):
    with pytest.raises(InputError, match=match):
        build(tmp_path)
