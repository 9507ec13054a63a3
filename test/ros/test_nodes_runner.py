"""The runner: whole suite in processes, summary, bag, and a clean stop on SIGINT."""

import signal
import subprocess
import time

from lpv_ident.ros import bag
import pytest
from runner_helpers import finish, start_runner
import yaml

pytestmark = pytest.mark.ros


def bag_counts(path):
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


def test_runner_runs_a_short_scenario_and_records_it(tmp_path):
    bag_path = tmp_path / 'bag'
    proc, log = start_runner(tmp_path, '--duration', '3', '--speed-up', '10', '--bag',
                             str(bag_path))
    assert finish(proc, 150) == 0, log.read_text()
    out = log.read_text()
    assert 'samples 151, models 151' in out
    # Every loss accounted for in the summary (none here).
    assert ('losses: samples published 151, reached the identifier 151 (lost upstream 0 in '
            'gaps, largest 0), rejected 0') in out
    assert 'models published 151, reached the predictor 151, not forecast 0' in out
    assert 'forecasts 151: scored 146, not scored 0, pending at the end 5' in out
    assert 'heard by this monitor 146 of 146' in out
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (runner and nodes)' in out
    assert 'k+5 forecast error' in out and '146 forecasts' in out
    assert 'node exit statuses: engine_simulator 0, identifier 0, predictor 0, recorder 0' in out
    assert 'Failed to publish log message to rosout' not in out and 'Traceback' not in out
    counts = bag_counts(bag_path)
    assert counts['/sample'] == 151 and counts['/model'] == 151
    assert counts['/forecast_error'] == 146
    assert sum(1 for _ in bag.read_messages(bag_path, ['/forecast'])) == 151
    # The summary reports what the closed bag holds, as numbers.
    line = next(row for row in out.splitlines() if row.startswith(f'bag {bag_path} (mcap): '))
    summary = dict(item.rsplit(' ', 1) for item in line.split('): ', 1)[1].split(', '))
    assert {topic: int(n) for topic, n in summary.items()} == counts


def test_sigint_stops_every_node_cleanly_and_leaves_a_complete_bag(tmp_path):
    bag_path = tmp_path / 'bag'
    proc, log = start_runner(tmp_path, '--duration', '120', '--speed-up', '2', '--bag',
                             str(bag_path), '--status-period', '0.2')
    deadline = time.monotonic() + 120
    while 'models 1' not in log.read_text():   # a status line with models >= 10
        assert proc.poll() is None, log.read_text()
        if time.monotonic() > deadline:
            finish(proc, 0.1)
        try:
            proc.wait(timeout=0.2)
        except subprocess.TimeoutExpired:
            pass
    proc.send_signal(signal.SIGINT)
    assert finish(proc, 60) == 0, log.read_text()
    out = log.read_text()
    assert 'stopped by signal' in out
    assert 'engine_simulator 0, identifier 0, predictor 0, recorder 0' in out
    assert 'Failed to publish log message to rosout' not in out and 'Traceback' not in out
    counts = bag_counts(bag_path)
    assert counts['/sample'] > 0 and counts['/model'] > 0
    stored = list(bag.read_messages(bag_path, ['/sample']))
    assert len(stored) == counts['/sample']
    ks = [int(bag.deserialize(m.rawdata, 'sensor_msgs/msg/JointState').position[0])
          for m in stored]
    assert ks == list(range(len(ks)))


def test_runner_with_the_mpc_in_the_loop_holds_np(tmp_path):
    # Identification flight in process, then simulator (external fuel) + identifier
    # (restored) + predictor + mpc_controller as processes, 10 s of the Figure 3 flight at
    # the default 2x real time (the governor took over at start in 5 of 6 short runs before
    # the silence limit was set in wall-clock time).
    scratch = tmp_path / 'tmp'
    scratch.mkdir()
    proc, log = start_runner(tmp_path, '--mpc', '--duration', '10',
                             '--quiet', env={'TMPDIR': str(scratch)})
    assert finish(proc, 240) == 0, log.read_text()
    assert list(scratch.iterdir()) == []   # the trained state and overrides were removed
    out = log.read_text()
    line = next(row for row in out.splitlines() if row.startswith('MPC: '))
    deviation = float(line.split('max |np - 100 %| ')[1].split(' %')[0])
    # Band of the separate-process MPC tests (a late command under CPU load costs a sample).
    assert deviation < 0.3, line
    assert 'simulator mode external' in line
    commands = int(line.split('commands ')[1].split(',')[0])
    assert commands > 400, line
    assert ('node exit statuses: engine_simulator 0, mpc_controller 0, identifier 0, '
            'predictor 0') in out
