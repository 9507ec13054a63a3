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
def test_record_then_replay_reproduces_the_live_models_and_forecast_errors(
        tmp_path, storage, capsys):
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
    # The live predictor's forecast errors too (its defaults: the filtered start).
    recorded = replay.recorded_forecast_errors(bag_path)
    assert len(recorded) == 245 and recorded.undecodable == 0
    errors = replay.compare_models(result.forecast_errors, recorded)
    assert errors['compared'] == errors['identical'] == 245, errors
    # From the command line, with the live run's params files; another start state differs.
    assert replay.main([str(bag_path)]) == 0
    out = capsys.readouterr().out
    assert 'start state filtered' in out
    assert 'forecast errors compared with the bag: 245/245 bit-identical' in out, out
    assert replay.main([str(bag_path), '--start-state', 'measured']) == 1
    out = capsys.readouterr().out
    assert 'models compared with the bag: 250/250 bit-identical' in out, out
    assert 'DIFFERENCE: the replay does not reproduce the recorded forecast errors' in out, out


def test_replay_command_line_reports_identity(tmp_path, capsys, monkeypatch):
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
    # The replay runs, but a bag without models gives nothing to compare: status 1. From any
    # working directory: the default params files are the package's, not ./config's.
    monkeypatch.chdir(tmp_path)
    assert replay.main([str(path)]) == 1
    out = capsys.readouterr().out
    assert 'replayed 80 samples from /engine1/sample' in out
    assert '80 models' in out
    assert 'no recorded models' in out and 'nothing was compared' in out


def test_replay_takes_the_predictor_settings_of_the_live_run(tmp_path):
    guard = replay.GuardSettings()
    params = tmp_path / 'predictor.yaml'
    params.write_text(yaml.safe_dump({'/**/predictor': {'ros__parameters': {
        'horizon': 3, 'window': 400, 'start_state': 'measured',
        'observer_matching_samples': 50, 'diagnostics_period_s': 1.0}}}))
    stage = replay.predictor_stage(str(params), guard)
    assert (stage.horizon, stage.window, stage.start_state) == (3, 400, 'measured')
    assert stage.observer_settings[0] == 50
    # The command line's --horizon and --start-state win over the file.
    stage = replay.predictor_stage(str(params), guard, horizon=7, start_state='filtered')
    assert (stage.horizon, stage.start_state) == (7, 'filtered')
    assert replay.predictor_stage(None, guard).start_state == 'filtered'
    with pytest.raises(replay.InputError, match='does not exist'):
        replay.predictor_stage(str(tmp_path / 'missing.yaml'), guard)
    params.write_text(yaml.safe_dump({'/**/predictor': {'ros__parameters': {
        'start_state': 'kalman'}}}))
    with pytest.raises(replay.InputError, match='start_state must be one of'):
        replay.predictor_stage(str(params), guard)


def test_recorded_forecast_errors_are_read_and_bad_ones_counted(tmp_path):
    path = tmp_path / 'bag'
    joint_state = bag.message_class(replay.JOINT_STATE)
    header = bag.message_class('std_msgs/msg/Header')
    time_msg = bag.message_class('builtin_interfaces/msg/Time')

    def message(names, values):
        return bag.serialize(joint_state(
            header=header(stamp=time_msg(sec=1, nanosec=0), frame_id=''), name=names,
            position=np.asarray(values, dtype=float), velocity=np.zeros(0),
            effort=np.zeros(0)), replay.JOINT_STATE)
    with bag.BagWriter(path) as writer:
        writer.add_topic('/e/forecast_error', replay.JOINT_STATE)
        writer.write('/e/forecast_error', 1, message(['sample_index', 'horizon', 'ng'],
                                                     [4.0, 5.0, 0.25]))
        writer.write('/e/forecast_error', 2, message(['horizon', 'sample_index', 'ng'],
                                                     [5.0, 5.0, 0.5]))
        writer.write('/e/forecast_error', 3, b'\x00\x01\x00\x00\x07')
    errors = replay.recorded_forecast_errors(path)
    assert list(errors) == [4] and errors[4].tolist() == [5.0, 0.25]
    assert errors.undecodable == 2
    assert replay.recorded_forecast_errors(path, '/other/forecast_error') == {}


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
