"""
The MPC controller node: LPV models and engine samples in, fuel-flow command out.

Written as an external user of the package would write it: it relies only on the documented
topic contract and on the public model decoder :func:`lpv_ident.ros.model_codec.decode_model`
(plus the rclpy-free controller :mod:`lpv_ident.mpc.ltv_mpc`). Topics (relative names, so
namespaces and remapping work):

- subscribes ``model`` (std_msgs/Float64MultiArray, reliable, transient local): the latest
  LPV model; ``sample`` (sensor_msgs/JointState, reliable): the engine sample, named values
  ``ng_pct``, ``np_pct``, ``p3_kpa``, ``t44_k``, ``wf_kgps`` and the measured disturbances:
  the model's inputs after ``wf_kgps`` (e.g. ``load_kw`` from an identifier with
  ``input_names: [wf_kgps, load_kw]``) and, with ``load_inertia_kgm2`` > 0, ``load_kw``; a
  sample without one holds its last value (counted as ``missing_inputs``), stamped with the
  sample time;
- publishes ``fuel_command`` (std_msgs/Float64, kg/s) once per sample while the controller
  solves or holds a safe command, nothing once it has released the plant (the simulator's
  governor then takes over after its ``fuel_command_timeout_s``); ``diagnostics``
  (diagnostic_msgs/DiagnosticArray) every ``diagnostics_period_s``.

Parameters: every field of :class:`lpv_ident.mpc.ltv_mpc.MPCConfig`
(``config/mpc_controller.yaml``) and ``diagnostics_period_s``. Times come from the sample
stamps: a model's age counts from its arrival (the time of the latest sample then), so the
timeouts hold at any simulation speed-up and whatever clock the identifier's stamps use.
"""

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lpv_ident.mpc.ltv_mpc import LTVMPC, MPCConfig, NODE_NAME
from lpv_ident.ros.config_parameters import MPC_FIELDS
from lpv_ident.ros.model_codec import decode_model
from lpv_ident.ros.node_main import run
from lpv_ident.ros.parameters import config_specs, diagnostics_period_spec, NodeParameters
from lpv_ident.utils.validation import InputError
import numpy as np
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
TIMING_WINDOW = 500


class MPCControllerNode(Node):
    """Solve the MPC on every sample with the latest model; publish the fuel command."""

    NODE_NAME = NODE_NAME

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = NodeParameters(self, (diagnostics_period_spec(),) + tuple(
            config_specs(MPCConfig, MPC_FIELDS)))
        self.config = self.params.config(MPCConfig)
        self.mpc = LTVMPC(self.config)
        self.command_pub = self.create_publisher(Float64, 'fuel_command', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.model_sub = self.create_subscription(Float64MultiArray, 'model', self.on_model,
                                                  MODEL_QOS)
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   SAMPLE_QOS)
        self.diag_timer = self.create_timer(self.params.values['diagnostics_period_s'],
                                            self.publish_diagnostics)
        self.n_models = self.n_samples = self.n_commands = self.n_bad_samples = 0
        self.model_k = None
        self.pending_model = None
        self.last_sample_t_s = None
        self._last_stamp = None
        self.last = None
        self.last_error = ''
        self.solve_times = np.zeros(TIMING_WINDOW)
        self.n_timed = 0
        self.params.watch({'diagnostics_period_s': self._set_diagnostics_period})
        self.get_logger().info(f'MPC horizon {self.config.horizon}, np reference '
                               f'{self.config.np_ref_pct:g} %')

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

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
        self._last_stamp = msg.header.stamp
        if self.pending_model is not None:
            self.mpc.set_model(self.pending_model, t_s)
            self.pending_model = None
        ng, np_pct, p3, t44, wf = (values[name] for name in SIGNALS)
        try:
            result = self.mpc.step(t_s, [ng, np_pct], [ng, np_pct, p3, t44], wf, values)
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
                  'input_mismatches': mpc.n_input_mismatches,
                  'late_commands': mpc.n_late_commands,
                  'missing_inputs': mpc.n_missing_inputs,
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
        # Stamped with the latest sample's time: the time base of the data it describes.
        if self._last_stamp is not None:
            msg.header.stamp = self._last_stamp
        status = DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                  message=message, hardware_id='lpv_ident')
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg.status = [status]
        self.diag_pub.publish(msg)


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident mpc_controller``; returns the exit status."""
    return run(MPCControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
