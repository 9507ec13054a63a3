"""Tests for lpv_ident.ros.stages.PredictorStage (no ROS): pairing, scoring, warm-up."""

from dataclasses import replace
from pathlib import Path
import subprocess
import sys

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.prediction import predict, relative_error_pct
from lpv_ident.identification.state_observer import StateObserver
from lpv_ident.ros.sample_codec import DecodedSample
from lpv_ident.ros.stages import PredictorStage
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest
from sample_rows import engine_like_rows, ROW_NAMES

HORIZON = 5


def identified(n_rows: int, seed: int):
    """Rows, product-mode models per k and the decoded samples of an engine-like run."""
    rows = engine_like_rows(n_rows, seed=seed)
    ident = MLOSELM(IdentifierConfig())
    models = {}
    for k, row in enumerate(rows):
        result = ident.step(k, row[:2], row[2:3], row[3:], t_s=0.02 * k)
        if result.model is not None:
            models[k] = result.model
    samples = [DecodedSample(k=k, stamp_ns=k * 20_000_000, values=dict(zip(ROW_NAMES, row)))
               for k, row in enumerate(rows)]
    return rows, models, samples


@pytest.fixture(scope='module')
def run():
    return identified(120, seed=4)


def test_warm_up_leaves_the_stage_empty():
    stage = PredictorStage(horizon=HORIZON)
    stage.warm_up()
    assert (stage.n_samples, stage.n_models, stage.n_forecasts, stage.n_errors) == (0, 0, 0, 0)
    assert not stage.samples and not stage.pending and stage.stats is None


def expected_starts(models, rows, start_state):
    """(start state, output offset) of every model's forecast: measured, or the observer's."""
    if start_state == 'measured':
        return {k: (rows[k, :2], None) for k in models}
    observer, last, starts = StateObserver(2, 1, 2), None, {}
    for k in sorted(models):
        x0 = observer.update(models[k].to_physical(), rows[k, :2], rows[k, 2:3], rows[k, 3:],
                             restart=last != k - 1)
        starts[k] = (x0, observer.disturbance)
        last = k
    return starts


