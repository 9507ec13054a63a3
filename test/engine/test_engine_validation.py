"""
T700 engine model against the numbers of NASA TM-100991 (Ballin 1988) itself.

Table B.1 trims (pdf p.67), Table 1 eigenvalues (pdf p.31), Figures 6-8 steady sweeps
(pdf p.40-42) and Figures 9-10 fuel steps (pdf p.45-46). Reference traces: test/engine/data/t700/
(see its README). Measured figures are printed (``pytest -s``) and tabulated in
docs/engine_validation.md.
"""

import math
import os

from lpv_ident.engine import units as u
from lpv_ident.engine.linearize import linearize
from lpv_ident.engine.maps import read_csv_table
from lpv_ident.engine.t700 import T700Engine, T700Params
from lpv_ident.engine.trim import gg_balance_speed, trim_engine
import numpy as np
import pytest

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 't700')
# Table B.1: P2 = 14.696 psia, T2 = 518.67 R (sea-level standard day), Ps9 = P2 (Eq. 37)
SEA_LEVEL = (288.15, 101.325, 101.325)

# Table B.1 (pdf p.67). 'P,3' of the OCR is the STATIC Ps3: with Kps3 = 0.956 and the
# combustor loss of Eq. 76 it is the value consistent with P41 (P3 = 184.4 > P41 = 174.28 at
# hover), and Figure 8 plots the same quantity. Power per engine is the shaft power.
TABLE_B1 = {
    'hover': {'shp': 911.1, 'np_rpm': 20895.0, 'ng_rpm': 41638.0, 'wf_pph': 476.3,
              'ps3_psia': 176.34, 't45_r': 1632.0},
    'level_80kt': {'shp': 552.6, 'np_rpm': 20895.0, 'ng_rpm': 39768.0, 'wf_pph': 349.3,
                   'ps3_psia': 142.13, 't45_r': 1501.0},
    'descent_80kt': {'shp': 302.6, 'np_rpm': 20895.0, 'ng_rpm': 38072.0, 'wf_pph': 267.7,
                     'ps3_psia': 114.27, 't45_r': 1424.0},
}
# Table 1 (pdf p.31), NG mode of the '2-DOF model' column: the model extracted from the
# reduced-order (quasi-steady volume) nonlinear simulation without heat sink, i.e. the same
# formulation as ours with heat_sink=False. Cross-checked with the A(NG, NG) of Figures B1, B3,
# B5: -2.693, -2.233, -1.816.
TABLE_1_NG = {'hover': -2.69, 'level_80kt': -2.23, 'descent_80kt': -1.82}

PANELS = ('pcng', 'ps3', 't41', 't45', 'torq45')


def load_trace(name):
    """Return a digitized trace (t, value) as an array, cut at a re-acquisition gap > 0.3 s."""
    _, rows = read_csv_table(os.path.join(DATA, name))
    arr = np.array(rows)
    gaps = np.where(np.diff(arr[:, 0]) > 0.3)[0]  # the files' 'defect' samples (headers)
    if gaps.size:
        arr = arr[:gaps[0] + 1]
    return arr


def time_tolerance_s(name):
    """Return the file's own stated time-axis error ('worst interior major tick off by')."""
    with open(os.path.join(DATA, name), encoding='utf-8') as handle:
        for line in handle:
            if 'worst interior major tick off by' in line:
                return float(line.split('off by')[1].split()[0])
    return 0.0


@pytest.fixture(scope='module')
def engine():
    """Return a default T700 model (heat sink on; it does not change a trim)."""
    return T700Engine()


@pytest.fixture(scope='module')
def trims(engine):
    """Return {condition: (outputs, shaft hp at the report's Wf)} for the Table B.1 trims."""
    result = {}
    for name, ref in TABLE_B1.items():
        out = trim_engine(engine, ref['np_rpm'], u.hp_to_kw(ref['shp']), *SEA_LEVEL)
        # shaft power is imposed by the trim; check it independently at the report's fuel flow
        wf = u.lbmph_to_kgps(ref['wf_pph'])
        ng = gg_balance_speed(engine, wf, *SEA_LEVEL)
        pt = engine.solve_point(ng, wf, *SEA_LEVEL)
        result[name] = (out, pt.pt_power_ftlbfps / u.FTLBF_PER_S_PER_HP)
    return result


