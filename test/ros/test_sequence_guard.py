"""Tests for lpv_ident.ros.sequence_guard: order, bounded jumps, resync, one stream at a time."""

from lpv_ident.ros.sample_codec import DecodedSample
from lpv_ident.ros.sequence_guard import GuardSettings, SequenceGuard
from lpv_ident.utils.validation import InputError
import pytest

PERIOD_NS = 20_000_000


def _sample(k, stamp_ns=None, stream_id=None):
    stamp = k * PERIOD_NS if stamp_ns is None else stamp_ns
    return DecodedSample(k=k, stamp_ns=stamp, values={}, stream_id=stream_id)


def feed(guard, samples):
    """Admit and commit every sample; return (accepted ks, rejected (k, reason), held ks)."""
    accepted, rejected, held = [], [], []
    for sample in samples:
        admission = guard.admit(sample)
        for admitted in admission.accepted:
            guard.commit(admitted)
            accepted.append(admitted.k)
        rejected += [(s.k, reason) for s, reason, _ in admission.rejected]
        if admission.held:
            held.append(sample.k)
    return accepted, rejected, held


@pytest.mark.parametrize('second, reason', [
    (_sample(3, 60_000_000), 'duplicate'),
    (_sample(2, 70_000_000), 'out_of_order'),
])
def test_replays_are_rejected_at_once(second, reason):
    guard = SequenceGuard()
    feed(guard, [_sample(3, stream_id=1)])
    second = DecodedSample(k=second.k, stamp_ns=second.stamp_ns, values={}, stream_id=1)
    admission = guard.admit(second)
    assert [r for _, r, _ in admission.rejected] == [reason] and not admission.held
    assert (guard.last_k, guard.last_stamp_ns) == (3, 60_000_000)


@pytest.mark.parametrize('stray, reason', [
    (_sample(4, 50_000_000), 'stamp_order'),
    (_sample(4, 60_000_000), 'stamp_order'),
    (_sample(3 + 10**9), 'index_jump'),
    (_sample(4, 60_000_000 + 10**15), 'stamp_jump'),
    (_sample(4, stream_id=99), 'other_stream'),
])
def test_one_stray_sample_is_held_then_rejected_and_moves_nothing(stray, reason):
    guard = SequenceGuard()
    feed(guard, [_sample(k) for k in range(4)])
    admission = guard.admit(stray)
    assert admission.held and admission.reason == reason and not admission.accepted
    accepted, rejected, held = feed(guard, [_sample(k) for k in range(4, 8)])
    assert accepted == [4, 5, 6, 7] and rejected == [(stray.k, reason)] and held == []


def test_a_source_that_jumped_and_keeps_going_is_resynchronized_without_loss():
    guard = SequenceGuard(GuardSettings(resync_samples=4))
    feed(guard, [_sample(k) for k in range(10)])
    jumped = [_sample(k) for k in range(10**9, 10**9 + 6)]
    first = guard.admit(jumped[0])
    assert first.held and not first.new_stream
    accepted, rejected, held = feed(guard, jumped[1:])
    # The 4th consistent sample moves the lock: all four are released, in order.
    assert held == [10**9 + 1, 10**9 + 2]
    assert accepted == [10**9 + i for i in range(6)] and rejected == []
    assert guard.n_resyncs == 1 and guard.n_stream_switches == 0
    assert guard.last_k == 10**9 + 5


def test_interleaved_streams_never_take_the_lock():
    guard = SequenceGuard()
    mixed = []
    for k in range(50):
        mixed += [_sample(k, stream_id=7), _sample(1000 + k, stream_id=8)]
    accepted, rejected, held = feed(guard, mixed)
    assert accepted == list(range(50))
    assert {reason for _, reason in rejected} == {'other_stream'}
    assert len(rejected) == 49 and held == list(range(1000, 1050))   # the last still held
    assert guard.stream_id == 7 and guard.n_stream_switches == 0


def test_a_restarted_source_takes_over_after_resync_samples_with_nothing_lost():
    guard = SequenceGuard(GuardSettings(resync_samples=5))
    feed(guard, [_sample(k, stream_id=11) for k in range(20)])
    accepted, rejected, held = feed(guard, [_sample(k, stream_id=12) for k in range(8)])
    assert held == [0, 1, 2, 3] and accepted == list(range(8)) and rejected == []
    assert guard.stream_id == 12 and guard.n_stream_switches == 1


def test_a_source_without_stream_id_that_restarts_lower_resynchronizes():
    guard = SequenceGuard(GuardSettings(resync_samples=3))
    feed(guard, [_sample(k, stamp_ns=10**9 + k) for k in range(100, 110)])
    accepted, rejected, held = feed(guard, [_sample(k, stamp_ns=2 * 10**9 + k)
                                            for k in range(5)])
    assert accepted == list(range(5)) and held == [0, 1] and guard.n_resyncs == 1


def test_the_lock_survives_state_and_bad_settings_are_refused():
    guard = SequenceGuard()
    feed(guard, [_sample(k, stream_id=3) for k in range(5)])
    copy = SequenceGuard()
    copy.restore(guard.state())
    assert copy.state() == guard.state() == {'locked': True, 'stream_id': 3, 'last_k': 4,
                                             'last_stamp_ns': 4 * PERIOD_NS}
    with pytest.raises(InputError, match='last_k'):
        copy.restore({'locked': True, 'stream_id': 3, 'last_k': 4.5, 'last_stamp_ns': 1})
    with pytest.raises(InputError, match='resync_samples'):
        GuardSettings(resync_samples=0)


def test_samples_lost_upstream_are_counted_once_and_refused_ones_not_at_all():
    guard = SequenceGuard(GuardSettings(max_index_jump=100, resync_samples=3))
    feed(guard, [_sample(k) for k in range(10)])
    # 10..14 never come; 15 comes with a stamp going back (held, then rejected), 16.. go on.
    feed(guard, [_sample(15, stamp_ns=0)] + [_sample(k) for k in range(16, 20)])
    assert guard.samples_missing == 5 and guard.largest_gap == 5
    # A jump of 1000 the source keeps: the 979 indices between 20 and 1000 (minus one stray
    # that came and was rejected) are lost upstream; the released chain loses nothing.
    feed(guard, [_sample(500, stamp_ns=1)] + [_sample(k) for k in range(1000, 1005)])
    assert guard.n_resyncs == 1
    assert guard.samples_missing == 5 + (1000 - 19 - 1) - 1
    # A switch to another stream counts no gap across the streams.
    feed(guard, [_sample(k, stream_id=4) for k in range(5)])
    assert guard.n_stream_switches == 1 and guard.samples_missing == 5 + 979
