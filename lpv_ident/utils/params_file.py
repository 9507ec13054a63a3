"""Read the ``node_name: ros__parameters: {...}`` YAML format used by ``--params-file``."""

from pathlib import Path
import re
from typing import IO, Union

from lpv_ident.utils.validation import InputError
import yaml


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 floats: ``1e-3`` is a number, as rcl reads it."""


# PyYAML (YAML 1.1) needs a dot in a float, so `1e-3` would load as the string '1e-3'.
_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))


def load_yaml(stream: Union[str, bytes, IO]):
    """Parse one YAML document safely, reading ``1e-3`` (no dot) as a float like rcl does."""
    return yaml.load(stream, Loader=_Loader)


def load_ros_parameters(path: Union[str, Path], node_name: str) -> dict:
    """
    Return the parameter dict of ``node_name`` from a ROS 2 params file.

    Accepts the node's own key, a namespaced key ending in ``/node_name`` and the ``/**``
    wildcard, like rcl does; raises :class:`InputError` when the file or the section is missing.
    """
    file_path = Path(path)
    if not file_path.is_file():
        raise InputError(f'parameter file not found: {file_path}')
    with file_path.open('r', encoding='utf-8') as stream:
        document = load_yaml(stream) or {}
    if not isinstance(document, dict):
        raise InputError(f'{file_path}: expected a mapping of node names at the top level')
    params = {}
    for key, section in document.items():
        name = str(key).lstrip('/')
        if name in ('**', node_name) or name.endswith('/' + node_name):
            if not isinstance(section, dict) or 'ros__parameters' not in section:
                raise InputError(f'{file_path}: section {key!r} has no ros__parameters')
            params.update(section['ros__parameters'] or {})
    if not params and not any(str(k).lstrip('/') in ('**', node_name) for k in document):
        raise InputError(f'{file_path}: no parameters for node {node_name!r} '
                         f'(sections: {list(document)})')
    return params
