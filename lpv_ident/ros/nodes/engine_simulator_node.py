"""
The engine simulator node: steps the EngineSimulator and publishes every sample.

Publishes ``sample`` (sensor_msgs/JointState, stamp = simulated time, names ``sample_index``,
``stream_id``, ng_pct, np_pct, p3_kpa, t44_k, wf_kgps (measured values: noisy when ``noise`` is
on), altitude_m, speed_mps, load_kw), each engine signal on its own std_msgs/Float64 topic
(``signals/<name>``, for plotting), ``/clock`` when ``publish_clock`` is set (so that other
nodes can run with ``use_sim_time``) and ``diagnostics``. Subscribes ``fuel_command``
(std_msgs/Float64, kg/s) used while ``mode`` is ``external``; without a command for
``fuel_command_timeout_s`` of simulated time the governor takes over.

Pacing: ``speed_up`` x real time on the steady clock, catching up on late timer ticks so that
the mean rate is exact.

Parameters: every field of SimulatorConfig
(``config/engine_simulator.yaml``) plus the node's own (``config/engine_simulator_node.yaml``).
"""

import os
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lpv_ident.engine.simulator import (EngineSimulator, SIGNALS, SimulationError,
                                        SimulatorConfig)
from lpv_ident.ros.config_parameters import SIMULATOR_FIELDS
from lpv_ident.ros.messages import diagnostic_array, float_array, set_stamp
from lpv_ident.ros.node_main import run
from lpv_ident.ros.parameters import (config_specs, diagnostics_period_spec, NodeParameters,
                                      ParameterError, Spec)
from lpv_ident.ros.qos import PLOT_QOS, sample_pub_qos
from lpv_ident.ros.sample_codec import encode_sample, seconds_to_ns
from lpv_ident.utils.stop_signals import STOP
from lpv_ident.utils.validation import InputError
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

EXTRA = ('altitude_m', 'speed_mps', 'load_kw')
MAX_BURST = 20
#: Longest wait for the consumers to acknowledge the last samples before exit_when_done ends.
ACK_TIMEOUT_S = 10.0
#: The node's own parameters (config/engine_simulator_node.yaml); every SimulatorConfig field
#: is one too (config/engine_simulator.yaml), read-only except mode.
NODE_SPECS = (
    Spec('speed_up', 1.0, 'Simulated seconds per wall-clock second (1 = real time).',
         above=0.0, high=1000.0, live=True),
    Spec('publish_clock', False, 'Publish /clock with the simulated time (for use_sim_time '
         'in the other nodes).'),
    Spec('publish_signals', True, 'Also publish each engine signal on signals/<name> '
         '(std_msgs/Float64, for plotting).'),
    Spec('sample_durability', 'volatile', 'Durability the sample publisher offers: volatile '
         '(a late joiner gets the stream from the current sample on) or transient_local '
         '(it also keeps the last 1000 samples for late joiners).',
         choices=('volatile', 'transient_local')),
    Spec('wait_for_subscribers', 0, 'Start the flight only when this many subscriptions '
         'match the sample topic (they then get every sample from k = 0).', low=0, high=1000),
    Spec('exit_when_done', False, 'Exit (status 0) once the scenario or duration_s ends and '
         'the consumers have acknowledged every sample.', live=True),
    Spec('fuel_command_timeout_s', 0.5, 'External mode: simulated seconds without a '
         'fuel_command before the governor takes over.', above=0.0, high=3600.0, live=True),
    diagnostics_period_spec('wall-clock time (the steady clock that also paces the flight)'),
)


