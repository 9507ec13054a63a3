"""
Validated configuration of the MLOS-ELM identifier, loadable from ``config/identifier.yaml``.

The field names are the ROS parameter names of the identifier node, so one file serves both
``ros2 run lpv_ident identifier --ros-args --params-file config/identifier.yaml`` and offline use.
"""

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Tuple, Union

from lpv_ident.identification.normalization import Normalizer
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.validation import as_scalar, check_keys, InputError

MODES = ('product', 'paper')
BACKENDS = ('numba', 'numpy')
PLACEMENTS = ('mirrored', 'random')
FORGETTING_METHODS = ('directional', 'exponential', 'efra', 'none')
ESTIMATORS = ('ls', 'iv', 'auto')
LINEARIZATIONS = ('local', 'frozen')
#: Eq. 5 ranges (states, input, outputs: ng %, np %, Wf kg/s, P3 kPa, T44 K) of product mode,
#: envelopes of a T700-class engine from hover to cruise, 0-4000 m: the default.
PRODUCT_RANGES = ((80.0, 95.0, 0.01, 400.0, 600.0), (100.0, 105.0, 0.08, 1400.0, 1000.0))
#: Ranges for paper mode, which has no bias term: np's range is off-centre so that 100 % maps
#: to 0.6 and the np group can carry the outputs' offsets (docs/identifier.md).
PAPER_RANGES = ((85.0, 98.0, 0.02, 650.0, 720.0), (95.0, 100.5, 0.056, 1200.0, 900.0))


def _integer(name: str, value) -> int:
    """Return ``value`` as an int, refusing booleans and non-integral numbers."""
    if isinstance(value, bool):
        raise InputError(f'{name} must be an integer, got {value!r}')
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be an integer, got {value!r}') from exc
    if not number.is_integer():
        raise InputError(f'{name} must be an integer, got {value!r}')
    return int(number)


