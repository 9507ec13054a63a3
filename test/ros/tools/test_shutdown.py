"""
Stop signals at any moment: every node ends with status 0, saves what it holds, never aborts.

The nodes run as the installed executables (what ``ros2 launch`` starts) or under ``ros2 run``
(Ctrl-C reaches the whole process group), on both executors. A background simulator and
identifier keep samples and models flowing, so that a running node is signalled in the middle
of its callbacks. The first ~0.1 s after exec belong to the Python interpreter's own start-up
(before any lpv_ident code runs, Python's default handling applies); a node has taken over
SIGINT/SIGTERM once /proc shows SIGTERM caught, and from then on every stop must be clean.
"""

from concurrent.futures import ThreadPoolExecutor
import os
from pathlib import Path
import random
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray
from installed import clean_output
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.node_main import EXECUTOR_ENV
import pytest
from ros_helpers import Probe

pytestmark = pytest.mark.ros
NODES = ('engine_simulator', 'identifier', 'predictor', 'recorder', 'mpc_controller')
SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXECUTORS = ('events', 'single')
#: The outcome of a stop whose process had not ended 30 s after the signal (then killed).
HUNG = 'hung'


def executable(ros, name: str) -> str:
    """Return the installed executable ``name`` (lib/lpv_ident/<name>)."""
    return str(ros.install / 'lpv_ident' / 'lib' / 'lpv_ident' / name)


