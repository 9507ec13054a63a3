"""
Parameters of the multi-engine nodes, as :class:`~lpv_ident.ros.parameters.Spec` objects.

``engines`` lists the engine namespaces a node serves (relative to the node's namespace, or
absolute). It decides which other parameters exist (an engine's own ``<key>.<field>``
settings), so a node reads it first from its start-up values (:func:`engine_list`), then builds
every spec and constructs :class:`~lpv_ident.ros.parameters.NodeParameters` once with all of
them: unknown parameters are refused as in every node, and an ``engine07.altitude_m`` for an
engine the node does not serve is one of them.

- :func:`engines_spec`: the ``engines`` parameter.
- :func:`engine_config_specs`: an engine's own copy of every field of a configuration
  dataclass, ``<key>.<field>``, defaulting to the shared value given at start (else the
  field's default); :func:`engine_config` builds that engine's configuration.
- :func:`predictor_specs`: ``horizon``, ``window`` (and ``sample_period_s``) of the predictor
  stages.
"""

from dataclasses import fields, replace
from typing import List, Optional, Sequence, Tuple

from lpv_ident.ros.fleet import check_engines, FORECAST_WINDOW, parameter_key
from lpv_ident.ros.parameters import (forecast_invalid_spec, NodeParameters, overrides_of,
                                      ParameterError, Spec, start_state_spec)
from lpv_ident.utils.validation import InputError


def _engines_problem(value) -> Optional[str]:
    try:
        check_engines(value)
    except InputError as exc:
        return str(exc)
    return None


def engines_spec() -> Spec:
    """Return the ``engines`` parameter (read-only: the topics are made for them at start)."""
    return Spec('engines', ['engine01'], 'Engine namespaces this node serves (relative to the '
                'node namespace, or absolute): one sample/model topic set and one stage per '
                'engine.', constraint='ROS names, at least one, distinct parameter keys',
                check=_engines_problem)


def engine_list(node) -> Tuple[str, ...]:
    """
    Return the checked ``engines`` given to ``node`` at start (or the default).

    Read before the node's :class:`NodeParameters` exist, since the per-engine parameters
    depend on it; NodeParameters declares and checks it again with the others.
    """
    spec = engines_spec()
    given = overrides_of(node).get(spec.name)
    value = spec.default if given is None else spec.coerce(given.value)
    problem = spec.problem(value)
    if problem:
        raise ParameterError(f'{spec.name} = {value!r}: {problem}')
    return check_engines(value)


def engine_config_specs(node, namespace: str, shared: Sequence[Spec]) -> List[Spec]:
    """
    Return an engine's own copy of the shared configuration specs, named ``<key>.<field>``.

    The default of each is the shared parameter's start-up value (so ``ros2 param get`` shows
    what the engine runs with), else the field's default; range, choices and description stay
    those of the shared field.
    """
    given = overrides_of(node)
    key = parameter_key(namespace)
    out = []
    for spec in shared:
        default = spec.default
        if spec.name in given:
            value = spec.coerce(given[spec.name].value)
            if spec.problem(value) is None:   # an invalid one is refused by its own name
                default = value
        out.append(replace(spec, name=f'{key}.{spec.name}', default=default,
                           description=f'Engine {namespace}: {spec.description}'))
    return out


def engine_config(params: NodeParameters, config_class, namespace: str):
    """Build ``config_class`` from an engine's ``<key>.<field>`` values (validated there)."""
    key = parameter_key(namespace)
    values = {item.name: params.values[f'{key}.{item.name}'] for item in fields(config_class)}
    try:
        return config_class.from_dict(values)
    except (InputError, TypeError) as exc:
        raise ParameterError(f'engine {namespace} parameters: {exc}') from exc


def _window_problem(horizon: int):
    def check(value) -> Optional[str]:
        return None if value > horizon else f'must be > horizon ({horizon})'
    return check


def predictor_specs(node, with_sample_period: bool = True) -> Tuple[Spec, ...]:
    """
    Return the predictor stages' ``horizon``, ``window`` (and ``sample_period_s``).

    A node that knows the sample period already (the identifier's ``sample_period_s`` field)
    passes ``with_sample_period=False``. ``window`` must exceed the ``horizon`` given at
    start.
    """
    given = overrides_of(node).get('horizon')
    horizon = given.value if given is not None and isinstance(given.value, int) else 5
    specs = [
        Spec('horizon', 5, 'Steps ahead p of the forecast (paper Eq. 20: k+5), samples.',
             low=1, high=1000),
        # 5 s per engine at 50 Hz (the one-engine predictor keeps 2000): a fleet's windows are
        # what the garbage collector scans, and 32 engines x 2000 samples take ~20 ms a pass.
        Spec('window', FORECAST_WINDOW, 'Samples kept per engine to pair models, samples and '
             'forecast targets.', low=2, high=10**7, constraint='> horizon',
             check=_window_problem(horizon)),
        start_state_spec(),
        forecast_invalid_spec(),
    ]
    if with_sample_period:
        specs.append(Spec('sample_period_s', 0.02, 'Sample period of the data, s: a forecast '
                          'point j has time_from_start = j * sample_period_s.', low=1e-6,
                          high=3600.0, live=True))
    return tuple(specs)
