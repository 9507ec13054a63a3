"""
The fleet runner's (and the fleet benchmark's) instrument: per-engine diagnostics and latency.

:class:`FleetMonitor` is a node that is never spun: :meth:`FleetMonitor.poll` drains its
subscriptions itself (``take_message``), so the instrument costs little of the CPU it watches.
Per engine it keeps the latest diagnostics of the three roles and, with ``latency``, takes the
samples and models serialized with their message info: the DDS source timestamp of sample k
(its publication) and the reception time of model k here give the sample -> model latency,
the method of ``bench/bench_pipeline.py``. With ``forecasts`` it also counts each engine's
forecasts (the check that none is lost on the way to a consumer).
"""

from typing import Dict, List, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.ros.cdr import CdrError, JointStateReader, MultiArrayReader
from lpv_ident.ros.fleet import EngineSummary
from lpv_ident.ros.qos import MODEL_SUB_QOS, sample_sub_qos, STREAM_SUB_QOS
from lpv_ident.ros.sample_codec import SAMPLE_INDEX
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

ROLES = ('engine_simulator', 'identifier', 'predictor')


class _EngineRecord:
    """What the monitor saw of one engine."""

    def __init__(self, namespace: str):
        self.namespace = namespace
        self.diagnostics: Dict[str, Dict[str, str]] = {role: {} for role in ROLES}
        self.messages: Dict[str, str] = {}
        self.sample_pub_ns: Dict[int, int] = {}
        self.model_recv_ns: Dict[int, int] = {}
        self.forecasts = 0
        self.sample_reader = JointStateReader()
        self.model_reader = MultiArrayReader()
        self.k_offset: Optional[int] = None

    def on_diagnostics(self, msg: DiagnosticArray, _info) -> None:
        for status in msg.status:
            role = status.name.rsplit('/', 1)[-1]
            self.diagnostics[role] = {kv.key: kv.value for kv in status.values}
            self.messages[role] = status.message

    def on_sample(self, raw: bytes, info) -> None:
        names, positions, _ = self.sample_reader.read(raw)
        k = int(positions[names.index(SAMPLE_INDEX)])
        self.sample_pub_ns[k] = info['source_timestamp']

    def on_model(self, raw: bytes, info) -> None:
        dims, values = self.model_reader.read(raw)
        if self.k_offset is None:
            self.k_offset = next(d.stride for d in dims if d.label == 'k')
        self.model_recv_ns[int(values[self.k_offset])] = info['received_timestamp']

    def on_forecast(self, _raw: bytes, _info) -> None:
        self.forecasts += 1

    def count(self, role: str, key: str) -> int:
        value = self.diagnostics[role].get(key)
        return int(value) if value is not None and value.lstrip('-').isdigit() else -1

    def latency_ms(self) -> np.ndarray:
        ks = sorted(set(self.sample_pub_ns) & set(self.model_recv_ns))
        return np.array([self.model_recv_ns[k] - self.sample_pub_ns[k] for k in ks],
                        dtype=np.float64) / 1e6


