"""
Parameters of the multi-engine nodes: the engine list and configuration dataclasses.

``engines`` lists the engine namespaces a node serves (relative to the node's namespace, or
absolute). A configuration dataclass (IdentifierConfig, SimulatorConfig) is declared field by
field as the one-engine nodes do; :func:`declare_config` can also declare an engine's own copy
of every field under its key (``engine01.altitude_m``), defaulting to the shared value.
"""

from dataclasses import fields
from typing import Tuple

from lpv_ident.ros.fleet import check_engines, parameter_key
from lpv_ident.ros.parameters import declare, ParameterError
from lpv_ident.utils.validation import InputError


def declare_engines(node) -> Tuple[str, ...]:
    """Declare and check ``engines``: the namespaces this node serves, one engine each."""
    engines = declare(node, 'engines', ['engine01'],
                      'Engine namespaces this node serves (relative to the node namespace, '
                      'or absolute): one sample/model topic set per engine')
    try:
        return check_engines(engines)
    except InputError as exc:
        raise ParameterError(f"parameter 'engines' = {list(engines)!r}: {exc}") from exc


def _parameter_value(value):
    return list(value) if isinstance(value, tuple) else value


def declare_config(node, config_class, what: str, namespace: str = '', shared=None):
    """
    Declare every field of ``config_class`` and return the validated configuration.

    Without ``namespace`` the fields are plain parameters (defaults: the class's). With it,
    they are the engine's own, ``<key>.<field>``, defaulting to ``shared``'s values. A bad
    value raises :class:`ParameterError` naming ``what``.
    """
    base = shared if shared is not None else config_class()
    prefix = f'{parameter_key(namespace)}.' if namespace else ''
    values = {}
    for item in fields(config_class):
        values[item.name] = declare(
            node, prefix + item.name, _parameter_value(getattr(base, item.name)),
            f'{what} setting {item.name} ({config_class.__name__})', dynamic=True)
    try:
        return config_class.from_dict(
            {k: list(v) if not isinstance(v, (str, int, float, bool)) else v
             for k, v in values.items()})
    except (InputError, TypeError) as exc:
        raise ParameterError(f'{what} parameters: {exc}') from exc
