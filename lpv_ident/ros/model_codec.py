"""
LPV model <-> the layout and data of a std_msgs/Float64MultiArray (self-describing, row-major).

Pure numpy (no rclpy), so Python consumers decode with :func:`decode_model` and tests run
without ROS. The message is a concatenation of named sections. Each ``layout.dim[i]`` describes
one section:

- ``label``: ``name``, ``name[n]`` or ``name[rows,cols]`` (row-major), optionally followed by
  ``:sig1,sig2,...`` naming the signals of its rows (or of its single value);
- ``size``: number of values in the section (rows * cols);
- ``stride``: offset of the section's first value in ``data`` (``data_offset`` is 0).

Sections, in order (n_x states, n_u inputs, n_o further outputs, n_y = n_x + n_o):
``version`` (2), ``k`` (sample index), ``t_s`` (sample time, s), ``alpha:<signal>`` (scheduling
value, physical), ``alpha_norm``, the normalized model of Eq. 8/9 ``A[nx,nx]``, ``B[nx,nu]``,
``C[ny,nx]``, ``D[ny,nu]`` with its offsets ``f[nx]``, ``g[ny]`` (product mode's bias group;
zero in paper mode), the Eq. 5 ranges ``x_range[nx,2]:<states>``, ``u_range[nu,2]:<inputs>``,
``o_range[no,2]:<outputs>`` (columns d_min, d_max), and the same model in physical units
``A_p``, ``B_p``, ``C_p``, ``D_p``, ``f_p[nx]``, ``g_p[ny]`` with x(k+1) = A_p x + B_p u + f_p
and y = C_p x + D_p u + g_p (y = [states, outputs]). Models with health information (product
mode) end with ``valid`` (1 or 0), ``health_bits`` (the reasons as bits, see
:data:`lpv_ident.identification.product_kernels.HEALTH_REASONS`), ``excitation`` and
``error_pct[ny]:<y names>`` (running a-priori error, percent). Version 1 messages (no f, g,
no health) still decode.
"""

from dataclasses import dataclass
import re
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

from lpv_ident.identification.lpv_model import LPVModel, ModelHealth, PhysicalLPVModel
from lpv_ident.identification.normalization import Normalizer
from lpv_ident.identification.product_kernels import HEALTH_REASONS
from lpv_ident.ros.cdr import read_multi_array_header
from lpv_ident.utils.validation import InputError
import numpy as np

FORMAT_VERSION = 2
#: Versions :func:`decode_model` reads (1: no offsets and no health sections).
READABLE_VERSIONS = (1, 2)
_LAYOUT_CACHE: Dict[tuple, List['Dimension']] = {}
_PARSE_CACHE: Dict[tuple, List['Section']] = {}
_LABEL = re.compile(r'^(?P<name>[A-Za-z_][A-Za-z0-9_]*)'
                    r'(?:\[(?P<rows>\d+)(?:,(?P<cols>\d+))?\])?'
                    r'(?::(?P<signals>[A-Za-z0-9_,]+))?$')


class Dimension(NamedTuple):
    """One ``MultiArrayDimension``: section label, number of values, offset in data."""

    label: str
    size: int
    stride: int


@dataclass(frozen=True)
class Section:
    """A parsed section: name, shape, signal names and the slice of data it covers."""

    name: str
    shape: Tuple[int, ...]
    signals: Tuple[str, ...]
    offset: int
    size: int


def _label(name: str, shape: Tuple[int, ...], signals: Sequence[str] = ()) -> str:
    text = name
    if shape:
        text += '[' + ','.join(str(n) for n in shape) + ']'
    if signals:
        text += ':' + ','.join(signals)
    return text