def table_b1_errors(trims):
    """Return {(condition, quantity): relative error in %}."""
    errs = {}
    for name, ref in TABLE_B1.items():
        out, shp = trims[name]
        model = {'ng_rpm': out.ng_rpm, 'wf_pph': u.kgps_to_lbmph(out.wf_kgps),
                 'ps3_psia': out.ps3_kpa / u.KPA_PER_PSI, 't45_r': out.t45_k / u.K_PER_RANKINE,
                 'shp': shp}
        for key, value in model.items():
            errs[(name, key)] = 100.0 * (value / ref[key] - 1.0)
    return errs


def test_table_b1_each_within_1p5_percent(trims):
    errs = table_b1_errors(trims)
    for key, err in sorted(errs.items()):
        print(f'Table B.1 {key[0]:13s} {key[1]:9s} {err:+.3f} %')
    worst = max(errs, key=lambda k: abs(errs[k]))
    assert abs(errs[worst]) <= 1.5, (worst, errs[worst])


def test_table_b1_rms_at_most_0p5_percent(trims):
    errs = np.array(list(table_b1_errors(trims).values()))
    rms = math.sqrt(float(np.mean(errs ** 2)))
    print(f'Table B.1 rms over 15 values: {rms:.3f} %')
    assert rms <= 0.5


def test_trim_closes_energy_balance(engine, trims):
    for name, (out, _shp) in trims.items():
        np.testing.assert_allclose(out.gg_power_kw, out.compressor_power_kw, rtol=1e-6)
        np.testing.assert_allclose(out.pt_power_kw, u.hp_to_kw(TABLE_B1[name]['shp']),
                                   rtol=1e-6)
        assert out.converged and not out.flameout and out.map_extrapolated == ()
        assert abs(out.ng_dot_rpmps) < 1e-3 and abs(out.np_dot_rpmps) < 1e-3


def sweep_deviation(engine, fig):
    """Return the relative deviations (%) from the Figure 6/7/8 real-time-model points."""
    _, rows = read_csv_table(os.path.join(DATA, f'{fig}_realtime.csv'))
    devs = []
    for x, y_ref in rows:
        if fig == 'fig08':  # Ps3 (psia) vs NG (%)
            ng = x / 100.0 * engine.params.ng_design_rpm
            wf = engine.balance_fuel(ng, *SEA_LEVEL)
            y = engine.solve_point(ng, wf, *SEA_LEVEL).ps3_psia
        else:  # NG (%) or shaft hp vs Wf (lb/hr); NP = 100 %
            wf = u.lbmph_to_kgps(x)
            ng = gg_balance_speed(engine, wf, *SEA_LEVEL)
            if fig == 'fig06':
                y = 100.0 * ng / engine.params.ng_design_rpm
            else:
                y = engine.solve_point(ng, wf, *SEA_LEVEL).pt_power_ftlbfps / 550.0
        devs.append(100.0 * (y / y_ref - 1.0))
    return np.array(devs)


@pytest.mark.parametrize('fig', ['fig06', 'fig07', 'fig08'])
def test_steady_sweeps_rms_at_most_1_percent(engine, fig):
    devs = sweep_deviation(engine, fig)
    rms = math.sqrt(float(np.mean(devs ** 2)))
    print(f'{fig}: rms {rms:.3f} %, max |dev| {np.abs(devs).max():.3f} % over {devs.size} pts')
    assert rms <= 1.0


@pytest.fixture(scope='module')
def linear_models():
    """Return {condition: LinearModel} of the 2-state (no heat sink) model at the trims."""
    eng = T700Engine(T700Params(heat_sink=False))
    models = {}
    for name, ref in TABLE_B1.items():
        out = trim_engine(eng, ref['np_rpm'], u.hp_to_kw(ref['shp']), *SEA_LEVEL)
        models[name] = linearize(eng, out, *SEA_LEVEL)
    return models


@pytest.mark.parametrize('name', list(TABLE_1_NG))
def test_table_1_gas_generator_eigenvalue_within_10_percent(linear_models, name):
    lm = linear_models[name]
    # A(NG, NP) = 0 as in the report (the PT flow map does not depend on NP): the NG mode is
    # A(NG, NG) itself
    assert abs(lm.A[0, 1]) < 1e-9
    lam = lm.A[0, 0]
    err = 100.0 * (lam / TABLE_1_NG[name] - 1.0)
    print(f'Table 1 {name}: NG eigenvalue {lam:.3f} 1/s vs {TABLE_1_NG[name]} ({err:+.1f} %)')
    assert abs(err) <= 10.0


