"""
The table of hostile samples: each kind, how to build it, and the reason it must be refused.

Every kind is built as the sample that would come after sample ``AFTER`` of a stream with id
``STREAM``, each sample ``PERIOD_NS`` after the one before. The first 35 kinds were refused
before the sequence guard resynchronized (the regression table of issue #11: malformed names,
lengths, indices, stream ids, non-finite and out-of-range values, repeats and replays); the
last 5 are the stray samples that used to be accepted and jam the identifier or mix streams.
"""

import math
from typing import Callable, Dict, List, NamedTuple, Tuple

from lpv_ident.ros.sample_codec import encode_sample
from sample_rows import ROW_NAMES

AFTER = 29
STREAM = 6
PERIOD_NS = 20_000_000


class Raw(NamedTuple):
    """A sample message's fields: names, positions, stamp in ns."""

    names: List[str]
    positions: List[float]
    stamp_ns: int


class Kind(NamedTuple):
    """One hostile kind: how to build it from the good next row, and the expected reason."""

    build: Callable[[Tuple[float, ...]], Raw]
    reason: str
    new: bool = False


def raw(k: int, row, stream_id=STREAM, stamp_ns=None) -> Raw:
    """Return the fields of sample k with the values of ``row``."""
    names, positions = encode_sample(k, dict(zip(ROW_NAMES, row)), stream_id=stream_id)
    return Raw(names, positions, k * PERIOD_NS if stamp_ns is None else stamp_ns)


def _next(row) -> Raw:
    return raw(AFTER + 1, row)


def _value(name: str, value: float):
    def build(row):
        sample = _next(row)
        positions = list(sample.positions)
        positions[sample.names.index(name)] = value
        return sample._replace(positions=positions)
    return build


def _fields(change):
    def build(row):
        sample = _next(row)
        names, positions = list(sample.names), list(sample.positions)
        change(names, positions)
        return Raw(names, positions, sample.stamp_ns)
    return build


def _rename(old: str, new: str):
    return _fields(lambda n, p: n.__setitem__(n.index(old), new))


def _drop(name: str):
    def change(names, positions):
        i = names.index(name)
        del names[i]
        del positions[i]
    return _fields(change)


def _duplicate(name: str):
    def change(names, positions):
        i = names.index(name)
        names.append(name)
        positions.append(positions[i])
    return _fields(change)


def _index(k: int, stamp_ns=None):
    return lambda row: raw(k, row, stamp_ns=stamp_ns)


def _stamp(stamp_ns: int):
    return lambda row: raw(AFTER + 1, row, stamp_ns=stamp_ns)


KINDS: Dict[str, Kind] = {
    # Decoding: non-finite required values.
    'NaN ng_pct': Kind(_value('ng_pct', math.nan), 'non_finite'),
    'NaN np_pct': Kind(_value('np_pct', math.nan), 'non_finite'),
    '+inf p3_kpa': Kind(_value('p3_kpa', math.inf), 'non_finite'),
    'NaN t44_k': Kind(_value('t44_k', math.nan), 'non_finite'),
    '-inf wf_kgps': Kind(_value('wf_kgps', -math.inf), 'non_finite'),
    # Decoding: the sample index.
    'NaN sample_index': Kind(_value('sample_index', math.nan), 'sample_index'),
    'inf sample_index': Kind(_value('sample_index', math.inf), 'sample_index'),
    'negative sample_index': Kind(_value('sample_index', -1.0), 'sample_index'),
    'fractional sample_index': Kind(_value('sample_index', 30.5), 'sample_index'),
    'sample_index 2**53': Kind(_value('sample_index', 2.0 ** 53), 'sample_index'),
    # Decoding: the stream id.
    'NaN stream_id': Kind(_value('stream_id', math.nan), 'stream_id'),
    'fractional stream_id': Kind(_value('stream_id', 6.5), 'stream_id'),
    'inf stream_id': Kind(_value('stream_id', math.inf), 'stream_id'),
    # Decoding: names and lengths.
    'one name too many': Kind(_fields(lambda n, p: n.append('extra')), 'length'),
    'one position too many': Kind(_fields(lambda n, p: p.append(1.0)), 'length'),
    'empty message': Kind(_fields(lambda n, p: (n.clear(), p.clear())), 'names'),
    'ng_pct missing': Kind(_drop('ng_pct'), 'names'),
    'sample_index missing': Kind(_drop('sample_index'), 'names'),
    'channel renamed': Kind(_rename('p3_kpa', 'p3'), 'names'),
    'channel name in capitals': Kind(_rename('ng_pct', 'NG_PCT'), 'names'),
    'channel repeated': Kind(_duplicate('t44_k'), 'names'),
    'sample_index repeated': Kind(_duplicate('sample_index'), 'names'),
    # Sequence: repeats and replays.
    'same index again': Kind(_index(AFTER), 'duplicate'),
    'older index': Kind(_index(12), 'out_of_order'),
    'index 0 replayed': Kind(_index(0), 'out_of_order'),
    'same stamp': Kind(_stamp(AFTER * PERIOD_NS), 'stamp_order'),
    'earlier stamp': Kind(_stamp((AFTER - 3) * PERIOD_NS), 'stamp_order'),
    'stamp 0': Kind(_stamp(0), 'stamp_order'),
    # Core: beyond the configured ranges (Eq. 5, range_margin).
    'ng_pct 300 %': Kind(_value('ng_pct', 300.0), 'out_of_range'),
    'ng_pct -50 %': Kind(_value('ng_pct', -50.0), 'out_of_range'),
    'negative fuel flow': Kind(_value('wf_kgps', -1.0), 'out_of_range'),
    'p3_kpa 1e300': Kind(_value('p3_kpa', 1e300), 'out_of_range'),
    't44_k -1e308': Kind(_value('t44_k', -1e308), 'out_of_range'),
    'all values zero': Kind(_fields(lambda n, p: p.__setitem__(
        slice(2, None), [0.0] * (len(p) - 2))), 'out_of_range'),
    'subnormal ng_pct': Kind(_value('ng_pct', 5e-324), 'out_of_range'),
    # Stray samples that used to be accepted: they jammed the identifier or mixed streams.
    'index 10**9 ahead': Kind(_index(AFTER + 10**9), 'index_jump', new=True),
    'stamp 10**6 s ahead': Kind(_stamp(AFTER * PERIOD_NS + 10**15), 'stamp_jump', new=True),
    'largest stamp': Kind(_stamp((2**31 - 1) * 10**9), 'stamp_jump', new=True),
    'another stream_id': Kind(lambda row: raw(AFTER + 1, row, stream_id=STREAM + 1),
                              'other_stream', new=True),
    'no stream_id': Kind(lambda row: raw(AFTER + 1, row, stream_id=None), 'other_stream',
                         new=True),
}
