"""Unit tests of the T700 maps, quasi-steady gas path and engine state API."""

import math

from lpv_ident.engine import units as u
from lpv_ident.engine.gas_path import GasPath
from lpv_ident.engine.linearize import linearize
from lpv_ident.engine.maps import ComponentMaps, Table1D
from lpv_ident.engine.t700 import T700Engine, T700Params
from lpv_ident.engine.trim import trim_engine
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

SL = (288.15, 101.325, 101.325)
HOVER_KW = u.hp_to_kw(911.1)  # TM-100991 Table B.1


@pytest.fixture(scope='module')
def maps():
    """Return the shipped Appendix A maps."""
    return ComponentMaps()


def test_table1d_interpolates_and_extrapolates_by_policy():
    clamp = Table1D([0.0, 1.0, 3.0], [0.0, 2.0, 0.0], 'clamp', 't')
    linear = Table1D([0.0, 1.0, 3.0], [0.0, 2.0, 0.0], 'linear', 't')
    np.testing.assert_allclose([clamp(0.5), clamp(2.0), clamp(-1.0), clamp(4.0)],
                               [1.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose([linear(-1.0), linear(4.0)], [-2.0, -1.0])
    assert clamp.in_range(3.0) and not clamp.in_range(3.01)


@pytest.mark.parametrize('x, y, policy, match', [
    ([0.0, 0.0, 1.0], [1.0, 2.0, 3.0], 'clamp', 'increase strictly'),
    ([0.0], [1.0], 'clamp', '>= 2'),
    ([0.0, 1.0], [1.0, 2.0, 3.0], 'clamp', 'equal length'),
    ([0.0, 1.0], [1.0, 2.0], 'cubic', 'policy'),
])
def test_table1d_rejects_bad_tables(x, y, policy, match):
    with pytest.raises(InputError, match=match):
        Table1D(x, y, policy, 'bad')


def test_maps_reproduce_the_digitized_breakpoints(maps):
    # Figure A9 first and last points, Figure A7 knee (values of the shipped CSVs)
    np.testing.assert_allclose(maps.f9(0.30050), 0.372143)
    np.testing.assert_allclose(maps.f9(0.85012), 0.261455)
    np.testing.assert_allclose(maps.f7(0.229971), 37.5973)
    # Figure A1: the 94 % line at its surge point and in its flat (choked) run
    np.testing.assert_allclose(maps.f1(14.5933, 94.0), 7.95996, rtol=1e-6)
    np.testing.assert_allclose(maps.f1(3.0, 94.0), maps.f1(8.0, 94.0), rtol=2e-4)
    # halfway between speed lines at the choked end (beta = 0): the mean of the two lines
    mean = 0.5 * (maps.f1(0.99, 92.0) + maps.f1(0.99, 94.0))
    np.testing.assert_allclose(maps.f1(0.99, 93.0), mean, rtol=1e-9)


def test_compressor_map_past_surge_falls_but_is_floored(maps):
    w_surge = maps.f1(14.5933, 94.0)
    assert maps.f1(15.0, 94.0) < w_surge
    assert maps.f1(40.0, 94.0) == pytest.approx(0.5 * w_surge)


def test_check_range_names_the_maps_read_outside(maps):
    assert maps.check_range(10.0, 93.0, 8.0, 0.015, 0.22, 0.4, 0.39).ok
    report = maps.check_range(10.0, 103.0, 8.0, 0.03, 0.22, 0.4, 0.39)
    assert 'f1.ngc' in report.names and 'f6' in report.names


def test_missing_map_directory_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match='does not exist'):
        ComponentMaps(str(tmp_path / 'nowhere'))


@pytest.fixture(scope='module')
def hover_point(maps):
    """Return the gas-path point at the Table B.1 hover NG and fuel flow, no heat sink."""
    return GasPath(T700Params(), maps).solve(41638.0, 476.3 / 3600.0, 518.67, 14.696, 14.696)


def test_gas_path_closes_every_algebraic_equation(hover_point):
    pt, prm = hover_point, T700Params()
    assert pt.converged
    # Eq. 4 with Eq. 76: Ps3 = Kps3 * P3 and the combustor loss
    np.testing.assert_allclose(prm.kps3 * pt.p3_psia, pt.ps3_psia, rtol=1e-6)
    np.testing.assert_allclose(pt.p3_psia ** 2 - pt.p3_psia * pt.p41_psia,
                               prm.kdpb * pt.t3_r * pt.wa31_lbmps ** 2, rtol=1e-9)
    # Eq. 28 choked nozzle and Eq. 73 continuity
    theta41 = prm.kth411 * pt.t41_r + prm.kth412
    np.testing.assert_allclose(pt.w41_lbmps, prm.kwgt * pt.p41_psia / math.sqrt(theta41))
    np.testing.assert_allclose(pt.w41_lbmps, pt.wa31_lbmps + pt.wf_lbmps)
    # mass balance: compressor inlet - bleeds + fuel + returned GG cooling = PT flow
    bleed_out = pt.wa2_lbmps * (pt.b1 + pt.b2 + pt.b3 + prm.kb3)
    np.testing.assert_allclose(pt.w45_lbmps, pt.wa2_lbmps - bleed_out + pt.wf_lbmps
                               + prm.kb1 * pt.b3 * pt.wa2_lbmps, rtol=1e-12)


def test_gas_path_hand_check_against_table_b1_hover(hover_point):
    # Table B.1 hover: P41 174.28 psia, T41 2292 R, P45 37.42 psia (rtol = 0.5 %)
    np.testing.assert_allclose([hover_point.p41_psia, hover_point.t41_r,
                                hover_point.p45_psia], [174.28, 2292.0, 37.42], rtol=5e-3)


def test_warm_and_cold_start_agree(maps, hover_point):
    gp = GasPath(T700Params(), maps)
    warm = gp.solve(41900.0, 0.14, 518.67, 14.696, 14.696, None, hover_point.ps3_psia,
                    hover_point.ps3_slope, hover_point.p45_psia / hover_point.p41_psia,
                    hover_point.p45_slope)
    cold = gp.solve(41900.0, 0.14, 518.67, 14.696, 14.696)
    np.testing.assert_allclose([warm.ps3_psia, warm.p45_psia, warm.t45_r],
                               [cold.ps3_psia, cold.p45_psia, cold.t45_r], rtol=5e-6)  # ~rel_tol
    assert warm.iterations < cold.iterations


@pytest.fixture
def hover_engine():
    """Return a T700 engine trimmed in hover (Table B.1 power)."""
    eng = T700Engine()
    out = trim_engine(eng, 20900.0, HOVER_KW, *SL)
    return eng, out


@pytest.mark.parametrize('kwargs, match', [
    ({'wf_kgps': -0.01}, 'wf_kgps'),
    ({'wf_kgps': float('nan')}, 'wf_kgps'),
    ({'t2_k': 0.0}, 't2_k'),
    ({'p2_kpa': -5.0}, 'p2_kpa'),
    ({'pamb_kpa': float('inf')}, 'pamb_kpa'),
    ({'dt_s': 0.0}, 'dt_s'),
    ({'load_inertia_kgm2': -1.0}, 'load_inertia_kgm2'),
])
def test_step_rejects_bad_inputs(hover_engine, kwargs, match):
    eng, out = hover_engine
    args = {'dt_s': 0.02, 'wf_kgps': out.wf_kgps, 't2_k': 288.15, 'p2_kpa': 101.325,
            'pamb_kpa': 101.325, 'load_power_kw': HOVER_KW}
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        eng.step(**args)


@pytest.mark.parametrize('field, value, match', [
    ('kwgt', -1.0, 'kwgt'), ('hvf_btu_per_lbm', float('nan'), 'hvf_btu_per_lbm'),
    ('integrator', 'rk4', 'integrator'), ('max_iter', 1, 'max_iter'),
])
def test_params_are_validated(field, value, match):
    with pytest.raises(InputError, match=match):
        T700Params(**{field: value})


def test_trim_rejects_unattainable_load():
    with pytest.raises(InputError, match='load_power_kw'):
        trim_engine(T700Engine(), 20900.0, 5000.0, *SL)


def test_state_stays_at_trim(hover_engine):
    eng, out = hover_engine
    x0 = eng.x.copy()
    for _ in range(100):
        last = eng.step(0.02, out.wf_kgps, *SL, HOVER_KW)
    np.testing.assert_allclose(eng.x, x0, rtol=1e-6)
    assert last.converged and last.iterations <= 4
    assert eng.state_names[:2] == ('ng_rpm', 'np_rpm')


def test_fuel_step_accelerates_and_heat_sink_slows_the_t41_jump():
    results = {}
    for sink in (False, True):
        eng = T700Engine(T700Params(heat_sink=sink))
        out = trim_engine(eng, 20900.0, HOVER_KW, *SL)
        first = eng.step(0.02, 1.2 * out.wf_kgps, *SL, HOVER_KW)
        for _ in range(200):
            last = eng.step(0.02, 1.2 * out.wf_kgps, *SL, HOVER_KW)
        results[sink] = (out, first, last)
    for out, first, last in results.values():
        assert last.ng_rpm > out.ng_rpm and last.np_rpm > out.np_rpm
    # Eq. 50: the heat sink absorbs part of the instantaneous T41 rise
    jump = {s: r[1].t41_k - r[0].t41_k for s, r in results.items()}
    assert 0.3 * jump[False] < jump[True] < 0.9 * jump[False]
    # ... and both end at the same equilibrium-bound trajectory within 1 %
    np.testing.assert_allclose(results[True][2].ng_rpm, results[False][2].ng_rpm, rtol=0.01)


def test_heun_and_euler_converge_to_the_same_response(hover_engine):
    ends = []
    for integrator, dt in (('heun', 0.02), ('euler', 0.002)):
        eng = T700Engine(T700Params(integrator=integrator, max_substep_s=dt))
        out = trim_engine(eng, 20900.0, HOVER_KW, *SL)
        for _ in range(50):
            last = eng.step(0.02, 0.8 * out.wf_kgps, *SL, HOVER_KW)
        ends.append(last.ng_rpm)
    np.testing.assert_allclose(ends[0], ends[1], rtol=2e-4)


def test_load_inertia_slows_power_turbine(hover_engine):
    drops = []
    for inertia in (0.0, 50.0):
        eng = T700Engine()
        out = trim_engine(eng, 20900.0, HOVER_KW, *SL)
        for _ in range(10):
            last = eng.step(0.02, out.wf_kgps, *SL, 1.2 * HOVER_KW, inertia)
        drops.append(out.np_rpm - last.np_rpm)
    assert drops[0] > 5.0 * drops[1] > 0.0


def test_flameout_is_reported_not_nan(hover_engine):
    eng, out = hover_engine
    last = eng.step(0.02, 1e-4, *SL, HOVER_KW)
    for _ in range(20):
        last = eng.step(0.02, out.wf_kgps, *SL, HOVER_KW)
    assert last.flameout and eng.flamed_out  # latched: fuel back on does not relight
    assert last.ng_rpm < out.ng_rpm
    assert all(math.isfinite(v) for v in (last.t41_k, last.p3_kpa, last.pt_power_kw))
    eng.set_state(out.ng_rpm, out.np_rpm, out.wf_kgps, *SL)
    assert not eng.flamed_out


def test_linearization_matches_a_small_step(hover_engine):
    eng, out = hover_engine
    lm = linearize(eng, out, *SL)
    dw = 1e-3 * out.wf_kgps
    pred = lm.A @ np.zeros(len(eng.x)) + lm.B[:, 0] * dw
    res = eng.evaluate(out.wf_kgps + dw, *SL, HOVER_KW)
    np.testing.assert_allclose([res.ng_dot_rpmps, res.np_dot_rpmps], pred[:2], rtol=1e-3)
    assert np.all(lm.eigenvalues.real < 0.0)


def test_random_points_converge_with_the_warm_start_predictor():
    rng = np.random.default_rng(7)
    eng = T700Engine()
    for _ in range(200):
        theta = rng.uniform(0.85, 1.05)
        delta = rng.uniform(0.55, 1.05)
        ng = rng.uniform(0.68, 1.0) * eng.params.ng_design_rpm * math.sqrt(theta)
        wf = rng.uniform(0.015, 0.11) * delta * math.sqrt(theta)
        lag = rng.uniform(1000.0, 1500.0)
        inlet = (288.15 * theta, 101.325 * delta, 101.325 * delta)
        warm = eng.solve_point(ng, wf, *inlet, lag)  # predictor jumps between random points
        cold = eng.solve_point(ng, wf, *inlet, lag, warm=False)
        assert warm.converged and cold.converged
        np.testing.assert_allclose([warm.ps3_psia, warm.p45_psia, warm.t45_r],
                                   [cold.ps3_psia, cold.p45_psia, cold.t45_r], rtol=1e-5)


def test_fast_lookups_agree_with_the_reference_callables(maps, hover_point):
    rng = np.random.default_rng(3)
    for name, table in maps.tables.items():
        xs = rng.uniform(table.x_min - 0.2 * (table.x_max - table.x_min),
                         table.x_max + 0.2 * (table.x_max - table.x_min), 50)
        np.testing.assert_allclose([table.lookup(x) for x in xs], [table(x) for x in xs],
                                   rtol=1e-12, err_msg=name)
    # the gas path inlines the Figure A1 beta lookup: it must equal the map's own
    pt = hover_point
    np.testing.assert_allclose(pt.wa2c_lbmps, maps.f1(pt.ps3_psia / pt.p2_psia, pt.ngc_pct),
                               rtol=1e-12)
    # ... and both equal an independent numpy form of the beta-line interpolation
    f1 = maps.f1
    for ngc in (66.0, 83.5, 88.0, 97.0):
        j = int(np.searchsorted(f1.ngc, ngc)) - 1
        w = (ngc - f1.ngc[j]) / (f1.ngc[j + 1] - f1.ngc[j])
        prs = f1.pr_surge[j] + w * (f1.pr_surge[j + 1] - f1.pr_surge[j])
        for pr in rng.uniform(1.0, prs, 20):
            beta = (pr - f1.pr0) / (prs - f1.pr0)
            lo = np.interp(beta, f1.beta, f1.wa2c[j])
            hi = np.interp(beta, f1.beta, f1.wa2c[j + 1])
            np.testing.assert_allclose(f1(pr, ngc), lo + w * (hi - lo), rtol=1e-12)


def test_far_outside_the_envelope_outputs_stay_finite_and_flagged():
    rng = np.random.default_rng(11)
    eng = T700Engine()
    for _ in range(300):
        x = [rng.uniform(0.3, 1.2) * 44700.0, rng.uniform(0.5, 1.3) * 20900.0,
             rng.uniform(300.0, 2500.0)]
        p2 = rng.uniform(10.0, 150.0)
        xdot, pt = eng.derivatives(x, rng.uniform(0.0, 1.0) ** 2, rng.uniform(150.0, 400.0),
                                   p2, p2, rng.uniform(0.0, 3000.0))
        out = eng.outputs(pt, x[1], 0.0, xdot)
        values = (out.ng_pct, out.p3_kpa, out.t41_k, out.t45_k, out.pt_power_kw) + xdot
        assert all(math.isfinite(v) for v in values)
        assert out.converged or out.map_extrapolated  # trouble only where maps are exceeded


def test_realistic_envelope_always_converges():
    rng = np.random.default_rng(12)
    eng = T700Engine()
    for _ in range(500):
        theta, delta = rng.uniform(0.75, 1.1), rng.uniform(0.4, 1.05)
        ng = rng.uniform(0.6, 1.05) * 44700.0 * math.sqrt(theta)
        wf = rng.uniform(0.0, 0.14) * delta * math.sqrt(theta)
        _, pt = eng.derivatives([ng, 20900.0, rng.uniform(900.0, 1600.0)], wf,
                                288.15 * theta, 101.325 * delta, 101.325 * delta, 500.0)
        assert pt.converged
