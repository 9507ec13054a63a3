"""
The predictor node: models and samples in, k+p forecasts and realized forecast errors out.

Subscribes ``model`` (std_msgs/Float64MultiArray, transient local: a late joiner gets the
latest model at once) and ``sample`` (sensor_msgs/JointState). Publishes ``forecast``
(trajectory_msgs/JointTrajectory: stamp of sample k, one point per step ahead j = 1..p with
``time_from_start`` = j * sample_period_s, positions of y = [states, outputs] in physical units),
``forecast_error`` (sensor_msgs/JointState, stamp of sample k+p: ``sample_index`` = k,
``horizon`` = p, then the relative error in percent of every output, the Eq. 15 metric applied
to the Eq. 20 prediction) and ``diagnostics``. The numerics live in
:class:`lpv_ident.ros.stages.PredictorStage`.
"""

import sys

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.identification.state_observer import (DISTURBANCE_SAMPLES, MATCHING_SAMPLES,
                                                     PROCESS_FLOOR)
from lpv_ident.ros.messages import diagnostic_array, float_array, set_stamp, stamp_ns
from lpv_ident.ros.model_codec import SerializedModelDecoder
from lpv_ident.ros.node_main import run
from lpv_ident.ros.node_status import PredictorStatus
from lpv_ident.ros.parameters import (diagnostics_period_spec, forecast_invalid_spec,
                                      guard_settings, guard_specs, NodeParameters,
                                      ParameterError, sample_durability_spec, Spec,
                                      start_state_spec)
from lpv_ident.ros.qos import MODEL_SUB_QOS, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.sample_codec import decode_sample, SAMPLE_INDEX, SampleError
from lpv_ident.ros.stages import PredictorStage, stage_arguments
from lpv_ident.utils.validation import InputError
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

#: The predictor's parameters (config/predictor.yaml).
SPECS = (
    Spec('horizon', 5, 'Steps ahead p of the forecast (paper Eq. 20: k+5), samples.',
         low=1, high=1000),
    Spec('sample_period_s', 0.02, 'Sample period of the data, s: a forecast point j has '
         'time_from_start = j * sample_period_s.', low=1e-6, high=3600.0, live=True),
    Spec('window', 2000, 'Samples kept to pair models, samples and forecast targets.',
         low=2, high=10**7, constraint='> horizon'),
    start_state_spec(),
    Spec('observer_matching_samples', MATCHING_SAMPLES, 'Filtered start: samples over which '
         'the innovations are averaged to estimate the model error (covariance matching).',
         low=1, high=10**6),
    Spec('observer_process_floor', PROCESS_FLOOR, 'Filtered start: smallest state-equation '
         'error and output-disturbance walk, as a ratio to the sensor noise sigma.', low=0.0,
         high=100.0),
    Spec('observer_disturbance_samples', DISTURBANCE_SAMPLES, 'Filtered start: samples over '
         'which the output residuals are averaged to estimate how fast the output disturbance '
         'added to the forecasts moves.', low=1, high=10**6),
    forecast_invalid_spec(),
    sample_durability_spec(),
    diagnostics_period_spec(),
    *guard_specs(),
)


class PredictorNode(Node):
    """Forecast k+1..k+p from the model of sample k; score each forecast at k+p."""

    NODE_NAME = 'predictor'

    @staticmethod
    def prepare() -> None:
        """Compile (or load from numba's cache) the propagation kernel before the node exists."""
        PredictorStage().warm_up()

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = NodeParameters(self, SPECS)
        values = self.params.values
        horizon, window = values['horizon'], values['window']
        if window <= horizon:
            raise ParameterError(f"parameter 'window' = {window}: must be > horizon "
                                 f'({horizon})')
        self.sample_period_s = values['sample_period_s']
        self.stage = PredictorStage(guard=guard_settings(values), **stage_arguments(values))
        self.stage.warm_up()
        self.n_bad_models = 0
        self._status = PredictorStatus()
        self.n_bad_samples = 0
        self.last_error = ''
        self._last_stamp_ns = 0
        self.forecast_pub = self.create_publisher(JointTrajectory, 'forecast', STREAM_QOS)
        self.error_pub = self.create_publisher(JointState, 'forecast_error', STREAM_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        # Models arrive serialized (raw=True): their layout bytes are parsed once.
        self.model_decoder = SerializedModelDecoder()
        self.model_sub = self.create_subscription(Float64MultiArray, 'model', self.on_model,
                                                  MODEL_SUB_QOS, raw=True)
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   sample_sub_qos(values['sample_durability']))
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics)
        # Messages are reused: publish() serializes at once, so only the values change.
        self._forecast_msg = JointTrajectory()
        self._forecast_msg.points = [JointTrajectoryPoint(time_from_start=self._duration(j))
                                     for j in range(1, horizon + 1)]
        self._error_msg = JointState()
        self._forecast_names = self._error_names = None
        self.params.watch({'sample_period_s': self._set_sample_period,
                           'diagnostics_period_s': self._set_diagnostics_period})

    def _set_sample_period(self, value: float) -> None:
        self.sample_period_s = value
        for j, point in enumerate(self._forecast_msg.points, start=1):
            point.time_from_start = self._duration(j)

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    def _duration(self, steps: int) -> Duration:
        ns = int(round(steps * self.sample_period_s * 1e9))
        return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def on_model(self, raw: bytes) -> None:
        """Decode the serialized model and forecast when its sample is known."""
        try:
            model = self.model_decoder.decode(raw)
        except InputError as exc:
            self.n_bad_models += 1
            self.last_error = f'model rejected: {exc}'
            self.get_logger().warn(self.last_error, throttle_duration_sec=1.0)
            return
        self._emit(*self.stage.add_model(model))

    def on_sample(self, msg: JointState) -> None:
        """Store the sample; score forecasts whose target it is."""
        try:
            sample = decode_sample(msg.name, msg.position, stamp_ns(msg.header.stamp), ())
        except SampleError as exc:
            self.n_bad_samples += 1
            self.last_error = f'sample rejected: {exc}'
            return
        self._last_stamp_ns = max(self._last_stamp_ns, sample.stamp_ns)
        self._emit(*self.stage.add_sample(sample))

    def _emit(self, forecasts, errors) -> None:
        for record in forecasts:
            msg = self._forecast_msg
            set_stamp(msg.header.stamp, record.stamp_ns)
            if record.names != self._forecast_names:
                self._forecast_names = record.names
                msg.joint_names = list(record.names)
            for j, point in enumerate(msg.points, start=1):
                point.positions = float_array(record.forecast.y[j])
            self.forecast_pub.publish(msg)
        for error in errors:
            msg = self._error_msg
            set_stamp(msg.header.stamp, error.stamp_ns)
            if error.names != self._error_names:
                self._error_names = error.names
                msg.name = [SAMPLE_INDEX, 'horizon', *error.names]
            msg.position = float_array([float(error.k), float(error.horizon), *error.error_pct])
            self.error_pub.publish(msg)

    def publish_diagnostics(self) -> None:
        """Publish counts, where every model and forecast went, and the error statistics."""
        level, message, values = self._status.report(self.stage, self.n_bad_models,
                                                     self.n_bad_samples, self.last_error)
        self.diag_pub.publish(diagnostic_array(self, values, bytes([level]), message,
                                               self._last_stamp_ns))


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident predictor``; returns the exit status."""
    return run(PredictorNode, args)


if __name__ == '__main__':
    sys.exit(main())
