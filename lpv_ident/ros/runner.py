"""
Run the whole node suite: engine simulator -> identifier -> predictor (-> recorder).

Separate processes by default (``--single-process`` puts every node on one executor). The
runner itself is a small monitor node: it prints a short live status and, at the end, a summary
(samples, models, forecasts, forecast errors per output, and every loss: samples lost
upstream, models not forecast, forecasts not scored). Ctrl-C (SIGINT) or SIGTERM stops the
nodes in order, simulator first and recorder last, so that a bag is always complete; a signal
during start-up starts nothing more. The runner and its nodes use ROS_DOMAIN_ID (or
``--domain-id``) and ROS_AUTOMATIC_DISCOVERY_RANGE (LOCALHOST unless set); each node runs in
its own SROS2 enclave ``/lpv_ident/<node>`` (docs/security.md). Its temporary files (the
parameter overrides, the MPC's trained state) live in one directory under TMPDIR, removed at
the end whatever happens.

Example (the default scenario, 180 s of flight at 10x real time, about 25 s)::

    python -m lpv_ident.ros.runner
    python -m lpv_ident.ros.runner --altitude 2000 --noise --bag bags/run1 --namespace /engine1
"""

import argparse
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.ros.node_main import make_executor
from lpv_ident.ros.qos import STREAM_SUB_QOS
from lpv_ident.ros.stages import ErrorStats
from lpv_ident.utils.resources import config_dir
from lpv_ident.utils.stop_signals import STOP
from lpv_ident.utils.validation import InputError
import numpy as np
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
import yaml

NODES = ('engine_simulator', 'identifier', 'predictor', 'recorder', 'mpc_controller')
MODULES = {'engine_simulator': 'lpv_ident.ros.nodes.engine_simulator_node',
           'identifier': 'lpv_ident.ros.nodes.identifier_node',
           'predictor': 'lpv_ident.ros.nodes.predictor_node',
           'recorder': 'lpv_ident.ros.nodes.recorder_node',
           'mpc_controller': 'lpv_ident.ros.nodes.mpc_controller_node'}
#: SROS2 enclave of each node process (security/lpv_ident.policy.xml), of the runner's monitor
#: and of everything in one process (--single-process).
ENCLAVE_ROOT = '/lpv_ident'
MONITOR_ENCLAVE = f'{ENCLAVE_ROOT}/suite_monitor'
SINGLE_PROCESS_ENCLAVE = f'{ENCLAVE_ROOT}/run_pipeline'
#: Longest the runner waits, once the nodes are done, for the recorder to store the rest (s).
RECORDER_CATCH_UP_S = 15.0
#: Largest ROS_DOMAIN_ID whose ports Fast DDS can compute (the default port mapping).
MAX_DOMAIN_ID = 232
BASE_FILES = {'engine_simulator': ('engine_simulator.yaml', 'engine_simulator_node.yaml'),
              'identifier': ('identifier.yaml', 'identifier_node.yaml'),
              'predictor': ('predictor.yaml',),
              'recorder': ('recorder.yaml',),
              'mpc_controller': ('mpc_controller.yaml',)}
#: With --mpc: the identifier's overlay for models that drive the MPC (the load as input,
#: least squares; lpv_ident.mpc.closed_loop.for_mpc_loop).
MPC_IDENTIFIER_FILE = 'identifier_mpc.yaml'
#: With --mpc: wall-clock seconds without a fuel command before the simulator's governor
#: takes over (the simulator's fuel_command_timeout_s is in simulated seconds).
MPC_SILENCE_WALL_S = 0.5


