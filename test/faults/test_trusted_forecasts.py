"""
The predictor node with ``forecast_invalid_models: false``: forecasts of trusted models only.

Real identifier and predictor processes: product mode's warm-up models (the first ~100) are
not valid, so the predictor leaves them out, counts them, says so at WARN, and the forecasts
it does publish are those of the default setting, value for value.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from lpv_ident.ros import model_codec
from node_suite import offline_run, sample_message, Suite
import numpy as np
import pytest
from ros_helpers import engine_like_rows

pytestmark = pytest.mark.ros
N_SAMPLES = 300


def test_models_not_valid_get_no_forecast_and_are_counted(tmp_path):
    s = Suite(tmp_path, predictor_args=['-p', 'forecast_invalid_models:=false'])
    try:
        s.wait_ready(2)
        rows = engine_like_rows(N_SAMPLES, seed=29)
        s.publish([sample_message(k, row, stream_id=5) for k, row in enumerate(rows)])
        s.probe.spin_until(lambda: len(s.models) == N_SAMPLES, what='a model per sample')
        models = [model_codec.decode_model(m) for m in s.models]
        valid = sorted(m.k for m in models if m.health.valid)
        invalid = N_SAMPLES - len(valid)
        assert 0 < invalid < N_SAMPLES and min(valid) >= 100   # the warm-up at least
        _, errors_ref = offline_run(rows)   # every model forecast (the default)
        scored = [k for k in valid if k in errors_ref]
        s.probe.spin_until(lambda: len(s.errors) == len(scored), what='the trusted errors')

        def counted():
            diag = s.diagnostics_of('predictor')
            return diag is not None and diag.get('loss.models_received') == str(N_SAMPLES)
        s.probe.spin_until(counted, what='the predictor reporting every model')
        diag = s.diagnostics_of('predictor')
        assert diag['loss.models_dropped.invalid'] == str(invalid)
        assert diag['loss.forecasts'] == str(len(valid))
        # The last forecasts (k+5 past the flight) have no error message: wait for them too.
        s.probe.spin_until(lambda: len(s.forecasts) == len(valid), what='every forecast')
        assert sorted(int(t.header.stamp.sec * 10**9 + t.header.stamp.nanosec) // 20_000_000
                      for t in s.forecasts) == valid
        for msg in s.errors:
            k = int(msg.position[0])
            np.testing.assert_array_equal(msg.position[2:], errors_ref[k])
        statuses = [(a.status[0].level, a.status[0].message) for a in s.diagnostics
                    if a.status[0].name.endswith('predictor')]
        assert any(level == DiagnosticStatus.WARN and 'not valid' in text
                   for level, text in statuses), statuses
        assert not any('lost' in text for _, text in statuses), statuses
    finally:
        s.close()
