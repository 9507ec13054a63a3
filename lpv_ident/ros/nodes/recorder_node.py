"""
The recorder node: writes any set of topics to a rosbag2 bag (mcap or sqlite3, version 9).

Messages are taken as serialized CDR bytes (``raw=True`` subscriptions) and stored as they were
received, with the receive time, through :mod:`lpv_ident.ros.bag`. A topic is subscribed once a
publisher of it shows up in the ROS graph, with a QoS compatible with the offered ones
(transient local when every publisher offers it, as for ``model``), whose profiles go into the
bag's metadata like rosbag2 does. The bag is complete (index + metadata.yaml) once the node is
destroyed, also on Ctrl-C. Killed harder (kill -9, power loss), it loses at most the last
``flush_period_s`` of messages: everything older is on disk in complete chunks or commits, and
``recover_bag`` rebuilds the bag from them. A topic whose type this recorder cannot store (not
a ROS 2 Jazzy type, or publishers that disagree on it) is skipped with a warning and counted.
"""

from collections import deque
from datetime import datetime, timezone
import importlib
from pathlib import Path
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lpv_ident.ros.bag import BagWriter, FLUSH_PERIOD_S, known_type, make_qos, STORAGES
from lpv_ident.ros.messages import diagnostic_array, header_stamp_ns, steady_timer
from lpv_ident.ros.node_main import run
from lpv_ident.ros.parameters import (diagnostics_period_spec, NodeParameters, ParameterError,
                                      Spec)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEFAULT_TOPICS = ['sample', 'model', 'forecast', 'forecast_error', 'prior_error', 'diagnostics']
#: sample_last: how long every other subscription must have been matched before the sample
#: subscription is made (s). A writer matches a new reader a moment after the reader matched
#: it (discovery is not symmetric); messages it sends before that are lost to the reader.
SETTLE_S = 0.5


def message_type(name: str):
    """Return the rclpy message class of a type name like ``sensor_msgs/msg/JointState``."""
    package, kind, cls = name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), cls)


def _bag_qos(profile):
    """Convert an rclpy QoSProfile to the rosbags Qos stored in the bag metadata."""
    return make_qos(profile.history.value, profile.depth, profile.reliability.value,
                    profile.durability.value, profile.deadline.nanoseconds,
                    profile.lifespan.nanoseconds, profile.liveliness.value,
                    profile.liveliness_lease_duration.nanoseconds,
                    profile.avoid_ros_namespace_conventions)


def _topics_check(value):
    if not value or any(not t for t in value):
        return 'must list at least one non-empty topic name'
    return None


#: The recorder's parameters (config/recorder.yaml).
SPECS = (
    Spec('topics', DEFAULT_TOPICS, 'Topics to record; relative names resolve in the node '
         'namespace.', constraint='at least one non-empty name', check=_topics_check),
    Spec('bag_path', '', 'Bag directory to create; empty = bags/lpv_ident_<UTC time>.',
         constraint='must not exist (a bag is never overwritten)'),
    Spec('storage', 'mcap', 'Storage plugin of the bag.', choices=tuple(STORAGES)),
    Spec('sample_last', False, 'Subscribe the sample topic only once every other topic has '
         'been recorded for 0.5 s, so that a simulator waiting for its subscribers '
         '(wait_for_subscribers) starts only when this recorder hears everything from the '
         'first sample on.'),
    Spec('flush_period_s', FLUSH_PERIOD_S, 'Longest time a received message waits before it '
         'is durable on disk (what a kill -9 can lose at most), s.', low=0.01, high=3600.0),
    Spec('discovery_period_s', 0.1, 'How often the graph is checked for publishers of the '
         'topics not yet recorded, s.', low=0.001, high=60.0),
    diagnostics_period_spec(),
)