def test_ng_time_constant_falls_with_power(linear_models):
    tau = [-1.0 / linear_models[n].A[0, 0] for n in ('descent_80kt', 'level_80kt', 'hover')]
    assert tau[0] > tau[1] > tau[2]


def _corrected_point(eng, ngc_frac, t2_k, p2_kpa):
    """Return (PT power ft*lbf/s, Wf kg/s) of the equilibrium at a corrected speed."""
    ng = ngc_frac * eng.params.ng_design_rpm * math.sqrt(t2_k / 288.15)
    wf = eng.balance_fuel(ng, t2_k, p2_kpa, p2_kpa)
    return eng.solve_point(ng, wf, t2_k, p2_kpa, p2_kpa).pt_power_ftlbfps, wf


def test_altitude_reduces_available_power_as_corrected_parameters_predict():
    eng = T700Engine(T700Params(heat_sink=False))
    t_sl, p_sl = 288.15, 101.325
    t_alt, p_alt = 262.15, 61.64  # ISA 4000 m
    theta, delta = t_alt / t_sl, p_alt / p_sl
    # power at one physical NG (95 %, so that NGc stays inside the maps' 100 % at 4000 m)
    # falls with altitude
    p_max_sl, _ = _corrected_point(eng, 0.95, t_sl, p_sl)
    p_max_alt, _ = _corrected_point(eng, 0.95 / math.sqrt(theta), t_alt, p_alt)
    print(f'power at NG 95 %, ISA 4000 m / sea level: {p_max_alt / p_max_sl:.4f}')
    assert p_max_alt < 0.9 * p_max_sl
    # pressure alone: every equation is homogeneous in pressure, so power and fuel scale
    # exactly with delta at the same corrected speed
    pw_sl, wf_sl = _corrected_point(eng, 0.97, t_sl, p_sl)
    pw_p, wf_p = _corrected_point(eng, 0.97, t_sl, p_alt)
    np.testing.assert_allclose([pw_p / delta, wf_p / delta], [pw_sl, wf_sl], rtol=1e-5)
    # temperature: corrected power P/(delta sqrt(theta)) is only approximately invariant,
    # because the report's enthalpy fits have offsets (Eqs. 11, 22, 24: H = 0.301 T - 86.9);
    # measured 7.1 % low at theta = 0.91 (ours), so within 10 %
    pw_t, _ = _corrected_point(eng, 0.97, t_alt, p_alt)
    ratio = pw_t / (delta * math.sqrt(theta)) / pw_sl
    print(f'corrected-power ratio at ISA 4000 m: {ratio:.4f}')
    assert 0.9 <= ratio <= 1.0


def simulate_fuel_step(fig, dt_s=0.02):
    """
    Rerun a Figure 9/10 fuel step open loop, NP held (pdf p.45: NP integration suppressed).

    Input: Ballin's own fuel trace (the WFPH panel) held per step; initial state the
    equilibrium at its first value. Returns rows (t, NG %, Ps3 psia, T41 R, T45 R, Q ft*lbf).
    """
    wf = load_trace(f'{fig}_wfph_model.csv')
    eng = T700Engine()
    eng.hold_np = True
    w0 = u.lbmph_to_kgps(wf[0, 1])
    eng.set_state(gg_balance_speed(eng, w0, *SEA_LEVEL), eng.params.np_design_rpm, w0,
                  *SEA_LEVEL)
    rows = []
    for t in np.arange(0.0, 4.5, dt_s):
        w = u.lbmph_to_kgps(float(np.interp(t + 0.5 * dt_s, wf[:, 0], wf[:, 1])))
        out = eng.step(dt_s, w, *SEA_LEVEL, 0.0)
        rows.append((t + dt_s, out.ng_pct, out.ps3_kpa / u.KPA_PER_PSI,
                     out.t41_k / u.K_PER_RANKINE, out.t45_k / u.K_PER_RANKINE,
                     out.pt_torque_nm / u.NM_PER_FTLBF))
    return np.array(rows)