def _stop_with_parent() -> None:
    """In a node process (Linux): receive SIGINT when the runner dies, even by SIGKILL."""
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, int(signal.SIGINT))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """Stop a node process with SIGINT (a clean shutdown), kill it after ``timeout_s``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


class Monitor(Node):
    """
    Follow the suite through the nodes' diagnostics; accumulate the error statistics.

    Counts come from the diagnostics (1 Hz) so that the monitor stays light: it subscribes to
    the forecast and a-priori error topics only, never to the samples or models.
    """

    def __init__(self, horizon: int, watch_np: bool = False, **kwargs):
        super().__init__('suite_monitor', **kwargs)
        self.horizon = horizon
        self.np_max_dev_pct: Optional[float] = None
        if watch_np:   # with the MPC in the loop: how well np is held at 100 %
            self.create_subscription(Float64, 'signals/np_pct', self.on_np, STREAM_SUB_QOS)
        self.forecast_errors: Optional[ErrorStats] = None
        self.prior_errors: Optional[ErrorStats] = None
        self.diagnostics: Dict[str, Dict[str, str]] = {}
        self.messages: Dict[str, str] = {}
        self._progress: tuple = ()
        self.progress_at = time.monotonic()
        self.error_sub = self.create_subscription(JointState, 'forecast_error', self.on_error,
                                                  STREAM_SUB_QOS)
        self.prior_sub = self.create_subscription(JointState, 'prior_error', self.on_prior,
                                                  STREAM_SUB_QOS)
        self.create_subscription(DiagnosticArray, 'diagnostics', self.on_diagnostics, 10)

    def on_np(self, msg: Float64) -> None:
        """Track the largest |np - 100 %| seen."""
        deviation = abs(msg.data - 100.0)
        self.np_max_dev_pct = max(deviation, self.np_max_dev_pct or 0.0)

    def on_error(self, msg: JointState) -> None:
        """Account a realized k+p forecast error."""
        if self.forecast_errors is None:
            self.forecast_errors = ErrorStats(list(msg.name[2:]))
        self.forecast_errors.add(np.asarray(msg.position[2:]))

    def on_prior(self, msg: JointState) -> None:
        """Account an a-priori one-step error of the identifier (Eq. 15)."""
        if self.prior_errors is None:
            self.prior_errors = ErrorStats(list(msg.name[1:]))
        self.prior_errors.add(np.asarray(msg.position[1:]))

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Keep the latest key/values of every reporting node."""
        for status in msg.status:
            name = status.name.rsplit('/', 1)[-1]
            self.diagnostics[name] = {kv.key: kv.value for kv in status.values}
            self.messages[name] = status.message
        progress = tuple(self.count(node, key) for node, key in self.PROGRESS)
        if progress != self._progress:
            self._progress, self.progress_at = progress, time.monotonic()

    def count(self, node: str, key: str) -> int:
        """Return an integer counter from a node's latest diagnostics (-1 when unknown)."""
        value = self.diagnostics.get(node, {}).get(key)
        return int(value) if value is not None and value.lstrip('-').isdigit() else -1

    def matched(self) -> bool:
        """Return whether both error topics have a matched publisher (so none is missed)."""
        return (self.error_sub.get_publisher_count() > 0
                and self.prior_sub.get_publisher_count() > 0)

    #: Counters whose standing still says the suite has nothing left in flight.
    PROGRESS = (('identifier', 'messages'), ('identifier', 'models'), ('predictor', 'samples'),
                ('predictor', 'models'), ('predictor', 'forecasts'),
                ('predictor', 'errors_scored'))
    #: With losses the counts never add up: done once nothing moved for this long (s).
    SETTLE_S = 3.0

    def nodes_done(self) -> bool:
        """Return whether the simulator is done and every sample, model and forecast handled."""
        if self.messages.get('engine_simulator') != 'done':
            return False
        total = self.count('engine_simulator', 'samples_total')
        forecasts = self.count('predictor', 'forecasts')
        if (self.count('identifier', 'messages') == total
                and self.count('predictor', 'samples') == total
                and forecasts == self.count('identifier', 'models')
                and self.count('predictor', 'errors_scored') >= forecasts - self.horizon):
            return True
        return time.monotonic() - self.progress_at > self.SETTLE_S

    #: What the recorder must have stored of each topic: (node, counter) of its producer.
    RECORDED_FROM = {'sample': ('engine_simulator', 'samples_published'),
                     'model': ('identifier', 'models'), 'forecast': ('predictor', 'forecasts'),
                     'forecast_error': ('predictor', 'errors_scored')}

    def recorder_caught_up(self) -> bool:
        """Return whether the recorder stored as many messages as were published, per topic."""
        recorder = self.diagnostics.get('recorder')
        if recorder is None:
            return False
        for topic, (node, key) in self.RECORDED_FROM.items():
            stored = recorder.get('count.' + self.resolve_topic_name(topic))
            if stored is not None and int(stored) < self.count(node, key):
                return False
        return True

    def all_received(self) -> bool:
        """Return whether this monitor has every error the predictor reports as scored."""
        return (self.forecast_errors is not None and self.forecast_errors.count
                >= self.count('predictor', 'errors_scored'))

    def status_line(self, elapsed_s: float) -> str:
        """One line of live status."""
        sim = self.diagnostics.get('engine_simulator', {})
        worst = ''
        if self.forecast_errors is not None:
            worst = '  max |e| k+{}: '.format(self.horizon) + ' '.join(
                f'{n} {x:.3f}%' for n, x in zip(self.forecast_errors.names,
                                                self.forecast_errors.max_abs))
        scored = 0 if self.forecast_errors is None else self.forecast_errors.count
        return (f'[{elapsed_s:6.1f} s] sim t={sim.get("t_s", "?")} s  samples '
                f'{max(0, self.count("engine_simulator", "samples_published"))}  models '
                f'{max(0, self.count("identifier", "models"))}  errors {scored}{worst}')


