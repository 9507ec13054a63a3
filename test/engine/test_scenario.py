"""Flight/fuel profiles (Figure 3, fuel steps, CSV/YAML), the vehicle response and bad inputs."""

import math

from lpv_ident.engine.scenario import Scenario, VehicleResponse
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest


def test_figure3_profile():
    sc = Scenario.figure3(altitude_m=4000.0)
    assert (sc.start_s, sc.end_s) == (0.0, 180.0)
    t = np.array([0.0, 25.0, 50.0, 80.0, 110.0, 145.0, 180.0, 200.0])
    speeds = [sc.at(x).speed_mps for x in t]
    np.testing.assert_allclose(speeds, [0.0, 15.0, 30.0, 30.0, 30.0, 15.0, 0.0, 0.0])
    np.testing.assert_allclose([sc.at(x).accel_mps2 for x in (10.0, 60.0, 150.0, 190.0)],
                               [0.6, 0.0, -30.0 / 70.0, 0.0])
    assert all(sc.at(x).altitude_m == 4000.0 and sc.at(x).climb_mps == 0.0 for x in t)
    assert sc.at(10.0).wf_kgps is None and not sc.has_fuel


def test_fuel_steps_are_held():
    sc = Scenario.fuel_steps([0.05, 0.06, 0.055], [0.0, 2.0, 6.0], 10.0, altitude_m=1000.0)
    assert sc.has_fuel and sc.end_s == 10.0
    wf = [sc.at(x).wf_kgps for x in (0.0, 1.99, 2.0, 5.0, 6.0, 9.0, 10.0, 12.0)]
    np.testing.assert_allclose(wf, [0.05, 0.05, 0.06, 0.06, 0.055, 0.055, 0.055, 0.055])


def test_csv_and_yaml_round_trip(tmp_path):
    csv_file = tmp_path / 'climb.csv'
    csv_file.write_text('# a climbing acceleration\n'
                        'time_s,speed_mps,altitude_m,wf_kgps\n'
                        '0,0,0,0.05\n10,20,100,0.07\n20,20,100,0.07\n')
    sc = Scenario.from_file(csv_file)
    point = sc.at(5.0)
    np.testing.assert_allclose([point.speed_mps, point.altitude_m, point.accel_mps2,
                                point.climb_mps, point.wf_kgps], [10.0, 50.0, 2.0, 10.0, 0.06])
    yaml_file = tmp_path / 'steps.yaml'
    yaml_file.write_text('time_s: [0, 1, 3]\nspeed_mps: [0, 0, 0]\naltitude_m: [500, 500, 500]\n'
                         'wf_kgps: [0.05, 0.07, 0.07]\nwf_hold: true\n')
    sc = Scenario.from_file(yaml_file)
    assert sc.wf_hold and sc.at(0.5).wf_kgps == 0.05 and sc.at(1.0).wf_kgps == 0.07


def fly(scenario, tau_s, period_s, end_s):
    """Return times and (speed, altitude, accel, climb) rows of a VehicleResponse run."""
    vehicle = VehicleResponse(scenario, tau_s)
    rows = [vehicle.point]
    n = int(round((end_s - scenario.start_s) / period_s))
    rows += [vehicle.advance(scenario.at(scenario.start_s + k * period_s))
             for k in range(1, n + 1)]
    table = np.array([[r.t_s, r.speed_mps, r.altitude_m, r.accel_mps2, r.climb_mps] for r in rows])
    return table[:, 0], table[:, 1:]


