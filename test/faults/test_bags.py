"""
Fault injection, items 3 and 8: bags survive kill -9, damaged bags are refused in one line.

recover_bag rebuilds what killed recorders left; replay_bag and recover_bag refuse damaged
bags with status 2; a recorder facing a type it cannot store skips it and records the rest.
"""

import subprocess
import sys

from bag_killer import LATE_S, passed, record_and_kill
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import bag, bag_recovery, replay
from lpv_ident.ros.model_codec import encode_model
from lpv_ident.ros.qos import SAMPLE_PUB_QOS
from lpv_ident.ros.stages import IdentifierStage
from nav_msgs.msg import Goals
from node_suite import sample_message
import numpy as np
import pytest
from ros_helpers import engine_like_rows, NodeProcess, private_domain_id, Probe, REPO
from sensor_msgs.msg import JointState
import yaml

JOINT_STATE = 'sensor_msgs/msg/JointState'
BAG_KILL_TRIES = 10


@pytest.mark.ros
def test_recorders_killed_at_random_moments_leave_recoverable_bags(tmp_path):
    records = record_and_kill(tmp_path, BAG_KILL_TRIES, seed=3)
    assert len(records) == BAG_KILL_TRIES
    failures = [r for r in records if not passed(r)]
    assert not failures, failures
    # Nothing older than the last second was lost.
    assert all(r['oldest_lost_age_s'] < LATE_S for r in records), records
    for record in records:
        path = tmp_path / record['bag']
        info = yaml.safe_load((path / 'metadata.yaml').read_text())
        info = info['rosbag2_bagfile_information']
        assert info['version'] == 9 and info['message_count'] == record['messages']


def write_samples(path, storage, n, flush_every=None):
    """Write n sample messages with the bag module, flushing every ``flush_every``."""
    joint_state = bag.message_class(JOINT_STATE)
    header = bag.message_class('std_msgs/msg/Header')
    time_msg = bag.message_class('builtin_interfaces/msg/Time')
    rows = engine_like_rows(n, seed=3)
    writer = bag.BagWriter(path, storage=storage)
    writer.add_topic('/sample', JOINT_STATE)
    for k, row in enumerate(rows):
        live = sample_message(k, row)
        msg = joint_state(header=header(stamp=time_msg(sec=live.header.stamp.sec,
                                                       nanosec=live.header.stamp.nanosec),
                                        frame_id=''),
                          name=list(live.name), position=np.asarray(live.position),
                          velocity=np.zeros(0), effort=np.zeros(0))
        writer.write('/sample', 1000 + k, bag.serialize(msg, JOINT_STATE))
        if flush_every and (k + 1) % flush_every == 0:
            writer.flush()
    return writer


def test_a_cut_mcap_keeps_its_whole_chunks(tmp_path):
    path = tmp_path / 'cut'
    writer = write_samples(path, 'mcap', 100, flush_every=25)
    writer.close()
    storage = path / 'cut.mcap'
    data = storage.read_bytes()
    # Cut inside the last chunk: 75 messages in three whole chunks remain.
    storage.write_bytes(data[:int(len(data) * 0.85)])
    (path / 'metadata.yaml').unlink()
    report = bag_recovery.recover(path)
    assert report.counts == {'/sample': 75} and report.bytes_dropped > 0
    ks = [int(bag.deserialize(m.rawdata, JOINT_STATE).position[0])
          for m in bag.read_messages(path)]
    assert ks == list(range(75))
    assert (path / 'cut.mcap.damaged').is_file()
    assert bag_recovery.recover(path).already_complete   # a second run changes nothing