def _labels(model: LPVModel, scheduling: str) -> List[str]:
    """Section labels of ``model`` in message order."""
    nx, nu, no = len(model.state_names), len(model.input_names), len(model.output_names)
    ny = nx + no
    return ['version', 'k', 't_s', _label('alpha', (), [scheduling]), 'alpha_norm',
            _label('A', (nx, nx)), _label('B', (nx, nu)), _label('C', (ny, nx)),
            _label('D', (ny, nu)), _label('f', (nx,)), _label('g', (ny,)),
            _label('x_range', (nx, 2), model.state_names),
            _label('u_range', (nu, 2), model.input_names),
            _label('o_range', (no, 2), model.output_names),
            _label('A_p', (nx, nx)), _label('B_p', (nx, nu)), _label('C_p', (ny, nx)),
            _label('D_p', (ny, nu)), _label('f_p', (nx,)), _label('g_p', (ny,))] + (
                ['valid', 'health_bits', 'excitation', _label('error_pct', (ny,), model.y_names)]
                if model.health is not None else [])


def _values(model: LPVModel) -> list:
    """Section values of ``model`` in message order (scalars or arrays, physical last)."""
    nx, nu = len(model.state_names), len(model.input_names)
    norm = model.normalizer
    ranges = np.column_stack([norm.d_min, norm.d_max])
    phys = model.to_physical()
    f, g = model.offsets
    values = [float(FORMAT_VERSION), float(model.k), float(model.t_s), float(model.alpha),
              float(model.alpha_norm), model.A, model.B, model.C, model.D, f, g, ranges[:nx],
              ranges[nx:nx + nu], ranges[nx + nu:], phys.A, phys.B, phys.C, phys.D, phys.f,
              phys.g]
    health = model.health
    if health is not None:
        bits = sum(bit for bit, name in HEALTH_REASONS if name in health.reasons)
        values += [float(health.valid), float(bits), float(health.excitation), health.error_pct]
    return values


def model_sections(model: LPVModel) -> List[Tuple[str, np.ndarray]]:
    """Return the ``(label, values)`` pairs of ``model`` in message order."""
    labels = _labels(model, model.normalizer.names[_scheduling_index(model)])
    return [(label, np.atleast_1d(np.asarray(values, dtype=np.float64)))
            for label, values in zip(labels, _values(model))]


_SCHEDULING_CACHE: Dict[tuple, int] = {}


def _scheduling_index(model: LPVModel) -> int:
    """Index in the normalizer of the scheduling signal (named, or the one matching alpha_norm)."""
    norm = model.normalizer
    name = model.scheduling_name
    if name in norm.names:
        return norm.names.index(name)
    key = (norm.names, norm.d_min.tobytes(), norm.d_max.tobytes())
    if key not in _SCHEDULING_CACHE:
        values = (model.alpha - norm.center) / norm.half_span
        n_regressors = len(model.state_names) + len(model.input_names)
        candidates = [i for i, v in enumerate(values[:n_regressors])
                      if np.isclose(v, model.alpha_norm, rtol=1e-9, atol=1e-12)]
        _SCHEDULING_CACHE[key] = candidates[0] if candidates else 0
    return _SCHEDULING_CACHE[key]


def encode_model(model: LPVModel) -> Tuple[List[Dimension], np.ndarray]:
    """Return ``(layout, data)``: one :class:`Dimension` per section and the flat float64 data."""
    index = _scheduling_index(model)
    key = (model.state_names, model.input_names, model.output_names, index,
           model.health is not None)
    layout = _LAYOUT_CACHE.get(key)
    if layout is None:
        layout = []
        offset = 0
        for label, values in model_sections(model):
            layout.append(Dimension(label, values.size, offset))
            offset += values.size
        _LAYOUT_CACHE[key] = layout
    return list(layout), _data(model)


_RANGES_CACHE: List = [None, None]   # the last normalizer and its ranges, row-major
_HEALTH_BITS: Dict[Tuple[str, ...], float] = {}