def panel_error(sim, fig, panel, series='model'):
    """
    Return (raw, registered) whole-curve rms / panel excursion, in %.

    'registered' allows a constant time shift of the digitized trace within that file's own
    stated time-axis error (its 'x tick check' line): the panels of one figure were digitized
    on separate axes and their step instants disagree by up to 0.04 s (e.g. in Figure 9 T41
    has risen at 0.536 s while WFPH still reads the old value at 0.539 s).
    """
    name = f'{fig}_{panel}_{series}.csv'
    ref = load_trace(name)
    ref = ref[ref[:, 0] <= 4.46]
    col = 1 + PANELS.index(panel)
    excursion = float(np.ptp(ref[:, 1]))

    def rms(shift):
        y = np.interp(ref[:, 0] + shift, sim[:, 0], sim[:, col])
        return 100.0 * math.sqrt(float(np.mean((y - ref[:, 1]) ** 2))) / excursion

    tol = time_tolerance_s(name)
    shifts = np.linspace(-tol, tol, 17)
    return rms(0.0), min(rms(s) for s in shifts)


@pytest.fixture(scope='module')
def step_runs():
    """Return the simulated Figure 9 and 10 runs."""
    return {fig: simulate_fuel_step(fig) for fig in ('fig09', 'fig10')}


ALL_PANELS = [(f, p) for f in ('fig09', 'fig10') for p in PANELS]
# Panels that miss the 5 % target WITHOUT time registration (measured values in the reason);
# the jump of T41/T45 at the step instant dominates their error.
XFAIL_RAW = {
    ('fig10', 't41'): 'measured 6.10 % of excursion without registration, target 5 %',
    ('fig10', 't45'): 'measured 8.82 % of excursion without registration, target 5 %',
    ('fig10', 'torq45'): 'measured 5.16 % of excursion without registration, target 5 %',
}


@pytest.mark.parametrize('fig,panel', ALL_PANELS)
def test_fuel_step_rms_at_most_5_percent_of_excursion(step_runs, fig, panel):
    _raw, reg = panel_error(step_runs[fig], fig, panel)
    ge_raw, ge_reg = panel_error(step_runs[fig], fig, panel, 'reference')
    print(f'{fig} {panel}: vs real-time model registered {reg:.2f} %; '
          f'vs GE status-81 raw {ge_raw:.2f} % registered {ge_reg:.2f} %')
    assert reg <= 5.0


@pytest.mark.parametrize('fig,panel', [
    pytest.param(f, p, marks=pytest.mark.xfail(strict=True, reason=XFAIL_RAW[(f, p)])
                 if (f, p) in XFAIL_RAW else ()) for f, p in ALL_PANELS])
def test_fuel_step_rms_unregistered_at_most_5_percent(step_runs, fig, panel):
    raw, _reg = panel_error(step_runs[fig], fig, panel)
    print(f'{fig} {panel}: vs real-time model raw {raw:.2f} %')
    assert raw <= 5.0


# Figures B7, B9, B11 (pdf p.71-76): 3-DOF models with the heat sink; d(T41)/dWf in R per
# lbm/s, the instantaneous T41 response that the heat-sink lead tau1/tau2 sets. Our check of
# the reading of Eq. 51 (tau2 = TCT41 T41^0.5 / W41^0.8); the 5 % bound is ours, not the
# issue's.
B_DIRECT_T41 = {'hover': 5294.0, 'level_80kt': 6076.0, 'descent_80kt': 7076.0}


@pytest.mark.parametrize('name', list(B_DIRECT_T41))
def test_heat_sink_direct_t41_response_matches_appendix_b(name):
    eng = T700Engine()
    ref = TABLE_B1[name]
    out = trim_engine(eng, ref['np_rpm'], u.hp_to_kw(ref['shp']), *SEA_LEVEL)
    lm = linearize(eng, out, *SEA_LEVEL)
    d_t41 = lm.D[lm.output_names.index('t41_k'), 0] * u.KG_PER_LBM / u.K_PER_RANKINE
    err = 100.0 * (d_t41 / B_DIRECT_T41[name] - 1.0)
    print(f'heat sink {name}: dT41/dWf {d_t41:.0f} R per lbm/s vs {B_DIRECT_T41[name]:.0f} '
          f'({err:+.1f} %)')
    assert abs(err) <= 5.0
