"""A node process whose end hangs prints where, and exits, instead of waiting for SIGKILL."""

import os
import subprocess
import sys
import time

from ros_helpers import private_domain_id, REPO

SCRIPT = """
import sys, time
from lpv_ident.ros import node_main
from rclpy.node import Node

node_main.SHUTDOWN_DEADLINE_S = float(sys.argv[1])


class StuckNode(Node):
    NODE_NAME = 'stuck'

    def __init__(self):
        super().__init__(self.NODE_NAME)
        self.exit_requested = True          # leave the spin loop at once

    def destroy_node(self):
        print('saving', flush=True)
        if float(sys.argv[2]) > 0:
            time.sleep(float(sys.argv[2]))  # a save or DDS call that does not come back
        super().destroy_node()


sys.exit(node_main.run(StuckNode, ['stuck']))
"""


def run_stuck(deadline_s: float, hang_s: float):
    env = dict(os.environ, ROS_DOMAIN_ID=str(private_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    start = time.monotonic()
    done = subprocess.run([sys.executable, '-c', SCRIPT, str(deadline_s), str(hang_s)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    return done, time.monotonic() - start


def test_a_hanging_teardown_ends_at_the_deadline_with_a_traceback():
    done, elapsed = run_stuck(2.0, 60.0)
    assert done.returncode == 1, (done.stdout, done.stderr)
    assert done.stdout.startswith('saving')
    assert 'Timeout (0:00:02)!' in done.stderr and 'destroy_node' in done.stderr, done.stderr
    assert elapsed < 30.0


def test_a_teardown_within_the_deadline_ends_with_status_0_and_nothing_printed():
    done, _ = run_stuck(2.0, 0.5)
    assert done.returncode == 0, done.stderr
    assert 'Timeout' not in done.stderr, done.stderr
