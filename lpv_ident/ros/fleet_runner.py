"""
Run a fleet: N engines in their own namespaces on a few multi-engine processes, and a summary.

``run_pipeline --engines N`` (or ``--fleet FILE``) starts, per group of
``--engines-per-process`` engines, one ``fleet_identifier``, one ``fleet_predictor`` and one
``fleet_simulator`` process (consumers first, the simulators once every engine's sample topic
is matched; ``--combined``: the predictor stages inside the identifier process), follows the
engines through their diagnostics with a :class:`~lpv_ident.ros.fleet_monitor.FleetMonitor`
and prints the fleet summary: per engine and
in total the samples, models, forecasts, loss, sample -> model latency and forecast errors.
Without ``--engines`` and ``--fleet`` it is the one-engine runner (:mod:`lpv_ident.ros.runner`).

Engine i of N flies its own flight (:func:`lpv_ident.ros.fleet.spread`: altitude, peak speed,
ISA offset, mass, noise seed) unless the fleet file or the command line says otherwise::

    run_pipeline --engines 8 --duration 30 --speed-up 2
    run_pipeline --fleet config/fleet.yaml --namespace /cell2 --domain-id 7
"""

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Tuple

from lpv_ident.ros import runner
from lpv_ident.ros.fleet import (chunks, FleetSpec, group_parameters, GroupSettings,
                                 summary_table)
from lpv_ident.ros.fleet_monitor import FleetMonitor
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.resources import config_dir
from lpv_ident.utils.stop_signals import STOP
from lpv_ident.utils.validation import InputError
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
import yaml

MODULES = {'fleet_identifier': 'lpv_ident.ros.nodes.fleet_identifier_node',
           'fleet_predictor': 'lpv_ident.ros.nodes.fleet_predictor_node',
           'fleet_simulator': 'lpv_ident.ros.nodes.fleet_simulator_node'}
#: Stop order: sources first, so that the consumers see every sample sent.
STOP_ORDER = ('fleet_simulator', 'fleet_identifier', 'fleet_predictor')


class _DieWithRunner:
    """preexec_fn of a node process (Linux): SIGINT when the runner dies, even by SIGKILL."""

    def __call__(self) -> None:
        try:
            import ctypes
            ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, int(signal.SIGINT))
        except (OSError, AttributeError):
            pass


def parse_args(argv=None) -> argparse.Namespace:
    """Command-line arguments of the fleet runner."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--engines', type=int, help='number of engines (engine01 ...)')
    source.add_argument('--fleet', help='fleet file (format: config/fleet.yaml)')
    parser.add_argument('--engines-per-process', type=int, default=64,
                        help='engines per identifier/predictor/simulator process (default 64)')
    parser.add_argument('--scenario', default=None, help='figure3 | fuel_steps | a profile')
    parser.add_argument('--altitude', type=float, default=None,
                        help='one altitude (m) for every engine instead of the spread')
    parser.add_argument('--noise', action='store_true', help='measurement noise on')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='simulated seconds (0 = the whole scenario)')
    parser.add_argument('--speed-up', type=float, default=1.0,
                        help='simulated seconds per wall-clock second (default 1: real time)')
    parser.add_argument('--horizon', type=int, default=5, help='forecast steps ahead')
    parser.add_argument('--namespace', default='', help='namespace of the whole fleet')
    parser.add_argument('--domain-id', type=int, default=None,
                        help="ROS_DOMAIN_ID (default: the environment's, else 0)")
    parser.add_argument('--state-dir', default='',
                        help='identifier state files, one per engine (restored when present)')
    parser.add_argument('--combined', action='store_true',
                        help='identifier and predictor stages in one process per engine group '
                             '(fed in-process: two fewer message hops per sample)')
    parser.add_argument('--sample-durability', choices=('volatile', 'transient_local'),
                        default='volatile',
                        help='durability of the sample topics (transient_local: a late reader '
                             'also gets the last 1000 samples of each engine)')
    parser.add_argument('--prior-error', action='store_true',
                        help="publish every engine's prior_error topic (off in a fleet)")
    parser.add_argument('--no-latency', action='store_true',
                        help='do not measure the sample -> model latency (lighter monitor)')
    parser.add_argument('--status-period', type=float, default=5.0, help='live status, s')
    parser.add_argument('--timeout', type=float, default=900.0,
                        help='give up after this many wall-clock seconds')
    parser.add_argument('--quiet', action='store_true', help='no live status')
    args = parser.parse_args(argv)
    if args.speed_up <= 0:
        parser.error('--speed-up must be > 0')
    if args.horizon < 1:
        parser.error('--horizon must be >= 1')
    if args.engines_per_process < 1:
        parser.error('--engines-per-process must be >= 1')
    return args


def fleet_spec(args) -> FleetSpec:
    """Return the fleet to start: the file or N spread engines, and the command line."""
    defaults = {'noise': bool(args.noise)}
    if args.scenario:
        defaults['scenario'] = args.scenario
    if args.altitude is not None:
        defaults['altitude_m'] = float(args.altitude)
    if args.duration:
        defaults['duration_s'] = float(args.duration)
    if args.fleet:
        return FleetSpec.from_yaml(args.fleet, defaults)
    return FleetSpec.spread(args.engines, defaults)


def readers(args) -> Tuple[int, int]:
    """Subscriptions of each engine's sample and model topics the runner waits for."""
    monitor = 0 if args.no_latency else 1
    return (1 if args.combined else 2) + monitor, (0 if args.combined else 1) + monitor


