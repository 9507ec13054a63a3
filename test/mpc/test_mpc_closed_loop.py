"""
Closed loop: engine simulator ('external') + MLOS-ELM online + LTV-MPC.

In-process first (lpv_ident.mpc.closed_loop, no rclpy), then real node processes on a private
ROS domain (marked ``ros``): the MPC node alone against the test's probe for the corrupted-model
fallback, and the whole loop (simulator, identifier, MPC) when the node suite is present.
"""

import contextlib
import copy
from dataclasses import replace
import importlib.util
import math
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.evaluation.dynamics import discrete_plant_model
from lpv_ident.evaluation.tuning import TUNING_FLIGHTS, tuning_profile
from lpv_ident.identification.config import PRODUCT_RANGES
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.mpc.closed_loop import (FEEDBACK_ESTIMATOR, for_mpc_loop, identification_flight,
                                       identifier_config, identifier_inputs,
                                       LOAD_INPUT_RADIUS, LOAD_RANGE_KW, run_loop,
                                       with_load_input)
from lpv_ident.mpc.ltv_mpc import LTVMPC, MPCConfig
from lpv_ident.ros import model_codec
from lpv_ident.ros.mpc_training import save_trained_state
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

#: np band of the closed loop (percent from 100 %) on the short load-step scenario.
NP_BAND_PCT = 0.1
#: The same in separate processes: under CPU load a command can miss its sample (two samples
#: of input delay instead of one), so the band is wider.
PROCESS_BAND_PCT = 0.3
SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
MODEL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def product_settings():
    """Return the loop's identifier in product mode (the paper's threshold, product ranges)."""
    return identifier_config(mode='product', delta_pct=0.005, range_min=PRODUCT_RANGES[0],
                             range_max=PRODUCT_RANGES[1])


@pytest.fixture(scope='module')
def scenario(tmp_path_factory):
    """Return a 12 s profile: 4 s steady at 20 m/s, 0.6 m/s^2 to 23 m/s, hold (load steps)."""
    path = tmp_path_factory.mktemp('mpc') / 'load_steps.csv'
    path.write_text('time_s,speed_mps,altitude_m\n0,20,0\n4,20,0\n9,23,0\n12,23,0\n')
    return str(path)


@pytest.fixture(scope='module')
def trained():
    """Return a function giving a fresh copy of the identifier after the identification flight."""
    identifier = MLOSELM(identifier_config())
    k = identification_flight(identifier, 0.0)

    def fresh():
        return copy.deepcopy(identifier), k + 10
    return fresh


def test_closed_loop_holds_np_better_than_the_governor(scenario, trained):
    config = MPCConfig()
    identifier, k0 = trained()
    mpc = run_loop(0.0, 'mpc', config, 0.0, identifier, k0, scenario=scenario)
    governor = run_loop(0.0, 'governor', config, 0.0, scenario=scenario)
    fig, gov = mpc.figures(config), governor.figures(config)
    assert mpc.status_counts == {'ok': 600}
    assert fig['governor_samples'] == 0
    assert fig['np_max_dev_pct'] < NP_BAND_PCT
    assert fig['np_max_dev_pct'] < gov['np_max_dev_pct']
    assert fig['np_rms_dev_pct'] < 0.5 * gov['np_rms_dev_pct']
    assert all(fig[key] == 0 for key in fig if key.endswith('violations'))
    np.testing.assert_allclose(fig['fuel_kg'], gov['fuel_kg'], rtol=0.01)


