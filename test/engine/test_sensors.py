"""Measurement noise: bounded uniform law, seeding, block-size independence."""

from lpv_ident.engine.sensors import MeasurementNoise
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest


def test_factors_are_bounded_uniform_and_reproducible():
    noise = MeasurementNoise(magnitude=0.002, seed=11, n_channels=3)
    rows = np.array([noise.factors() for _ in range(20000)]) - 1.0
    assert np.abs(rows).max() <= 0.002
    np.testing.assert_allclose(rows.std(axis=0), 0.002 / np.sqrt(3.0), rtol=0.03)
    np.testing.assert_allclose(rows.mean(axis=0), 0.0, atol=4.0 * 0.002 / np.sqrt(3 * 20000))
    again = MeasurementNoise(magnitude=0.002, seed=11, n_channels=3, block=7)
    np.testing.assert_array_equal(np.array([again.factors() for _ in range(20000)]) - 1.0, rows)


def test_apply_multiplies():
    noise = MeasurementNoise(magnitude=0.01, seed=2, n_channels=2)
    factors = MeasurementNoise(magnitude=0.01, seed=2, n_channels=2).factors()
    np.testing.assert_allclose(noise.apply((10.0, -4.0)), (10.0 * factors[0], -4.0 * factors[1]))
    assert MeasurementNoise(magnitude=0.0, n_channels=2).apply((1.0, 2.0)) == (1.0, 2.0)


@pytest.mark.parametrize('kwargs, match', [
    ({'magnitude': -0.1}, r'noise_magnitude = -0.1 is outside'),
    ({'magnitude': float('nan')}, r'noise_magnitude must be finite'),
    ({'seed': -1}, r'seed = -1 is outside'),
    ({'n_channels': 0}, r'n_channels = 0 is outside'),
])
def test_bad_inputs(kwargs, match):
    with pytest.raises(InputError, match=match):
        MeasurementNoise(**kwargs)
