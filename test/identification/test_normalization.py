"""Eq. 5 / Eq. 18 normalization and range handling."""

from lpv_ident.identification.normalization import Normalizer
import numpy as np
import pytest


def test_eq5_and_eq18_are_inverse_and_map_range_to_unit_interval():
    norm = Normalizer(['a', 'b'], [0.0, 10.0], [2.0, 30.0])
    np.testing.assert_allclose(norm.normalize([[0.0, 10.0], [2.0, 30.0], [1.0, 20.0]]),
                               [[-1, -1], [1, 1], [0, 0]])
    values = np.random.default_rng(0).uniform(-5, 50, (20, 2))
    np.testing.assert_allclose(norm.denormalize(norm.normalize(values)), values, rtol=1e-14)
    # Eq. 5 literally: (2d - dmax - dmin)/(dmax - dmin)
    assert norm.normalize([1.5, 12.0])[1] == pytest.approx((24.0 - 30.0 - 10.0) / 20.0)


def test_from_data_takes_min_max_with_pad_and_handles_constant_signal():
    data = np.array([[1.0, 5.0], [3.0, 5.0], [2.0, 5.0]])
    norm = Normalizer.from_data(['a', 'b'], data, pad_fraction=0.1)
    assert norm.d_min[0] == pytest.approx(0.8) and norm.d_max[0] == pytest.approx(3.2)
    assert norm.d_max[1] > 5.0 > norm.d_min[1]


def test_out_of_range_uses_margin_of_span():
    norm = Normalizer(['a'], [0.0], [10.0])
    assert norm.out_of_range([14.9], margin=0.5) == []
    assert norm.out_of_range([15.1], margin=0.5) == ['a']
    assert norm.out_of_range([-0.1], margin=0.0) == ['a']


@pytest.mark.parametrize('names, lo, hi, match', [
    (['a'], [1.0], [1.0], 'd_max > d_min'),
    (['a', 'a'], [0, 0], [1, 1], 'unique'),
    (['a'], [0.0, 1.0], [2.0], 'd_min must have shape'),
    (['a'], [np.nan], [1.0], 'finite'),
])
def test_invalid_ranges_rejected(names, lo, hi, match):
    with pytest.raises(ValueError, match=match):
        Normalizer(names, lo, hi)