def test_under_noise_the_rate_limit_holds_on_what_is_sent(scenario, trained):
    """
    0.2 % noise on every sensor, the MPC on the plant's own linearization (bench --oracle).

    From the measured start: with the measured fuel flow as the base of its moves the
    sensor's noise comes on top of moves at the rate limit; with its own last command (the
    default) the limit holds.
    """
    oracle = discrete_plant_model(0.0, 20.0, MPCConfig().sample_period_s)
    violations = {}
    for source in ('command', 'measured'):
        config = MPCConfig(input_source=source, state_estimate='measured')
        identifier, k0 = trained()
        loop = run_loop(0.0, 'mpc', config, 0.0, identifier, k0, scenario=scenario,
                        noise=True, corrupt=lambda i, model: oracle)
        fig = loop.figures(config)
        assert fig['governor_samples'] == 0
        violations[source] = fig['wf_rate_violations']
    assert violations['command'] == 0
    assert violations['measured'] > 30          # of 600 samples


def test_with_the_load_as_input_product_mode_learns_a_stable_np_mode_under_feedback():
    """
    The MPC's identification flight (PI on np, fuel dither, speeds 0-30 m/s), product mode.

    Fuel alone: the PI's fuel follows the load, and the model learns the load's effect as
    the fuel's, an unstable NP mode (+2.5 1/s measured). With the load as second input the
    NP mode is the power turbine's near-integrator and the model is trusted.
    """
    settings = product_settings()
    poles = {}
    for name, config in (('fuel', settings), ('fuel and load', with_load_input(settings))):
        identifier = MLOSELM(config)
        identification_flight(identifier, 0.0)
        model = identifier.model
        poles[name] = np.log(np.abs(np.linalg.eigvals(model.to_physical().A))) / 0.02
        if name == 'fuel and load':
            assert model.input_names == ('wf_kgps', 'load_kw') and model.health.valid
            assert model.to_physical().B[1, 1] < 0.0        # more load, np falls
    assert max(poles['fuel']) > 0.5, poles                 # 1/s
    assert max(poles['fuel and load']) < 0.05, poles


def test_under_noise_the_mpc_loop_identifier_keeps_its_models_in_use():
    """
    0.2 % noise on every sensor, the MPC (filtered start) on product-mode models online.

    The identifier learns on the noisy identification flight, then the MPC flies tuning
    flight 0 (180 s). With :func:`for_mpc_loop` (the load as input, least squares) every
    model is used, its poles stay real and np stays nearer 100 % than under the governor
    (measured 0.088 against 0.112 %); with the default 'auto' estimator this loop was lost
    at 21.9 s (docs/mpc.md).
    """
    profile_seed, altitude, seed = TUNING_FLIGHTS[0]
    settings = product_settings()
    identifier = MLOSELM(for_mpc_loop(settings))
    k = identification_flight(identifier, altitude, seed=seed, noise=True)
    config = MPCConfig(state_estimate='filtered')
    flown = {'noise': True, 'seed': seed, 'profile': tuning_profile(profile_seed, altitude)}
    loop = run_loop(altitude, 'mpc', config, 0.0, identifier, k + 10, **flown)
    governor = run_loop(altitude, 'governor', config, 0.0, **flown)
    fig, gov = loop.figures(config), governor.figures(config)
    assert loop.status_counts == {'ok': loop.t_s.size - 1}
    assert fig['governor_samples'] == 0
    assert fig['np_max_dev_pct'] < gov['np_max_dev_pct'], (fig, gov)
    assert all(fig[key] == 0 for key in fig if key.endswith('violations')), fig
    poles = np.linalg.eigvals(identifier.model.to_physical().A)
    assert np.all(poles.imag == 0.0) and np.all(np.abs(poles) <= LOAD_INPUT_RADIUS), poles


def test_the_mpc_overlay_file_is_for_mpc_loop_of_the_shipped_file():
    from lpv_ident.identification.config import IdentifierConfig
    from lpv_ident.utils.params_file import load_ros_parameters
    config_dir = Path(__file__).resolve().parents[2] / 'config'
    params = load_ros_parameters(config_dir / 'identifier.yaml', 'identifier')
    params.update(load_ros_parameters(config_dir / 'identifier_mpc.yaml', 'identifier'))
    shipped = IdentifierConfig.from_yaml(config_dir / 'identifier.yaml')
    assert IdentifierConfig.from_dict(params) == for_mpc_loop(shipped)
    assert for_mpc_loop(shipped) == with_load_input(shipped).replace(
        estimator=FEEDBACK_ESTIMATOR)


