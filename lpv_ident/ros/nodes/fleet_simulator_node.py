"""
The multi-engine simulator node: one EngineSimulator per engine namespace, one process.

Parameters: ``engines`` (the namespaces served), every SimulatorConfig field (shared), the same
fields per engine under its key (``engine01.altitude_m``, ``engine01.seed``, ... ; nested in
YAML; each defaults to the shared value), ``speed_up`` (live), ``publish_signals`` (false),
``sample_durability``, ``wait_for_subscribers`` (each engine starts when its ``sample`` topic
has that many subscriptions), ``exit_when_done`` (live), ``stagger`` (true: engine i of N sends
its samples i/N of a period after engine 0), ``tick_period_s`` (live) and
``diagnostics_period_s`` (live). The configuration fields are read-only. Per engine it
publishes ``<engine>/sample`` (the same bytes as the one-engine simulator: ``sample_index``,
``stream_id``, signals), optionally
``<engine>/signals/<name>`` and ``<engine>/diagnostics``. Mode ``external`` (fuel from an MPC)
needs the one-engine ``engine_simulator``.
"""

from dataclasses import replace
import sys
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.engine.simulator import SIGNALS, SimulatorConfig
from lpv_ident.ros.config_parameters import SIMULATOR_FIELDS
from lpv_ident.ros.fleet_parameters import (engine_config, engine_config_specs, engine_list,
                                            engines_spec)
from lpv_ident.ros.fleet_stages import EngineSource
from lpv_ident.ros.messages import diagnostic_array
from lpv_ident.ros.node_main import run
from lpv_ident.ros.nodes.engine_simulator_node import ACK_TIMEOUT_S, MAX_BURST, NODE_SPECS
from lpv_ident.ros.parameters import (config_specs, diagnostics_period_spec, NodeParameters,
                                      ParameterError, Spec)
from lpv_ident.ros.qos import PLOT_QOS, sample_pub_qos
from lpv_ident.ros.sample_codec import seconds_to_ns
from lpv_ident.utils.stop_signals import STOP
from lpv_ident.utils.validation import InputError
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

#: The one-engine simulator's settings that mean the same here, per engine.
_SHARED = {spec.name: spec for spec in NODE_SPECS}
SPECS = (
    _SHARED['speed_up'],
    replace(_SHARED['publish_signals'], default=False, description='Also publish each engine '
            'signal on <engine>/signals/<name> (std_msgs/Float64, for plotting).'),
    _SHARED['sample_durability'],
    replace(_SHARED['wait_for_subscribers'], description="Start an engine's flight only when "
            'this many subscriptions match its sample topic (they then get every sample from '
            'k = 0).'),
    replace(_SHARED['exit_when_done'], description='Exit (status 0) once every engine is done '
            'and the consumers have acknowledged every sample.'),
    Spec('stagger', True, "Spread the engines' sample instants over one sample period "
         '(engine i of N sends i/N of a period after engine 0).'),
    Spec('tick_period_s', 0.005, 'Longest period of the pacing timer, s of wall-clock time '
         '(shorter when the scaled sample period is).', low=0.0005, high=1.0, live=True),
    diagnostics_period_spec('wall-clock time (the steady clock that also paces the flights)'),
)


def _not_external(mode) -> Optional[str]:
    return ('external (fuel from an MPC) needs the one-engine engine_simulator'
            if mode == 'external' else None)


