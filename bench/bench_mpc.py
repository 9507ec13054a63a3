"""
Benchmark: LTV-MPC on the published LPV model versus the built-in NP governor.

Scenario: the paper's Figure 3 (0 -> 30 -> 0 m/s over 180 s, 9000 samples at 50 Hz) at 0, 2000
and 4000 m, noise-free or (``--noise``) with 0.2 % noise on everything the identifier, the MPC
and the governor see, the identifier in paper mode (noise-free default) or product mode
(``--mode product``, the default with ``--noise``). Governor: the simulator in 'governor'
mode. MPC: the simulator in 'external' mode, MLOS-ELM online on every sample (trained first
on the identification flight of :func:`lpv_ident.mpc.closed_loop.identification_flight` at
the same altitude) and
:class:`lpv_ident.mpc.ltv_mpc.LTVMPC` with the default MPCConfig (N = 20).

Printed per altitude and controller: max and rms |np - 100 %|, limit violations (samples above
ng / P3 / T44 limits, outside the Wf limits or beyond the Wf rate limit), fuel used per engine
over the flight, the rms fuel-flow move a sample (g/s), samples under the governor (MPC
fallback), and the QP solve time per sample
p50/p99 of the warm-started OSQP against the baseline run in the same process on the same QPs:
a cold-started OSQP (fresh setup per sample, no warm start). Targets: MPC max deviation <= 1/2
of the governor's, zero violations, warm p99 <= 5 ms.

``--oracle`` hands the MPC the simulator's own two-state linearization at hover
(:func:`lpv_ident.evaluation.dynamics.discrete_plant_model`) instead of the identified models:
a ceiling check of the controller itself (the identifier still runs, its models unused).
``--set name=value`` changes an MPCConfig field (e.g. ``state_estimate=filtered``);
``--load-feed-forward`` gives the MPC the load power per engine as a measured disturbance
(``load_inertia_kgm2`` and ``np_rated_rpm`` of the simulator's rotor and engine);
``--load-input`` makes it a second input of the identified model instead
(:func:`lpv_ident.mpc.closed_loop.with_load_input`), which the MPC holds over its horizon;
``--identifier-set name=value`` changes an identifier setting (e.g. ``estimator=ls``: with
``--load-input`` the identifier of :func:`lpv_ident.mpc.closed_loop.for_mpc_loop`).
``--tuning-flight i`` flies the speed profile of tuning flight i
(:data:`lpv_ident.evaluation.tuning.TUNING_FLIGHTS`, at each ``--altitudes``) instead of
Figure 3, and ``--seed`` sets the noise seed (0): MPC settings are chosen there, never on the
reported Figure 3 runs (docs/mpc.md). A third
row flies the governor without its load-demand feed-forward (``GovernorConfig(
load_feed_forward=False)``, feedback only, as the MPC is).

Run: ``.venv/bin/python bench/bench_mpc.py [--altitudes 0 2000 4000] [--duration 0]
[--noise] [--mode paper|product] [--oracle] [--set name=value ...] [--load-feed-forward]
[--load-input] [--identifier-set name=value ...] [--tuning-flight i] [--seed s]``.
"""

import argparse
from pathlib import Path
import sys
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))   # runs from a checkout, installed or not

from lpv_ident.engine.governor import GovernorConfig  # noqa: E402
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig  # noqa: E402
from lpv_ident.evaluation.dynamics import discrete_plant_model  # noqa: E402
from lpv_ident.evaluation.tuning import (parse_changes, TUNING_FLIGHTS,  # noqa: E402
                                         tuning_profile)
from lpv_ident.identification.config import PRODUCT_RANGES  # noqa: E402
from lpv_ident.identification.mlos_elm import MLOSELM  # noqa: E402
from lpv_ident.mpc.closed_loop import (identification_flight, identifier_config,  # noqa: E402
                                       run_loop, with_load_input)
from lpv_ident.mpc.ltv_mpc import MPCConfig  # noqa: E402
from lpv_ident.utils.validation import InputError  # noqa: E402
import numpy as np  # noqa: E402

TARGET_RATIO = 0.5
TARGET_P99_MS = 5.0


def percentiles_ms(times: np.ndarray) -> tuple:
    """Return (p50, p99) in ms of the non-zero solve times."""
    solved = times[times > 0.0]
    if solved.size == 0:
        return (float('nan'), float('nan'))   # no QP was solved (the MPC fell back)
    return tuple(float(np.percentile(solved, q)) * 1e3 for q in (50, 99))


def mode_settings(mode: str) -> dict:
    """Return the identifier settings of the loop: paper mode, or the shipped product mode."""
    return {} if mode == 'paper' else {'mode': 'product', 'delta_pct': 0.005,
                                       'range_min': PRODUCT_RANGES[0],
                                       'range_max': PRODUCT_RANGES[1]}


