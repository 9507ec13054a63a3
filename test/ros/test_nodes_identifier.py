"""
Identifier and predictor nodes in real processes, fed by the test's own sample publisher.

Each test runs on its own ROS_DOMAIN_ID over loopback and waits on matched endpoints and
message counts, never on sleeps.
"""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import model_codec
from lpv_ident.ros.node_main import EXECUTOR_ENV
from lpv_ident.ros.qos import MODEL_PUB_QOS, MODEL_SUB_QOS
from node_suite import HORIZON, offline_run, sample_message, Suite
import numpy as np
import pytest
from ros_helpers import engine_like_rows, NodeProcess, private_domain_id
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

pytestmark = pytest.mark.ros


@pytest.fixture
def suite(tmp_path):
    made = []

    def make(**kwargs):
        made.append(Suite(tmp_path, **kwargs))
        return made[-1]
    yield make
    for s in made:
        s.close()


@pytest.mark.parametrize('executor, start_state', [('events', 'filtered'),
                                                   ('single', 'filtered'),
                                                   ('events', 'measured')])
def test_every_sample_gets_a_model_and_forecast_errors_match_the_core(suite, executor,
                                                                      start_state):
    args = [] if start_state == 'filtered' else ['-p', f'start_state:={start_state}']
    s = suite(executor=executor, predictor_args=args)
    rows = engine_like_rows(300, seed=11)
    s.wait_ready(2)
    s.probe.wait_publishers('forecast_error')
    s.publish(sample_message(k, row) for k, row in enumerate(rows))
    models_ref, errors_ref = offline_run(rows, start_state=start_state)
    s.probe.spin_until(lambda: len(s.models) == len(models_ref), what='all models')
    s.probe.spin_until(lambda: len(s.errors) == len(errors_ref), what='all forecast errors')
    s.probe.spin_until(lambda: len(s.forecasts) == len(models_ref), what='all forecasts')
    decoded = [model_codec.decode_model(m) for m in s.models]
    assert [m.k for m in decoded] == sorted(models_ref)
    for model in decoded:
        ref = models_ref[model.k]
        for name in 'ABCD':
            np.testing.assert_array_equal(getattr(model, name), getattr(ref, name))
    for msg in s.errors:
        k = int(msg.position[0])
        assert msg.name[:2] == ['sample_index', 'horizon'] and msg.position[1] == HORIZON
        np.testing.assert_array_equal(np.asarray(msg.position[2:]), errors_ref[k])
    stamps = sorted(f.header.stamp.sec * 10**9 + f.header.stamp.nanosec for f in s.forecasts)
    assert stamps == [k * 20_000_000 for k in sorted(models_ref)]
    assert all(len(f.points) == HORIZON for f in s.forecasts)
    assert s.forecasts[0].points[-1].time_from_start.nanosec == 100_000_000
    forecasts = str(len(models_ref))
    s.probe.spin_until(lambda: (s.diagnostics_of('predictor') or {}).get('forecasts')
                       == forecasts, what='predictor diagnostics after the last forecast')
    diag = s.diagnostics_of('predictor')
    assert diag['start_state'] == start_state
    if start_state == 'filtered':
        assert diag['observer_restarts'] == '0'
        assert float(diag['noise_pct.p3_kpa']) > 0.0


