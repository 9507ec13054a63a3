"""
The multi-engine predictor node: one k+p predictor per engine namespace, one process.

For every engine of ``engines`` it subscribes ``<engine>/model`` and ``<engine>/sample``
(both serialized, ``raw=True``) and publishes ``<engine>/forecast``, ``<engine>/forecast_error``
and ``<engine>/diagnostics``: the topics, bytes and QoS of a one-engine ``predictor`` in that
namespace. Parameters: ``engines``, ``horizon``, ``sample_period_s`` (live), ``window`` (250),
``sample_durability``, ``diagnostics_period_s`` (live) and the sequence guard's
``max_index_jump``, ``max_stamp_jump_s`` and ``resync_samples``. The per-engine work is
:class:`lpv_ident.ros.fleet_stages.EnginePredictor`.
"""

import sys

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.ros.fleet_parameters import engine_list, engines_spec, predictor_specs
from lpv_ident.ros.fleet_stages import EnginePredictor
from lpv_ident.ros.messages import diagnostic_array
from lpv_ident.ros.node_main import run
from lpv_ident.ros.parameters import (diagnostics_period_spec, guard_settings, guard_specs,
                                      NodeParameters, sample_durability_spec)
from lpv_ident.ros.qos import MODEL_SUB_QOS, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.stages import PredictorStage
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory


class FleetPredictorNode(Node):
    """Forecast every engine of the list from its own models and samples."""

    NODE_NAME = 'fleet_predictor'

    @staticmethod
    def prepare() -> None:
        """Compile (or load from numba's cache) the propagation kernel before the node exists."""
        PredictorStage().warm_up()

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        engines = engine_list(self)
        self.params = NodeParameters(self, (engines_spec(), *predictor_specs(self),
                                            sample_durability_spec(), diagnostics_period_spec(),
                                            *guard_specs()))
        values = self.params.values
        horizon, guard = values['horizon'], guard_settings(values)
        self.engines = []
        for namespace in engines:
            engine = EnginePredictor(namespace, horizon, values['window'],
                                     values['sample_period_s'], guard, values['start_state'],
                                     values['forecast_invalid_models'])
            engine.stage.warm_up()
            outputs = (self.create_publisher(JointTrajectory, f'{namespace}/forecast',
                                             STREAM_QOS),
                       self.create_publisher(JointState, f'{namespace}/forecast_error',
                                             STREAM_QOS))
            diag_pub = self.create_publisher(DiagnosticArray, f'{namespace}/diagnostics', 10)
            self.create_subscription(Float64MultiArray, f'{namespace}/model',
                                     self._callback(engine, engine.on_model, outputs),
                                     MODEL_SUB_QOS, raw=True)
            self.create_subscription(JointState, f'{namespace}/sample',
                                     self._callback(engine, engine.on_sample, outputs),
                                     sample_sub_qos(values['sample_durability']), raw=True)
            self.engines.append((engine, diag_pub))
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics)
        self.params.watch({'sample_period_s': self._set_sample_period,
                           'diagnostics_period_s': self._set_diagnostics_period})
        self.get_logger().info(f'forecasting {len(self.engines)} engines, k+{horizon}')

    def _set_sample_period(self, value: float) -> None:
        for engine, _ in self.engines:
            engine.set_sample_period(value)

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    @staticmethod
    def _callback(engine: EnginePredictor, handle, outputs):
        forecast_pub, error_pub = outputs

        def on_message(raw: bytes) -> None:
            try:
                forecasts, errors = handle(raw)
            except Exception as exc:  # noqa: B902 one engine's failure must not stop the others
                engine.failures.record(exc)
                return
            for forecast in forecasts:
                forecast_pub.publish(forecast)
            for error in errors:
                error_pub.publish(error)
        return on_message

    def publish_diagnostics(self) -> None:
        """Publish each engine's counts, losses and running forecast error statistics."""
        for engine, diag_pub in self.engines:
            level, message, values = engine.diagnostics()
            name = self.resolve_topic_name(f'{engine.namespace}/predictor')
            diag_pub.publish(diagnostic_array(self, values, bytes([level]), message,
                                              engine.last_stamp_ns, name))


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident fleet_predictor``; returns the exit status."""
    return run(FleetPredictorNode, args)


if __name__ == '__main__':
    sys.exit(main())
