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

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.ros.messages import diagnostic_array, float_array, set_stamp, stamp_ns
from lpv_ident.ros.model_codec import SerializedModelDecoder
from lpv_ident.ros.node_main import run
from lpv_ident.ros.node_status import predictor_status
from lpv_ident.ros.parameters import declare, declare_sample_durability, positive
from lpv_ident.ros.qos import MODEL_SUB_QOS, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.sample_codec import decode_sample, SAMPLE_INDEX, SampleError
from lpv_ident.ros.stages import PredictorStage
from lpv_ident.utils.validation import InputError
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


def _horizon_check(value):
    return None if isinstance(value, int) and 1 <= value <= 1000 else 'must be in [1, 1000]'


class PredictorNode(Node):
    """Forecast k+1..k+p from the model of sample k; score each forecast at k+p."""

    NODE_NAME = 'predictor'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        horizon = declare(self, 'horizon', 5, 'Steps ahead p of the forecast (Eq. 20)',
                          _horizon_check)
        self.sample_period_s = float(declare(
            self, 'sample_period_s', 0.02, 'Sample period (s), for time_from_start',
            positive, dynamic=True))
        window = declare(self, 'window', 2000,
                         'Samples kept to pair models, samples and forecast targets',
                         lambda v: None if isinstance(v, int) and v > horizon
                         else 'must be an integer > horizon')
        durability = declare_sample_durability(self)
        period = declare(self, 'diagnostics_period_s', 1.0,
                         'Period of the diagnostics message (s)', positive, dynamic=True)
        self.stage = PredictorStage(horizon=horizon, window=window)
        self.stage.warm_up()
        self.n_bad_models = 0
        self.n_bad_samples = 0
        self.last_error = ''
        self.forecast_pub = self.create_publisher(JointTrajectory, 'forecast', STREAM_QOS)
        self.error_pub = self.create_publisher(JointState, 'forecast_error', STREAM_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        # Models arrive serialized (raw=True): their layout bytes are parsed once.
        self.model_decoder = SerializedModelDecoder()
        self.model_sub = self.create_subscription(Float64MultiArray, 'model', self.on_model,
                                                  MODEL_SUB_QOS, raw=True)
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   sample_sub_qos(durability))
        self.diag_timer = self.create_timer(float(period), self.publish_diagnostics)
        # Messages are reused: publish() serializes at once, so only the values change.
        self._forecast_msg = JointTrajectory()
        self._forecast_msg.points = [JointTrajectoryPoint(time_from_start=self._duration(j))
                                     for j in range(1, horizon + 1)]
        self._error_msg = JointState()
        self._forecast_names = self._error_names = None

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
        """Publish counts and the running forecast error statistics."""
        level, message, values = predictor_status(self.stage, self.n_bad_models,
                                                  self.n_bad_samples, self.last_error)
        self.diag_pub.publish(diagnostic_array(self, values, bytes([level]), message))


def main(args=None):
    """Entry point: ``ros2 run lpv_ident predictor``."""
    run(PredictorNode, args)


if __name__ == '__main__':
    main()