def test_malformed_samples_are_rejected_counted_and_leave_the_state_alone(suite):
    s = suite(start_predictor=False)
    rows = engine_like_rows(60, seed=5)
    s.wait_ready(1)
    good = [sample_message(k, row) for k, row in enumerate(rows)]
    bad = []
    with_nan = sample_message(30, rows[30])
    with_nan.position[with_nan.name.index('ng_pct')] = np.nan          # non_finite
    bad.append(with_nan)
    short = sample_message(30, rows[30])
    short.position = list(short.position)[:-1]                         # length
    bad.append(short)
    renamed = sample_message(30, rows[30])
    renamed.name = ['sample_index', 'ng', *renamed.name[2:]]           # names
    bad.append(renamed)
    bad.append(sample_message(29, rows[29]))                           # duplicate
    bad.append(sample_message(12, rows[12]))                           # out_of_order
    bad.append(sample_message(30, rows[30], stamp_ns=29 * 20_000_000))  # stamp_order
    s.publish(good[:30])
    s.publish(bad)
    s.publish(good[30:])
    models_ref, _ = offline_run(rows)
    s.probe.spin_until(lambda: len(s.models) == len(models_ref), what='all models')
    for msg in s.models:
        model = model_codec.decode_model(msg)
        np.testing.assert_array_equal(model.A, models_ref[model.k].A)
    expected = {'rejected.non_finite': '1', 'rejected.length': '1', 'rejected.names': '1',
                'rejected.duplicate': '1', 'rejected.out_of_order': '1',
                'rejected.stamp_order': '1', 'rejected_total': '6',
                # and a report after the last sample: the counts above are final 30 before it
                'models': str(len(models_ref))}

    def counted():
        diag = s.diagnostics_of('identifier')
        return diag is not None and all(diag.get(k) == v for k, v in expected.items())
    s.probe.spin_until(counted, what='rejections in diagnostics')
    diag = s.diagnostics_of('identifier')
    assert diag['models'] == str(len(models_ref))
    assert diag['P.positive_definite'] == 'True'
    assert 'stamp_order' in diag['last_errors']
    # the health of the latest model, as published with it
    latest = model_codec.decode_model(s.models[-1])
    assert diag['model.valid'] == str(latest.health.valid)
    assert diag['model.reasons'] == ','.join(latest.health.reasons)
    assert diag['gated'] == '0'
    # the measured noise, as the core estimates it from the accepted samples
    core = MLOSELM(IdentifierConfig())
    for k, row in enumerate(rows):
        core.step(k, row[:2], row[2:3], row[3:], t_s=k * 0.02)
    assert diag['noise_pct'] == f'{core.noise_pct:.4g}'
    assert (diag['iv_updates'], diag['iv_weak']) == (str(core.n_iv_updates), str(core.n_iv_weak))


def test_identifier_restart_from_saved_state_continues_the_model_sequence(suite, tmp_path):
    state = tmp_path / 'identifier_state.npz'
    s = suite(identifier_args=['-p', f'state_file:={state}'], start_predictor=False)
    rows = engine_like_rows(200, seed=21)
    models_ref, _ = offline_run(rows)
    s.wait_ready(1)
    s.publish(sample_message(k, row, stream_id=3) for k, row in enumerate(rows[:100]))
    s.probe.spin_until(lambda: len(s.models) == 100, what='first 100 models')
    known = s.probe.subscriber_gids(s.sample_pub)
    assert s.identifier.stop() == 0, s.identifier.output
    assert state.is_file()
    s.identifier = s.start('identifier_node', ['-p', f'state_file:={state}'])
    # The restored identifier offers its latest model at once (transient local).
    s.probe.spin_until(lambda: len(s.models) == 101, what='restored latest model')
    assert model_codec.decode_model(s.models[-1]).k == 99
    s.probe.wait_new_subscriber(s.sample_pub, known)
    s.publish(sample_message(k, row, stream_id=3) for k, row in enumerate(rows[100:], start=100))
    s.probe.spin_until(lambda: len(s.models) == 201, what='models after the restart')
    decoded = [model_codec.decode_model(m) for m in s.models[101:]]
    assert [m.k for m in decoded] == list(range(100, 200))
    for model in decoded:
        for name in 'ABCD':
            np.testing.assert_array_equal(getattr(model, name),
                                          getattr(models_ref[model.k], name))
    assert 'restored' in s.identifier.output
    # The sample stream is volatile: the restored identifier sees only the samples published
    # after it subscribed, none of the 100 it had learned before.

    def counted():
        diag = s.diagnostics_of('identifier')
        return (diag is not None and diag['models'] == '100'
                and diag['messages'] == '100' and diag['rejected_total'] == '0')
    s.probe.spin_until(counted, what='100 new models from the 100 new samples')


