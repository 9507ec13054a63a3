"""Stop signals: later ones ignored, and none kills a process that is already ending."""

import subprocess
import sys

from ros_helpers import REPO

SCRIPT = """
import os, signal
from lpv_ident.utils.stop_signals import STOP
STOP.install()
os.kill(os.getpid(), signal.SIGINT)            # the terminal's Ctrl-C: recorded
print('requested', STOP.requested, flush=True)
STOP.ignore_from_now()                         # the node is torn down, the process ends
assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
os.kill(os.getpid(), signal.SIGINT)            # ros2 launch's own SIGINT, late
os.kill(os.getpid(), signal.SIGTERM)
print('still here', flush=True)
"""


def test_a_signal_after_teardown_does_not_kill_the_ending_process():
    done = subprocess.run([sys.executable, '-c', SCRIPT], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split('\n')[:2] == ['requested True', 'still here'], done.stdout
