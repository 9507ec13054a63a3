"""
The layout keeps its promises: dependencies point one way, the core imports no rclpy.

docs/architecture.md states the rules checked here on the import statements of every module
(module level and function level alike).
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / 'lpv_ident'
#: Folder -> the folders of lpv_ident it may import from (docs/architecture.md).
ALLOWED = {
    'utils': {'utils'},
    'identification': {'identification', 'utils'},
    'engine': {'engine', 'utils'},
    'evaluation': {'evaluation', 'identification', 'engine', 'utils'},
    'mpc': {'mpc', 'identification', 'engine', 'utils'},
    'ros': {'ros', 'identification', 'engine', 'mpc', 'utils'},
}
#: Modules of ros/ that must run without rclpy (the offline replay uses them).
ROS_FREE = ('ros/model_codec.py', 'ros/sample_codec.py', 'ros/sequence_guard.py',
            'ros/stages.py', 'ros/bag.py', 'ros/bag_recovery.py', 'ros/replay.py', 'ros/cdr.py',
            'ros/sample_serialized.py', 'ros/node_status.py', 'ros/fleet.py',
            'ros/fleet_stages.py', 'ros/fleet_replay.py')
ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'std_msgs', 'sensor_msgs', 'trajectory_msgs',
                'diagnostic_msgs', 'rosgraph_msgs', 'builtin_interfaces')


def modules():
    """Return (path relative to lpv_ident/, dotted module name) of every module."""
    out = []
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(PACKAGE)
        parts = ('lpv_ident',) + rel.with_suffix('').parts
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out.append((rel.as_posix(), '.'.join(parts)))
    return out


def imported(path: Path):
    """Return every module name imported anywhere in ``path`` (absolute imports only)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f'{path}: relative import'
            names.append(node.module)
            # `from lpv_ident.ros import bag` imports the submodule lpv_ident.ros.bag
            names += [f'{node.module}.{alias.name}' for alias in node.names
                      if (PACKAGE.parent / f'{node.module}.{alias.name}'.replace('.', '/')
                          ).with_suffix('.py').is_file()]
    return names


def folder(module: str) -> str:
    """Return the top folder of a lpv_ident module ('' for the package itself)."""
    parts = module.split('.')
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and
                                          (PACKAGE / parts[1]).is_dir()) else ''


def test_every_module_sits_in_a_role_folder():
    loose = [rel for rel, _ in modules() if '/' not in rel and rel != '__init__.py']
    assert loose == [], f'modules outside the role folders: {loose}'
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != '__pycache__'} \
        == set(ALLOWED)


@pytest.mark.parametrize('rel, module', modules())
def test_dependencies_point_one_way(rel, module):
    own = folder(module)
    if not own:
        return   # lpv_ident/__init__.py re-exports the public API (lazily)
    ours = {folder(name) for name in imported(PACKAGE / rel)
            if name.startswith('lpv_ident.')}
    assert ours <= ALLOWED[own], f'{module} imports from {sorted(ours - ALLOWED[own])}'


@pytest.mark.parametrize('rel, module', modules())
def test_rclpy_only_in_the_ros_interface(rel, module):
    ros = sorted({name for name in imported(PACKAGE / rel)
                  if name.split('.')[0] in ROS_PACKAGES})
    if rel.startswith('ros/') and rel not in ROS_FREE:
        return
    assert ros == [], f'{module} imports {ros}'


def test_no_private_names_cross_modules():
    crossing = []
    for rel, _ in modules():
        for node in ast.walk(ast.parse((PACKAGE / rel).read_text(encoding='utf-8'))):
            if isinstance(node, ast.ImportFrom) and node.module.startswith('lpv_ident'):
                crossing += [f'{rel}: {node.module}.{a.name}' for a in node.names
                             if a.name.startswith('_')]
    assert crossing == []


def test_no_import_cycles_between_modules():
    names = {module for _, module in modules()}
    graph = {module: {name for name in imported(PACKAGE / rel) if name in names}
             for rel, module in modules()}
    graph['lpv_ident'] = set()   # the lazy re-exports import nothing at load time
    state = {}

    def visit(node, stack):
        state[node] = 'open'
        for nxt in graph[node]:
            if state.get(nxt) == 'open':
                raise AssertionError('import cycle: ' + ' -> '.join(stack + [node, nxt]))
            if nxt not in state:
                visit(nxt, stack + [node])
        state[node] = 'done'

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


def run_python(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter from the repository root."""
    return subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def test_core_studies_and_codecs_import_without_rclpy():
    blocked = [rel for rel, _ in modules()
               if not rel.startswith('ros/') or rel in ROS_FREE]
    targets = [module for rel, module in modules() if rel in blocked]
    code = ('import sys\n'
            f'for name in {list(ROS_PACKAGES)!r}:\n'
            '    sys.modules[name] = None   # any import of it raises ImportError\n'
            'import importlib\n'
            f'for module in {targets!r}:\n'
            '    importlib.import_module(module)\n'
            'print("ok")\n')
    result = run_python(code)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr


def test_public_api_at_the_package_top():
    code = ('import sys, lpv_ident\n'
            'assert "numba" not in sys.modules, "lpv_ident loaded numba eagerly"\n'
            'from lpv_ident import (decode_model, encode_model, EngineSimulator, Forecast,\n'
            '                       IdentifierConfig, InputError, LPVModel, MLOSELM,\n'
            '                       Normalizer, PhysicalLPVModel, predict, SimulatorConfig,\n'
            '                       StepResult)\n'
            'from lpv_ident.identification.mlos_elm import MLOSELM as Direct\n'
            'assert MLOSELM is Direct\n'
            'assert set(lpv_ident.__all__) <= set(dir(lpv_ident))\n'
            'try:\n'
            '    lpv_ident.no_such_name\n'
            'except AttributeError as exc:\n'
            '    assert "no_such_name" in str(exc)\n'
            'else:\n'
            '    raise AssertionError("unknown name resolved")\n'
            'print("ok")\n')
    result = run_python(code)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr


def test_the_plant_loads_without_the_identifier_kernels():
    result = run_python('import sys\nimport lpv_ident.engine.simulator\n'
                        'print("numba" in sys.modules)')
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == 'False'
