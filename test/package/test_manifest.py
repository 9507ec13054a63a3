"""package.xml names every runtime dependency with a rosdep key that resolves."""

from pathlib import Path
import re
import xml.etree.ElementTree as ElementTree

import yaml

REPO = Path(__file__).resolve().parents[2]
#: pip name in requirements.txt -> rosdep key in package.xml.
PIP_TO_KEY = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'numba': 'python3-numba',
              'PyYAML': 'python3-yaml', 'rosbags': 'python3-rosbags-pip',
              'osqp': 'python3-osqp-pip', 'matplotlib': 'python3-matplotlib',
              'tqdm': 'python3-tqdm'}
#: Keys found in ros/rosdistro rosdep/python.yaml (commit 8468e88, August 2026).
ROSDISTRO_KEYS = {'python3-numpy', 'python3-scipy', 'python3-numba', 'python3-yaml',
                  'python3-rosbags-pip', 'python3-matplotlib', 'python3-tqdm'}


def runtime_requirements() -> set:
    """Return the pip names of requirements.txt other than the ROS 2 wheels."""
    names = set()
    for line in (REPO / 'requirements.txt').read_text().splitlines():
        line = line.split('#')[0].strip()
        if line and not line.startswith('ros-jazzy-'):
            names.add(re.split(r'[=<>~!\[ ]', line)[0])
    return names


def exec_depends() -> set:
    """Return the exec_depend keys of package.xml."""
    root = ElementTree.parse(REPO / 'package.xml').getroot()
    return {element.text.strip() for element in root.iter('exec_depend')}


def test_every_runtime_requirement_is_an_exec_depend():
    assert runtime_requirements() == set(PIP_TO_KEY), 'map the new requirement to a rosdep key'
    missing = {PIP_TO_KEY[name] for name in PIP_TO_KEY} - exec_depends()
    assert not missing, f'package.xml lacks exec_depend {sorted(missing)}'
    assert {'launch', 'launch_ros'} <= exec_depends()


def test_every_python_key_is_in_rosdistro_or_defined_here():
    ours = yaml.safe_load((REPO / 'rosdep' / 'lpv_ident.yaml').read_text())
    for key in (k for k in exec_depends() if k.startswith('python3-')):
        assert key in ROSDISTRO_KEYS or key in ours, f'{key}: no rosdep definition'
    for key, rule in ours.items():
        assert key not in ROSDISTRO_KEYS, f'{key} is in rosdistro already'
        assert rule['debian']['pip']['packages'], key
