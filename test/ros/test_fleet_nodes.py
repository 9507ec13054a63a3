"""
The multi-engine nodes and the fleet runner in real processes: engines stay apart.

One identifier and one predictor process serve three engines fed by the test; one engine's
stream restarts and gets bad samples, another's state file is unreadable, and the third must
come out bit for bit as if it ran alone. The multi-engine simulator must send each engine the
flight it was given. Two fleets started by two runners (separate process groups) in one domain
with the same engine names under different namespaces (one of them with the predictors inside
the identifier process) must not exchange a single message.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import model_codec
from lpv_ident.ros.qos import MODEL_SUB_QOS, SAMPLE_PUB_QOS, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.sample_codec import decode_sample, SampleError
from lpv_ident.ros.stages import IdentifierStage, PredictorStage
import numpy as np
import pytest
from ros_helpers import (engine_like_rows, NodeProcess, private_domain_id, Probe, REPO,
                         ros_env, warm_core_cache)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from test_nodes_identifier import offline_run, sample_message
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.ros
ENGINES = ('engine01', 'engine02', 'engine03')
ENGINE_LIST = 'engines:=[' + ','.join(ENGINES) + ']'


def diagnostics_of(arrays, role):
    """Latest key/values of ``role`` in a list of DiagnosticArray messages."""
    for array in reversed(arrays):
        status = array.status[0]
        if status.name.endswith('/' + role):
            return {kv.key: kv.value for kv in status.values}
    return {}


def fields(msg):
    """Return the identifier stage's inputs of a JointState message."""
    return list(msg.name), list(msg.position), msg.header.stamp.sec * 10**9 + (
        msg.header.stamp.nanosec)


def engine02_messages():
    """Stream 2 for 60 samples, four bad samples, then a restarted stream 3 from k = 0."""
    rows = engine_like_rows(120, seed=21)
    first = [sample_message(k, rows[k], stream_id=2) for k in range(60)]
    not_finite = sample_message(60, rows[60], stream_id=2)
    not_finite.position[list(not_finite.name).index('ng_pct')] = np.nan
    missing = sample_message(60, rows[60], stream_id=2)
    missing.name = [n if n != 'p3_kpa' else 'p3' for n in missing.name]
    bad = [not_finite, sample_message(59, rows[59], stream_id=2), missing,
           sample_message(30, rows[30], stream_id=2)]
    restarted = [sample_message(k, rows[60 + k], stream_id=3, stamp_ns=(k + 200) * 20_000_000)
                 for k in range(60)]
    return first + bad + restarted


def admitted_samples(messages) -> int:
    """Return how many of ``messages`` a fresh predictor stage admits (decoded, in order)."""
    stage = PredictorStage(horizon=5, window=250)
    for msg in messages:
        try:
            stage.add_sample(decode_sample(*fields(msg), ()))
        except SampleError:
            pass
    return stage.n_samples


