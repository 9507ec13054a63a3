"""
Test harness for the node suite: real node processes on a private ROS domain, and a probe node.

- :func:`ros_env` gives the environment of a private domain on loopback only.
- :class:`NodeProcess` starts ``python -m lpv_ident.ros.nodes.<module>`` (no installation needed),
  keeps its output in a file and stops it with SIGINT like Ctrl-C does.
- :class:`Probe` is the test's own rclpy node in a private context on the same domain; it
  waits on conditions (matched publishers/subscriptions, message counts) by spinning, never by
  sleeping.
"""

import itertools
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sample_rows import engine_like_rows, ROW_NAMES  # noqa: F401 re-exported

REPO = Path(__file__).resolve().parents[1]
_DOMAINS = itertools.count()


def private_domain_id() -> int:
    """Return a ROS_DOMAIN_ID unlikely to be shared with a parallel test run (1..200)."""
    return 1 + (os.getpid() * 7 + next(_DOMAINS)) % 200


def ros_env(domain_id: int) -> dict:
    """Return the environment of a node process on ``domain_id``, loopback discovery only."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    return env


_WARM = []


def warm_core_cache() -> None:
    """Compile the identifier core's kernels once in this process (node processes reuse them)."""
    if not _WARM:
        from lpv_ident.identification.config import IdentifierConfig
        from lpv_ident.identification.mlos_elm import MLOSELM
        from lpv_ident.ros.stages import IdentifierStage
        IdentifierStage(MLOSELM(IdentifierConfig())).warm_up()
        _WARM.append(True)


class NodeProcess:
    """One node in its own process: ``python -m <module> --ros-args <ros_args>``."""

    def __init__(self, module: str, domain_id: int, ros_args=(), extra_args=(),
                 env=None):
        warm_core_cache()
        self.module = module if '.' in module else f'lpv_ident.ros.nodes.{module}'
        self._log = tempfile.NamedTemporaryFile(prefix=module.rsplit('.', 1)[-1] + '_',
                                                suffix='.log', delete=False)
        cmd = [sys.executable, '-m', self.module, *extra_args, '--ros-args', *ros_args]
        self.process = subprocess.Popen(cmd, env=dict(ros_env(domain_id), **(env or {})),
                                        cwd=str(REPO),
                                        stdout=self._log, stderr=subprocess.STDOUT)

    @property
    def output(self) -> str:
        """Everything the process printed so far."""
        return Path(self._log.name).read_text(errors='replace')

    def alive(self) -> bool:
        """Return whether the process is still running."""
        return self.process.poll() is None

    def wait(self, timeout: float = 20.0) -> int:
        """Wait for the process to exit by itself; return its exit status."""
        return self.process.wait(timeout=timeout)

    def stop(self, timeout: float = 15.0) -> int:
        """Send SIGINT (Ctrl-C) and wait; kill after ``timeout``. Return the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def close(self) -> None:
        """Stop the process and remove its log."""
        self.stop()
        self._log.close()
        Path(self._log.name).unlink(missing_ok=True)


class Probe:
    """The test's node in a private context: publishers, collecting subscriptions, waits."""

    def __init__(self, domain_id: int, name: str = 'probe', namespace: str = ''):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received = {}
        self.subscriptions = {}

    def collect(self, msg_type, topic: str, qos, raw: bool = False) -> list:
        """Subscribe ``topic`` and append every message (or raw bytes) to a returned list."""
        box = self.received.setdefault(topic, [])
        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, box.append,
                                                                  qos, raw=raw)
        return box

    def wait_matched(self, topic: str, count: int = 1, timeout: float = 60.0) -> None:
        """Wait until the collecting subscription of ``topic`` has ``count`` matched writers."""
        sub = self.subscriptions[topic]
        self.spin_until(lambda: sub.get_publisher_count() >= count, timeout,
                        f'{count} matched publisher(s) of {sub.topic_name}')

    def spin_until(self, condition, timeout: float = 40.0, what: str = 'condition') -> None:
        """Process callbacks until ``condition()`` holds; fail after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def wait_subscribers(self, publisher, count: int, timeout: float = 60.0) -> None:
        """Wait until ``publisher`` is matched by ``count`` subscriptions."""
        self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout,
                        f'{count} subscriber(s) of {publisher.topic_name}')

    def subscriber_gids(self, publisher) -> set:
        """Return the endpoint GIDs of the subscriptions listed on ``publisher``'s topic."""
        infos = self.node.get_subscriptions_info_by_topic(publisher.topic_name)
        return {bytes(info.endpoint_gid) for info in infos}

    def wait_new_subscriber(self, publisher, known_gids: set, timeout: float = 60.0) -> None:
        """
        Wait until a subscription not in ``known_gids`` is listed and matched by ``publisher``.

        After a kill -9 the dead process's reader stays matched until its lease expires
        (about 20 s with Fast DDS), so a plain count does not tell that a restarted node's
        reader is there: samples published before it matches are lost to it (volatile).
        """
        def matched() -> bool:
            gids = self.subscriber_gids(publisher)
            return (bool(gids - known_gids)
                    and publisher.get_subscription_count() >= len(gids))
        self.spin_until(matched, timeout, f'a new subscriber of {publisher.topic_name}')

    def wait_publishers(self, topic: str, count: int = 1, timeout: float = 60.0) -> None:
        """Wait until ``topic`` (relative to the probe) has ``count`` publishers."""
        name = self.node.resolve_topic_name(topic)
        self.spin_until(lambda: self.node.count_publishers(name) >= count, timeout,
                        f'{count} publisher(s) of {name}')

    def close(self) -> None:
        """Destroy the node and shut the private context down."""
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