def run_tool(module, *args):
    return subprocess.run([sys.executable, '-m', module, *map(str, args)], cwd=str(REPO),
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('damage', ['garbage metadata', 'truncated storage', 'no metadata',
                                    'random storage', 'missing'])
def test_damaged_bags_give_one_clear_line_and_status_2(tmp_path, damage):
    path = tmp_path / 'bag'
    write_samples(path, 'mcap', 60).close()
    storage = path / 'bag.mcap'
    if damage == 'garbage metadata':
        (path / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')
    elif damage == 'truncated storage':
        storage.write_bytes(storage.read_bytes()[:-200])
    elif damage == 'no metadata':
        (path / 'metadata.yaml').unlink()
    elif damage == 'random storage':
        storage.write_bytes(np.random.default_rng(0).bytes(5000))
        (path / 'metadata.yaml').unlink()
    else:
        path = tmp_path / 'nowhere'
    result = run_tool('lpv_ident.ros.replay', path, '--params-file', '')
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.count('\n') == 1 and str(path) in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr
    recovered = run_tool('lpv_ident.ros.bag_recovery', path)
    if damage in ('random storage', 'missing'):
        assert recovered.returncode == 2 and recovered.stderr.count('\n') == 1
    else:
        assert recovered.returncode == 0, recovered.stderr
        assert sum(1 for _ in bag.read_messages(path)) > 0


def test_replay_bag_fails_on_one_flipped_byte_in_a_recorded_model(tmp_path):
    rows = engine_like_rows(40, seed=3)   # those write_samples writes
    multi = bag.message_class(replay.MULTI_ARRAY)
    layout_cls = bag.message_class('std_msgs/msg/MultiArrayLayout')
    dim_cls = bag.message_class('std_msgs/msg/MultiArrayDimension')
    paths = {}
    for flip in (False, True):
        path = tmp_path / f'bag_{flip}'
        writer = write_samples(path, 'sqlite3', 40)
        writer.add_topic('/model', replay.MULTI_ARRAY)
        stage = IdentifierStage(MLOSELM(IdentifierConfig()))
        for k, row in enumerate(rows):
            live = sample_message(k, row)
            out = stage.process(live.name, live.position, k * 20_000_000)
            if out.model is None:
                continue
            layout, data = encode_model(out.model)
            raw = bytearray(bag.serialize(multi(
                layout=layout_cls(dim=[dim_cls(label=d.label, size=d.size, stride=d.stride)
                                       for d in layout], data_offset=0),
                data=np.asarray(data)), replay.MULTI_ARRAY))
            if flip and k == 20:
                raw[-3] ^= 0x01   # the last bytes are model values (g_p)
            writer.write('/model', 2000 + k, bytes(raw))
        writer.close()
        paths[flip] = path
    assert replay.main([str(paths[False]), '--params-file', '']) == 0
    assert replay.main([str(paths[True]), '--params-file', '']) == 1


@pytest.mark.ros
def test_the_recorder_skips_a_type_it_cannot_store_and_records_the_rest(tmp_path):
    domain = private_domain_id()
    probe = Probe(domain)
    path = tmp_path / 'bag'
    recorder = NodeProcess('recorder_node', domain, ['-p', f'bag_path:={path}',
                                                     '-p', 'topics:=[sample, goals]'])
    try:
        goals = probe.node.create_publisher(Goals, 'goals', 10)   # not a type rosbags knows
        samples = probe.node.create_publisher(JointState, 'sample', SAMPLE_PUB_QOS)
        diagnostics = probe.collect(DiagnosticArray, 'diagnostics', 10)
        probe.wait_subscribers(samples, 1)
        rows = engine_like_rows(30, seed=1)
        for k, row in enumerate(rows):
            samples.publish(sample_message(k, row))
            goals.publish(Goals())
            probe.executor.spin_once(timeout_sec=0.005)

        def reported():
            for array in reversed(diagnostics):
                values = {kv.key: kv.value for kv in array.status[0].values}
                if values.get('count./sample') == '30':
                    return (values.get('skipped_topics') == '1'
                            and array.status[0].level == DiagnosticStatus.WARN)
            return False
        probe.spin_until(reported, what='30 samples stored, 1 topic skipped with a WARN')
        assert recorder.alive(), recorder.output
        assert 'not recording /goals' in recorder.output
        assert recorder.stop() == 0, recorder.output
    finally:
        recorder.close()
        probe.close()
    assert bag.bag_topics(path) == {'/sample': JOINT_STATE}
    assert sum(1 for _ in bag.read_messages(path)) == 30
