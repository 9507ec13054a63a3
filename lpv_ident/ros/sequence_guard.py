"""
Order, bounds and one source per stream for decoded samples: :class:`SequenceGuard`.

The guard locks onto one sequence: the stream (``stream_id``) of the first sample, and in it
the latest accepted (index, stamp). A sample continues the sequence when its index and stamp
both increase by at most ``max_index_jump`` samples and ``max_stamp_jump_ns``; it is then
accepted. Otherwise:

- an index at or before the latest one is rejected at once (``duplicate``, ``out_of_order``:
  replays and repeats; a source without a stream id that restarts from a lower index is held
  like a jump instead, so that it can resynchronize);
- any other sample (reasons ``index_jump``, ``stamp_jump``, ``stamp_order`` within the stream,
  ``other_stream`` for a sample of another stream) is held as a candidate. Candidates that
  continue each other (same stream, bounded steps) form a chain; once the chain is
  ``resync_samples`` long with no accepted sample in between, the guard moves its lock onto it
  and releases the whole chain, in order, as a new stream (the identifier re-primes: no
  training pair across the switch). An accepted sample discards the chain: its samples are
  rejected with their reasons.

So one stray sample (an index 10^9 ahead, a stamp 10^6 s ahead, a second publisher's sample)
never moves the lock and costs nothing but itself; a restarted source (new stream id, or the
same stream after a long gap) takes over after ``resync_samples`` samples, none of them lost;
and two sources interleaved never take the lock from each other: the one that held it first
keeps it and every sample of the other is rejected as ``other_stream``.

The guard also counts the samples lost upstream: ``samples_missing`` adds up the indices of
the locked stream that never arrived (a gap of n indices minus the samples in it that came and
were refused), across resynchronizations within the stream, never across a switch of stream.
"""

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Set, Tuple

from lpv_ident.ros.sample_codec import DecodedSample
from lpv_ident.utils.validation import as_int, InputError

#: Most indices remembered as seen but not committed (a flood of strays stops being tracked).
MAX_SEEN = 10_000
#: Reasons a sample can be rejected for by the guard.
GUARD_REASONS = ('duplicate', 'out_of_order', 'stamp_order', 'index_jump', 'stamp_jump',
                 'other_stream')


@dataclass(frozen=True)
class GuardSettings:
    """Largest step one sample may take, and the chain length that moves the lock."""

    max_index_jump: int = 1000
    max_stamp_jump_ns: int = 10_000_000_000
    resync_samples: int = 5

    def __post_init__(self):
        """Validate: every bound a positive integer."""
        for name in ('max_index_jump', 'max_stamp_jump_ns', 'resync_samples'):
            as_int(name, getattr(self, name), 1)


@dataclass
class Admission:
    """
    What the guard made of one sample.

    ``accepted`` lists the samples to process now, in order (one normally; the released
    chain when the lock moved); ``new_stream`` says the first of them starts a new stream.
    ``rejected`` lists (sample, reason, detail) of samples refused now (this one, or a chain
    discarded by it). ``held`` is True when this sample waits in the candidate chain, with
    ``reason`` and ``detail`` saying why; ``switched_stream`` when the lock moved to another
    stream id (not just resynchronized within one).
    """

    accepted: List[DecodedSample] = field(default_factory=list)
    new_stream: bool = False
    rejected: List[Tuple[DecodedSample, str, str]] = field(default_factory=list)
    held: bool = False
    reason: str = ''
    detail: str = ''
    switched_stream: bool = False


