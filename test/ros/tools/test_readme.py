"""
The README's ROS path, run as written in a fresh shell: clone, build, source, launch.

One line is not run as written: ``make -C src/lpv_ident setup`` would build a second venv of
the very pins ``make test`` has just set up (a minute of pip); the test links that venv in its
place and checks the line with ``make -n``. Everything else runs verbatim, the repository
cloned from this checkout's committed HEAD.
"""

import os
from pathlib import Path
import subprocess
import sys

from installed import clean_output, quiet_domain_id, REPO, ROS2_TOOLS
import pytest
from ros_helpers import private_domain_id

pytestmark = pytest.mark.ros
SETUP_LINE = 'make -C src/lpv_ident setup ROS2_TOOLS=<ros2-tools>'


def readme_ros_block() -> str:
    """Return the first bash block of the README's 'For ROS users' section."""
    section = (REPO / 'README.md').read_text().split('## For ROS users', 1)[1]
    return section.split('```bash\n', 1)[1].split('```', 1)[0]


def test_the_readme_ros_path_works_as_written(ros2_cli, tmp_path):
    block = readme_ros_block()
    lines = block.splitlines()
    setup = next(line for line in lines if line.startswith(SETUP_LINE))
    venv = Path(sys.prefix)
    script = block.replace('<this repository>', str(REPO)).replace(
        setup, f'ln -s {venv} src/lpv_ident/.venv && '
               f'{SETUP_LINE.replace("<ros2-tools>", str(ROS2_TOOLS))} -n > /dev/null')
    assert script.count('\n') == block.count('\n')
    # A fresh login shell: no venv, no ROS variables, nothing of this test run.
    env = {'HOME': os.environ['HOME'], 'PATH': '/usr/local/bin:/usr/bin:/bin',
           'LANG': os.environ.get('LANG', 'C.UTF-8'),
           'ROS_DOMAIN_ID': str(quiet_domain_id(private_domain_id())),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOG_DIR': str(tmp_path / 'log'),
           'XDG_CACHE_HOME': str(tmp_path / 'cache')}
    result = subprocess.run(['bash', '-e', '-c', script], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=600)
    out = result.stdout + result.stderr
    assert result.returncode == 0, out
    for process in ('identifier-1', 'predictor-2', 'engine_simulator-3'):
        assert f'[INFO] [{process}]: process has finished cleanly' in out, out
    assert clean_output(out) == [], out
    installed = tmp_path / 'ws' / 'install' / 'lpv_ident'
    assert (installed / 'share' / 'lpv_ident' / 'launch' / 'lpv_ident.launch.py').is_file()
    assert list((tmp_path / 'cache' / 'lpv_ident' / 'numba').rglob('*.nbi'))