def _data(model: LPVModel) -> np.ndarray:
    """Return the values of :func:`_values` as one flat float64 array (row-major)."""
    norm = model.normalizer
    if _RANGES_CACHE[0] is not norm:   # the identifier hands every model the same normalizer
        _RANGES_CACHE[:] = [norm, np.column_stack([norm.d_min, norm.d_max]).ravel()]
    phys = model.to_physical()
    f, g = model.offsets
    parts = [np.array((FORMAT_VERSION, model.k, model.t_s, model.alpha, model.alpha_norm),
                      dtype=np.float64), model.A.ravel(), model.B.ravel(), model.C.ravel(),
             model.D.ravel(), f, g, _RANGES_CACHE[1], phys.A.ravel(), phys.B.ravel(),
             phys.C.ravel(), phys.D.ravel(), phys.f, phys.g]
    health = model.health
    if health is not None:
        bits = _HEALTH_BITS.get(health.reasons)
        if bits is None:
            bits = _HEALTH_BITS[health.reasons] = float(
                sum(bit for bit, name in HEALTH_REASONS if name in health.reasons))
        parts += [np.array((health.valid, bits, health.excitation), dtype=np.float64),
                  health.error_pct]
    return np.concatenate(parts)


def parse_layout(dims) -> List[Section]:
    """Parse (with a cache) message dimensions into sections; see :func:`_parse_layout`."""
    key = tuple((str(d.label), int(d.size), int(d.stride)) for d in dims)
    sections = _PARSE_CACHE.get(key)
    if sections is None:
        sections = _parse_layout(dims)
        if len(_PARSE_CACHE) > 64:
            _PARSE_CACHE.clear()
        _PARSE_CACHE[key] = sections
    return sections


def _parse_layout(dims) -> List[Section]:
    """
    Parse message dimensions (objects with ``label``, ``size``, ``stride``) into sections.

    Raises :class:`InputError` when a label is malformed, a size disagrees with the shape in the
    label, or the sections do not tile the data contiguously from offset 0.
    """
    sections = []
    offset = 0
    for i, dim in enumerate(dims):
        match = _LABEL.match(str(dim.label))
        if match is None:
            raise InputError(f'layout.dim[{i}].label = {dim.label!r} is not name[rows,cols]:sigs')
        shape = tuple(int(match[g]) for g in ('rows', 'cols') if match[g] is not None)
        expected = int(np.prod(shape)) if shape else 1
        if int(dim.size) != expected:
            raise InputError(f'layout.dim[{i}] ({dim.label}) has size {dim.size}, its shape '
                             f'needs {expected}')
        if int(dim.stride) != offset:
            raise InputError(f'layout.dim[{i}] ({dim.label}) starts at {dim.stride}, '
                             f'expected offset {offset}')
        signals = tuple(match['signals'].split(',')) if match['signals'] else ()
        sections.append(Section(match['name'], shape, signals, offset, expected))
        offset += expected
    return sections


class _DecodePlan(NamedTuple):
    """What a layout tells once: the sections, their slices and the signal names."""

    sections: Dict[str, Section]
    total: int
    states: Tuple[str, ...]
    inputs: Tuple[str, ...]
    outputs: Tuple[str, ...]
    ranges: Optional[slice]   # x_range, u_range, o_range when they follow each other
    scheduling: str           # the signal named in the alpha label ('' when none)


_PLAN_CACHE: Dict[tuple, _DecodePlan] = {}
_NORMALIZER_CACHE: Dict[tuple, Normalizer] = {}
_REQUIRED = ('version', 'k', 't_s', 'alpha', 'alpha_norm', 'A', 'B', 'C', 'D', 'x_range',
             'u_range', 'o_range')
_HEALTH = ('valid', 'health_bits', 'excitation', 'error_pct')
#: The model in physical units, in PhysicalLPVModel's field order.
PHYSICAL_SECTIONS = ('A_p', 'B_p', 'C_p', 'D_p', 'f_p', 'g_p')


