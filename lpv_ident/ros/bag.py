"""
Write and read real rosbag2 bags (mcap by default, sqlite3 optional, metadata version 9).

Built on the ``rosbags`` library, without rclpy: the recorder node hands over messages exactly as
they were received (serialized CDR bytes), and this module stores them untouched, so nothing is
re-encoded. Message definitions and type hashes come from the ROS 2 Jazzy type store of
``rosbags``; a type hash reported by the ROS graph can be given instead.

A writer killed mid-bag (kill -9, power loss) must not take the bag with it: every
``flush_period_s`` (and on :meth:`BagWriter.flush`) the messages written so far reach the disk
as a complete unit, a closed mcap chunk or a committed sqlite3 transaction, fsynced.
:mod:`lpv_ident.ros.bag_recovery` rebuilds a complete bag and its ``metadata.yaml`` from them.
Reading a damaged or incomplete bag raises :class:`BagError` with one line saying so.
"""

import os
from pathlib import Path
import sqlite3
import time
from typing import Dict, Iterable, Iterator, NamedTuple, Optional, Sequence

from lpv_ident.utils.validation import InputError
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import get_typestore, Stores

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
SUFFIXES = {'mcap': '.mcap', 'sqlite3': '.db3'}
METADATA_VERSION = 9
#: Longest time a written message waits before it is made durable (s).
FLUSH_PERIOD_S = 0.5
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagError(InputError):
    """A bag is missing, damaged or incomplete; the message names it and says what to do."""


class BagMessage(NamedTuple):
    """One stored message: topic, type name, receive time (ns) and the serialized CDR bytes."""

    topic: str
    msgtype: str
    timestamp_ns: int
    rawdata: bytes


def _duration(total_ns: int) -> QosTime:
    sec, nsec = divmod(int(total_ns), 1_000_000_000)
    return QosTime(sec=sec, nsec=nsec)


def make_qos(history: int, depth: int, reliability: int, durability: int,
             deadline_ns: int = 0, lifespan_ns: int = 0, liveliness: int = 1,
             liveliness_lease_ns: int = 0, avoid_ros_namespace_conventions: bool = False) -> Qos:
    """
    Return a rosbags ``Qos`` from rmw policy numbers (the values of rclpy's QoS enums).

    rclpy's ``HistoryPolicy``, ``ReliabilityPolicy``, ``DurabilityPolicy`` and
    ``LivelinessPolicy`` use the rmw numbering, which rosbags mirrors, so ``policy.value`` maps
    one to one. Durations are given in nanoseconds.
    """
    return Qos(history=QosHistory(int(history)), depth=int(depth),
               reliability=QosReliability(int(reliability)),
               durability=QosDurability(int(durability)),
               deadline=_duration(deadline_ns), lifespan=_duration(lifespan_ns),
               liveliness=QosLiveliness(int(liveliness)),
               liveliness_lease_duration=_duration(liveliness_lease_ns),
               avoid_ros_namespace_conventions=bool(avoid_ros_namespace_conventions))


def known_type(msgtype: str) -> bool:
    """Return whether ``msgtype`` is a ROS 2 Jazzy type this module can store."""
    return msgtype in _TYPESTORE.types


def type_hash(msgtype: str) -> str:
    """Return the RIHS01 type hash of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``)."""
    return _TYPESTORE.hash_rihs01(msgtype)


def deserialize(rawdata: bytes, msgtype: str) -> object:
    """
    Decode CDR bytes into a rosbags message object (same field names as the ROS message).

    Bytes that are no ``msgtype`` raise ValueError.
    """
    try:
        return _TYPESTORE.deserialize_cdr(rawdata, msgtype)
    except SerdeError as exc:
        raise ValueError(str(exc)) from None


def serialize(message: object, msgtype: str) -> bytes:
    """Encode a rosbags message object into CDR bytes."""
    return bytes(_TYPESTORE.serialize_cdr(message, msgtype))


def message_class(msgtype: str):
    """Return the rosbags class of ``msgtype``, to build messages without rclpy."""
    return _TYPESTORE.types[msgtype]


