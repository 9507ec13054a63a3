"""
The ros2-run layout, proven without ros2cli.

Build with colcon into a temporary prefix and resolve the package through ament_index_python
as `ros2 run` does.
"""

import ast
import os
from pathlib import Path
import subprocess
import sys

from installed import build_package
import pytest

REPO = Path(__file__).resolve().parents[2]


def console_scripts() -> list:
    """Return the executable names declared in setup.py's CONSOLE_SCRIPTS."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'CONSOLE_SCRIPTS':
            return [entry.split('=')[0].strip() for entry in ast.literal_eval(node.value)]
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS list')


@pytest.fixture(scope='module')
def install_prefix(tmp_path_factory):
    """Copy the package sources, `colcon build` them, return the install base."""
    return build_package(tmp_path_factory.mktemp('colcon'))


def ament_query(install_prefix: Path, code: str) -> str:
    """Run ``code`` in a fresh interpreter with AMENT_PREFIX_PATH = the package's prefix."""
    env = dict(os.environ, AMENT_PREFIX_PATH=str(install_prefix / 'lpv_ident'))
    result = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_package_prefix_and_share_resolve(install_prefix):
    out = ament_query(install_prefix, (
        'from ament_index_python.packages import get_package_prefix, '
        'get_package_share_directory\n'
        "print(get_package_prefix('lpv_ident'))\n"
        "print(get_package_share_directory('lpv_ident'))"))
    prefix, share = out.splitlines()
    assert Path(prefix) == install_prefix / 'lpv_ident'
    assert Path(share) == install_prefix / 'lpv_ident' / 'share' / 'lpv_ident'
    assert (Path(share) / 'package.xml').is_file()


def test_every_executable_is_installed_where_ros2_run_looks(install_prefix):
    lib = install_prefix / 'lpv_ident' / 'lib' / 'lpv_ident'
    names = console_scripts()
    assert names, 'no console scripts declared'
    for name in names:
        exe = lib / name
        assert exe.is_file(), f'{exe} missing'
        assert os.access(exe, os.X_OK), f'{exe} not executable'


def test_config_files_and_engine_data_are_installed(install_prefix):
    share = install_prefix / 'lpv_ident' / 'share' / 'lpv_ident' / 'config'
    for config in sorted((REPO / 'config').glob('*.yaml')):
        assert (share / config.name).is_file(), f'{config.name} not installed'
    site = next((install_prefix / 'lpv_ident' / 'lib').glob('python3*/site-packages'))
    shipped = sorted(p.name for p in (REPO / 'lpv_ident' / 'engine' / 'data').rglob('*.csv'))
    installed = sorted(p.name for p in (site / 'lpv_ident' / 'engine' / 'data').rglob('*.csv'))
    assert installed == shipped


def installed_run(install_prefix: Path, name: str, *args: str) -> subprocess.CompletedProcess:
    """Run an installed executable the way `ros2 run` would, with the install on the path."""
    site = next((install_prefix / 'lpv_ident' / 'lib').glob('python3*/site-packages'))
    exe = install_prefix / 'lpv_ident' / 'lib' / 'lpv_ident' / name
    env = dict(os.environ, PYTHONPATH=str(site), ROS_DOMAIN_ID='91',
               AMENT_PREFIX_PATH=str(install_prefix / 'lpv_ident'),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               NUMBA_CACHE_DIR=str(install_prefix.parent / 'numba_cache'))
    return subprocess.run([sys.executable, str(exe), *args], env=env, cwd=install_prefix,
                          capture_output=True, text=True, timeout=120)


def test_installed_executable_runs_from_the_install(install_prefix):
    result = installed_run(install_prefix, 'identify_offline', '--help')
    assert result.returncode == 0, result.stderr
    assert 'usage' in result.stdout.lower()
    # The installed copy is what ran, not the source tree.
    probe = installed_run(install_prefix, 'identify_offline', '--print-ranges', '--scenario',
                          'fuel_steps')
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.lstrip().startswith('range_min: [')


@pytest.mark.ros
def test_installed_node_rejects_an_invalid_parameter(install_prefix):
    result = installed_run(install_prefix, 'identifier', '--ros-args', '-p', 'mode:=fast')
    assert result.returncode != 0
    assert 'mode' in result.stdout + result.stderr
