"""
The suite's messages as serialized bytes: plain little-endian CDR, written and read without rclpy.

rmw_fastrtps hands a ``raw=True`` subscription the message as CDR bytes (a 4-byte encapsulation
header ``00 01 00 00``, then the fields; every primitive aligned to its size, counted from the
end of that header) and ``Publisher.publish`` takes such bytes as they are. For the few message
types of the suite whose layout repeats from one message to the next (the same names, the same
sizes), the bytes are a fixed template with a few slots, so that writing one is a join of byte
strings and reading one is a comparison and a ``numpy.frombuffer``:

- :class:`JointStateWriter` / :class:`JointStateReader`: ``sensor_msgs/JointState`` (``sample``,
  ``prior_error``, ``forecast_error``): stamp, names, positions; velocity and effort empty.
- :class:`MultiArrayWriter`, :class:`MultiArrayReader`, :func:`read_multi_array_header`:
  ``std_msgs/Float64MultiArray`` (``model``): the layout once, then the values.
- :class:`TrajectoryWriter`: ``trajectory_msgs/JointTrajectory`` (``forecast``): stamp, joint
  names, one point per step ahead with its positions and ``time_from_start``.

Padding is written as zeros; rclpy's own serializer leaves whatever the buffer held there and may
append a few bytes, so readers never compare padding to decide what a message holds.
Malformed or truncated bytes raise :class:`CdrError`.
"""

import struct
from typing import List, NamedTuple, Sequence, Tuple

from lpv_ident.utils.validation import InputError
import numpy as np

#: Encapsulation header of little-endian plain CDR (what rmw_fastrtps sends).
ENCAPSULATION = b'\x00\x01\x00\x00'
_HEADER = 4
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_DOUBLE = np.dtype('<f8')


class CdrError(InputError):
    """Serialized bytes that are not the expected message (truncated, malformed, big endian)."""


class ArrayDimension(NamedTuple):
    """One ``std_msgs/MultiArrayDimension`` as read from the bytes."""

    label: str
    size: int
    stride: int