def test_vehicle_response_is_exact_for_an_acceleration_step():
    # From hover, commanded 0.6 m/s^2 from t = 0: with p = 2 / tau,
    # a = u (1 - (1 + p t) e^-pt),  v = u (t - (2 - (2 + p t) e^-pt) / p).
    tau, u = 1.25, 0.6
    sc = Scenario([0.0, 40.0], [0.0, 40.0 * u], [100.0, 100.0])
    pole = 2.0 / tau
    for period in (0.02, 0.25):
        t, flown = fly(sc, tau, period, 10.0)
        decay = np.exp(-pole * t)
        np.testing.assert_allclose(flown[:, 2], u * (1.0 - (1.0 + pole * t) * decay),
                                   rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(flown[:, 0], u * (t - (2.0 - (2.0 + pole * t) * decay)
                                                     / pole), rtol=1e-11, atol=1e-13)
        assert np.all(flown[:, 1] == 100.0) and np.all(flown[:, 3] == 0.0)


def test_vehicle_response_rounds_the_figure3_corners():
    tau = 1.25
    sc = Scenario.figure3(altitude_m=1000.0)
    t, flown = fly(sc, tau, 0.02, 200.0)
    speed, accel = flown[:, 0], flown[:, 2]
    command = np.array([sc.at(x).speed_mps for x in t])
    # Critically damped: no overshoot, the speed stays within the commanded 0-30 m/s
    # (up to rounding).
    assert speed.min() == 0.0 and speed.max() <= 30.0 + 1e-9
    # On a ramp the speed lags by tau x slope (0.75 m/s at 0.6 m/s^2, 0.536 m/s braking).
    np.testing.assert_allclose(command[t == 40.0] - speed[t == 40.0], tau * 0.6, rtol=1e-9)
    # (the lag states snap to the command below 1e-9 m/s^2: speed within ~1e-9 m/s)
    np.testing.assert_allclose(speed[t == 170.0] - command[t == 170.0], tau * 30.0 / 70.0,
                               rtol=1e-8)
    np.testing.assert_allclose(np.abs(command - speed).max(), tau * 0.6, rtol=1e-6)
    # Continuous acceleration: per sample at most the peak jerk u p / e times the period.
    jerk_bound = 0.6 * (2.0 / tau) / math.e * 0.02
    assert np.abs(np.diff(accel)).max() <= jerk_bound * (1.0 + 1e-6)
    assert np.abs(np.diff(accel)).max() > 0.9 * jerk_bound
    # Settled on the hold and after the end: exactly steady again.
    hold = (t >= 90.0) & (t <= 110.0)
    assert np.all(accel[hold] == 0.0)
    np.testing.assert_allclose(speed[hold], 30.0, atol=1e-8)
    np.testing.assert_allclose(speed[-1], 0.0, atol=1e-8)
    assert np.all(flown[:, 1] == 1000.0) and np.all(flown[:, 3] == 0.0)


def test_vehicle_response_lags_the_climb_rate_too():
    tau = 1.0
    sc = Scenario([0.0, 10.0, 40.0], [20.0, 20.0, 20.0], [500.0, 500.0, 650.0])
    t, flown = fly(sc, tau, 0.02, 60.0)
    altitude, climb = flown[:, 1], flown[:, 3]
    assert np.all(flown[:, 0] == 20.0) and np.all(flown[:, 2] == 0.0)
    np.testing.assert_allclose(climb[t == 30.0], 5.0, rtol=1e-9)
    np.testing.assert_allclose(altitude[t == 30.0], 500.0 + 5.0 * (20.0 - tau), rtol=1e-12)
    assert 500.0 <= altitude.min() and altitude.max() <= 650.0
    np.testing.assert_allclose(altitude[-1], 650.0, atol=1e-6)
    assert np.abs(np.diff(climb)).max() < 5.0 * 2.0 / tau / math.e * 0.02 * (1.0 + 1e-6)


def bad_file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize('build, match', [
    (lambda p: Scenario([0.0], [0.0], [0.0]), r'time_s needs at least 2 knots'),
    (lambda p: Scenario([0.0, 0.0], [0.0, 1.0], [0.0, 0.0]), r'increase strictly'),
    (lambda p: Scenario([-1.0, 1.0], [0.0, 1.0], [0.0, 0.0]), r'start at >= 0'),
    (lambda p: Scenario([0.0, 1.0], [0.0, 130.0], [0.0, 0.0]),
     r'speed_mps\[1\] = 130 is outside the allowed range \[0, 100\]'),
    (lambda p: Scenario([0.0, 1.0], [0.0, 1.0], [0.0, 12000.0]),
     r'altitude_m\[1\] = 12000 is outside the allowed range \[0, 11000\]'),
    (lambda p: Scenario([0.0, 1.0], [0.0, 1.0], [0.0, -5.0]), r'altitude_m\[1\] = -5'),
    (lambda p: Scenario([0.0, 1.0], [0.0, 1.0], [0.0, 0.0], [0.05, -0.01]),
     r'wf_kgps\[1\] = -0.01 is outside the allowed range \[0, 0.2\]'),
    (lambda p: Scenario([0.0, 1.0], [0.0, float('nan')], [0.0, 0.0]), r'speed_mps must be finite'),
    (lambda p: Scenario([0.0, 1.0], [0.0, 1.0, 2.0], [0.0, 0.0]), r'speed_mps must have shape'),
    (lambda p: Scenario.figure3(altitude_m=-10.0), r'altitude_m = -10 is outside'),
    (lambda p: Scenario.fuel_steps([0.05, 0.06], [1.0, 2.0], 5.0), r'step_times_s\[0\] must be 0'),
    (lambda p: Scenario.fuel_steps([0.05], [0.0], 0.0), r'duration_s = 0 is outside'),
    (lambda p: Scenario.figure3().at(-1.0), r't_s = -1 is outside'),
    (lambda p: Scenario.from_file(p / 'none.csv'), r'scenario file not found'),
    (lambda p: Scenario.from_file(bad_file(p, 'a.txt', 'x')), r'must be \.csv, \.yaml or \.yml'),
    (lambda p: Scenario.from_file(bad_file(p, 'b.csv', 'time_s,speed_mps,altitude_m,mach\n'
                                           '0,0,0,0\n1,0,0,0\n')),
     r"unknown scenario column \(b.csv\) key\(s\) \['mach'\]"),
    (lambda p: Scenario.from_file(bad_file(p, 'c.yaml', 'time_s: [0, 1]\nspeed_mps: [0, 1]\n'
                                           'altitude_m: [0, 0]\nspeed_kt: [0, 2]\n')),
     r"unknown scenario \(c.yaml\) key\(s\) \['speed_kt'\]"),
    (lambda p: Scenario.from_file(bad_file(p, 'd.yaml', 'time_s: [0, 1]\nspeed_mps: [0, 1]\n')),
     r"missing scenario key\(s\) \['altitude_m'\]"),
    (lambda p: Scenario.from_file(bad_file(p, 'e.csv',
                                           'time_s,speed_mps,altitude_m\n0,0,0\n1,x,0\n')),
     r"column 'speed_mps' has a missing or non-numeric entry"),
    (lambda p: Scenario.from_file(bad_file(p, 'f.yaml', '- 1\n- 2\n')), r'expected a mapping'),
    (lambda p: VehicleResponse(Scenario.figure3(), -1.0),
     r'vehicle_accel_tau_s = -1 is outside the allowed range \(0, 30\]'),
    (lambda p: VehicleResponse(Scenario.figure3(), 0.0), r'vehicle_accel_tau_s = 0 is outside'),
    (lambda p: VehicleResponse(Scenario.figure3(), float('nan')),
     r'vehicle_accel_tau_s must be finite'),
    (lambda p: VehicleResponse(Scenario.figure3(), 1.0).advance(Scenario.figure3().at(0.0)),
     r'VehicleResponse.advance needs a later time than 0 s'),
])
def test_bad_inputs(tmp_path, build, match):
    with pytest.raises(InputError, match=match):
        build(tmp_path)