class RecorderNode(Node):
    """Record topics, serialized as received, into a rosbag2 bag."""

    NODE_NAME = 'recorder'
    #: The bag needs each message's info (reception time, writer sequence number), which the
    #: Jazzy EventsExecutor does not deliver to callbacks (it raises SystemError).
    EXECUTOR = 'single'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = NodeParameters(self, SPECS)
        values = self.params.values
        topics, bag_path, storage = values['topics'], values['bag_path'], values['storage']
        flush_period = values['flush_period_s']
        if not bag_path:
            stamp = datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%S')
            bag_path = str(Path('bags') / f'lpv_ident_{stamp}')
        self.bag_path = Path(bag_path)
        if self.bag_path.exists():
            raise ParameterError(f"parameter 'bag_path' = {bag_path!r}: exists already; "
                                 'a bag is never overwritten')
        self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = BagWriter(self.bag_path, storage=storage, flush_period_s=flush_period)
        self.wanted = [self.resolve_topic_name(t) for t in topics]
        self.subscriptions_by_topic = {}
        self.skipped = {}
        self.duplicates = 0
        #: The resolved sample topic: its stamps date the diagnostics (simulated time).
        self.sample_topic = self.resolve_topic_name('sample')
        self.sample_last = values['sample_last'] and self.sample_topic in self.wanted
        self._others_matched_since = None
        self._last_stamp_ns = None
        # Wall-clock timers: durability and discovery must not wait for simulated time.
        self.flush_timer = steady_timer(self, flush_period / 4, self.writer.flush_due)
        self.discovery_timer = steady_timer(self, values['discovery_period_s'], self.discover)
        self.diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.diag_timer = self.create_timer(values['diagnostics_period_s'],
                                            self.publish_diagnostics)
        self.params.watch({'diagnostics_period_s': self._set_diagnostics_period})
        self.get_logger().info(f'recording {self.wanted} to {self.bag_path} ({storage})')
        self.discover()

    def _set_diagnostics_period(self, value: float) -> None:
        self.diag_timer.timer_period_ns = int(value * 1e9)

    def _settled(self) -> bool:
        """Return whether every other topic has been matched for SETTLE_S (sample_last)."""
        others = [t for t in self.wanted if t != self.sample_topic]
        matched = all(t in self.subscriptions_by_topic
                      and self.subscriptions_by_topic[t].get_publisher_count() > 0
                      for t in others)
        now = time.monotonic()
        if not matched:
            self._others_matched_since = None
        elif self._others_matched_since is None:
            self._others_matched_since = now
        return matched and now - self._others_matched_since >= SETTLE_S

    def discover(self) -> None:
        """Subscribe every wanted topic whose publishers are now known."""
        for topic in self.wanted:
            if topic in self.subscriptions_by_topic or (
                    topic == self.sample_topic and self.sample_last and not self._settled()):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            type_name = infos[0].topic_type
            problem = self._unrecordable(topic, {i.topic_type for i in infos})
            if problem:
                if self.skipped.get(topic) != problem:
                    self.skipped[topic] = problem
                    self.get_logger().warn(f'not recording {topic}: {problem}')
                continue
            self.skipped.pop(topic, None)
            transient = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                            for i in infos)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_ALL, depth=1000,
                reliability=(ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT),
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                            else DurabilityPolicy.VOLATILE))
            self.writer.add_topic(topic, type_name, [_bag_qos(i.qos_profile) for i in infos],
                                  rihs01=str(infos[0].topic_type_hash))

            seen = deque(maxlen=4096)
            seen_set = set()

            def store(raw, info, name=topic, seen=seen, seen_set=seen_set):
                # The same sample delivered twice (one writer, two transports) is stored once.
                key = (info['source_timestamp'], info['publication_sequence_number'])
                if key in seen_set:
                    self.duplicates += 1
                    return
                if len(seen) == seen.maxlen:
                    seen_set.discard(seen[0])
                seen.append(key)
                seen_set.add(key)
                self.writer.write(name, info['received_timestamp'], raw)
                if name == self.sample_topic:
                    self._last_stamp_ns = header_stamp_ns(raw)
            self.subscriptions_by_topic[topic] = self.create_subscription(
                message_type(type_name), topic, store, qos, raw=True)
            self.get_logger().info(f'recording {topic} [{type_name}]')
        if len(self.subscriptions_by_topic) == len(self.wanted):
            self.discovery_timer.cancel()

    @staticmethod
    def _unrecordable(topic: str, type_names) -> str:
        """Return why ``topic`` cannot be recorded (empty when it can)."""
        if len(type_names) > 1:
            return f'its publishers disagree on the type: {sorted(type_names)}'
        type_name = next(iter(type_names))
        if not known_type(type_name):
            return f'{type_name} is not a ROS 2 Jazzy type the bag can store'
        try:
            message_type(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            return f'{type_name} cannot be imported here ({exc})'
        return ''

    def publish_diagnostics(self) -> None:
        """Publish the bag path and the number of messages stored per topic."""
        values = {'bag_path': str(self.bag_path)}
        values.update({f'count.{t}': n for t, n in self.writer.counts.items()})
        # Publishers matched per topic: a volatile topic loses what comes before the match.
        values.update({f'matched.{t}': sub.get_publisher_count()
                       for t, sub in self.subscriptions_by_topic.items()})
        missing = [t for t in self.wanted
                   if t not in self.subscriptions_by_topic and t not in self.skipped]
        values['waiting_for'] = ' '.join(missing)
        values['duplicates_dropped'] = self.duplicates
        values['skipped_topics'] = len(self.skipped)
        values.update({f'skipped.{t}': why for t, why in self.skipped.items()})
        values['flushes'] = self.writer.n_flushes
        level = DiagnosticStatus.WARN if (missing or self.skipped) else DiagnosticStatus.OK
        message = 'recording'
        if self.skipped:
            message = f'not recording {sorted(self.skipped)}: type not storable'
        elif missing:
            message = f'no publisher yet for {missing}'
        self.diag_pub.publish(diagnostic_array(self, values, level, message,
                                               self._last_stamp_ns))

    def destroy_node(self):
        """Finish the bag (index and metadata.yaml), then destroy the node."""
        self.writer.close()
        counts = ', '.join(f'{t}: {n}' for t, n in self.writer.counts.items())
        self.get_logger().info(f'bag {self.bag_path} closed ({counts})')
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point: ``ros2 run lpv_ident recorder``; returns the exit status."""
    return run(RecorderNode, args)


if __name__ == '__main__':
    sys.exit(main())
