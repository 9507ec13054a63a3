"""
Every executable under ``ros2 run``; the live suite seen through ros2 node/topic.

The installed package (colcon build, sourced setup.sh), the real ros2 CLI in real processes,
each node in its own process group stopped with SIGINT as a terminal's Ctrl-C stops it.
"""

import re

from installed import clean_output
from lpv_ident.ros.qos import sample_sub_qos
import pytest
from ros_helpers import Probe
from sensor_msgs.msg import JointState
import yaml

pytestmark = pytest.mark.ros
NODES = ('identifier', 'predictor', 'recorder', 'mpc_controller', 'engine_simulator')
OFFLINE = ('run_pipeline', 'replay_bag', 'identify_offline', 'evaluate', 'train_mpc_identifier')
SPEED_UP = 2.0
#: The simulator's sample rate: 50 Hz of simulated time at SPEED_UP x real time.
RATE_HZ = 50.0 * SPEED_UP


@pytest.mark.parametrize('name', OFFLINE)
def test_offline_executables_run_under_ros2_run(ros, name):
    result = ros.ros2('run', 'lpv_ident', name, '--help')
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'usage' in result.stdout.lower()


def sample_index(msg: JointState) -> int:
    """Return the sample index k of a sample message."""
    return int(msg.position[list(msg.name).index('sample_index')])


def test_every_node_runs_and_the_graph_tools_see_the_live_suite(ros, tmp_path):
    probe = Probe(ros.domain_id)
    try:
        samples = probe.collect(JointState, 'sample', sample_sub_qos())
        config = ros.share / 'config'
        args = {'identifier': [], 'predictor': [], 'mpc_controller': [],
                'recorder': ['-p', f'bag_path:={tmp_path / "bag"}'],
                # Four node subscriptions and the probe's.
                'engine_simulator': ['--params-file', str(config / 'engine_simulator.yaml'),
                                     '-p', f'speed_up:={SPEED_UP}',
                                     '-p', 'wait_for_subscribers:=5']}
        jobs = {name: ros.start('ros2', 'run', 'lpv_ident', name, '--ros-args', *args[name])
                for name in NODES}
        probe.spin_until(lambda: len(samples) >= 50, timeout=90, what='50 samples')

        # A fresh ros2 process discovers the graph anew; a busy machine may need a second look.
        wanted = {f'/{name}' for name in NODES}
        for _ in range(5):
            listed = ros.ros2('node', 'list', '--no-daemon', '--spin-time', '3')
            assert listed.returncode == 0, listed.stderr
            if wanted <= set(listed.stdout.split()):
                break
        missing = wanted - set(listed.stdout.split())
        assert not missing, (listed.stdout, {name: (jobs[name].alive(), jobs[name].output[-800:])
                                             for name in NODES if f'/{name}' in missing})

        hz = ros.start('ros2', 'topic', 'hz', '/sample', '--spin-time', '3')
        probe.spin_until(lambda: hz.output.count('average rate') >= 3, timeout=60,
                         what='three rate reports of ros2 topic hz')
        hz.stop()                                 # (ros2 topic hz ends with status 2 on SIGINT)
        rates = [float(r) for r in re.findall(r'average rate: ([0-9.]+)', hz.output)]
        assert 0.7 * RATE_HZ < rates[-1] < 1.3 * RATE_HZ, hz.output

        # The sample stream is volatile: echo --once shows a sample of now, not of the past.
        latest_before = sample_index(samples[-1])
        for _ in range(3):                        # (discovery, as for node list)
            echoed = ros.ros2('topic', 'echo', '--once', '--no-daemon', '--spin-time', '3',
                              '/sample')
            if echoed.returncode == 0:
                break
        assert echoed.returncode == 0, echoed.stderr
        message = yaml.safe_load(echoed.stdout.split('---')[0])
        assert message['name'][0] == 'sample_index'
        assert int(message['position'][0]) >= latest_before, (message, latest_before)

        for name in NODES[::-1]:                  # the simulator first, as the runner does
            assert jobs[name].stop() == 0, jobs[name].output
            assert clean_output(jobs[name].output) == [], jobs[name].output
        assert (tmp_path / 'bag' / 'metadata.yaml').is_file()
    finally:
        probe.close()
