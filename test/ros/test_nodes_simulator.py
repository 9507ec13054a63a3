"""The whole suite in real processes: engine simulator -> identifier -> predictor."""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import model_codec
from lpv_ident.ros.qos import sample_sub_qos
from lpv_ident.ros.sample_codec import decode_sample
from lpv_ident.ros.stages import IdentifierStage, PredictorStage
from node_suite import HORIZON, Suite
import numpy as np
import pytest
from ros_helpers import NodeProcess, private_domain_id
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros
SIM_ARGS = ['--params-file', 'config/engine_simulator.yaml', '-p', 'speed_up:=10.0']


def simulator(s, duration_s, subscribers):
    return s.start('engine_simulator_node', SIM_ARGS + [
        '-p', f'duration_s:={duration_s}', '-p', f'wait_for_subscribers:={subscribers}'])


def test_full_pipeline_every_sample_a_model_every_model_a_forecast(tmp_path):
    s = Suite(tmp_path)
    try:
        samples = s.probe.collect(JointState, 'sample', sample_sub_qos())
        s.wait_ready(1)   # the probe's own sample publisher is matched by both nodes too
        sim = simulator(s, 4.0, 3)
        s.probe.spin_until(lambda: len(samples) == 201, what='201 samples', timeout=60)
        # product mode: the persistence prior gives a model from the first sample on
        s.probe.spin_until(lambda: len(s.models) == 201, what='a model for every sample')
        s.probe.spin_until(lambda: len(s.forecasts) == 201, what='a forecast for every model')
        s.probe.spin_until(lambda: len(s.errors) == 201 - HORIZON, what='forecast errors')
        assert sim.stop() == 0, sim.output
        assert 'done: 201 samples published' in sim.output
    finally:
        s.close()
    decoded = [decode_sample(m.name, m.position,
                             m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, ())
               for m in samples]
    assert [d.k for d in decoded] == list(range(201))
    assert len({d.stream_id for d in decoded}) == 1
    # Offline core run over the very same samples, through the same stages.
    stage = IdentifierStage(MLOSELM(IdentifierConfig.from_dict(
        {**IdentifierConfig().to_dict()})))
    predictor = PredictorStage(horizon=HORIZON)
    offline_models = {}
    offline_errors = {}
    for msg, d in zip(samples, decoded):
        out = stage.process(msg.name, msg.position, d.stamp_ns)
        assert out.accepted, out.detail
        _, errs = predictor.add_sample(out.sample)
        offline_errors.update({e.k: e.error_pct for e in errs})
        if out.model is not None:
            offline_models[out.model.k] = out.model
            _, errs = predictor.add_model(out.model)
            offline_errors.update({e.k: e.error_pct for e in errs})
    live_models = {m.k: m for m in map(model_codec.decode_model, s.models)}
    assert sorted(live_models) == list(range(201)) == sorted(offline_models)
    for k, model in live_models.items():
        np.testing.assert_array_equal(model.A, offline_models[k].A)
        np.testing.assert_array_equal(model.D, offline_models[k].D)
        np.testing.assert_array_equal(model.g, offline_models[k].g)
        assert model.health.reasons == offline_models[k].health.reasons
    live_errors = {int(e.position[0]): np.asarray(e.position[2:]) for e in s.errors}
    assert sorted(live_errors) == list(range(201 - HORIZON))
    for k, error in live_errors.items():
        np.testing.assert_allclose(error, offline_errors[k], rtol=0, atol=1e-12)
    assert all(len(f.points) == HORIZON for f in s.forecasts)