class FleetSimulatorNode(Node):
    """Publish the samples of many simulated engines, each paced on its own."""

    NODE_NAME = 'fleet_simulator'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        engines = engine_list(self)
        shared = config_specs(SimulatorConfig, SIMULATOR_FIELDS,
                              checks={'mode': _not_external})
        specs = [engines_spec(), *SPECS, *shared]
        for namespace in engines:
            specs += engine_config_specs(self, namespace, shared)
        self.params = NodeParameters(self, specs)
        self.params.config(SimulatorConfig)   # the shared settings must be valid on their own
        values = self.params.values
        self.speed_up = values['speed_up']
        self.wait_for_subscribers = values['wait_for_subscribers']
        self.exit_when_done = values['exit_when_done']
        self.tick_period_s = values['tick_period_s']
        sample_qos = sample_pub_qos(values['sample_durability'])
        #: Per started engine: (monotonic time, sample periods elapsed then), the pacing origin;
        #: moved when speed_up changes.
        self.sources, self.publishers_of, self.started_at = [], {}, {}
        for i, namespace in enumerate(engines):
            config = engine_config(self.params, SimulatorConfig, namespace)
            try:
                source = EngineSource(namespace, config,
                                      phase=i / len(engines) if values['stagger'] else 0.0)
            except InputError as exc:
                raise ParameterError(f'engine {namespace}: {exc}') from exc
            self.sources.append(source)
            self.publishers_of[namespace] = (
                self.create_publisher(JointState, f'{namespace}/sample', sample_qos),
                [self.create_publisher(Float64, f'{namespace}/signals/{name}', PLOT_QOS)
                 for name in SIGNALS] if values['publish_signals'] else [],
                self.create_publisher(DiagnosticArray, f'{namespace}/diagnostics', 10))
        #: Read by :func:`lpv_ident.ros.node_main.run`: leave the spin loop, exit with status 0.
        self.exit_requested = False
        self.finished = False
        self._signal_msg = Float64()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.tick_timer = self.create_timer(self._tick_s(), self.tick, clock=steady)
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics, clock=steady)
        self.params.watch({'speed_up': self._set_speed_up,
                           'exit_when_done': self._set_exit_when_done,
                           'tick_period_s': self._set_tick_period,
                           'diagnostics_period_s': self._set_diagnostics_period})
        self.get_logger().info(
            f'{len(self.sources)} engines ({", ".join(engines[:3])}{", ..." * (len(engines) > 3)}'
            f') at {self.speed_up:g}x real time')

    def _tick_s(self) -> float:
        fastest = min(s.config.sample_period_s for s in self.sources) / self.speed_up
        return min(self.tick_period_s, fastest)

    def _elapsed(self, source: EngineSource, now: float) -> float:
        """Sample periods of (scaled) time since ``source`` started."""
        origin_s, origin_elapsed = self.started_at[source.namespace]
        return origin_elapsed + (now - origin_s) * self.speed_up / source.config.sample_period_s

    def _set_speed_up(self, value: float) -> None:
        now = time.monotonic()
        for source in self.sources:
            if source.namespace in self.started_at:
                self.started_at[source.namespace] = (now, self._elapsed(source, now))
        self.speed_up = value
        self.tick_timer.timer_period_ns = int(self._tick_s() * 1e9)

    def _set_exit_when_done(self, value: bool) -> None:
        self.exit_when_done = value

    def _set_tick_period(self, value: float) -> None:
        self.tick_period_s = value
        self.tick_timer.timer_period_ns = int(self._tick_s() * 1e9)

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    def tick(self) -> None:
        """Publish, engine by engine, the samples due by now (at most a small burst each)."""
        now = time.monotonic()
        for source in self.sources:
            if source.done:
                continue
            sample_pub, signal_pubs, _ = self.publishers_of[source.namespace]
            if source.namespace not in self.started_at:
                if sample_pub.get_subscription_count() < self.wait_for_subscribers:
                    continue
                self.started_at[source.namespace] = (now, 0.0)
            elapsed = self._elapsed(source, now)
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
        if self.exit_when_done and not self.finished and all(s.done for s in self.sources):
            self._finish()

    def _finish(self) -> None:
        """Wait (in short steps, so that a stop signal is noticed) for the acks, then exit."""
        self.finished = True
        self.tick_timer.cancel()
        self.publish_diagnostics()
        deadline = time.monotonic() + ACK_TIMEOUT_S
        waiting = [pubs[0] for pubs in self.publishers_of.values()]
        while waiting and not STOP.requested and time.monotonic() < deadline:
            waiting = [pub for pub in waiting if not pub.wait_for_all_acked(
                Duration(seconds=0.1))]
        self.get_logger().info(f'every engine done; all samples acknowledged: {not waiting}')
        self.exit_requested = True

    def publish_diagnostics(self) -> None:
        """Publish each engine's progress on its own diagnostics topic (its simulated time)."""
        for source in self.sources:
            _, _, diag_pub = self.publishers_of[source.namespace]
            waiting = source.namespace not in self.started_at
            level, message, values = source.diagnostics(waiting)
            if waiting:
                message = f'waiting for {self.wait_for_subscribers} sample subscriber(s)'
            name = self.resolve_topic_name(f'{source.namespace}/engine_simulator')
            diag_pub.publish(diagnostic_array(self, values, bytes([level]), message,
                                              seconds_to_ns(source.sim.t_s), name))


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident fleet_simulator``; returns the exit status."""
    return run(FleetSimulatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