def test_warm_up_compiles_every_kernel_a_forecast_runs():
    # In a fresh process (compiled signatures are per process): after warm_up no kernel of
    # the forecast path is left to compile on the first real samples, where a cold numba
    # cache stalled the node for seconds.
    code = ('from lpv_ident.ros.stages import PredictorStage\n'
            'PredictorStage().warm_up()\n'
            'from lpv_ident.identification import observer_kernels as o, mlos_elm_kernels as m\n'
            'left = [f.__name__ for f in (o.state_step, o.disturbance_step, o.stuck_channels,\n'
            '                             m.propagate) if not f.signatures]\n'
            'print(left)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=str(Path(__file__).resolve().parents[2]), timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]', result.stdout


@pytest.mark.parametrize('start_state', ['filtered', 'measured'])
@pytest.mark.parametrize('model_first', [True, False])
def test_every_model_is_forecast_and_scored_in_either_order(run, model_first, start_state):
    rows, models, samples = run
    stage = PredictorStage(horizon=HORIZON, start_state=start_state)
    stage.warm_up()
    errors = {}

    def collect(outputs):
        errors.update({e.k: e.error_pct for e in outputs[1]})
    for sample in samples:
        model = models.get(sample.k)
        if model is not None and model_first:
            collect(stage.add_model(model))
        collect(stage.add_sample(sample))
        if model is not None and not model_first:
            collect(stage.add_model(model))
    assert stage.n_forecasts == len(models)
    assert sorted(errors) == [k for k in sorted(models) if k + HORIZON < len(rows)]
    starts = expected_starts(models, rows, start_state)
    for k, error in errors.items():
        forecast = predict(models[k], starts[k][0], HORIZON, u0=rows[k, 2:3],
                           output_offset=starts[k][1])
        actual = np.r_[rows[k + HORIZON, :2], rows[k + HORIZON, 3:]]
        np.testing.assert_array_equal(error, relative_error_pct(forecast.y[HORIZON], actual))


def test_filtered_start_restarts_from_the_measurement_after_a_gap(run):
    rows, models, samples = run
    stage = PredictorStage(horizon=HORIZON)
    gap = sorted(models)[40]
    starts = {}
    for sample in samples:
        stage.add_sample(sample)
        if sample.k in models and sample.k != gap:
            records, _ = stage.add_model(models[sample.k])
            starts[sample.k] = records[0].forecast.x[0]
    assert stage.observer.n_restarts == 1
    # The first forecast after the missing model starts from the measured state again...
    np.testing.assert_array_equal(starts[gap + 1], rows[gap + 1, :2])
    # ...and the next one from the filter (the test rows carry noise).
    assert not np.array_equal(starts[gap + 2], rows[gap + 2, :2])


def test_a_new_stream_restarts_the_observer_and_bad_settings_are_refused(run):
    rows, models, samples = run
    stage = PredictorStage(horizon=HORIZON)
    shift = 10**6   # far beyond max_index_jump: after resync_samples a new stream
    later = [replace(s, k=s.k + shift, stamp_ns=s.stamp_ns + shift * 20_000_000)
             for s in samples]
    starts = {}
    for sample in samples[:60] + later[:60]:
        stage.add_sample(sample)
        model = models.get(sample.k % shift)
        if model is not None:
            records, _ = stage.add_model(replace(model, k=sample.k))
            if records:
                starts[sample.k] = records[0].forecast.x[0]
    assert stage.n_stream_resets == 1
    first = min(k for k in starts if k >= shift)
    np.testing.assert_array_equal(starts[first], rows[first - shift, :2])
    assert not np.array_equal(starts[first + 1], rows[first + 1 - shift, :2])
    for bad in ({'start_state': 'kalman'}, {'matching_samples': 0},
                {'process_floor': -1.0}, {'process_floor': float('nan')}):
        with pytest.raises(InputError):
            PredictorStage(horizon=HORIZON, **bad)


def test_invalid_models_can_be_left_out_with_the_same_forecasts_for_the_rest():
    # Product mode's first models are invalid (warm-up); later ones are valid.
    rows, models, samples = identified(400, seed=7)
    valid = {k for k, m in models.items() if m.health.valid}
    assert 0 < len(valid) < len(models)
    out = {}
    for forecast_invalid in (True, False):
        stage = PredictorStage(horizon=HORIZON, forecast_invalid=forecast_invalid)
        records, errors = {}, {}
        for sample in samples:
            for outputs in (stage.add_sample(sample),
                            stage.add_model(models[sample.k]) if sample.k in models else ([], [])):
                records.update({r.k: r.forecast.y for r in outputs[0]})
                errors.update({e.k: e.error_pct for e in outputs[1]})
        # a second copy of a left-out model is a duplicate, not a second drop
        stage.add_model(models[min(models)])
        out[forecast_invalid] = stage, records, errors
    every, trusted = out[True], out[False]
    assert set(every[1]) == set(models) and set(trusted[1]) == valid
    assert set(trusted[2]) == {k for k in valid if k + HORIZON < len(rows)}
    for k in valid:   # the filter saw every model either way: identical forecasts
        np.testing.assert_array_equal(trusted[1][k], every[1][k])
    for k, error in trusted[2].items():
        np.testing.assert_array_equal(error, every[2][k])
    stage = trusted[0]
    assert stage.models_dropped == {'invalid': len(models) - len(valid), 'duplicate': 1}
    counts = stage.accounting()
    assert counts['models_received'] == (counts['forecasts'] + counts['models_dropped']
                                         + counts['models_waiting'])
    with pytest.raises(InputError, match='forecast_invalid'):
        PredictorStage(forecast_invalid='no')
