"""
The tuning flights: where product-mode settings are chosen, apart from the reported cases.

Settings are chosen here, never on the paper's Table 1 cases (the Figure 3 flight at 0-4000 m
with noise seeds from :func:`lpv_ident.evaluation.experiment.case_seed`). A tuning flight is a
random speed profile (ramps of 0.2-1.0 m/s^2 between random speeds up to 40 m/s, holds of
5-20 s; profile seeds 1-4) flown at 500, 1500, 2500 or 3500 m, with 0.2 % noise from noise
seeds 1001-1004 or without noise. Every flight differs from Figure 3 in speed profile,
altitude and noise realization.

``python -m lpv_ident.evaluation.tuning --set prefilter_tau_s=0.1`` scores a configuration
(the shipped one with the given changes) on them: the a-priori k+5 forecast errors against
the noise-free truth (Table 1's protocol), the one-step errors, the invalid fraction and the
identified NG eigenvalue at the ends of the holds against the simulator's linearization.
``--long`` flies instead one 30-min noisy tuning flight (flight 0's random profile continued,
its own noise seed) and prints the k+5 errors per 3-min segment: drift over a long run.
"""

import argparse
from dataclasses import dataclass
import multiprocessing
import sys
from typing import Dict, List, Optional, Sequence, Tuple

from lpv_ident.engine.scenario import Scenario
from lpv_ident.evaluation.experiment import (dynamics_rows, PRODUCT, product_observer,
                                             run_mlos_elm, ScenarioData, simulate_scenario,
                                             summarize_all, Y_NAMES)
from lpv_ident.evaluation.metrics import error_stats
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.utils.params_file import load_yaml
from lpv_ident.utils.validation import InputError
import numpy as np
import yaml

#: (profile seed, altitude m, noise seed) of the four tuning flights.
TUNING_FLIGHTS = ((1, 500.0, 1001), (2, 1500.0, 1002), (3, 2500.0, 1003), (4, 3500.0, 1004))
TUNING_DURATION_S = 180.0
#: Profile limits: speeds (m/s), ramp rates (m/s^2), holds (s).
MAX_SPEED_MPS = 40.0
RATE_RANGE_MPS2 = (0.2, 1.0)
HOLD_RANGE_S = (5.0, 20.0)
MIN_SPEED_CHANGE_MPS = 5.0
#: A hold at least this long ends in a trim where the identified dynamics are compared.
DYNAMICS_HOLD_S = 10.0
#: Further noise realizations of a flight use its noise seed plus this step per realization.
REALIZATION_SEED_STEP = 10000
#: The long tuning flight: duration (s), segments reported, and its noise seed's offset from
#: the flight's own (a realization none of the short flights uses).
LONG_DURATION_S = 1800.0
LONG_SEGMENTS = 10
LONG_SEED_OFFSET = 555


def tuning_profile(seed: int, altitude_m: float,
                   duration_s: float = TUNING_DURATION_S) -> Scenario:
    """Return the random speed profile of ``seed``: holds joined by ramps, from hover."""
    rng = np.random.default_rng(int(seed))
    times, speeds = [0.0], [0.0]
    t, v = 0.0, 0.0
    while t < duration_s:
        t += float(rng.uniform(*HOLD_RANGE_S))
        times.append(t)
        speeds.append(v)
        target = v
        while abs(target - v) < MIN_SPEED_CHANGE_MPS:
            target = float(rng.uniform(0.0, MAX_SPEED_MPS))
        t += abs(target - v) / float(rng.uniform(*RATE_RANGE_MPS2))
        v = target
        times.append(t)
        speeds.append(v)
    return Scenario(times, speeds, [float(altitude_m)] * len(times))


def hold_ends_s(profile: Scenario, duration_s: float) -> List[float]:
    """Return the end times of the profile's holds of at least DYNAMICS_HOLD_S (s)."""
    ends = []
    for i in range(len(profile.time_s) - 1):
        t0, t1 = profile.time_s[i], profile.time_s[i + 1]
        if (profile.speed_mps[i] == profile.speed_mps[i + 1] and t1 - t0 >= DYNAMICS_HOLD_S
                and t1 <= duration_s):
            ends.append(t1)
    return ends


@dataclass(frozen=True)
class FlightScore:
    """One configuration on one tuning flight: errors in percent (Y_NAMES order)."""

    index: int
    altitude_m: float
    noisy: bool
    realization: int
    average_pct: Tuple[float, ...]
    maximum_pct: Tuple[float, ...]
    one_step_maximum_pct: Tuple[float, ...]
    invalid_fraction: float
    ng_eig_error_pct: Tuple[float, ...]