def process_parameters(spec: FleetSpec, args) -> Dict[str, dict]:
    """``{node name: ros__parameters}`` of every process: one of each role per engine group."""
    groups = chunks(spec.namespaces, args.engines_per_process)
    # The shipped MLOS-ELM settings (config/identifier.yaml), shared by every engine.
    identifier = load_ros_parameters(config_dir() / 'identifier.yaml', 'identifier')
    settings = GroupSettings(speed_up=args.speed_up, horizon=args.horizon,
                             wait_for_subscribers=readers(args)[0],
                             prior_error=args.prior_error, state_dir=args.state_dir,
                             combined=args.combined,
                             sample_durability=args.sample_durability)
    params = {}
    for i, group in enumerate(groups, start=1):
        suffix = f'_{i}' if len(groups) > 1 else ''
        for role, values in group_parameters(spec, group, settings, identifier).items():
            params[role + suffix] = values
    # '/**/' matches the node in any namespace (--namespace moves the whole fleet).
    return {f'/**/{name}': {'ros__parameters': values} for name, values in params.items()}


class Fleet:
    """The started fleet processes and the monitor."""

    def __init__(self, args, spec: FleetSpec):
        self.args = args
        self.spec = spec
        self.parameters = process_parameters(spec, args)
        # Domain and discovery range settled as for one engine (InputError for a bad domain),
        # before anything is written.
        self.env = runner.discovery_environment(args)
        self._params_file = tempfile.NamedTemporaryFile('w', suffix='.yaml', prefix='lpv_fleet_',
                                                        delete=False)
        yaml.safe_dump(self.parameters, self._params_file)
        self._params_file.close()
        self.processes: Dict[str, subprocess.Popen] = {}
        if self.env.get('ROS_DISCOVERY_SERVER'):
            # A discovery-server client learns only the endpoints matching its own; the monitor
            # checks the whole fleet's graph (the nodes stay plain clients).
            os.environ['ROS_SUPER_CLIENT'] = 'true'
        self.context = rclpy.Context()
        ros_args = ['--ros-args', '-r', f'__ns:={args.namespace}'] if args.namespace else []
        try:
            rclpy.init(args=['fleet_runner', *ros_args], context=self.context,
                       domain_id=int(self.env['ROS_DOMAIN_ID']))
        except _rclpy.RCLError as exc:
            Path(self._params_file.name).unlink(missing_ok=True)
            raise InputError(f'cannot start ROS: {str(exc).splitlines()[0]}') from exc
        self.monitor = FleetMonitor(spec.namespaces, latency=not args.no_latency,
                                    horizon=args.horizon, context=self.context)

    def _command(self, name: str, *extra: str) -> List[str]:
        role = name.rstrip('_0123456789')
        cmd = [sys.executable, '-m', MODULES[role], '--ros-args', '-r', f'__node:={name}',
               '--params-file', self._params_file.name, *extra]
        if self.args.namespace:
            cmd += ['-r', f'__ns:={self.args.namespace}']
        return cmd

    def start(self) -> None:
        """
        Start the consumers, wait until every engine's samples are subscribed, then sources.

        A stop signal (:data:`~lpv_ident.utils.stop_signals.STOP`) starts nothing more.
        """
        names = [key.rsplit('/', 1)[-1] for key in self.parameters]
        for name in [n for n in names if not n.startswith('fleet_simulator')]:
            if STOP.requested:
                return
            self._start(name)
        deadline = time.monotonic() + 120.0 + 2.0 * len(self.spec.namespaces)
        consumers = ('fleet_identifier',) + (() if self.args.combined else ('fleet_predictor',))
        while not self.monitor.matched(*readers(self.args), consumers) and not STOP.requested:
            problem = self.failed()
            if problem or time.monotonic() > deadline:
                raise InputError(problem or 'the identifiers/predictors never subscribed')
            self.monitor.poll()
            time.sleep(0.05)
        # Samples are volatile: a flight waits for every reader there is now (the fleet's and
        # any other, such as a remote consumer), so that none of them misses its first samples
        # because the simulator discovered the others first.
        present = self.monitor.sample_readers()
        for name in [n for n in names if n.startswith('fleet_simulator')]:
            if STOP.requested:
                return
            self._start(name, '-p', f'wait_for_subscribers:={present}')

    def _start(self, name: str, *extra: str) -> None:
        self.processes[name] = subprocess.Popen(self._command(name, *extra), env=self.env,
                                                start_new_session=True,
                                                preexec_fn=_DieWithRunner())

    def failed(self) -> Optional[str]:
        """Return a message if a node process died."""
        dead = [(name, proc.returncode) for name, proc in self.processes.items()
                if proc.poll() is not None]
        return f'{dead[0][0]} exited with status {dead[0][1]}' if dead else None

    def stop(self) -> Dict[str, int]:
        """Stop the processes (simulators first); return their exit statuses."""
        codes = {}
        for role in STOP_ORDER:
            for name, proc in self.processes.items():
                if name.startswith(role):
                    codes[name] = runner.stop_process(proc)
        self.monitor.destroy_node()
        rclpy.try_shutdown(context=self.context)
        Path(self._params_file.name).unlink(missing_ok=True)
        return codes