def parse_args(argv=None) -> argparse.Namespace:
    """Command-line arguments of the runner."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--scenario', default='figure3',
                        help='figure3 | fuel_steps | a CSV/YAML profile (default figure3)')
    parser.add_argument('--altitude', type=float, default=0.0, help='altitude, m')
    parser.add_argument('--noise', action='store_true', help='measurement noise on')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='simulated seconds (0 = the whole scenario)')
    parser.add_argument('--speed-up', type=float, default=None,
                        help='simulated seconds per wall-clock second (default 10; 2 with '
                             '--mpc, whose node needs the time)')
    parser.add_argument('--horizon', type=int, default=5, help='forecast steps ahead')
    parser.add_argument('--bag', default='', help='record the suite topics to this bag')
    parser.add_argument('--storage', default='mcap', choices=('mcap', 'sqlite3'))
    parser.add_argument('--namespace', default='', help='e.g. /engine1')
    parser.add_argument('--domain-id', type=int, default=None,
                        help="ROS_DOMAIN_ID (default: the environment's, else 0)")
    parser.add_argument('--single-process', action='store_true',
                        help='all nodes in this process on one executor')
    parser.add_argument('--executor', default='multi', choices=('multi', 'single'),
                        help='executor of --single-process (default multi-threaded)')
    parser.add_argument('--use-sim-time', action='store_true',
                        help='simulator publishes /clock, the other nodes use it')
    parser.add_argument('--status-period', type=float, default=1.0, help='live status, s')
    parser.add_argument('--timeout', type=float, default=600.0,
                        help='give up after this many wall-clock seconds')
    parser.add_argument('--quiet', action='store_true', help='no live status')
    parser.add_argument('--mpc', action='store_true',
                        help='MPC in the loop: the simulator takes its fuel flow from the '
                             'mpc_controller node (governor as fallback)')
    parser.add_argument('--identifier-state', default='',
                        help='identifier state file to start from (with --mpc the default is '
                             'a fresh identification flight, see docs/mpc.md)')
    args = parser.parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        parser.error(f'--domain-id must be in [0, {MAX_DOMAIN_ID}]')
    if args.speed_up is None:
        args.speed_up = 2.0 if args.mpc else 10.0
    if args.speed_up <= 0:
        parser.error('--speed-up must be > 0')
    if args.horizon < 1:
        parser.error('--horizon must be >= 1')
    return args


def overrides(args, n_consumers: int) -> dict:
    """Per-node parameters the runner sets on top of the config files."""
    sim = {'scenario': args.scenario, 'altitude_m': float(args.altitude),
           'noise': bool(args.noise), 'duration_s': float(args.duration),
           'speed_up': float(args.speed_up), 'wait_for_subscribers': n_consumers,
           'publish_clock': bool(args.use_sim_time)}
    params = {'engine_simulator': sim, 'identifier': {}, 'predictor': {'horizon': args.horizon}}
    if args.identifier_state:
        params['identifier']['state_file'] = str(Path(args.identifier_state).resolve())
    if args.mpc:
        sim['mode'] = 'external'
        # The controller's silence limit in wall-clock time, whatever the speed-up: four or five
        # node processes starting on shared cores can delay the first commands by a few tenths of a
        # second, which at 2x real time is more than the default 0.5 simulated seconds.
        sim['fuel_command_timeout_s'] = MPC_SILENCE_WALL_S * max(1.0, float(args.speed_up))
        params['mpc_controller'] = {}
    if args.bag:
        params['recorder'] = {'bag_path': str(Path(args.bag).resolve()),
                              'storage': args.storage, 'sample_last': True}
    if args.use_sim_time:
        for name in ('identifier', 'predictor', 'recorder', 'mpc_controller'):
            if name in params:
                params[name]['use_sim_time'] = True
    # '/**/name' matches the node in any namespace (a plain 'name' key only matches '/name').
    return {f'/**/{name}': {'ros__parameters': values} for name, values in params.items()}


class Suite:
    """The started nodes (processes or in-process objects) and the monitor."""

    def __init__(self, args, workdir: Path):
        self.args = args
        self.names = [n for n in NODES if (n != 'recorder' or args.bag)
                      and (n != 'mpc_controller' or args.mpc)]
        # Consumers the simulator waits for: identifier, predictor (+ recorder).
        consumers = len(self.names) - 1
        self.params_file = workdir / 'overrides.yaml'
        self.params_file.write_text(yaml.safe_dump(overrides(args, consumers)),
                                    encoding='utf-8')
        self.env = discovery_environment(args)
        # The runner's own participant follows the same discovery rules as its nodes.
        os.environ.update({key: self.env[key] for key in DISCOVERY_VARIABLES})
        self.processes: Dict[str, subprocess.Popen] = {}
        self.not_started: List[str] = []
        self.nodes: List[Node] = []
        self.context = rclpy.Context()
        domain = int(self.env['ROS_DOMAIN_ID'])
        ros_args = ['--ros-args', '--enclave', MONITOR_ENCLAVE]
        if args.namespace:
            ros_args += ['-r', f'__ns:={args.namespace}']
        try:
            if args.single_process:
                rclpy.init(args=['runner', *self._ros_args(self.names),
                                 '--enclave', SINGLE_PROCESS_ENCLAVE],
                           context=self.context, domain_id=domain)
            else:
                rclpy.init(args=['runner', *ros_args], context=self.context, domain_id=domain)
        except _rclpy.RCLError as exc:
            raise InputError(f'cannot start ROS: {str(exc).splitlines()[0]}') from exc
        self.monitor = Monitor(args.horizon, watch_np=args.mpc, context=self.context)
        if args.single_process:
            # The recorder needs message info, which the EventsExecutor does not deliver.
            executor_class = (MultiThreadedExecutor if args.executor == 'multi'
                              else SingleThreadedExecutor)
            self.executor = executor_class(context=self.context)
        else:
            self.executor = make_executor(context=self.context)
        self.executor.add_node(self.monitor)

    def _ros_args(self, names) -> List[str]:
        out = ['--ros-args']
        for name in names:
            files = BASE_FILES[name] + ((MPC_IDENTIFIER_FILE,) if (
                name == 'identifier' and self.args.mpc) else ())
            for file_name in files:
                out += ['--params-file', str(config_dir() / file_name)]
        out += ['--params-file', str(self.params_file)]
        if self.args.namespace:
            out += ['-r', f'__ns:={self.args.namespace}']
        return out

    def start(self) -> None:
        """Start every node: consumers first, the simulator last; none after a signal."""
        order = [n for n in self.names if n != 'engine_simulator'] + ['engine_simulator']
        self.not_started = list(order)
        if self.args.single_process:
            from lpv_ident.ros.nodes.engine_simulator_node import EngineSimulatorNode
            from lpv_ident.ros.nodes.identifier_node import IdentifierNode
            from lpv_ident.ros.nodes.mpc_controller_node import MPCControllerNode
            from lpv_ident.ros.nodes.predictor_node import PredictorNode
            from lpv_ident.ros.nodes.recorder_node import RecorderNode
            classes = {'engine_simulator': EngineSimulatorNode, 'identifier': IdentifierNode,
                       'predictor': PredictorNode, 'recorder': RecorderNode,
                       'mpc_controller': MPCControllerNode}
            for name in order:
                if name == 'engine_simulator':
                    self._wait_matched()
                if STOP.requested:
                    return
                node = classes[name](context=self.context)
                self.nodes.append(node)
                self.executor.add_node(node)
                self.not_started.remove(name)
            return
        for name in order:
            if name == 'engine_simulator':
                self._wait_matched()
            if STOP.requested:
                return
            cmd = [sys.executable, '-m', MODULES[name], *self._ros_args([name]),
                   '--enclave', f'{ENCLAVE_ROOT}/{name}']
            self.processes[name] = subprocess.Popen(cmd, env=self.env, start_new_session=True,
                                                    preexec_fn=_stop_with_parent)
            self.not_started.remove(name)

    def wait_up(self, timeout_s: float = 20.0) -> None:
        """
        Spin until every started node process is up (or exited, or ``timeout_s`` passed).

        Up means spinning: its first diagnostics arrived. A node merely visible in the graph
        may still be starting (compiling its kernels), and a signal then would cut it short.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            waiting = [name for name, proc in self.processes.items()
                       if proc.poll() is None and name not in self.monitor.diagnostics]
            if not waiting:
                return
            self.executor.spin_once(timeout_sec=0.05)

    def _wait_matched(self, timeout_s: float = 120.0) -> None:
        """Spin the monitor until the identifier's and predictor's outputs reach it."""
        deadline = time.monotonic() + timeout_s
        while not self.monitor.matched() and not STOP.requested:
            problem = self.failed()
            if problem or time.monotonic() > deadline:
                raise InputError(problem or 'identifier/predictor outputs never matched')
            self.executor.spin_once(timeout_sec=0.05)

    def failed(self) -> Optional[str]:
        """Return a message if a node process died."""
        for name, proc in self.processes.items():
            code = proc.poll()
            if code is not None:
                return f'{name} exited with status {code}'
        return None

    def stop(self) -> Dict[str, int]:
        """Stop the nodes in order (simulator first, recorder last); return exit statuses."""
        codes = {}
        order = ['engine_simulator', 'mpc_controller', 'identifier', 'predictor', 'recorder']
        for name in order:
            proc = self.processes.get(name)
            if proc is not None:
                codes[name] = stop_process(proc)
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.remove_node(self.monitor)
        self.monitor.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)
        return codes


