"""
The identifier node: samples in, MLOS-ELM (``ros.stages.IdentifierStage``), models out.

Subscribes ``sample`` (sensor_msgs/JointState); publishes ``model`` (std_msgs/Float64MultiArray,
:mod:`lpv_ident.ros.model_codec` layout, transient local), ``prior_error`` (sensor_msgs/JointState:
``sample_index`` and the Eq. 15 a-priori error in percent of every training target) and
``diagnostics`` (diagnostic_msgs/DiagnosticArray). Parameters: every field of
:class:`lpv_ident.identification.config.IdentifierConfig` (``config/identifier.yaml``) plus the
node's own (``config/identifier_node.yaml``).
"""

from dataclasses import replace
from pathlib import Path
import sys

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.config_parameters import IDENTIFIER_FIELDS
from lpv_ident.ros.messages import diagnostic_array, float_array, set_stamp, stamp_ns
from lpv_ident.ros.model_codec import encode_model
from lpv_ident.ros.node_main import run
from lpv_ident.ros.node_status import IdentifierStatus
from lpv_ident.ros.parameters import (config_specs, diagnostics_period_spec, guard_settings,
                                      guard_specs, NodeParameters, ParameterError,
                                      sample_durability_spec, Spec)
from lpv_ident.ros.qos import model_pub_qos, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.sample_codec import SAMPLE_INDEX
from lpv_ident.ros.stages import IdentifierStage
from lpv_ident.utils.atomic_file import previous_path
from lpv_ident.utils.validation import InputError
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: The node's own parameters (config/identifier_node.yaml); every IdentifierConfig field is one
#: too (config/identifier.yaml), read-only.
NODE_SPECS = (
    Spec('state_file', '', 'Identifier state file (.npz), saved on exit and every save_every '
         'samples, restored at start when load_state; empty = no persistence.'),
    Spec('load_state', True, 'Restore state_file at start when it exists.'),
    Spec('save_every', 0, 'Also save the state every this many accepted samples '
         '(0 = on exit only).', low=0, high=10**9, live=True),
    Spec('model_history_depth', 1000, 'Models the transient-local model publisher keeps for '
         'late joiners (1 = the latest only).', low=1, high=100000),
    Spec('publish_prior_error', True, 'Publish the Eq. 15 a-priori error (%) of every '
         'training pair on prior_error.', live=True),
    sample_durability_spec(),
    diagnostics_period_spec(),
    *guard_specs(),
)


