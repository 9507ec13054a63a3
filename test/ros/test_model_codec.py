"""Tests for lpv_ident.ros.model_codec: exact round trip, physical sections, malformed layouts."""

from types import SimpleNamespace

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import model_codec as mc
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest
from sample_rows import engine_like_rows


@pytest.fixture(scope='module')
def model():
    ident = MLOSELM(IdentifierConfig())
    for k, row in enumerate(engine_like_rows(200, seed=3)):
        result = ident.step(k, row[:2], row[2:3], row[3:], t_s=0.02 * k)
        assert result.accepted, result.detail
    assert ident.model is not None
    return ident.model


def as_message(layout, data):
    """Shape a Float64MultiArray-like object from the codec output."""
    dims = [SimpleNamespace(label=d.label, size=d.size, stride=d.stride) for d in layout]
    return SimpleNamespace(layout=SimpleNamespace(dim=dims, data_offset=0), data=data)


def test_round_trip_is_bit_exact(model):
    layout, data = mc.encode_model(model)
    back = mc.decode_model(as_message(layout, data))
    assert_same_model(back, model)
    assert model.health is not None and back.health.reasons == model.health.reasons
    assert (back.k, back.t_s, back.alpha, back.alpha_norm) == (
        model.k, model.t_s, model.alpha, model.alpha_norm)
    for name in 'ABCD':
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert back.state_names == ('ng_pct', 'np_pct')
    assert back.input_names == ('wf_kgps',)
    assert back.output_names == ('p3_kpa', 't44_k')
    assert model.scheduling_name == back.scheduling_name == 'ng_pct'
    np.testing.assert_array_equal(back.normalizer.d_min, model.normalizer.d_min)
    np.testing.assert_array_equal(back.normalizer.d_max, model.normalizer.d_max)


def test_a_decoded_model_brings_its_physical_sections_and_they_equal_the_conversion(model):
    layout, data = mc.encode_model(model)
    back = mc.decode_model(as_message(layout, data))
    assert back.physical is not None            # no conversion needed by the consumer
    fresh = mc.decode_model(as_message(layout, data), allow_non_finite=True)
    assert fresh.physical is None               # converted on demand when NaN may be in it
    for a, b, c in zip(back.physical.__dict__.values(), fresh.to_physical().__dict__.values(),
                       model.to_physical().__dict__.values()):
        np.testing.assert_array_equal(a, b)     # bit for bit: the same conversion
        np.testing.assert_array_equal(a, c)
    assert fresh.to_physical() is fresh.to_physical()   # computed once, then kept
    # A NaN in the normalized A shows in the conversion of a lenient decode.
    values = data.copy()
    values[_index(layout, 'A')] = np.nan
    lenient = mc.decode_model(as_message(layout, values), allow_non_finite=True)
    assert np.isnan(lenient.to_physical().A).any()


def test_layout_names_every_section_in_order(model):
    layout, data = mc.encode_model(model)
    labels = [d.label for d in layout]
    assert labels == ['version', 'k', 't_s', 'alpha:ng_pct', 'alpha_norm',
                      'A[2,2]', 'B[2,1]', 'C[4,2]', 'D[4,1]', 'f[2]', 'g[4]',
                      'x_range[2,2]:ng_pct,np_pct', 'u_range[1,2]:wf_kgps',
                      'o_range[2,2]:p3_kpa,t44_k',
                      'A_p[2,2]', 'B_p[2,1]', 'C_p[4,2]', 'D_p[4,1]', 'f_p[2]', 'g_p[4]',
                      'valid', 'health_bits', 'excitation',
                      'error_pct[4]:ng_pct,np_pct,p3_kpa,t44_k']
    offsets = np.cumsum([0] + [d.size for d in layout])
    assert [d.stride for d in layout] == offsets[:-1].tolist()
    assert data.size == offsets[-1] == 70
    a_dim = layout[labels.index('A[2,2]')]
    # Row-major: data[off + i*cols + j] = A[i, j].
    assert data[a_dim.stride + 1 * 2 + 0] == model.A[1, 0]
    assert mc.index_table(model)[5] == ('A[2,2]', a_dim.stride, 4)