#: Environment variables that decide who a participant can discover and be discovered by.
DISCOVERY_VARIABLES = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')


def discovery_environment(args) -> Dict[str, str]:
    """
    Return the environment of the suite's processes: domain and discovery range settled.

    ``--domain-id`` wins over ROS_DOMAIN_ID (default 0); ROS_AUTOMATIC_DISCOVERY_RANGE is
    kept when set, else LOCALHOST (nothing beyond this machine discovers the suite).
    """
    env = dict(os.environ)
    if args.domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(args.domain_id)
    env.setdefault('ROS_DOMAIN_ID', '0')
    if not env['ROS_DOMAIN_ID'].isdigit() or int(env['ROS_DOMAIN_ID']) > MAX_DOMAIN_ID:
        raise InputError(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']!r}: must be an integer in "
                         f'[0, {MAX_DOMAIN_ID}]')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or (
        'LOCALHOST')
    return env


def bag_counts(path: Path) -> Dict[str, int]:
    """Return the message count per topic from a closed bag's metadata.yaml ({} if absent)."""
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text(encoding='utf-8'))
    except OSError:
        return {}
    topics = info['rosbag2_bagfile_information']['topics_with_message_count']
    return {t['topic_metadata']['name']: int(t['message_count']) for t in topics}


def exit_status_text(code: int) -> str:
    """Describe a node's exit status for the summary."""
    if code == 0:
        return 'clean'
    if code < 0:
        return f'killed by signal {-code} ({signal.Signals(-code).name})'
    return f'exit status {code}'


