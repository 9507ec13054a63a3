"""
Rebuild a complete rosbag2 bag from what a killed recorder left on disk (``recover_bag``).

A recorder killed with -9 leaves its storage file without an index (mcap: no summary and
footer; sqlite3: the open transaction rolled back) and no ``metadata.yaml``. This module
salvages every complete unit the writer made durable (:mod:`lpv_ident.ros.bag`): for mcap the
chunks whose records are whole, read record by record up to the first truncated or malformed
one; for sqlite3 the committed rows. It writes them, with their topics, types, message
definitions and offered QoS, into a fresh bag (rosbags: index, summary, metadata version 9) and
puts that in place of the damaged file, which is kept beside it as ``<file>.damaged``.

Command line::

    python -m lpv_ident.ros.bag_recovery BAG      # exit 0: complete (or already was), 2: not
"""

import argparse
from dataclasses import dataclass, field
import io
import mmap
import os
from pathlib import Path
import shutil
import sqlite3
import struct
import sys
from typing import Dict, Iterator, List, NamedTuple, Optional, Tuple
import zlib

from lpv_ident.ros import bag
from lpv_ident.utils.validation import InputError
from rosbags.rosbag2.metadata import parse_qos

MCAP_MAGIC = b'\x89MCAP0\r\n'
DAMAGED_SUFFIX = '.damaged'
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06


class RecoveryError(InputError):
    """Nothing readable could be rebuilt; the message says why."""


class Topic(NamedTuple):
    """A recorded topic as its storage describes it."""

    name: str
    msgtype: str
    msgdef: Optional[str]
    rihs01: Optional[str]
    qos_yaml: str


@dataclass
class Salvage:
    """
    What one storage file still holds: topics, a message count, what had to be dropped.

    :meth:`messages` reads the kept messages again, one unit at a time, so that a large bag
    is never held in memory whole.
    """

    source: Path
    storage: str
    topics: Dict[int, Topic] = field(default_factory=dict)
    n_messages: int = 0
    units_kept: int = 0
    bytes_dropped: int = 0
    problem: str = ''
    kept: List[Tuple[int, int]] = field(default_factory=list)

    def messages(self) -> Iterator[Tuple[int, int, bytes]]:
        """Yield (topic id, timestamp ns, serialized bytes) of every kept message."""
        if self.storage == 'sqlite3':
            yield from _sqlite3_messages(self.source)
            return
        with open(self.source, 'rb') as stream, mmap.mmap(stream.fileno(), 0,
                                                          access=mmap.ACCESS_READ) as data:
            for start, end in self.kept:
                for opcode, body, _ in _records(data, start, end):
                    if opcode == _OP_MESSAGE:
                        yield _message(body)
                    elif opcode == _OP_CHUNK:
                        records = _chunk_records(body)
                        for inner, inner_body, _ in _records(records, 0, len(records)):
                            if inner == _OP_MESSAGE:
                                yield _message(inner_body)


@dataclass
class RecoveryReport:
    """Outcome of :func:`recover`: messages per topic, and what the damaged files lost."""

    path: Path
    storage: str
    already_complete: bool = False
    counts: Dict[str, int] = field(default_factory=dict)
    units_kept: int = 0
    bytes_dropped: int = 0
    problems: List[str] = field(default_factory=list)

    def line(self) -> str:
        """One line summary."""
        total = sum(self.counts.values())
        if self.already_complete:
            return f'bag {self.path} is complete ({total} messages); nothing to recover'
        lost = f'; dropped {self.bytes_dropped} bytes of incomplete data' if (
            self.bytes_dropped) else ''
        return (f'recovered bag {self.path} ({self.storage}): {total} messages in '
                f'{self.units_kept} complete units {self.counts}{lost}')


# ------------------------------------------------------------------------------ mcap reading
def _string(body: io.BytesIO) -> str:
    (size,) = struct.unpack('<I', _exact(body, 4))
    return _exact(body, size).decode('utf-8')


def _exact(body: io.BytesIO, size: int) -> bytes:
    data = body.read(size)
    if len(data) != size:
        raise ValueError('record shorter than its fields')
    return data


def _records(data: bytes, start: int, end: int) -> Iterator[Tuple[int, bytes, int]]:
    """Yield (opcode, body, end offset) of whole records in ``data[start:end]``; stop at a cut."""
    offset = start
    while offset + 9 <= end:
        opcode = data[offset]
        (length,) = struct.unpack_from('<Q', data, offset + 1)
        body_end = offset + 9 + length
        if body_end > end:
            return
        yield opcode, data[offset + 9:body_end], body_end
        offset = body_end


def _decompress(compression: str, payload: bytes, size: int) -> bytes:
    if compression == '':
        return payload
    if compression == 'zstd':
        try:
            from compression import zstd
        except ImportError:   # Python < 3.14: the backport rosbags depends on
            from backports import zstd
        return zstd.decompress(payload)
    if compression == 'lz4':
        from lz4.frame import decompress
        return decompress(payload)
    raise ValueError(f'unknown chunk compression {compression!r}')