def test_physical_sections_simulate_like_the_normalized_model(model):
    layout, data = mc.encode_model(model)
    sec = {s.name: s for s in mc.parse_layout(as_message(layout, data).layout.dim)}

    def get(name):
        return data[sec[name].offset:sec[name].offset + sec[name].size].reshape(sec[name].shape)

    x = np.array([91.0, 100.2])
    u = np.array([0.11])
    norm = model.normalizer
    x_bar = (x - norm.center[:2]) / norm.half_span[:2]
    u_bar = (u - norm.center[2:3]) / norm.half_span[2:3]
    f, g = model.offsets
    assert np.any(f != 0.0) and np.any(g != 0.0)   # product mode: the bias group's offsets
    x_next = (model.A @ x_bar + model.B @ u_bar + f) * norm.half_span[:2] + norm.center[:2]
    np.testing.assert_allclose(get('A_p') @ x + get('B_p') @ u + get('f_p'), x_next,
                               rtol=1e-12)
    sy = np.r_[norm.half_span[:2], norm.half_span[3:]]
    cy = np.r_[norm.center[:2], norm.center[3:]]
    y = (model.C @ x_bar + model.D @ u_bar + g) * sy + cy
    np.testing.assert_allclose(get('C_p') @ x + get('D_p') @ u + get('g_p'), y, rtol=1e-12)


def test_decodes_a_real_float64multiarray(model):
    std_msgs = pytest.importorskip('std_msgs.msg')
    layout, data = mc.encode_model(model)
    msg = std_msgs.Float64MultiArray()
    msg.layout.dim = [std_msgs.MultiArrayDimension(label=d.label, size=d.size, stride=d.stride)
                      for d in layout]
    msg.data = data.tolist()
    back = mc.decode_model(msg)
    np.testing.assert_array_equal(back.B, model.B)


def _index(layout, name):
    return next(i for i, d in enumerate(layout) if d.label.split('[')[0].split(':')[0] == name)


def _corrupt(layout, data, what):
    layout = list(layout)
    data = data.copy()
    if what == 'label':
        layout[5] = layout[5]._replace(label='A[2x2]')
    elif what == 'size':
        layout[5] = layout[5]._replace(size=3)
    elif what == 'stride':
        layout[6] = layout[6]._replace(stride=0)
    elif what == 'short':
        data = data[:-1]
    elif what == 'nan':
        data[7] = np.nan
    elif what == 'missing':
        layout = layout[:-6]
        data = data[:sum(d.size for d in layout)]
    elif what == 'version':
        data[0] = 3.0
    elif what == 'shape':
        i = _index(layout, 'x_range')
        layout[i] = layout[i]._replace(label='x_range[2,2]:ng_pct')
    elif what == 'health':
        data[layout[_index(layout, 'valid')].stride] = 1.0
        data[layout[_index(layout, 'health_bits')].stride] = 2.0   # error_high, yet valid
    return as_message(layout, data)


@pytest.mark.parametrize('what, match', [
    ('label', 'is not name'),
    ('size', 'has size 3'),
    ('stride', 'expected offset'),
    ('short', 'layout describes'),
    ('nan', "non-finite values in \\['A'\\]"),
    ('version', 'format version 3'),
    ('shape', 'signal names need'),
    ('health', 'health is inconsistent'),
])
def test_malformed_models_are_rejected(model, what, match):
    layout, data = mc.encode_model(model)
    with pytest.raises(InputError, match=match):
        mc.decode_model(_corrupt(layout, data, what))


def test_missing_physical_sections_are_optional_but_core_ones_are_not(model):
    layout, data = mc.encode_model(model)
    back = mc.decode_model(_corrupt(layout, data, 'missing'))
    np.testing.assert_array_equal(back.D, model.D)
    msg = as_message(layout[:5], data[:5])
    with pytest.raises(InputError, match='lacks sections'):
        mc.decode_model(msg)


def test_sections_in_another_order_decode_the_same(model):
    # A third-party encoder may order the sections differently: move u_range to the end.
    layout, data = mc.encode_model(model)
    order = [i for i, d in enumerate(layout) if not d.label.startswith('u_range')]
    order.append(next(i for i, d in enumerate(layout) if d.label.startswith('u_range')))
    new_layout, chunks, offset = [], [], 0
    for i in order:
        dim = layout[i]
        chunks.append(data[dim.stride:dim.stride + dim.size])
        new_layout.append(dim._replace(stride=offset))
        offset += dim.size
    back = mc.decode_model(as_message(new_layout, np.concatenate(chunks)))
    np.testing.assert_array_equal(back.normalizer.d_min, model.normalizer.d_min)
    np.testing.assert_array_equal(back.normalizer.d_max, model.normalizer.d_max)
    np.testing.assert_array_equal(back.B, model.B)


def test_a_cached_layout_still_rejects_bad_values(model):
    # The layout is parsed once; every message's values are still checked.
    layout, data = mc.encode_model(model)
    mc.decode_model(as_message(layout, data))
    for what, match in (('nan', 'non-finite'), ('version', 'format version')):
        with pytest.raises(InputError, match=match):
            mc.decode_model(_corrupt(layout, data, what))
    changed = data.copy()
    x_range = next(d for d in layout if d.label.startswith('x_range'))
    changed[x_range.stride] -= 1.0   # another d_min of ng: a new normalizer, not the cached one
    back = mc.decode_model(as_message(layout, changed))
    assert not np.array_equal(back.normalizer.d_min, model.normalizer.d_min)