def stamp_bytes(stamp_ns: int) -> bytes:
    """Return a ``builtin_interfaces/Time`` of ``stamp_ns`` as its 8 CDR bytes."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _STAMP.pack(sec, nanosec)


def header_stamp_ns(raw: bytes) -> int:
    """Return the header stamp (ns) of a serialized message that starts with a std_msgs/Header."""
    if len(raw) < _HEADER + 8:
        raise CdrError('serialized message is truncated before its header stamp')
    sec, nanosec = _STAMP.unpack_from(raw, _HEADER)
    return sec * 1_000_000_000 + nanosec


class _Builder:
    """
    Append CDR fields to byte strings, aligning as the encapsulation requires.

    A template is written in pieces around slots: :meth:`take` returns the piece written so
    far and :meth:`skip` accounts a slot filled later, so that alignment keeps counting the
    offsets of the whole message.
    """

    def __init__(self, start: bytes = ENCAPSULATION):
        self.data = bytearray(start)
        self._taken = 0

    def offset(self) -> int:
        """Absolute offset of the next byte in the message."""
        return self._taken + len(self.data)

    def align(self, size: int) -> None:
        self.data += bytes(-(self.offset() - _HEADER) % size)

    def u32(self, value: int) -> None:
        self.align(4)
        self.data += _U32.pack(int(value))

    def time(self, total_ns: int) -> None:
        """Write a builtin_interfaces/Time or Duration (int32 sec, uint32 nanosec)."""
        self.align(4)
        self.data += stamp_bytes(total_ns)

    def string(self, text: str) -> None:
        encoded = text.encode('utf-8') + b'\x00'
        self.u32(len(encoded))
        self.data += encoded

    def strings(self, texts: Sequence[str]) -> None:
        self.u32(len(texts))
        for text in texts:
            self.string(text)

    def double_slot(self, count: int) -> None:
        """Write the length of a double sequence and align for its (not yet written) values."""
        self.u32(count)
        if count:
            self.align(8)

    def take(self) -> bytes:
        """Return the piece written since the last take."""
        out = bytes(self.data)
        self._taken += len(out)
        self.data = bytearray()
        return out

    def skip(self, size: int) -> None:
        """Account ``size`` bytes of a slot that the caller fills in."""
        self._taken += size


class JointStateWriter:
    """
    Serialize ``sensor_msgs/JointState`` messages with fixed ``names`` (empty frame_id).

    ``serialize(stamp_ns, positions)`` returns the bytes of the message with that stamp and
    one float64 position per name (velocity and effort empty).
    """

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        builder = _Builder(ENCAPSULATION + bytes(8))
        builder.string('')
        builder.strings(self.names)
        builder.double_slot(len(self.names))
        self._prefix = builder.take()[_HEADER + 8:]
        builder.skip(8 * len(self.names))
        builder.u32(0)   # velocity
        builder.u32(0)   # effort
        self._suffix = builder.take()

    def serialize(self, stamp_ns: int, positions) -> bytes:
        """Return the bytes of one message: ``positions`` as float64, one per name."""
        values = np.ascontiguousarray(positions, dtype=_DOUBLE)
        if values.shape != (len(self.names),):
            raise CdrError(f'JointState of {len(self.names)} names got {values.shape} positions')
        return b''.join((ENCAPSULATION, stamp_bytes(stamp_ns), self._prefix, values.tobytes(),
                         self._suffix))


class JointStateReader:
    """
    Read stamp, names and positions of serialized ``sensor_msgs/JointState`` messages.

    The bytes between the stamp and the positions (frame_id, names, the position count) are
    kept from the last message; a message that repeats them costs a comparison and a
    ``frombuffer``. Any other is parsed in full.
    """

    def __init__(self):
        self._key = b''
        self._names: Tuple[str, ...] = ()
        self._start = 0
        self._count = 0

    def read(self, raw: bytes) -> Tuple[Tuple[str, ...], np.ndarray, int]:
        """Return ``(names, positions, stamp_ns)``; positions is a read-only view of ``raw``."""
        stamp = header_stamp_ns(raw)
        end = self._start
        if not (self._key and raw[_HEADER + 8:end] == self._key):
            self._parse(raw)
        count, start = self._count, self._start
        if len(raw) < start + 8 * count:
            raise CdrError('serialized JointState is truncated in its positions')
        return self._names, np.frombuffer(raw, _DOUBLE, count, start), stamp

    def _parse(self, raw: bytes) -> None:
        if raw[:2] != ENCAPSULATION[:2]:
            raise CdrError(f'encapsulation {raw[:2].hex()} is not little-endian CDR (0001)')
        cursor = _Cursor(raw, _HEADER + 8)
        cursor.string()   # frame_id
        names = tuple(cursor.string() for _ in range(cursor.u32()))
        count = cursor.u32()
        if count:
            cursor.align(8)
        self._names, self._count, self._start = names, count, cursor.pos
        self._key = bytes(raw[_HEADER + 8:cursor.pos])


class _Cursor:
    """Read CDR fields from ``raw`` at ``pos``; any read past the end raises CdrError."""

    def __init__(self, raw: bytes, pos: int):
        self.raw = raw
        self.pos = pos

    def align(self, size: int) -> None:
        self.pos += -(self.pos - _HEADER) % size

    def u32(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.raw):
            raise CdrError('serialized message is truncated')
        value = _U32.unpack_from(self.raw, self.pos)[0]
        self.pos += 4
        return value

    def string(self) -> str:
        length = self.u32()
        end = self.pos + length
        if length < 1 or end > len(self.raw) or self.raw[end - 1] != 0:
            raise CdrError('serialized message has a malformed string')
        text = bytes(self.raw[self.pos:end - 1]).decode('utf-8', errors='replace')
        self.pos = end
        return text


class MultiArrayWriter:
    """Serialize ``std_msgs/Float64MultiArray`` messages of one fixed layout (data_offset 0)."""

    def __init__(self, dims: Sequence[Tuple[str, int, int]]):
        self.dims = tuple(ArrayDimension(str(label), int(size), int(stride))
                          for label, size, stride in dims)
        self.count = sum(dim.size for dim in self.dims)
        builder = _Builder()
        builder.u32(len(self.dims))
        for dim in self.dims:
            builder.string(dim.label)
            builder.u32(dim.size)
            builder.u32(dim.stride)
        builder.u32(0)   # data_offset
        builder.double_slot(self.count)
        self._prefix = builder.take()

    def serialize(self, data) -> bytes:
        """Return the bytes of one message holding ``data`` (float64, the layout's length)."""
        values = np.ascontiguousarray(data, dtype=_DOUBLE)
        if values.shape != (self.count,):
            raise CdrError(f'layout describes {self.count} values, got {values.shape}')
        return self._prefix + values.tobytes()


def read_multi_array_header(raw: bytes) -> Tuple[List[ArrayDimension], int, int, int]:
    """
    Parse a serialized ``std_msgs/Float64MultiArray`` up to its values.

    Return ``(dims, data_offset, data_start, count)``: the layout and where the ``count``
    float64 values begin in ``raw``.
    """
    if raw[:2] != ENCAPSULATION[:2]:
        raise CdrError(f'serialized model: encapsulation {raw[:2].hex()} is not little-endian '
                       'CDR (0001)')
    cursor = _Cursor(raw, _HEADER)
    dims = []
    for _ in range(cursor.u32()):
        label = cursor.string()
        dims.append(ArrayDimension(label, cursor.u32(), cursor.u32()))
    data_offset = cursor.u32()
    count = cursor.u32()
    if count:
        cursor.align(8)
    return dims, data_offset, cursor.pos, count


class MultiArrayReader:
    """
    Read the layout and values of serialized ``std_msgs/Float64MultiArray`` messages.

    Like :class:`JointStateReader`, the layout bytes of the last message are kept: a message
    that repeats them costs a comparison and a ``frombuffer``.
    """

    def __init__(self):
        self._key = b''
        self._dims: List[ArrayDimension] = []
        self._start = 0
        self._count = 0

    def read(self, raw: bytes) -> Tuple[List[ArrayDimension], np.ndarray]:
        """Return ``(dims, values)``; values is a read-only view of ``raw``."""
        if not (self._key and raw[:self._start] == self._key):
            dims, data_offset, start, count = read_multi_array_header(raw)
            if data_offset != 0:
                raise CdrError(f'layout.data_offset must be 0, got {data_offset}')
            self._dims, self._start, self._count = dims, start, count
            self._key = bytes(raw[:start])
        if len(raw) < self._start + 8 * self._count:
            raise CdrError('serialized Float64MultiArray is truncated in its data')
        return self._dims, np.frombuffer(raw, _DOUBLE, self._count, self._start)


class TrajectoryWriter:
    """
    Serialize ``trajectory_msgs/JointTrajectory`` messages of fixed joint names and points.

    One point per row of ``serialize``'s ``rows`` (positions only; velocities, accelerations and
    effort empty), with ``time_from_start`` of point j given once as ``durations_ns[j]``.
    """

    def __init__(self, joint_names: Sequence[str], durations_ns: Sequence[int]):
        self.joint_names = tuple(joint_names)
        self.n_points = len(durations_ns)
        width = len(self.joint_names)
        builder = _Builder(ENCAPSULATION + bytes(8))
        builder.string('')
        builder.strings(self.joint_names)
        builder.u32(self.n_points)
        pieces = []
        for duration in durations_ns:
            builder.double_slot(width)
            pieces.append(builder.take())
            builder.skip(8 * width)
            for _ in range(3):   # velocities, accelerations, effort
                builder.u32(0)
            builder.time(duration)
        pieces.append(builder.take())
        pieces[0] = pieces[0][_HEADER + 8:]
        self._pieces = pieces
        self._width = width

    def serialize(self, stamp_ns: int, rows) -> bytes:
        """Return the bytes of one trajectory: ``rows`` is (n_points, n_joints) float64."""
        values = np.ascontiguousarray(rows, dtype=_DOUBLE)
        if values.shape != (self.n_points, self._width):
            raise CdrError(f'trajectory of {self.n_points} points x {self._width} joints got '
                           f'{values.shape}')
        pieces = self._pieces
        parts = [ENCAPSULATION, stamp_bytes(stamp_ns)]
        for j in range(self.n_points):
            parts.append(pieces[j])
            parts.append(values[j].tobytes())
        parts.append(pieces[-1])
        return b''.join(parts)