def main() -> None:
    """Run every altitude and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--altitudes', type=float, nargs='+', default=[0.0, 2000.0, 4000.0])
    parser.add_argument('--duration', type=float, default=0.0, help='s; 0 = whole scenario')
    parser.add_argument('--noise', action='store_true', help='0.2 %% noise on every sensor')
    parser.add_argument('--mode', choices=('paper', 'product'), default=None,
                        help='identifier mode (default: paper, product with --noise)')
    parser.add_argument('--oracle', action='store_true',
                        help="MPC on the simulator's own linearization, not the identified model")
    parser.add_argument('--set', nargs='*', default=[], metavar='NAME=VALUE',
                        help='MPCConfig changes')
    parser.add_argument('--load-feed-forward', action='store_true',
                        help="the simulator rotor's load as a measured disturbance of the MPC")
    parser.add_argument('--load-input', action='store_true',
                        help="the load power as the identified model's second input")
    parser.add_argument('--identifier-set', nargs='*', default=[], metavar='NAME=VALUE',
                        help='identifier setting changes (e.g. estimator=ls)')
    parser.add_argument('--tuning-flight', type=int, default=None,
                        choices=range(len(TUNING_FLIGHTS)),
                        help="fly this tuning flight's speed profile instead of Figure 3")
    parser.add_argument('--seed', type=int, default=0, help='noise seed')
    args = parser.parse_args()
    mode = args.mode or ('product' if args.noise else 'paper')
    if args.load_feed_forward and args.load_input:
        parser.error('--load-feed-forward and --load-input count the load twice; give one')
    try:
        changes = parse_changes(args.set)
    except InputError as error:
        parser.error(str(error))
    if args.load_feed_forward:
        sim = EngineSimulator(SimulatorConfig())
        changes.update(load_inertia_kgm2=sim.rotor.inertia_per_engine_kgm2,
                       np_rated_rpm=sim.engine.params.np_design_rpm)
        args.set.append(f'load_inertia_kgm2={changes["load_inertia_kgm2"]:.4g}')
    try:                                      # unknown names and bad values refused
        config = MPCConfig.from_dict(changes)
        settings = identifier_config(**{**mode_settings(mode),
                                        **parse_changes(args.identifier_set)})
    except InputError as error:
        parser.error(str(error))
    if args.load_input:
        settings = with_load_input(settings)
    flight = ('Figure 3' if args.tuning_flight is None
              else f'tuning flight {args.tuning_flight}')
    print(f'{flight} scenario, noise seed {args.seed}, MPC N = {config.horizon}, sample '
          f'{config.sample_period_s:g} s, '
          f'{"0.2 % noise on every sensor" if args.noise else "noise-free"}, identifier '
          f'{mode} mode{" with the load as input" if args.load_input else ""}'
          f'{", MPC on the plant linearization (oracle)" if args.oracle else ""}'
          f'{", " + " ".join(args.set) if args.set else ""}'
          f'{", identifier " + " ".join(args.identifier_set) if args.identifier_set else ""}')
    header = ('altitude_m', 'controller', 'np_max_dev_pct', 'np_rms_dev_pct', 'violations',
              'fuel_kg', 'wf_move_rms_gps', 'governor_samples', 'qp_p50_ms', 'qp_p99_ms',
              'cold_p50_ms', 'cold_p99_ms')
    print(' | '.join(header))
    verdicts = []
    for altitude in args.altitudes:
        flown = {'noise': args.noise, 'seed': args.seed, 'profile': None if (
            args.tuning_flight is None) else tuning_profile(
                TUNING_FLIGHTS[args.tuning_flight][0], altitude)}
        governor = run_loop(altitude, 'governor', config, args.duration, **flown
                            ).figures(config)
        feedback_only = run_loop(altitude, 'governor', config, args.duration,
                                 governor_config=GovernorConfig(load_feed_forward=False),
                                 **flown).figures(config)
        identifier = MLOSELM(settings)
        k = identification_flight(identifier, altitude, seed=args.seed, noise=args.noise)
        wall = time.perf_counter()
        oracle = (discrete_plant_model(altitude, 0.0, config.sample_period_s) if args.oracle
                  else None)
        loop = run_loop(altitude, 'mpc', config, args.duration, identifier, k + 10,
                        cold_baseline=True, **flown,
                        corrupt=None if oracle is None else (lambda i, model: oracle))
        wall = time.perf_counter() - wall
        mpc = loop.figures(config)
        warm_ms, cold_ms = percentiles_ms(loop.solve_time_s), percentiles_ms(
            loop.cold_solve_time_s)
        for name, fig, qp, cold in (('governor', governor, ('-', '-'), ('-', '-')),
                                    ('governor, no feed-forward', feedback_only, ('-', '-'),
                                     ('-', '-')),
                                    ('mpc', mpc, warm_ms, cold_ms)):
            violations = sum(fig[key] for key in fig if key.endswith('violations'))
            cells = (f'{altitude:g}', name, f"{fig['np_max_dev_pct']:.4f}",
                     f"{fig['np_rms_dev_pct']:.4f}", str(violations), f"{fig['fuel_kg']:.4f}",
                     f"{fig['wf_move_rms_gps']:.3f}",
                     str(fig['governor_samples'])) + tuple(
                         v if isinstance(v, str) else f'{v:.3f}' for v in qp + cold)
            print(' | '.join(cells))
        ratio = mpc['np_max_dev_pct'] / governor['np_max_dev_pct']
        violations = {key: mpc[key] for key in mpc if key.endswith('violations') and mpc[key]}
        verdicts.append(
            f'{altitude:g} m: max-deviation ratio MPC/governor {ratio:.3f} (target <= '
            f'{TARGET_RATIO}), rms ratio {mpc["np_rms_dev_pct"] / governor["np_rms_dev_pct"]:.3f}'
            f', violations {violations or 0}, warm p99 {warm_ms[1]:.3f} ms (target <= '
            f'{TARGET_P99_MS:g}), against the governor without its load-demand feed-forward '
            f'{mpc["np_max_dev_pct"] / feedback_only["np_max_dev_pct"]:.3f}, cold/warm p50 '
            f'{cold_ms[0] / warm_ms[0]:.2f}x, p99 {cold_ms[1] / warm_ms[1]:.2f}x, statuses '
            f'{loop.status_counts}, '
            f'closed loop {wall:.1f} s wall')
    print()
    print('\n'.join(verdicts))


if __name__ == '__main__':
    main()