def test_one_engine_s_restart_bad_samples_and_state_file_leave_the_others_alone(tmp_path):
    domain = private_domain_id()
    state_dir = tmp_path / 'states'
    state_dir.mkdir()
    (state_dir / 'engine03.npz').write_bytes(b'\x00garbage, not a state file')
    probe = Probe(domain)
    node = probe.node
    publishers = {e: node.create_publisher(JointState, f'{e}/sample', SAMPLE_PUB_QOS)
                  for e in ENGINES}
    models = {e: probe.collect(Float64MultiArray, f'{e}/model', MODEL_SUB_QOS) for e in ENGINES}
    forecasts = {e: probe.collect(JointTrajectory, f'{e}/forecast', STREAM_QOS)
                 for e in ENGINES}
    errors = {e: probe.collect(JointState, f'{e}/forecast_error', STREAM_QOS) for e in ENGINES}
    diagnostics = {e: probe.collect(DiagnosticArray, f'{e}/diagnostics', 10) for e in ENGINES}
    identifier = NodeProcess('fleet_identifier_node', domain, [
        '--params-file', str(REPO / 'config' / 'identifier.yaml'), '-p', ENGINE_LIST,
        '-p', f'state_dir:={state_dir}', '-p', 'diagnostics_period_s:=0.2'])
    predictor = NodeProcess('fleet_predictor_node', domain, [
        '-p', ENGINE_LIST, '-p', 'diagnostics_period_s:=0.2'])
    try:
        for engine in ENGINES:
            probe.wait_subscribers(publishers[engine], 2)
            probe.wait_matched(f'{engine}/model')
            probe.wait_matched(f'{engine}/forecast_error')
        streams = {'engine01': [sample_message(k, row, stream_id=1) for k, row in
                                enumerate(engine_like_rows(150, seed=11))],
                   'engine02': engine02_messages(),
                   'engine03': [sample_message(k, row, stream_id=4) for k, row in
                                enumerate(engine_like_rows(100, seed=13))]}
        # Interleaved; engine02 restarts once its first stream is through (models carry no
        # stream id: a model of the old stream still on its way would meet the new samples).
        restart = 64
        for i in range(max(len(s) for s in streams.values())):
            if i == restart:
                probe.spin_until(lambda: len(forecasts['engine02']) == 60,
                                 what='engine02 first stream')
            for engine, messages in streams.items():
                if i < len(messages):
                    publishers[engine].publish(messages[i])
            probe.executor.spin_once(timeout_sec=0.001)
        expected_models = {'engine01': 150, 'engine02': 120, 'engine03': 100}
        for engine, count in expected_models.items():
            probe.spin_until(lambda: len(models[engine]) == count and
                             len(forecasts[engine]) == count, what=f'{engine} models')
            # The identifier counts every message; the predictor the samples its sequence
            # guard admits, as a predictor stage of its own does with these messages.
            expected = {'identifier': ('messages', len(streams[engine])),
                        'predictor': ('samples', admitted_samples(streams[engine]))}
            for role, (key, value) in expected.items():
                probe.spin_until(lambda: diagnostics_of(diagnostics[engine], role).get(
                    key) == str(value), what=f'{engine} {role} diagnostics')

        # engine01 alone: bit for bit the core's models and the core's forecast errors.
        models_ref, errors_ref = offline_run(engine_like_rows(150, seed=11))
        decoded = [model_codec.decode_model(m) for m in models['engine01']]
        assert [m.k for m in decoded] == list(range(150))
        for model in decoded:
            for name in 'ABCD':
                np.testing.assert_array_equal(getattr(model, name),
                                              getattr(models_ref[model.k], name))
        probe.spin_until(lambda: len(errors['engine01']) == 145, what='engine01 errors')
        for msg in errors['engine01']:
            np.testing.assert_array_equal(np.asarray(msg.position[2:]),
                                          errors_ref[int(msg.position[0])])
        # engines 02 and 03: what a stage of their own makes of exactly their own messages.
        for engine in ('engine02', 'engine03'):
            stage = IdentifierStage(MLOSELM(IdentifierConfig()))
            outputs = [stage.process(*fields(msg)) for msg in streams[engine]]
            # A held sample's model comes when a later one releases it (a switched stream).
            reference = [model_codec.encode_model(item.model)[1] for o in outputs
                         for item in (*o.released, o) if item.accepted]
            received = [np.asarray(m.data) for m in models[engine]]
            assert len(received) == len(reference)
            assert all(a.tobytes() == b.tobytes() for a, b in zip(received, reference))
        one = diagnostics_of(diagnostics['engine01'], 'identifier')
        two = diagnostics_of(diagnostics['engine02'], 'identifier')
        three = diagnostics_of(diagnostics['engine03'], 'identifier')
        assert (one['rejected_total'], one['streams'], one['restored']) == ('0', '0', 'False')
        assert (two['rejected_total'], two['streams']) == ('4', '1')
        assert {k: two[f'rejected.{k}'] for k in ('non_finite', 'duplicate', 'names',
                                                  'out_of_order')} == dict.fromkeys(
            ('non_finite', 'duplicate', 'names', 'out_of_order'), '1')
        assert three['rejected_total'] == '0' and 'cannot restore' in three['state_error']
        assert 'state_error' not in one and 'state_error' not in two
        assert diagnostics_of(diagnostics['engine02'], 'predictor')['stream_resets'] == '1'
        assert diagnostics_of(diagnostics['engine01'], 'predictor')['stream_resets'] == '0'
        assert identifier.stop() == 0, identifier.output
    finally:
        identifier.close()
        predictor.close()
        probe.close()
    assert (state_dir / 'engine03.npz.unreadable').read_bytes().startswith(b'\x00garbage')
    last = {e: IdentifierStage.load(state_dir / f'{e}.npz').guard for e in ENGINES}
    assert {e: (g.last_k, g.stream_id) for e, g in last.items()} == {
        'engine01': (149, 1), 'engine02': (59, 3), 'engine03': (99, 4)}


