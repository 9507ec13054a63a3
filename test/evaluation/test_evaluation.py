"""Evaluation: metrics on known errors, Table 1 data, and the pipeline writing its outputs."""

import csv

from lpv_ident.evaluation import paper_table1
from lpv_ident.evaluation.cli import main
from lpv_ident.evaluation.experiment import (build_eme, eme_trims, EvaluationSettings, PAPER,
                                             PARAMETER_NAMES, PRODUCT, run_evaluation,
                                             simulate_figure3, Y_NAMES)
from lpv_ident.evaluation.metrics import error_stats, relative_errors_pct
from lpv_ident.evaluation.report import evaluate_targets, product_targets, write_report
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest


def test_relative_errors_known_values():
    true = np.array([[100.0, 200.0], [50.0, -10.0]])
    predicted = np.array([[101.0, 198.0], [50.0, -11.0]])
    np.testing.assert_allclose(relative_errors_pct(predicted, true),
                               [[1.0, -1.0], [0.0, 10.0]])


def test_error_stats_known_values():
    true = np.full((4, 2), 200.0)
    # |errors| of output a: 1, 2, 3, 6 %; of output b: 0.5 % everywhere
    predicted = np.column_stack((200.0 * (1 + np.array([0.01, -0.02, 0.03, -0.06])),
                                 np.full(4, 201.0)))
    stats = error_stats(predicted, true, ('a', 'b'))
    np.testing.assert_allclose(stats.average, [3.0, 0.5])
    np.testing.assert_allclose(stats.maximum, [6.0, 0.5])
    np.testing.assert_allclose(stats.std, [np.sqrt((4 + 1 + 0 + 9) / 4.0), 0.0], atol=1e-12)
    assert stats.n_samples == 4
    assert stats.get('maximum') == pytest.approx({'a': 6.0, 'b': 0.5})


@pytest.mark.parametrize('args, match', [
    ((np.ones(3), np.ones(2)), r'predicted values must have shape \(2,\)'),
    ((np.ones(2), np.array([1.0, 0.0])), 'non-zero'),
    ((np.array([1.0, np.nan]), np.ones(2)), 'predicted values must be finite'),
])
def test_relative_errors_bad_inputs(args, match):
    with pytest.raises(InputError, match=match):
        relative_errors_pct(*args)


def test_error_stats_bad_inputs():
    with pytest.raises(InputError, match='at least one sample'):
        error_stats(np.zeros((0, 2)), np.zeros((0, 2)), ('a', 'b'))
    with pytest.raises(InputError, match='error_type'):
        error_stats(np.ones((1, 1)), np.ones((1, 1)), ('a',)).get('median')


def test_paper_table1_entries():
    assert paper_table1.paper_errors(3000, True, 'maximum', 'EME')['t44_k'] == 3.1719
    assert paper_table1.paper_errors(0, False, 'average', 'DD-LPV')['ng_pct'] == 0.0115
    assert paper_table1.dd_lpv_clean_worst_average() == {
        'ng_pct': 0.0115, 'np_pct': 0.0025, 'p3_kpa': 0.0896, 't44_k': 0.0471}
    assert not paper_table1.has_entry(500, False)
    with pytest.raises(KeyError, match='no paper Table 1 entry'):
        paper_table1.paper_errors(500, False, 'average', 'EME')


# ----------------------------------------------------------------- pipeline on a short flight
@pytest.fixture(scope='module')
def short_results():
    """Evaluate a 12 s slice of Figure 3 at 0 and 3000 m, both noise settings, in-process."""
    settings = EvaluationSettings(altitudes_m=(0.0, 3000.0), duration_s=12.0)
    return settings, run_evaluation(settings, workers=1, progress=False)


def test_pipeline_cases_and_statistics(short_results):
    settings, results = short_results
    assert [(r.altitude_m, r.noisy) for r in results] == list(settings.cases())
    for result in results:
        assert set(result.stats) == {PAPER, PRODUCT, 'EME', 'RLS'}
        assert set(result.measured_stats) == set(result.stats)
        n = result.t_s.size
        assert n == 601
        # every method forecast the same samples; the first p samples cannot be forecast
        assert not result.eval_mask[:result.horizon].any()
        assert result.eval_mask[result.horizon + 5:].all()
        for name, stats in result.stats.items():
            assert stats.n_samples == int(result.eval_mask.sum())
            assert np.all(stats.maximum >= stats.average)
            assert np.all(np.isfinite(stats.average)), name
        parameters = result.runs[PAPER].parameters
        assert parameters.shape == (n, len(PARAMETER_NAMES))
        assert np.isfinite(parameters[-1]).all()


def test_eme_is_exact_on_its_own_trim():
    """The EME built for the evaluation reproduces a 1000 m trim of the engine exactly."""
    eme = build_eme()
    trims = eme_trims(1000.0, (450.0,))
    forecast = eme.predict(trims.x[0], np.repeat(trims.u, 6, axis=0), 5, trims.theta2[0],
                           trims.delta2[0])
    np.testing.assert_allclose(forecast.y[-1], np.concatenate((trims.x[0], trims.y[0])),
                               rtol=1e-9)