class SequenceGuard:
    """Accept samples of one sequence in order; hold, then resynchronize or reject the rest."""

    def __init__(self, settings: Optional[GuardSettings] = None):
        self.settings = settings or GuardSettings()
        self.stream_id: Optional[int] = None
        self.last_k: Optional[int] = None
        self.last_stamp_ns: Optional[int] = None
        self.locked = False
        self._chain: List[Tuple[DecodedSample, str, str]] = []
        self.n_resyncs = 0
        self.n_stream_switches = 0
        self.last_resync = ''
        self.samples_missing = 0
        self.largest_gap = 0
        self._seen: Set[int] = set()
        self._resumed_after: Optional[int] = None

    @property
    def n_held(self) -> int:
        """Return how many samples wait in the candidate chain."""
        return len(self._chain)

    def _steps_ok(self, k0: int, stamp0: int, sample: DecodedSample) -> Optional[str]:
        """Return why ``sample`` does not continue (k0, stamp0), or None."""
        limits = self.settings
        if sample.stamp_ns <= stamp0:
            return 'stamp_order'
        if sample.k - k0 > limits.max_index_jump:
            return 'index_jump'
        if sample.stamp_ns - stamp0 > limits.max_stamp_jump_ns:
            return 'stamp_jump'
        return None

    def _discard_chain(self, admission: Admission) -> None:
        admission.rejected.extend(self._chain)
        self._chain = []

    def refused(self, sample: DecodedSample) -> None:
        """
        Note that ``sample`` came but was not used: its index is not lost upstream.

        The guard notes this itself for what it rejects or holds; a caller that drops an
        accepted sample (the core refusing its values) says so here.
        """
        if (sample.stream_id == self.stream_id and self.last_k is not None
                and sample.k > self.last_k and len(self._seen) < MAX_SEEN):
            self._seen.add(sample.k)

    def admit(self, sample: DecodedSample) -> Admission:
        """Decide on ``sample``; call :meth:`commit` for each accepted sample that was used."""
        last_k = self.last_k
        if (not self._chain and last_k is not None and sample.stream_id == self.stream_id
                and 0 < sample.k - last_k <= self.settings.max_index_jump
                and 0 < sample.stamp_ns - self.last_stamp_ns
                <= self.settings.max_stamp_jump_ns):
            return Admission(accepted=[sample])   # the usual case: the next sample
        admission = self._admit(sample)
        if not admission.accepted or sample is not admission.accepted[-1]:
            self.refused(sample)
        return admission

    def _admit(self, sample: DecodedSample) -> Admission:
        admission = Admission()
        if not self.locked:
            self.locked, self.stream_id = True, sample.stream_id
            admission.accepted.append(sample)
            return admission
        if sample.stream_id != self.stream_id:
            return self._hold(sample, 'other_stream',
                              f'sample {sample.k} of stream {sample.stream_id} while locked '
                              f'to stream {self.stream_id}', admission)
        if self.last_k is None:   # a released chain whose samples were all refused later
            self._discard_chain(admission)
            admission.accepted.append(sample)
            admission.new_stream = True
            return admission
        if sample.k == self.last_k:
            admission.rejected.append((sample, 'duplicate', f'sample {sample.k} received twice'))
            return admission
        detail = (f'sample {sample.k} at {sample.stamp_ns} ns after sample {self.last_k} at '
                  f'{self.last_stamp_ns} ns')
        if sample.k < self.last_k:
            if sample.stream_id is not None:
                admission.rejected.append((sample, 'out_of_order', detail))
                return admission
            return self._hold(sample, 'out_of_order', detail, admission)
        reason = self._steps_ok(self.last_k, self.last_stamp_ns, sample)
        if reason is not None:
            return self._hold(sample, reason, detail, admission)
        self._discard_chain(admission)
        admission.accepted.append(sample)
        return admission

    def _hold(self, sample: DecodedSample, reason: str, detail: str,
              admission: Admission) -> Admission:
        chain = self._chain
        if chain:
            head = chain[-1][0]
            if head.stream_id != sample.stream_id or not head.k < sample.k or (
                    self._steps_ok(head.k, head.stamp_ns, sample) is not None):
                self._discard_chain(admission)
        self._chain.append((sample, reason, detail))
        if len(self._chain) < self.settings.resync_samples:
            admission.held, admission.reason = True, reason
            admission.detail = (f'{detail}; held ({len(self._chain)} of '
                                f'{self.settings.resync_samples} needed to resynchronize)')
            return admission
        # The chain is long enough: move the lock onto it and release it whole.
        released = [s for s, _, _ in self._chain]
        self._chain = []
        switched = released[0].stream_id != self.stream_id
        self.n_stream_switches += int(switched)
        self.n_resyncs += int(not switched)
        self.last_resync = (f'{"stream " + str(self.stream_id) if switched else "k"} '
                            f'{self.last_k} -> stream {released[0].stream_id} k '
                            f'{released[0].k} ({reason})')
        # Within the stream the indices skipped count as lost upstream; across streams not.
        self._resumed_after = None if switched else self.last_k
        if switched:
            self._seen = set()
        self.stream_id, self.last_k, self.last_stamp_ns = released[0].stream_id, None, None
        admission.accepted.extend(released)
        admission.new_stream = True
        admission.switched_stream = switched
        return admission

    def commit(self, sample: DecodedSample) -> None:
        """Record ``sample`` (of the locked stream) as the latest accepted one."""
        base = self.last_k if self.last_k is not None else self._resumed_after
        if base is not None and sample.stream_id == self.stream_id and sample.k > base + 1:
            came = sum(1 for k in self._seen if base < k < sample.k)
            gap = sample.k - base - 1 - came
            self.samples_missing += gap
            self.largest_gap = max(self.largest_gap, gap)
        if self._seen:
            self._seen = {k for k in self._seen if k > sample.k}
        self._resumed_after = None
        self.locked = True
        self.stream_id = sample.stream_id
        self.last_k = sample.k
        self.last_stamp_ns = sample.stamp_ns

    def state(self) -> Dict[str, Optional[int]]:
        """Return the lock as plain data (the candidate chain is not kept)."""
        return {'locked': self.locked, 'stream_id': self.stream_id, 'last_k': self.last_k,
                'last_stamp_ns': self.last_stamp_ns}

    def restore(self, state: dict) -> None:
        """Take back a lock returned by :meth:`state`; raise InputError if malformed."""
        def integer(name, value):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                raise InputError(f'{name} must be an integer or null, got {value!r}')
            return value
        locked = state.get('locked')
        if not isinstance(locked, bool):
            raise InputError(f'locked must be true or false, got {locked!r}')
        last_k = integer('last_k', state.get('last_k'))
        stamp = integer('last_stamp_ns', state.get('last_stamp_ns'))
        if (last_k is None) != (stamp is None) or (last_k is not None and last_k < 0):
            raise InputError(f'last_k {last_k!r} and last_stamp_ns {stamp!r} are inconsistent')
        self.locked, self.stream_id = locked, integer('stream_id', state.get('stream_id'))
        self.last_k, self.last_stamp_ns = last_k, stamp
        self._chain = []
        self._seen = set()
