"""
Node parameters: typed declarations with ranges and descriptions, either read-only or live.

Every parameter of a node is a :class:`Spec`: its default (which fixes its ROS type), its
meaning and unit, its allowed values (a range, a choice, a further condition) and whether it
is **live** (validated and applied at run time by the node's on-set-parameters callback) or
**read-only** after start (declared so: ``ros2 param set`` is refused). :class:`NodeParameters`
declares them with descriptors that ``ros2 param describe`` shows, checks the values given at
start-up (``--params-file``, ``-p``), refuses parameters the node does not have, and watches
the live ones. A bad value raises :class:`ParameterError` naming the parameter;
:func:`lpv_ident.ros.node_main.run` turns it into one log line and exit status 2. An integer
given for a floating-point parameter (``speed_up:=5``) is taken as that number.
"""

from dataclasses import dataclass, field, fields, MISSING
import difflib
import math
import typing
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from lpv_ident.identification.state_observer import START_STATES
from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.utils.validation import InputError
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

Check = Callable[[Any], Optional[str]]
Type = Parameter.Type
#: What each parameter type is called in messages.
TYPE_WORDS = {Type.BOOL: 'a boolean (true or false)', Type.INTEGER: 'an integer',
              Type.DOUBLE: 'a number', Type.STRING: 'a string',
              Type.BOOL_ARRAY: 'a list of booleans', Type.INTEGER_ARRAY: 'a list of integers',
              Type.DOUBLE_ARRAY: 'a list of numbers', Type.STRING_ARRAY: 'a list of strings'}
READ_ONLY_NOTE = 'Read-only after start (restart the node to change it).'
LIVE_NOTE = 'Can be changed at run time (ros2 param set).'


class ParameterError(InputError):
    """A node parameter has an invalid value; the message names it."""


@dataclass(frozen=True)
class Spec:
    """
    One node parameter.

    ``low``/``high`` are inclusive bounds (a ``floating_point_range`` or ``integer_range`` when
    both are given), ``above`` an exclusive lower bound, ``choices`` the allowed strings;
    ``constraint`` states any further condition in words and ``check`` tests it (returns the
    problem, or None). ``kind`` is needed only when the default does not show the type (an
    empty list).
    """

    name: str
    default: Any
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    above: Optional[float] = None
    choices: Tuple[str, ...] = ()
    constraint: str = ''
    check: Optional[Check] = None
    live: bool = False
    kind: Optional[Type] = None

    @property
    def ros_type(self) -> Type:
        """Return the ROS parameter type (``kind``, else that of the default)."""
        return self.kind or Type.from_parameter_value(self.default)

    def value_of(self, value):
        """Return ``value`` coerced, or None for a parameter declared without a value."""
        return None if value is None else self.coerce(value)

    def constraints(self) -> str:
        """Return the allowed values in words (what ``additional_constraints`` shows)."""
        words = []
        if self.choices:
            words.append('one of: ' + ', '.join(self.choices))
        if self.above is not None:
            words.append(f'> {self.above:g}')
        if (self.low is None) != (self.high is None):
            words.append(f'>= {self.low:g}' if self.low is not None else f'<= {self.high:g}')
        if self.constraint:
            words.append(self.constraint)
        return '; '.join(words)

    def descriptor(self) -> ParameterDescriptor:
        """Return the typed descriptor: description, read-only flag, range and constraints."""
        note = LIVE_NOTE if self.live else READ_ONLY_NOTE
        descriptor = ParameterDescriptor(
            name=self.name, type=self.ros_type.value, description=f'{self.description} {note}',
            read_only=not self.live, additional_constraints=self.constraints())
        if self.low is not None and self.high is not None:
            if self.ros_type == Type.INTEGER:
                descriptor.integer_range = [IntegerRange(
                    from_value=int(self.low), to_value=int(self.high), step=0)]
            elif self.ros_type == Type.DOUBLE:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return descriptor

    def coerce(self, value):
        """Return ``value`` with integers taken as floats where the type is floating point."""
        if self.ros_type == Type.DOUBLE and _is_int(value):
            return float(value)
        if self.ros_type == Type.DOUBLE_ARRAY and _is_sequence(value) and all(
                _is_int(v) or isinstance(v, float) for v in value):
            return [float(v) for v in value]
        if _is_sequence(value):
            return list(value)
        return value

    def problem(self, value) -> Optional[str]:
        """Return why ``value`` (already coerced) is not allowed, or None."""
        if _type_of(value) != self.ros_type and not (
                _is_sequence(value) and not value and self.ros_type.name.endswith('_ARRAY')):
            return f'expected {TYPE_WORDS[self.ros_type]}, got {_type_words(value)} {value!r}'
        if self.choices and value not in self.choices:
            return f'must be one of {list(self.choices)}'
        numbers = value if _is_sequence(value) else [value]
        if self.ros_type in (Type.INTEGER, Type.DOUBLE, Type.INTEGER_ARRAY, Type.DOUBLE_ARRAY):
            for number in numbers:
                if not math.isfinite(number):
                    return 'must be finite'
                if self.above is not None and not number > self.above:
                    return f'must be > {self.above:g}'
                if (self.low is not None and number < self.low) or (
                        self.high is not None and number > self.high):
                    return _range_words(self.low, self.high)
        return self.check(value) if self.check is not None else None


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_sequence(value) -> bool:
    return not isinstance(value, (str, bytes)) and hasattr(value, '__len__')