def tuning_flight(index: int, noisy: bool, duration_s: float = TUNING_DURATION_S,
                  noise_pct: float = 0.2, realization: int = 0,
                  seed_offset: int = 0) -> Tuple[ScenarioData, Scenario]:
    """
    Fly tuning flight ``index`` (0-3) with or without noise (realization 0, 1, ...).

    The noise seed is the flight's + REALIZATION_SEED_STEP * ``realization`` + ``seed_offset``.
    """
    if not 0 <= int(index) < len(TUNING_FLIGHTS):
        raise InputError(f'tuning flight {index} does not exist (0-{len(TUNING_FLIGHTS) - 1})')
    if int(realization) < 0:
        raise InputError(f'realization must be >= 0, got {realization}')
    profile_seed, altitude_m, noise_seed = TUNING_FLIGHTS[int(index)]
    profile = tuning_profile(profile_seed, altitude_m, duration_s)
    seed = noise_seed + REALIZATION_SEED_STEP * int(realization) + int(seed_offset)
    data = simulate_scenario(profile, altitude_m, noisy, noise_pct, seed, duration_s)
    return data, profile


def score_flight(config: IdentifierConfig, index: int, noisy: bool,
                 duration_s: float = TUNING_DURATION_S, horizon: int = 5,
                 realization: int = 0) -> FlightScore:
    """Run ``config`` online over one tuning flight and score it (a-priori errors only)."""
    data, profile = tuning_flight(index, noisy, duration_s, realization=realization)
    keep = [int(np.argmin(np.abs(data.t_s - t))) for t in hold_ends_s(profile, data.t_s[-1])]
    config = config.replace(sample_period_s=float(np.median(np.diff(data.t_s))))
    run = run_mlos_elm(data, config, horizon, PRODUCT, keep, product_observer())
    stats, one_step, _, _, _ = summarize_all(data, {PRODUCT: run})
    eig = tuple(float(row['ng_eig_error_pct']) for row in dynamics_rows(data, run))
    return FlightScore(int(index), float(data.altitude_m), bool(noisy), int(realization),
                       tuple(map(float, stats[PRODUCT].average)),
                       tuple(map(float, stats[PRODUCT].maximum)),
                       tuple(map(float, one_step[PRODUCT].maximum)),
                       float(run.info['invalid_fraction']), eig)


def long_flight(config: IdentifierConfig, index: int = 0,
                duration_s: float = LONG_DURATION_S,
                segments: int = LONG_SEGMENTS) -> List[Tuple[np.ndarray, np.ndarray]]:
    """
    Run ``config`` over one long noisy tuning flight; return (average %, maximum %) per segment.

    The flight continues the random profile of tuning flight ``index`` for ``duration_s``
    with 0.2 % noise from its noise seed + LONG_SEED_OFFSET; the a-priori k+5 forecast errors
    (filtered start, against the noise-free truth) are split into ``segments`` equal parts.
    """
    if int(segments) < 1:
        raise InputError(f'segments must be >= 1, got {segments}')
    data, _ = tuning_flight(index, True, duration_s, seed_offset=LONG_SEED_OFFSET)
    config = config.replace(sample_period_s=float(np.median(np.diff(data.t_s))))
    run = run_mlos_elm(data, config, 5, PRODUCT, (), product_observer())
    size = (data.n - 1) // int(segments)
    parts = []
    for i in range(int(segments)):
        rows = slice(i * size, (i + 1) * size)
        forecast, truth = run.forecast[rows], data.y_full_true[rows]
        mask = np.all(np.isfinite(forecast), axis=1)
        stats = error_stats(forecast[mask], truth[mask], Y_NAMES)
        parts.append((stats.average, stats.maximum))
    return parts


def long_table(parts: Sequence[Tuple[np.ndarray, np.ndarray]], duration_s: float) -> str:
    """Return the per-segment errors of :func:`long_flight` as a Markdown table."""
    step = duration_s / len(parts)
    lines = ['| segment (s) | k+5 average % | k+5 maximum % |', '|---|---|---|']
    for i, (avg, mx) in enumerate(parts):
        lines.append(f'| {i * step:g}-{(i + 1) * step:g} | '
                     + ' / '.join(f'{v:.4g}' for v in avg) + ' | '
                     + ' / '.join(f'{v:.4g}' for v in mx) + ' |')
    worst = np.max([mx for _, mx in parts], axis=0)
    lines.append('| **worst** | | ' + ' / '.join(f'{v:.4g}' for v in worst) + ' |')
    return '\n'.join(lines) + '\n'


def _score_job(job) -> FlightScore:
    config, index, noisy, duration_s, realization = job
    return score_flight(config, index, noisy, duration_s, realization=realization)


