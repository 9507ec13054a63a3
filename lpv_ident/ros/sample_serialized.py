"""
Engine samples straight from and to their serialized ``sensor_msgs/JointState`` bytes.

For ``raw=True`` subscriptions and raw publishing (:mod:`lpv_ident.ros.cdr`): converting a
JointState to a Python message and its names to a dict costs more than the identification step.
The channel names repeat from one sample to the next, so what follows from them (which
positions hold ``sample_index``, ``stream_id`` and the signals a consumer needs, and whether
they are valid at all) is worked out once per distinct name list:

- :class:`SerializedSampleDecoder` returns :class:`IndexedSample`, a
  :class:`~lpv_ident.ros.sample_codec.DecodedSample` whose ``vector`` reads the positions by a
  cached index. A sample that fails any check is handed to
  :func:`~lpv_ident.ros.sample_codec.decode_sample`, so a rejection carries exactly the reason
  and message the message path gives; bytes that are no JointState are rejected with reason
  ``malformed``.
- :class:`SerializedSampleEncoder` writes the samples of one source (fixed channel names).

Pure numpy, no rclpy, like :mod:`lpv_ident.ros.sample_codec`.
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Sequence, Tuple

from lpv_ident.ros.cdr import CdrError, JointStateReader, JointStateWriter
from lpv_ident.ros.sample_codec import (decode_sample, DecodedSample, MAX_EXACT_INDEX,
                                        SAMPLE_INDEX, SampleError, STREAM_ID)
import numpy as np


class _Layout:
    """What one list of channel names tells about every sample that carries it."""

    def __init__(self, names: Tuple[str, ...], required: Tuple[str, ...]):
        self.names = names
        self.position = {name: i for i, name in enumerate(names)}
        self.usable = (len(set(names)) == len(names)
                       and all(n in self.position for n in (SAMPLE_INDEX, *required)))
        self.index = self.position.get(SAMPLE_INDEX, -1)
        self.stream = self.position.get(STREAM_ID, -1)
        self.required = np.array([self.position.get(n, 0) for n in required], dtype=np.intp)
        keep = [i for i, n in enumerate(names) if n not in (SAMPLE_INDEX, STREAM_ID)]
        self.value_names = tuple(names[i] for i in keep)
        self.values = np.array(keep, dtype=np.intp)
        self._vectors: Dict[Tuple[str, ...], np.ndarray] = {}

    def vector_index(self, names: Sequence[str]) -> np.ndarray:
        """Positions of ``names`` (cached); an unknown name raises KeyError like a dict does."""
        key = tuple(names)
        index = self._vectors.get(key)
        if index is None:
            hidden = [name for name in key if name in (SAMPLE_INDEX, STREAM_ID)]
            if hidden:   # bookkeeping channels are not values of a decoded sample
                raise KeyError(hidden[0])
            index = np.array([self.position[name] for name in key], dtype=np.intp)
            self._vectors[key] = index
        return index


@dataclass(frozen=True, eq=False)
class IndexedSample(DecodedSample):
    """A decoded sample that keeps its positions, so that ``vector`` is one indexing."""

    positions: Optional[np.ndarray] = None
    layout: Optional[_Layout] = None

    def vector(self, names: Sequence[str]) -> np.ndarray:
        """Return the values of ``names`` as a float64 vector, in that order."""
        return self.positions[self.layout.vector_index(names)]


class SerializedSampleDecoder:
    """Decode and validate serialized sample messages for consumers that need ``required``."""

    def __init__(self):
        self._reader = JointStateReader()
        self._layouts: Dict[Tuple[Tuple[str, ...], Tuple[str, ...]], _Layout] = {}

    def decode(self, raw: bytes, required: Sequence[str] = ()) -> IndexedSample:
        """Return the sample of one serialized JointState; raise SampleError when invalid."""
        try:
            names, positions, stamp_ns = self._reader.read(raw)
        except CdrError as exc:
            raise SampleError('malformed', f'sample message: {exc}') from exc
        key = (names, tuple(required))
        layout = self._layouts.get(key)
        if layout is None:
            if len(self._layouts) > 64:
                self._layouts.clear()
            layout = self._layouts[key] = _Layout(*key)
        usable = layout.usable and positions.size == len(names)
        index = float(positions[layout.index]) if usable else math.nan
        stream = float(positions[layout.stream]) if usable and layout.stream >= 0 else 0.0
        if not (math.isfinite(index) and index == int(index) and 0 <= index < MAX_EXACT_INDEX
                and np.isfinite(positions[layout.required]).all()
                and math.isfinite(stream) and stream == int(stream)):
            decode_sample(names, positions, stamp_ns, required)   # raises the precise error
            raise AssertionError('decode_sample accepted a sample the fast checks refused')
        values = dict(zip(layout.value_names, positions[layout.values].tolist()))
        return IndexedSample(k=int(index), stamp_ns=stamp_ns, values=values,
                             stream_id=int(stream) if layout.stream >= 0 else None,
                             positions=positions, layout=layout)


class SerializedSampleEncoder:
    """
    Serialize the samples of one source: ``sample_index``, ``stream_id`` (when given), signals.

    The channel order is that of ``signal_names``, as :func:`~lpv_ident.ros.sample_codec.\
encode_sample` writes it; values must be finite (SampleError ``non_finite`` otherwise).
    """

    def __init__(self, signal_names: Sequence[str], stream_id: Optional[int] = None):
        self.signal_names = tuple(signal_names)
        self.stream_id = stream_id
        names = (SAMPLE_INDEX,) + ((STREAM_ID,) if stream_id is not None else ())
        self._head = [0.0] + ([float(stream_id)] if stream_id is not None else [])
        self._writer = JointStateWriter(names + self.signal_names)
        self._buffer = np.empty(len(names) + len(self.signal_names))
        self._first = len(names)

    @property
    def names(self) -> Tuple[str, ...]:
        """Channel names of every message, in order."""
        return self._writer.names

    def encode(self, k: int, stamp_ns: int, values) -> bytes:
        """Return the bytes of sample ``k`` at ``stamp_ns`` with the signal ``values``."""
        if not 0 <= int(k) < MAX_EXACT_INDEX:
            raise SampleError('sample_index', f'sample_index must be in [0, 2**53), got {k}')
        buffer = self._buffer
        buffer[:self._first] = self._head
        buffer[0] = float(k)
        buffer[self._first:] = values
        if not np.isfinite(buffer).all():
            bad = [n for n, v in zip(self.signal_names, buffer[self._first:])
                   if not math.isfinite(v)]
            raise SampleError('non_finite', f'sample {k}: {bad} must be finite')
        return self._writer.serialize(stamp_ns, buffer)
