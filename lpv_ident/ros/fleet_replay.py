"""
Replay a directory of bags (one per engine, say) in parallel, one bag per worker process.

``replay_bag DIR`` finds the rosbag2 bags in ``DIR`` (its subdirectories with a
``metadata.yaml``), replays each with :func:`lpv_ident.ros.replay.replay` in a pool of
``--jobs`` processes and prints one combined report: per bag the samples, models, forecasts,
replay speed, forecast errors and the comparison with the bag (its models, and its forecast
errors when it recorded them), then the totals. A bag that
cannot be read is reported and does not stop the others. ``replay_bag BAG`` (one bag) is the
one-bag replay of :mod:`lpv_ident.ros.replay`.

Each bag starts from the identifier parameters (``--params-file``) or, with ``--state-dir``,
from ``<state-dir>/<bag name>.npz`` when that file exists (the fleet identifier's state files
are named after the engines). Exit status: 0, 1 when a replayed model or forecast error
differs from the bag's (a recorded model that does not decode, or that the replay did not
give, and a recorded forecast error that does not decode count as differences: ``+n?`` in the
table; forecast errors only the bag has are not, as a recording may stop mid-run, the rule of
the one-bag replay), 2 when a bag could not be replayed.
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import os
from pathlib import Path
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

from lpv_ident.ros import bag, replay as one_bag
from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.utils.validation import InputError


@dataclass
class BagReport:
    """What the replay of one bag gave (plain values: it crosses from a worker process)."""

    name: str
    samples: int = 0
    rejected: int = 0
    models: int = 0
    forecasts: int = 0
    scored: int = 0
    replay_s: float = 0.0     # the identifier + predictor loop
    wall_s: float = 0.0       # the whole bag: reading, replaying, comparing
    compared: int = 0
    different: int = 0
    unmatched: int = 0        # recorded models not decodable or not replayed
    recorded: bool = False
    errors_compared: int = 0  # recorded forecast errors the replay also gave
    errors_different: int = 0
    errors_undecodable: int = 0
    errors_recorded: bool = False
    errors_pct: Dict[str, Tuple[float, float]] = field(default_factory=dict)
    problem: str = ''

    @property
    def rate(self) -> float:
        """Return the samples per second of the replay loop."""
        return self.samples / self.replay_s if self.replay_s > 0 else 0.0


def find_bags(directory) -> List[Path]:
    """Return the bags in ``directory`` (subdirectories holding a metadata.yaml), by name."""
    root = Path(directory)
    if not root.is_dir():
        raise InputError(f'{root} is not a directory')
    return sorted(p for p in root.iterdir() if (p / 'metadata.yaml').is_file())


def replay_bag(path, params_file: Optional[str] = None, state_dir: Optional[str] = None,
               horizon: Optional[int] = None, node_params_file: Optional[str] = None,
               predictor_params_file: Optional[str] = None,
               start_state: Optional[str] = None) -> BagReport:
    """
    Replay one bag (in whichever process calls it) and compare with its models and errors.

    ``node_params_file`` holds the identifier node's sequence guard bounds, and the predictor
    stage is built from ``predictor_params_file`` with ``horizon`` and ``start_state``
    overriding it, as for one bag (:func:`lpv_ident.ros.replay.predictor_stage`; none: the
    predictor node's defaults).
    """
    path = Path(path)
    report = BagReport(path.name)
    start = time.perf_counter()
    try:
        state = Path(state_dir) / f'{path.name}.npz' if state_dir else None
        restored = bool(state and state.is_file())
        stage = one_bag.make_stage(params_file, str(state) if restored else None,
                                   one_bag.guard_settings(node_params_file))
        # Models up to the restored state's last sample predate the replay: not compared.
        restored_k = stage.guard.last_k if restored else None
        predictor = one_bag.predictor_stage(predictor_params_file, stage.guard.settings,
                                            horizon, start_state)
        has_models = any(kind == one_bag.MULTI_ARRAY and topic.rsplit('/', 1)[-1] == 'model'
                         for topic, kind in bag.bag_topics(path).items())
        recorded_errors = one_bag.recorded_forecast_errors(path)   # empty without the topic
        has_errors = bool(recorded_errors) or recorded_errors.undecodable > 0
        result = one_bag.replay(path, stage, predictor.horizon,
                                keep_models=has_models or has_errors, predictor=predictor)
        report.samples, report.rejected = result.n_samples, result.n_rejected
        report.models = stage.n_models
        report.forecasts, report.scored = result.n_forecasts, result.n_errors
        report.replay_s = result.elapsed_s
        if result.errors is not None:
            report.errors_pct = {name: (float(mean), float(top)) for name, mean, top in zip(
                result.errors.names, result.errors.mean_abs(), result.errors.max_abs)}
        if has_models:
            recorded = one_bag.recorded_models(path)
            recorded.drop_through(restored_k)
            cmp = one_bag.compare_models(result.models, recorded)
            report.recorded = True
            report.compared, report.different = cmp['compared'], len(cmp['different'])
            report.unmatched = cmp['undecodable'] + len(cmp['only_recorded'])
        if has_errors:
            recorded_errors.drop_through(restored_k)
            cmp = one_bag.compare_models(result.forecast_errors, recorded_errors)
            report.errors_recorded = True
            report.errors_compared = cmp['compared']
            report.errors_different = len(cmp['different'])
            report.errors_undecodable = cmp['undecodable']
    except Exception as exc:  # noqa: B902 a broken bag is reported, the other bags go on
        report.problem = f'{type(exc).__name__}: {exc}'
    report.wall_s = time.perf_counter() - start
    return report


def replay_all(bags: Sequence[Path], jobs: int, params_file: Optional[str] = None,
               state_dir: Optional[str] = None, horizon: Optional[int] = None,
               node_params_file: Optional[str] = None,
               predictor_params_file: Optional[str] = None,
               start_state: Optional[str] = None) -> List[BagReport]:
    """Replay ``bags``, ``jobs`` at a time in worker processes (1: in this process)."""
    args = [(str(b), params_file, state_dir, horizon, node_params_file, predictor_params_file,
             start_state) for b in bags]
    if jobs <= 1 or len(bags) <= 1:
        return [replay_bag(*a) for a in args]
    with ProcessPoolExecutor(max_workers=min(jobs, len(bags))) as pool:
        return list(pool.map(replay_bag, *zip(*args)))


def _agreement(recorded: bool, compared: int, different: int, unknown: int,
               absent: str) -> str:
    """Return 'same/compared' (' +n?' for recorded items with no match), or ``absent``."""
    if not recorded:
        return absent
    text = f'{compared - different}/{compared}'
    return text + f' +{unknown}?' if unknown else text


def report_table(reports: Sequence[BagReport], wall_s: float, jobs: int) -> str:
    """Return the combined report: one row per bag, then the totals."""
    lines = [f'{"bag":>16s} {"samples":>8s} {"rejected":>8s} {"models":>7s} '
             f'{"forecasts":>9s} {"samples/s":>10s} {"identical":>13s} {"errors same":>12s}  '
             'k+p mean |e| % (max)']
    for r in reports:
        if r.problem:
            lines.append(f'{r.name:>16s}  FAILED: {r.problem}')
            continue
        same = _agreement(r.recorded, r.compared, r.different, r.unmatched, 'no models')
        same_errors = _agreement(r.errors_recorded, r.errors_compared, r.errors_different,
                                 r.errors_undecodable, 'no errors')
        errors = ' '.join(f'{n} {m:.3f} ({x:.3f})' for n, (m, x) in r.errors_pct.items())
        lines.append(f'{r.name:>16s} {r.samples:8d} {r.rejected:8d} {r.models:7d} '
                     f'{r.forecasts:9d} {r.rate:10,.0f} {same:>13s} {same_errors:>12s}  '
                     f'{errors}')
    good = [r for r in reports if not r.problem]
    samples = sum(r.samples for r in good)
    busy = sum(r.replay_s for r in good)
    lines.append(f'{len(reports)} bags ({len(reports) - len(good)} failed), {samples} samples '
                 f'in {wall_s:.2f} s on {jobs} worker(s): {samples / wall_s:,.0f} samples/s '
                 f'in total, {samples / busy if busy else 0.0:,.0f} samples/s per worker in '
                 f'the replay loop; models identical to the bags: '
                 f'{sum(r.compared - r.different for r in good)}/'
                 f'{sum(r.compared for r in good)}, forecast errors: '
                 f'{sum(r.errors_compared - r.errors_different for r in good)}/'
                 f'{sum(r.errors_compared for r in good)}')
    return '\n'.join(lines)


#: Options of either replay that take a value (``--jobs 2``), so that the value is no path.
VALUE_OPTIONS = frozenset(('--jobs', '--params-file', '--node-params-file', '--state-dir',
                           '--state-file', '--sample-topic', '--model-topic', '--horizon',
                           '--predictor-params-file', '--start-state', '--error-topic'))


def _positional(argv: List[str]) -> List[str]:
    """Return the positional arguments of ``argv``, wherever the options stand."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg.startswith('-'):
            skip = arg in VALUE_OPTIONS
        else:
            out.append(arg)
    return out


def main(argv=None) -> int:
    """Entry point ``replay_bag``: a directory of bags in parallel, or one bag."""
    argv = sys.argv[1:] if argv is None else list(argv)
    positional = _positional(argv)
    if not positional or not Path(positional[0]).is_dir() or (
            Path(positional[0]) / 'metadata.yaml').is_file():
        return one_bag.main(argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('directory', help='directory of rosbag2 bags (one per subdirectory)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='worker processes (default: one per CPU)')
    one_bag.add_stage_options(parser)
    parser.add_argument('--state-dir', default='',
                        help='start each bag from <state-dir>/<bag name>.npz when present')
    args = parser.parse_args(argv)
    try:
        # the predictor's parameters checked once here, as every worker builds them again
        one_bag.predictor_stage(args.predictor_params_file or None, GuardSettings(),
                                args.horizon, args.start_state)
        bags = find_bags(args.directory)
    except InputError as exc:
        print(f'replay_bag: {exc}', file=sys.stderr)
        return 2
    if not bags:
        print(f'replay_bag: no bags (subdirectories with metadata.yaml) in {args.directory}',
              file=sys.stderr)
        return 2
    start = time.perf_counter()
    reports = replay_all(bags, args.jobs, args.params_file or None, args.state_dir or None,
                         args.horizon, args.node_params_file or None,
                         args.predictor_params_file or None, args.start_state)
    print(report_table(reports, time.perf_counter() - start, max(1, min(args.jobs,
                                                                        len(bags)))))
    if any(r.problem for r in reports):
        return 2
    return 1 if any(r.different or r.unmatched or r.errors_different or r.errors_undecodable
                    or (r.errors_recorded and not r.errors_compared) for r in reports) else 0


if __name__ == '__main__':
    sys.exit(main())
