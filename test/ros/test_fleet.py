"""
The fleet without processes: names, spread, fleet files, summary, and the per-engine stages.

The per-engine stages (lpv_ident.ros.fleet_stages) are what the multi-engine nodes run; here
they are fed bytes directly, which shows that they reproduce the one-engine path bit for bit
and that nothing of one engine's state or input reaches another.
"""

from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import fleet
from lpv_ident.ros.cdr import JointStateReader, MultiArrayReader
from lpv_ident.ros.fleet_stages import EngineIdentifier, EnginePredictor, EngineSource
from lpv_ident.ros.model_codec import decode_model, encode_model
from lpv_ident.ros.sample_serialized import SerializedSampleEncoder
from lpv_ident.ros.stages import IdentifierStage, PredictorStage
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest
from sample_rows import engine_like_rows, ROW_NAMES


def test_engine_names_and_namespace_rules():
    assert fleet.engine_namespaces(3) == ('engine01', 'engine02', 'engine03')
    assert fleet.engine_namespaces(120)[-1] == 'engine120'
    assert fleet.parameter_key('/cell2/engine01') == 'cell2.engine01'
    for bad in ('', '/', '1engine', 'engine-1', 'a//b', 'a/'):
        with pytest.raises(InputError, match='not a ROS name'):
            fleet.check_namespace(bad)
    with pytest.raises(InputError, match='repeated'):
        fleet.check_engines(['a/engine01', '/a/engine01'])
    with pytest.raises(InputError, match='integer in'):
        fleet.engine_namespaces(0)


def test_spread_covers_the_envelope_and_no_two_engines_fly_alike():
    n = 32
    flights = [fleet.spread(i, n) for i in range(n)]
    for name, low, high in fleet.SPREAD_ENVELOPE:
        values = [f[name] for f in flights]
        assert low <= min(values) and max(values) <= high
        assert max(values) - min(values) > 0.8 * (high - low), name
    assert flights[0]['altitude_m'] == 0.0 and flights[-1]['altitude_m'] == 4000.0
    assert len({tuple(sorted(f.items())) for f in flights}) == n
    assert [f['seed'] for f in flights] == list(range(1, n + 1))
    spec = fleet.FleetSpec.spread(4, {'altitude_m': 1000.0})
    assert {spec.config(e).altitude_m for e in spec.engines} == {1000.0}
    assert len({spec.config(e).seed for e in spec.engines}) == 4


def write(tmp_path, text):
    path = tmp_path / 'fleet.yaml'
    path.write_text(text)
    return path


def test_fleet_file_and_the_simulator_parameters_it_gives(tmp_path):
    path = write(tmp_path, 'fleet:\n  defaults: {noise: true, duration_s: 5.0}\n'
                           '  spread: false\n  engines:\n'
                           '    - {namespace: left, altitude_m: 1200.0, seed: 7}\n'
                           '    - {namespace: /a/right}\n')
    spec = fleet.FleetSpec.from_yaml(path, {'noise': False, 'scenario': 'fuel_steps'})
    assert spec.namespaces == ('left', '/a/right')
    left, right = (spec.config(e) for e in spec.engines)
    assert (left.altitude_m, left.seed, left.noise, left.scenario) == (
        1200.0, 7, True, 'fuel_steps')
    assert (right.altitude_m, right.seed) == (0.0, 0)
    params = spec.simulator_parameters()
    assert params['engines'] == ['left', '/a/right'] and params['duration_s'] == 5.0
    assert params['left'] == {'altitude_m': 1200.0, 'seed': 7} and 'a' not in params
    shipped = fleet.FleetSpec.from_yaml(fleet.Path(__file__).parents[2] / 'config' /
                                        'fleet.yaml')
    assert len(shipped.namespaces) == 4


