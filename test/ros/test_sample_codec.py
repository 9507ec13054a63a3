"""Tests for lpv_ident.ros.sample_codec: named sample values and rejection reasons."""

import math

from lpv_ident.ros import sample_codec as sc
import numpy as np
import pytest

REQUIRED = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps')


def _values(rng):
    return {'ng_pct': rng.uniform(60, 100), 'np_pct': rng.uniform(95, 105),
            'p3_kpa': rng.uniform(300, 1500), 't44_k': rng.uniform(800, 1100),
            'wf_kgps': rng.uniform(0.02, 0.12), 'altitude_m': 1000.0}


def test_round_trip_is_exact():
    rng = np.random.default_rng(1)
    values = _values(rng)
    names, positions = sc.encode_sample(123, values, stream_id=77)
    assert names[:2] == ['sample_index', 'stream_id']
    decoded = sc.decode_sample(names, positions, stamp_ns=2_460_000_000, required=REQUIRED)
    assert decoded.k == 123
    assert decoded.stream_id == 77
    assert decoded.stamp_ns == 2_460_000_000
    assert decoded.values == values
    np.testing.assert_array_equal(decoded.vector(('wf_kgps', 'ng_pct')),
                                  [values['wf_kgps'], values['ng_pct']])


def test_extra_channels_may_be_nan_but_required_may_not():
    names, positions = sc.encode_sample(5, {'ng_pct': 80.0, 'np_pct': 100.0})
    names.append('load_kw')
    positions.append(math.nan)
    decoded = sc.decode_sample(names, positions, 0, required=('ng_pct',))
    assert math.isnan(decoded.values['load_kw'])
    with pytest.raises(sc.SampleError, match='non-finite') as err:
        sc.decode_sample(names, positions, 0, required=('ng_pct', 'load_kw'))
    assert err.value.reason == 'non_finite'


@pytest.mark.parametrize('names, positions, reason, match', [
    (['sample_index', 'ng_pct'], [1.0], 'length', '2 names but 1 positions'),
    (['sample_index', 'ng'], [1.0, 80.0], 'names', "lacks \\['ng_pct'\\]"),
    (['ng_pct', 'ng_pct'], [80.0, 81.0], 'names', 'repeated'),
    (['ng_pct'], [80.0], 'names', "lacks \\['sample_index'\\]"),
    (['sample_index', 'ng_pct'], [1.5, 80.0], 'sample_index', 'integer'),
    (['sample_index', 'ng_pct'], [-1.0, 80.0], 'sample_index', 'integer'),
    (['sample_index', 'ng_pct'], [math.nan, 80.0], 'sample_index', 'integer'),
    (['sample_index', 'ng_pct'], [1.0, math.inf], 'non_finite', 'ng_pct'),
    (['sample_index', 'stream_id', 'ng_pct'], [1.0, 0.5, 80.0], 'stream_id', 'integer'),
])
def test_malformed_samples_are_rejected_with_reason(names, positions, reason, match):
    with pytest.raises(sc.SampleError, match=match) as err:
        sc.decode_sample(names, positions, 0, required=('ng_pct',))
    assert err.value.reason == reason


def test_encode_refuses_non_finite_and_bad_index():
    with pytest.raises(sc.SampleError, match='ng_pct must be finite'):
        sc.encode_sample(1, {'ng_pct': math.nan})
    with pytest.raises(sc.SampleError, match='sample_index'):
        sc.encode_sample(-3, {'ng_pct': 1.0})


def test_stamp_conversions():
    assert sc.seconds_to_ns(1.02) == 1_020_000_000
    assert sc.ns_to_stamp(1_020_000_001) == (1, 20_000_001)
    assert sc.stamp_to_ns(*sc.ns_to_stamp(987_654_321_012)) == 987_654_321_012
    with pytest.raises(sc.InputError, match='stamp_ns'):
        sc.ns_to_stamp(-1)