def _decode_plan(dims) -> _DecodePlan:
    """Parse and check a layout (cached per layout): sections present, shapes consistent."""
    key = tuple((str(d.label), int(d.size), int(d.stride)) for d in dims)
    plan = _PLAN_CACHE.get(key)
    if plan is not None:
        return plan
    sections = {s.name: s for s in _parse_layout(dims)}
    missing = [name for name in _REQUIRED if name not in sections]
    if missing:
        raise InputError(f'model message lacks sections {missing}')
    states = sections['x_range'].signals
    inputs = sections['u_range'].signals
    outputs = sections['o_range'].signals
    nx, nu, no = len(states), len(inputs), len(outputs)
    shapes = {'A': (nx, nx), 'B': (nx, nu), 'C': (nx + no, nx), 'D': (nx + no, nu),
              'x_range': (nx, 2), 'u_range': (nu, 2), 'o_range': (no, 2), 'f': (nx,),
              'g': (nx + no,), 'valid': (), 'health_bits': (), 'excitation': (),
              'error_pct': (nx + no,)}
    health = [name for name in _HEALTH if name in sections]
    if health and len(health) != len(_HEALTH):
        raise InputError(f'model message has only part of the health sections: {health}')
    if ('f' in sections) != ('g' in sections):
        raise InputError('model message has only one of the offset sections f, g')
    for name, shape in shapes.items():
        if name in sections and sections[name].shape != shape:
            raise InputError(f'model section {name} has shape {sections[name].shape}, the '
                             f'signal names need {shape}')
    x_range, u_range, o_range = (sections[n] for n in ('x_range', 'u_range', 'o_range'))
    consecutive = (u_range.offset == x_range.offset + x_range.size
                   and o_range.offset == u_range.offset + u_range.size)
    plan = _DecodePlan(sections, sum(sec.size for sec in sections.values()), states, inputs,
                       outputs, slice(x_range.offset, o_range.offset + o_range.size)
                       if consecutive else None,
                       sections['alpha'].signals[0] if sections['alpha'].signals else '')
    if len(_PLAN_CACHE) > 64:
        _PLAN_CACHE.clear()
    _PLAN_CACHE[key] = plan
    return plan


def _normalizer(names: Tuple[str, ...], ranges: np.ndarray) -> Normalizer:
    """Return the Normalizer of ``ranges`` (rows d_min, d_max), cached: they rarely change."""
    key = (names, ranges.tobytes())
    norm = _NORMALIZER_CACHE.get(key)
    if norm is None:
        norm = Normalizer(names, ranges[:, 0], ranges[:, 1])
        if len(_NORMALIZER_CACHE) > 64:
            _NORMALIZER_CACHE.clear()
        _NORMALIZER_CACHE[key] = norm
    return norm


def decode_model(msg, allow_non_finite: bool = False) -> LPVModel:
    """
    Rebuild the :class:`LPVModel` from a Float64MultiArray-like ``msg``.

    ``msg`` needs ``.layout.dim`` (label/size/stride) and ``.data``; ``layout.data_offset`` must
    be 0 when present. Non-finite values raise :class:`InputError` unless ``allow_non_finite``.
    The layout is parsed and checked once per distinct layout (cached).
    """
    layout = msg.layout
    if int(getattr(layout, 'data_offset', 0)) != 0:
        raise InputError(f'layout.data_offset must be 0, got {layout.data_offset}')
    return _model_from(_decode_plan(layout.dim), np.asarray(msg.data, dtype=np.float64),
                       allow_non_finite)


