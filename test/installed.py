"""
The package as a ROS user has it: built by colcon into a prefix, driven by the real ros2 CLI.

- :func:`build_package` copies the package sources into a fresh workspace and runs
  ``colcon build`` there (colcon-core, colcon-ros, colcon-python-setup-py from PyPI).
- :func:`ros2_executable` finds the ``ros2`` command of this venv, installing the Jazzy
  command-line wheels of ``../shared/ros2-tools`` first when they are there and not installed
  yet (on a ROS machine they come from apt); without either it skips the test with the reason.
- :class:`Installed` is the environment of a sourced ``install/setup.sh`` on a private ROS
  domain: :meth:`Installed.start` runs a command in its own process group (a terminal's job,
  signalled as a terminal's Ctrl-C signals it), :meth:`Installed.ros2` a one-shot CLI call.
"""

import os
from pathlib import Path
import pty
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCE_ITEMS = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'lpv_ident', 'config',
                'launch')
#: The ros2 CLI wheels beside the repository (CI has them); ROS2_TOOLS overrides the folder.
ROS2_TOOLS = Path(os.environ.get('ROS2_TOOLS') or REPO.parent / 'shared' / 'ros2-tools')
#: Words that must never appear in a node's output (an abort, a traceback, shutdown noise).
BAD_OUTPUT = ('Traceback', 'terminate called', 'Failed to publish log message to rosout',
              'KeyboardInterrupt', 'RCLError', 'core dumped', 'process has died')


def copy_sources(dest: Path) -> Path:
    """Copy the package as a clone would hold it into ``dest`` (created); return ``dest``."""
    dest.mkdir(parents=True)
    for item in SOURCE_ITEMS:
        path = REPO / item
        if path.is_dir():
            shutil.copytree(path, dest / item,
                            ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
        else:
            shutil.copy2(path, dest / item)
    return dest


def build_package(root: Path) -> Path:
    """Copy the sources to ``root/src/lpv_ident``, colcon build; return ``root/install``."""
    copy_sources(root / 'src' / 'lpv_ident')
    colcon = Path(sys.executable).with_name('colcon')
    result = subprocess.run(
        [str(colcon), 'build', '--base-paths', 'src', '--build-base', 'build',
         '--install-base', 'install', '--event-handlers', 'console_direct-'],
        cwd=root, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return root / 'install'


def ros2_executable() -> Path:
    """Return this venv's ``ros2``, installing ../shared/ros2-tools if needed; else skip."""
    ros2 = Path(sys.executable).with_name('ros2')
    if not ros2.exists() and (ROS2_TOOLS / 'install.sh').is_file():
        result = subprocess.run(['bash', str(ROS2_TOOLS / 'install.sh'), sys.prefix],
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stdout + result.stderr
    if not ros2.exists():
        pytest.skip(f'the ros2 command-line tools are not installed and {ROS2_TOOLS} is '
                    'absent (on a ROS machine: apt install ros-jazzy-ros2cli-common-extensions)')
    return ros2


def sourced_environment(install: Path, base: Dict[str, str]) -> Dict[str, str]:
    """Return ``base`` after ``. install/setup.sh`` (what a user's shell has)."""
    result = subprocess.run(['sh', '-c', f'. "{install}/setup.sh" && env -0'], env=base,
                            capture_output=True, timeout=60)
    assert result.returncode == 0, result.stderr.decode()
    pairs = (item.split('=', 1) for item in result.stdout.decode().split('\0') if '=' in item)
    return dict(pairs)


class Job:
    """
    A command in its own process group, output kept in a file; stopped like a terminal job.

    With ``tty`` its stdin is a pseudo-terminal, as in a user's shell (``ros2 launch`` then
    knows it is interactive and leaves the Ctrl-C to reach its children from the terminal).
    """

    def __init__(self, cmd: List[str], env: Dict[str, str], cwd: Path, tty: bool = False):
        self._log = tempfile.NamedTemporaryFile(prefix='job_', suffix='.log', delete=False)
        self._terminal = pty.openpty() if tty else None
        self.started = time.monotonic()
        self.process = subprocess.Popen(
            cmd, env=env, cwd=str(cwd), stdout=self._log, stderr=subprocess.STDOUT,
            stdin=self._terminal[1] if tty else subprocess.DEVNULL, start_new_session=True)
        if tty:
            os.close(self._terminal[1])

    @property
    def output(self) -> str:
        """Everything the job printed so far."""
        return Path(self._log.name).read_text(errors='replace')

    def alive(self) -> bool:
        """Return whether the job's leader still runs."""
        return self.process.poll() is None

    def send(self, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` to the whole process group (as Ctrl-C does to a terminal's job)."""
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass

    def wait(self, timeout: float = 30.0) -> int:
        """Wait for the leader to exit; return its status."""
        return self.process.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Signal the group and wait; kill the group after ``timeout``. Return the status."""
        if self.alive():
            self.send(sig)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.send(signal.SIGKILL)
                self.process.wait()
        return self.process.returncode

    def close(self) -> None:
        """Kill whatever is left of the group and remove the log."""
        if self.alive():
            self.stop(timeout=10.0)
        self.send(signal.SIGKILL)
        if self._terminal is not None:
            os.close(self._terminal[0])
            self._terminal = None
        self._log.close()
        Path(self._log.name).unlink(missing_ok=True)


class Installed:
    """The installed package in a user's sourced shell, on one private ROS domain."""

    def __init__(self, install: Path, env: Dict[str, str], domain_id: int, cwd: Path):
        self.install = install
        self.cwd = cwd
        self.env = dict(env, ROS_DOMAIN_ID=str(domain_id))
        self.domain_id = domain_id
        self.jobs: List[Job] = []

    @property
    def share(self) -> Path:
        """Return the package share directory."""
        return self.install / 'lpv_ident' / 'share' / 'lpv_ident'

    def start(self, *args: str, env: Optional[Dict[str, str]] = None, tty: bool = False) -> Job:
        """Start ``args`` (e.g. ``'ros2', 'run', ...``) as a job; it is closed at teardown."""
        job = Job(list(args), dict(self.env, **(env or {})), self.cwd, tty)
        self.jobs.append(job)
        return job

    def ros2(self, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """Run one ``ros2`` command to its end; return the completed process."""
        return subprocess.run(['ros2', *args], env=self.env, cwd=str(self.cwd),
                              capture_output=True, text=True, timeout=timeout)

    def close(self) -> None:
        """Stop every job still running."""
        for job in self.jobs:
            job.close()


def quiet_domain_id(first: int, listen_s: float = 0.5) -> int:
    """
    Return a ROS domain id, from ``first`` on, where no other node is heard for ``listen_s``.

    Other test runs on a shared machine pick their domains the same way; a node of theirs on
    ours would answer our ros2 commands (an old /predictor accepting any parameter).
    """
    import rclpy
    from rclpy.node import Node
    for offset in range(20):
        domain = 1 + (first - 1 + 7 * offset) % 200
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = Node('domain_check', context=context)
            deadline = time.monotonic() + listen_s
            while time.monotonic() < deadline and node.get_node_names() == ['domain_check']:
                time.sleep(0.05)
            quiet = node.get_node_names() == ['domain_check']
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if quiet:
            return domain
    raise AssertionError('no quiet ROS domain found')


def clean_output(text: str) -> List[str]:
    """Return the lines of ``text`` that hold any of :data:`BAD_OUTPUT`."""
    return [line for line in text.splitlines() if any(bad in line for bad in BAD_OUTPUT)]