def test_the_mpc_training_identifier_is_the_overlay_or_paper_mode():
    from lpv_ident.identification.config import IdentifierConfig
    from lpv_ident.ros.mpc_training import mpc_identifier_config
    config_dir = Path(__file__).resolve().parents[2] / 'config'
    assert mpc_identifier_config() == for_mpc_loop(
        IdentifierConfig.from_yaml(config_dir / 'identifier.yaml'))
    assert mpc_identifier_config('paper') == identifier_config()
    with pytest.raises(InputError, match='mode must be one of'):
        mpc_identifier_config('robust')


def test_with_load_input_inserts_the_load_after_the_fuel():
    config = identifier_config()
    loaded = with_load_input(config)
    assert loaded.input_names == ('wf_kgps', 'load_kw')
    at = len(config.state_names) + len(config.input_names)
    assert loaded.range_min[at] == LOAD_RANGE_KW[0] and loaded.range_max[at] == LOAD_RANGE_KW[1]
    assert loaded.range_min[:at] + loaded.range_min[at + 1:] == tuple(config.range_min)
    assert len(loaded.hidden_per_group) == len(config.hidden_per_group) + 1
    assert loaded.max_spectral_radius == LOAD_INPUT_RADIUS
    assert with_load_input(loaded) == loaded
    with pytest.raises(InputError, match='no input'):
        identifier_inputs(MLOSELM(config.replace(input_names=('wf_kgps', 'igv_deg'),
                                                 hidden_per_group=(2, 2, 2, 2),
                                                 range_min=loaded.range_min,
                                                 range_max=loaded.range_max)), 0.05, 560.0)


def test_under_noise_a_measured_load_beats_the_governor(scenario, trained):
    """
    0.2 % noise (load reading too), the MPC on the plant's linearization, filtered start.

    With the load power as a measured disturbance (``load_inertia_kgm2`` of the simulator's
    rotor) np stays nearer 100 % than under the governor, whose HMU gets the load demand;
    without it the MPC must find the load in np's noise (measured 0.079 against 0.138 % max,
    governor 0.122 %; seeds 1 and 2: 0.096 / 0.135 / 0.119 and 0.066 / 0.194 / 0.115).
    """
    oracle = discrete_plant_model(0.0, 20.0, MPCConfig().sample_period_s)
    inertia = EngineSimulator(SimulatorConfig()).rotor.inertia_per_engine_kgm2
    figures = {}
    for name, inertia_kgm2 in (('load', inertia), ('no load', 0.0)):
        config = MPCConfig(state_estimate='filtered', load_inertia_kgm2=inertia_kgm2)
        identifier, k0 = trained()
        loop = run_loop(0.0, 'mpc', config, 0.0, identifier, k0, scenario=scenario,
                        noise=True, corrupt=lambda i, model: oracle)
        figures[name] = loop.figures(config)
        assert figures[name]['governor_samples'] == 0
    governor = run_loop(0.0, 'governor', config, 0.0, scenario=scenario, noise=True)
    gov = governor.figures(config)
    assert figures['load']['np_max_dev_pct'] < 0.75 * figures['no load']['np_max_dev_pct']
    assert figures['load']['np_rms_dev_pct'] < 0.75 * figures['no load']['np_rms_dev_pct']
    assert figures['load']['np_max_dev_pct'] < gov['np_max_dev_pct']
    assert all(figures['load'][key] == 0 for key in figures['load']
               if key.endswith('violations'))