@dataclass(frozen=True)
class IdentifierConfig:
    """
    Settings of one MLOS-ELM identifier (paper Sections 3-4), all in physical units.

    Signals: ``state_names`` x, ``input_names`` u and ``output_names`` (the outputs besides the
    states; the model output is y = [x, outputs]); ``scheduling_name`` is alpha (Remark 2).
    ``range_min``/``range_max`` hold the Eq. 5 ranges of every signal in the order
    states + inputs + outputs. ``hidden_per_group`` gives the hidden nodes of each multiplying
    group, one group per state and per input (Remark 1: paper 2, 2, 2).

    ``delta_pct`` is the Eq. 15-16 update threshold in PERCENT of the physical target value:
    the weights are kept when every output's relative a-priori error is below it.
    ``backend`` picks the compiled per-sample kernels ('numba', default) or their Python
    execution ('numpy'; in paper mode the independent numpy reference of Eqs. 10-17).

    ``mode='paper'`` runs Eqs. 10-17 exactly: hidden layer drawn from ``seed`` and
    ``weight_scale``, ridge start ``ridge_lambda`` (Eq. 14), plain RLS (Eq. 17), the frozen
    Eq. 9 matrices at alpha(k). ``mode='product'`` (default) is the mode for measured data
    (docs/identifier.md): a bias group of ``bias_nodes`` hidden nodes multiplying a constant 1
    (the affine offsets f, g), hidden nodes placed by ``placement`` ('mirrored': pairs of
    sigmoids of slope +-``slope`` with centres spread over the normalized alpha range;
    'random': drawn like paper mode), a persistence prior (A = I, B = C = D = 0, offsets =
    the first sample) with covariance ``prior_variance`` * I, the ``forgetting_method``
    ('directional' with factor ``forgetting``: Bittanti, Bolzern & Campi 1990; 'exponential'
    with a Joseph-form update and the trace cap ``p_trace_max``; 'efra': Salgado, Goodwin &
    Middleton 1988 with ``efra_gain``, ``efra_floor``, ``efra_damping``; 'none'; the output
    equation has a covariance of its own, updated alike and increased by
    ``output_drift_variance`` * I per update, a diagonal entry up to ``prior_variance``:
    a random-walk model of the output weights, Ljung & Gunnarsson 1990; 0 = one covariance
    for both equations), a first-order
    prefilter of time constant ``prefilter_tau_s`` on every signal (0 = off), the estimator
    ``estimator`` ('auto', the default: least squares for the first ``auto_iv_after``
    trained samples and on data whose measured noise is below ``prefilter_noise_pct``,
    instrumental variables otherwise; 'ls'; 'iv': instrumental variables with regressors
    delayed by ``iv_delay`` samples as instruments, exponential forgetting
    ``iv_forgetting``, an update whose instrument is weak, its gain denominator below
    ``iv_guard`` times least squares', done as least squares), and the
    published model ``linearization`` ('local':
    the first-order expansion of the identified map about the present operating point;
    'frozen': Eq. 9 at alpha). Model health: a running a-priori error of time constant
    ``health_tau_s`` must stay below ``health_error_pct`` (percent, per output, or one value
    for all; at least ``health_noise_factor`` times the largest measured noise standard
    deviation, the error a right model makes on noisy data) after ``warmup_samples`` trained
    samples, and the spectral radius of A must not
    exceed ``max_spectral_radius``. Sensor-fault gating: a sample whose
    a-priori error exceeds ``gate_sigma`` running RMS errors and ``gate_floor_pct`` percent, or
    whose signal has repeated one value for ``stuck_samples`` samples (while its sample-to-sample
    noise had been above ``stuck_noise_pct`` percent, or while the model expected it to move by
    more than ``gate_floor_pct``), is flagged and not trained on;
    after ``gate_release_samples`` gated samples in a row the change is accepted (0 = off).
    """

    state_names: Tuple[str, ...] = ('ng_pct', 'np_pct')
    input_names: Tuple[str, ...] = ('wf_kgps',)
    output_names: Tuple[str, ...] = ('p3_kpa', 't44_k')
    scheduling_name: str = 'ng_pct'
    range_min: Tuple[float, ...] = PRODUCT_RANGES[0]
    range_max: Tuple[float, ...] = PRODUCT_RANGES[1]
    range_margin: float = 0.5
    hidden_per_group: Tuple[int, ...] = (2, 2, 2)
    seed: int = 0
    weight_scale: float = 1.0
    ridge_lambda: float = 1e-8
    delta_pct: float = 0.005
    mode: str = 'product'
    bias_nodes: int = 2
    placement: str = 'mirrored'
    slope: float = 2.0
    prior_variance: float = 1000.0
    forgetting_method: str = 'directional'
    forgetting: float = 0.97
    efra_gain: float = 0.5
    efra_floor: float = 0.005
    efra_damping: float = 0.005
    p_trace_max: float = 1e4
    p_reset: float = 10.0
    output_drift_variance: float = 2e-3
    prefilter_tau_s: float = 0.2
    prefilter_noise_pct: float = 0.05
    estimator: str = 'auto'
    iv_delay: int = 10
    iv_forgetting: float = 0.9995
    auto_iv_after: int = 500
    iv_guard: float = 0.7
    linearization: str = 'local'
    health_tau_s: float = 2.0
    health_error_pct: Tuple[float, ...] = (1.0,)
    health_noise_factor: float = 3.0
    max_spectral_radius: float = 1.0
    warmup_samples: int = 100
    gate_sigma: float = 8.0
    gate_floor_pct: float = 1.0
    stuck_samples: int = 50
    stuck_noise_pct: float = 0.01
    gate_release_samples: int = 500
    sample_period_s: float = 0.02
    backend: str = 'numba'

    def __post_init__(self):
        """Normalize sequences to tuples and validate every field."""
        for name in ('state_names', 'input_names', 'output_names'):
            object.__setattr__(self, name, tuple(str(v) for v in getattr(self, name)))
        object.__setattr__(self, 'range_min', tuple(float(v) for v in self.range_min))
        object.__setattr__(self, 'range_max', tuple(float(v) for v in self.range_max))
        object.__setattr__(self, 'hidden_per_group',
                           tuple(_integer('hidden_per_group', v) for v in self.hidden_per_group))
        health = self.health_error_pct
        health = (health,) if isinstance(health, (int, float)) else health
        object.__setattr__(self, 'health_error_pct',
                           tuple(as_scalar('health_error_pct', v, 0.0, None, False)
                                 for v in health))
        signals = self.signal_names
        if not self.state_names or not self.input_names:
            raise InputError('at least one state and one input are required')
        if len(set(signals)) != len(signals):
            raise InputError(f'signal names must be unique, got {signals}')
        if self.scheduling_name not in self.state_names + self.input_names:
            raise InputError(f'scheduling_name {self.scheduling_name!r} must be one of the states'
                             f' or inputs {self.state_names + self.input_names}')
        for name in ('range_min', 'range_max'):
            if len(getattr(self, name)) != len(signals):
                raise InputError(f'{name} must have {len(signals)} entries (one per signal '
                                 f'{signals}), got {len(getattr(self, name))}')
        Normalizer(signals, self.range_min, self.range_max)  # validates d_max > d_min
        groups = len(self.state_names) + len(self.input_names)
        if len(self.hidden_per_group) != groups or min(self.hidden_per_group) < 1:
            raise InputError(f'hidden_per_group must have {groups} entries >= 1 (one per state '
                             f'and input), got {self.hidden_per_group}')
        for name, allowed in (('mode', MODES), ('backend', BACKENDS),
                              ('placement', PLACEMENTS), ('forgetting_method', FORGETTING_METHODS),
                              ('estimator', ESTIMATORS), ('linearization', LINEARIZATIONS)):
            if getattr(self, name) not in allowed:
                raise InputError(f'{name} must be one of {allowed}, got {getattr(self, name)!r}')
        n_outputs = len(self.state_names) + len(self.output_names)
        if len(self.health_error_pct) not in (1, n_outputs):
            raise InputError(f'health_error_pct must have 1 or {n_outputs} entries (one per '
                             f'output {self.state_names + self.output_names}), got '
                             f'{len(self.health_error_pct)}')
        for name, low, high in (('seed', 0, None), ('bias_nodes', 0, 64),
                                ('iv_delay', 1, 1000), ('warmup_samples', 0, None),
                                ('auto_iv_after', 0, None),
                                ('stuck_samples', 0, None), ('gate_release_samples', 0, None)):
            value = _integer(name, getattr(self, name))
            if value < low or (high is not None and value > high):
                raise InputError(f'{name} must be an integer in [{low}, '
                                 f'{"inf" if high is None else high}], got {value}')
            object.__setattr__(self, name, value)
        # Numbers may come from YAML as strings ('1.0e10' is a string to YAML 1.1): coerce.
        for name, low, high, low_inclusive in (
                ('range_margin', 0.0, None, True), ('weight_scale', 0.0, None, False),
                ('ridge_lambda', 0.0, None, False), ('delta_pct', 0.0, None, True),
                ('forgetting', 0.0, 1.0, False), ('iv_forgetting', 0.0, 1.0, False),
                ('iv_guard', 0.0, 1.0, True),
                ('p_trace_max', 0.0, None, False),
                ('p_reset', 0.0, None, False), ('sample_period_s', 0.0, None, False),
                ('slope', 0.0, None, False), ('prior_variance', 0.0, None, False),
                ('efra_gain', 0.0, 1.0, False), ('efra_floor', 0.0, None, True),
                ('efra_damping', 0.0, None, True), ('output_drift_variance', 0.0, 1.0, True),
                ('prefilter_tau_s', 0.0, None, True),
                ('prefilter_noise_pct', 0.0, None, True),
                ('health_tau_s', 0.0, None, False), ('gate_sigma', 0.0, None, True),
                ('health_noise_factor', 0.0, None, True),
                ('max_spectral_radius', 0.0, None, False),
                ('gate_floor_pct', 0.0, None, True), ('stuck_noise_pct', 0.0, None, True)):
            value = as_scalar(name, getattr(self, name), low, high, low_inclusive=low_inclusive)
            object.__setattr__(self, name, value)

    @property
    def signal_names(self) -> Tuple[str, ...]:
        """All signals in range order: states, inputs, outputs."""
        return self.state_names + self.input_names + self.output_names

    @property
    def product(self) -> bool:
        """Return True in product mode."""
        return self.mode == 'product'

    @property
    def group_sizes(self) -> Tuple[int, ...]:
        """Hidden nodes of every multiplying group: states, inputs, then the bias group."""
        bias = (self.bias_nodes,) if self.product and self.bias_nodes else ()
        return self.hidden_per_group + bias

    @property
    def n_hidden(self) -> int:
        """Total hidden (and multiplying-layer) nodes L."""
        return sum(self.group_sizes)

    def normalizer(self) -> Normalizer:
        """Eq. 5 normalizer over all signals."""
        return Normalizer(self.signal_names, self.range_min, self.range_max)

    def with_ranges(self, normalizer: Normalizer) -> 'IdentifierConfig':
        """Return a copy whose ranges are those of ``normalizer`` (e.g. from recorded data)."""
        sub = normalizer.subset(self.signal_names)
        return self.replace(range_min=tuple(sub.d_min), range_max=tuple(sub.d_max))

    def replace(self, **changes) -> 'IdentifierConfig':
        """Return a validated copy with ``changes`` applied (unknown names rejected)."""
        data = self.to_dict()
        check_keys('identifier parameter', changes, data)
        data.update(changes)
        return IdentifierConfig.from_dict(data)

    def to_dict(self) -> dict:
        """Plain-data form (lists, not tuples), as in the parameters file."""
        data = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @classmethod
    def from_dict(cls, data: dict) -> 'IdentifierConfig':
        """Build from a parameter dict; unknown keys raise :class:`InputError`."""
        allowed = [f.name for f in fields(cls)]
        check_keys('identifier parameter', data, allowed)
        return cls(**data)

    @classmethod
    def from_yaml(cls, path: Union[str, Path],
                  node_name: str = 'identifier') -> 'IdentifierConfig':
        """Load the ``node_name: ros__parameters:`` section of a params file."""
        return cls.from_dict(load_ros_parameters(path, node_name))
