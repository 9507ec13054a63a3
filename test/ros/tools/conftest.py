"""
Fixtures of the tests that drive the installed package through the real ROS 2 tools.

One colcon build per session (into a temporary workspace) and one numba cache directory,
compiled once, that every started node shares (what a user has after the first start); a
test that needs a cold start gives its node an empty cache of its own.
"""

import os
from pathlib import Path
import subprocess

from installed import (build_package, Installed, quiet_domain_id, REPO, ros2_executable,
                       sourced_environment)
import pytest
from ros_helpers import private_domain_id


@pytest.fixture(scope='session')
def ros2_cli() -> Path:
    """Return the ros2 command (skips the test when the tools are absent)."""
    return ros2_executable()


@pytest.fixture(scope='session')
def workspace(tmp_path_factory, ros2_cli) -> Path:
    """Build lpv_ident with colcon in a fresh workspace; return its root."""
    root = tmp_path_factory.mktemp('ws')
    build_package(root)
    return root


@pytest.fixture(scope='session')
def user_env(workspace, ros2_cli, tmp_path_factory) -> dict:
    """Return the environment of a shell that sourced install/setup.sh (venv active)."""
    base = {key: value for key, value in os.environ.items()
            if not key.startswith(('ROS_', 'AMENT_', 'COLCON_', 'PYTEST', 'NUMBA_'))}
    # The source tree must not shadow the installed package.
    base['PYTHONPATH'] = os.pathsep.join(
        p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
        if p and Path(p).resolve() != REPO)
    base['PATH'] = f'{ros2_cli.parent}{os.pathsep}{os.environ["PATH"]}'
    base['VIRTUAL_ENV'] = str(ros2_cli.parent.parent)
    env = sourced_environment(workspace / 'install', base)
    # The message packages are registered in the venv prefix (ros2 topic echo needs them).
    env['AMENT_PREFIX_PATH'] += os.pathsep + env['VIRTUAL_ENV']
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               RCUTILS_LOGGING_BUFFERED_STREAM='0',
               ROS_LOG_DIR=str(tmp_path_factory.mktemp('ros_log')),
               NUMBA_CACHE_DIR=str(tmp_path_factory.mktemp('numba_cache')))
    return env


@pytest.fixture(scope='session')
def warm_cache(user_env, workspace) -> str:
    """Compile the kernels of the installed package once into the session's cache."""
    code = ('from lpv_ident.ros.nodes.identifier_node import IdentifierNode\n'
            'from lpv_ident.ros.nodes.predictor_node import PredictorNode\n'
            'IdentifierNode.prepare()\nPredictorNode.prepare()\n')
    result = subprocess.run(['python', '-c', code], env=user_env, cwd=str(workspace),
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return user_env['NUMBA_CACHE_DIR']


@pytest.fixture
def ros(workspace, user_env, warm_cache, tmp_path):
    """Yield the installed package on a private ROS domain; stop its jobs at teardown."""
    installed = Installed(workspace / 'install', user_env, quiet_domain_id(private_domain_id()),
                          tmp_path)
    yield installed
    installed.close()