def test_tight_t44_limit_binds_and_holds(scenario, trained):
    """
    T44 limit 5 K under the unconstrained MPC's peak: it binds, and holds.

    The limit acts on the predicted T44, so the identified model's error on the fuel-to-T44
    feed-through may let a few samples pass by up to a few kelvin. The price is np: the
    engine may not deliver the power the load step asks for, so np droops.
    """
    identifier, k0 = trained()
    free = run_loop(0.0, 'mpc', MPCConfig(), 0.0, identifier, k0, scenario=scenario)
    limit = float(np.max(free.t44_k)) - 5.0
    config = MPCConfig(t44_max_k=limit)
    identifier, k0 = trained()
    bound = run_loop(0.0, 'mpc', config, 0.0, identifier, k0, scenario=scenario)
    assert bound.status_counts == {'ok': 600}
    assert np.max(bound.t44_k) < limit + 3.0
    assert np.sum(bound.t44_k > limit + 0.5) <= 6             # 1 % of the samples
    assert np.max(bound.t44_k) > limit - 3.0                   # the limit is active
    assert np.max(np.abs(bound.np_pct - 100.0)) < 10 * NP_BAND_PCT


def test_corrupted_models_fall_back_to_the_governor(scenario, trained):
    config = MPCConfig()
    identifier, k0 = trained()

    def corrupt(i, model):
        if i < 100:
            return model
        A = model.A.copy()
        A[0, 0] = math.nan
        return replace(model, A=A)

    loop = run_loop(0.0, 'mpc', config, 0.0, identifier, k0, scenario=scenario,
                    corrupt=corrupt)
    release = int(round(config.release_after_s / config.sample_period_s))
    assert loop.status_counts['non_finite_model'] == release + 1
    assert loop.status_counts['ok'] == 100
    # Held command during the fallback, then the governor from the release on.
    held = loop.wf_kgps[101:101 + release]
    np.testing.assert_allclose(held, held[0])
    assert loop.mode[101 + release:].max() == 0.0
    assert loop.mode[:100].min() == 1.0
    # Bumpless: the governor then does about as well as when it flies the whole scenario.
    governor = run_loop(0.0, 'governor', config, 0.0, scenario=scenario)
    worst = np.max(np.abs(governor.np_pct - 100.0))
    assert np.max(np.abs(loop.np_pct - 100.0)) < 1.25 * worst
    assert np.max(np.abs(loop.np_pct[:150] - 100.0)) < NP_BAND_PCT   # hold + handover bump


# ---------------------------------------------------------------------------- processes
def model_message(model, t_s):
    """Encode ``model`` at time ``t_s`` as the identifier node does (Float64MultiArray)."""
    layout, data = model_codec.encode_model(model)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=d.label, size=d.size, stride=d.stride)
                      for d in layout]
    data = data.copy()
    t_index = next(d.stride for d in layout if d.label == 't_s')
    data[t_index] = t_s
    msg.data = data.tolist()
    return msg


def sample_message(k, values):
    """Return the JointState of sample k (stamp = k * 20 ms)."""
    msg = JointState()
    msg.name = ['sample_index', *values]
    msg.position = [float(k), *values.values()]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 20_000_000, 1_000_000_000)
    return msg


def diagnostics_value(messages, key, node='mpc_controller'):
    """Return the latest value of ``key`` in the diagnostics of ``node`` (or None)."""
    for msg in reversed(messages):
        for status in msg.status:
            if status.name.endswith(node):
                values = {kv.key: kv.value for kv in status.values}
                if key in values:
                    return values[key]
    return None