def test_restarted_simulator_is_picked_up_again(tmp_path):
    s = Suite(tmp_path)
    try:
        s.wait_ready(1)
        first = simulator(s, 2.0, 2)
        s.probe.spin_until(lambda: len(s.models) == 101, what='models of the first run',
                           timeout=60)
        assert first.stop() == 0, first.output
        simulator(s, 2.0, 2)
        # Every stream has a model from its k = 0 on.
        s.probe.spin_until(lambda: len(s.models) == 202, what='models of the second run',
                           timeout=60)
        s.probe.spin_until(lambda: len(s.errors) == 2 * (101 - HORIZON),
                           what='forecast errors of both runs')

        def counted():
            diag = s.diagnostics_of('identifier')
            return diag is not None and diag['streams'] == '1' and diag['models'] == '202'
        s.probe.spin_until(counted, what='identifier diagnostics after the restart')
        assert 'new sample stream' in s.identifier.output
    finally:
        s.close()
    ks = [model_codec.decode_model(m).k for m in s.models]
    assert ks == list(range(101)) + list(range(101))


def test_simulator_parameter_validation_names_the_parameter():
    proc = NodeProcess('engine_simulator_node', private_domain_id(),
                       ['-p', 'altitude_m:=20000.0'])
    try:
        assert proc.wait(timeout=30) == 2
        assert 'altitude_m' in proc.output and 'invalid parameter' in proc.output
    finally:
        proc.close()


def test_nodes_run_on_simulated_time_from_the_clock_topic(tmp_path):
    # 6 s of flight at 10x real time with /clock: the identifier (use_sim_time) stamps and times
    # its diagnostics on simulated time, every 0.5 s of it, not on the wall clock.
    s = Suite(tmp_path, start_predictor=False, identifier_args=[
        '-p', 'use_sim_time:=true', '-p', 'diagnostics_period_s:=0.5'])
    try:
        s.wait_ready(1)
        sim = s.start('engine_simulator_node', SIM_ARGS + [
            '-p', 'duration_s:=6.0', '-p', 'wait_for_subscribers:=1',
            '-p', 'publish_clock:=true'])
        s.probe.spin_until(lambda: len(s.models) == 300, what='a model for every sample',
                           timeout=60)
        assert sim.stop() == 0, sim.output
    finally:
        s.close()
    stamps = [a.header.stamp.sec + 1e-9 * a.header.stamp.nanosec for a in s.diagnostics
              if a.status[0].name.endswith('identifier')]
    on_sim_time = [t for t in stamps if 0.0 < t <= 6.0]
    assert len(on_sim_time) >= 8, stamps             # ~12 in 0.6 s of wall time
    assert on_sim_time == sorted(on_sim_time)
    assert all(t < 1e6 for t in stamps), stamps         # never a wall-clock stamp


def test_simulator_mode_changes_at_run_time_through_the_parameter_service(tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    def string_parameter(name, value):
        return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                         string_value=value))

    s = Suite(tmp_path, start_predictor=False)
    try:
        s.wait_ready(1)
        sim = s.start('engine_simulator_node', [
            '--params-file', 'config/engine_simulator.yaml', '-p', 'speed_up:=1.0',
            '-p', 'duration_s:=60.0', '-p', 'wait_for_subscribers:=1',
            '-p', 'diagnostics_period_s:=0.2', '-p', 'fuel_command_timeout_s:=1000.0'])
        client = s.probe.node.create_client(SetParameters, '/engine_simulator/set_parameters')
        s.probe.spin_until(lambda: client.service_is_ready(), what='the parameter service')

        def set_parameter(parameter):
            future = client.call_async(SetParameters.Request(parameters=[parameter]))
            s.probe.spin_until(future.done, what=f'set {parameter.name}')
            return future.result().results[0]
        assert set_parameter(string_parameter('mode', 'external')).successful
        refused = set_parameter(string_parameter('mode', 'fast'))
        assert not refused.successful and 'fast' in refused.reason
        fixed = set_parameter(string_parameter('scenario', 'hover'))
        assert not fixed.successful and 'read-only' in fixed.reason

        def mode_is(mode):
            diag = s.diagnostics_of('engine_simulator')
            return diag is not None and diag['mode'] == mode
        s.probe.spin_until(lambda: mode_is('external'), what='mode external in diagnostics')
        assert set_parameter(string_parameter('mode', 'governor')).successful
        s.probe.spin_until(lambda: mode_is('governor'), what='mode governor in diagnostics')
        assert sim.stop() == 0, sim.output
    finally:
        s.close()
