"""
Benchmark: how soon a node is ready after ``ros2 run``, first start and cached.

"First start" is the first start after a build, "cached" once its kernels are cached. The
package is built by colcon into a temporary workspace (as a user builds it) and started with
the real ``ros2 run`` in a sourced environment. Ready = subscribed and publishing: this
process sees the node's subscription and its output publisher in the ROS graph. Printed per
node: seconds from ``ros2 run`` to ready, cold (an empty numba cache directory: the kernels
compile, as on the first start after a build) and warm (median and range of ``REPEATS``, the cache
filled), and the ratio against the baseline measured in this same process: a minimal rclpy
node (one subscription, one publisher) started with ``python -c``. Also printed: how long
after exec an installed executable has taken over SIGINT/SIGTERM (before that, Python's own
start-up handles a signal). Targets (issue 10): warm <= 3 s, cold <= 15 s.

Run: ``.venv/bin/python bench/bench_node_start.py`` (needs the ros2 CLI: ``make setup``).
"""

import itertools
import os
from pathlib import Path
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.node import Node

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'test'))
from installed import build_package, quiet_domain_id, sourced_environment  # noqa: E402,I100

REPEATS = 5
#: node -> (topic it subscribes, topic it publishes)
NODES = {'identifier': ('/sample', '/model'), 'predictor': ('/sample', '/forecast'),
         'engine_simulator': ('/fuel_command', '/sample')}
BASELINE = ('import rclpy\nfrom rclpy.node import Node\nfrom std_msgs.msg import Float64\n'
            'rclpy.init()\nnode = Node("baseline")\n'
            'node.create_subscription(Float64, "sample", lambda m: None, 10)\n'
            'node.create_publisher(Float64, "model", 10)\n'
            'try:\n    rclpy.spin(node)\nexcept KeyboardInterrupt:\n    pass\n')


RUNS = itertools.count()


def time_to_ready(cmd, env, graph: Node, topics, timeout: float = 120.0) -> float:
    """Start ``cmd``; return the seconds until ``topics`` = (subscribed, published) show."""
    subscribed, published = topics
    name = f'start_{next(RUNS)}'          # a new name each run: the last one may linger

    def shows(infos) -> bool:
        return any(info.node_name == name for info in infos)
    start = time.monotonic()
    proc = subprocess.Popen(cmd + ['--ros-args', '-r', f'__node:={name}'], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        while not (shows(graph.get_subscriptions_info_by_topic(subscribed))
                   and shows(graph.get_publishers_info_by_topic(published))):
            if time.monotonic() - start > timeout or proc.poll() is not None:
                raise RuntimeError(f'{cmd} not ready (status {proc.poll()})')
            time.sleep(0.01)
        return time.monotonic() - start
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)


def handler_delay(executable: str, env) -> float:
    """Return the seconds from exec until ``executable`` catches SIGTERM (lpv_ident's)."""
    start = time.monotonic()
    proc = subprocess.Popen([executable], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while True:
            try:
                status = Path(f'/proc/{proc.pid}/status').read_text()
                caught = int(next(line for line in status.splitlines()
                                  if line.startswith('SigCgt')).split()[1], 16)
            except (OSError, StopIteration):
                caught = 0
            if caught & (1 << (signal.SIGTERM - 1)):
                return time.monotonic() - start
            time.sleep(0.0005)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)


def main() -> None:
    """Build, then print the start times."""
    work = Path(tempfile.mkdtemp(prefix='bench_start_'))
    install = build_package(work / 'ws')
    base = dict(os.environ, ROS_DOMAIN_ID=str(quiet_domain_id(150 + os.getpid() % 50)),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOG_DIR=str(work / 'log'))
    base['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{base["PATH"]}'
    base.pop('PYTHONPATH', None)
    env = sourced_environment(install, base)
    rclpy.init(domain_id=int(env['ROS_DOMAIN_ID']))
    graph = Node('bench_start_graph')
    runs = sorted(time_to_ready([sys.executable, '-c', BASELINE], env, graph,
                                ('/sample', '/model')) for _ in range(REPEATS))
    baseline = statistics.median(runs)
    print(f'baseline (minimal rclpy node, python -c): ready after {baseline:.2f} s '
          f'({runs[0]:.2f}-{runs[-1]:.2f}; the spread is DDS discovery)')
    print(f'{"node":>18s}  {"cold s":>7s} {"x base":>6s}  {"warm s (min-max)":>18s} '
          f'{"x base":>6s}')
    cache = work / 'numba_cache'
    for name, topics in NODES.items():
        cmd = ['ros2', 'run', 'lpv_ident', name]
        node_env = dict(env, NUMBA_CACHE_DIR=str(cache / name))
        cold = time_to_ready(cmd, node_env, graph, topics)
        runs = sorted(time_to_ready(cmd, node_env, graph, topics) for _ in range(REPEATS))
        warm = statistics.median(runs)
        spread = f'{warm:.2f} ({runs[0]:.2f}-{runs[-1]:.2f})'
        print(f'{name:>18s}  {cold:7.2f} {cold / baseline:6.2f}  {spread:>18s} '
              f'{warm / baseline:6.2f}')
    exe = str(install / 'lpv_ident' / 'lib' / 'lpv_ident' / 'identifier')
    delays = sorted(handler_delay(exe, env) for _ in range(5))
    print(f'identifier executable catches SIGINT/SIGTERM {1000 * delays[2]:.0f} ms after exec '
          f'(median of 5, {1000 * delays[0]:.0f}-{1000 * delays[-1]:.0f} ms)')
    print(f'load average while measuring: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    graph.destroy_node()
    rclpy.shutdown()
    shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