def test_pipeline_writes_table_and_figures(short_results, tmp_path):
    _, results = short_results
    paths = write_report(results, tmp_path)
    for key in ('table_csv', 'table_md', 'report_md', 'figure4', 'figure5', 'figure6',
                'figure7', 'figure8'):
        assert paths[key].is_file() and paths[key].stat().st_size > 0, key
    for key in ('figure4', 'figure5', 'figure6', 'figure7', 'figure8'):
        assert paths[key].read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    with open(paths['table_csv']) as handle:
        rows = list(csv.DictReader(handle))
    # 4 cases x 3 error types x (4 methods + 2 paper columns)
    assert len(rows) == 4 * 3 * 6
    ours = [r for r in rows if r['source'] == 'ours' and r['method'] == 'EME'
            and r['altitude_m'] == '3000' and r['noise'] == 'yes'
            and r['error_type'] == 'average']
    expected = results[3].stats['EME'].average
    np.testing.assert_allclose([float(ours[0][n]) for n in Y_NAMES], expected, atol=1e-4)
    paper = [r for r in rows if r['source'] == 'paper' and r['method'] == 'EME'
             and r['altitude_m'] == '3000' and r['noise'] == 'yes'
             and r['error_type'] == 'maximum']
    assert float(paper[0]['t44_k']) == 3.1719
    table = paths['table_md'].read_text()
    assert table.count('\n') == 2 + 4 * 3
    assert 'DD-LPV (paper) T44' in table and 'RLS (ours) ng' in table
    report = paths['report_md'].read_text()
    assert f'Targets for {PAPER} (issue 5):' in report and report.count('**') >= 8
    assert f'Targets for {PRODUCT} (issue 14):' in report
    assert f'| 3000 m | yes | {PRODUCT} | ' in report.split('## Identifier counters')[1]
    assert '(secondary metric)' in report
    assert '## Simulator events' in report


def test_targets_known_case(short_results):
    _, results = short_results
    checks = evaluate_targets(results, PAPER)
    assert len(checks) == 4
    clean_worst = max(r.stats[PAPER].average[2] for r in results if not r.noisy)
    assert checks[1]['passed'] == (clean_worst <= 0.0896 and all(
        r.stats[PAPER].average[i] <= limit for r in results if not r.noisy
        for i, limit in enumerate((0.0115, 0.0025, 0.0896, 0.0471))))
    noisy_worst = max(r.stats[PAPER].maximum.max() for r in results if r.noisy)
    assert checks[2]['passed'] == (noisy_worst <= 1.1)


def test_product_targets_follow_the_measurements(short_results):
    _, results = short_results
    checks = {c['target'].split(' (')[0]: c for c in product_targets(results, {})}
    noisy_max = max(r.stats[PRODUCT].maximum.max() for r in results if r.noisy)
    first = next(c for t, c in checks.items() if t.startswith('with noise, k+5 maximum'))
    assert first['passed'] == (noisy_max <= 0.5)
    rls = next(c for t, c in checks.items() if t.startswith('beats RLS on at least'))
    won = sum(1 for r in results for i in range(4)
              if r.stats[PRODUCT].average[i] < r.stats['RLS'].average[i])
    assert rls['measured'] == f'{won}/16 won'


def test_cli_main_quick(tmp_path):
    code = main(['--output-dir', str(tmp_path), '--altitudes', '1000', '--duration-s', '6',
                 '--noise', 'no', '--seeds', '0', '--long-run-flights', '0', '--no-two-state',
                 '--workers', '1', '--no-progress'])
    assert code == 0
    assert (tmp_path / 'table1.md').is_file() and (tmp_path / 'figure8_parameters_noisy.png')


@pytest.mark.parametrize('kwargs, match', [
    ({'altitudes_m': ()}, 'at least one altitude'),
    ({'horizon': 0}, 'horizon'),
    ({'ranges': 'guess'}, 'ranges must be one of'),
    ({'duration_s': 500.0}, 'duration_s'),
    ({'warmup_s': -1.0}, 'warmup_s'),
])
def test_bad_settings(kwargs, match):
    with pytest.raises(InputError, match=match):
        EvaluationSettings(**kwargs)


def test_cli_rejects_bad_altitude(capsys):
    assert main(['--altitudes', '-5', '--no-progress']) == 2
    assert 'altitude_m' in capsys.readouterr().err


def test_error_stats_time_of_maximum():
    true = np.full((3, 2), 10.0)
    predicted = np.array([[10.1, 10.0], [10.0, 9.0], [10.5, 10.2]])
    stats = error_stats(predicted, true, ('a', 'b'), times=[0.0, 0.5, 1.0])
    np.testing.assert_allclose(stats.t_max, [1.0, 0.5])
    assert error_stats(predicted, true, ('a', 'b')).t_max is None


def test_workers_give_identical_results():
    settings = EvaluationSettings(altitudes_m=(2000.0,), duration_s=4.0, product=False)
    serial = run_evaluation(settings, workers=1, progress=False)
    parallel = run_evaluation(settings, workers=2, progress=False)
    assert [(r.altitude_m, r.noisy) for r in parallel] == [(2000.0, False), (2000.0, True)]
    for one, two in zip(serial, parallel):
        for name in one.stats:
            np.testing.assert_array_equal(one.runs[name].forecast, two.runs[name].forecast)
            np.testing.assert_array_equal(one.stats[name].average, two.stats[name].average)


def test_non_fatal_simulator_events_are_kept():
    data = simulate_figure3(6000.0, False, duration_s=2.0)
    assert any(event.startswith('map_extrapolated') for event in data.events)
    assert data.n == 101
