"""
A fleet of engines: their namespaces, each engine's simulator settings, and the fleet summary.

Plain Python (no rclpy): the fleet runner, the multi-engine nodes and the tests share it.

- :func:`engine_namespaces` names N engines ``engine01``, ``engine02``, ... and
  :func:`check_namespace` validates a name given by hand (ROS name rules).
- :func:`spread` gives engine i of N its own flight: altitude, peak speed, ISA temperature offset
  and helicopter mass spread over the envelope the identifier's ranges cover (hover to cruise,
  0-4000 m), and its own noise seed.
- :class:`FleetSpec` is the fleet as a runner starts it, from N (with the spread) or from a
  fleet YAML file (``config/fleet.yaml`` documents the format); its
  :meth:`FleetSpec.simulator_parameters` are the ROS parameters of the multi-engine simulator.
- :class:`EngineSummary` and :func:`summary_table`: per engine and in total, what the runner
  prints at the end.
"""

from dataclasses import dataclass, field, fields
import math
from pathlib import Path
import re
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

from lpv_ident.engine.simulator import SimulatorConfig
from lpv_ident.utils.params_file import load_yaml
from lpv_ident.utils.validation import check_keys, InputError
import numpy as np

#: Largest fleet one runner starts (the names and the ROS graph stay manageable).
MAX_ENGINES = 999
#: Samples per engine a fleet predictor keeps by default (its ``window`` parameter).
FORECAST_WINDOW = 250
_TOKEN = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')
#: The envelope of the default spread: (field, low, high). Kept inside the identifier's Eq. 5
#: ranges with no simulator event (the corners were flown: docs/fleet.md).
SPREAD_ENVELOPE = (('altitude_m', 0.0, 4000.0), ('peak_speed_mps', 20.0, 40.0),
                   ('delta_t_k', -10.0, 10.0), ('gross_mass_kg', 5500.0, 6500.0))
# Irrational strides put neighbouring engines far apart in every dimension but the first.
_STRIDES = (None, 0.6180339887, 0.4142135624, 0.7320508076)
SIMULATOR_FIELDS = tuple(f.name for f in fields(SimulatorConfig))


def check_namespace(name: str) -> str:
    """Return ``name`` if it is a valid ROS namespace (relative or absolute), else raise."""
    text = str(name)
    tokens = text[1:].split('/') if text.startswith('/') else text.split('/')
    if not text or text == '/' or not all(_TOKEN.match(t) for t in tokens):
        raise InputError(f'engine namespace {name!r} is not a ROS name (tokens of letters, '
                         'digits and _, not starting with a digit, separated by /)')
    return text


def parameter_key(namespace: str) -> str:
    """Return the parameter prefix of an engine namespace: a/engine01 gives a.engine01."""
    return check_namespace(namespace).strip('/').replace('/', '.')


def check_engines(namespaces: Sequence[str]) -> Tuple[str, ...]:
    """Validate a list of engine namespaces: non-empty, valid, distinct parameter keys."""
    names = tuple(check_namespace(n) for n in namespaces)
    if not names:
        raise InputError('the fleet has no engines')
    keys = [parameter_key(n) for n in names]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise InputError(f'engine namespaces repeated: {repeated}')
    return names


