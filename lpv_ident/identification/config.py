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

MODES = ('paper', 'robust')
BACKENDS = ('numba', 'numpy')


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
    ``mode='paper'`` runs Eqs. 13-17 exactly; ``mode='robust'`` adds the opt-in extensions:
    exponential ``forgetting`` (< 1 discounts old data), the Joseph-form symmetric covariance
    update, a trace cap ``p_trace_max`` on P, and a reset of P to ``p_reset`` * I if P stops being
    positive definite. ``backend`` picks the compiled per-sample kernels ('numba', default)
    or the numpy reference implementation ('numpy'); both compute the same equations.
    """

    state_names: Tuple[str, ...] = ('ng_pct', 'np_pct')
    input_names: Tuple[str, ...] = ('wf_kgps',)
    output_names: Tuple[str, ...] = ('p3_kpa', 't44_k')
    scheduling_name: str = 'ng_pct'
    range_min: Tuple[float, ...] = (85.0, 98.0, 0.02, 650.0, 720.0)
    range_max: Tuple[float, ...] = (95.0, 100.5, 0.056, 1200.0, 900.0)
    range_margin: float = 0.5
    hidden_per_group: Tuple[int, ...] = (2, 2, 2)
    seed: int = 0
    weight_scale: float = 1.0
    ridge_lambda: float = 1e-8
    delta_pct: float = 0.005
    mode: str = 'paper'
    forgetting: float = 1.0
    p_trace_max: float = 1e10
    p_reset: float = 1e4
    sample_period_s: float = 0.02
    backend: str = 'numba'

    def __post_init__(self):
        """Normalize sequences to tuples and validate every field."""
        for name in ('state_names', 'input_names', 'output_names'):
            object.__setattr__(self, name, tuple(str(v) for v in getattr(self, name)))
        object.__setattr__(self, 'range_min', tuple(float(v) for v in self.range_min))
        object.__setattr__(self, 'range_max', tuple(float(v) for v in self.range_max))
        object.__setattr__(self, 'hidden_per_group', tuple(int(v) for v in self.hidden_per_group))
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
        if self.mode not in MODES:
            raise InputError(f'mode must be one of {MODES}, got {self.mode!r}')
        if self.backend not in BACKENDS:
            raise InputError(f'backend must be one of {BACKENDS}, got {self.backend!r}')
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise InputError(f'seed must be a non-negative integer, got {self.seed!r}')
        # Numbers may come from YAML as strings ('1.0e10' is a string to YAML 1.1): coerce.
        for name, low, high, low_inclusive in (
                ('range_margin', 0.0, None, True), ('weight_scale', 0.0, None, False),
                ('ridge_lambda', 0.0, None, False), ('delta_pct', 0.0, None, True),
                ('forgetting', 0.0, 1.0, False), ('p_trace_max', 0.0, None, False),
                ('p_reset', 0.0, None, False), ('sample_period_s', 0.0, None, False)):
            value = as_scalar(name, getattr(self, name), low, high, low_inclusive=low_inclusive)
            object.__setattr__(self, name, value)

    @property
    def signal_names(self) -> Tuple[str, ...]:
        """All signals in range order: states, inputs, outputs."""
        return self.state_names + self.input_names + self.output_names

    @property
    def n_hidden(self) -> int:
        """Total hidden (and multiplying-layer) nodes L."""
        return sum(self.hidden_per_group)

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
