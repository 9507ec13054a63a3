"""
Benchmark of the node suite in separate processes: sample rate, loss and latency.

For each sample rate the engine simulator, identifier and predictor run as separate processes
(the simulator paced at rate / 50 Hz x real time). This process subscribes to the samples and
the models and records, per sample k, the publication time of the sample (DDS source
timestamp) and the reception time of sample k and of model k here. It reports

- loss: samples the identifier did not process, models the predictor did not receive (from
  their diagnostics), samples/models missing here;
- latency p50/p99 of sample publication -> model reception (simulator -> identifier -> here)
  and of sample publication -> sample reception here (one raw hop);
- CPU time per sample of every process (user + system, /proc), from the first sample on.

Every rate runs twice: every process (this probe too) on rclpy's EventsExecutor, the suite's
default, and on the SingleThreadedExecutor, the baseline measured in the same process; the last
columns are the ratios events / single. Target (issue 4): 1 kHz with zero loss and p99 <= 5 ms.
Usage::

    python bench/bench_pipeline.py [--rates 250 500 1000 2000] [--seconds 3]
"""

import argparse
import os
from pathlib import Path
import resource
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from lpv_ident.ros.model_codec import parse_layout  # noqa: E402,I100,I202
from lpv_ident.ros.node_main import EXECUTOR_ENV  # noqa: E402
from lpv_ident.ros.qos import sample_sub_qos  # noqa: E402
from lpv_ident.ros.runner import stop_process  # noqa: E402

POLL_S = 0.002
QOS_TL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Probe(Node):
    """
    Record publication and reception times of samples and models, without an executor.

    The probe is the instrument and shares the 2 cores with the suite, so it stays light: it
    drains its subscriptions itself (``take_message``, every POLL_S) instead of spinning an
    executor, and takes the times from the middleware's message info (DDS source timestamp of
    the publisher, reception timestamp of this reader), so its own polling delay is not counted.
    """

    def __init__(self, context):
        super().__init__('bench_probe', context=context)
        self.sample_pub_ns = {}
        self.sample_recv_ns = {}
        self.model_recv_ns = {}
        self.diagnostics = {}
        self._k_offset = None
        # The sample stream is volatile (docs/ros_interface.md); models are transient local.
        self.sample_sub = self.create_subscription(JointState, 'sample', self.on_sample,
                                                   sample_sub_qos())
        self.model_sub = self.create_subscription(Float64MultiArray, 'model', self.on_model,
                                                  QOS_TL)
        self.diag_sub = self.create_subscription(DiagnosticArray, 'diagnostics', self.on_diag,
                                                 10)

    def poll(self) -> None:
        """Take every message waiting on the three subscriptions."""
        for sub in (self.sample_sub, self.model_sub, self.diag_sub):
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    sub.callback(*taken)

    def on_sample(self, msg, info):
        """Record when sample k was published and received."""
        k = int(msg.position[0])
        self.sample_pub_ns[k] = info['source_timestamp']
        self.sample_recv_ns[k] = info['received_timestamp']

    def on_model(self, msg, info):
        """Record when model k was received."""
        if self._k_offset is None:
            self._k_offset = next(s.offset for s in parse_layout(msg.layout.dim) if s.name == 'k')
        self.model_recv_ns[int(msg.data[self._k_offset])] = info['received_timestamp']

    def on_diag(self, msg, _info):
        """Keep the latest diagnostics per node."""
        for status in msg.status:
            self.diagnostics[status.name.rsplit('/', 1)[-1]] = {
                kv.key: kv.value for kv in status.values}


NODES = ('engine_simulator', 'identifier', 'predictor')


