"""
The multi-engine identifier node: one MLOS-ELM identifier per engine namespace, one process.

For every engine of ``engines`` it subscribes ``<engine>/sample`` (serialized, ``raw=True``)
and publishes ``<engine>/model``, ``<engine>/prior_error`` (``publish_prior_error``) and
``<engine>/diagnostics``: the same topics, bytes, QoS and diagnostics as a one-engine
``identifier`` in that namespace. Parameters: ``engines``, every IdentifierConfig field (shared
by the engines), ``state_dir`` (one state file per engine, ``<state_dir>/<engine key>.npz``;
'' = none), ``load_state``, ``save_every``, ``model_history_depth``, ``publish_prior_error``,
``sample_durability``, ``diagnostics_period_s``, and ``forecast`` (false; true also runs each
engine's predictor here, fed in-process, with the predictor's ``horizon`` and ``window``
(the sample period is the identifier's), publishing ``<engine>/forecast`` and
``<engine>/forecast_error``: two of the three hops between the roles are saved). The
per-engine work is :class:`lpv_ident.ros.fleet_stages.EngineIdentifier` (and
``EnginePredictor``).
"""

from pathlib import Path
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.ros.fleet import parameter_key
from lpv_ident.ros.fleet_parameters import declare_config, declare_engines, declare_predictor
from lpv_ident.ros.fleet_stages import EngineIdentifier, EnginePredictor
from lpv_ident.ros.messages import diagnostic_array
from lpv_ident.ros.node_main import run
from lpv_ident.ros.parameters import declare, declare_sample_durability, non_negative, positive
from lpv_ident.ros.qos import model_pub_qos, sample_sub_qos, STREAM_QOS
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory


class FleetIdentifierNode(Node):
    """Identify every engine of the list on its own stage; publish each engine's models."""

    NODE_NAME = 'fleet_identifier'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        engines = declare_engines(self)
        config = declare_config(self, IdentifierConfig, 'identifier')
        state_dir = declare(self, 'state_dir', '',
                            "Directory of the engines' state files; empty = no persistence")
        load_state = declare(self, 'load_state', True,
                             "Restore each engine's state file at start when it exists")
        save_every = declare(self, 'save_every', 0,
                             'Save each state every this many samples (0 = on exit only)',
                             non_negative)
        durability = declare_sample_durability(self)
        depth = declare(self, 'model_history_depth', 1000,
                        'Models kept for late joiners (transient local history)',
                        lambda v: None if isinstance(v, int) and 1 <= v <= 100000
                        else 'must be an integer in [1, 100000]')
        publish_prior = declare(self, 'publish_prior_error', True,
                                'Publish the a-priori error of every training pair')
        period = declare(self, 'diagnostics_period_s', 1.0,
                         'Period of the diagnostics message (s)', positive, dynamic=True)
        forecast = declare(self, 'forecast', False,
                           "Also run each engine's predictor here, fed in-process (no sample "
                           'or model hop to a predictor process)')
        predictor_settings = declare_predictor(self, config.sample_period_s) if (
            forecast) else None
        if state_dir:
            Path(state_dir).mkdir(parents=True, exist_ok=True)
        self.engines, self.predictors = [], []
        for namespace in engines:
            state_file = str(Path(state_dir) / f'{parameter_key(namespace)}.npz') if (
                state_dir) else ''
            engine = EngineIdentifier(namespace, config, state_file, load_state, save_every,
                                      publish_prior)
            engine.stage.warm_up()
            if engine.state_error:
                self.get_logger().error(f'engine {namespace}: {engine.state_error}; it starts '
                                        'fresh, the other engines are not affected')
            model_pub = self.create_publisher(Float64MultiArray, f'{namespace}/model',
                                              model_pub_qos(depth))
            prior_pub = self.create_publisher(JointState, f'{namespace}/prior_error',
                                              STREAM_QOS) if publish_prior else None
            diag_pub = self.create_publisher(DiagnosticArray, f'{namespace}/diagnostics', 10)
            predictor = None
            if forecast:
                engine_predictor = EnginePredictor(namespace, *predictor_settings)
                engine_predictor.stage.warm_up()
                predictor = (engine_predictor, self.create_publisher(
                    JointTrajectory, f'{namespace}/forecast', STREAM_QOS), self.create_publisher(
                    JointState, f'{namespace}/forecast_error', STREAM_QOS))
                self.predictors.append((engine_predictor, diag_pub))
            self.create_subscription(JointState, f'{namespace}/sample',
                                     self._sample_callback(engine, model_pub, prior_pub,
                                                           predictor),
                                     sample_sub_qos(durability), raw=True)
            restored = engine.restored_model()
            if restored is not None:   # offered to late joiners at once (transient local)
                model_pub.publish(restored)
            self.engines.append((engine, diag_pub))
        self.diag_timer = self.create_timer(float(period), self.publish_diagnostics)
        self.get_logger().info(f'identifying {len(self.engines)} engines')

    @staticmethod
    def _sample_callback(engine: EngineIdentifier, model_pub, prior_pub,
                         predictor: Optional[tuple]):
        def on_sample(raw: bytes) -> None:
            try:
                model, prior = engine.on_sample(raw)
            except Exception as exc:  # noqa: B902 one engine's failure must not stop the others
                engine.failures.record(exc)
                return
            if model is not None:
                model_pub.publish(model)
            if prior is not None and prior_pub is not None:
                prior_pub.publish(prior)
            if predictor is not None:
                stage, forecast_pub, error_pub = predictor
                try:
                    forecasts, errors = stage.on_sample(raw)
                    if engine.last_model is not None:
                        more = stage.add_model(engine.last_model)
                        forecasts, errors = forecasts + more[0], errors + more[1]
                except Exception as exc:  # noqa: B902 as above
                    stage.failures.record(exc)
                    return
                for message in forecasts:
                    forecast_pub.publish(message)
                for message in errors:
                    error_pub.publish(message)
        return on_sample

    def publish_diagnostics(self) -> None:
        """Publish each engine's counters, rejections and covariance health (and forecasts)."""
        for role, engines in (('identifier', self.engines), ('predictor', self.predictors)):
            for engine, diag_pub in engines:
                level, message, values = engine.diagnostics()
                name = self.resolve_topic_name(f'{engine.namespace}/{role}')
                diag_pub.publish(diagnostic_array(self, values, bytes([level]), message, name))

    def destroy_node(self):
        """Save every engine's state (when configured); one failure does not stop the rest."""
        for engine, _ in self.engines:
            problem = engine.save()
            if problem:
                self.get_logger().error(f'engine {engine.namespace}: {problem}')
        return super().destroy_node()


def main(args=None):
    """Entry point: ``ros2 run lpv_ident fleet_identifier``."""
    run(FleetIdentifierNode, args)


if __name__ == '__main__':
    main()