def test_the_fleet_predictor_can_leave_models_not_valid_out():
    # forecast_invalid_models:=false: per engine, forecasts of valid models only, the rest
    # counted (product mode's first ~100 models are warming up)
    domain = private_domain_id()
    engines = ENGINES[:2]
    probe = Probe(domain)
    publishers = {e: probe.node.create_publisher(JointState, f'{e}/sample', SAMPLE_PUB_QOS)
                  for e in engines}
    models = {e: probe.collect(Float64MultiArray, f'{e}/model', MODEL_SUB_QOS) for e in engines}
    forecasts = {e: probe.collect(JointTrajectory, f'{e}/forecast', STREAM_QOS)
                 for e in engines}
    diagnostics = {e: probe.collect(DiagnosticArray, f'{e}/diagnostics', 10) for e in engines}
    listed = 'engines:=[' + ','.join(engines) + ']'
    identifier = NodeProcess('fleet_identifier_node', domain, [
        '--params-file', str(REPO / 'config' / 'identifier.yaml'), '-p', listed])
    predictor = NodeProcess('fleet_predictor_node', domain, [
        '-p', listed, '-p', 'diagnostics_period_s:=0.2', '-p', 'forecast_invalid_models:=false'])
    try:
        for engine in engines:
            probe.wait_subscribers(publishers[engine], 2)
            probe.wait_matched(f'{engine}/forecast')
        for k, rows in enumerate(zip(*(engine_like_rows(250, seed=s) for s in (31, 32)))):
            for engine, row in zip(engines, rows):
                publishers[engine].publish(sample_message(k, row, stream_id=7))
            probe.executor.spin_once(timeout_sec=0.001)
        for engine in engines:
            probe.spin_until(lambda: len(models[engine]) == 250, what=f'{engine} models')
            valid = [m.k for m in map(model_codec.decode_model, models[engine])
                     if m.health.valid]
            assert 0 < len(valid) < 250
            # every model received and none waiting for its sample (forecasts then final)
            probe.spin_until(lambda: [diagnostics_of(diagnostics[engine], 'predictor').get(key)
                                      for key in ('loss.models_received', 'loss.models_waiting')
                                      ] == ['250', '0'], what=f'{engine} predictor diagnostics')
            diag = diagnostics_of(diagnostics[engine], 'predictor')
            assert diag['loss.models_dropped.invalid'] == str(250 - len(valid))
            assert diag['loss.forecasts'] == str(len(valid))
            probe.spin_until(lambda: len(forecasts[engine]) == len(valid),
                             what=f'{engine} forecasts')
            stamps = [t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                      for t in forecasts[engine]]
            assert sorted(ns // 20_000_000 for ns in stamps) == valid
    finally:
        identifier.close()
        predictor.close()
        probe.close()


def test_the_fleet_simulator_sends_each_engine_its_own_flight(tmp_path):
    domain = private_domain_id()
    probe = Probe(domain)
    samples = {e: probe.collect(JointState, f'{e}/sample', sample_sub_qos())
               for e in ENGINES}
    own = {'engine02': {'altitude_m': 3000.0, 'seed': 7}, 'engine03': {'seed': 9}}
    args = ['-p', ENGINE_LIST, '-p', 'duration_s:=1.0', '-p', 'speed_up:=5.0',
            '-p', 'noise:=true', '-p', 'wait_for_subscribers:=1', '-p', 'exit_when_done:=true']
    for engine, values in own.items():
        args += [x for name, value in values.items()
                 for x in ('-p', f'{engine}.{name}:={value}')]
    simulator = NodeProcess('fleet_simulator_node', domain, args)
    bad = NodeProcess('fleet_simulator_node', private_domain_id(), [
        '-p', ENGINE_LIST, '-p', 'engine02.altitude_m:=20000.0'])
    # Settings of an engine the node does not serve are unknown parameters, refused by name.
    stranger = NodeProcess('fleet_simulator_node', private_domain_id(), [
        '-p', ENGINE_LIST, '-p', 'engine07.seed:=3'])
    try:
        probe.spin_until(lambda: all(len(samples[e]) == 51 for e in ENGINES), 60,
                         "every engine's 51 samples")
        assert simulator.wait(30) == 0, simulator.output
        assert bad.wait(30) == 2
        assert 'engine02.altitude_m = 20000.0: must be in [0, 11000]' in bad.output, bad.output
        assert stranger.wait(30) == 2
        assert "unknown parameter(s) ['engine07.seed']" in stranger.output, stranger.output
    finally:
        simulator.close()
        bad.close()
        stranger.close()
        probe.close()
    stream_ids = set()
    for engine in ENGINES:
        config = SimulatorConfig(duration_s=1.0, noise=True, **own.get(engine, {}))
        sim = EngineSimulator(config)
        expected = [sim.current] + [sim.step() for _ in range(50)]
        received = samples[engine]
        assert [int(m.position[0]) for m in received] == list(range(51))
        stream_ids |= {m.position[1] for m in received}
        for msg, sample in zip(received, expected):
            values = dict(zip(msg.name, msg.position))
            assert values['ng_pct'] == sample.measured.ng_pct
            assert values['t44_k'] == sample.measured.t44_k
            assert values['altitude_m'] == sample.altitude_m == config.altitude_m
    assert len(stream_ids) == 3


def start_fleet(tmp_path, name, domain, *args):
    """Start ``run_pipeline --engines 2`` as its own process group; return it and its log."""
    warm_core_cache()
    log_path = tmp_path / f'{name}.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'lpv_ident.ros.fleet_runner', '--engines', '2',
             '--namespace', f'/{name}', '--domain-id', str(domain), '--quiet', *args],
            cwd=str(REPO), env=ros_env(domain), stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
    return proc, log_path