def test_late_joining_predictor_gets_the_latest_model_at_once(suite):
    s = suite(start_predictor=False)
    rows = engine_like_rows(90, seed=4)
    s.wait_ready(1)
    s.publish(sample_message(k, row) for k, row in enumerate(rows[:50]))
    s.probe.spin_until(lambda: len(s.models) == 50, what='50 models')
    late = s.probe.collect(Float64MultiArray, 'model_late', MODEL_SUB_QOS)
    s.probe.node.create_subscription(Float64MultiArray, 'model', late.append, MODEL_SUB_QOS)
    # The kept history (model_history_depth) arrives at once, the latest model last.
    s.probe.spin_until(lambda: len(late) == 50, what='kept models for a late subscription')
    assert [model_codec.decode_model(m).k for m in late] == list(range(50))
    s.predictor = s.start('predictor_node')

    def predictor_has_models():
        diag = s.diagnostics_of('predictor')
        return diag is not None and diag['models'] == '50' and diag['forecasts'] == '0'
    s.probe.spin_until(predictor_has_models, what='the late predictor holding the 50 models')
    s.probe.wait_subscribers(s.sample_pub, 2)
    s.probe.wait_matched('forecast_error')
    s.publish(sample_message(k, row) for k, row in enumerate(rows[50:], start=50))
    # Samples are a volatile stream: the late predictor pairs the samples from k = 50 on with
    # their models and scores the forecasts made at k = 50..84.
    s.probe.spin_until(lambda: len(s.errors) == 90 - 50 - HORIZON, what='forecast errors')
    assert sorted(int(e.position[0]) for e in s.errors) == list(range(50, 90 - HORIZON))
    s.probe.spin_until(lambda: len(late) == 90, what='the later models, once each')
    assert [model_codec.decode_model(m).k for m in late] == list(range(90))


@pytest.mark.parametrize('module, args, name', [
    ('identifier_node', ['-p', 'forgetting:=2.0'], 'forgetting'),
    ('identifier_node', ['-p', 'range_min:=[1.0, 2.0]'], 'range_min'),
    ('identifier_node', ['-p', 'save_every:=-1'], 'save_every'),
    ('predictor_node', ['-p', 'horizon:=0'], 'horizon'),
    ('predictor_node', ['-p', 'sample_period_s:=-0.02'], 'sample_period_s'),
    ('recorder_node', ['-p', 'storage:=zip'], 'storage'),
])
def test_invalid_parameter_stops_the_node_naming_it(module, args, name):
    from ros_helpers import NodeProcess
    proc = NodeProcess(module, private_domain_id(), args)
    try:
        assert proc.wait() == 2
        assert name in proc.output and 'invalid parameter' in proc.output
    finally:
        proc.close()


def test_predictor_rejects_and_counts_malformed_models(suite):
    s = suite()
    model_pub = s.probe.node.create_publisher(Float64MultiArray, 'model', MODEL_PUB_QOS)
    s.probe.wait_subscribers(model_pub, 2)     # the predictor and the probe itself
    rows = engine_like_rows(60, seed=5)
    models, _ = offline_run(rows)
    layout, data = model_codec.encode_model(models[max(models)])

    def message(dims, values):
        msg = Float64MultiArray(data=[float(v) for v in values])
        msg.layout.dim = [MultiArrayDimension(label=d.label, size=d.size, stride=d.stride)
                          for d in dims]
        return msg
    with_nan = data.copy()
    with_nan[6] = np.nan
    bad_label = list(layout)
    bad_label[5] = bad_label[5]._replace(label='A[2x2]')
    for msg in (message(layout, with_nan), message(bad_label, data), message(layout, data)):
        model_pub.publish(msg)

    def counted():
        diag = s.diagnostics_of('predictor')
        return diag is not None and diag['models_rejected'] == '2' and diag['models'] == '1'
    s.probe.spin_until(counted, what='2 models rejected and 1 taken by the predictor')


def test_an_unknown_executor_stops_the_node_naming_it():
    proc = NodeProcess('identifier_node', private_domain_id(), env={EXECUTOR_ENV: 'fast'})
    try:
        assert proc.wait() == 2
        assert EXECUTOR_ENV in proc.output and "'fast'" in proc.output
    finally:
        proc.close()


def test_namespace_moves_every_topic(suite):
    s = suite(namespace='/engine1')
    rows = engine_like_rows(40, seed=9)
    s.wait_ready(2)
    node = s.probe.node
    s.probe.spin_until(lambda: node.count_publishers('/engine1/forecast_error') == 1,
                       what='/engine1/forecast_error')
    assert node.count_publishers('/model') == 0 and node.count_subscribers('/sample') == 0
    s.publish(sample_message(k, row) for k, row in enumerate(rows))
    s.probe.spin_until(lambda: len(s.errors) == 39 - HORIZON, what='namespaced errors')
    s.probe.spin_until(lambda: {'/engine1/identifier', '/engine1/predictor'} <= {
        a.status[0].name for a in s.diagnostics}, what='namespaced diagnostics')