def score(config: IdentifierConfig, flights: Sequence[int] = range(len(TUNING_FLIGHTS)),
          noise: Sequence[bool] = (False, True), duration_s: float = TUNING_DURATION_S,
          workers: int = 1, realizations: int = 1) -> List[FlightScore]:
    """Score ``config`` on the tuning flights, in the order (flight, noise, realization)."""
    jobs = [(config, int(i), bool(n), float(duration_s), r) for i in flights for n in noise
            for r in (range(int(realizations)) if n else (0,))]
    if workers > 1 and len(jobs) > 1:
        with multiprocessing.get_context('spawn').Pool(min(workers, len(jobs))) as pool:
            return pool.map(_score_job, jobs)
    return [_score_job(job) for job in jobs]


def parse_changes(items: Sequence[str]) -> Dict[str, object]:
    """Parse ``name=value`` items (values in YAML) into a dict of configuration changes."""
    changes = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name.strip():
            raise InputError(f'--set needs name=value, got {item!r}')
        try:
            changes[name.strip()] = load_yaml(text)
        except yaml.YAMLError as error:
            raise InputError(f'--set {name.strip()}: the value is not YAML: {error}') from None
    return changes


def table(scores: Sequence[FlightScore]) -> str:
    """Return the scores as a Markdown table, with the worst row per noise setting."""
    head = ('| flight | altitude m | noise | k+5 average % | k+5 maximum % | one-step max % '
            '| invalid | NG eigenvalue |error| % (median) |\n|---|---|---|---|---|---|---|---|\n')

    def fmt(values):
        return ' / '.join(f'{v:.4g}' for v in values)

    def row(label, alt, noisy, avg, mx, one, invalid, eig):
        eig_text = f'{np.median(np.abs(eig)):.3g}' if len(eig) else '-'
        return (f'| {label} | {alt} | {"0.2 %" if noisy else "none"} | {fmt(avg)} | {fmt(mx)} '
                f'| {fmt(one)} | {invalid:.3f} | {eig_text} |\n')

    lines = [row(f'{s.index}' + (f'.{s.realization}' if s.realization else ''),
                 f'{s.altitude_m:g}', s.noisy, s.average_pct, s.maximum_pct,
                 s.one_step_maximum_pct, s.invalid_fraction, s.ng_eig_error_pct)
             for s in scores]
    for noisy in (False, True):
        group = [s for s in scores if s.noisy == noisy]
        if group:
            lines.append(row('**worst**', '', noisy,
                             np.max([s.average_pct for s in group], axis=0),
                             np.max([s.maximum_pct for s in group], axis=0),
                             np.max([s.one_step_maximum_pct for s in group], axis=0),
                             max(s.invalid_fraction for s in group),
                             [e for s in group for e in s.ng_eig_error_pct]))
    return head + ''.join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    """Score the shipped configuration (with ``--set`` changes) on the tuning flights."""
    parser = argparse.ArgumentParser(
        prog='python -m lpv_ident.evaluation.tuning',
        description='Score a product-mode configuration on the tuning flights (never the '
                    'Table 1 cases). Columns: ' + ' / '.join(Y_NAMES) + '.')
    parser.add_argument('--config', default=None,
                        help='identifier parameters file (default: the built-in defaults, '
                             'which config/identifier.yaml repeats)')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='change one identifier parameter (YAML value); repeatable')
    parser.add_argument('--flights', type=int, nargs='+',
                        default=list(range(len(TUNING_FLIGHTS))), help='flights 0-3 (all)')
    parser.add_argument('--noise', choices=('both', 'no', 'yes'), default='both')
    parser.add_argument('--realizations', type=int, default=1,
                        help='noise realizations per noisy flight (1: the noise seeds '
                             '1001-1004; more add seeds 10000 apart)')
    parser.add_argument('--duration-s', type=float, default=None,
                        help=f'flight duration, s (default {TUNING_DURATION_S:g}; with --long '
                             f'{LONG_DURATION_S:g})')
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--long', action='store_true',
                        help='fly the 30-min noisy tuning flight instead (first of --flights;'
                             ' --duration-s applies if given) and print its segments')
    args = parser.parse_args(argv)
    try:
        config = (IdentifierConfig.from_yaml(args.config) if args.config
                  else IdentifierConfig())
        config = config.replace(**parse_changes(args.set))
        noise = {'both': (False, True), 'no': (False,), 'yes': (True,)}[args.noise]
        if args.realizations < 1:
            raise InputError(f'--realizations must be >= 1, got {args.realizations}')
        if args.long:
            duration = LONG_DURATION_S if args.duration_s is None else args.duration_s
            print(long_table(long_flight(config, args.flights[0], duration), duration), end='')
            return 0
        duration = TUNING_DURATION_S if args.duration_s is None else args.duration_s
        scores = score(config, args.flights, noise, duration, args.workers,
                       args.realizations)
    except (InputError, TypeError, ValueError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    print(table(scores), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
