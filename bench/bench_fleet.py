"""
Fleet benchmark: N engines at 50 Hz on the multi-engine nodes, against one-engine suites.

Every run starts real node processes on a private domain and follows them with
:class:`lpv_ident.ros.fleet_monitor.FleetMonitor` (the fleet runner's instrument, not spun: it
drains its subscriptions itself). Per engine it records the DDS source timestamp of sample k and
the reception time here of model k (sample -> model latency, bench_pipeline's method) and counts
samples, models and forecasts; loss comes from the three roles' diagnostics and from these
counts. CPU per sample is user + system time (/proc) of each role's processes from the first
sample on, over every sample of every engine; RSS is each process's resident set at the end.

Runs, all in this process, so that every ratio is against a baseline measured in the same run:

- ``suite @ 50 Hz``: the one-engine nodes (engine_simulator, identifier, predictor), one engine;
- ``suite @ N x 50 Hz``: the same nodes carrying the fleet's total sample rate on one engine
  (the message path, before this work);
- ``fleet 1 @ N x 50 Hz``: the multi-engine nodes (serialized messages) with one engine at that
  rate: the per-message saving alone;
- ``fleet N x 50 Hz``: the target (``--engines``, ``--seconds``), then growing fleets
  (``--sweep``) until one loses a message or an engine's p99 exceeds 20 ms.

Then the offline replay: samples/s of one bag on the message path (rosbags deserialization, the
stage's field interface, the section-by-section model encoding: the code before this work), on
today's path (serialized samples and models), without models to compare, and a directory of bags
replayed sequentially and by ``--jobs`` worker processes. Usage::

    python bench/bench_fleet.py [--engines 32] [--seconds 60] [--sweep 48 64 96]
        [--quick] [--wait-quiet 1.0]
"""

import argparse
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Dict, List

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / 'bench')]
from bench_pipeline import cpu_s  # noqa: E402
from lpv_ident.engine.simulator import EngineSimulator, SIGNALS, SimulatorConfig  # noqa: E402
from lpv_ident.identification.config import IdentifierConfig  # noqa: E402
from lpv_ident.identification.mlos_elm import MLOSELM  # noqa: E402
from lpv_ident.ros import bag, fleet_replay, replay  # noqa: E402
from lpv_ident.ros.cdr import MultiArrayWriter  # noqa: E402
from lpv_ident.ros.fleet import FleetSpec  # noqa: E402
from lpv_ident.ros.fleet_monitor import FleetMonitor  # noqa: E402
from lpv_ident.ros.fleet_stages import EXTRA  # noqa: E402
from lpv_ident.ros.model_codec import encode_model, model_sections  # noqa: E402
from lpv_ident.ros.node_main import EXECUTOR_ENV  # noqa: E402
from lpv_ident.ros.runner import stop_process  # noqa: E402
from lpv_ident.ros.sample_codec import seconds_to_ns  # noqa: E402
from lpv_ident.ros.sample_serialized import (SerializedSampleDecoder,  # noqa: E402
                                             SerializedSampleEncoder)
from lpv_ident.ros.stages import IdentifierStage, PredictorStage  # noqa: E402
from lpv_ident.utils.params_file import load_ros_parameters, load_yaml  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
import yaml  # noqa: E402

CONFIG = REPO / 'config'
ROLES = ('simulator', 'identifier', 'predictor')
P99_TARGET_MS = 20.0


@dataclass
class Run:
    """The figures of one run."""

    label: str
    engines: int
    rate_hz: float                  # per engine
    samples: int = 0                # per engine
    lost: Dict[str, int] = field(default_factory=dict)
    p50_ms: float = float('nan')    # over every sample of every engine
    p99_ms: float = float('nan')
    p99_worst_ms: float = float('nan')   # the worst engine's p99
    cpu_us: Dict[str, float] = field(default_factory=dict)   # per sample, per role
    cpu_cores: float = 0.0          # all roles, during the run
    rss_mb: Dict[str, float] = field(default_factory=dict)   # per role, summed
    processes: int = 0
    drained: bool = False           # everything arrived before the deadline
    load: tuple = ()                # 1-minute load before and after the run

    @property
    def holds(self) -> bool:
        """Zero loss and every engine's p99 within the target."""
        return (self.drained and not any(self.lost.values())
                and self.p99_worst_ms <= P99_TARGET_MS)


