"""
Write and read real rosbag2 bags (mcap by default, sqlite3 optional, metadata version 9).

Built on the ``rosbags`` library, without rclpy: the recorder node hands over messages exactly as
they were received (serialized CDR bytes), and this module stores them untouched, so nothing is
re-encoded. Message definitions and type hashes come from the ROS 2 Jazzy type store of
``rosbags``; a type hash reported by the ROS graph can be given instead.
"""

from pathlib import Path
from typing import Dict, Iterable, Iterator, NamedTuple, Optional, Sequence

from lpv_ident.utils.validation import InputError
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
METADATA_VERSION = 9
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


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


def type_hash(msgtype: str) -> str:
    """Return the RIHS01 type hash of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``)."""
    return _TYPESTORE.hash_rihs01(msgtype)


def deserialize(rawdata: bytes, msgtype: str) -> object:
    """Decode CDR bytes into a rosbags message object (same field names as the ROS message)."""
    return _TYPESTORE.deserialize_cdr(rawdata, msgtype)


def serialize(message: object, msgtype: str) -> bytes:
    """Encode a rosbags message object into CDR bytes."""
    return bytes(_TYPESTORE.serialize_cdr(message, msgtype))


def message_class(msgtype: str):
    """Return the rosbags class of ``msgtype``, to build messages without rclpy."""
    return _TYPESTORE.types[msgtype]


class BagWriter:
    """
    A rosbag2 bag being written; use as a context manager or call :meth:`close`.

    ``close`` writes the index and ``metadata.yaml``: a bag is complete only after it.
    """

    def __init__(self, path, storage: str = 'mcap'):
        if storage not in STORAGES:
            raise InputError(f'storage = {storage!r} is not one of {sorted(STORAGES)}')
        self.path = Path(path)
        self.storage = storage
        self._writer = Writer(self.path, version=METADATA_VERSION,
                              storage_plugin=STORAGES[storage])
        self._writer.open()
        self._connections: Dict[str, object] = {}
        self.counts: Dict[str, int] = {}

    @property
    def topics(self) -> Sequence[str]:
        """Return the topics added so far."""
        return tuple(self._connections)

    def add_topic(self, topic: str, msgtype: str, qos_profiles: Iterable[Qos] = (),
                  rihs01: Optional[str] = None) -> None:
        """Register ``topic`` of type ``msgtype`` with the publishers' offered QoS profiles."""
        if topic in self._connections:
            raise InputError(f'topic {topic!r} is already in bag {self.path}')
        if msgtype not in _TYPESTORE.types:
            raise InputError(f'msgtype {msgtype!r} is not a known ROS 2 Jazzy type')
        msgdef, _ = _TYPESTORE.generate_msgdef(msgtype, ros_version=2)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01 or type_hash(msgtype),
            offered_qos_profiles=list(qos_profiles))
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, rawdata: bytes) -> None:
        """Store the serialized message ``rawdata`` received at ``timestamp_ns``."""
        connection = self._connections.get(topic)
        if connection is None:
            raise InputError(f'topic {topic!r} was not added to bag {self.path}')
        self._writer.write(connection, int(timestamp_ns), rawdata)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the bag (index and metadata.yaml); further calls do nothing."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


def read_messages(path, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
    """Yield the messages of the bag at ``path`` in storage (time) order, optionally filtered."""
    wanted = None if topics is None else set(topics)
    with Reader(Path(path)) as reader:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not connections:
            return
        for connection, timestamp, rawdata in reader.messages(connections=connections):
            yield BagMessage(connection.topic, connection.msgtype, timestamp, bytes(rawdata))


def bag_topics(path) -> Dict[str, str]:
    """Return ``{topic: msgtype}`` of the bag at ``path``."""
    with Reader(Path(path)) as reader:
        return {c.topic: c.msgtype for c in reader.connections}
