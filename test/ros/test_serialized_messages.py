"""
Messages as bytes (lpv_ident.ros.cdr, lpv_ident.ros.sample_serialized) against rclpy's own CDR.

rclpy's serializer is the reference: what the writers produce must deserialize to the intended
message, and the readers must read what rclpy (with its uninitialized padding) writes. The
serialized sample decoder must accept and reject exactly like decode_sample, reason and message.
"""

import math

from builtin_interfaces.msg import Duration
from lpv_ident.ros import cdr, sample_codec as sc
from lpv_ident.ros.sample_serialized import SerializedSampleDecoder, SerializedSampleEncoder
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

REQUIRED = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps')


def joint_state_bytes(names, positions, stamp_ns=0, frame_id='', velocity=()):
    """Serialize a JointState with rclpy (the reference serializer)."""
    msg = JointState(name=list(names), position=list(positions), velocity=list(velocity))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame_id
    return serialize_message(msg)


@pytest.mark.parametrize('names', [[], ['a'], ['ab', 'c'], ['sample_index', 'stream_id', 'ng']])
def test_joint_state_writer_output_is_what_rclpy_reads(names):
    positions = np.arange(len(names)) * 1.25 - 3.0
    raw = cdr.JointStateWriter(names).serialize(1_234_567_890_123, positions)
    msg = deserialize_message(raw, JointState)
    assert list(msg.name) == names
    assert list(msg.position) == list(positions)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1234, 567_890_123)
    assert list(msg.velocity) == [] and list(msg.effort) == [] and msg.header.frame_id == ''
    assert cdr.header_stamp_ns(raw) == 1_234_567_890_123


def test_joint_state_reader_reads_rclpy_bytes_and_reparses_a_new_layout():
    reader = cdr.JointStateReader()
    first = joint_state_bytes(['x', 'yy'], [1.0, 2.0], 5, frame_id='base')
    names, positions, stamp = reader.read(first)
    assert (names, list(positions), stamp) == (('x', 'yy'), [1.0, 2.0], 5)
    names, positions, _ = reader.read(joint_state_bytes(['x', 'yy'], [3.0, 4.0], 6,
                                                        velocity=[9.0]))
    assert list(positions) == [3.0, 4.0]
    names, positions, _ = reader.read(joint_state_bytes(['zzz'], [7.0], 7))
    assert names == ('zzz',) and list(positions) == [7.0]


@pytest.mark.parametrize('raw, match', [
    (b'\x00\x01\x00\x00' + b'\x00' * 4, 'truncated'),
    (b'\x00\x00\x00\x00' + b'\x00' * 12, 'little-endian'),
    (b'\x00\x01\x00\x00' + b'\x00' * 8 + b'\xff' * 8, 'truncated|malformed'),
])
def test_joint_state_reader_rejects_bad_bytes(raw, match):
    with pytest.raises(cdr.CdrError, match=match):
        cdr.JointStateReader().read(raw)


def test_truncated_positions_are_refused_after_the_layout_is_known():
    reader = cdr.JointStateReader()
    raw = cdr.JointStateWriter(['a', 'b']).serialize(0, [1.0, 2.0])
    reader.read(raw)
    with pytest.raises(cdr.CdrError, match='truncated'):
        reader.read(raw[:-12])


def test_multi_array_writer_and_reader_against_rclpy():
    dims = [('version', 1, 0), ('A[2,2]:x,y', 4, 1)]
    data = np.array([2.0, 1.0, -2.0, 0.5, 1e-300])
    raw = cdr.MultiArrayWriter(dims).serialize(data)
    msg = deserialize_message(raw, Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == dims
    assert list(msg.data) == list(data) and msg.layout.data_offset == 0
    reference = Float64MultiArray(data=list(data))
    reference.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                            for label, size, stride in dims]
    reader = cdr.MultiArrayReader()
    for payload in (serialize_message(reference), raw):
        read_dims, values = reader.read(payload)
        assert [tuple(d) for d in read_dims] == dims and list(values) == list(data)
    with pytest.raises(cdr.CdrError, match='5 values'):
        cdr.MultiArrayWriter(dims).serialize(data[:4])