def _range_words(low: Optional[float], high: Optional[float]) -> str:
    if low is not None and high is not None:
        return f'must be in [{low:g}, {high:g}]'
    return f'must be >= {low:g}' if low is not None else f'must be <= {high:g}'


def _type_of(value) -> Optional[Type]:
    try:
        return Type.from_parameter_value(value)
    except TypeError:
        return None


def _type_words(value) -> str:
    return TYPE_WORDS.get(_type_of(value), type(value).__name__)


@dataclass(frozen=True)
class FieldDoc:
    """Description and allowed values of one field of a configuration dataclass."""

    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    above: Optional[float] = None
    choices: Tuple[str, ...] = ()
    constraint: str = ''


def config_specs(config_class, docs: Mapping[str, FieldDoc], live: Sequence[str] = (),
                 checks: Optional[Mapping[str, Check]] = None) -> List[Spec]:
    """
    Return one :class:`Spec` per field of the dataclass ``config_class``, in field order.

    Every field becomes a parameter, also one added later: a field without an entry in
    ``docs`` gets a generic description and is checked by the configuration's own validation
    only. Fields are read-only unless named in ``live``.
    """
    hints = typing.get_type_hints(config_class)
    specs = []
    for item in fields(config_class):
        default = item.default if item.default is not MISSING else item.default_factory()
        doc = docs.get(item.name) or FieldDoc(
            f'{config_class.__name__}.{item.name} (checked by {config_class.__name__}).')
        specs.append(Spec(
            item.name, list(default) if isinstance(default, tuple) else default,
            doc.description, low=doc.low, high=doc.high, above=doc.above,
            choices=doc.choices, constraint=doc.constraint,
            check=(checks or {}).get(item.name), live=item.name in live,
            kind=_kind_from_hint(hints.get(item.name), default)))
    return specs


SCALAR_TYPES = {bool: Type.BOOL, int: Type.INTEGER, float: Type.DOUBLE, str: Type.STRING}
ARRAY_TYPES = {bool: Type.BOOL_ARRAY, int: Type.INTEGER_ARRAY, float: Type.DOUBLE_ARRAY,
               str: Type.STRING_ARRAY}