def start(module, domain, executor, args):
    """Start a node process on ``domain`` spinning on ``executor`` (events or single)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(REPO), **{EXECUTOR_ENV: executor})
    cmd = [sys.executable, '-m', f'lpv_ident.ros.nodes.{module}', '--ros-args', *args]
    return subprocess.Popen(cmd, env=env, cwd=str(REPO), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def cpu_s(pid=None) -> float:
    """Return the user + system CPU seconds of process ``pid`` (None: this process)."""
    if pid is None:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def cpu_all(procs) -> dict:
    """CPU seconds of the node processes and of this probe."""
    out = {name: cpu_s(proc.pid) for name, proc in procs.items()}
    out['probe'] = cpu_s()
    return out


def wait_matched(probe, procs) -> None:
    """Spin until the model stream is matched here and at the predictor, samples by all 3."""
    deadline = time.monotonic() + 60.0
    while (probe.model_sub.get_publisher_count() < 1 or probe.count_subscribers('model') < 2
           or probe.count_subscribers('sample') < 3):
        if time.monotonic() > deadline or any(p.poll() is not None for p in procs.values()):
            raise RuntimeError('identifier/predictor did not come up')
        time.sleep(0.05)


def run_rate(rate_hz: float, seconds: float, domain: int, executor_kind: str) -> dict:
    """One run at ``rate_hz``, every process on ``executor_kind``; return loss, latency, CPU."""
    n = int(rate_hz * seconds)
    duration_s = (n - 1) * 0.02
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    probe = Probe(context)
    config = str(REPO / 'config')
    procs = {'identifier': start('identifier_node', domain, executor_kind, [
                 '--params-file', f'{config}/identifier.yaml',
                 '-p', 'publish_prior_error:=false']),
             'predictor': start('predictor_node', domain, executor_kind, [
                 '--params-file', f'{config}/predictor.yaml'])}
    cpu_start = cpu_end = None
    try:
        wait_matched(probe, procs)
        procs['engine_simulator'] = start('engine_simulator_node', domain, executor_kind, [
            '--params-file', f'{config}/engine_simulator.yaml', '-p', f'duration_s:={duration_s}',
            '-p', f'speed_up:={rate_hz / 50.0}', '-p', 'wait_for_subscribers:=3',
            '-p', 'publish_signals:=false'])
        deadline = time.monotonic() + seconds + 90.0
        while time.monotonic() < deadline:
            probe.poll()
            time.sleep(POLL_S)
            if cpu_start is None and probe.sample_recv_ns:
                cpu_start = cpu_all(procs)
            ident = probe.diagnostics.get('identifier', {})
            pred = probe.diagnostics.get('predictor', {})
            # product mode (config/identifier.yaml) gives a model of every sample, the first
            # one included (its persistence prior)
            if (len(probe.model_recv_ns) >= n and ident.get('messages') == str(n)
                    and pred.get('models') == str(n)):
                break
        cpu_end = cpu_all({k: p for k, p in procs.items() if p.poll() is None})
    finally:
        for proc in reversed(list(procs.values())):
            stop_process(proc)
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    ks = sorted(set(probe.sample_pub_ns) & set(probe.model_recv_ns))
    model_lat = np.array([probe.model_recv_ns[k] - probe.sample_pub_ns[k] for k in ks]) / 1e6
    hop_lat = np.array([probe.sample_recv_ns[k] - probe.sample_pub_ns[k]
                        for k in probe.sample_pub_ns]) / 1e6
    ident = probe.diagnostics.get('identifier', {})
    pred = probe.diagnostics.get('predictor', {})
    cpu_us = {name: (cpu_end[name] - cpu_start[name]) / n * 1e6
              if cpu_start and name in cpu_end else float('nan')
              for name in (*NODES, 'probe')}
    return {'rate_hz': rate_hz, 'n': n,
            'lost': (n - int(ident.get('messages', 0)), n - int(pred.get('models', 0)),
                     n - len(probe.sample_recv_ns), n - len(probe.model_recv_ns)),
            'model_p50': float(np.percentile(model_lat, 50)) if ks else float('nan'),
            'model_p99': float(np.percentile(model_lat, 99)) if ks else float('nan'),
            'hop_p50': float(np.percentile(hop_lat, 50)) if hop_lat.size else float('nan'),
            'hop_p99': float(np.percentile(hop_lat, 99)) if hop_lat.size else float('nan'),
            'cpu_us': cpu_us, 'k': np.array(ks), 'model_lat_ms': model_lat}


def row(kind: str, r: dict) -> str:
    """One table line."""
    cpu = '/'.join(f'{r["cpu_us"][name]:.0f}' for name in (*NODES, 'probe'))
    return (f'{r["rate_hz"]:7.0f}  {kind:6s}  {r["n"]:6d}  {"/".join(map(str, r["lost"])):>13s}  '
            f'{r["model_p50"]:7.2f} / {r["model_p99"]:7.2f}  '
            f'{r["hop_p50"]:6.2f} / {r["hop_p99"]:6.2f}  {cpu:>19s}')


def main(argv=None) -> int:
    """Sweep the rates on both executors and print the table."""
    parser = argparse.ArgumentParser(description='node suite rate / loss / latency benchmark')
    parser.add_argument('--rates', type=float, nargs='+', default=[250, 500, 1000, 2000])
    parser.add_argument('--seconds', type=float, default=3.0, help='wall seconds per rate')
    parser.add_argument('--domain-id', type=int, default=1 + os.getpid() % 200)
    parser.add_argument('--dump', default='', help='write k, latency (ms) per run to this dir')
    parser.add_argument('--executors', nargs='+', default=['single', 'events'],
                        choices=('single', 'events'))
    args = parser.parse_args(argv)
    print('lost = identifier samples / predictor models / samples here / models here; '
          'CPU us per sample = simulator/identifier/predictor/probe')
    print('rate_hz  exec   samples           lost  sample->model p50/p99 ms  '
          'raw hop p50/p99 ms   CPU us/sample     events/single: p99  CPU(ident+pred)')
    best = {}
    for rate in args.rates:
        results = {kind: run_rate(rate, args.seconds, args.domain_id, kind)
                   for kind in args.executors}
        for kind, r in results.items():
            if args.dump:
                Path(args.dump).mkdir(parents=True, exist_ok=True)
                np.savetxt(Path(args.dump) / f'latency_{rate:g}hz_{kind}.csv',
                           np.column_stack([r['k'], r['model_lat_ms']]), delimiter=',',
                           header='k,sample_to_model_ms', fmt=['%d', '%.4f'])
            line = row(kind, r)
            if kind == 'events' and 'single' in results:
                ev, si = r, results['single']
                cpu_ratio = ((ev['cpu_us']['identifier'] + ev['cpu_us']['predictor'])
                             / (si['cpu_us']['identifier'] + si['cpu_us']['predictor']))
                line += f'   {ev["model_p99"] / si["model_p99"]:6.3f}x  {cpu_ratio:6.3f}x'
            print(line, flush=True)
            if not any(r['lost']) and r['model_p99'] <= 5.0:
                best[kind] = rate
    for kind in ('events', 'single'):
        print(f'{kind}: highest rate with zero loss and p99 <= 5 ms: '
              f'{best.get(kind, "none")} Hz (target 1000 Hz)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