class FleetMonitor(Node):
    """Follow every engine of a fleet through its diagnostics (and its samples and models)."""

    def __init__(self, namespaces: Sequence[str], latency: bool = True,
                 forecasts: bool = False, horizon: int = 5, name: str = 'fleet_monitor',
                 **kwargs):
        super().__init__(name, **kwargs)
        self.horizon = horizon
        #: Messages on a watched topic that are not what the fleet nodes send (skipped).
        self.foreign = 0
        self.engines: List[_EngineRecord] = []
        self._takers = []
        for namespace in namespaces:
            record = _EngineRecord(namespace)
            self.engines.append(record)
            self._add(DiagnosticArray, f'{namespace}/diagnostics', record.on_diagnostics, 10)
            if latency:
                self._add(JointState, f'{namespace}/sample', record.on_sample, sample_sub_qos(),
                          raw=True)
                self._add(Float64MultiArray, f'{namespace}/model', record.on_model,
                          MODEL_SUB_QOS, raw=True)
            if forecasts:
                self._add(JointTrajectory, f'{namespace}/forecast', record.on_forecast,
                          STREAM_SUB_QOS, raw=True)

    def _add(self, msg_type, topic: str, handler, qos, raw: bool = False) -> None:
        sub = self.create_subscription(msg_type, topic, lambda *_: None, qos, raw=raw)
        self._takers.append((sub, handler))

    def poll(self) -> int:
        """Take every waiting message of every subscription; return how many were taken."""
        taken = 0
        for sub, handler in self._takers:
            with sub.handle:
                while True:
                    item = sub.handle.take_message(sub.msg_type, sub.raw)
                    if item is None:
                        break
                    try:
                        handler(*item)
                    except (CdrError, ValueError, IndexError, StopIteration):
                        self.foreign += 1     # not a message of ours: skipped, counted
                    taken += 1
        return taken

    def sample_readers(self) -> int:
        """Return the fewest subscriptions any engine's sample topic has in the graph now."""
        return min(self.count_subscribers(self.resolve_topic_name(f'{r.namespace}/sample'))
                   for r in self.engines)

    def matched(self, sample_readers: int, model_readers: int,
                consumers: Sequence[str] = ()) -> bool:
        """
        Return whether every engine's topics are wired up in the ROS graph.

        ``sample_readers`` subscriptions on each sample topic (identifier, predictor, this
        monitor when it measures latency), among them a node named after each of
        ``consumers`` (``fleet_identifier``, ``fleet_predictor``: another reader, such as a
        remote consumer, does not stand in for them), a model publisher and ``model_readers``
        model subscriptions: then no early model waits for discovery (which would show as
        latency).
        """
        for record in self.engines:
            sample = self.resolve_topic_name(f'{record.namespace}/sample')
            model = self.resolve_topic_name(f'{record.namespace}/model')
            if (self.count_subscribers(sample) < sample_readers
                    or self.count_publishers(model) < 1
                    or self.count_subscribers(model) < model_readers):
                return False
            if consumers:
                names = [info.node_name for info in self.get_subscriptions_info_by_topic(
                    sample)]
                if not all(any(n.startswith(role) for n in names) for role in consumers):
                    return False
        return True

    def engine_done(self, record: _EngineRecord) -> bool:
        """Return whether the engine's simulator is done and its samples and models handled."""
        if record.messages.get('engine_simulator') != 'done':
            return False
        total = record.count('engine_simulator', 'samples_published')
        forecasts = record.count('predictor', 'forecasts')
        return (record.count('identifier', 'messages') == total
                and record.count('predictor', 'samples') == total
                and forecasts == record.count('identifier', 'models')
                and record.count('predictor', 'errors_scored') >= forecasts - self.horizon)

    def done(self) -> bool:
        """Return whether every engine is done."""
        return all(self.engine_done(record) for record in self.engines)

    def summaries(self) -> List[EngineSummary]:
        """One summary per engine, latency included when measured."""
        out = []
        for record in self.engines:
            summary = EngineSummary.from_diagnostics(
                record.namespace, *(record.diagnostics[role] for role in ROLES))
            if record.model_recv_ns:
                summary.latency_ms = record.latency_ms()
            out.append(summary)
        return out

    def status_line(self, elapsed_s: float) -> str:
        """One line of live status over the fleet."""
        def total(role, key):
            return sum(max(0, r.count(role, key)) for r in self.engines)
        done = sum(self.engine_done(r) for r in self.engines)
        return (f'[{elapsed_s:6.1f} s] engines {len(self.engines)} ({done} done)  samples '
                f'{total("engine_simulator", "samples_published")}  models '
                f'{total("identifier", "models")}  forecasts {total("predictor", "forecasts")}'
                f'  rejected {total("identifier", "rejected_total")}')
