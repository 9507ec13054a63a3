"""Start the runner (``python -m lpv_ident.ros.runner``) as a process on a private domain."""

import signal
import subprocess
import sys

from ros_helpers import private_domain_id, REPO, ros_env, warm_core_cache


def start_runner(tmp_path, *args, env=None):
    """Start the runner with ``args``; return the process and the path of its log."""
    warm_core_cache()
    log = open(tmp_path / 'runner.log', 'w')
    cmd = [sys.executable, '-m', 'lpv_ident.ros.runner', '--domain-id', str(private_domain_id()),
           *args]
    proc = subprocess.Popen(cmd, cwd=str(REPO), env=dict(ros_env(0), **(env or {})),
                            stdout=log, stderr=subprocess.STDOUT)
    return proc, tmp_path / 'runner.log'


def finish(proc, timeout):
    """Wait for the runner; on a timeout stop it with SIGINT (it stops its nodes) and fail."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
        raise
