"""NP governor (simplified T700 ECU + HMU): limits, anti-windup, bumpless start, open loop."""

import math

from lpv_ident.engine import units as u
from lpv_ident.engine.governor import (AccelerationSchedule, build_feed_forward, FeedForward,
                                       GovernorConfig, LBMPH_PER_KGPS, NpGovernor)
from lpv_ident.engine.t700 import T700Engine
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

T2_K = 288.15
DT = 0.01
# A synthetic load schedule (corrected kW -> NGc %, Wf/Ps3), shaped like the T700 trims.
FF = FeedForward([200.0, 700.0, 1300.0], [84.0, 93.0, 99.0], [2.3, 2.7, 3.0])


def make(config=GovernorConfig(), wf_kgps=0.055, ng=93.0, ps3_kpa=1200.0):
    gov = NpGovernor(FF, config)
    gov.initialize(DT, wf_kgps, 100.0, ng, ps3_kpa, T2_K, 900.0, 700.0, 1.0, 1.0)
    return gov


def run(gov, n, np_pct=100.0, ng=93.0, ps3_kpa=1200.0, t45_k=900.0, load_kw=700.0):
    return [gov.step(DT, np_pct, ng, ps3_kpa, T2_K, t45_k, load_kw, 1.0, 1.0)
            for _ in range(n)]


def test_bumpless_initialization_and_steady_hold():
    gov = make()
    wf = run(gov, 200)
    np.testing.assert_allclose(wf, 0.055, rtol=1e-12)
    assert gov.limit == 'none'
    np.testing.assert_allclose(gov.integral, 0.0 + (0.055 * LBMPH_PER_KGPS
                                                    / (1200.0 / u.KPA_PER_PSI) - 2.7) / 0.25)


def test_acceleration_limit_and_anti_windup():
    gov = make()
    wf = run(gov, 300, np_pct=95.0)
    wfpac = AccelerationSchedule()(T2_K / u.K_PER_RANKINE, 93.0)
    np.testing.assert_allclose(wf[-1], wfpac * 1200.0 / u.KPA_PER_PSI / LBMPH_PER_KGPS,
                               rtol=1e-9)
    assert gov.limit == 'accel'
    frozen = gov.integral
    run(gov, 100, np_pct=95.0)
    assert gov.integral == frozen               # no wind-up while the limit holds
    # Error reverses: the limit releases and the integrator runs down from where it stopped.
    run(gov, 100, np_pct=100.5)
    assert gov.limit == 'none' and gov.integral < frozen


def test_deceleration_limit():
    gov = make()
    wf = run(gov, 300, np_pct=105.0)
    wfpdc = 0.05909 * 93.0 - 3.927                # Fig. C22 with Table C.1, inside [1.45, 2.10]
    np.testing.assert_allclose(wf[-1], wfpdc * 1200.0 / u.KPA_PER_PSI / LBMPH_PER_KGPS,
                               rtol=1e-9)
    assert gov.limit == 'decel'


def test_wfmax_stop():
    gov = make()
    wf = run(gov, 300, np_pct=95.0, ps3_kpa=2000.0)
    np.testing.assert_allclose(wf[-1], 785.0 / LBMPH_PER_KGPS, rtol=1e-9)
    assert gov.limit == 'wfmax'


def test_metering_valve_first_order_lag():
    cfg = GovernorConfig(np_sensor_s=0.0, ng_sensor_s=0.0, ps3_sensor_s=0.0,
                         transport_delay_s=0.0)
    gov = make(cfg)
    wfps3 = 0.055 * LBMPH_PER_KGPS / (1200.0 / u.KPA_PER_PSI)
    wf = np.array(run(gov, 20, ps3_kpa=1260.0))
    target = wfps3 * 1260.0 / u.KPA_PER_PSI / LBMPH_PER_KGPS
    t = DT * np.arange(1, 21)
    np.testing.assert_allclose(wf, target + (0.055 - target) * np.exp(-t / 0.03), rtol=1e-12)


