"""
Start-up under ``ros2 run``: bad settings refused, and the first start after a build.

A bad setting is refused in one line with status 2; the first start compiles the kernels
into the user's cache before the node shows up in the graph.
"""

import time

from installed import clean_output
import pytest
from ros_helpers import Probe

pytestmark = pytest.mark.ros


def node_lines(output: str) -> list:
    """Return what the node printed (without ros2 run's own '[ros2run]' line)."""
    return [line for line in output.splitlines() if line and not line.startswith('[ros2run]')]


def test_a_typo_in_a_params_file_is_refused_by_name(ros, tmp_path):
    params = tmp_path / 'typo.yaml'
    params.write_text('/**/identifier:\n  ros__parameters:\n    delta_pcct: 0.005\n')
    result = ros.ros2('run', 'lpv_ident', 'identifier', '--ros-args', '--params-file',
                      str(params))
    assert result.returncode == 2, result.stdout + result.stderr
    lines = node_lines(result.stdout + result.stderr)
    assert len(lines) == 1 and "['delta_pcct']" in lines[0], lines
    assert "did you mean 'delta_pct'?" in lines[0]


def test_an_unknown_dash_p_parameter_is_refused_by_name(ros):
    result = ros.ros2('run', 'lpv_ident', 'predictor', '--ros-args', '-p', 'horizn:=3')
    assert result.returncode == 2, result.stdout + result.stderr
    lines = node_lines(result.stdout + result.stderr)
    assert len(lines) == 1 and "'horizn'" in lines[0] and "'horizon'" in lines[0], lines


@pytest.mark.parametrize('case', ['missing', 'a directory', 'not YAML'])
def test_an_unreadable_params_file_gives_one_line_naming_it_and_status_2(ros, tmp_path, case):
    path = tmp_path / 'params.yaml'
    if case == 'a directory':
        path.mkdir()
    elif case == 'not YAML':
        path.write_text('/**/recorder:\n  ros__parameters: [unclosed\n')
    result = ros.ros2('run', 'lpv_ident', 'recorder', '--ros-args', '--params-file',
                      str(path))
    assert result.returncode == 2, result.stdout + result.stderr
    lines = node_lines(result.stdout + result.stderr)
    assert len(lines) == 1 and str(path) in lines[0], lines
    assert clean_output(result.stdout + result.stderr) == []


def test_a_wrong_type_is_reported_as_a_type_error(ros):
    result = ros.ros2('run', 'lpv_ident', 'engine_simulator', '--ros-args',
                      '-p', 'speed_up:=fast')
    assert result.returncode == 2, result.stdout + result.stderr
    lines = node_lines(result.stdout + result.stderr)
    assert len(lines) == 1 and "speed_up = 'fast': expected a number" in lines[0], lines


def test_the_first_start_compiles_into_the_user_cache_before_the_node_shows(ros, tmp_path):
    xdg = tmp_path / 'xdg'                       # the user's cache home; numba's dir unset
    cache = xdg / 'lpv_ident' / 'numba'
    probe = Probe(ros.domain_id)
    try:
        started = time.monotonic()
        job = ros.start('ros2', 'run', 'lpv_ident', 'identifier',
                        env={'XDG_CACHE_HOME': str(xdg), 'NUMBA_CACHE_DIR': ''})
        probe.spin_until(lambda: 'identifier' in probe.node.get_node_names(), timeout=120,
                         what='the identifier in the graph')
        visible = time.monotonic() - started
        compiled = sorted(p.name for p in cache.rglob('*.nbi'))
        assert any('product_step' in name for name in compiled), compiled  # the default mode
        probe.spin_until(lambda: probe.node.count_subscribers('/sample') >= 1
                         and probe.node.count_publishers('/model') >= 1, timeout=30,
                         what='its sample subscription and model publisher')
        print(f'first start: in the graph after {visible:.1f} s, ready after '
              f'{time.monotonic() - started:.1f} s')
        assert job.stop() == 0, job.output
        assert clean_output(job.output) == [], job.output
    finally:
        probe.close()
    assert list(ros.install.rglob('*.nbi')) == [] and list(ros.install.rglob('*.nbc')) == []