def engine_namespaces(n: int, prefix: str = 'engine') -> Tuple[str, ...]:
    """Return ``engine01`` ... (at least two digits) for ``n`` engines."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_ENGINES:
        raise InputError(f'number of engines must be an integer in [1, {MAX_ENGINES}], got {n!r}')
    width = max(2, len(str(n)))
    return tuple(f'{prefix}{i:0{width}d}' for i in range(1, n + 1))


def spread(index: int, count: int) -> Dict[str, float]:
    """
    Return the flight of engine ``index`` (0-based) of ``count``: envelope values and a seed.

    Altitude runs evenly from the lowest to the highest engine; the other dimensions step by
    irrational fractions, so that no two engines fly alike. One engine flies the middle of
    the envelope.
    """
    values = {}
    for (name, low, high), stride in zip(SPREAD_ENVELOPE, _STRIDES):
        if count == 1:
            fraction = 0.5
        elif stride is None:
            fraction = index / (count - 1)
        else:
            fraction = (0.5 + index * stride) % 1.0
        values[name] = round(low + fraction * (high - low), 3)
    values['seed'] = index + 1
    return values


@dataclass(frozen=True)
class EngineSpec:
    """One engine of a fleet: its namespace and its simulator settings besides the defaults."""

    namespace: str
    simulator: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class FleetSpec:
    """
    The engines of a fleet and the simulator settings they share.

    ``defaults`` are SimulatorConfig fields for every engine; an engine's own ``simulator``
    values win over them. :meth:`validate` builds every engine's SimulatorConfig once, so a
    bad value is reported with the engine's name before anything starts.
    """

    engines: Tuple[EngineSpec, ...]
    defaults: Mapping[str, object] = field(default_factory=dict)

    @classmethod
    def spread(cls, n: int, defaults: Optional[Mapping[str, object]] = None,
               prefix: str = 'engine') -> 'FleetSpec':
        """Return N engines ``engine01`` ... spread where ``defaults`` say nothing."""
        names = engine_namespaces(n, prefix)
        shared = dict(defaults or {})
        engines = tuple(EngineSpec(name, {k: v for k, v in spread(i, n).items()
                                          if k not in shared})
                        for i, name in enumerate(names))
        return cls(engines, shared).validate()

    @classmethod
    def from_yaml(cls, path: Union[str, Path],
                  defaults: Optional[Mapping[str, object]] = None) -> 'FleetSpec':
        """
        Read a fleet file (format in ``config/fleet.yaml``).

        ``defaults`` (the runner's command line) come first, the file's ``defaults`` override
        them, and each engine's own values override both.
        """
        file_path = Path(path)
        if not file_path.is_file():
            raise InputError(f'fleet file not found: {file_path}')
        document = load_yaml(file_path.read_text(encoding='utf-8')) or {}
        if not isinstance(document, dict) or not isinstance(document.get('fleet'), dict):
            raise InputError(f'{file_path}: expected a top-level mapping "fleet:"')
        fleet = document['fleet']
        check_keys(f'{file_path}: fleet', list(fleet), ['engines', 'defaults', 'spread'])
        merged = dict(defaults or {})
        merged.update(_mapping(fleet.get('defaults'), f'{file_path}: fleet.defaults'))
        engines = fleet.get('engines')
        use_spread = fleet.get('spread', True)
        if not isinstance(use_spread, bool):
            raise InputError(f'{file_path}: fleet.spread must be true or false')
        if isinstance(engines, int) and not isinstance(engines, bool):
            entries = [{'namespace': name} for name in engine_namespaces(engines)]
        elif isinstance(engines, list) and engines:
            entries = engines
        else:
            raise InputError(f'{file_path}: fleet.engines must be a number or a non-empty list')
        specs = []
        for i, entry in enumerate(entries):
            where = f'{file_path}: fleet.engines[{i}]'
            entry = _mapping(entry, where)
            if 'namespace' not in entry:
                raise InputError(f'{where} has no namespace')
            own = {k: v for k, v in entry.items() if k != 'namespace'}
            check_keys(f'{where} setting', list(own), SIMULATOR_FIELDS)
            values = spread(i, len(entries)) if use_spread else {}
            values = {k: v for k, v in values.items() if k not in merged}
            values.update(own)
            specs.append(EngineSpec(check_namespace(entry['namespace']), values))
        return cls(tuple(specs), merged).validate()

    @property
    def namespaces(self) -> Tuple[str, ...]:
        """Return the engines' namespaces, in order."""
        return tuple(engine.namespace for engine in self.engines)

    def config(self, engine: EngineSpec) -> SimulatorConfig:
        """Return the SimulatorConfig of ``engine`` (defaults, then its own values)."""
        values = dict(self.defaults)
        values.update(engine.simulator)
        try:
            return SimulatorConfig.from_dict(values)
        except (InputError, TypeError) as exc:
            raise InputError(f'engine {engine.namespace}: {exc}') from exc

    def validate(self) -> 'FleetSpec':
        """Check the names and every engine's settings; return self."""
        check_engines(self.namespaces)
        check_keys('fleet default setting', list(self.defaults), SIMULATOR_FIELDS)
        for engine in self.engines:
            self.config(engine)
        return self

    def simulator_parameters(self, namespaces: Optional[Sequence[str]] = None) -> dict:
        """
        ROS parameters of a multi-engine simulator serving ``namespaces`` (default: all).

        The shared settings as plain parameters, each engine's own as ``<key>.<field>``
        (nested in YAML: ``engine01: {altitude_m: 1000.0}``).
        """
        wanted = self.namespaces if namespaces is None else tuple(namespaces)
        params: Dict[str, object] = {'engines': list(wanted)}
        params.update(self.defaults)
        for engine in self.engines:
            if engine.namespace in wanted and engine.simulator:
                node: Dict[str, object] = params
                for token in parameter_key(engine.namespace).split('.'):
                    node = node.setdefault(token, {})
                node.update(engine.simulator)
        return params


@dataclass(frozen=True)
class GroupSettings:
    """How one group of engines runs: the settings its three processes share."""

    speed_up: float = 1.0
    horizon: int = 5
    #: Subscriptions of each engine's sample topic a simulator waits for before its flight.
    wait_for_subscribers: int = 2
    exit_when_done: bool = False
    prior_error: bool = False
    state_dir: str = ''
    #: The predictor stages inside the identifier process (no fleet_predictor).
    combined: bool = False
    #: Durability of the sample topics, offered and requested (docs/ros_interface.md).
    sample_durability: str = 'volatile'


def group_parameters(spec: 'FleetSpec', group: Sequence[str], settings: GroupSettings,
                     identifier: Mapping[str, object]) -> Dict[str, dict]:
    """
    Return ``{role: parameters}`` of the processes serving the engines ``group``.

    Roles ``fleet_identifier`` (``identifier``: the shared MLOS-ELM settings, e.g. of
    config/identifier.yaml), ``fleet_predictor`` (not with ``combined``) and
    ``fleet_simulator`` (each engine's flight from ``spec``). The fleet runner and the launch
    file start the same processes from these.
    """
    sim = spec.simulator_parameters(group)
    sim.update(speed_up=float(settings.speed_up),
               wait_for_subscribers=int(settings.wait_for_subscribers),
               exit_when_done=bool(settings.exit_when_done), publish_signals=False,
               sample_durability=settings.sample_durability)
    ident = dict(identifier, engines=list(group), publish_prior_error=bool(settings.prior_error),
                 sample_durability=settings.sample_durability)
    if settings.state_dir:
        ident['state_dir'] = str(Path(settings.state_dir).resolve())
    params = {'fleet_identifier': ident}
    # The forecast window must outgrow the horizon (the predictor refuses window <= horizon).
    window = max(FORECAST_WINDOW, int(settings.horizon) + 1)
    if settings.combined:
        ident.update(forecast=True, horizon=int(settings.horizon), window=window)
    else:
        params['fleet_predictor'] = {'engines': list(group), 'horizon': int(settings.horizon),
                                     'window': window,
                                     'sample_durability': settings.sample_durability}
    params['fleet_simulator'] = sim
    return params


def _mapping(value, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise InputError(f'{where} must be a mapping, got {value!r}')
    return dict(value)


def chunks(items: Sequence[str], size: int) -> List[Tuple[str, ...]]:
    """Split ``items`` into consecutive groups of at most ``size`` (one group per process)."""
    if size < 1:
        raise InputError(f'engines per process must be >= 1, got {size}')
    return [tuple(items[i:i + size]) for i in range(0, len(items), size)]


@dataclass
class EngineSummary:
    """What one engine did, from the nodes' diagnostics and the monitor's own counts."""

    namespace: str
    samples_total: int = -1
    samples: int = -1             # published by the simulator
    identified: int = -1          # sample messages the identifier handled
    models: int = -1
    rejected: int = -1
    predicted: int = -1           # samples the predictor received
    forecasts: int = -1
    scored: int = -1
    errors_pct: Dict[str, Tuple[float, float]] = field(default_factory=dict)  # mean, max |e|
    latency_ms: Optional[np.ndarray] = None   # sample -> model, per sample (monitor)
    problems: List[str] = field(default_factory=list)

    @property
    def lost(self) -> int:
        """Count samples the identifier or the predictor never saw, models without a forecast."""
        if min(self.samples, self.identified, self.predicted, self.models, self.forecasts) < 0:
            return -1
        return ((self.samples - self.identified) + (self.samples - self.predicted)
                + (self.models - self.forecasts))

    def latency(self, percentile: float) -> float:
        """Sample -> model latency percentile (ms), NaN without measurements."""
        if self.latency_ms is None or not self.latency_ms.size:
            return math.nan
        return float(np.percentile(self.latency_ms, percentile))

    @classmethod
    def from_diagnostics(cls, namespace: str, simulator: Mapping[str, str],
                         identifier: Mapping[str, str],
                         predictor: Mapping[str, str]) -> 'EngineSummary':
        """Collect the counters the three roles report for one engine."""
        def count(values, key):
            text = values.get(key)
            return int(text) if text is not None and text.lstrip('-').isdigit() else -1

        errors = {}
        for key, value in predictor.items():
            if key.startswith('mean_abs_error_pct.'):
                name = key.split('.', 1)[1]
                errors[name] = (float(value),
                                float(predictor.get(f'max_abs_error_pct.{name}', 'nan')))
        problems = [f'{role}: {text}' for role, values in (('simulator', simulator),
                                                           ('identifier', identifier),
                                                           ('predictor', predictor))
                    for text in [values.get('last_error') or values.get('state_error'),
                                 values.get('last_internal_error')
                                 if count(values, 'internal_errors') > 0 else '']
                    if text]
        return cls(namespace, samples_total=count(simulator, 'samples_total'),
                   samples=count(simulator, 'samples_published'),
                   identified=count(identifier, 'messages'), models=count(identifier, 'models'),
                   rejected=count(identifier, 'rejected_total'),
                   predicted=count(predictor, 'samples'),
                   forecasts=count(predictor, 'forecasts'),
                   scored=count(predictor, 'errors_scored'), errors_pct=errors,
                   problems=problems)


def summary_table(engines: Sequence[EngineSummary]) -> str:
    """Per engine and in total: samples, models, forecasts, loss, latency, errors."""
    header = (f'{"engine":>14s} {"samples":>8s} {"models":>8s} {"forecasts":>9s} '
              f'{"lost":>5s} {"rejected":>8s} {"lat p50":>8s} {"lat p99":>8s}  '
              'k+p mean |e| % (max)')
    lines = [header]
    for engine in engines:
        lines.append(_row(engine.namespace, engine.samples, engine.models, engine.forecasts,
                          engine.lost, engine.rejected, engine.latency(50),
                          engine.latency(99), _errors(engine.errors_pct)))
    latencies = [e.latency_ms for e in engines if e.latency_ms is not None]
    merged = np.concatenate(latencies) if latencies else np.zeros(0)
    worst: Dict[str, Tuple[float, float]] = {}
    for engine in engines:
        for name, (mean, top) in engine.errors_pct.items():
            old_mean, old_top = worst.get(name, (0.0, 0.0))
            worst[name] = (max(old_mean, mean), max(old_top, top))
    lost = [e.lost for e in engines]
    lines.append(_row(f'total ({len(engines)})', _total(e.samples for e in engines),
                      _total(e.models for e in engines), _total(e.forecasts for e in engines),
                      -1 if min(lost) < 0 else sum(lost),
                      _total(e.rejected for e in engines),
                      float(np.percentile(merged, 50)) if merged.size else math.nan,
                      float(np.percentile(merged, 99)) if merged.size else math.nan,
                      'worst of the engines: ' + _errors(worst)))
    for engine in engines:
        lines += [f'{engine.namespace}: {problem}' for problem in engine.problems]
    return '\n'.join(lines)


def _total(values) -> int:
    values = list(values)
    return -1 if min(values) < 0 else sum(values)


def _row(name, samples, models, forecasts, lost, rejected, p50, p99, errors) -> str:
    def number(value):
        return '?' if value < 0 else str(value)

    def ms(value):
        return '-' if math.isnan(value) else f'{value:.2f}'
    return (f'{name:>14s} {number(samples):>8s} {number(models):>8s} {number(forecasts):>9s} '
            f'{number(lost):>5s} {number(rejected):>8s} {ms(p50):>8s} {ms(p99):>8s}  {errors}')


def _errors(errors: Mapping[str, Tuple[float, float]]) -> str:
    return ' '.join(f'{name} {mean:.3f} ({top:.3f})' for name, (mean, top) in errors.items())