def _kind_from_hint(hint, default) -> Optional[Type]:
    """Return the ROS type of a field whose default (None, an empty tuple) does not show it."""
    if default is None:           # Optional[X]: the type of X
        hint = next((a for a in typing.get_args(hint) if a is not type(None)), str)
        if typing.get_origin(hint) is not tuple:
            return SCALAR_TYPES.get(hint, Type.STRING)
    elif not isinstance(default, tuple) or default:
        return None
    element = (typing.get_args(hint) or (str,))[0]
    return ARRAY_TYPES.get(element, Type.STRING_ARRAY)


def overrides_of(node) -> Dict[str, Parameter]:
    """
    Return the parameter values given to ``node`` at start (``--params-file``, ``-p``).

    rclpy (Jazzy) keeps them in the node's ``_parameter_overrides`` and has no public
    accessor; this is the one place that reads it.
    """
    return dict(getattr(node, '_parameter_overrides', {}))


@dataclass
class NodeParameters:
    """
    The declared parameters of one node: their values, and the watch over the live ones.

    Construct it with every :class:`Spec` of the node once, after ``Node.__init__``: it
    declares them (with the start-up values checked), then refuses any parameter given at
    start that the node does not declare, naming it.
    """

    node: Any
    specs: Sequence[Spec]
    values: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        """Declare and check every parameter; refuse unknown ones."""
        given = overrides_of(self.node)
        self.by_name = {spec.name: spec for spec in self.specs}
        for spec in self.specs:
            value = spec.default
            if spec.name in given:
                raw = given[spec.name].value
                value = spec.coerce(raw)
                problem = spec.problem(value)
                if problem:
                    raise ParameterError(f'{spec.name} = {_shown(raw)}: {problem}')
            try:                  # (a None default: declared by its type, without a value)
                self.node.declare_parameter(spec.name, spec.ros_type if value is None
                                            else value, spec.descriptor(),
                                            ignore_override=True)
            except Exception as exc:  # noqa: B902 rclpy raises several types here
                raise ParameterError(f'{spec.name} = {_shown(value)}: {exc}') from exc
            self.values[spec.name] = spec.value_of(value)
        unknown = sorted(name for name in given if not self.node.has_parameter(name))
        if unknown:
            raise ParameterError(self._unknown_message(unknown))
        self._appliers: Dict[str, Callable[[Any], None]] = {}

    def _unknown_message(self, unknown: List[str]) -> str:
        hints = []
        for name in unknown:
            close = difflib.get_close_matches(name, list(self.by_name), n=1)
            if close:
                hints.append(f'{name!r}: did you mean {close[0]!r}?')
        text = (f'unknown parameter(s) {unknown}: not parameters of node '
                f'{self.node.get_name()!r} (given by --params-file or -p)')
        return text + ('; ' + ' '.join(hints) if hints else '')

    def config(self, config_class):
        """Build ``config_class`` from the declared values of its fields (validated there)."""
        values = {item.name: self.values[item.name] for item in fields(config_class)}
        try:
            return config_class.from_dict(values)
        except (InputError, TypeError) as exc:
            raise ParameterError(f'{self.node.get_name()} parameters: {exc}') from exc

    def watch(self, appliers: Mapping[str, Callable[[Any], None]]) -> None:
        """
        Apply live parameters at run time: ``appliers[name](value)`` after validation.

        Every live parameter needs an applier. A value that fails its checks (or whose
        applier raises :class:`InputError`) is refused with the reason and changes nothing.
        """
        live = {spec.name for spec in self.specs if spec.live}
        missing = live - set(appliers)
        if missing or set(appliers) - live:
            raise ValueError(f'appliers must match the live parameters {sorted(live)}, '
                             f'got {sorted(appliers)}')
        self._appliers = dict(appliers)
        self.node.add_pre_set_parameters_callback(self._coerce)
        self.node.add_on_set_parameters_callback(self._on_set)

    def _coerce(self, params: List[Parameter]) -> List[Parameter]:
        out = []
        for param in params:
            spec = self.by_name.get(param.name)
            if spec is not None and param.type_ != Type.NOT_SET:
                value = spec.coerce(param.value)
                if _type_of(value) == spec.ros_type:
                    param = Parameter(param.name, spec.ros_type, value)
            out.append(param)
        return out

    def _on_set(self, params: List[Parameter]) -> SetParametersResult:
        changes = {}
        for param in params:
            spec = self.by_name.get(param.name)
            if spec is None:
                continue          # a parameter rclpy itself declares (use_sim_time)
            if not spec.live:
                return SetParametersResult(successful=False,
                                           reason=f'{param.name} is read-only after start')
            problem = spec.problem(spec.coerce(param.value))
            if problem:
                return SetParametersResult(
                    successful=False, reason=f'{param.name} = {_shown(param.value)}: {problem}')
            changes[param.name] = spec.coerce(param.value)
        try:
            for name, value in changes.items():
                self._appliers[name](value)
        except InputError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.values.update(changes)
        return SetParametersResult(successful=True)