@contextlib.contextmanager
def mpc_node(model, *params):
    """
    Start the MPC node alone on a private domain and publish ``model`` (a message) to it.

    Yields (probe, node, publish(k, values) -> waits for command k, commands, diagnostics).
    """
    from ros_helpers import NodeProcess, private_domain_id, Probe
    domain = private_domain_id()
    probe = Probe(domain)
    args = ['-p', 'diagnostics_period_s:=0.1', '-p', 'model_timeout_s:=10.0']
    node = NodeProcess('mpc_controller_node', domain,
                       args + [arg for param in params for arg in ('-p', param)])
    try:
        sample_pub = probe.node.create_publisher(JointState, 'sample', SAMPLE_QOS)
        model_pub = probe.node.create_publisher(Float64MultiArray, 'model', MODEL_QOS)
        commands = probe.collect(Float64, 'fuel_command', 10)
        diagnostics = probe.collect(DiagnosticArray, 'diagnostics', 10)
        probe.wait_subscribers(sample_pub, 1)
        probe.wait_subscribers(model_pub, 1)
        model_pub.publish(model)
        probe.spin_until(lambda: diagnostics_value(diagnostics, 'models') == '1', 20.0,
                         'the model to be received')

        def publish(k, values, wait=True):
            sample_pub.publish(sample_message(k, values))
            if wait:
                probe.spin_until(lambda: len(commands) >= k, 10.0, f'command {k}')
        yield probe, node, model_pub, publish, commands, diagnostics
    finally:
        node.close()
        probe.close()


@pytest.mark.ros
def test_mpc_node_takes_the_load_from_the_sample(trained):
    """``load_kw`` of the sample reaches the controller; a sample without it is counted."""
    identifier, _ = trained()
    message = model_message(identifier.model, 0.0)
    base = {'ng_pct': 91.5, 'np_pct': 100.0, 'p3_kpa': 1150.0, 't44_k': 870.0,
            'wf_kgps': 0.053}
    samples = [dict(base, load_kw=560.0 + 20.0 * (k > 5)) if k <= 10 else dict(base)
               for k in range(1, 14)]
    # The same controller in process: the node translates, the core decides.
    reference = LTVMPC(MPCConfig(load_inertia_kgm2=0.781, model_timeout_s=10.0))
    reference.set_model(model_codec.decode_model(message, allow_non_finite=True), 0.02)
    expected = [reference.step(0.02 * k, [v['ng_pct'], v['np_pct']],
                               [v['ng_pct'], v['np_pct'], v['p3_kpa'], v['t44_k']],
                               v['wf_kgps'], v).command_kgps
                for k, v in enumerate(samples, start=1)]
    assert reference.n_missing_inputs == 3 and reference.measured_w[1] < 0.0
    with mpc_node(message, 'load_inertia_kgm2:=0.781') as (
            probe, _, _, publish, commands, diagnostics):
        for k, values in enumerate(samples, start=1):
            publish(k, values)
        assert [c.data for c in commands] == expected
        probe.spin_until(lambda: diagnostics_value(diagnostics, 'missing_inputs') == '3', 10.0,
                         'three samples without a load counted')
        assert diagnostics_value(diagnostics, 'bad_samples') == '0'


@pytest.mark.ros
def test_mpc_node_holds_then_releases_on_a_corrupted_model(trained):
    identifier, _ = trained()
    model = identifier.model
    values = {'ng_pct': 91.5, 'np_pct': 100.0, 'p3_kpa': 1150.0, 't44_k': 870.0,
              'wf_kgps': 0.053}
    with mpc_node(model_message(model, 0.0), 'release_after_s:=0.5') as (
            probe, node, model_pub, publish, commands, diagnostics):
        for k in range(1, 11):
            publish(k, values)
        assert diagnostics_value(diagnostics, 'count.ok') is not None
        good = commands[-1].data
        assert 0.012 <= good <= 0.0989
        corrupted = model_message(model, 0.2)
        a_dim = next(d for d in corrupted.layout.dim if d.label.startswith('A['))
        data = list(corrupted.data)
        data[a_dim.stride] = math.nan
        corrupted.data = data
        model_pub.publish(corrupted)
        probe.spin_until(lambda: diagnostics_value(diagnostics, 'models') == '2', 20.0,
                         'the corrupted model to be received')
        # Held: the same command while within release_after_s (0.5 s = 25 samples) ...
        for k in range(11, 31):
            publish(k, values)
        assert {round(c.data, 12) for c in commands[10:30]} == {round(good, 12)}
        probe.spin_until(lambda: diagnostics_value(diagnostics, 'status') == 'non_finite_model',
                         10.0, 'the fallback status')
        # ... then released: no command any more (the simulator's governor takes over).
        for k in range(31, 45):
            publish(k, values, wait=False)
        probe.spin_until(lambda: diagnostics_value(diagnostics, 'released') == 'True'
                         and diagnostics_value(diagnostics, 'samples') == '44', 10.0,
                         'the release')
        assert len(commands) == 35           # k = 36 is 0.5 s after the first held one
        assert node.alive()