def losses(monitor: Monitor) -> List[str]:
    """Lines accounting for every sample, model and forecast lost on the way (diagnostics)."""
    ident = monitor.diagnostics.get('identifier', {})
    pred = monitor.diagnostics.get('predictor', {})

    def value(source, key, default='?'):
        return source.get(key, default)

    def reasons(source, prefix):
        found = {k[len(prefix) + 1:]: v for k, v in source.items()
                 if k.startswith(prefix + '.')}
        return f' {found}' if found else ''
    published = monitor.count('engine_simulator', 'samples_published')
    received = monitor.count('identifier', 'messages')
    models = monitor.count('identifier', 'models')
    got_models = monitor.count('predictor', 'loss.models_received')
    scored = monitor.count('predictor', 'errors_scored')
    heard = 0 if monitor.forecast_errors is None else monitor.forecast_errors.count
    rejected = {k[9:]: v for k, v in ident.items() if k.startswith('rejected.')}
    lines = [f'losses: samples published {published}, reached the identifier {received} '
             f'(lost upstream {value(ident, "samples_missing")} in gaps, largest '
             f'{value(ident, "largest_gap")}), rejected {value(ident, "rejected_total")}'
             f'{" " + str(rejected) if rejected else ""}, held at the end '
             f'{value(ident, "held")}, resyncs {value(ident, "resyncs")}, stream switches '
             f'{value(ident, "stream_switches")}',
             f'  models published {models}, reached the predictor {got_models}, not forecast '
             f'{value(pred, "loss.models_dropped")}{reasons(pred, "loss.models_dropped")}, '
             f'waiting at the end {value(pred, "loss.models_waiting")}',
             f'  forecasts {value(pred, "forecasts")}: scored {scored}, not scored '
             f'{value(pred, "loss.forecasts_unscored")}'
             f'{reasons(pred, "loss.forecasts_unscored")}, pending at the end '
             f'{value(pred, "loss.forecasts_pending")} (the last horizon); forecast errors '
             f'heard by this monitor {heard} of {scored}']
    return lines