def _shown(value) -> str:
    return repr(list(value) if _is_sequence(value) else value)


def start_state_spec() -> Spec:
    """Return the predictors' ``start_state`` parameter (state_observer.START_STATES)."""
    return Spec('start_state', 'filtered', 'State a forecast starts from: filtered (a Kalman '
                'filter on the identified models, from every measured signal, plus an output '
                'disturbance estimate; noise-free states pass unchanged) or measured (the '
                'measured x(k), as paper Eq. 20).', choices=START_STATES)


def forecast_invalid_spec() -> Spec:
    """Return the predictors' ``forecast_invalid_models`` parameter (PredictorStage)."""
    return Spec('forecast_invalid_models', True, 'Forecast from models whose health says not '
                'valid (product mode); false drops them, counted as '
                'loss.models_dropped.invalid, so that forecast and forecast_error come from '
                'trusted models only.')


def sample_durability_spec() -> Spec:
    """Return the ``sample_durability`` parameter of the sample subscribers."""
    return Spec('sample_durability', 'volatile',
                'Durability requested on the sample topic: volatile (matches every publisher; '
                'the stream from now on) or transient_local (also the history a transient-'
                'local publisher keeps).', choices=('volatile', 'transient_local'))


NODE_CLOCK = 'the node clock (simulated time with use_sim_time)'


def diagnostics_period_spec(clock: str = NODE_CLOCK) -> Spec:
    """Return the ``diagnostics_period_s`` parameter every node has (live), timed by ``clock``."""
    return Spec('diagnostics_period_s', 1.0, f'Period of the diagnostics message, s of {clock}.',
                low=0.01, high=3600.0, live=True)


def use_sim_time(node) -> bool:
    """Return the node's ``use_sim_time`` (declared by rclpy itself)."""
    return bool(node.get_parameter('use_sim_time').value)


def guard_specs() -> Tuple[Spec, ...]:
    """
    Return the sample sequence guard's parameters (read-only), see :func:`guard_settings`.

    ``max_index_jump`` (samples) and ``max_stamp_jump_s`` bound the step one sample may take,
    ``resync_samples`` is how many consistent samples move the guard onto a new sequence
    (docs/ros_interface.md, "Sample order").
    """
    defaults = GuardSettings()
    return (
        Spec('max_index_jump', defaults.max_index_jump, 'Largest sample_index step one sample '
             'may take, samples.', low=1, high=10**9),
        Spec('max_stamp_jump_s', defaults.max_stamp_jump_ns * 1e-9, 'Largest header stamp '
             'step one sample may take, s.', above=0.0, high=1e6),
        Spec('resync_samples', defaults.resync_samples, 'Consistent samples after a jump, or '
             'of another stream, that move the node onto them.', low=1, high=10**6),
    )


def guard_settings(values: Mapping[str, Any]) -> GuardSettings:
    """Return the :class:`GuardSettings` of the values of :func:`guard_specs` parameters."""
    return GuardSettings(max_index_jump=values['max_index_jump'],
                         max_stamp_jump_ns=max(1, int(round(values['max_stamp_jump_s'] * 1e9))),
                         resync_samples=values['resync_samples'])