def handles_stop_signals(pid: int) -> bool:
    """Return whether process ``pid`` catches SIGTERM (lpv_ident's handlers are installed)."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    caught = int(next(line for line in status.splitlines()
                      if line.startswith('SigCgt')).split()[1], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def wait_channels(pid: int) -> list:
    """Return the wait channel of every thread of ``pid`` ('?' where it cannot be read)."""
    channels = []
    for task in sorted(Path(f'/proc/{pid}/task').glob('*')):
        try:
            channels.append((task / 'wchan').read_text() or 'running')
        except OSError:
            channels.append('?')
    return channels


def subject_args(ros, name: str, tag: str, tmp_path: Path) -> list:
    """Return the ROS arguments of a signalled node named ``<name>_<tag>``."""
    args = ['--ros-args', '-r', f'__node:={name}_{tag}']
    if name == 'engine_simulator':
        args += ['-p', 'speed_up:=5.0', '-r', 'sample:=subject_sample']
    if name == 'recorder':
        args += ['-p', f'bag_path:={tmp_path / ("bag_" + tag)}']
    if name == 'identifier':
        args += ['-p', f'state_file:={tmp_path / ("state_" + tag + ".npz")}']
    return args


@pytest.fixture
def traffic(ros):
    """Keep samples (250 Hz) and models flowing on the domain while the test runs."""
    config = ros.share / 'config'
    ros.start(executable(ros, 'engine_simulator'), '--ros-args', '-r', '__node:=feed_simulator',
              '--params-file', str(config / 'engine_simulator.yaml'), '-p', 'speed_up:=5.0')
    ros.start(executable(ros, 'identifier'), '--ros-args', '-r', '__node:=feed_identifier')
    probe = Probe(ros.domain_id)
    probe.collect(DiagnosticArray, 'diagnostics', 100)
    yield probe
    probe.close()


#: The diagnostics value that counts a node's work (messages handled, samples published).
WORK = {'engine_simulator': 'samples_published', 'identifier': 'messages',
        'predictor': 'samples', 'recorder': 'count./sample', 'mpc_controller': 'samples'}


def wait_working(probe: Probe, name: str, node_name: str, timeout: float = 60.0) -> None:
    """Wait until the diagnostics of ``node_name`` report work done (it is in its callbacks)."""
    def working() -> bool:
        for array in probe.received['diagnostics']:
            status = array.status[0]
            values = {kv.key: kv.value for kv in status.values}
            if status.name.endswith('/' + node_name) and int(values.get(WORK[name], 0)) > 0:
                return True
        return False
    probe.spin_until(working, timeout, f'{node_name} at work')


@pytest.mark.parametrize('name', NODES)
def test_a_stop_during_start_up_and_one_in_the_middle_of_work_are_clean(ros, traffic,
                                                                        tmp_path, name):
    index = NODES.index(name)
    for phase in ('start-up', 'running'):
        sig = SIGNALS[index % 2] if phase == 'start-up' else SIGNALS[(index + 1) % 2]
        executor = EXECUTORS[index % 2] if phase == 'start-up' else EXECUTORS[(index + 1) % 2]
        job = ros.start(executable(ros, name), *subject_args(ros, name, phase[0], tmp_path),
                        env={EXECUTOR_ENV: executor})
        traffic.spin_until(lambda: handles_stop_signals(job.process.pid), 30,
                           'the signal handlers')
        if phase == 'start-up':
            time.sleep(0.3)                      # importing rclpy, numpy, numba
        else:                                    # in its callbacks: samples at 250 Hz
            wait_working(traffic, name, f'{name}_r')
        job.send(sig)
        code = job.wait(timeout=30)
        assert code == 0, (phase, sig, executor, job.output)
        assert clean_output(job.output) == [], (phase, job.output)
    if name == 'identifier':                     # it had samples when stopped: saved them
        state = MLOSELM.load(tmp_path / 'state_r.npz')
        assert state.n_samples > 0
    if name == 'recorder':
        assert (tmp_path / 'bag_r' / 'metadata.yaml').is_file()


def test_ctrl_c_during_the_first_kernel_compilation_is_clean_and_the_node_never_showed(
        ros, tmp_path):
    probe = Probe(ros.domain_id)
    try:
        seen = set()
        job = ros.start('ros2', 'run', 'lpv_ident', 'identifier',
                        env={'NUMBA_CACHE_DIR': str(tmp_path / 'empty_cache')})
        deadline = time.monotonic() + 4.0        # compiling: ~10 s from an empty cache
        while time.monotonic() < deadline:
            probe.executor.spin_once(timeout_sec=0.05)
            seen.update(probe.node.get_node_names())
        assert job.alive(), job.output
        job.send(signal.SIGINT)
        assert job.wait(timeout=30) == 0, job.output
        assert 'identifier' not in seen          # half-started nodes do not show in the graph
        assert 'stopped by SIGINT during start-up' in job.output
        assert clean_output(job.output) == [], job.output
    finally:
        probe.close()


def signalled_stop(ros, tmp_path, i: int, name: str, sig: int, executor: str,
                   delay: float) -> tuple:
    """Start ``name``, signal it ``delay`` s after exec; return (outcome, output)."""
    job = ros.start(executable(ros, name), *subject_args(ros, name, f's{i}', tmp_path),
                    env={EXECUTOR_ENV: executor})
    handled = False
    while time.monotonic() - job.started < delay:
        handled = handled or handles_stop_signals(job.process.pid)
        time.sleep(0.002)
    handled = handled or handles_stop_signals(job.process.pid)
    job.send(sig)
    try:
        code = job.wait(timeout=30)
    except subprocess.TimeoutExpired:
        # Hung: say where (the kernel's wait channel of each thread), then kill it.
        code = HUNG
        output = job.output + '\nhung; threads waiting in: ' + ', '.join(
            wait_channels(job.process.pid))
    else:
        output = job.output
    job.close()
    return (i, name, signal.Signals(sig).name, executor, round(delay, 3), handled, code), output


@pytest.mark.slow
def test_50_stops_at_random_moments_end_without_an_abort(ros, traffic, tmp_path):
    seed = int(os.environ.get('LPV_IDENT_SOAK_SEED', '20261214'))
    rng = random.Random(seed)
    plan = [(i, NODES[i % len(NODES)], rng.choice(SIGNALS), rng.choice(EXECUTORS),
             rng.uniform(0.0, 2.5)) for i in range(50)]
    # Two stops at a time (two lanes of 25 in a row), so that the soak takes half as long.
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda lane: [signalled_stop(ros, tmp_path, *stop)
                                              for stop in plan[lane::2]], (0, 1)))
    outcomes = sorted(result for lane in results for result in lane)
    for outcome, output in outcomes:
        assert outcome[6] != -signal.SIGABRT and 'terminate called' not in output, outcome
        if outcome[5]:                           # lpv_ident's handlers were installed
            assert outcome[6] == 0, (outcome, output)
            assert clean_output(output) == [], (outcome, output)
    # Before the handlers no lpv_ident code has run (the interpreter's own start-up: site,
    # the console script): CPython's KeyboardInterrupt there is its own affair. A hang there
    # was seen once in CI (a predictor signalled 19 ms after exec); it is reported, not
    # failed, and at most one of the 50 may do it.
    early = [outcome for outcome, _ in outcomes if not outcome[5]]
    hung = [(outcome, output[-600:]) for outcome, output in outcomes if outcome[6] == HUNG]
    assert len(hung) <= 1, hung
    print(f'soak seed {seed}: {len(outcomes)} stops, {len(early)} before the handlers were '
          f'installed (Python start-up): {early}; hung before them: {hung}')
