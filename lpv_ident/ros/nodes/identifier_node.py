"""
The identifier node: samples in, MLOS-ELM (``ros.stages.IdentifierStage``), models out.

Subscribes ``sample`` (sensor_msgs/JointState); publishes ``model`` (std_msgs/Float64MultiArray,
:mod:`lpv_ident.ros.model_codec` layout, transient local), ``prior_error`` (sensor_msgs/JointState:
``sample_index`` and the Eq. 15 a-priori error in percent of every training target) and
``diagnostics`` (diagnostic_msgs/DiagnosticArray). Parameters: every field of
:class:`lpv_ident.identification.config.IdentifierConfig` (``config/identifier.yaml``) plus the
node's own (``config/identifier_node.yaml``).
"""

from dataclasses import fields, replace
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.messages import diagnostic_array, float_array, stamp_ns
from lpv_ident.ros.model_codec import encode_model
from lpv_ident.ros.node_main import run
from lpv_ident.ros.node_status import identifier_status
from lpv_ident.ros.parameters import (declare, declare_sample_durability, non_negative,
                                      ParameterError, positive)
from lpv_ident.ros.qos import model_pub_qos, sample_sub_qos, STREAM_QOS
from lpv_ident.ros.sample_codec import SAMPLE_INDEX
from lpv_ident.ros.stages import IdentifierStage
from lpv_ident.utils.validation import InputError
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


class IdentifierNode(Node):
    """Run MLOS-ELM on every sample and publish the LPV model of every sample k."""

    NODE_NAME = 'identifier'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        config = self._declare_config()
        self.state_file = declare(self, 'state_file', '',
                                  'Identifier state file (.npz); empty = no persistence')
        load_state = declare(self, 'load_state', True,
                             'Restore state_file at start when it exists')
        self.save_every = declare(self, 'save_every', 0,
                                  'Save the state every this many samples (0 = on exit only)',
                                  non_negative)
        durability = declare_sample_durability(self)
        history_depth = declare(self, 'model_history_depth', 1000,
                                'Models kept for late joiners (transient local history)',
                                lambda v: None if isinstance(v, int) and 1 <= v <= 100000
                                else 'must be an integer in [1, 100000]')
        period = declare(self, 'diagnostics_period_s', 1.0,
                         'Period of the diagnostics message (s)', positive, dynamic=True)
        self.publish_prior = declare(self, 'publish_prior_error', True,
                                     'Publish the a-priori error of every training pair')
        if self.state_file and load_state and Path(self.state_file).is_file():
            try:
                self.stage = IdentifierStage.load(self.state_file)
            except (InputError, OSError, KeyError, ValueError) as exc:
                raise ParameterError(f"parameter 'state_file' = {self.state_file!r}: cannot "
                                     f'restore: {exc}') from exc
            if self.stage.identifier.config != config:
                self.get_logger().warn('restored state has its own configuration; the '
                                       'parameters given now are ignored')
            self.get_logger().info(f'restored {self.state_file} at sample '
                                   f'{self.stage.identifier.last_k}')
        else:
            self.stage = IdentifierStage(MLOSELM(config))
        self.stage.warm_up()
        self.model_pub = self.create_publisher(Float64MultiArray, 'model',
                                               model_pub_qos(history_depth))
        self.prior_pub = self.create_publisher(JointState, 'prior_error', STREAM_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   sample_sub_qos(durability))
        self.diag_timer = self.create_timer(float(period), self.publish_diagnostics)
        self._model_msg, self._layout = Float64MultiArray(), None
        self._rejected_seen = 0
        self._since_save = 0
        restored = self.stage.identifier.model
        if restored is not None:
            # Offer the restored latest model to late joiners at once (transient local).
            k = restored.k - self.stage.k_offset
            self.model_pub.publish(self._model_message(replace(restored, k=k)))
        config = self.stage.identifier.config
        self._prior_msg = JointState(
            name=[SAMPLE_INDEX, *config.state_names, *config.output_names])

    def _declare_config(self) -> IdentifierConfig:
        defaults = IdentifierConfig().to_dict()
        values = {}
        for field in fields(IdentifierConfig):
            values[field.name] = declare(
                self, field.name, defaults[field.name],
                f'MLOS-ELM setting {field.name} (lpv_ident.IdentifierConfig)',
                dynamic=True)
        try:
            return IdentifierConfig.from_dict({k: list(v) if not isinstance(v, (str, int, float))
                                               else v for k, v in values.items()})
        except (InputError, TypeError) as exc:
            raise ParameterError(f'identifier parameters: {exc}') from exc

    def on_sample(self, msg: JointState) -> None:
        """Validate, identify, publish the model of this sample."""
        out = self.stage.process(msg.name, msg.position, stamp_ns(msg.header.stamp))
        if not out.accepted:
            self.get_logger().warn(f'sample rejected ({out.reason}): {out.detail}',
                                   throttle_duration_sec=1.0)
            return
        if out.new_stream:
            self.get_logger().info(f'new sample stream from k={out.sample.k}')
        if out.model is not None:
            self.model_pub.publish(self._model_message(out.model))
        result = out.result
        if self.publish_prior and result.error_pct is not None:
            prior = self._prior_msg
            prior.header.stamp = msg.header.stamp
            prior.position = float_array([float(out.sample.k), *result.error_pct])
            self.prior_pub.publish(prior)
        if self.state_file and self.save_every:
            self._since_save += 1
            if self._since_save >= self.save_every:
                self._since_save = 0
                self.stage.save(self.state_file)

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
        """Publish counters, rejections, covariance health and the last errors."""
        level, message, values = identifier_status(self.stage, self._rejected_seen)
        self._rejected_seen = sum(self.stage.rejected.values())
        self.diag_pub.publish(diagnostic_array(self, values, bytes([level]), message))

    def destroy_node(self):
        """Save the state (when configured) before going away."""
        if self.state_file and self.stage.identifier.n_samples:
            self.stage.save(self.state_file)
            self.get_logger().info(f'saved state to {self.state_file} at sample '
                                   f'{self.stage.guard.last_k}')
        return super().destroy_node()


def main(args=None):
    """Entry point: ``ros2 run lpv_ident identifier``."""
    run(IdentifierNode, args)


if __name__ == '__main__':
    main()
