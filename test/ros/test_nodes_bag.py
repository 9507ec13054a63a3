"""Recorder node and offline replay: a recorded bag is complete and replays to the same models."""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import bag, replay
from lpv_ident.ros.stages import IdentifierStage
from node_suite import sample_message, Suite
import numpy as np
import pytest
from ros_helpers import engine_like_rows, NodeProcess
import yaml

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_record_then_replay_reproduces_the_live_models(tmp_path, storage):
    bag_path = tmp_path / 'run'
    s = Suite(tmp_path)
    try:
        # sample_last: the recorder takes the samples only once its other topics have been
        # matched for a moment, so the third sample subscriber below means it is all ears.
        recorder = s.start('recorder_node', ['-p', f'bag_path:={bag_path}',
                                             '-p', f'storage:={storage}',
                                             '-p', 'topics:=[sample, model, forecast_error]',
                                             '-p', 'sample_last:=true'])
        s.wait_ready(3)
        node = s.probe.node
        s.probe.spin_until(lambda: node.count_subscribers('/model') >= 3,
                           what='recorder on /model')
        s.probe.spin_until(lambda: node.count_subscribers('/forecast_error') >= 2,
                           what='recorder on /forecast_error')
        # forecast_error is volatile: what the predictor sends before the recorder's reader
        # has matched its writer never reaches the bag. Wait for the match itself.
        s.probe.spin_until(lambda: (s.diagnostics_of('recorder') or {}).get(
            'matched./forecast_error') == '1', what='the recorder matched on /forecast_error')
        rows = engine_like_rows(250, seed=8)
        s.publish(sample_message(k, row, stream_id=5) for k, row in enumerate(rows))
        s.probe.spin_until(lambda: len(s.models) == 250, what='all models')
        s.probe.spin_until(lambda: len(s.errors) == 245, what='all forecast errors')
        expected = {'count./sample': '250', 'count./model': '250',
                    'count./forecast_error': '245'}

        def stored():
            diag = s.diagnostics_of('recorder')
            return diag is not None and all(diag.get(k) == v for k, v in expected.items())
        try:
            s.probe.spin_until(stored, what=f'recorder counts {expected}')
        except AssertionError as exc:
            raise AssertionError(f'{exc}; last recorder diagnostics '
                                 f'{s.diagnostics_of("recorder")}; output:\n'
                                 f'{recorder.output}') from exc
        assert recorder.stop() == 0, recorder.output
        assert 'closed' in recorder.output
    finally:
        s.close()
    info = yaml.safe_load((bag_path / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == storage
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {'/sample': 250, '/model': 250, '/forecast_error': 245}
    model_qos = [t['topic_metadata']['offered_qos_profiles'] for t in
                 info['topics_with_message_count'] if t['topic_metadata']['name'] == '/model']
    assert model_qos[0][0]['durability'] == 'transient_local'

    result = replay.replay(bag_path, IdentifierStage(MLOSELM(IdentifierConfig())))
    assert result.n_samples == 250 and len(result.models) == 250
    assert result.n_errors == 245
    cmp = replay.compare_models(result.models, replay.recorded_models(bag_path))
    assert cmp['compared'] == 250 and cmp['identical'] == 250, cmp
    assert cmp['only_recorded'] == [] and cmp['only_replayed'] == []


def test_replay_command_line_reports_identity(tmp_path, capsys):
    # A bag written by the bag module alone (no nodes) from the live message layout.
    rows = engine_like_rows(80, seed=2)
    path = tmp_path / 'bag'
    joint_state = bag.message_class(replay.JOINT_STATE)
    header = bag.message_class('std_msgs/msg/Header')
    time_msg = bag.message_class('builtin_interfaces/msg/Time')
    with bag.BagWriter(path) as writer:
        writer.add_topic('/engine1/sample', replay.JOINT_STATE)
        for k, row in enumerate(rows):
            live = sample_message(k, row)
            msg = joint_state(
                header=header(stamp=time_msg(sec=live.header.stamp.sec,
                                             nanosec=live.header.stamp.nanosec), frame_id=''),
                name=list(live.name), position=np.asarray(live.position),
                velocity=np.zeros(0), effort=np.zeros(0))
            writer.write('/engine1/sample', k, bag.serialize(msg, replay.JOINT_STATE))
    # The replay runs, but a bag without models gives nothing to compare: status 1.
    assert replay.main([str(path), '--params-file', '']) == 1
    out = capsys.readouterr().out
    assert 'replayed 80 samples from /engine1/sample' in out
    assert '80 models' in out
    assert 'no recorded models' in out and 'nothing was compared' in out


def test_recorder_refuses_an_existing_bag_path(tmp_path):
    from ros_helpers import private_domain_id
    (tmp_path / 'taken').mkdir()
    proc = NodeProcess('recorder_node', private_domain_id(),
                       ['-p', f'bag_path:={tmp_path / "taken"}'])
    try:
        assert proc.wait() == 2
        assert "parameter 'bag_path'" in proc.output
    finally:
        proc.close()
