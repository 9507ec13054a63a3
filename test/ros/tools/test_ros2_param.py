"""
``ros2 param set/get/describe`` on the running nodes, with good and bad values.

Every parameter is read-only after start (refused with the reason) or live: validated, and then
applied (the node behaves differently) or refused with the node unchanged.
"""

import threading
import time

from installed import Installed, quiet_domain_id
from lpv_ident.ros.qos import MODEL_SUB_QOS, sample_sub_qos, STREAM_SUB_QOS
import pytest
from ros_helpers import private_domain_id, Probe
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
import yaml

pytestmark = pytest.mark.ros
CLI = ('--no-daemon',)
REFUSED = 'Setting parameter failed'
DONE = 'Set parameter successful'


class Nodes:
    """
    Simulator, identifier and predictor under ros2 run, and the test's probe.

    The probe spins in a thread of its own, so that it keeps up with the stream while the
    test waits for a ros2 command (a backlog would make message counts lag the nodes).
    """

    def __init__(self, ros):
        self.ros = ros
        self.probe = Probe(ros.domain_id)
        self.samples = self.probe.collect(JointState, 'sample', sample_sub_qos())
        self.models = self.probe.collect(Float64MultiArray, 'model', MODEL_SUB_QOS)
        self.priors = self.probe.collect(JointState, 'prior_error', STREAM_SUB_QOS)
        self.forecasts = self.probe.collect(JointTrajectory, 'forecast', STREAM_SUB_QOS)
        config = ros.share / 'config'
        for name in ('identifier', 'predictor'):
            ros.start('ros2', 'run', 'lpv_ident', name)
        ros.start('ros2', 'run', 'lpv_ident', 'engine_simulator', '--ros-args',
                  '--params-file', str(config / 'engine_simulator.yaml'),
                  '-p', 'speed_up:=2.0', '-p', 'wait_for_subscribers:=3')
        self._stop = threading.Event()
        self._spinner = threading.Thread(target=self._spin, daemon=True)
        self._spinner.start()
        self.wait_until(lambda: len(self.forecasts) >= 20, 90, 'the suite forecasting')

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.probe.executor.spin_once(timeout_sec=0.05)

    def wait_until(self, condition, timeout: float, what: str) -> None:
        """Wait (the probe spinning meanwhile) until ``condition()`` holds."""
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            time.sleep(0.02)

    def set_param(self, node: str, name: str, value: str) -> str:
        result = self.ros.ros2('param', 'set', *CLI, '--timeout', '10', node, name, value)
        return result.stdout + result.stderr

    def get(self, node: str, name: str) -> str:
        result = self.ros.ros2('param', 'get', *CLI, '--timeout', '10', node, name)
        assert result.returncode == 0, result.stderr
        return result.stdout.strip()

    def dump(self, node: str) -> dict:
        """Return every parameter value of ``node`` (ros2 param dump)."""
        result = self.ros.ros2('param', 'dump', *CLI, '--timeout', '10', node)
        assert result.returncode == 0, result.stderr
        return next(iter(yaml.safe_load(result.stdout).values()))['ros__parameters']

    def describe(self, node: str, *names: str) -> str:
        result = self.ros.ros2('param', 'describe', *CLI, '--timeout', '10', node, *names)
        assert result.returncode == 0, result.stderr
        return result.stdout

    def spin_for(self, box: list, count: int) -> None:
        """Spin until ``box`` has ``count`` more messages."""
        target = len(box) + count
        self.wait_until(lambda: len(box) >= target, 60, f'{count} more messages')

    def close(self):
        self._stop.set()
        self._spinner.join()
        self.probe.close()


@pytest.fixture(scope='module')
def nodes(workspace, user_env, warm_cache, tmp_path_factory):
    """One running suite for the whole module (each ros2 command costs a second)."""
    ros = Installed(workspace / 'install', user_env, quiet_domain_id(private_domain_id()),
                    tmp_path_factory.mktemp('params'))
    made = Nodes(ros)
    yield made
    made.close()
    ros.close()


def description_of(text: str, name: str) -> str:
    """Return the describe block of parameter ``name``."""
    return text.split(f'Parameter name: {name}\n')[1].split('Parameter name:')[0]