def _chunk_records(body: bytes) -> bytes:
    """Return the uncompressed records of a chunk record's body, checked against its CRC."""
    stream = io.BytesIO(body)
    _, _, size, crc = struct.unpack('<QQQI', _exact(stream, 28))
    compression = _string(stream)
    (compressed_size,) = struct.unpack('<Q', _exact(stream, 8))
    raw = _decompress(compression, _exact(stream, compressed_size), size)
    if len(raw) != size or (crc and zlib.crc32(raw) != crc):
        raise ValueError('chunk content does not match its size or checksum')
    return raw


def _message(body: bytes) -> Tuple[int, int, bytes]:
    channel_id, _, log_time, _ = struct.unpack_from('<HIQQ', body, 0)
    return channel_id, log_time, bytes(body[22:])


def _take(opcode: int, body: bytes, schemas: Dict[int, Tuple[str, str]],
          topics: Dict[int, Topic]) -> int:
    """Account one schema, channel or message record; return 1 for a message, else 0."""
    stream = io.BytesIO(body)
    if opcode == _OP_SCHEMA:
        (schema_id,) = struct.unpack('<H', _exact(stream, 2))
        name, _ = _string(stream), _string(stream)
        (size,) = struct.unpack('<I', _exact(stream, 4))
        schemas[schema_id] = (name, _exact(stream, size).decode('utf-8'))
    elif opcode == _OP_CHANNEL:
        channel_id, schema_id = struct.unpack('<HH', _exact(stream, 4))
        topic, _ = _string(stream), _string(stream)
        (size,) = struct.unpack('<I', _exact(stream, 4))
        meta = io.BytesIO(_exact(stream, size))
        qos = ''
        while meta.tell() < size:
            key, value = _string(meta), _string(meta)
            if key == 'offered_qos_profiles':
                qos = value
        msgtype, msgdef = schemas.get(schema_id, (None, None))
        if msgtype is None:
            raise ValueError(f'channel {topic!r} refers to an unknown schema {schema_id}')
        topics[channel_id] = Topic(topic, msgtype, msgdef, None, qos)
    elif opcode == _OP_MESSAGE:
        if len(body) < 22:
            raise ValueError('message record shorter than its header')
        (channel_id,) = struct.unpack_from('<H', body, 0)
        if channel_id not in topics:
            raise ValueError(f'message on an unknown channel {channel_id}')
        return 1
    return 0


def salvage_mcap(path: Path) -> Salvage:
    """Find every whole chunk (and top-level record) of an mcap file, however it ends."""
    out = Salvage(source=path, storage='mcap')
    size = path.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        out.problem, out.bytes_dropped = f'{path.name}: too short for an mcap file', size
        return out
    schemas: Dict[int, Tuple[str, str]] = {}
    good_end = len(MCAP_MAGIC)
    with open(path, 'rb') as stream, mmap.mmap(stream.fileno(), 0,
                                               access=mmap.ACCESS_READ) as data:
        if data[:len(MCAP_MAGIC)] != MCAP_MAGIC:
            out.problem, out.bytes_dropped = f'{path.name}: not an mcap file', size
            return out
        try:
            for opcode, body, end in _records(data, len(MCAP_MAGIC), size):
                if opcode == _OP_CHUNK:
                    raw = _chunk_records(body)
                    # A chunk counts whole or not at all.
                    topics, staged_schemas, count = dict(out.topics), dict(schemas), 0
                    for inner, inner_body, _ in _records(raw, 0, len(raw)):
                        count += _take(inner, inner_body, staged_schemas, topics)
                    out.topics, schemas = topics, staged_schemas
                    out.n_messages += count
                    out.units_kept += 1
                    out.kept.append((good_end, end))
                elif opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                    out.n_messages += _take(opcode, body, schemas, out.topics)
                    out.kept.append((good_end, end))
                good_end = end
        except (ValueError, struct.error, zlib.error, UnicodeDecodeError) as exc:
            out.problem = f'{path.name}: stopped at byte {good_end}: {exc}'
        complete = data[size - len(MCAP_MAGIC):] == MCAP_MAGIC
    out.bytes_dropped = 0 if complete and not out.problem else size - good_end
    return out


# ------------------------------------------------------------------------------ sqlite3 reading
def _connect(path: Path) -> sqlite3.Connection:
    return sqlite3.connect(f'file:{path}?mode=rw', uri=True)


def _sqlite3_messages(path: Path) -> Iterator[Tuple[int, int, bytes]]:
    connection = _connect(path)
    try:
        yield from connection.execute('SELECT topic_id, timestamp, data FROM messages '
                                      'ORDER BY id')
    finally:
        connection.close()


