"""
Command line entry point of the evaluation: ``evaluate --output-dir DIR [options]``.

Runs the paper's Figure 3 scenario at the chosen altitudes with and without 0.2 % noise for
MLOS-ELM (paper and product mode), EME and RLS (see :mod:`lpv_ident.evaluation.experiment`),
the robustness studies of :mod:`lpv_ident.evaluation.robustness` (noise and seed sweeps, the
long run, the two-state plant, noise levels 0.05-1 %) and writes table1.md, table1.csv,
report.md and the figures (:mod:`lpv_ident.evaluation.report`) into DIR.
"""

import argparse
from pathlib import Path
import sys
import time
from typing import List, Optional

from lpv_ident.evaluation import robustness
from lpv_ident.evaluation.experiment import EvaluationSettings, RANGE_POLICIES, run_evaluation
from lpv_ident.evaluation.report import targets_markdown, write_report
from lpv_ident.utils.validation import InputError

QUICK_DURATION_S = 60.0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the evaluation command."""
    parser = argparse.ArgumentParser(
        prog='evaluate', description='Reproduce Table 1 and Figures 4-8 of the paper on the '
        'engine simulator: MLOS-ELM vs EME vs RLS, k+p prediction errors.')
    parser.add_argument('--output-dir', '-o', default='evaluation_output',
                        help='directory for tables, figures and report (created)')
    parser.add_argument('--altitudes', type=float, nargs='+',
                        default=[0.0, 1000.0, 2000.0, 3000.0, 4000.0],
                        help='altitudes in m (default: 0 1000 2000 3000 4000)')
    parser.add_argument('--quick', action='store_true',
                        help=f'fly only the first {QUICK_DURATION_S:g} s of the scenario')
    parser.add_argument('--duration-s', type=float, default=None,
                        help='fly only the first DURATION_S seconds (overrides --quick)')
    parser.add_argument('--noise', choices=('both', 'no', 'yes'), default='both',
                        help='cases without noise, with noise, or both (default)')
    parser.add_argument('--horizon', type=int, default=5, help='prediction steps p (5)')
    parser.add_argument('--ranges', choices=RANGE_POLICIES, default='data',
                        help='Eq. 5 ranges: min/max of the case data (paper), full scale, or '
                             'the shipped config/identifier.yaml ranges')
    parser.add_argument('--warmup-s', type=float, default=0.0,
                        help='leave the first seconds out of the statistics (default 0)')
    parser.add_argument('--no-product', action='store_true',
                        help='skip the MLOS-ELM product-mode runs')
    parser.add_argument('--seeds', type=int, default=10,
                        help='noise realizations and hidden-layer seeds of the sweeps (10; 0 = '
                             'no sweeps)')
    parser.add_argument('--long-run-flights', type=int, default=10,
                        help='back-to-back noisy flights of the long run (10 = 30 min; 0 = none)')
    parser.add_argument('--noise-levels', type=float, nargs='*',
                        default=list(robustness.NOISE_LEVELS_PCT),
                        help='sensor-noise bounds (%%) of the noise-level sweep at '
                             f'{robustness.NOISE_LEVEL_ALTITUDE_M:g} m (default: '
                             + ' '.join(f'{v:g}' for v in robustness.NOISE_LEVELS_PCT)
                             + '; none given = no sweep)')
    parser.add_argument('--no-two-state', action='store_true',
                        help='skip the dynamics check on the two-state plant')
    parser.add_argument('--seed', type=int, default=0, help='noise seed base (0)')
    parser.add_argument('--workers', type=int, default=2, help='processes (2)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run the evaluation; return 0 on success, 2 on bad arguments."""
    args = build_parser().parse_args(argv)
    duration = args.duration_s if args.duration_s is not None else (
        QUICK_DURATION_S if args.quick else 0.0)
    noise = {'both': (False, True), 'no': (False,), 'yes': (True,)}[args.noise]
    try:
        settings = EvaluationSettings(altitudes_m=tuple(args.altitudes), noise=noise,
                                      horizon=args.horizon, seed=args.seed,
                                      duration_s=duration, ranges=args.ranges,
                                      product=not args.no_product, warmup_s=args.warmup_s)
        if args.seeds < 0 or args.long_run_flights < 0:
            raise InputError('--seeds and --long-run-flights must be >= 0')
        try:   # checked now, not after the minutes of the evaluation; none = no sweep
            if args.noise_levels:
                robustness.noise_levels(args.noise_levels)
        except InputError as exc:
            raise InputError(f'--noise-levels: {exc}') from None
    except InputError as exc:
        print(f'evaluate: {exc}', file=sys.stderr)
        return 2
    start = time.perf_counter()
    results = run_evaluation(settings, workers=args.workers, progress=not args.no_progress)
    extras = {}
    if not args.no_product:
        if args.seeds and True in noise:
            extras['noise_sweep'] = robustness.seed_sweep(settings, args.seeds, 'noise',
                                                          args.workers)
            extras['placement_sweep'] = robustness.seed_sweep(settings, args.seeds,
                                                              'placement', args.workers)
        if args.long_run_flights and True in noise:
            extras['long_run'] = robustness.long_run(settings, args.long_run_flights)
        if args.noise_levels and True in noise:
            extras['noise_levels'] = robustness.noise_level_sweep(
                settings, args.noise_levels, workers=args.workers)
        if not args.no_two_state:
            extras['two_state'] = robustness.two_state_dynamics(settings, args.workers)
    paths = write_report(results, Path(args.output_dir), extras)
    print(targets_markdown(results, extras))
    print(f'wrote {", ".join(str(p) for p in paths.values())}')
    print(f'evaluation took {time.perf_counter() - start:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