class EngineSimulatorNode(Node):
    """Publish one engine sample per (scaled) sample period."""

    NODE_NAME = 'engine_simulator'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = NodeParameters(self, NODE_SPECS + tuple(config_specs(
            SimulatorConfig, SIMULATOR_FIELDS, live=('mode',))))
        self.config = self.params.config(SimulatorConfig)
        values = self.params.values
        self.speed_up = values['speed_up']
        self.publish_clock = values['publish_clock']
        self.publish_signals = values['publish_signals']
        self.wait_for_subscribers = values['wait_for_subscribers']
        self.exit_when_done = values['exit_when_done']
        self.command_timeout_s = values['fuel_command_timeout_s']
        try:
            self.sim = EngineSimulator(self.config)
        except InputError as exc:
            raise ParameterError(f'engine_simulator parameters: {exc}') from exc
        cfg = self.config
        duration = cfg.duration_s or (self.sim.scenario.end_s - self.sim.t_s)
        self.n_total = int(round(duration / cfg.sample_period_s)) + 1
        self.stream_id = int.from_bytes(os.urandom(4), 'little') & 0x7FFFFFFF
        self.sample_pub = self.create_publisher(JointState, 'sample',
                                                sample_pub_qos(values['sample_durability']))
        self.signal_pubs = {}
        if self.publish_signals:
            self.signal_pubs = {name: self.create_publisher(Float64, f'signals/{name}', PLOT_QOS)
                                for name in SIGNALS}
        self.clock_pub = self.create_publisher(ClockMsg, '/clock', 10) if (
            self.publish_clock) else None
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.command_sub = self.create_subscription(Float64, 'fuel_command', self.on_command, 10)
        self.n_published = 0
        self.last_command_k = None
        self.fallbacks = 0
        self.last_error = ''
        self.started_at = None
        #: Pacing origin (monotonic time, samples due then); moved when speed_up changes.
        self._pace = (0.0, 0)
        self.done = False
        #: Read by :func:`lpv_ident.ros.node_main.run`: leave the spin loop and exit (status 0).
        self.exit_requested = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._sample_msg, self._sample_names = JointState(), None
        self._clock_msg, self._signal_msg = ClockMsg(), Float64()
        self.tick_timer = self.create_timer(self._tick_period_s(), self.tick, clock=self._steady)
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics, clock=self._steady)
        self.params.watch({'mode': self.sim.set_mode, 'speed_up': self._set_speed_up,
                           'exit_when_done': self._set_exit_when_done,
                           'fuel_command_timeout_s': self._set_command_timeout,
                           'diagnostics_period_s': self._set_diagnostics_period})
        self.get_logger().info(
            f'scenario {cfg.scenario} at {cfg.altitude_m:g} m, {self.n_total} samples of '
            f'{cfg.sample_period_s:g} s at {self.speed_up:g}x real time, stream {self.stream_id}')

    def _tick_period_s(self) -> float:
        return min(self.config.sample_period_s / self.speed_up, 0.1)

    def _set_speed_up(self, value: float) -> None:
        if self.started_at is not None:
            self._pace = (time.monotonic(), self.n_published)
        self.speed_up = value
        self.tick_timer.timer_period_ns = int(self._tick_period_s() * 1e9)

    def _set_exit_when_done(self, value: bool) -> None:
        self.exit_when_done = value
        if value and self.done:
            self._exit_after_acks()

    def _set_command_timeout(self, value: float) -> None:
        self.command_timeout_s = value

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    def on_command(self, msg: Float64) -> None:
        """External fuel flow command (kg/s)."""
        try:
            self.sim.set_fuel_command(msg.data)
        except InputError as exc:
            self.last_error = f'fuel_command rejected: {exc}'
            self.get_logger().warn(self.last_error, throttle_duration_sec=1.0)
            return
        self.last_command_k = self.sim.k

    def tick(self) -> None:
        """Publish the samples due by now (at most a small burst)."""
        if self.done:
            return
        if self.started_at is None:
            if self.sample_pub.get_subscription_count() < self.wait_for_subscribers:
                return
            self.started_at = time.monotonic()
            self._pace = (self.started_at, 1)
            self._publish(self.sim.current)
        origin_s, origin_n = self._pace
        elapsed = time.monotonic() - origin_s
        due = min(self.n_total,
                  origin_n + int(elapsed * self.speed_up / self.config.sample_period_s))
        for _ in range(min(due - self.n_published, MAX_BURST)):
            self._check_command_timeout()
            try:
                sample = self.sim.step()
            except SimulationError as exc:
                self.last_error = str(exc)
                self.get_logger().error(f'simulation stopped: {exc}')
                self._finish()
                return
            self._publish(sample)
        if self.n_published >= self.n_total:
            self._finish()

    def _check_command_timeout(self) -> None:
        if self.sim.mode != 'external':
            return
        last = self.last_command_k if self.last_command_k is not None else 0
        if (self.sim.k - last) * self.config.sample_period_s > self.command_timeout_s:
            self.sim.set_mode('governor')
            self.fallbacks += 1
            self.last_error = (f'no fuel_command for {self.command_timeout_s:g} s: governor took '
                               f'over at k={self.sim.k}')
            self.get_logger().warn(self.last_error)

    def _publish(self, sample) -> None:
        measured = sample.measured
        values = {name: getattr(measured, name) for name in SIGNALS}
        values.update({name: getattr(sample, name) for name in EXTRA})
        names, positions = encode_sample(sample.k, values, stream_id=self.stream_id)
        # Messages are reused: publish() serializes at once, so only the values change.
        msg = self._sample_msg
        stamp = seconds_to_ns(sample.t_s)
        set_stamp(msg.header.stamp, stamp)
        if names != self._sample_names:
            self._sample_names = names
            msg.name = names
        msg.position = float_array(positions)
        if self.clock_pub is not None:
            set_stamp(self._clock_msg.clock, stamp)
            self.clock_pub.publish(self._clock_msg)
        self.sample_pub.publish(msg)
        for name, pub in self.signal_pubs.items():
            self._signal_msg.data = values[name]
            pub.publish(self._signal_msg)
        self.n_published += 1

    def _finish(self) -> None:
        self.done = True
        self.tick_timer.cancel()
        self.get_logger().info(f'done: {self.n_published} samples published')
        if self.exit_when_done:
            self._exit_after_acks()

    def _exit_after_acks(self) -> None:
        """Wait (in short steps, so that a stop signal is noticed) for the acks, then exit."""
        deadline = time.monotonic() + ACK_TIMEOUT_S
        acked = False
        while not acked and not STOP.requested and time.monotonic() < deadline:
            acked = self.sample_pub.wait_for_all_acked(Duration(seconds=0.1))
        self.get_logger().info(f'exiting; all samples acknowledged: {acked}')
        self.exit_requested = True

    def publish_diagnostics(self) -> None:
        """Publish progress, mode, fallbacks and events."""
        sim = self.sim
        values = {'samples_published': self.n_published, 'samples_total': self.n_total,
                  'k': sim.k, 't_s': f'{sim.t_s:.3f}', 'mode': sim.mode,
                  'stream_id': self.stream_id, 'governor_fallbacks': self.fallbacks,
                  'events': '; '.join(f'{e.kind}@{e.t_s:.2f}s' for e in sim.events[-5:]),
                  'last_error': self.last_error}
        level = DiagnosticStatus.WARN if (self.fallbacks or sim.events) else DiagnosticStatus.OK
        if self.started_at is None:
            message = f'waiting for {self.wait_for_subscribers} sample subscriber(s)'
        else:
            message = 'done' if self.done else 'running'
        self.diag_pub.publish(diagnostic_array(self, values, level, message,
                                               seconds_to_ns(sim.t_s)))


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident engine_simulator``; returns the exit status."""
    return run(EngineSimulatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