def salvage_sqlite3(path: Path) -> Salvage:
    """Find the committed rows of a rosbag2 sqlite3 file (a hot journal is rolled back)."""
    out = Salvage(source=path, storage='sqlite3')
    try:
        connection = _connect(path)
        try:
            definitions = {row[0]: row[1] for row in connection.execute(
                'SELECT topic_type, encoded_message_definition FROM message_definitions')}
            for topic_id, name, msgtype, qos, rihs01 in connection.execute(
                    'SELECT id, name, type, offered_qos_profiles, type_description_hash '
                    'FROM topics'):
                out.topics[topic_id] = Topic(name, msgtype, definitions.get(msgtype), rihs01,
                                             qos)
            (out.n_messages,) = connection.execute('SELECT COUNT(*) FROM messages').fetchone()
        finally:
            connection.close()
    except sqlite3.Error as exc:
        out.problem = f'{path.name}: {exc}'
    out.units_kept = 1 if out.n_messages else 0
    return out


# ------------------------------------------------------------------------------ rebuilding
def _storage_files(path: Path) -> Tuple[str, List[Path]]:
    """Return the storage kind and the files to salvage from (damaged copies included)."""
    for storage, suffix in bag.SUFFIXES.items():
        files = sorted(path.glob(f'*{suffix}'))
        if not files:
            files = sorted(path.glob(f'*{suffix}{DAMAGED_SUFFIX}'))
        if files:
            return storage, files
    raise RecoveryError(f'{path}: no .mcap or .db3 file to recover from')


def _is_complete(path: Path) -> Optional[Dict[str, int]]:
    """Return the message counts if the bag reads completely as it is, else None."""
    if not (path / 'metadata.yaml').is_file():
        return None
    counts: Dict[str, int] = {}
    try:
        for message in bag.read_messages(path):
            counts[message.topic] = counts.get(message.topic, 0) + 1
    except bag.BagError:
        return None
    return counts


def _write(target: Path, storage: str, salvages: List[Salvage]) -> Dict[str, int]:
    """Write every salvaged topic and message into a new bag at ``target``."""
    with bag.BagWriter(target, storage=storage) as writer:
        for salvage in salvages:
            for topic in salvage.topics.values():
                if topic.name not in writer.topics:
                    writer.add_topic(topic.name, topic.msgtype, parse_qos(topic.qos_yaml),
                                     rihs01=topic.rihs01, msgdef=topic.msgdef)
        for salvage in salvages:
            for channel_id, timestamp, rawdata in salvage.messages():
                writer.write(salvage.topics[channel_id].name, timestamp, rawdata)
        return dict(writer.counts)


def recover(path) -> RecoveryReport:
    """
    Make the bag at ``path`` complete again, in place; return what was kept and dropped.

    A bag that already reads completely is left untouched. Raises :class:`RecoveryError` when
    no storage file holds anything readable.
    """
    path = Path(path)
    if not path.is_dir():
        raise RecoveryError(f'{path}: not a bag directory')
    storage, files = _storage_files(path)
    report = RecoveryReport(path=path, storage=storage)
    counts = _is_complete(path)
    if counts is not None:
        report.already_complete, report.counts = True, counts
        return report
    salvage = salvage_mcap if storage == 'mcap' else salvage_sqlite3
    salvages = [salvage(f) for f in files]
    report.problems = [s.problem for s in salvages if s.problem]
    report.units_kept = sum(s.units_kept for s in salvages)
    report.bytes_dropped = sum(s.bytes_dropped for s in salvages)
    if not any(s.topics for s in salvages):
        raise RecoveryError(f'{path}: nothing readable in {[f.name for f in files]}: '
                            f'{"; ".join(report.problems) or "no topics recorded"}')
    work = path.parent / f'.{path.name}.recovering'
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        try:
            report.counts = _write(work / path.name, storage, salvages)
        except (InputError, OSError, ValueError) as exc:
            raise RecoveryError(f'{path}: cannot rebuild the bag: {exc}') from exc
        # The damaged files step aside (kept), the rebuilt ones move in, metadata.yaml last.
        for damaged in files:
            if not damaged.name.endswith(DAMAGED_SUFFIX):
                os.replace(damaged, damaged.with_name(damaged.name + DAMAGED_SUFFIX))
        for leftover in path.glob('*-journal'):
            leftover.unlink()
        rebuilt = work / path.name
        for item in sorted(rebuilt.iterdir(), key=lambda p: p.name == 'metadata.yaml'):
            os.replace(item, path / item.name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return report


def main(argv=None) -> int:
    """Command line: recover each bag given; one line per bag; exit 2 if any is lost."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('bags', nargs='+', help='rosbag2 bag directories')
    args = parser.parse_args(argv)
    status = 0
    for path in args.bags:
        try:
            report = recover(path)
        except RecoveryError as exc:
            print(f'recover_bag: {exc}', file=sys.stderr)
            status = 2
            continue
        print(report.line())
        for problem in report.problems:
            print(f'  {problem}')
    return status


if __name__ == '__main__':
    sys.exit(main())