def _model_from(plan: _DecodePlan, data: np.ndarray, allow_non_finite: bool) -> LPVModel:
    """Check the values of one message against its layout's plan and build the model."""
    sections = plan.sections
    if data.ndim != 1 or data.size != plan.total:
        raise InputError(f'model data has {data.size} values, layout describes {plan.total}')
    if not allow_non_finite and not np.isfinite(data).all():
        bad = [s.name for s in sections.values()
               if not np.all(np.isfinite(data[s.offset:s.offset + s.size]))]
        raise InputError(f'model message has non-finite values in {bad}')

    def get(name):
        sec = sections[name]
        values = data[sec.offset:sec.offset + sec.size]
        return values.reshape(sec.shape) if sec.shape else float(values[0])

    version = get('version')
    if version not in READABLE_VERSIONS:
        raise InputError(f'model format version {version:g} is not one of {READABLE_VERSIONS}')
    k = get('k')
    if k != int(k) or k < 0:
        raise InputError(f'model sample index k must be a non-negative integer, got {k}')
    ranges = (data[plan.ranges].reshape(-1, 2) if plan.ranges is not None else
              np.concatenate([get('x_range'), get('u_range'), get('o_range')], axis=0))
    normalizer = _normalizer(plan.states + plan.inputs + plan.outputs, ranges)
    offsets = {'f': get('f').copy(), 'g': get('g').copy()} if 'f' in sections else {}
    health = None
    if 'valid' in sections:
        bits = int(get('health_bits'))
        reasons = tuple(name for bit, name in HEALTH_REASONS if bits & bit)
        valid = get('valid')
        if valid not in (0.0, 1.0) or bool(valid) != (not reasons):
            raise InputError(f'model health is inconsistent: valid = {valid:g} with reasons '
                             f'{list(reasons)}')
        health = ModelHealth(valid=bool(valid), reasons=reasons,
                             error_pct=get('error_pct').copy(), excitation=get('excitation'))
    # The physical sections are the identifier's to_physical() of the same values: kept, so
    # that a consumer does not convert again. Not when non-finite values were let through
    # (``allow_non_finite``): the consumer then sees the conversion of what it got.
    physical = (PhysicalLPVModel(*(get(name).copy() for name in PHYSICAL_SECTIONS))
                if not allow_non_finite and all(name in sections for name in PHYSICAL_SECTIONS)
                else None)
    return LPVModel(k=int(k), t_s=get('t_s'), alpha=get('alpha'), alpha_norm=get('alpha_norm'),
                    A=get('A').copy(), B=get('B').copy(), C=get('C').copy(), D=get('D').copy(),
                    state_names=plan.states, input_names=plan.inputs,
                    output_names=plan.outputs, normalizer=normalizer,
                    scheduling_name=plan.scheduling, health=health, physical=physical,
                    **offsets)


class SerializedModelDecoder:
    """
    Decode model messages straight from their serialized (CDR) bytes.

    For a subscription with ``raw=True``: converting the 18 layout dimensions of every message
    into Python objects costs more than the rest of the decoding. The layout part of the bytes
    is the same from one message to the next, so it is parsed (and checked) once and every
    further message with the same leading bytes costs a comparison and a ``frombuffer`` of the
    values. Little-endian plain CDR (what rmw_fastrtps sends) only; anything else, or a
    truncated or malformed payload, raises :class:`InputError`.
    """

    def __init__(self):
        self._prefix = b''
        self._plan: Optional[_DecodePlan] = None
        self._count = 0

    def decode(self, raw: bytes, allow_non_finite: bool = False) -> LPVModel:
        """Return the :class:`LPVModel` of one serialized std_msgs/Float64MultiArray."""
        raw = bytes(raw)
        if self._plan is None or not raw.startswith(self._prefix):
            dims, data_offset, data_start, count = read_multi_array_header(raw)
            if data_offset != 0:
                raise InputError(f'layout.data_offset must be 0, got {data_offset}')
            self._plan = None
            plan = _decode_plan(dims)
            self._prefix, self._plan, self._count = raw[:data_start], plan, count
        if len(raw) < len(self._prefix) + 8 * self._count:
            raise InputError('serialized model message is truncated')
        data = np.frombuffer(raw, dtype=np.float64, count=self._count, offset=len(self._prefix))
        return _model_from(self._plan, data, allow_non_finite)


def index_table(model: LPVModel) -> List[Tuple[str, int, int]]:
    """Return ``(label, offset, size)`` per section: the index table for C++ consumers."""
    layout, _ = encode_model(model)
    return [(dim.label, dim.stride, dim.size) for dim in layout]
