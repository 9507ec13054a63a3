"""Tests for lpv_ident.ros.stages.PredictorStage (no ROS): pairing, scoring, warm-up."""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.prediction import predict, relative_error_pct
from lpv_ident.ros.sample_codec import DecodedSample
from lpv_ident.ros.stages import PredictorStage
import numpy as np
import pytest
from sample_rows import engine_like_rows, ROW_NAMES

HORIZON = 5


@pytest.fixture(scope='module')
def run():
    rows = engine_like_rows(120, seed=4)
    ident = MLOSELM(IdentifierConfig())
    models = {}
    for k, row in enumerate(rows):
        result = ident.step(k, row[:2], row[2:3], row[3:], t_s=0.02 * k)
        if result.model is not None:
            models[k] = result.model
    samples = [DecodedSample(k=k, stamp_ns=k * 20_000_000, values=dict(zip(ROW_NAMES, row)))
               for k, row in enumerate(rows)]
    return rows, models, samples


def test_warm_up_leaves_the_stage_empty():
    stage = PredictorStage(horizon=HORIZON)
    stage.warm_up()
    assert (stage.n_samples, stage.n_models, stage.n_forecasts, stage.n_errors) == (0, 0, 0, 0)
    assert not stage.samples and not stage.pending and stage.stats is None


@pytest.mark.parametrize('model_first', [True, False])
def test_every_model_is_forecast_and_scored_in_either_order(run, model_first):
    rows, models, samples = run
    stage = PredictorStage(horizon=HORIZON)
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
    for k, error in errors.items():
        forecast = predict(models[k], rows[k, :2], HORIZON, u0=rows[k, 2:3])
        actual = np.r_[rows[k + HORIZON, :2], rows[k + HORIZON, 3:]]
        np.testing.assert_array_equal(error, relative_error_pct(forecast.y[HORIZON], actual))
