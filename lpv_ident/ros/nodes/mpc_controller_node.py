"""
The MPC controller node: LPV models and engine samples in, fuel-flow command out.

Written as an external user of the package would write it: it relies only on the documented
topic contract and on the public model decoder :func:`lpv_ident.ros.model_codec.decode_model`
(plus the rclpy-free controller :mod:`lpv_ident.mpc.ltv_mpc`). Topics (relative names, so
namespaces and remapping work):

- subscribes ``model`` (std_msgs/Float64MultiArray, reliable, transient local): the latest
  LPV model; ``sample`` (sensor_msgs/JointState, reliable): the engine sample, named values
  ``ng_pct``, ``np_pct``, ``p3_kpa``, ``t44_k``, ``wf_kgps``, stamped with the sample time;
- publishes ``fuel_command`` (std_msgs/Float64, kg/s) once per sample while the controller
  solves or holds a safe command, nothing once it has released the plant (the simulator's
  governor then takes over after its ``fuel_command_timeout_s``); ``diagnostics``
  (diagnostic_msgs/DiagnosticArray) every ``diagnostics_period_s``.

Parameters: every field of :class:`lpv_ident.mpc.ltv_mpc.MPCConfig`
(``config/mpc_controller.yaml``) and ``diagnostics_period_s``. Times come from the sample
stamps: a model's age counts from its arrival (the time of the latest sample then), so the
timeouts hold at any simulation speed-up and whatever clock the identifier's stamps use.
"""

from dataclasses import fields
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lpv_ident.mpc.ltv_mpc import LTVMPC, MPCConfig, NODE_NAME
from lpv_ident.ros.model_codec import decode_model
from lpv_ident.utils.validation import InputError
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

SAMPLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
MODEL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
SIGNALS = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps')
NODE_PARAMETERS = ('diagnostics_period_s',)
TIMING_WINDOW = 500


class ConfigError(InputError):
    """A parameter of the node is invalid; the message names it."""


