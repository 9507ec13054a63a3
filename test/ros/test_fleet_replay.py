"""Replay of a directory of bags in worker processes: combined report, isolation, exit status."""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import bag, fleet_replay, replay
from lpv_ident.ros.cdr import MultiArrayWriter
from lpv_ident.ros.model_codec import encode_model
from lpv_ident.ros.sample_codec import SAMPLE_INDEX
from lpv_ident.ros.sample_serialized import SerializedSampleDecoder, SerializedSampleEncoder
from lpv_ident.ros.stages import IdentifierStage, PredictorStage
import numpy as np
import pytest
from sample_rows import engine_like_rows, ROW_NAMES


def error_message(error, tamper=False):
    """Return the predictor node's forecast_error message of ``error`` as CDR bytes."""
    header = bag.message_class('std_msgs/msg/Header')
    stamp = bag.message_class('builtin_interfaces/msg/Time')(sec=error.stamp_ns // 10**9,
                                                             nanosec=error.stamp_ns % 10**9)
    values = np.array([error.k, error.horizon, *error.error_pct], dtype=float)
    if tamper:
        values[2] += 1e-12
    msg = bag.message_class(replay.JOINT_STATE)(
        header=header(stamp=stamp, frame_id=''), name=[SAMPLE_INDEX, 'horizon', *error.names],
        position=values, velocity=np.zeros(0), effort=np.zeros(0))
    return bag.serialize(msg, replay.JOINT_STATE)


def write_bag(path, seed, with_models=True, tamper=None, with_errors=False, tamper_error=None):
    """
    Write a bag of one engine's samples and (as a recorder stores them) its models.

    ``with_errors`` records the forecast errors too, as the default predictor gives them.
    """
    encoder = SerializedSampleEncoder(ROW_NAMES, stream_id=seed)
    decoder = SerializedSampleDecoder()
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    predictor = PredictorStage(guard=stage.guard.settings)
    writer = None
    with bag.BagWriter(path) as out:
        out.add_topic(f'/{path.name}/sample', replay.JOINT_STATE)
        if with_models:
            out.add_topic(f'/{path.name}/model', replay.MULTI_ARRAY)
        if with_errors:
            out.add_topic(f'/{path.name}/forecast_error', replay.JOINT_STATE)
        for k, row in enumerate(engine_like_rows(150, seed=seed)):
            raw = encoder.encode(k, k * 20_000_000, row)
            out.write(f'/{path.name}/sample', k, raw)
            result = stage.process_serialized(raw, decoder)
            model = result.model
            errors = predictor.add_sample(result.sample)[1] + predictor.add_model(model)[1]
            if with_models:
                layout, data = encode_model(model)
                if k == tamper:
                    data[5] += 1e-12
                writer = writer or MultiArrayWriter(layout)
                out.write(f'/{path.name}/model', k, writer.serialize(data))
            for error in errors if with_errors else ():
                out.write(f'/{path.name}/forecast_error', k,
                          error_message(error, tamper=error.k == tamper_error))


@pytest.fixture
def bags(tmp_path):
    root = tmp_path / 'bags'
    root.mkdir()
    write_bag(root / 'engine01', seed=1)
    write_bag(root / 'engine02', seed=2, with_models=False)
    write_bag(root / 'engine03', seed=3, tamper=77)
    (root / 'notes').mkdir()                         # not a bag: ignored
    broken = root / 'engine04'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not, a, bag]\n')
    return root


def remove_bags(root, *names):
    """Delete the bags ``names`` from ``root`` (the tampered and the broken one)."""
    for name in names:
        for item in (root / name).iterdir():
            item.unlink()
        (root / name).rmdir()


def rows_of(out):
    return {line.split()[0]: line.split() for line in out.splitlines()
            if line.strip().startswith('engine')}


def test_a_directory_of_bags_replays_in_parallel_with_a_combined_report(bags, capsys):
    assert [p.name for p in fleet_replay.find_bags(bags)] == ['engine01', 'engine02',
                                                              'engine03', 'engine04']
    assert fleet_replay.main([str(bags), '--jobs', '2', '--params-file', '']) == 2
    out = capsys.readouterr().out
    rows = rows_of(out)
    assert rows['engine01'][:5] == ['engine01', '150', '0', '150', '150']
    assert rows['engine01'][6] == '150/150'
    assert rows['engine02'][6:8] == ['no', 'models']
    assert rows['engine03'][6] == '149/150'
    assert rows['engine04'][1] == 'FAILED:'
    assert '4 bags (1 failed), 450 samples' in out and 'on 2 worker(s)' in out
    assert 'models identical to the bags: 299/300' in out


