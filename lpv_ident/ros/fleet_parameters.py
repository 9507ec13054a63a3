"""
Parameters of the multi-engine nodes: the engine list, configuration dataclasses, the predictor.

``engines`` lists the engine namespaces a node serves (relative to the node's namespace, or
absolute). A configuration dataclass (IdentifierConfig, SimulatorConfig) is declared field by
field as the one-engine nodes do; :func:`declare_config` can also declare an engine's own copy
of every field under its key (``engine01.altitude_m``), defaulting to the shared value.
"""

from dataclasses import fields
from typing import Optional, Tuple

from lpv_ident.ros.fleet import check_engines, parameter_key
from lpv_ident.ros.parameters import declare, ParameterError, positive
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


def declare_predictor(node, sample_period_s: Optional[float] = None) -> Tuple[int, int, float]:
    """
    Declare the predictor settings; return ``(horizon, window, sample_period_s)``.

    A node that knows the sample period already (the identifier's ``sample_period_s``) passes
    it instead of declaring it again.
    """
    horizon = declare(node, 'horizon', 5, 'Steps ahead p of the forecast (Eq. 20)',
                      lambda v: None if isinstance(v, int) and 1 <= v <= 1000
                      else 'must be in [1, 1000]')
    if sample_period_s is None:
        sample_period_s = float(declare(node, 'sample_period_s', 0.02,
                                        'Sample period (s), for time_from_start', positive,
                                        dynamic=True))
    # 5 s per engine at 50 Hz (the one-engine predictor keeps 2000): a fleet's windows are what
    # the garbage collector scans, and 32 engines x 2000 samples take ~20 ms a full pass.
    window = declare(node, 'window', 250,
                     'Samples kept per engine to pair models, samples and forecast targets',
                     lambda v: None if isinstance(v, int) and v > horizon
                     else 'must be an integer > horizon')
    return horizon, window, sample_period_s