def serialized(layout, data):
    """Return the CDR bytes rclpy sends for this layout and data."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=d.label, size=d.size, stride=d.stride)
                      for d in layout]
    msg.data = [float(v) for v in data]
    return serialize_message(msg)


def assert_same_model(a, b):
    assert (a.k, a.t_s, a.alpha, a.alpha_norm, a.scheduling_name) == (
        b.k, b.t_s, b.alpha, b.alpha_norm, b.scheduling_name)
    for name in 'ABCD':
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for x, y in zip(a.offsets, b.offsets):
        np.testing.assert_array_equal(x, y)
    assert (a.health is None) == (b.health is None)
    if a.health is not None:
        assert (a.health.valid, a.health.reasons, a.health.excitation) == (
            b.health.valid, b.health.reasons, b.health.excitation)
        np.testing.assert_array_equal(a.health.error_pct, b.health.error_pct)
    np.testing.assert_array_equal(a.normalizer.d_min, b.normalizer.d_min)
    np.testing.assert_array_equal(a.normalizer.d_max, b.normalizer.d_max)
    assert (a.state_names, a.input_names, a.output_names) == (
        b.state_names, b.input_names, b.output_names)


def test_serialized_decoder_matches_the_message_decoder_and_reuses_the_layout(model):
    layout, data = mc.encode_model(model)
    decoder = mc.SerializedModelDecoder()
    assert_same_model(decoder.decode(serialized(layout, data)), model)
    later = data.copy()
    later[1] += 7.0                    # k
    later[5:9] *= 0.5                  # A
    expected = mc.decode_model(as_message(layout, later))
    assert_same_model(decoder.decode(serialized(layout, later)), expected)
    # A layout without the physical sections: parsed anew, still right.
    short = layout[:-6]
    short_data = data[:sum(d.size for d in short)]
    assert_same_model(decoder.decode(serialized(short, short_data)),
                      mc.decode_model(as_message(short, short_data)))
    assert_same_model(decoder.decode(serialized(layout, data)), model)


@pytest.mark.parametrize('what, match', [
    ('nan', 'non-finite'),
    ('version', 'format version 3'),
    ('shape', 'signal names need'),
    ('truncated', 'truncated'),
    ('big_endian', 'little-endian'),
    ('garbage', 'truncated|malformed'),
])
def test_serialized_decoder_rejects_bad_payloads(model, what, match):
    layout, data = mc.encode_model(model)
    decoder = mc.SerializedModelDecoder()
    decoder.decode(serialized(layout, data))     # the layout is cached now
    if what in ('nan', 'version', 'shape'):
        raw = serialized(*_fields(_corrupt(layout, data, what)))
    else:
        raw = serialized(layout, data)
        raw = {'truncated': raw[:-9], 'big_endian': b'\x00\x00' + raw[2:],
               'garbage': raw[:4] + b'\xff' * 12}[what]
    with pytest.raises(InputError, match=match):
        decoder.decode(raw)
    assert_same_model(decoder.decode(serialized(layout, data)), model)   # still works


def _fields(msg):
    dims = [mc.Dimension(d.label, d.size, d.stride) for d in msg.layout.dim]
    return dims, msg.data


def test_version_1_messages_without_offsets_or_health_still_decode(model):
    layout, data = mc.encode_model(model)
    keep = [d for d in layout if d.label.split('[')[0].split(':')[0] not in (
        'f', 'g', 'valid', 'health_bits', 'excitation', 'error_pct')]
    chunks, dims, offset = [], [], 0
    for dim in keep:
        chunks.append(data[dim.stride:dim.stride + dim.size])
        dims.append(dim._replace(stride=offset))
        offset += dim.size
    old = np.concatenate(chunks)
    old[0] = 1.0
    back = mc.decode_model(as_message(dims, old))
    assert back.health is None and back.valid
    np.testing.assert_array_equal(back.offsets[0], np.zeros(2))
    np.testing.assert_array_equal(back.A, model.A)


def test_paper_mode_models_carry_zero_offsets_and_no_health():
    ident = MLOSELM(IdentifierConfig(mode='paper'))
    for k, row in enumerate(engine_like_rows(50, seed=4)):
        ident.step(k, row[:2], row[2:3], row[3:], t_s=0.02 * k)
    layout, data = mc.encode_model(ident.model)
    labels = [d.label.split('[')[0] for d in layout]
    assert 'valid' not in labels and labels[9:11] == ['f', 'g']
    back = mc.decode_model(as_message(layout, data))
    assert back.health is None
    np.testing.assert_array_equal(back.offsets[1], np.zeros(4))