SUITE_READY = importlib.util.find_spec('lpv_ident.ros.nodes.engine_simulator_node') is not None


@pytest.mark.ros
@pytest.mark.skipif(not SUITE_READY, reason='engine_simulator_node not present')
def test_suite_closed_loop_then_model_stream_stops(tmp_path, scenario):
    """
    Simulator ('external'), identifier (restored after the identification flight) and MPC.

    np stays in the band under the MPC; when the identifier stops, the MPC times out on the
    model, holds, releases, and the simulator's governor takes over (both in diagnostics).
    """
    from ros_helpers import NodeProcess, private_domain_id, Probe
    state = tmp_path / 'identifier_state.npz'
    assert save_trained_state(str(state), 0.0) > 4000
    domain = private_domain_id()
    probe = Probe(domain)
    samples = probe.collect(JointState, 'sample', SAMPLE_QOS)
    diagnostics = probe.collect(DiagnosticArray, 'diagnostics', 10)
    nodes = []
    try:
        nodes.append(NodeProcess('mpc_controller_node', domain,
                                 ['-p', 'diagnostics_period_s:=0.2']))
        nodes.append(NodeProcess('identifier_node', domain, [
            '-p', f'state_file:={state}', '-p', 'diagnostics_period_s:=0.5']))
        probe.wait_publishers('fuel_command')
        probe.wait_publishers('model')
        nodes.append(NodeProcess('engine_simulator_node', domain, [
            '-p', f'scenario:={scenario}', '-p', 'mode:=external', '-p', 'speed_up:=1.0',
            # 1 s of silence before the governor takes over: a stall of the shared CI cores
            # longer than 0.3 s (it failed once in CI) must not count as a silent controller
            '-p', 'wait_for_subscribers:=3', '-p', 'fuel_command_timeout_s:=1.0',
            '-p', 'diagnostics_period_s:=0.2', '-p', 'publish_signals:=false']))

        def np_of(msg):
            return msg.position[list(msg.name).index('np_pct')]

        def t_of(msg):
            return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec

        probe.spin_until(lambda: samples and t_of(samples[-1]) >= 6.0, 40.0, '6 s of samples')
        under_mpc = [np_of(m) for m in samples]
        assert diagnostics_value(diagnostics, 'mode', 'engine_simulator') == 'external'
        assert diagnostics_value(diagnostics, 'governor_fallbacks', 'engine_simulator') == '0'
        assert diagnostics_value(diagnostics, 'status') == 'ok'
        assert max(abs(v - 100.0) for v in under_mpc) < PROCESS_BAND_PCT
        nodes[1].stop()                                  # the model stream stops
        probe.spin_until(
            lambda: diagnostics_value(diagnostics, 'mode', 'engine_simulator') == 'governor',
            20.0, 'the governor to take over')
        assert diagnostics_value(diagnostics, 'status') == 'model_timeout'
        probe.spin_until(lambda: diagnostics_value(diagnostics, 'released') == 'True', 5.0,
                         'the MPC release in diagnostics')
        assert int(diagnostics_value(diagnostics, 'governor_fallbacks', 'engine_simulator')) == 1
        probe.spin_until(lambda: t_of(samples[-1]) >= 11.9, 20.0, 'the scenario end')
        assert max(abs(np_of(m) - 100.0) for m in samples) < PROCESS_BAND_PCT
    finally:
        for node in nodes:
            node.close()
        probe.close()
