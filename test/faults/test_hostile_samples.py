"""
Fault injection, regression table: every hostile sample kind is refused and counted.

Each kind is refused with its reason and leaves the identifier bit-identical to a run that
never saw it.

The 35 kinds refused before issue #11 are kept here as a table (hostile_samples.KINDS); the 5
new ones are the stray samples that used to be accepted (item 2 and 6 of the issue).
"""

from hostile_samples import AFTER, KINDS, raw, STREAM
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import model_codec
from lpv_ident.ros.stages import IdentifierStage
from node_suite import offline_run, Suite
import numpy as np
import pytest
from ros_helpers import engine_like_rows
from sensor_msgs.msg import JointState

ROWS = engine_like_rows(60, seed=5)


def test_the_table_keeps_the_35_kinds_and_adds_5():
    assert sum(not kind.new for kind in KINDS.values()) == 35
    assert sum(kind.new for kind in KINDS.values()) == 5


@pytest.fixture(scope='module')
def reference():
    """Models of the good samples alone, by k."""
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    models = {}
    for k, row in enumerate(ROWS):
        out = stage.process(*raw(k, row))
        models[k] = out.model
    return models


@pytest.mark.parametrize('name', list(KINDS))
def test_a_hostile_sample_is_refused_with_its_reason_and_changes_nothing(reference, name):
    kind = KINDS[name]
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    for k in range(AFTER + 1):
        stage.process(*raw(k, ROWS[k]))
    out = stage.process(*kind.build(tuple(ROWS[AFTER + 1])))
    assert not out.accepted and out.reason == kind.reason, out
    for k in range(AFTER + 1, len(ROWS)):
        model = stage.process(*raw(k, ROWS[k])).model
        np.testing.assert_array_equal(model.A, reference[k].A)
        np.testing.assert_array_equal(model.D, reference[k].D)
    assert stage.rejected == {kind.reason: 1}
    assert stage.diagnostics()['rejected_total'] == '1'


def message(fields) -> JointState:
    msg = JointState(name=list(fields.names), position=[float(v) for v in fields.positions])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(fields.stamp_ns, 1_000_000_000)
    return msg


@pytest.mark.ros
def test_all_hostile_kinds_in_a_row_through_a_live_identifier(tmp_path):
    s = Suite(tmp_path, start_predictor=False)
    try:
        s.wait_ready(1)
        good = [message(raw(k, row)) for k, row in enumerate(ROWS)]
        s.publish(good[:AFTER + 1])
        s.publish(message(kind.build(tuple(ROWS[AFTER + 1]))) for kind in KINDS.values())
        s.publish(good[AFTER + 1:])
        models_ref, _ = offline_run(ROWS)
        s.probe.spin_until(lambda: len(s.models) == len(models_ref), what='every good model')
        for msg in s.models:
            model = model_codec.decode_model(msg)
            np.testing.assert_array_equal(model.A, models_ref[model.k].A)
            np.testing.assert_array_equal(model.B, models_ref[model.k].B)
        expected = {}
        for kind in KINDS.values():
            expected[f'rejected.{kind.reason}'] = str(int(expected.get(
                f'rejected.{kind.reason}', '0')) + 1)
        expected['rejected_total'] = str(len(KINDS))
        expected['models'] = str(len(models_ref))   # a report from after the last sample

        def counted():
            diag = s.diagnostics_of('identifier')
            return diag is not None and all(diag.get(k) == v for k, v in expected.items())
        s.probe.spin_until(counted, what=f'rejections {expected}')
        diag = s.diagnostics_of('identifier')
        assert diag['models'] == str(len(models_ref)) and diag['stream_id'] == str(STREAM)
        assert diag['P.positive_definite'] == 'True' and diag['resyncs'] == '0'
    finally:
        s.close()
