"""Rotor power required: closed forms, the report's Table B.1 trims, shape and sensitivities."""

import math

from lpv_ident.engine.atmosphere import isa
from lpv_ident.engine.rotor_load import glauert_inflow, RotorLoad, RotorParameters
from lpv_ident.engine.t700 import T700Engine, T700Params
from lpv_ident.engine.trim import trim_engine
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

LBM_KG = 0.45359237
HP_KW = 0.745699872
FTLBF_NM = 1.3558179
REPORT_MASS_KG = 16825.0 * LBM_KG      # TM-100991 Table B.1 aircraft weight
KT_MPS = 0.514444


def test_hover_matches_momentum_theory_plus_profile_closed_form():
    params = RotorParameters()
    load = RotorLoad(params)
    rho = 1.225
    out = load.power(0.0, rho)
    weight = params.gross_mass_kg * 9.80665
    area = math.pi * params.radius_m ** 2
    v_h = math.sqrt(weight / (2.0 * rho * area))
    sigma = params.n_blades * params.chord_m / (math.pi * params.radius_m)
    tip = params.rotor_rpm_100 * math.pi / 30.0 * params.radius_m
    np.testing.assert_allclose(out.induced_kw, params.kappa * weight * v_h / 1e3, rtol=1e-10)
    np.testing.assert_allclose(out.profile_kw, sigma * params.cd0 / 8.0 * rho * area * tip ** 3
                               / 1e3, rtol=1e-12)
    assert out.parasite_kw == 0.0
    np.testing.assert_allclose(out.per_engine_kw * 2, out.total_kw)


def test_glauert_inflow_limits():
    c_t = 0.006
    np.testing.assert_allclose(glauert_inflow(0.0, c_t, 0.0), math.sqrt(c_t / 2.0), rtol=1e-12)
    # High-speed limit: lambda_i -> C_T / (2 mu).
    np.testing.assert_allclose(glauert_inflow(0.4, c_t, 0.0), c_t / 0.8, rtol=2e-3)
    lam = glauert_inflow(0.15, c_t, 0.01)
    np.testing.assert_allclose(lam - 0.01, c_t / (2.0 * math.hypot(0.15, lam)), rtol=1e-12)


@pytest.mark.parametrize('speed_kt, climb_fpm, hp_per_engine, hub_torque_ftlb, rtol', [
    # TM-100991 Table B.1 (pdf p.67): hover, 80 kt level, 80 kt 1000 ft/min descent.
    (0.0, 0.0, 911.1, 32865.0, 0.011),
    (80.0, 0.0, 552.6, 20747.0, 0.011),
    (80.0, -1000.0, 302.6, 10792.0, 0.06),
])
def test_report_trim_powers(speed_kt, climb_fpm, hp_per_engine, hub_torque_ftlb, rtol):
    load = RotorLoad(RotorParameters(gross_mass_kg=REPORT_MASS_KG))
    out = load.power(speed_kt * KT_MPS, isa(0.0).rho_kgpm3, 20895.0 / 209.0,
                     climb_mps=climb_fpm * 0.3048 / 60.0)
    np.testing.assert_allclose(out.per_engine_kw, hp_per_engine * HP_KW, rtol=rtol)
    omega = 20895.0 / load.gear_ratio * math.pi / 30.0
    np.testing.assert_allclose(out.main_rotor_kw, hub_torque_ftlb * FTLBF_NM * omega / 1e3,
                               rtol=rtol)


@pytest.mark.parametrize('mass_kg, low, high', [
    (REPORT_MASS_KG, 30.0, 40.0),      # 16,825 lb: minimum near 32.5 m/s
    (6500.0, 28.0, 40.0),              # default mass: near 30 m/s
])
def test_power_bucket_minimum(mass_kg, low, high):
    load = RotorLoad(RotorParameters(gross_mass_kg=mass_kg))
    speeds = np.arange(0.0, 70.0, 0.25)
    power = np.array([load.power(v, 1.225).total_kw for v in speeds])
    v_min = speeds[np.argmin(power)]
    assert low <= v_min <= high, v_min
    assert power[0] > 1.4 * power.min()          # hover well above the bucket
    assert power[-1] > power.min()               # parasite power rises again
    assert np.all(np.diff(power[speeds <= 25.0]) < 0.0)


def test_density_effect_hover_and_cruise():
    load = RotorLoad()
    sl, high = isa(0.0).rho_kgpm3, isa(4000.0).rho_kgpm3
    hover_sl, hover_hi = load.power(0.0, sl), load.power(0.0, high)
    # Induced power ~ rho^-1/2, profile power ~ rho at constant thrust and tip speed.
    np.testing.assert_allclose(hover_hi.induced_kw / hover_sl.induced_kw, math.sqrt(sl / high))
    np.testing.assert_allclose(hover_hi.profile_kw / hover_sl.profile_kw, high / sl)
    assert hover_hi.total_kw > hover_sl.total_kw
    fast_sl, fast_hi = load.power(60.0, sl), load.power(60.0, high)
    assert fast_hi.parasite_kw < fast_sl.parasite_kw


