"""
Fault injection, items 2 and 6: stray samples cannot jam the identifier nor mix streams.

One stray sample is rejected and changes nothing, a source that really jumped is
resynchronized, and a second source interleaved on the topic is rejected.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import model_codec
from lpv_ident.ros.qos import SAMPLE_PUB_QOS
from node_suite import offline_run, sample_message, Suite
import numpy as np
import pytest
from ros_helpers import engine_like_rows
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros


def levels_of(s, node):
    """Return the (level, message) of every diagnostics status of ``node`` so far."""
    return [(a.status[0].level, a.status[0].message) for a in s.diagnostics
            if a.status[0].name.endswith(node)]


def wait_for(s, node, expected, what):
    def counted():
        diag = s.diagnostics_of(node)
        return diag is not None and all(diag.get(k) == v for k, v in expected.items())
    s.probe.spin_until(counted, what=what)
    return s.diagnostics_of(node)


def test_stray_jumps_are_rejected_and_a_jumped_source_is_resynchronized(tmp_path):
    s = Suite(tmp_path)
    try:
        s.wait_ready(2)
        rows = engine_like_rows(140, seed=23)
        good = [sample_message(k, row, stream_id=3) for k, row in enumerate(rows[:100])]
        jam_index = sample_message(49 + 10**9, rows[50], stream_id=3)
        jam_stamp = sample_message(50, rows[50], stream_id=3, stamp_ns=49 * 20_000_000 + 10**15)
        s.publish(good[:50] + [jam_index, jam_stamp] + good[50:])
        models_ref, errors_ref = offline_run(rows[:100])
        s.probe.spin_until(lambda: len(s.models) == 100, what='a model for every good sample')
        s.probe.spin_until(lambda: len(s.errors) == len(errors_ref), what='every forecast error')
        for msg in s.models:
            model = model_codec.decode_model(msg)
            np.testing.assert_array_equal(model.A, models_ref[model.k].A)
        assert sorted(int(e.position[0]) for e in s.errors) == sorted(errors_ref)
        diag = wait_for(s, 'identifier', {'rejected.index_jump': '1', 'rejected.stamp_jump': '1',
                                          'last_k': '99'}, 'the two jumps counted')
        assert diag['resyncs'] == '0' and diag['samples_missing'] == '0'
        predictor = wait_for(s, 'predictor', {'loss.samples_rejected.index_jump': '1',
                                              'loss.samples_rejected.stamp_jump': '1'},
                             'the predictor rejecting them too')
        assert predictor['stream_resets'] == '0'
        s.probe.spin_until(lambda: any(level == DiagnosticStatus.WARN and 'sequence' in text
                                       for level, text in levels_of(s, 'identifier')),
                           what='a WARN status about the sequence')
        # Now the source itself jumps by 10**6 and keeps going: after resync_samples (5) the
        # identifier takes the new sequence, and none of its samples is lost.
        jumped = [sample_message(10**6 + i, row, stream_id=3, stamp_ns=(100 + i) * 20_000_000)
                  for i, row in enumerate(rows[100:140])]
        s.publish(jumped)
        s.probe.spin_until(lambda: model_codec.decode_model(s.models[-1]).k == 10**6 + 39,
                           what='models of the resynchronized source')
        ks = [model_codec.decode_model(m).k for m in s.models[100:]]
        assert ks == [10**6 + i for i in range(40)]
        diag = wait_for(s, 'identifier', {'resyncs': '1', 'last_k': str(10**6 + 39)},
                        'one resync')
        assert diag['samples_missing'] == str(10**6 - 100)   # the indices the source skipped
        assert 'k 99 -> stream 3 k 1000000' in diag['last_resync']
    finally:
        s.close()


def trained_pairs(rows) -> int:
    """Return how many training pairs the core makes of ``rows`` alone, offline."""
    ident = MLOSELM(IdentifierConfig())
    for k, row in enumerate(rows):
        ident.step(k, row[:2], row[2:3], row[3:], t_s=k * 0.02)
    return ident.n_trained


def test_two_interleaved_sources_cannot_take_the_lock_from_each_other(tmp_path):
    s = Suite(tmp_path)
    try:
        intruder = s.probe.node.create_publisher(JointState, 'sample', SAMPLE_PUB_QOS)
        s.wait_ready(2)
        s.probe.wait_subscribers(intruder, 2)
        rows = engine_like_rows(120, seed=29)
        other = engine_like_rows(120, seed=30)
        # stream 7 holds the lock first (the two publishers' first samples could otherwise
        # arrive in either order), then the intruder interleaves every sample
        s.publish(sample_message(k, rows[k], stream_id=7) for k in range(5))
        s.probe.spin_until(lambda: len(s.models) == 5, what='stream 7 locked')
        # ... at the predictor too: it forecasts from its own copy of the samples, which a
        # starved process may read later (and across two writers in either order)
        s.probe.spin_until(lambda: len(s.forecasts) == 5, what='stream 7 locked (predictor)')
        for k in range(5, 120):
            s.sample_pub.publish(sample_message(k, rows[k], stream_id=7))
            s.probe.executor.spin_once(timeout_sec=0.002)
            intruder.publish(sample_message(500 + k, other[k], stream_id=8))
            s.probe.executor.spin_once(timeout_sec=0.002)
        models_ref, errors_ref = offline_run(rows)
        s.probe.spin_until(lambda: len(s.models) == 120, what='a model for every sample of 7')
        for msg in s.models:
            model = model_codec.decode_model(msg)
            np.testing.assert_array_equal(model.A, models_ref[model.k].A)
        s.probe.spin_until(lambda: len(s.errors) == len(errors_ref), what='7 forecast, scored')

        def intruder_accounted(node, rejected_key, held_key, **final):
            diag = s.diagnostics_of(node) or {}
            return int(diag.get(rejected_key, 0)) + int(diag.get(held_key, 0)) == 115 and all(
                diag.get(key) == value for key, value in final.items())
        trained = trained_pairs(rows)   # the same samples offline: nothing of 8 was learned
        # Every sample of stream 8 rejected (its latest may still be held as a candidate), in a
        # report from after stream 7's last sample too (the two streams interleave freely).
        s.probe.spin_until(lambda: intruder_accounted(
            'identifier', 'rejected.other_stream', 'held', trained_pairs=str(trained)),
            what='the intruder rejected')
        diag = s.diagnostics_of('identifier')
        assert diag['stream_id'] == '7' and diag['stream_switches'] == '0'
        assert diag['trained_pairs'] == str(trained) and diag['rejected_total'] == diag[
            'rejected.other_stream']
        s.probe.spin_until(lambda: int((s.diagnostics_of('predictor') or {}).get(
            'loss.samples_rejected.other_stream', 0)) >= 114, what='the predictor too')
        assert s.diagnostics_of('predictor')['stream_resets'] == '0'
        s.probe.spin_until(lambda: any(level == DiagnosticStatus.ERROR and 'two sources' in text
                                       for level, text in levels_of(s, 'identifier')),
                           what='an ERROR status naming two sources')
    finally:
        s.close()
