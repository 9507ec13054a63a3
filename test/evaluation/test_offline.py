"""The identify_offline command: CSV and simulator sources, summary, errors."""

import re

from lpv_ident.evaluation import offline
from lpv_plants import RANGES_MAX, RANGES_MIN
import numpy as np
import pytest

NAMES = ['ng_pct', 'np_pct', 'wf_kgps', 'p3_kpa', 't44_k']


@pytest.fixture()
def synthetic_files(tmp_path, teacher_data):
    x, u, y = teacher_data
    csv = tmp_path / 'log.csv'
    np.savetxt(csv, np.c_[np.arange(len(x)), x, u, y][:1500], delimiter=',',
               header='k,' + ','.join(NAMES), comments='')
    params = tmp_path / 'identifier.yaml'
    params.write_text('identifier:\n  ros__parameters:\n    mode: paper\n'
                      f'    range_min: {list(RANGES_MIN)}\n    range_max: {list(RANGES_MAX)}\n'
                      '    delta_pct: 0.0\n')
    return csv, params


def test_csv_run_reports_small_errors_on_a_plant_in_the_model_class(synthetic_files, capsys):
    csv, params = synthetic_files
    assert offline.main(['--csv', str(csv), '--params-file', str(params)]) == 0
    out = capsys.readouterr().out
    assert 'samples 1500, training pairs 1499, updates 1499, rejected 0' in out
    one_step = out.split('a-priori one-step error')[1].split('k+5')[0]
    means = [float(line.split()[1]) for line in one_step.splitlines()[2:6]]
    assert len(means) == 4 and max(means) < 1e-3


def test_identify_matches_stepping_the_core_by_hand(synthetic_files):
    csv, params = synthetic_files
    config = offline.IdentifierConfig.from_yaml(params)
    data = offline.load_csv(csv, list(config.signal_names))
    report = offline.identify(config, data, horizon=5)
    ident = offline.MLOSELM(config)
    for i in range(1500):
        ident.step(i, [data['ng_pct'][i], data['np_pct'][i]], [data['wf_kgps'][i]],
                   [data['p3_kpa'][i], data['t44_k'][i]])
    np.testing.assert_array_equal(report['identifier'].beta, ident.beta)


def test_print_ranges_and_state_saving(synthetic_files, tmp_path, capsys):
    csv, params = synthetic_files
    assert offline.main(['--csv', str(csv), '--params-file', str(params),
                         '--print-ranges']) == 0
    lines = capsys.readouterr().out.rstrip().splitlines()
    assert lines[0].startswith('    range_min: [') and lines[1].startswith('    range_max: [')
    state = tmp_path / 'state.npz'
    assert offline.main(['--csv', str(csv), '--params-file', str(params),
                         '--save-state', str(state)]) == 0
    assert offline.MLOSELM.load(state).n_samples == 1500


@pytest.mark.parametrize('make_args, match', [
    (lambda d: ['--csv', str(d / 'none.csv')], 'sample file not found'),
    (lambda d: ['--csv', str(d / 'bad.csv')], r"missing column\(s\) \['t44_k'\]"),
    (lambda d: ['--params-file', str(d / 'none.yaml')], 'parameter file not found'),
    (lambda d: ['--horizon', '0'], 'horizon must be >= 1'),
])
def test_bad_arguments_exit_2_with_a_clear_message(tmp_path, capsys, make_args, match):
    (tmp_path / 'bad.csv').write_text('k,ng_pct,np_pct,wf_kgps,p3_kpa\n0,90,100,0.04,900\n')
    assert offline.main(make_args(tmp_path)) == 2
    assert re.search(match, capsys.readouterr().err)


def test_simulated_run_uses_noise_free_truth(capsys):
    assert offline.main(['--scenario', 'fuel_steps']) == 0
    out = capsys.readouterr().out
    assert 'against noise-free simulator values' in out
    ahead = out.split('k+5 prediction error')[1]
    values = [float(v) for line in ahead.splitlines()[2:6] for v in line.split()[1:]]
    assert len(values) == 12 and all(np.isfinite(values))


def test_the_filtered_start_is_the_default_and_what_it_costs_on_fuel_steps(capsys):
    # Noisy fuel steps at hover: the filtered states are 3x better; the output disturbance
    # follows the steps' output transients with a lag, which costs the P3 / T44 averages up to
    # 2x (0.027 against 0.017 %), the price of its gain at the ramp ends (docs/identifier.md).
    means = {}
    for start in ('filtered', 'measured'):
        assert offline.main(['--scenario', 'fuel_steps', '--noise', '--seed', '3',
                             '--start-state', start]) == 0
        out = capsys.readouterr().out
        assert f'{start} start' in out
        ahead = out.split('k+5 prediction error')[1]
        means[start] = {line.split()[0]: float(line.split()[1])
                        for line in ahead.splitlines()[2:6]}
    for name in ('ng_pct', 'np_pct'):
        assert means['filtered'][name] < 0.33 * means['measured'][name], means
    for name in ('p3_kpa', 't44_k'):
        assert means['filtered'][name] < 2.0 * means['measured'][name], means
        assert means['filtered'][name] < 0.05, means
    assert offline.main(['--scenario', 'fuel_steps']) == 0
    assert 'filtered start' in capsys.readouterr().out


def test_the_mode_override_offers_the_modes_there_are(capsys):
    assert offline.main(['--scenario', 'fuel_steps', '--mode', 'paper',
                         '--start-state', 'measured']) == 0
    assert 'MLOS-ELM (paper mode' in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        offline.main(['--mode', 'robust'])
    assert stop.value.code == 2
    assert "invalid choice: 'robust'" in capsys.readouterr().err