def rss_mb(pid: int) -> float:
    """Return the resident set size of process ``pid`` in MB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def start(module: str, domain: int, args: List[str]) -> subprocess.Popen:
    """Start a node process on ``domain`` (EventsExecutor, loopback only)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(REPO), **{EXECUTOR_ENV: 'events'})
    return subprocess.Popen([sys.executable, '-m', f'lpv_ident.ros.nodes.{module}',
                             '--ros-args', *args], env=env, cwd=str(REPO),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


#: Extra fleet_simulator parameters (--sim-param), e.g. stagger=false, tick_period_s=0.02.
SIM_EXTRA: Dict[str, object] = {}


def suite_processes(kind: str, namespaces, rate_hz: float, seconds: float, domain: int,
                    params_path: Path):
    """Command lines per role: one-engine nodes per engine, or one multi-engine node per role."""
    duration_s = (int(rate_hz * seconds) - 1) * 0.02
    speed_up = rate_hz / 50.0
    if kind == 'suite':
        out = {}
        for ns in namespaces:
            remap = ['-r', f'__ns:=/{ns}']
            out[f'identifier {ns}'] = ('identifier_node', [
                '--params-file', str(CONFIG / 'identifier.yaml'),
                '-p', 'publish_prior_error:=false', *remap])
            out[f'predictor {ns}'] = ('predictor_node', [
                '--params-file', str(CONFIG / 'predictor.yaml'), *remap])
            out[f'simulator {ns}'] = ('engine_simulator_node', [
                '--params-file', str(CONFIG / 'engine_simulator.yaml'),
                '-p', f'duration_s:={duration_s}', '-p', f'speed_up:={speed_up}',
                '-p', 'wait_for_subscribers:=3', '-p', 'publish_signals:=false', *remap])
        return out
    combined = kind == 'combined'
    spec = FleetSpec.spread(len(namespaces), {'duration_s': duration_s})
    sim = spec.simulator_parameters()
    sim.update(speed_up=speed_up, wait_for_subscribers=2 if combined else 3,
               publish_signals=False, **SIM_EXTRA)
    ident = dict(load_ros_parameters(CONFIG / 'identifier.yaml', 'identifier'),
                 engines=list(namespaces), publish_prior_error=False, forecast=combined)
    params = {'fleet_identifier': {'ros__parameters': ident},
              'fleet_predictor': {'ros__parameters': {'engines': list(namespaces)}},
              'fleet_simulator': {'ros__parameters': sim}}
    params_path.write_text(yaml.safe_dump(params))
    files = ['--params-file', str(params_path)]
    out = {'identifier': ('fleet_identifier_node', files),
           'predictor': ('fleet_predictor_node', files),
           'simulator': ('fleet_simulator_node', files)}
    if combined:
        del out['predictor']
    return out


#: Wait before each run until the 1-minute load is below this (0: do not wait).
QUIET = {'load': 0.0}


def wait_quiet() -> float:
    """Wait (up to 30 min) for the load QUIET asks; return the load then."""
    deadline = time.monotonic() + 1800
    while QUIET['load'] and load_1min() >= QUIET['load'] and time.monotonic() < deadline:
        time.sleep(10)
    return load_1min()


def run(kind: str, engines: int, rate_hz: float, seconds: float, domain: int,
        label: str) -> Run:
    """One run: start consumers, wait for the graph, start the sources, measure until done."""
    load_before = wait_quiet()
    namespaces = [f'engine{i:02d}' for i in range(1, engines + 1)]
    result = Run(label, engines, rate_hz, samples=int(rate_hz * seconds))
    n = result.samples
    context = rclpy.Context()
    # Ctrl-C stays a KeyboardInterrupt here (the finally below stops the node processes).
    rclpy.init(context=context, domain_id=domain,
               signal_handler_options=SignalHandlerOptions.NO)
    monitor = FleetMonitor(namespaces, latency=True, forecasts=True, context=context,
                           name='bench_probe')
    with tempfile.TemporaryDirectory() as tmp:
        commands = suite_processes(kind, namespaces, rate_hz, seconds, domain,
                                   Path(tmp) / 'fleet.yaml')
        procs = {name: start(module, domain, cmd) for name, (module, cmd) in commands.items()
                 if not name.startswith('simulator')}
        cpu_start = cpu_end = None
        try:
            deadline = time.monotonic() + 120 + engines
            while not monitor.matched(2 if kind == 'combined' else 3,
                                      1 if kind == 'combined' else 2):
                if time.monotonic() > deadline or any(p.poll() is not None
                                                      for p in procs.values()):
                    raise RuntimeError(f'{label}: the consumers did not come up')
                monitor.poll()
                time.sleep(0.05)
            procs.update({name: start(module, domain, cmd)
                          for name, (module, cmd) in commands.items()
                          if name.startswith('simulator')})
            deadline = time.monotonic() + seconds + 60 + engines
            while time.monotonic() < deadline:
                if not monitor.poll():
                    time.sleep(0.01)
                records = monitor.engines
                if cpu_start is None and any(r.sample_pub_ns for r in records):
                    cpu_start = {name: cpu_s(p.pid) for name, p in procs.items()}
                    wall_start = time.monotonic()
                if all(len(r.model_recv_ns) >= n and r.forecasts >= n
                       and r.count('identifier', 'messages') == n
                       and r.count('predictor', 'forecasts') == n for r in records):
                    result.drained = True
                    break
            cpu_end = {name: cpu_s(p.pid) for name, p in procs.items() if p.poll() is None}
            wall = time.monotonic() - wall_start if cpu_start else float('nan')
            rss = {name: rss_mb(p.pid) for name, p in procs.items() if p.poll() is None}
            time.sleep(1.5)   # the last diagnostics
            monitor.poll()
        finally:
            for proc in procs.values():
                stop_process(proc)
            monitor.destroy_node()
            rclpy.try_shutdown(context=context)
    result.processes = len(procs)
    result.load = (load_before, load_1min())
    lost = {'samples': 0, 'models': 0, 'forecasts': 0}
    latencies, worst = [], 0.0
    for r in monitor.engines:
        ident_models = r.count('identifier', 'models')
        lost['samples'] += (n - r.count('identifier', 'messages')) + (
            n - r.count('predictor', 'samples')) + (n - len(r.sample_pub_ns))
        lost['models'] += (n - ident_models) + (ident_models - r.count('predictor', 'models')) \
            + (ident_models - len(r.model_recv_ns))
        lost['forecasts'] += (r.count('predictor', 'models') - r.count('predictor', 'forecasts')
                              ) + (r.count('predictor', 'forecasts') - r.forecasts)
        lat = r.latency_ms()
        if lat.size:
            latencies.append(lat)
            worst = max(worst, float(np.percentile(lat, 99)))
    result.lost = lost
    if latencies:
        merged = np.concatenate(latencies)
        result.p50_ms = float(np.percentile(merged, 50))
        result.p99_ms = float(np.percentile(merged, 99))
        result.p99_worst_ms = worst
    total = n * engines
    if cpu_start and cpu_end:
        for role in ROLES:
            used = sum(cpu_end[k] - cpu_start[k] for k in cpu_end if k.startswith(role))
            result.cpu_us[role] = used / total * 1e6
        result.cpu_us['probe'] = float('nan')
        result.cpu_cores = sum(cpu_end[k] - cpu_start[k] for k in cpu_end) / wall
    result.rss_mb = {role: sum(v for k, v in rss.items() if k.startswith(role))
                     for role in ROLES}
    return result


def consumers_us(r: Run) -> float:
    """CPU per sample of identifier + predictor (one process with --combined)."""
    return r.cpu_us.get('identifier', float('nan')) + r.cpu_us.get('predictor', 0.0)


def print_run(r: Run, reference: Run = None) -> None:
    """One table line (and, with a reference, the CPU ratios)."""
    def us(role):
        value = r.cpu_us.get(role, float('nan'))
        return '-' if (role == 'predictor' and r.processes and not value) else f'{value:.0f}'
    rss = sum(r.rss_mb.values())
    lost = '/'.join(str(r.lost.get(key, '?')) for key in ('samples', 'models', 'forecasts'))
    if not r.drained:
        lost += ' (still arriving at the deadline)'
    total = sum(r.cpu_us.get(role, 0.0) for role in ROLES)
    line = (f'{r.label:24s} {r.engines:4d} x {r.rate_hz:5.0f} Hz {r.processes:3d} proc  lost '
            f'{lost}  p50/p99/worst {r.p50_ms:6.2f}/{r.p99_ms:6.2f}/{r.p99_worst_ms:6.2f} ms  '
            f'CPU us/sample sim {us("simulator")} ident {us("identifier")} pred '
            f'{us("predictor")} all {total:.0f}  {r.cpu_cores:4.2f} cores  RSS {rss:4.0f} MB  '
            f'load {r.load[0]:.2f}->{r.load[1]:.2f}')
    if reference is not None and reference.cpu_us:
        ref_total = sum(reference.cpu_us.get(role, 0.0) for role in ROLES)
        line += (f'  vs {reference.label}: sim '
                 f'{r.cpu_us["simulator"] / reference.cpu_us["simulator"]:.2f}x, ident+pred '
                 f'{consumers_us(r) / consumers_us(reference):.2f}x, all '
                 f'{total / ref_total:.2f}x')
    print(line, flush=True)


def write_bags(root: Path, count: int, with_models: bool) -> List[Path]:
    """Bags of the Figure 3 flight at spread altitudes, as a fleet's recorders would store them."""
    paths = []
    names = SIGNALS + EXTRA
    config = IdentifierConfig.from_yaml(CONFIG / 'identifier.yaml')
    for i in range(count):
        path = root / f'engine{i + 1:02d}'
        sim = EngineSimulator(SimulatorConfig(altitude_m=4000.0 * i / max(1, count - 1),
                                              noise=True, seed=i + 1))
        encoder = SerializedSampleEncoder(names, stream_id=i + 1)
        stage = IdentifierStage(MLOSELM(config))
        decoder = SerializedSampleDecoder()
        writer = None
        with bag.BagWriter(path) as out:
            out.add_topic(f'/{path.name}/sample', replay.JOINT_STATE)
            if with_models:
                out.add_topic(f'/{path.name}/model', replay.MULTI_ARRAY)
            sample = sim.current
            while True:
                values = [getattr(sample.measured, s) for s in SIGNALS] + [
                    getattr(sample, s) for s in EXTRA]
                stamp = seconds_to_ns(sample.t_s)
                raw = encoder.encode(sample.k, stamp, values)
                out.write(f'/{path.name}/sample', stamp, raw)
                if with_models:
                    layout, data = encode_model(stage.process_serialized(raw, decoder).model)
                    writer = writer or MultiArrayWriter(layout)
                    out.write(f'/{path.name}/model', stamp, writer.serialize(data))
                if sample.t_s >= sim.scenario.end_s - 1e-9:
                    break
                sample = sim.step()
        paths.append(path)
    return paths


def message_path_replay(path: Path) -> float:
    """Samples/s of the replay as it was: rosbags messages, field interface, model sections."""
    stage = replay.make_stage(str(CONFIG / 'identifier.yaml'), None)
    stage.warm_up()
    predictor = PredictorStage()
    topic = replay.find_topic(path, replay.JOINT_STATE, 'sample')
    count = 0
    start = time.perf_counter()
    for message in bag.read_messages(path, topics=[topic]):
        msg = bag.deserialize(message.rawdata, replay.JOINT_STATE)
        out = stage.process(msg.name, msg.position,
                            msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        count += 1
        if out.accepted:
            predictor.add_sample(out.sample)
            np.concatenate([v.ravel() for _, v in model_sections(out.model)])
            predictor.add_model(out.model)
    return count / (time.perf_counter() - start)


def replay_figures(jobs: int, n_bags: int) -> dict:
    """Single-process replay speed on both paths, and the parallel speed-up over bags."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / 'with').mkdir()
        (root / 'without').mkdir()
        with_models = write_bags(root / 'with', n_bags, True)
        write_bags(root / 'without', 1, False)
        params = str(CONFIG / 'identifier.yaml')
        out['message_path'] = max(message_path_replay(with_models[0]) for _ in range(3))
        out['serialized'] = max(fleet_replay.replay_bag(with_models[0], params).rate
                                for _ in range(3))
        out['serialized_no_models'] = max(fleet_replay.replay_bag(
            root / 'without' / 'engine01', params).rate for _ in range(3))
        start = time.perf_counter()
        sequential = fleet_replay.replay_all(with_models, 1, params)
        out['sequential_s'] = time.perf_counter() - start
        start = time.perf_counter()
        parallel = fleet_replay.replay_all(with_models, jobs, params)
        out['parallel_s'] = time.perf_counter() - start
        out['samples'] = sum(r.samples for r in parallel)
        out['identical'] = all(r.different == 0 and r.compared == r.samples and not r.problem
                               for r in sequential + parallel)
    return out


def load_1min() -> float:
    """Return the 1-minute load average."""
    return float(Path('/proc/loadavg').read_text().split()[0])


def main(argv=None) -> int:
    """Run the fleet and baseline suites, the sweep and the replay figures; print the tables."""
    parser = argparse.ArgumentParser(description='fleet benchmark (issue 12)')
    parser.add_argument('--engines', type=int, default=32)
    parser.add_argument('--seconds', type=float, default=60.0, help='the target run (s)')
    parser.add_argument('--baseline-seconds', type=float, default=15.0)
    parser.add_argument('--sweep', type=int, nargs='*', default=[48, 64, 80, 96],
                        help='larger fleets, each --sweep-seconds long, until one fails')
    parser.add_argument('--sweep-seconds', type=float, default=20.0)
    parser.add_argument('--jobs', type=int, default=2, help='workers of the parallel replay')
    parser.add_argument('--bags', type=int, default=4)
    parser.add_argument('--quick', action='store_true', help='short runs (a smoke test)')
    parser.add_argument('--skip-replay', action='store_true')
    parser.add_argument('--only-replay', action='store_true', help='the replay figures only')
    parser.add_argument('--wait-quiet', type=float, default=0.0,
                        help='before each run wait (up to 30 min) until the 1-minute load is '
                             'below this')
    parser.add_argument('--domain-id', type=int, default=1 + os.getpid() % 200)
    parser.add_argument('--json', default='', help='write the figures to this file')
    parser.add_argument('--sim-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra fleet_simulator parameter (YAML value), e.g. stagger=false')
    parser.add_argument('--only-fleet', action='store_true',
                        help='skip the one-engine baselines (exploration only)')
    parser.add_argument('--kind', default='fleet', choices=('fleet', 'combined'),
                        help='with --only-fleet: three processes or identifier+predictor in one')
    args = parser.parse_args(argv)
    pairs = (p.split('=', 1) for p in args.sim_param)
    SIM_EXTRA.update({name: load_yaml(value) for name, value in pairs})
    if args.quick:
        args.seconds, args.baseline_seconds, args.sweep_seconds = 10.0, 5.0, 8.0
        args.sweep = args.sweep[:1]
    QUIET['load'] = args.wait_quiet
    wait_quiet()
    load_start = load_1min()
    print(f'1-minute load at start: {load_start:.2f} (2 cores)', flush=True)
    total_hz = 50.0 * args.engines
    print('lost = samples/models/forecasts; CPU us per sample = simulator / identifier / '
          'predictor (per sample of every engine); RSS summed over the processes')
    runs = {}
    if args.only_replay:
        args.only_fleet = False
    if args.only_fleet:
        print_run(run(args.kind, args.engines, 50.0, args.seconds, args.domain_id,
                      f'{args.kind} {args.engines} x 50 Hz'))
        print(f'load now {load_1min():.2f}')
        return 0
    suites = [('single50', 'suite', 1, 50.0, args.baseline_seconds, 'suite @ 50 Hz', None),
              ('single_total', 'suite', 1, total_hz, args.baseline_seconds,
               f'suite @ {total_hz:.0f} Hz', 'single50'),
              ('fleet1_total', 'fleet', 1, total_hz, args.baseline_seconds,
               f'fleet 1 @ {total_hz:.0f} Hz', 'single_total'),
              ('fleet', 'fleet', args.engines, 50.0, args.seconds,
               f'fleet {args.engines} x 50 Hz', 'single_total'),
              ('combined', 'combined', args.engines, 50.0, args.seconds,
               f'combined {args.engines} x 50 Hz', 'single_total')]
    if args.only_replay:
        suites = []
    for key, kind, engines, rate, seconds, label, reference in suites:
        runs[key] = run(kind, engines, rate, seconds, args.domain_id, label)
        print_run(runs[key], runs.get(reference))
    one = runs.get('single50')
    for key in ('fleet', 'combined') if one else ():
        fleet_run = runs[key]
        suites_mb = args.engines * sum(one.rss_mb.values())
        ratios = (f'sim {fleet_run.cpu_us["simulator"] / one.cpu_us["simulator"]:.2f}x, '
                  f'ident+pred {consumers_us(fleet_run) / consumers_us(one):.2f}x')
        print(f'  {fleet_run.label}: CPU per sample vs the suite @ 50 Hz {ratios}; RSS '
              f'{sum(fleet_run.rss_mb.values()):.0f} MB vs {args.engines} one-engine suites '
              f'{suites_mb:.0f} MB ({sum(fleet_run.rss_mb.values()) / suites_mb:.3f}x)',
              flush=True)
    largest = {}
    for key in ('fleet', 'combined') if one else ():
        largest[key] = args.engines if runs[key].holds else 0
        # Up from the target while it holds; down from it (halving) when the target fails.
        steps = [n for n in args.sweep if n > args.engines] if largest[key] else [
            n for n in (args.engines * 3 // 4, args.engines // 2, args.engines // 4) if n > 0]
        for n in steps:
            runs[f'{key}{n}'] = sweep = run(key, n, 50.0, args.sweep_seconds, args.domain_id,
                                            f'{key} {n} x 50 Hz')
            print_run(sweep, runs['single_total'])
            if sweep.holds:
                largest[key] = max(largest[key], n)
            if sweep.holds != bool(n > args.engines):
                break
        print(f'{key}: largest fleet that held (zero loss, every engine p99 <= '
              f'{P99_TARGET_MS:g} ms): {largest[key] or "none"} engines x 50 Hz; load now '
              f'{load_1min():.2f}', flush=True)
    figures = {'load_start': load_start, 'runs': {k: vars(v) for k, v in runs.items()},
               'largest': largest}
    if not args.skip_replay:
        wait_quiet()
        rep = replay_figures(args.jobs, args.bags)
        figures['replay'] = rep
        print(f'replay, one bag of {rep["samples"] // args.bags} samples, single process: '
              f'message path {rep["message_path"]:,.0f} samples/s, serialized '
              f'{rep["serialized"]:,.0f} samples/s '
              f'({rep["serialized"] / rep["message_path"]:.2f}x), serialized without models '
              f'to compare {rep["serialized_no_models"]:,.0f} samples/s '
              f'({rep["serialized_no_models"] / rep["message_path"]:.2f}x; target 40,000)')
        print(f'replay of {args.bags} bags ({rep["samples"]} samples): sequential '
              f'{rep["sequential_s"]:.2f} s, {args.jobs} workers {rep["parallel_s"]:.2f} s: '
              f'speed-up {rep["sequential_s"] / rep["parallel_s"]:.2f}x; models bit-identical '
              f'to the bags: {rep["identical"]}; load now {load_1min():.2f}', flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