def test_identifier_configuration_is_read_only_and_its_node_settings_live(nodes):
    for name, value in (('delta_pct', '-1.0'), ('delta_pct', 'abc'), ('mode', 'bogus')):
        out = nodes.set_param('/identifier', name, value)
        assert REFUSED in out and 'read-only' in out, (name, value, out)
    out = nodes.set_param('/identifier', 'save_every', '-1')
    assert REFUSED in out and 'out of range' in out, out
    values = nodes.dump('/identifier')
    assert (values['delta_pct'], values['mode'], values['save_every']) == (0.005, 'product', 0)
    assert values['publish_prior_error'] is True
    text = nodes.describe('/identifier', 'delta_pct', 'mode', 'save_every', 'forgetting')
    delta = description_of(text, 'delta_pct')
    assert 'Type: double' in delta and 'percent' in delta and 'Read only: true' in delta
    assert 'Additional constraints: >= 0' in delta
    assert 'one of: product, paper' in description_of(text, 'mode')
    assert 'Additional constraints: > 0; <= 1' in description_of(text, 'forgetting')
    save_every = description_of(text, 'save_every')
    assert 'Min value: 0' in save_every and 'Read only' not in save_every

    # publish_prior_error is applied: the a-priori errors stop while the models go on.
    assert DONE in nodes.set_param('/identifier', 'publish_prior_error', 'false')
    nodes.spin_for(nodes.models, 5)              # what was in flight has arrived
    stopped_at = len(nodes.priors)
    nodes.spin_for(nodes.models, 40)
    assert len(nodes.priors) == stopped_at


def test_predictor_horizon_is_read_only_and_sample_period_is_applied(nodes):
    out = nodes.set_param('/predictor', 'horizon', '0')
    assert REFUSED in out and 'read-only' in out, out
    assert REFUSED in nodes.set_param('/predictor', 'sample_period_s', '-0.02')
    horizon = description_of(nodes.describe('/predictor', 'horizon'), 'horizon')
    assert 'Min value: 1' in horizon and 'Max value: 1000' in horizon
    assert 'Read only: true' in horizon and 'Steps ahead' in horizon
    values = nodes.dump('/predictor')
    assert (values['horizon'], values['sample_period_s']) == (5, 0.02)
    assert DONE in nodes.set_param('/predictor', 'sample_period_s', '0.05')
    nodes.spin_for(nodes.forecasts, 10)
    last = nodes.forecasts[-1].points[-1].time_from_start       # j = 5 steps of 0.05 s
    assert (last.sec, last.nanosec) == (0, 250_000_000)


def test_simulator_speed_up_and_mode_are_live_its_flight_read_only(nodes):
    def rate_hz() -> float:
        # over 300 samples (1.5-3 s), so that a busy moment of the shared cores barely counts
        start, first = len(nodes.samples), time.monotonic()
        nodes.spin_for(nodes.samples, 300)
        return (len(nodes.samples) - start) / (time.monotonic() - first)

    before = rate_hz()
    out = nodes.set_param('/engine_simulator', 'speed_up', 'fast')
    assert REFUSED in out and 'type' in out, out
    out = nodes.set_param('/engine_simulator', 'altitude_m', '100.0')
    assert REFUSED in out and 'read-only' in out, out
    # A valid choice the simulator itself refuses (no fuel schedule in this flight).
    out = nodes.set_param('/engine_simulator', 'mode', 'open_loop')
    assert REFUSED in out and 'wf_kgps' in out, out
    values = nodes.dump('/engine_simulator')
    assert (values['speed_up'], values['mode'], values['altitude_m']) == (2.0, 'governor', 0.0)

    assert DONE in nodes.set_param('/engine_simulator', 'speed_up', '4')      # an integer: taken
    nodes.spin_for(nodes.samples, 20)
    assert rate_hz() > 1.3 * before   # 2x when the cores are free; unchanged would be 1x
    assert DONE in nodes.set_param('/engine_simulator', 'mode', 'external')
    values = nodes.dump('/engine_simulator')
    assert (values['speed_up'], values['mode']) == (4.0, 'external')
    text = nodes.describe('/engine_simulator', 'altitude_m', 'speed_up', 'mode')
    altitude = description_of(text, 'altitude_m')
    assert 'Min value: 0.0' in altitude and 'Max value: 11000.0' in altitude
    assert ', m' in altitude and 'Read only: true' in altitude
    assert 'Additional constraints: > 0; <= 1000' in description_of(text, 'speed_up')
    assert 'Read only' not in description_of(text, 'mode')