def summary(monitor: Monitor, elapsed_s: float, codes: Dict[str, int], args,
            not_started=()) -> str:
    """Readable final report."""
    lines = ['', '=== lpv_ident suite summary ===',
             f'wall time {elapsed_s:.1f} s; samples '
             f'{monitor.count("engine_simulator", "samples_published")}, models '
             f'{monitor.count("identifier", "models")}, forecasts '
             f'{monitor.count("predictor", "forecasts")}, forecasts scored '
             f'{monitor.count("predictor", "errors_scored")}']
    ident = monitor.diagnostics.get('identifier', {})
    if ident:
        lines.append(f'identifier: {ident.get("updates", "?")} weight updates, '
                     f'{ident.get("rejected_total", "?")} samples rejected, P positive '
                     f'definite: {ident.get("P.positive_definite", "?")}')
    lines += losses(monitor)
    if monitor.forecast_errors is not None:
        lines.append(f'k+{args.horizon} forecast error, relative (Eq. 20 forecast, inputs held '
                     f'at u(k)), {monitor.forecast_errors.count} forecasts:')
        lines.append(monitor.forecast_errors.table())
    if monitor.prior_errors is not None:
        lines.append(f'one-step a-priori error of the identifier (Eq. 15), '
                     f'{monitor.prior_errors.count} pairs:')
        lines.append(monitor.prior_errors.table())
    if args.bag:
        counts = ', '.join(f'{topic} {n}' for topic, n in bag_counts(Path(args.bag)).items())
        lines.append(f'bag {args.bag} ({args.storage}): {counts or "no metadata"}')
    if args.mpc:
        mpc = monitor.diagnostics.get('mpc_controller', {})
        sim = monitor.diagnostics.get('engine_simulator', {})
        deviation = ('?' if monitor.np_max_dev_pct is None
                     else f'{monitor.np_max_dev_pct:.4f} %')
        lines.append(f'MPC: max |np - 100 %| {deviation}, status {mpc.get("status", "?")}, '
                     f'commands {mpc.get("commands_published", "?")}, QP p50/p99 '
                     f'{mpc.get("qp_p50_ms", "?")}/{mpc.get("qp_p99_ms", "?")} ms, simulator '
                     f'mode {sim.get("mode", "?")}')
    if codes:
        lines.append('node exit statuses: ' + ', '.join(f'{k} {v}' for k, v in codes.items()))
    if not_started:
        lines.append('not started: ' + ', '.join(not_started))
    return '\n'.join(lines)