class IdentifierNode(Node):
    """Run MLOS-ELM on every sample and publish the LPV model of every sample k."""

    NODE_NAME = 'identifier'

    @staticmethod
    def prepare() -> None:
        """Compile (or load from numba's cache) the core's kernels before the node exists."""
        IdentifierStage(MLOSELM(IdentifierConfig())).warm_up()

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = NodeParameters(self, NODE_SPECS + tuple(
            config_specs(IdentifierConfig, IDENTIFIER_FIELDS)))
        config = self.params.config(IdentifierConfig)
        values = self.params.values
        self.state_file = values['state_file']
        self.save_every = values['save_every']
        self.publish_prior = values['publish_prior_error']
        guard = guard_settings(values)
        state = Path(self.state_file) if self.state_file else None
        if state is not None and values['load_state'] and (
                state.is_file() or previous_path(state).is_file()):
            try:
                restored = IdentifierStage.restore(state, guard)
            except InputError as exc:
                raise ParameterError(f"parameter 'state_file' = {self.state_file!r}: cannot "
                                     f'restore: {exc}') from exc
            self.stage = restored.stage
            if restored.refused:
                self.get_logger().warn(f'state refused: {restored.refused}; restored the '
                                       f'previous state {restored.path} instead')
            if self.stage.identifier.config != config:
                self.get_logger().warn('restored state has its own configuration; the '
                                       'parameters given now are ignored')
            self.get_logger().info(f'restored {restored.path} at sample '
                                   f'{self.stage.guard.last_k}')
        else:
            self.stage = IdentifierStage(MLOSELM(config), guard=guard)
        self.stage.warm_up()
        self.model_pub = self.create_publisher(Float64MultiArray, 'model',
                                               model_pub_qos(values['model_history_depth']))
        self.prior_pub = self.create_publisher(JointState, 'prior_error', STREAM_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   sample_sub_qos(values['sample_durability']))
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics)
        self._model_msg, self._layout = Float64MultiArray(), None
        self._status = IdentifierStatus()
        self._since_save = 0
        self.n_save_failures = 0
        self._last_stamp_ns = 0
        restored = self.stage.identifier.model
        if restored is not None:
            # Offer the restored latest model to late joiners at once (transient local).
            k = restored.k - self.stage.k_offset
            self.model_pub.publish(self._model_message(replace(restored, k=k)))
            self._last_stamp_ns = int(round(restored.t_s * 1e9))
        config = self.stage.identifier.config
        self._prior_msg = JointState(
            name=[SAMPLE_INDEX, *config.state_names, *config.output_names])
        self.params.watch({'save_every': self._set_save_every,
                           'publish_prior_error': self._set_publish_prior,
                           'diagnostics_period_s': self._set_diagnostics_period})

    def _set_save_every(self, value: int) -> None:
        self.save_every, self._since_save = value, 0

    def _set_publish_prior(self, value: bool) -> None:
        self.publish_prior = value

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    def on_sample(self, msg: JointState) -> None:
        """Validate, identify, publish the model of this sample (and of samples it released)."""
        out = self.stage.process(msg.name, msg.position, stamp_ns(msg.header.stamp))
        if out.held:
            self.get_logger().warn(f'sample held ({out.reason}): {out.detail}',
                                   throttle_duration_sec=1.0)
            return
        if not out.accepted and not out.released:
            self.get_logger().warn(f'sample rejected ({out.reason}): {out.detail}',
                                   throttle_duration_sec=1.0)
            return
        if out.released:
            self.get_logger().warn(f'{self.stage.guard.last_resync}: {len(out.released) + 1} '
                                   'held samples released')
        for item in (*out.released, out):
            if item.accepted:
                self._publish(item)

    def _publish(self, out) -> None:
        # Diagnostics carry the stamp of the latest accepted sample (the data's time base).
        self._last_stamp_ns = out.sample.stamp_ns
        if out.new_stream:
            self.get_logger().info(f'new sample stream from k={out.sample.k}')
        if out.model is not None:
            self.model_pub.publish(self._model_message(out.model))
        result = out.result
        if self.publish_prior and result.error_pct is not None:
            prior = self._prior_msg
            set_stamp(prior.header.stamp, out.sample.stamp_ns)
            prior.position = float_array([float(out.sample.k), *result.error_pct])
            self.prior_pub.publish(prior)
        if self.state_file and self.save_every:
            self._since_save += 1
            if self._since_save >= self.save_every:
                self._since_save = 0
                self.save_state()

    def save_state(self) -> bool:
        """Save the state atomically; on failure log it and keep the previous file."""
        try:
            self.stage.save(self.state_file)
        except (InputError, OSError) as exc:
            self.n_save_failures += 1
            self.get_logger().error(f'state not saved (the previous file is kept): {exc}',
                                    throttle_duration_sec=5.0)
            return False
        return True

    def _model_message(self, model) -> Float64MultiArray:
        # One message reused: publish() serializes at once; the layout changes only with the
        # signal names, so its MultiArrayDimension objects are rebuilt only then.
        layout, data = encode_model(model)
        msg = self._model_msg
        if layout != self._layout:
            self._layout = layout
            msg.layout.dim = [MultiArrayDimension(label=d.label, size=d.size, stride=d.stride)
                              for d in layout]
        msg.data = float_array(data)
        return msg

    def publish_diagnostics(self) -> None:
        """Publish counters, rejections, losses, covariance health and the last errors."""
        level, message, values = self._status.report(self.stage, self.n_save_failures)
        self.diag_pub.publish(diagnostic_array(self, values, bytes([level]), message,
                                               self._last_stamp_ns))

    def destroy_node(self):
        """Save the state (when configured) before going away."""
        if self.state_file and self.stage.identifier.n_samples and self.save_state():
            self.get_logger().info(f'saved state to {self.state_file} at sample '
                                   f'{self.stage.guard.last_k}')
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident identifier``; returns the exit status."""
    return run(IdentifierNode, args)


if __name__ == '__main__':
    sys.exit(main())