def test_parallel_and_sequential_replays_agree_and_match_the_one_bag_replay(bags):
    remove_bags(bags, 'engine03', 'engine04')
    found = fleet_replay.find_bags(bags)
    parallel = fleet_replay.replay_all(found, jobs=2)
    sequential = fleet_replay.replay_all(found, jobs=1)
    for a, b in zip(parallel, sequential):
        assert (a.name, a.samples, a.models, a.forecasts, a.scored, a.compared, a.different,
                a.errors_pct, a.problem) == (b.name, b.samples, b.models, b.forecasts,
                                             b.scored, b.compared, b.different,
                                             b.errors_pct, b.problem)
    alone = replay.replay(found[0], IdentifierStage(MLOSELM(IdentifierConfig())))
    assert parallel[0].scored == alone.n_errors == 145
    means = dict(zip(alone.errors.names, alone.errors.mean_abs()))
    assert {n: m for n, (m, _) in parallel[0].errors_pct.items()} == means
    assert fleet_replay.main([str(bags), '--jobs', '2', '--params-file', '']) == 0
    # Options may come first: their values are not taken for the directory.
    assert fleet_replay.main(['--jobs', '2', '--params-file', '', str(bags)]) == 0


def test_one_bag_is_the_one_bag_replay(bags, capsys):
    assert fleet_replay.main([str(bags / 'engine01'), '--params-file', '']) == 0
    out = capsys.readouterr().out
    assert 'replayed 150 samples from /engine01/sample' in out
    assert '150/150 bit-identical' in out
    assert fleet_replay.main([str(bags / 'engine03'), '--params-file', '']) == 1


def test_the_directory_replay_builds_its_predictors_from_the_predictor_params(bags, tmp_path,
                                                                              capsys):
    remove_bags(bags, 'engine03', 'engine04')
    found = fleet_replay.find_bags(bags)
    filtered = fleet_replay.replay_all(found, jobs=1)
    measured = fleet_replay.replay_all(found, jobs=1, start_state='measured')
    params = tmp_path / 'predictor.yaml'
    params.write_text('/**/predictor:\n  ros__parameters:\n    horizon: 3\n'
                      '    start_state: measured\n')
    from_file = fleet_replay.replay_all(found, jobs=2, predictor_params_file=str(params))
    for a, b, c in zip(filtered, measured, from_file):
        assert a.errors_pct != b.errors_pct          # the start state reaches the forecasts
        assert (a.scored, b.scored, c.scored) == (145, 145, 147)   # horizon 3 from the file
        assert a.compared == c.compared and a.different == c.different == 0 or not a.recorded
    # the same as the one-bag replay with those parameters
    alone = replay.replay(found[0], IdentifierStage(MLOSELM(IdentifierConfig())),
                          predictor=replay.predictor_stage(str(params), replay.GuardSettings()))
    assert {n: m for n, (m, _) in from_file[0].errors_pct.items()} == dict(
        zip(alone.errors.names, alone.errors.mean_abs()))
    assert fleet_replay.main([str(bags), '--params-file', '', '--start-state', 'measured']) == 0
    assert fleet_replay.main([str(bags), '--predictor-params-file', str(tmp_path / 'no.yaml')]
                             ) == 2
    assert 'predictor params file' in capsys.readouterr().err


def test_recorded_forecast_errors_are_compared_too(tmp_path, capsys):
    root = tmp_path / 'bags'
    root.mkdir()
    write_bag(root / 'engine05', seed=5, with_errors=True)
    write_bag(root / 'engine06', seed=6, with_models=False, with_errors=True, tamper_error=60)
    assert fleet_replay.main([str(root), '--jobs', '2', '--params-file', '']) == 1
    out = capsys.readouterr().out
    rows = rows_of(out)
    assert rows['engine05'][6:8] == ['150/150', '145/145']
    assert rows['engine06'][6:9] == ['no', 'models', '144/145']
    assert 'models identical to the bags: 150/150, forecast errors: 289/290' in out
    reports = fleet_replay.replay_all(fleet_replay.find_bags(root), jobs=1,
                                      start_state='measured')
    # forecasts from another start state: every recorded error but the first differs (the
    # filter starts at the measured state)
    assert [(r.errors_compared, r.errors_different) for r in reports] == [(145, 144)] * 2
    remove_bags(root, 'engine06')
    assert fleet_replay.main([str(root), '--params-file', '']) == 0
    assert fleet_replay.main([str(root), '--params-file', '', '--start-state', 'measured']) == 1