def test_trajectory_writer_output_is_what_rclpy_reads():
    names = ['ng_pct', 'np_pct', 'p3_kpa']
    durations = [20_000_000 * j for j in range(1, 6)] + [1_500_000_000]
    rows = np.arange(18.0).reshape(6, 3) + 0.5
    raw = cdr.TrajectoryWriter(names, durations).serialize(987_654_321, rows)
    msg = deserialize_message(raw, JointTrajectory)
    assert list(msg.joint_names) == names and len(msg.points) == 6
    assert msg.header.stamp.nanosec == 987_654_321
    for row, duration, point in zip(rows, durations, msg.points):
        assert list(point.positions) == list(row)
        assert point.time_from_start == Duration(sec=duration // 10**9,
                                                 nanosec=duration % 10**9)
        assert not point.velocities and not point.accelerations and not point.effort
    reference = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=list(row)) for row in rows])
    assert len(raw) <= len(serialize_message(reference))


def _sample_bytes(names, positions, stamp_ns=40_000_000):
    return joint_state_bytes(names, positions, stamp_ns)


GOOD = (['sample_index', 'stream_id', 'ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps',
         'altitude_m'], [7.0, 99.0, 85.0, 100.0, 900.0, 820.0, 0.04, 1500.0])


def test_decoder_gives_what_decode_sample_gives():
    decoder = SerializedSampleDecoder()
    for shift in (0.0, 1.0):   # the second message reuses the cached layout
        names, positions = GOOD[0], [GOOD[1][0] + shift] + GOOD[1][1:]
        fast = decoder.decode(_sample_bytes(names, positions), REQUIRED)
        slow = sc.decode_sample(names, positions, 40_000_000, REQUIRED)
        assert (fast.k, fast.stamp_ns, fast.stream_id, fast.values) == (
            slow.k, slow.stamp_ns, slow.stream_id, slow.values)
        for wanted in (REQUIRED, ('wf_kgps',), ['t44_k', 'ng_pct']):
            np.testing.assert_array_equal(fast.vector(wanted), slow.vector(wanted))
    for hidden in (['sample_index'], ['stream_id'], ['no_such']):
        with pytest.raises(KeyError):
            fast.vector(hidden)


@pytest.mark.parametrize('names, positions', [
    (['sample_index', 'ng_pct'], [1.0]),
    (['sample_index', 'ng'], [1.0, 80.0]),
    (['ng_pct', 'ng_pct'], [80.0, 81.0]),
    (['ng_pct'], [80.0]),
    (['sample_index', 'ng_pct'], [1.5, 80.0]),
    (['sample_index', 'ng_pct'], [-1.0, 80.0]),
    (['sample_index', 'ng_pct'], [math.nan, 80.0]),
    (['sample_index', 'ng_pct'], [2.0 ** 53, 80.0]),
    (['sample_index', 'ng_pct'], [1.0, math.inf]),
    (['sample_index', 'stream_id', 'ng_pct'], [1.0, 0.5, 80.0]),
    (['sample_index', 'stream_id', 'ng_pct'], [1.0, math.nan, 80.0]),
    (['sample_index', 'stream_id', 'ng_pct'], [1.0]),      # fewer positions than names
])
def test_decoder_rejects_exactly_like_decode_sample(names, positions):
    with pytest.raises(sc.SampleError) as expected:
        sc.decode_sample(names, positions, 0, required=('ng_pct',))
    decoder = SerializedSampleDecoder()
    decoder.decode(_sample_bytes(['sample_index', 'ng_pct'], [0.0, 80.0]), ('ng_pct',))
    for _ in range(2):   # uncached, then cached layout
        with pytest.raises(sc.SampleError) as got:
            decoder.decode(_sample_bytes(names, positions, 0), ('ng_pct',))
        assert (got.value.reason, str(got.value)) == (expected.value.reason, str(expected.value))


def test_undecodable_bytes_are_rejected_as_malformed():
    with pytest.raises(sc.SampleError) as err:
        SerializedSampleDecoder().decode(b'\x00\x01\x00\x00\x01', REQUIRED)
    assert err.value.reason == 'malformed'


def test_encoder_writes_the_sample_layout_of_encode_sample():
    values = {'ng_pct': 85.0, 'np_pct': 100.0, 'p3_kpa': 900.0}
    encoder = SerializedSampleEncoder(list(values), stream_id=42)
    raw = encoder.encode(12, 240_000_000, list(values.values()))
    msg = deserialize_message(raw, JointState)
    names, positions = sc.encode_sample(12, values, stream_id=42)
    assert list(msg.name) == names and list(msg.position) == positions
    assert msg.header.stamp.nanosec == 240_000_000
    with pytest.raises(sc.SampleError, match='p3_kpa'):
        encoder.encode(13, 0, [85.0, 100.0, math.nan])
    with pytest.raises(sc.SampleError, match='sample_index'):
        encoder.encode(-1, 0, [85.0, 100.0, 900.0])