def test_transport_delay_whole_frames():
    cfg = GovernorConfig(transport_delay_s=0.03, valve_lag_s=0.0, ps3_sensor_s=0.0)
    gov = make(cfg)
    wf = run(gov, 5, ps3_kpa=1300.0)
    np.testing.assert_allclose(wf[:3], 0.055, rtol=1e-12)
    assert wf[3] > 0.055


def test_acceleration_schedule_interpolation():
    sched = AccelerationSchedule()
    # Fig. C30 digitized knot (T2 = 519 R, PCNGHL = 93.8993 %) -> 3.6532.
    np.testing.assert_allclose(sched(519.0, 93.8993), 3.6532, rtol=1e-12)
    mid = sched(537.0, 93.8993)
    np.testing.assert_allclose(mid, 0.5 * (sched(519.0, 93.8993) + sched(555.0, 93.8993)))
    assert sched(300.0, 80.0) == sched(395.0, 80.0)          # clamped below the first curve


def test_open_loop_mode_and_handover():
    gov = make()
    gov.set_mode('open_loop')
    gov.set_fuel_command(0.061)
    assert run(gov, 3) == [0.061] * 3
    gov.set_mode('governor')
    gov.initialize(DT, 0.061, 100.0, 93.0, 1200.0, T2_K, 900.0, 700.0, 1.0, 1.0)
    np.testing.assert_allclose(run(gov, 1)[0], 0.061, rtol=1e-12)


def test_t45_limiter_reduces_fuel():
    hot, cool = make(), make()
    assert run(hot, 50, t45_k=1150.0)[-1] < run(cool, 50, t45_k=900.0)[-1]


def test_feed_forward_from_engine_trims():
    ff = build_feed_forward(T700Engine(), powers_kw=(300.0, 600.0, 900.0))
    ng, wfps3 = ff(600.0, 1.0, 1.0)
    assert 88.0 < ng < 95.0 and 2.3 < wfps3 < 3.0
    # Corrected form: the same corrected power at altitude scales NG with sqrt(theta2).
    ng_alt, wfps3_alt = ff(600.0 * 0.6 * math.sqrt(0.9), 0.9, 0.6)
    np.testing.assert_allclose([ng_alt, wfps3_alt], [ng * math.sqrt(0.9), wfps3])


@pytest.mark.parametrize('call, match', [
    (lambda: GovernorConfig(kp_ng_per_np=-1.0), r'kp_ng_per_np = -1 is outside'),
    (lambda: GovernorConfig(lag_s=float('nan')), r'lag_s must be finite'),
    (lambda: GovernorConfig(integrator_limits_pct=(5.0, 10.0)), r'integrator_limits_pct must be'),
    (lambda: GovernorConfig(wfmin_lbmph=900.0), r'wfmin_lbmph <= wfmax_lbmph'),
    (lambda: NpGovernor(FF, mode='auto'), r"governor mode must be one of \('governor', "),
    (lambda: make().set_fuel_command(-0.01), r'wf_kgps = -0.01 is outside the allowed range'),
    (lambda: NpGovernor(FF).step(DT, 100.0, 93.0, 1200.0, T2_K, 900.0, 700.0, 1.0, 1.0),
     r'initialize must be called before step'),
])
def test_bad_inputs(call, match):
    with pytest.raises(InputError, match=match):
        call()


def test_without_load_feed_forward_a_load_change_waits_for_np():
    """The load demand moves the fuel at once with feed-forward; held without it."""
    with_ff = run(make(), 50, load_kw=1000.0)
    held = make(GovernorConfig(load_feed_forward=False))
    without = run(held, 50, load_kw=1000.0)
    assert with_ff[-1] > 0.055 * 1.05                  # more demand, more fuel, np unchanged
    np.testing.assert_allclose(without, 0.055, rtol=1e-12)   # np at its reference: no change
    # ... until np sags: then the feedback path acts as with feed-forward
    assert run(held, 50, np_pct=99.0, load_kw=1000.0)[-1] > 0.055
    with pytest.raises(InputError, match='load_feed_forward must be true or false'):
        GovernorConfig(load_feed_forward=1)
