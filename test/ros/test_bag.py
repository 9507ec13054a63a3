"""Tests for lpv_ident.ros.bag: real rosbag2 files, bytes stored untouched, rosbag2 metadata."""

from lpv_ident.ros import bag
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest
import yaml

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64 = 'std_msgs/msg/Float64'


def _joint_state_bytes(k, values):
    cls = bag.message_class(JOINT_STATE)
    time_cls = bag.message_class('builtin_interfaces/msg/Time')
    header_cls = bag.message_class('std_msgs/msg/Header')
    msg = cls(header=header_cls(stamp=time_cls(sec=k // 50, nanosec=(k % 50) * 20_000_000),
                                frame_id=''),
              name=['sample_index', 'ng_pct'],
              position=np.array([float(k), values], dtype=np.float64),
              velocity=np.zeros(0), effort=np.zeros(0))
    return bag.serialize(msg, JOINT_STATE)


@pytest.mark.parametrize('storage, suffix', [('mcap', '.mcap'), ('sqlite3', '.db3')])
def test_round_trip_keeps_bytes_and_order(tmp_path, storage, suffix):
    rng = np.random.default_rng(4)
    path = tmp_path / 'bag'
    qos = bag.make_qos(history=1, depth=100, reliability=1, durability=2)
    written = []
    with bag.BagWriter(path, storage=storage) as writer:
        writer.add_topic('/engine1/sample', JOINT_STATE, [qos])
        writer.add_topic('/engine1/ng_pct', FLOAT64)
        for k in range(30):
            raw = _joint_state_bytes(k, float(rng.uniform(60, 100)))
            writer.write('/engine1/sample', 1000 + k, raw)
            written.append(('/engine1/sample', 1000 + k, raw))
            if k % 3 == 0:
                raw_f = bag.serialize(bag.message_class(FLOAT64)(data=float(k)), FLOAT64)
                writer.write('/engine1/ng_pct', 1000 + k, raw_f)
                written.append(('/engine1/ng_pct', 1000 + k, raw_f))
    assert sorted(p.name for p in path.iterdir()) == ['bag' + suffix, 'metadata.yaml']
    read = [(m.topic, m.timestamp_ns, m.rawdata) for m in bag.read_messages(path)]
    assert read == written
    only = list(bag.read_messages(path, topics=['/engine1/ng_pct']))
    assert [m.timestamp_ns for m in only] == [1000 + k for k in range(0, 30, 3)]
    decoded = bag.deserialize(only[-1].rawdata, FLOAT64)
    assert decoded.data == 27.0
    assert bag.bag_topics(path) == {'/engine1/sample': JOINT_STATE, '/engine1/ng_pct': FLOAT64}


def test_metadata_is_rosbag2_version_9(tmp_path):
    path = tmp_path / 'bag'
    qos = bag.make_qos(history=1, depth=1, reliability=1, durability=1,
                       deadline_ns=1_500_000_000)
    with bag.BagWriter(path) as writer:
        writer.add_topic('/model', 'std_msgs/msg/Float64MultiArray', [qos])
        writer.write('/model', 5, bag.serialize(
            bag.message_class('std_msgs/msg/Float64MultiArray')(
                layout=bag.message_class('std_msgs/msg/MultiArrayLayout')(dim=[], data_offset=0),
                data=np.array([1.0, 2.0])), 'std_msgs/msg/Float64MultiArray'))
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 1
    topic = info['topics_with_message_count'][0]
    assert topic['message_count'] == 1
    meta = topic['topic_metadata']
    assert meta['type'] == 'std_msgs/msg/Float64MultiArray'
    assert meta['serialization_format'] == 'cdr'
    assert meta['type_description_hash'].startswith('RIHS01_')
    profile = meta['offered_qos_profiles'][0]
    assert profile['durability'] == 'transient_local'
    assert profile['deadline'] == {'sec': 1, 'nsec': 500_000_000}


def test_bytes_from_rclpy_are_stored_untouched(tmp_path):
    serialization = pytest.importorskip('rclpy.serialization')
    from sensor_msgs.msg import JointState
    msg = JointState(name=['sample_index', 'np_pct'], position=[3.0, 100.0 + 1e-13])
    msg.header.stamp.sec = 7
    raw = serialization.serialize_message(msg)
    path = tmp_path / 'bag'
    with bag.BagWriter(path) as writer:
        writer.add_topic('/sample', JOINT_STATE)
        writer.write('/sample', 1, raw)
    (stored,) = list(bag.read_messages(path))
    assert stored.rawdata == raw
    back = serialization.deserialize_message(stored.rawdata, JointState)
    assert list(back.name) == ['sample_index', 'np_pct']
    assert back.position.tolist() == [3.0, 100.0 + 1e-13]
    assert back.header.stamp.sec == 7


@pytest.mark.parametrize('action, match', [
    (lambda w: bag.BagWriter(w.path), 'exists'),
    (lambda w: w.add_topic('/a', 'std_msgs/msg/Float64'), 'already'),
    (lambda w: w.add_topic('/b', 'no_pkg/msg/Nothing'), 'not a known'),
    (lambda w: w.write('/c', 1, b''), 'was not added'),
])
def test_bad_use_is_refused(tmp_path, action, match):
    with bag.BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/a', 'std_msgs/msg/Float64')
        with pytest.raises(Exception, match=match):
            action(writer)


def test_unknown_storage_is_refused(tmp_path):
    with pytest.raises(InputError, match='storage'):
        bag.BagWriter(tmp_path / 'bag', storage='rosbag1')