class MPCControllerNode(Node):
    """Solve the MPC on every sample with the latest model; publish the fuel command."""

    NODE_NAME = NODE_NAME

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.config = self._declare_config()
        period = self.declare_parameter(
            'diagnostics_period_s', 1.0,
            ParameterDescriptor(description='Period of the diagnostics message (s)',
                                dynamic_typing=True)).value
        if not isinstance(period, (int, float)) or isinstance(period, bool) or period <= 0:
            raise ConfigError(f"parameter 'diagnostics_period_s' = {period!r}: must be > 0")
        self.mpc = LTVMPC(self.config)
        self.command_pub = self.create_publisher(Float64, 'fuel_command', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.model_sub = self.create_subscription(Float64MultiArray, 'model', self.on_model,
                                                  MODEL_QOS)
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   SAMPLE_QOS)
        self.diag_timer = self.create_timer(float(period), self.publish_diagnostics)
        self.n_models = self.n_samples = self.n_commands = self.n_bad_samples = 0
        self.model_k = None
        self.pending_model = None
        self.last_sample_t_s = None
        self.last = None
        self.last_error = ''
        self.solve_times = np.zeros(TIMING_WINDOW)
        self.n_timed = 0
        self.get_logger().info(f'MPC horizon {self.config.horizon}, np reference '
                               f'{self.config.np_ref_pct:g} %')

    def _declare_config(self) -> MPCConfig:
        defaults = MPCConfig()
        values = {}
        for field in fields(MPCConfig):
            descriptor = ParameterDescriptor(description=f'MPC setting {field.name} (MPCConfig)',
                                             dynamic_typing=True)
            try:
                values[field.name] = self.declare_parameter(
                    field.name, getattr(defaults, field.name), descriptor).value
            except Exception as exc:  # noqa: B902 rclpy raises several types here
                raise ConfigError(f'parameter {field.name!r}: {exc}') from exc
        for name in ('horizon', 'input_delay_samples', 'max_iter'):
            if isinstance(values[name], float) and values[name].is_integer():
                values[name] = int(values[name])
        try:
            return MPCConfig.from_dict(values)
        except (InputError, TypeError) as exc:
            raise ConfigError(f'mpc_controller parameters: {exc}') from exc

    def on_model(self, msg: Float64MultiArray) -> None:
        """Decode the model (non-finite values are the controller's to judge) and offer it."""
        try:
            model = decode_model(msg, allow_non_finite=True)
        except InputError as exc:
            self.mpc.reject_model(f'undecodable model message: {exc}')
            self.last_error = str(exc)
            self.get_logger().warn(f'model rejected: {exc}', throttle_duration_sec=1.0)
            return
        self.n_models += 1
        self.model_k = model.k
        if self.last_sample_t_s is None:
            self.pending_model = model           # offered with the first sample's time
            return
        # The model's age counts from its arrival, in the sample time base (so a model from an
        # identifier with another clock, e.g. restored from a file, is judged fairly).
        status = self.mpc.set_model(model, self.last_sample_t_s)
        if status != 'ok':
            self.last_error = f'model k={model.k} refused: {self.mpc.model_status[1]}'
            self.get_logger().warn(self.last_error, throttle_duration_sec=1.0)

    def on_sample(self, msg: JointState) -> None:
        """Run the controller on one sample and publish its command (if any)."""
        values = dict(zip(msg.name, msg.position))
        missing = [name for name in SIGNALS if name not in values]
        if missing:
            self.n_bad_samples += 1
            self.last_error = f'sample lacks {missing}'
            return
        t_s = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.last_sample_t_s = t_s
        if self.pending_model is not None:
            self.mpc.set_model(self.pending_model, t_s)
            self.pending_model = None
        ng, np_pct, p3, t44, wf = (values[name] for name in SIGNALS)
        try:
            result = self.mpc.step(t_s, [ng, np_pct], [ng, np_pct, p3, t44], wf)
        except InputError as exc:
            self.n_bad_samples += 1
            self.last_error = f'sample rejected: {exc}'
            self.get_logger().warn(self.last_error, throttle_duration_sec=1.0)
            return
        self.n_samples += 1
        previous, self.last = self.last, result
        if result.status == 'ok':
            self.solve_times[self.n_timed % TIMING_WINDOW] = result.solve_time_s
            self.n_timed += 1
        elif previous is None or previous.status != result.status:
            self.get_logger().warn(f'fallback ({result.status}): {result.detail}')
        if result.command_kgps is not None:
            self.command_pub.publish(Float64(data=float(result.command_kgps)))
            self.n_commands += 1

    def publish_diagnostics(self) -> None:
        """Publish the controller status, fallback counts and QP timing."""
        last, mpc = self.last, self.mpc
        timed = self.solve_times[:min(self.n_timed, TIMING_WINDOW)]
        values = {'status': last.status if last else 'waiting',
                  'detail': last.detail if last else '',
                  'fallback': bool(last and last.fallback),
                  'released': bool(last and last.command_kgps is None),
                  'command_kgps': f'{last.command_kgps:.6f}' if last and last.command_kgps
                  is not None else 'none',
                  'samples': self.n_samples, 'models': self.n_models,
                  'model_k': self.model_k, 'commands_published': self.n_commands,
                  'bad_samples': self.n_bad_samples, 'last_error': self.last_error,
                  'qp_p50_ms': f'{np.percentile(timed, 50) * 1e3:.3f}' if timed.size else '',
                  'qp_p99_ms': f'{np.percentile(timed, 99) * 1e3:.3f}' if timed.size else ''}
        values.update({f'count.{name}': count for name, count in mpc.counts.items()})
        if last is None:
            level, message = DiagnosticStatus.OK, 'waiting for samples'
        elif last.command_kgps is None:
            level, message = DiagnosticStatus.ERROR, f'released to the governor ({last.status})'
        elif last.fallback:
            level, message = DiagnosticStatus.WARN, f'holding last safe command ({last.status})'
        else:
            level, message = DiagnosticStatus.OK, 'controlling'
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                  message=message, hardware_id='lpv_ident')
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg.status = [status]
        self.diag_pub.publish(msg)


def main(args=None):
    """Entry point: ``ros2 run lpv_ident mpc_controller``."""
    rclpy.init(args=args)
    try:
        node = MPCControllerNode()
    except ConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid parameter: {exc}')
        rclpy.try_shutdown()
        sys.exit(2)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