class BagWriter:
    """
    A rosbag2 bag being written; use as a context manager or call :meth:`close`.

    ``close`` writes the index and ``metadata.yaml``: a bag is complete only after it. Until
    then, what was written more than ``flush_period_s`` ago is on disk in complete units
    (module docstring); :meth:`flush_due` is meant for a timer, so that this holds while no
    message arrives too.
    """

    def __init__(self, path, storage: str = 'mcap', flush_period_s: float = FLUSH_PERIOD_S):
        if storage not in STORAGES:
            raise InputError(f'storage = {storage!r} is not one of {sorted(STORAGES)}')
        if not flush_period_s > 0:
            raise InputError(f'flush_period_s must be > 0, got {flush_period_s!r}')
        self.path = Path(path)
        self.storage = storage
        self.flush_period_s = float(flush_period_s)
        self._writer = Writer(self.path, version=METADATA_VERSION,
                              storage_plugin=STORAGES[storage])
        self._writer.open()
        self._connections: Dict[str, object] = {}
        self.counts: Dict[str, int] = {}
        self.n_flushes = 0
        self._unflushed_since: Optional[float] = None

    @property
    def topics(self) -> Sequence[str]:
        """Return the topics added so far."""
        return tuple(self._connections)

    def add_topic(self, topic: str, msgtype: str, qos_profiles: Iterable[Qos] = (),
                  rihs01: Optional[str] = None, msgdef: Optional[str] = None) -> None:
        """
        Register ``topic`` of type ``msgtype`` with the publishers' offered QoS profiles.

        The message definition comes from the type store unless ``msgdef`` (and ``rihs01``)
        are given, as when a bag is rebuilt from its own records.
        """
        if topic in self._connections:
            raise InputError(f'topic {topic!r} is already in bag {self.path}')
        if msgdef is None:
            if not known_type(msgtype):
                raise InputError(f'msgtype {msgtype!r} is not a known ROS 2 Jazzy type')
            msgdef, _ = _TYPESTORE.generate_msgdef(msgtype, ros_version=2)
        if not rihs01:
            if not known_type(msgtype):
                raise InputError(f'msgtype {msgtype!r}: no type hash given nor known')
            rihs01 = type_hash(msgtype)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01,
            offered_qos_profiles=list(qos_profiles))
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, rawdata: bytes) -> None:
        """Store the serialized message ``rawdata`` received at ``timestamp_ns``."""
        connection = self._connections.get(topic)
        if connection is None:
            raise InputError(f'topic {topic!r} was not added to bag {self.path}')
        self._writer.write(connection, int(timestamp_ns), rawdata)
        self.counts[topic] += 1
        if self._unflushed_since is None:
            self._unflushed_since = time.monotonic()
        else:
            self.flush_due()

    def flush_due(self) -> bool:
        """Flush when the oldest unflushed message is ``flush_period_s`` old; say if it did."""
        since = self._unflushed_since
        if since is None or time.monotonic() - since < self.flush_period_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Make every message written so far durable: a closed chunk or a commit, fsynced."""
        storage = None if self._writer is None else self._writer.storage
        if storage is None or self._unflushed_since is None:
            return
        # rosbags (pinned) keeps these storage internals: the mcap writer's pending chunk and
        # output file, the sqlite3 writer's connection.
        if self.storage == 'mcap':
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        else:
            storage.conn.commit()
        self._unflushed_since = None
        self.n_flushes += 1

    def close(self) -> None:
        """Finish the bag (index and metadata.yaml); further calls do nothing."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


def _damaged(path, exc: Exception) -> BagError:
    hint = '' if not Path(path).is_dir() or (Path(path) / 'metadata.yaml').is_file() else (
        ' (no metadata.yaml: the recorder did not finish it; '
        f'`recover_bag {path}` rebuilds it from what is on disk)')
    reason = ' '.join(str(exc).split())   # one line, whatever the library wrote
    return BagError(f'bag {path} cannot be read: {type(exc).__name__}: {reason}{hint}')


def read_messages(path, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
    """
    Yield the messages of the bag at ``path`` in storage (time) order, optionally filtered.

    Raises :class:`BagError` for a missing, damaged or incomplete bag.
    """
    wanted = None if topics is None else set(topics)
    try:
        with Reader(Path(path)) as reader:
            connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if not connections:
                return
            for connection, timestamp, rawdata in reader.messages(connections=connections):
                yield BagMessage(connection.topic, connection.msgtype, timestamp, bytes(rawdata))
    except (ReaderError, WriterError, OSError, KeyError, ValueError, EOFError, TypeError,
            IndexError, sqlite3.Error) as exc:
        raise _damaged(path, exc) from exc


def bag_topics(path) -> Dict[str, str]:
    """Return ``{topic: msgtype}`` of the bag at ``path``; :class:`BagError` if damaged."""
    try:
        with Reader(Path(path)) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    except (ReaderError, WriterError, OSError, KeyError, ValueError, EOFError, TypeError,
            IndexError, sqlite3.Error) as exc:
        raise _damaged(path, exc) from exc