def trained_identifier_state(altitude_m: float, directory: Path, noise: bool = False) -> str:
    """Fly the MPC's identification flight in process; return the saved state file's path."""
    from lpv_ident.ros.mpc_training import save_trained_state
    path = directory / 'mpc_identifier_state.npz'
    n_samples = save_trained_state(str(path), altitude_m, noise=noise)
    print(f'identifier trained for the MPC on a {n_samples}-sample identification flight '
          f'at {altitude_m:g} m{" with noise" if noise else ""} (docs/mpc.md)', flush=True)
    return str(path)


def _signal_report(codes: Dict[str, int], not_started: List[str]) -> str:
    """Return the truthful last line after a signal: what stopped how, what never started."""
    unclean = {name: code for name, code in codes.items() if code != 0}
    started = 'during start-up, ' if not_started else ''
    if not codes:
        return f'stopped by signal {started}before any node was started'
    if not unclean:
        text = f'stopped by signal {started}every started node was shut down cleanly'
    else:
        text = (f'stopped by signal {started}NOT every node shut down cleanly: ' + ', '.join(
            f'{name} {exit_status_text(code)}' for name, code in unclean.items()))
    if not_started:
        text += f'; not started: {", ".join(not_started)}'
    return text


def run(args) -> int:
    """Start the suite, wait for the end of the scenario (or Ctrl-C), stop it, summarize."""
    # A stop signal (Ctrl-C, SIGTERM) is recorded from now on (utils/stop_signals.py): the
    # loops below notice it and stop what was started, in order; none starts after it.
    STOP.install()
    workdir = Path(tempfile.mkdtemp(prefix='lpv_suite_'))
    try:
        return _run(args, workdir)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _run(args, workdir: Path) -> int:
    if args.mpc and not args.identifier_state:
        # The training flight owns nothing but the work directory: a signal ends it at once.
        with STOP.interruptible('run_pipeline',
                                cleanup=lambda: shutil.rmtree(workdir, ignore_errors=True)):
            args.identifier_state = trained_identifier_state(args.altitude, workdir,
                                                             args.noise)
    suite = Suite(args, workdir)
    env = suite.env
    print(f'suite on ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, ROS_AUTOMATIC_DISCOVERY_RANGE='
          f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} (runner and nodes)', flush=True)
    start = time.monotonic()
    next_status = start + args.status_period
    problem = None
    try:
        suite.start()
        if STOP.requested:
            # Let what was started come up, so that it shuts down cleanly, not half-started.
            suite.wait_up()
        settled_since = None
        while not STOP.requested:
            suite.executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if not args.quiet and now >= next_status:
                print(suite.monitor.status_line(now - start), flush=True)
                next_status = now + args.status_period
            problem = suite.failed()
            if problem:
                break
            if suite.monitor.nodes_done():
                # Let this monitor and the recorder's counters catch up before stopping.
                settled_since = settled_since or now
                if not suite.monitor.all_received() and now - settled_since < 5:
                    continue
                # The recorder loses what it has not taken when it is stopped: wait for it.
                if not args.bag or suite.monitor.recorder_caught_up() or (
                        now - settled_since > RECORDER_CATCH_UP_S):
                    break
            if now - start > args.timeout:
                problem = f'timeout after {args.timeout:g} s'
                break
    except InputError as exc:
        problem = str(exc)
    finally:
        codes = suite.stop()
    elapsed = time.monotonic() - start
    print(summary(suite.monitor, elapsed, codes, args, suite.not_started), flush=True)
    if STOP.requested:
        print(_signal_report(codes, suite.not_started), flush=True)
        return 0 if all(c == 0 for c in codes.values()) else 1
    if problem:
        print(f'suite problem: {problem}', file=sys.stderr)
        return 1
    return 0 if all(c == 0 for c in codes.values()) else 1


def main(argv=None) -> int:
    """Entry point: ``run_pipeline`` / ``python -m lpv_ident.ros.runner``."""
    args = parse_args(argv)
    try:
        return run(args)
    except InputError as exc:
        print(f'run_pipeline: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
