"""ISA troposphere and inlet ram recovery against the published table values."""

import math

from lpv_ident.engine.atmosphere import Atmosphere, inlet, isa
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest


EARTH_RADIUS_M = 6356766.0  # US Standard Atmosphere 1976, r0 for geopotential altitude


@pytest.mark.parametrize('geometric_m, t_k, p_kpa, rho', [
    # US Standard Atmosphere 1976 table values at GEOMETRIC altitude z.
    (0.0, 288.150, 101.325, 1.2250),
    (1000.0, 281.651, 89.876, 1.1117),
    (3000.0, 268.659, 70.121, 0.90925),
    (4000.0, 262.166, 61.660, 0.81935),
])
def test_isa_table_values(geometric_m, t_k, p_kpa, rho):
    # The model takes geopotential altitude H = r0 z / (r0 + z).
    amb = isa(EARTH_RADIUS_M * geometric_m / (EARTH_RADIUS_M + geometric_m))
    np.testing.assert_allclose(amb.t_amb_k, t_k, atol=1e-3)
    np.testing.assert_allclose(amb.p_amb_kpa, p_kpa, rtol=5e-5)
    np.testing.assert_allclose(amb.rho_kgpm3, rho, rtol=1e-4)


def test_tropopause_values():
    # Base of the 11 km layer (geopotential) of both standards.
    amb = isa(11000.0)
    np.testing.assert_allclose(amb.t_amb_k, 216.65, atol=1e-9)
    np.testing.assert_allclose(amb.p_amb_kpa, 22.632, rtol=5e-5)
    np.testing.assert_allclose(amb.rho_kgpm3, 0.36392, rtol=1e-4)


def test_isa_at_4000_m_geopotential():
    amb = isa(4000.0)
    np.testing.assert_allclose(amb.t_amb_k, 262.15, atol=1e-9)
    np.testing.assert_allclose(amb.p_amb_kpa, 61.640, rtol=5e-5)


def test_sea_level_speed_of_sound():
    np.testing.assert_allclose(isa(0.0).speed_of_sound_mps, 340.294, rtol=1e-5)


def test_temperature_offset_keeps_pressure_and_lowers_density():
    std = isa(2000.0)
    hot = isa(2000.0, delta_t_k=20.0)
    np.testing.assert_allclose(hot.t_amb_k, std.t_amb_k + 20.0)
    np.testing.assert_allclose(hot.p_amb_kpa, std.p_amb_kpa)
    np.testing.assert_allclose(hot.rho_kgpm3, std.rho_kgpm3 * std.t_amb_k / hot.t_amb_k)


def test_hover_inlet_equals_ambient_and_report_reference():
    state = Atmosphere().state(0.0, 0.0)
    # TM-100991 Table B.1: P2 = 14.696 psia, T2 = 518.67 R at sea-level hover.
    np.testing.assert_allclose(state.p2_kpa, 14.696 * 6.894757, rtol=1e-4)
    np.testing.assert_allclose(state.t2_k, 518.67 / 1.8, rtol=1e-9)
    np.testing.assert_allclose([state.theta2, state.delta2], [1.0, 1.0])


def test_ram_recovery_at_30_mps():
    amb = isa(0.0)
    state = inlet(amb, 30.0)
    mach = 30.0 / amb.speed_of_sound_mps
    np.testing.assert_allclose(state.mach, mach)
    # Total temperature rise = v^2 / (2 cp), cp = g R / (g - 1).
    cp = 1.4 * 287.05287 / 0.4
    np.testing.assert_allclose(state.t2_k - amb.t_amb_k, 30.0 ** 2 / (2.0 * cp), rtol=1e-3)
    # Low-speed limit: total minus static pressure = dynamic pressure 0.5 rho v^2.
    q_kpa = 0.5 * amb.rho_kgpm3 * 30.0 ** 2 / 1e3
    np.testing.assert_allclose(state.p2_kpa - amb.p_amb_kpa, q_kpa, rtol=3e-3)
    lossy = inlet(amb, 30.0, recovery=0.98)
    np.testing.assert_allclose(lossy.p2_kpa, 0.98 * state.p2_kpa)
    np.testing.assert_allclose(lossy.delta2, lossy.p2_kpa / 101.325)
    assert math.isclose(lossy.theta2, state.t2_k / 288.15)


@pytest.mark.parametrize('call, match', [
    (lambda: isa(-1.0), r'altitude_m = -1 is outside the allowed range \[0, 11000\]'),
    (lambda: isa(11000.5), r'altitude_m = 11000.5 is outside'),
    (lambda: isa(float('nan')), r'altitude_m must be finite'),
    (lambda: isa('high'), r'altitude_m must be a number'),
    (lambda: isa(0.0, delta_t_k=80.0), r'delta_t_k = 80 is outside the allowed range'),
    (lambda: inlet(isa(0.0), -0.1), r'speed_mps = -0.1 is outside the allowed range \[0, 100\]'),
    (lambda: inlet(isa(0.0), 120.0), r'speed_mps = 120 is outside'),
    (lambda: inlet(isa(0.0), float('inf')), r'speed_mps must be finite'),
    (lambda: Atmosphere(recovery=1.2), r'recovery = 1.2 is outside the allowed range'),
])
def test_bad_inputs(call, match):
    with pytest.raises(InputError, match=match):
        call()
