"""The tuning flights: apart from the Table 1 cases, reproducible, and a CLI that scores."""

from lpv_ident.engine.scenario import Scenario
from lpv_ident.evaluation import tuning
from lpv_ident.evaluation.experiment import case_seed
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

TABLE1_ALTITUDES_M = (0.0, 1000.0, 2000.0, 3000.0, 4000.0)


def test_tuning_flights_are_not_the_reported_cases():
    figure3 = Scenario.figure3(0.0)
    table1_seeds = {case_seed(h, noisy, 0) for h in TABLE1_ALTITUDES_M for noisy in (0, 1)}
    for profile_seed, altitude_m, noise_seed in tuning.TUNING_FLIGHTS:
        assert altitude_m not in TABLE1_ALTITUDES_M
        assert noise_seed not in table1_seeds
        profile = tuning.tuning_profile(profile_seed, altitude_m)
        assert profile.speed_mps[:4] != figure3.speed_mps[:4]
        speeds, times = np.array(profile.speed_mps), np.array(profile.time_s)
        assert speeds.max() <= tuning.MAX_SPEED_MPS and speeds.min() >= 0.0
        rates = np.abs(np.diff(speeds)) / np.diff(times)
        ramps = rates[rates > 0]
        assert ramps.min() >= tuning.RATE_RANGE_MPS2[0] - 1e-9
        assert ramps.max() <= tuning.RATE_RANGE_MPS2[1] + 1e-9
        assert times[-1] >= tuning.TUNING_DURATION_S
        assert tuning.hold_ends_s(profile, tuning.TUNING_DURATION_S)   # a trim to compare


def test_tuning_profiles_reproduce_and_differ_per_seed():
    one = tuning.tuning_profile(1, 500.0)
    assert one.time_s == tuning.tuning_profile(1, 500.0).time_s
    assert one.speed_mps == tuning.tuning_profile(1, 500.0).speed_mps
    assert one.speed_mps != tuning.tuning_profile(2, 500.0).speed_mps


def test_a_tuning_flight_scores_reproducibly_and_sees_the_noise():
    config = IdentifierConfig()
    clean = tuning.score_flight(config, 0, False, duration_s=30.0)
    noisy = tuning.score_flight(config, 0, True, duration_s=30.0)
    assert tuning.score_flight(config, 0, True, duration_s=30.0) == noisy
    assert len(clean.average_pct) == 4 and all(np.isfinite(clean.maximum_pct))
    # noise raises the a-priori k+5 errors of every output
    assert all(n > c for n, c in zip(noisy.average_pct, clean.average_pct))
    assert all(a <= m for a, m in zip(noisy.average_pct, noisy.maximum_pct))
    with pytest.raises(InputError, match='tuning flight 7'):
        tuning.tuning_flight(7, False)
    with pytest.raises(InputError, match='realization'):
        tuning.tuning_flight(0, True, realization=-1)


def test_further_realizations_are_other_noise_on_the_same_flight():
    first, _ = tuning.tuning_flight(0, True, duration_s=10.0)
    second, _ = tuning.tuning_flight(0, True, duration_s=10.0, realization=1)
    np.testing.assert_array_equal(first.t_s, second.t_s)
    assert not np.array_equal(first.x_meas, second.x_meas)
    # the same engine under both: the noise-free signals agree closely (the governor sees
    # noise-free signals; only the measurements differ)
    np.testing.assert_allclose(first.x_true, second.x_true, rtol=1e-9)
    scores = tuning.score(IdentifierConfig(), flights=[0], noise=(False, True), duration_s=10.0,
                          realizations=2)
    assert [(s.noisy, s.realization) for s in scores] == [(False, 0), (True, 0), (True, 1)]


def test_the_cli_scores_a_changed_configuration_and_refuses_unknown_names(capsys):
    assert tuning.main(['--flights', '1', '--noise', 'no', '--duration-s', '20',
                        '--workers', '1', '--set', 'prefilter_tau_s=0.1']) == 0
    out = capsys.readouterr().out
    assert '| 1 | 1500 | none |' in out and '**worst**' in out
    assert tuning.main(['--set', 'no_such_setting=1', '--duration-s', '20']) == 2
    assert 'no_such_setting' in capsys.readouterr().err
    assert tuning.main(['--set', 'forgetting', '--duration-s', '20']) == 2
    assert 'name=value' in capsys.readouterr().err
    for bad in ('health_error_pct=[1,', 'hidden_per_group=3'):
        assert tuning.main(['--set', bad, '--duration-s', '20']) == 2, bad
        assert capsys.readouterr().err.startswith('error: ')


def test_the_output_random_walk_cuts_the_one_step_output_maxima_at_the_ramp_ends():
    # the real simulator, tuning flight 0 without noise: P3 and T44 one-step maxima at the
    # ends of its ramps (fuel off the steady line) with the shipped output drift and without
    shipped = IdentifierConfig()
    assert shipped.output_drift_variance > 0.0
    drifting = tuning.score_flight(shipped, 0, False)
    shared = tuning.score_flight(shipped.replace(output_drift_variance=0.0), 0, False)
    for index in (2, 3):   # P3, T44 (measured 0.38 -> 0.09 and 0.34 -> 0.14 %)
        assert drifting.one_step_maximum_pct[index] < 0.5 * shared.one_step_maximum_pct[index]
    # the state equation is the same: its one-step errors hardly move
    np.testing.assert_allclose(drifting.one_step_maximum_pct[:2], shared.one_step_maximum_pct[:2],
                               rtol=0.05)


def test_the_long_tuning_flight_reports_reproducible_segments(capsys):
    config = IdentifierConfig()
    parts = tuning.long_flight(config, 0, duration_s=60.0, segments=3)
    again = tuning.long_flight(config, 0, duration_s=60.0, segments=3)
    assert len(parts) == 3
    for (avg, mx), (avg2, mx2) in zip(parts, again):
        np.testing.assert_array_equal(avg, avg2)
        np.testing.assert_array_equal(mx, mx2)
        assert np.all(np.isfinite(mx)) and np.all(avg <= mx) and np.all(avg > 0.0)
    # its own noise: not the short flight's
    short = tuning.score_flight(config, 0, True, duration_s=60.0)
    assert not np.isclose(max(mx[2] for _, mx in parts), short.maximum_pct[2])
    assert tuning.main(['--long', '--duration-s', '30', '--flights', '1']) == 0
    out = capsys.readouterr().out
    assert out.count('\n') == 2 + tuning.LONG_SEGMENTS + 1 and '**worst**' in out
    with pytest.raises(InputError, match='segments'):
        tuning.long_flight(config, 0, duration_s=30.0, segments=0)
    assert tuning.main(['--long', '--flights', '9']) == 2


def test_set_values_are_yaml_with_exponent_floats_and_bad_items_are_refused():
    assert tuning.parse_changes(['r_du=1e-2', 'mode=product', 'bias_nodes=2']) == {
        'r_du': 0.01, 'mode': 'product', 'bias_nodes': 2}
    with pytest.raises(InputError, match='--set needs name=value'):
        tuning.parse_changes(['r_du'])
    with pytest.raises(InputError, match='the value is not YAML'):
        tuning.parse_changes(['r_du=[1'])
