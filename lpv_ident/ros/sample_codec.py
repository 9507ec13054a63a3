"""
One engine sample <-> the named values of a sensor_msgs/JointState-like message.

A sample travels atomically: ``name`` lists the channels, ``position`` holds their values in the
same order, ``header.stamp`` holds the sample time. Besides the engine signals (units in their
names) two bookkeeping channels ride along: ``sample_index`` (the sample number k) and, optionally,
``stream_id`` (a number drawn once per simulator run, so that a restarted source is recognised).

This module is pure Python/numpy: it never imports rclpy, so the same decoding runs in the nodes,
in the offline bag replay and in tests. Bad messages raise :class:`SampleError`, a
:class:`~lpv_ident.utils.validation.InputError` carrying a short machine-readable ``reason``
that the identifier counts in its diagnostics. The order of samples is checked by
:mod:`lpv_ident.ros.sequence_guard`.
"""

from dataclasses import dataclass
import math
from typing import Dict, Mapping, Optional, Sequence, Tuple

from lpv_ident.utils.validation import InputError
import numpy as np

SAMPLE_INDEX = 'sample_index'
STREAM_ID = 'stream_id'
#: Engine channels the simulator publishes, in publication order (units in the names).
SIGNAL_NAMES = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps',
                'altitude_m', 'speed_mps', 'load_kw')
#: Largest integer a float64 carries exactly (sample indices travel as float64).
MAX_EXACT_INDEX = 2 ** 53


class SampleError(InputError):
    """A sample message is malformed; ``reason`` is a short key for counting."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class DecodedSample:
    """A validated sample: index ``k``, stamp in ns, channel values and optional stream id."""

    k: int
    stamp_ns: int
    values: Dict[str, float]
    stream_id: Optional[int] = None

    def vector(self, names: Sequence[str]) -> np.ndarray:
        """Return the values of ``names`` as a float64 vector, in that order."""
        return np.array([self.values[name] for name in names], dtype=np.float64)


def seconds_to_ns(t_s: float) -> int:
    """Return the time ``t_s`` in integer nanoseconds (rounded to the nearest)."""
    return int(round(float(t_s) * 1e9))


def ns_to_stamp(stamp_ns: int) -> Tuple[int, int]:
    """Split nanoseconds into the (sec, nanosec) pair of builtin_interfaces/Time."""
    if stamp_ns < 0:
        raise InputError(f'stamp_ns must be >= 0, got {stamp_ns}')
    return stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000


def stamp_to_ns(sec: int, nanosec: int) -> int:
    """Join a builtin_interfaces/Time (sec, nanosec) pair into nanoseconds."""
    return int(sec) * 1_000_000_000 + int(nanosec)


def encode_sample(k: int, values: Mapping[str, float],
                  stream_id: Optional[int] = None) -> Tuple[list, list]:
    """
    Return ``(names, positions)`` for sample ``k`` with channel ``values``.

    The channel order is that of ``values``; ``sample_index`` comes first and ``stream_id``
    second when given. Raises :class:`SampleError` for a value that is not finite.
    """
    if not 0 <= int(k) < MAX_EXACT_INDEX:
        raise SampleError('sample_index', f'sample_index must be in [0, 2**53), got {k}')
    names = [SAMPLE_INDEX]
    positions = [float(k)]
    if stream_id is not None:
        names.append(STREAM_ID)
        positions.append(float(stream_id))
    for name, value in values.items():
        number = float(value)
        if not math.isfinite(number):
            raise SampleError('non_finite', f'sample {k}: {name} must be finite, got {number}')
        names.append(name)
        positions.append(number)
    return names, positions


def decode_sample(names: Sequence[str], position: Sequence[float], stamp_ns: int,
                  required: Sequence[str]) -> DecodedSample:
    """
    Validate and decode a JointState-like sample.

    ``names``/``position`` are the message's ``name`` and ``position`` fields; ``required`` are the
    channels the consumer needs (all must be present, finite). Channels not required are kept
    as given (they may be NaN: nobody uses them). Raises :class:`SampleError` with reason
    ``length``, ``names``, ``sample_index`` or ``non_finite``.
    """
    names = list(names)
    values = np.asarray(position, dtype=np.float64)
    if values.ndim != 1 or len(names) != values.shape[0]:
        raise SampleError('length', f'sample has {len(names)} names but {values.size} positions')
    if len(set(names)) != len(names):
        duplicated = sorted({n for n in names if names.count(n) > 1})
        raise SampleError('names', f'sample names repeated: {duplicated}')
    missing = [n for n in (SAMPLE_INDEX, *required) if n not in names]
    if missing:
        raise SampleError('names', f'sample lacks {missing}; it has {names}')
    by_name = dict(zip(names, values.tolist()))
    index = by_name.pop(SAMPLE_INDEX)
    if not (math.isfinite(index) and index == int(index) and 0 <= index < MAX_EXACT_INDEX):
        raise SampleError('sample_index',
                          f'sample_index must be an integer in [0, 2**53), got {index}')
    bad = [n for n in required if not math.isfinite(by_name[n])]
    if bad:
        raise SampleError('non_finite', f'sample {int(index)}: non-finite {bad}')
    stream_id = None
    if STREAM_ID in by_name:
        stream = by_name.pop(STREAM_ID)
        if not (math.isfinite(stream) and stream == int(stream)):
            raise SampleError('stream_id', f'stream_id must be an integer, got {stream}')
        stream_id = int(stream)
    return DecodedSample(k=int(index), stamp_ns=int(stamp_ns), values=by_name,
                         stream_id=stream_id)
