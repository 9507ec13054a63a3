"""
Fault injection, item 8: the runner honours a signal during start-up and reports truthfully.

It starts nothing after the signal, says which node ended how, and leaves no temporary file
behind, also when a start fails.
"""

import signal
import time

import pytest
from runner_helpers import finish, start_runner

pytestmark = pytest.mark.ros


def wait_for_line(proc, log, text, timeout=60.0):
    deadline = time.monotonic() + timeout
    while text not in log.read_text():
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() < deadline, log.read_text()
        time.sleep(0.01)


def test_a_signal_during_start_up_starts_nothing_more_and_is_reported_truthfully(tmp_path):
    scratch = tmp_path / 'tmp'
    scratch.mkdir()
    proc, log = start_runner(tmp_path, '--duration', '30', '--quiet',
                             env={'TMPDIR': str(scratch)})
    # The line comes right before the consumers start; the simulator starts only once
    # their outputs have matched, seconds later.
    wait_for_line(proc, log, 'suite on ROS_DOMAIN_ID=')
    proc.send_signal(signal.SIGINT)
    assert finish(proc, 90) == 0, log.read_text()
    out = log.read_text()
    assert 'scenario figure3' not in out          # the simulator never ran
    lines = out.splitlines()
    not_started = next(line for line in lines if line.startswith('not started: '))
    assert not_started.endswith('engine_simulator'), out
    statuses = next(line for line in lines if line.startswith('node exit statuses: '))
    started = dict(item.rsplit(' ', 1) for item in statuses[20:].split(', '))
    assert started and set(started.values()) == {'0'}, out
    assert not set(started) & set(not_started[13:].split(', '))
    assert lines[-1] == ('stopped by signal during start-up, every started node was shut down '
                         f'cleanly; {not_started}'), out
    assert list(scratch.iterdir()) == []


def test_a_failed_start_gives_one_line_status_2_and_leaves_no_file(tmp_path):
    scratch = tmp_path / 'tmp'
    scratch.mkdir()
    proc, log = start_runner(tmp_path, '--namespace', 'not a name', '--quiet',
                             env={'TMPDIR': str(scratch)})
    assert finish(proc, 60) == 2
    out = log.read_text()
    assert 'Traceback' not in out
    assert [line for line in out.splitlines() if line.startswith('run_pipeline:')] == [
        line for line in out.splitlines() if 'cannot start ROS' in line]
    assert list(scratch.iterdir()) == []


def test_a_node_that_fails_to_start_is_reported_with_its_status(tmp_path):
    scratch = tmp_path / 'tmp'
    scratch.mkdir()
    proc, log = start_runner(tmp_path, '--scenario', str(tmp_path / 'no_such.csv'), '--quiet',
                             env={'TMPDIR': str(scratch)})
    assert finish(proc, 90) == 1
    out = log.read_text()
    assert 'engine_simulator 2' in out and 'suite problem: engine_simulator exited' in out
    assert list(scratch.iterdir()) == []
