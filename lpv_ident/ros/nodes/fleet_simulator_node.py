"""
The multi-engine simulator node: one EngineSimulator per engine namespace, one process.

Parameters: ``engines`` (the namespaces served), every SimulatorConfig field (shared), the same
fields per engine under its key (``engine01.altitude_m``, ``engine01.seed``, ... ; nested in
YAML), ``speed_up``, ``publish_signals`` (false), ``wait_for_subscribers`` (each engine starts
when its ``sample`` topic has that many subscriptions), ``exit_when_done``, ``stagger`` (true:
engine i of N sends its samples i/N of a period after engine 0), ``tick_period_s`` and
``diagnostics_period_s``. Per engine it publishes ``<engine>/sample`` (the same bytes as the
one-engine simulator: ``sample_index``, ``stream_id``, signals), optionally
``<engine>/signals/<name>`` and ``<engine>/diagnostics``. Mode ``external`` (fuel from an MPC)
needs the one-engine ``engine_simulator``.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.engine.simulator import SIGNALS, SimulatorConfig
from lpv_ident.ros.fleet_parameters import declare_config, declare_engines
from lpv_ident.ros.fleet_stages import EngineSource
from lpv_ident.ros.messages import diagnostic_array
from lpv_ident.ros.node_main import run
from lpv_ident.ros.parameters import declare, non_negative, ParameterError, positive
from lpv_ident.ros.qos import PLOT_QOS, SAMPLE_PUB_QOS
from lpv_ident.utils.validation import InputError
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

MAX_BURST = 20


class FleetSimulatorNode(Node):
    """Publish the samples of many simulated engines, each paced on its own."""

    NODE_NAME = 'fleet_simulator'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        engines = declare_engines(self)
        shared = declare_config(self, SimulatorConfig, 'engine_simulator')
        self.speed_up = float(declare(self, 'speed_up', 1.0,
                                      'Simulated seconds per wall-clock second', positive,
                                      dynamic=True))
        publish_signals = declare(self, 'publish_signals', False,
                                  'Publish each signal on <engine>/signals/<name> (Float64)')
        self.wait_for_subscribers = declare(
            self, 'wait_for_subscribers', 0,
            'An engine starts when this many subscriptions match its sample topic',
            non_negative)
        self.exit_when_done = declare(self, 'exit_when_done', False,
                                      'Exit (status 0) once every engine is done')
        stagger = declare(self, 'stagger', True,
                          "Spread the engines' sample instants over one sample period")
        tick = declare(self, 'tick_period_s', 0.005, 'Period of the pacing timer (s)',
                       positive, dynamic=True)
        period = declare(self, 'diagnostics_period_s', 1.0,
                         'Period of the diagnostics message (s)', positive, dynamic=True)
        self.sources, self.publishers_of, self.started_at = [], {}, {}
        for i, namespace in enumerate(engines):
            config = declare_config(self, SimulatorConfig, f'engine {namespace}', namespace,
                                    shared)
            if config.mode == 'external':
                raise ParameterError(f'engine {namespace}: mode external (fuel from an MPC) '
                                     'needs the one-engine engine_simulator')
            try:
                source = EngineSource(namespace, config,
                                      phase=i / len(engines) if stagger else 0.0)
            except InputError as exc:
                raise ParameterError(f'engine {namespace}: {exc}') from exc
            self.sources.append(source)
            self.publishers_of[namespace] = (
                self.create_publisher(JointState, f'{namespace}/sample', SAMPLE_PUB_QOS),
                [self.create_publisher(Float64, f'{namespace}/signals/{name}', PLOT_QOS)
                 for name in SIGNALS] if publish_signals else [],
                self.create_publisher(DiagnosticArray, f'{namespace}/diagnostics', 10))
        #: Read by :func:`lpv_ident.ros.node_main.run`: leave the spin loop, exit with status 0.
        self.exit_requested = False
        self._signal_msg = Float64()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        fastest = min(s.config.sample_period_s for s in self.sources) / self.speed_up
        self.tick_timer = self.create_timer(min(float(tick), fastest), self.tick, clock=steady)
        self.diag_timer = self.create_timer(float(period), self.publish_diagnostics,
                                            clock=steady)
        self.get_logger().info(
            f'{len(self.sources)} engines ({", ".join(engines[:3])}{", ..." * (len(engines) > 3)}'
            f') at {self.speed_up:g}x real time')

    def tick(self) -> None:
        """Publish, engine by engine, the samples due by now (at most a small burst each)."""
        now = time.monotonic()
        for source in self.sources:
            if source.done:
                continue
            sample_pub, signal_pubs, _ = self.publishers_of[source.namespace]
            start = self.started_at.get(source.namespace)
            if start is None:
                if sample_pub.get_subscription_count() < self.wait_for_subscribers:
                    continue
                start = self.started_at[source.namespace] = now
            elapsed = (now - start) * self.speed_up / source.config.sample_period_s
            try:
                for _ in range(min(source.due(elapsed) - source.n_published, MAX_BURST)):
                    out = source.next_sample()
                    if out is None:
                        break
                    sample_pub.publish(out[0])
                    for pub, value in zip(signal_pubs, out[1]):
                        self._signal_msg.data = float(value)
                        pub.publish(self._signal_msg)
            except Exception as exc:  # noqa: B902 one engine's failure must not stop the others
                source.failures.record(exc)
                source.done = True
        if self.exit_when_done and all(source.done for source in self.sources):
            self._finish()

    def _finish(self) -> None:
        self.tick_timer.cancel()
        self.publish_diagnostics()
        deadline = time.monotonic() + 10.0
        acked = all(pubs[0].wait_for_all_acked(Duration(seconds=max(
            0.0, deadline - time.monotonic()))) for pubs in self.publishers_of.values())
        self.get_logger().info(f'every engine done; all samples acknowledged: {acked}')
        self.exit_requested = True

    def publish_diagnostics(self) -> None:
        """Publish each engine's progress on its own diagnostics topic."""
        for source in self.sources:
            _, _, diag_pub = self.publishers_of[source.namespace]
            waiting = source.namespace not in self.started_at
            level, message, values = source.diagnostics(waiting)
            name = self.resolve_topic_name(f'{source.namespace}/engine_simulator')
            diag_pub.publish(diagnostic_array(self, values, bytes([level]), message, name))


def main(args=None):
    """Entry point: ``ros2 run lpv_ident fleet_simulator``."""
    run(FleetSimulatorNode, args)


if __name__ == '__main__':
    main()
