"""
The multi-engine identifier node: one MLOS-ELM identifier per engine namespace, one process.

For every engine of ``engines`` it subscribes ``<engine>/sample`` (serialized, ``raw=True``)
and publishes ``<engine>/model``, ``<engine>/prior_error`` (``publish_prior_error``) and
``<engine>/diagnostics``: the same topics, bytes, QoS and diagnostics as a one-engine
``identifier`` in that namespace. Parameters: ``engines``, every IdentifierConfig field (shared
by the engines), ``state_dir`` (one state file per engine, ``<state_dir>/<engine key>.npz``;
'' = none), ``load_state``, ``save_every``, ``model_history_depth``, ``publish_prior_error``,
``sample_durability``, ``diagnostics_period_s``, the sequence guard's ``max_index_jump``,
``max_stamp_jump_s`` and ``resync_samples``, and ``forecast`` (false; true also runs each
engine's predictor here, fed in-process, with the predictor's ``horizon`` and ``window``
(the sample period is the identifier's), publishing ``<engine>/forecast`` and
``<engine>/forecast_error``: two of the three hops between the roles are saved). The
per-engine work is :class:`lpv_ident.ros.fleet_stages.EngineIdentifier` (and
``EnginePredictor``).
"""

from dataclasses import replace
from pathlib import Path
import sys
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.config_parameters import IDENTIFIER_FIELDS
from lpv_ident.ros.fleet import parameter_key
from lpv_ident.ros.fleet_parameters import engine_list, engines_spec, predictor_specs
from lpv_ident.ros.fleet_stages import EngineIdentifier, EnginePredictor
from lpv_ident.ros.messages import diagnostic_array
from lpv_ident.ros.node_main import run
from lpv_ident.ros.nodes import identifier_node
from lpv_ident.ros.parameters import (config_specs, diagnostics_period_spec, guard_settings,
                                      guard_specs, NodeParameters, overrides_of,
                                      sample_durability_spec, Spec)
from lpv_ident.ros.qos import model_pub_qos, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.stages import IdentifierStage, PredictorStage
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

#: The one-engine identifier's settings, which mean the same here for every engine.
_ONE = {spec.name: spec for spec in identifier_node.NODE_SPECS}
#: The node's own parameters besides ``engines``; every IdentifierConfig field is one too
#: (shared by the engines, read-only), and with ``forecast`` the predictor's ``horizon`` and
#: ``window``.
NODE_SPECS = (
    Spec('state_dir', '', "Directory of the engines' state files, one per engine "
         '(<state_dir>/<engine key>.npz, the identifier state format), saved on exit and every '
         'save_every samples, restored at start when load_state; empty = no persistence.'),
    replace(_ONE['load_state'], description="Restore each engine's state file at start when "
            'it exists.'),
    replace(_ONE['save_every'], description="Also save each engine's state every this many of "
            'its accepted samples (0 = on exit only).'),
    _ONE['model_history_depth'],
    replace(_ONE['publish_prior_error'], live=False, description='Publish the Eq. 15 '
            'a-priori error (%) of every training pair on <engine>/prior_error (the '
            'publishers exist only when true).'),
    Spec('forecast', False, "Also run each engine's predictor here, fed in-process (no "
         'sample or model hop to a predictor process); publishes <engine>/forecast and '
         '<engine>/forecast_error.'),
    sample_durability_spec(),
    diagnostics_period_spec(),
    *guard_specs(),
)


class FleetIdentifierNode(Node):
    """Identify every engine of the list on its own stage; publish each engine's models."""

    NODE_NAME = 'fleet_identifier'

    @staticmethod
    def prepare() -> None:
        """Compile (or load from numba's cache) the kernels before the node exists."""
        IdentifierStage(MLOSELM(IdentifierConfig())).warm_up()
        PredictorStage().warm_up()

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        engines = engine_list(self)
        given = overrides_of(self).get('forecast')
        forecast = bool(given is not None and given.value is True)
        specs = (engines_spec(),) + NODE_SPECS + tuple(
            config_specs(IdentifierConfig, IDENTIFIER_FIELDS))
        if forecast:
            specs += predictor_specs(self, with_sample_period=False)
        self.params = NodeParameters(self, specs)
        config = self.params.config(IdentifierConfig)
        values = self.params.values
        guard = guard_settings(values)
        state_dir = values['state_dir']
        if state_dir:
            Path(state_dir).mkdir(parents=True, exist_ok=True)
        durability, depth = values['sample_durability'], values['model_history_depth']
        publish_prior = values['publish_prior_error']
        self.engines, self.predictors = [], []
        for namespace in engines:
            state_file = str(Path(state_dir) / f'{parameter_key(namespace)}.npz') if (
                state_dir) else ''
            engine = EngineIdentifier(namespace, config, state_file, values['load_state'],
                                      values['save_every'], publish_prior, guard)
            engine.stage.warm_up()
            if engine.state_error:
                self.get_logger().error(f'engine {namespace}: {engine.state_error}; it starts '
                                        'fresh, the other engines are not affected')
            elif engine.state_refused:
                self.get_logger().warn(f'engine {namespace}: state refused: '
                                       f'{engine.state_refused}')
            if engine.stage.identifier.config != config:
                self.get_logger().warn(f'engine {namespace}: restored state has its own '
                                       'configuration; the parameters given now are ignored')
            model_pub = self.create_publisher(Float64MultiArray, f'{namespace}/model',
                                              model_pub_qos(depth))
            prior_pub = self.create_publisher(JointState, f'{namespace}/prior_error',
                                              STREAM_QOS) if publish_prior else None
            diag_pub = self.create_publisher(DiagnosticArray, f'{namespace}/diagnostics', 10)
            predictor = None
            if forecast:
                engine_predictor = EnginePredictor(namespace, values['horizon'],
                                                   values['window'], config.sample_period_s,
                                                   guard, values['start_state'],
                                                   values['forecast_invalid_models'])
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
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics)
        self.params.watch({'save_every': self._set_save_every,
                           'diagnostics_period_s': self._set_diagnostics_period})
        self.get_logger().info(f'identifying {len(self.engines)} engines')

    def _set_save_every(self, value: int) -> None:
        for engine, _ in self.engines:
            engine.set_save_every(value)

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    @staticmethod
    def _sample_callback(engine: EngineIdentifier, model_pub, prior_pub,
                         predictor: Optional[tuple]):
        def on_sample(raw: bytes) -> None:
            try:
                models, priors = engine.on_sample(raw)
            except Exception as exc:  # noqa: B902 one engine's failure must not stop the others
                engine.failures.record(exc)
                return
            for model in models:
                model_pub.publish(model)
            if prior_pub is not None:
                for prior in priors:
                    prior_pub.publish(prior)
            if predictor is not None:
                stage, forecast_pub, error_pub = predictor
                try:
                    forecasts, errors = stage.on_sample(raw)
                    for model in engine.last_models:
                        more = stage.add_model(model)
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
                diag_pub.publish(diagnostic_array(self, values, bytes([level]), message,
                                                  engine.last_stamp_ns, name))

    def destroy_node(self):
        """Save every engine's state (when configured); one failure does not stop the rest."""
        for engine, _ in self.engines:
            problem = engine.save()
            if problem:
                self.get_logger().error(f'engine {engine.namespace}: {problem}')
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident fleet_identifier``; returns the exit status."""
    return run(FleetIdentifierNode, args)


if __name__ == '__main__':
    sys.exit(main())
