"""
Fault injection, item 7: every loss is counted, none is silent.

A burst that overruns a keep-last publisher loses samples: every one is counted (gap sizes),
and every model and forecast is accounted for (forecast, dropped per reason, or waiting).
"""

from diagnostic_msgs.msg import DiagnosticStatus
from lpv_ident.ros.sample_codec import DecodedSample
from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.ros.stages import PredictorStage
from node_suite import offline_run, sample_message, Suite
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import engine_like_rows
from sample_rows import ROW_NAMES
from sensor_msgs.msg import JointState

BURST = 4000
ATTEMPTS = 3


def settled(s, reports: int = 3):
    """
    Return a condition true once both nodes sent ``reports`` more diagnostics, all the same.

    Counting reports (not seconds) keeps a node that is merely slow to report, busy with the
    burst, from looking settled.
    """
    state = {'seen': None, 'counts': None}

    def counts():
        return tuple(sum(1 for a in s.diagnostics if a.status[0].name.endswith(node))
                     for node in ('identifier', 'predictor'))

    def condition():
        now = (s.diagnostics_of('identifier'), s.diagnostics_of('predictor'))
        if now != state['seen'] or state['counts'] is None:
            state['seen'], state['counts'] = now, counts()
            return False
        return now[0] is not None and now[1] is not None and all(
            c >= c0 + reports for c, c0 in zip(counts(), state['counts']))
    return condition


@pytest.mark.ros
def test_a_burst_through_a_keep_last_publisher_loses_nothing_silently(tmp_path):
    s = Suite(tmp_path)
    shallow = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    try:
        burst_pub = s.probe.node.create_publisher(JointState, 'sample', shallow)
        s.wait_ready(2)
        s.probe.wait_subscribers(burst_pub, 2)
        # BURST samples, then one more once the burst is over: a loss is counted when a
        # later sample shows the gap, and samples lost at the very end of a stream show
        # none until the stream goes on (seen once: the predictor missed the last 16). A
        # burst that happens to lose nothing (seen once on a busy CI machine: the probe
        # published slowly enough) is followed by another, up to three.
        rows = engine_like_rows(20 + ATTEMPTS * (BURST + 1), seed=41)
        messages = [sample_message(k, row, stream_id=1) for k, row in enumerate(rows)]
        for msg in messages[:20]:
            burst_pub.publish(msg)
            s.probe.executor.spin_once(timeout_sec=0.005)
        s.probe.spin_until(lambda: len(s.models) >= 19, what='the first models')
        sent = 20
        for _ in range(ATTEMPTS):
            for msg in messages[sent:sent + BURST]:   # as fast as publish() goes: the 50 kept
                burst_pub.publish(msg)                # are overwritten
            s.probe.spin_until(settled(s), timeout=120, what='the nodes settled after the burst')
            burst_pub.publish(messages[sent + BURST])
            sent += BURST + 1
            s.probe.spin_until(settled(s), timeout=120, what='the nodes settled')
            if int(s.diagnostics_of('identifier')['samples_missing']) > 0:
                break
        ident, pred = s.diagnostics_of('identifier'), s.diagnostics_of('predictor')
        received, missing = int(ident['messages']), int(ident['samples_missing'])
        assert missing > 0 and int(ident['largest_gap']) > 0, 'the burst lost nothing'
        assert received + missing == sent, ident
        assert sum(int(pred[f'loss.{key}']) for key in (
            'samples', 'samples_missing', 'samples_rejected', 'samples_held')) == sent, pred
        got = int(pred['loss.models_received'])
        assert got <= int(ident['models'])   # the rest lost in transit: the runner shows it
        assert got == (int(pred['loss.forecasts']) + int(pred['loss.models_dropped'])
                       + int(pred['loss.models_waiting'])), pred
        assert int(pred['loss.forecasts']) == (
            int(pred['loss.forecasts_scored']) + int(pred['loss.forecasts_unscored'])
            + int(pred['loss.forecasts_pending'])), pred
        assert any(a.status[0].level != DiagnosticStatus.OK for a in s.diagnostics
                   if a.status[0].name.endswith('identifier')), 'loss not raised to WARN'
    finally:
        s.close()


def test_the_predictor_accounts_for_models_it_cannot_forecast():
    # Samples run 3000 ahead of the models (a burst the identifier lags behind): the models
    # that come too late for the 2000-sample window are dropped and counted, not lost.
    rows = engine_like_rows(3200, seed=2)
    models, _ = offline_run(rows)
    stage = PredictorStage(horizon=5, window=2000, guard=GuardSettings())
    for k, row in enumerate(rows):
        stage.add_sample(DecodedSample(k=k, stamp_ns=k * 20_000_000,
                                       values=dict(zip(ROW_NAMES, row))))
    for k in sorted(models):
        stage.add_model(models[k])
    loss = stage.accounting()
    assert loss['models_received'] == len(models) == 3200   # product mode: one per sample
    # Samples 1199..3199 are kept: models 0..1198 come too late, the 2001 others are forecast.
    assert loss['models_dropped.too_old'] == 1199 and loss['forecasts'] == 2001
    assert loss['forecasts'] == loss['forecasts_scored'] + loss['forecasts_pending']
    assert loss['forecasts_pending'] == 5 and loss['models_waiting'] == 0