def test_rotor_speed_response():
    load = RotorLoad()
    load.set_flight(30.0, 1.0)
    p100 = load.shaft_power_kw(100.0)
    np.testing.assert_allclose(p100, load.power(30.0, 1.0).per_engine_kw)
    acc = load.params.accessory_kw / 2.0
    np.testing.assert_allclose(load.shaft_power_kw(102.0) - acc, (p100 - acc) * 1.02 ** 3)
    thrust_trim = RotorLoad(RotorParameters(omega_response='constant_thrust'))
    thrust_trim.set_flight(0.0, 1.225)
    high = thrust_trim.power(0.0, 1.225, 103.0)
    base = thrust_trim.power(0.0, 1.225, 100.0)
    np.testing.assert_allclose(high.profile_kw / base.profile_kw, 1.03 ** 3)
    np.testing.assert_allclose(high.induced_kw, base.induced_kw, rtol=1e-12)
    np.testing.assert_allclose(thrust_trim.shaft_power_kw(103.0), high.per_engine_kw)


def test_acceleration_and_climb_add_kinematic_power():
    load = RotorLoad()
    steady = load.power(20.0, 1.225)
    accel = load.power(20.0, 1.225, accel_mps2=0.6)
    np.testing.assert_allclose(accel.kinematic_kw, load.params.gross_mass_kg * 0.6 * 20.0 / 1e3)
    assert accel.total_kw > steady.total_kw + accel.kinematic_kw   # plus losses, tail rotor


def test_reflected_inertia():
    params = RotorParameters()
    load = RotorLoad(params, n_engines=2)
    ratio = 20900.0 / params.rotor_rpm_100
    expected = (params.rotor_inertia_kgm2 + params.tail_inertia_kgm2
                * (params.tail_rpm_100 / params.rotor_rpm_100) ** 2) / ratio ** 2
    np.testing.assert_allclose(load.inertia_pt_kgm2, expected)
    np.testing.assert_allclose(load.inertia_per_engine_kgm2, expected / 2.0)
    np.testing.assert_allclose(load.gear_ratio, 81.0, rtol=1e-3)


@pytest.mark.parametrize('call, match', [
    (lambda: RotorParameters(gross_mass_kg=-5.0), r'gross_mass_kg = -5 is outside'),
    (lambda: RotorParameters(cd0=float('nan')), r'cd0 must be finite'),
    (lambda: RotorParameters(omega_response='magic'), r'omega_response must be one of'),
    (lambda: RotorLoad(n_engines=0), r'n_engines = 0 is outside the allowed range \[1, 4\]'),
    (lambda: RotorLoad().power(-1.0, 1.2), r'speed_mps = -1 is outside'),
    (lambda: RotorLoad().power(10.0, 0.0), r'rho_kgpm3 = 0 is outside'),
    (lambda: RotorLoad().power(10.0, 1.2, np_pct=float('nan')), r'np_pct must be finite'),
    (lambda: RotorLoad().shaft_power_kw(100.0), r'set_flight must be called'),
    (lambda: RotorLoad().set_flight(120.0, 1.2), r'speed_mps = 120 is outside'),
    (lambda: RotorLoad().set_flight(10.0, 1.2, float('nan')), r'accel_mps2 must be finite'),
    (lambda: RotorLoad().set_flight(10.0, 1.2, 0.0, 20.0), r'climb_mps = 20 is outside'),
    (lambda: RotorLoad().set_flight('fast', 1.2), r"speed_mps must be a number, got 'fast'"),
    (lambda: RotorLoad().set_flight(10.0, np.ones(2)), r'rho_kgpm3 must be a number'),
])
def test_bad_inputs(call, match):
    with pytest.raises(InputError, match=match):
        call()


@pytest.mark.parametrize('speed_kt, climb_fpm, a21, a22, tol22', [
    # TM-100991 Appendix B 2-DOF models (Figs. B1, B3, B5): A(NP,NG), A(NP,NP).
    (0.0, 0.0, 0.3865, -0.5650, 0.10),
    (80.0, 0.0, 0.3128, -0.4461, 0.12),
    (80.0, -1000.0, 0.3615, -0.3567, 0.30),
])
def test_np_row_against_report_linear_models(speed_kt, climb_fpm, a21, a22, tol22):
    engine = T700Engine(T700Params(heat_sink=False))
    load = RotorLoad(RotorParameters(gross_mass_kg=REPORT_MASS_KG))
    load.set_flight(speed_kt * KT_MPS, 1.225, climb_mps=climb_fpm * 0.3048 / 60.0)
    trim = trim_engine(engine, 20900.0, load.shaft_power_kw(100.0), 288.15, 101.325, 101.325)
    ng0, np0 = engine.x[0], engine.x[1]

    def np_dot(ng, np_rpm):
        power = load.shaft_power_kw(100.0 * np_rpm / 20900.0)
        xdot, _ = engine.derivatives([ng, np_rpm], trim.wf_kgps, 288.15, 101.325, 101.325,
                                     power, load.inertia_per_engine_kgm2)
        return xdot[1]

    h = 0.02   # the report's +-2 % central differences (pdf p.27)
    d21 = (np_dot(ng0 * (1 + h), np0) - np_dot(ng0 * (1 - h), np0)) / (2 * h * ng0)
    d22 = (np_dot(ng0, np0 * (1 + h)) - np_dot(ng0, np0 * (1 - h))) / (2 * h * np0)
    np.testing.assert_allclose(d21, a21, rtol=0.07)
    np.testing.assert_allclose(d22, a22, rtol=tol22)