def stop_group(proc):
    """SIGINT the runner's process group (it stops its nodes), kill it if it hangs."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_two_fleets_in_one_domain_exchange_no_message(tmp_path):
    domain = private_domain_id()
    probe = Probe(domain)
    topics = [f'/{fleet}/{engine}' for fleet in ('fleet_a', 'fleet_b')
              for engine in ('engine01', 'engine02')]
    # Transient-local samples: this probe gets every one whenever it matches the simulators.
    samples = {t: probe.collect(JointState, f'{t}/sample', sample_sub_qos('transient_local'))
               for t in topics}
    models = {t: probe.collect(Float64MultiArray, f'{t}/model', MODEL_SUB_QOS) for t in topics}
    durable = ('--sample-durability', 'transient_local')
    runs = [start_fleet(tmp_path, 'fleet_a', domain, '--duration', '3', '--speed-up', '3',
                        *durable),
            start_fleet(tmp_path, 'fleet_b', domain, '--duration', '3', '--speed-up', '3',
                        '--altitude', '3000', '--combined', *durable)]
    publishers = dict.fromkeys(topics, 0)   # the most sample publishers seen per engine

    def all_models():
        for topic in topics:
            publishers[topic] = max(publishers[topic],
                                    probe.node.count_publishers(f'{topic}/sample'))
        return all(len(models[t]) == len(samples[t]) == 151 for t in topics)
    try:
        probe.spin_until(all_models, 150, "every engine's 151 samples and models")
        for proc, log in runs:
            proc.wait(timeout=90)
    finally:
        for proc, _ in runs:
            stop_group(proc)
        probe.close()
    for (proc, log), processes in zip(runs, (3, 2)):   # fleet_b: --combined
        out = log.read_text()
        assert proc.returncode == 0, out
        assert f'fleet of 2 engines on {processes} processes' in out
        rows = [line.split() for line in out.splitlines() if line.strip().startswith(
            ('engine0', 'total'))]
        assert [r[:5] for r in rows] == [['engine01', '151', '151', '151', '0'],
                                         ['engine02', '151', '151', '151', '0'],
                                         ['total', '(2)', '302', '302', '302']], out
        assert ('fleet_simulator 0, fleet_identifier 0, fleet_predictor 0' if processes == 3
                else 'fleet_simulator 0, fleet_identifier 0\n') in out
    assert publishers == dict.fromkeys(topics, 1)
    stream_ids = {t: {m.position[1] for m in samples[t]} for t in topics}
    assert all(len(ids) == 1 for ids in stream_ids.values())
    assert len(set.union(*stream_ids.values())) == 4
    altitude = {t: {dict(zip(m.name, m.position))['altitude_m'] for m in samples[t]}
                for t in topics}
    assert altitude['/fleet_b/engine01'] == altitude['/fleet_b/engine02'] == {3000.0}
    assert altitude['/fleet_a/engine01'] == {0.0} and altitude['/fleet_a/engine02'] == {4000.0}
    for topic in topics:
        assert [int(m.position[0]) for m in samples[topic]] == list(range(151))
        stage = IdentifierStage(MLOSELM(IdentifierConfig.from_yaml(
            Path(REPO) / 'config' / 'identifier.yaml')))
        reference = [model_codec.encode_model(stage.process(*fields(m)).model)[1]
                     for m in samples[topic]]
        received = [np.asarray(m.data) for m in models[topic]]
        assert all(a.tobytes() == b.tobytes() for a, b in zip(received, reference)), topic