@pytest.mark.parametrize('text, match', [
    ('engines: 3\n', 'top-level mapping'),
    ('fleet:\n  engines: []\n', 'number or a non-empty list'),
    ('fleet:\n  engines: 2\n  colour: red\n', 'colour'),
    ('fleet:\n  engines:\n    - {altitude_m: 10.0}\n', 'has no namespace'),
    ('fleet:\n  engines:\n    - {namespace: e1, altitud_m: 10.0}\n', 'altitud_m'),
    ('fleet:\n  engines:\n    - {namespace: e1, altitude_m: 20000.0}\n', 'engine e1: altitude'),
    ('fleet:\n  engines:\n    - {namespace: e1}\n    - {namespace: e1}\n', 'repeated'),
    ('fleet:\n  engines: 2\n  spread: maybe\n', 'spread must be'),
])
def test_bad_fleet_files_are_refused_naming_the_problem(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        fleet.FleetSpec.from_yaml(write(tmp_path, text))


def test_summary_counts_loss_per_engine_and_in_total():
    good = fleet.EngineSummary('engine01', 100, 100, 100, 100, 0, 100, 100, 95,
                               {'ng_pct': (0.1, 0.3)}, np.array([1.0, 2.0, 3.0]))
    short = fleet.EngineSummary('engine02', 100, 100, 98, 98, 2, 100, 97, 92,
                                {'ng_pct': (0.2, 0.25)})
    assert good.lost == 0 and short.lost == 2 + 0 + 1
    table = fleet.summary_table([good, short])
    rows = table.splitlines()
    assert rows[1].split()[:5] == ['engine01', '100', '100', '100', '0']
    assert rows[2].split()[:5] == ['engine02', '100', '98', '97', '3']
    assert rows[3].split()[:6] == ['total', '(2)', '200', '198', '197', '3']
    assert 'ng_pct 0.200 (0.300)' in rows[3]
    assert fleet.EngineSummary('engine03').lost == -1


def sample_bytes(encoder, k, row):
    return encoder.encode(k, k * 20_000_000, row)


def test_engine_identifier_and_predictor_reproduce_the_one_engine_stages():
    rows = engine_like_rows(120, seed=3)
    encoder = SerializedSampleEncoder(ROW_NAMES, stream_id=9)
    engine = EngineIdentifier('engine01', IdentifierConfig())
    predictor = EnginePredictor('engine01', horizon=5)
    reference = IdentifierStage(MLOSELM(IdentifierConfig()))
    ref_predictor = PredictorStage(horizon=5)
    forecasts, errors, priors, expected_priors = [], [], [], []
    model_reader = MultiArrayReader()
    for k, row in enumerate(rows):
        raw = sample_bytes(encoder, k, row)
        models, priors_out = engine.on_sample(raw)
        assert len(models) == 1 and len(priors_out) <= 1
        model, prior = models[0], (priors_out or [None])[0]
        out = reference.process(*encoder_fields(k, row))
        _, data = encode_model(out.model)
        if out.result.error_pct is not None:
            expected_priors.append(k)
        assert model_reader.read(model)[1].tobytes() == data.tobytes()
        if prior is not None:
            priors.append(JointStateReader().read(prior)[1])
            np.testing.assert_array_equal(priors[-1][1:], out.result.error_pct)
        for produced in (predictor.on_sample(raw), predictor.on_model(model)):
            forecasts += produced[0]
            errors += produced[1]
        ref_predictor.add_sample(out.sample)
        ref_predictor.add_model(decode_model_bytes(model))
    assert len(forecasts) == 120 and len(errors) == 115
    assert [int(p[0]) for p in priors] == expected_priors and len(priors) > 50
    assert predictor.stage.stats.sum_abs.tobytes() == ref_predictor.stats.sum_abs.tobytes()
    level, message, values = predictor.diagnostics()
    assert (values['forecasts'], values['errors_scored'], level) == ('120', '115', 0)


def encoder_fields(k, row):
    names = ['sample_index', 'stream_id', *ROW_NAMES]
    return names, [float(k), 9.0, *row], k * 20_000_000


def decode_model_bytes(raw):
    dims, values = MultiArrayReader().read(raw)
    holder = type('Msg', (), {})()
    holder.layout = type('Layout', (), {'dim': dims, 'data_offset': 0})()
    holder.data = values
    return decode_model(holder)


def train_and_save(state, rows, encoder, save_at) -> None:
    """Identify ``rows`` on a fresh engine with state file ``state``; save after ``save_at``."""
    trained = EngineIdentifier('engine01', IdentifierConfig(), str(state))
    for k, row in enumerate(rows):
        trained.on_sample(sample_bytes(encoder, k, row))
        if k in save_at:
            assert trained.save() is None and state.is_file()


def test_an_unreadable_state_file_restarts_that_engine_fresh_and_is_kept(tmp_path):
    rows = engine_like_rows(40, seed=4)
    encoder = SerializedSampleEncoder(ROW_NAMES, stream_id=1)
    good_file = tmp_path / 'engine01.npz'
    train_and_save(good_file, rows, encoder, save_at=(39,))
    bad_file = tmp_path / 'engine02.npz'
    bad_file.write_bytes(b'not a state file')
    restored = EngineIdentifier('engine01', IdentifierConfig(), str(good_file))
    broken = EngineIdentifier('engine02', IdentifierConfig(), str(bad_file))
    assert restored.restored and restored.stage.identifier.last_k == 39
    assert decode_model_bytes(restored.restored_model()).k == 39
    assert not broken.restored and broken.restored_model() is None
    assert 'cannot restore' in broken.state_error
    assert (tmp_path / 'engine02.npz.unreadable').read_bytes() == b'not a state file'
    level, message, values = broken.diagnostics()
    assert level == 1 and message.startswith('started fresh') and 'state_error' in values
    broken.on_sample(sample_bytes(encoder, 0, rows[0]))
    assert broken.save() is None and bad_file.is_file()
    assert (tmp_path / 'engine02.npz.unreadable').is_file()


def test_a_refused_state_file_falls_back_to_the_previous_one_of_that_engine(tmp_path):
    rows = engine_like_rows(60, seed=6)
    encoder = SerializedSampleEncoder(ROW_NAMES, stream_id=1)
    state = tmp_path / 'engine01.npz'
    # Two saves: the first one is kept as engine01.npz.prev.
    train_and_save(state, rows, encoder, save_at=(29, 59))
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF   # a flipped byte: the checksum refuses the file
    state.write_bytes(bytes(data))
    restored = EngineIdentifier('engine01', IdentifierConfig(), str(state))
    assert restored.restored and not restored.state_error
    assert restored.stage.guard.last_k == 29 and 'engine01.npz.prev' in restored.state_refused
    level, _, values = restored.diagnostics()
    assert level == 1 and 'state_refused' in values and values['restored'] == 'True'
    models, _ = restored.on_sample(sample_bytes(encoder, 30, rows[30]))
    assert decode_model_bytes(models[0]).k == 30


def test_engine_source_sends_what_the_simulator_computes():
    config = SimulatorConfig(duration_s=0.2, noise=True, seed=5, altitude_m=1500.0)
    source = EngineSource('engine01', config, phase=0.25, stream_id=3)
    reference = EngineSimulator(config)
    assert source.n_total == 11 and source.due(0.0) == 1 and source.due(2.0) == 2
    reader = JointStateReader()
    sent = []
    while (out := source.next_sample()) is not None:
        sent.append(reader.read(out[0]))
    assert len(sent) == 11 and source.done and source.next_sample() is None
    expected = [reference.current] + [reference.step() for _ in range(10)]
    for (names, positions, stamp), sample in zip(sent, expected):
        assert names[:2] == ('sample_index', 'stream_id') and positions[1] == 3.0
        assert positions[0] == sample.k and stamp == round(sample.t_s * 1e9)
        assert positions[2] == sample.measured.ng_pct and positions[-3] == 1500.0
    level, message, values = source.diagnostics(waiting=False)
    assert (message, values['samples_published'], values['altitude_m']) == (
        'done', '11', '1500')


@pytest.mark.parametrize('combined', [False, True])
def test_a_long_horizon_gets_a_window_that_outgrows_it(combined):
    spec = fleet.FleetSpec.spread(2, {})
    for horizon, window in ((5, fleet.FORECAST_WINDOW), (300, 301)):
        params = fleet.group_parameters(spec, spec.namespaces, fleet.GroupSettings(
            horizon=horizon, combined=combined), {})
        role = params['fleet_identifier' if combined else 'fleet_predictor']
        assert (role['horizon'], role['window']) == (horizon, window)


def test_callback_failures_reach_the_summary():
    fine = {'internal_errors': '0', 'last_internal_error': ''}
    failing = {'internal_errors': '3', 'last_internal_error': 'ValueError: bad layout'}
    summary = fleet.EngineSummary.from_diagnostics('engine01', fine, failing,
                                                   {'last_error': 'model rejected'})
    assert summary.problems == ['identifier: ValueError: bad layout',
                                'predictor: model rejected']
    assert fleet.EngineSummary.from_diagnostics('engine02', fine, fine, fine).problems == []