def run(args) -> int:
    """Start the fleet, wait until every engine is done (or Ctrl-C), stop it, summarize."""
    # A stop signal (Ctrl-C, SIGTERM) is recorded from now on (utils/stop_signals.py): the
    # loops below notice it and stop what was started, in order; none starts after it.
    STOP.install()
    spec = fleet_spec(args)
    fleet = Fleet(args, spec)
    start = time.monotonic()
    next_status = start + args.status_period
    problem = None
    try:
        fleet.start()
        print(f'fleet of {len(spec.namespaces)} engines on {len(fleet.processes)} processes',
              flush=True)
        settled_since = None
        while not STOP.requested:
            if not fleet.monitor.poll():
                time.sleep(0.01)
            now = time.monotonic()
            if not args.quiet and now >= next_status:
                print(fleet.monitor.status_line(now - start), flush=True)
                next_status = now + args.status_period
            problem = fleet.failed()
            if problem:
                break
            if fleet.monitor.done():
                # The last models may still be on their way to the monitor.
                settled_since = settled_since or now
                if now - settled_since > 1.0:
                    break
            if now - start > args.timeout:
                problem = f'timeout after {args.timeout:g} s'
                break
    except InputError as exc:
        problem = str(exc)
    finally:
        codes = fleet.stop()
    summaries = fleet.monitor.summaries()
    print(f'\n=== lpv_ident fleet summary: {len(summaries)} engines, wall time '
          f'{time.monotonic() - start:.1f} s ===', flush=True)
    print(summary_table(summaries))
    print('node exit statuses: ' + ', '.join(f'{k} {v}' for k, v in codes.items()), flush=True)
    if STOP.requested:
        unclean = {name: code for name, code in codes.items() if code != 0}
        print('stopped by signal; ' + ('every started node was shut down cleanly' if not unclean
              else 'NOT every node shut down cleanly: ' + ', '.join(
                  f'{name} {runner.exit_status_text(code)}' for name, code in unclean.items())),
              flush=True)
        return 0 if all(c == 0 for c in codes.values()) else 1
    lost = [s.namespace for s in summaries if s.lost != 0]
    if problem or lost:
        print(f'fleet problem: {problem or "samples, models or forecasts lost: " + str(lost)}',
              file=sys.stderr)
        return 1
    return 0 if all(c == 0 for c in codes.values()) else 1


def main(argv=None) -> int:
    """Entry point ``run_pipeline``: a fleet with --engines/--fleet, else one engine."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not any(a.split('=')[0] in ('--engines', '--fleet') for a in argv):
        return runner.main(argv)
    args = parse_args(argv)
    try:
        return run(args)
    except InputError as exc:
        print(f'run_pipeline: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
