"""
Offline identification: run MLOS-ELM over recorded or simulated samples and report its errors.

``identify_offline`` reads samples from a CSV file (one column per signal, named as in the
identifier configuration) or simulates them with the engine simulator, runs the identifier
sample by sample exactly as online, and prints the a-priori one-step errors (Eq. 15) and the
k+p prediction errors (Eq. 20 with the recorded future inputs) per output, the forecasts
starting where the predictor's do (``--start-state``: the state observer's estimate by
default, or the measured state). It can also print
normalization ranges derived from the data, save the identifier state and all models.
"""

import argparse
from pathlib import Path
import sys
from typing import Dict, List, Optional

from lpv_ident.evaluation.metrics import error_stats
from lpv_ident.identification.config import IdentifierConfig, MODES
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.normalization import Normalizer
from lpv_ident.identification.prediction import predict
from lpv_ident.identification.state_observer import START_STATES, StateObserver
from lpv_ident.utils.resources import config_dir
from lpv_ident.utils.validation import InputError
import numpy as np


def load_csv(path: Path, names: List[str]) -> Dict[str, np.ndarray]:
    """Read the columns ``names`` (and ``k`` if present) of a CSV file with a header row."""
    if not path.is_file():
        raise InputError(f'sample file not found: {path}')
    table = np.genfromtxt(path, delimiter=',', names=True, dtype=np.float64, encoding='utf-8')
    columns = table.dtype.names or ()
    missing = [name for name in names if name not in columns]
    if missing:
        raise InputError(f'{path}: missing column(s) {missing}; found {list(columns)}')
    data = {name: np.atleast_1d(table[name]) for name in names}
    n_rows = len(data[names[0]])
    data['k'] = (np.atleast_1d(table['k']).astype(np.int64) if 'k' in columns
                 else np.arange(n_rows))
    return data


def simulate(scenario: str, altitude_m: float, noise: bool, seed: int) -> Dict[str, np.ndarray]:
    """Run the engine simulator; measured (noisy if asked) values under the signal names."""
    from lpv_ident.engine.simulator import EngineSimulator, SIGNALS, SimulatorConfig
    sim = EngineSimulator(SimulatorConfig(scenario=scenario, altitude_m=altitude_m,
                                          noise=noise, seed=seed))
    run = sim.run()
    data = {name: run[name + '_meas'] for name in SIGNALS}
    data['k'] = run['k']
    data.update({name + '_true': run[name] for name in SIGNALS})
    return data


def identify(config: IdentifierConfig, data: Dict[str, np.ndarray], horizon: int,
             truth: Optional[Dict[str, np.ndarray]] = None,
             start_state: str = 'filtered') -> dict:
    """
    Run MLOS-ELM over ``data`` and score it; ``truth`` (noise-free values) is the reference.

    Forecasts start from the :class:`StateObserver` estimate with its output disturbance
    (``start_state`` 'filtered', restarted after a rejected sample or an index gap, as in the
    predictor) or from the measured state ('measured').

    Returns the identifier, the a-priori one-step errors and the k+horizon prediction errors
    as :class:`lpv_ident.evaluation.metrics.ErrorStats` over the output y = [x, outputs].
    """
    truth = truth or data
    x = np.c_[[data[n] for n in config.state_names]].T
    u = np.c_[[data[n] for n in config.input_names]].T
    y = np.c_[[data[n] for n in config.output_names]].T
    y_true = np.c_[[truth[n] for n in config.state_names + config.output_names]].T
    if start_state not in START_STATES:
        raise InputError(f'start_state must be one of {START_STATES}, got {start_state!r}')
    ident = MLOSELM(config)
    observer = StateObserver(ident.nx, len(config.input_names), len(config.output_names))
    models, starts = [], []
    prior, target = [], []
    last = None
    for i, k in enumerate(data['k']):
        result = ident.step(int(k), x[i], u[i], y[i])
        models.append(result.model if result.accepted else None)
        starts.append((x[i], None))
        if result.model is not None and result.accepted and start_state == 'filtered':
            x0 = observer.update(result.model.to_physical(), x[i], u[i], y[i],
                                 restart=last is None or int(k) != last + 1)
            starts[-1] = (x0, observer.disturbance)
            last = int(k)
        if result.error_pct is not None:
            prior.append(result.y_prior)
            # The a-priori output predicts [x(k), y(k-1)]: compare with the true values.
            target.append(np.r_[y_true[i, :ident.nx], y_true[i - 1, ident.nx:]])
    names = config.state_names + config.output_names
    one_step = error_stats(np.array(prior), np.array(target), names) if prior else None
    predicted, actual = [], []
    for i in range(len(models) - horizon):
        if models[i] is None or data['k'][i + horizon] != data['k'][i] + horizon:
            continue
        x0, offset = starts[i]
        forecast = predict(models[i], x0, horizon, u_future=u[i:i + horizon + 1],
                           output_offset=offset)
        predicted.append(forecast.y[horizon])
        actual.append(y_true[i + horizon])
    ahead = error_stats(np.array(predicted), np.array(actual), names) if predicted else None
    return {'identifier': ident, 'models': models, 'one_step': one_step, 'ahead': ahead}


def ranges_yaml(names, data: Dict[str, np.ndarray], pad_fraction: float) -> str:
    """Return range_min/range_max lines for config/identifier.yaml derived from ``data``."""
    norm = Normalizer.from_data(names, np.c_[[data[n] for n in names]].T, pad_fraction)
    low = ', '.join(f'{v:.6g}' for v in norm.d_min)
    high = ', '.join(f'{v:.6g}' for v in norm.d_max)
    return f'    range_min: [{low}]\n    range_max: [{high}]'


def format_stats(title: str, stats) -> str:
    """Readable table of an ErrorStats (percent)."""
    if stats is None:
        return f'{title}: no samples'
    rows = [f'{title} ({stats.n_samples} samples), |relative error| in %:',
            f'    {"output":>8s} {"mean":>10s} {"max":>10s} {"std":>10s}']
    for name, mean, peak, std in zip(stats.names, stats.average, stats.maximum, stats.std):
        rows.append(f'    {name:>8s} {mean:10.5f} {peak:10.5f} {std:10.5f}')
    return '\n'.join(rows)


def main(argv: Optional[List[str]] = None) -> int:
    """Command-line entry point (``identify_offline``)."""
    parser = argparse.ArgumentParser(
        prog='identify_offline',
        description='Run MLOS-ELM over a CSV log or a simulated scenario and report a-priori '
                    'one-step (Eq. 15) and k+p (Eq. 20) errors.')
    source = parser.add_mutually_exclusive_group()
    source.add_argument('--csv', type=Path, help='CSV with a header naming the signals')
    source.add_argument('--scenario', default='figure3',
                        help='simulator scenario: figure3, fuel_steps or a profile file')
    parser.add_argument('--altitude-m', type=float, default=0.0)
    parser.add_argument('--noise', action='store_true', help='0.2 %% measurement noise')
    parser.add_argument('--seed', type=int, default=0, help='noise seed')
    parser.add_argument('--params-file', type=Path,
                        default=config_dir() / 'identifier.yaml')
    parser.add_argument('--mode', choices=list(MODES), help='override the mode')
    parser.add_argument('--horizon', type=int, default=5, help='p of the k+p prediction')
    parser.add_argument('--start-state', choices=START_STATES, default='filtered',
                        help="forecast start: the predictor's state observer (default) or the "
                             'measured state (Eq. 20)')
    parser.add_argument('--ranges-from-data', action='store_true',
                        help='take the Eq. 5 ranges from the data itself (as the paper does; '
                             'not causal)')
    parser.add_argument('--print-ranges', action='store_true',
                        help='print YAML range lines derived from the data and exit')
    parser.add_argument('--save-state', type=Path, help='write the final identifier state')
    args = parser.parse_args(argv)
    try:
        config = IdentifierConfig.from_yaml(args.params_file)
        if args.mode:
            config = config.replace(mode=args.mode)
        if args.horizon < 1:
            raise InputError(f'--horizon must be >= 1, got {args.horizon}')
        names = list(config.signal_names)
        if args.csv is not None:
            data, truth, label = load_csv(args.csv, names), None, str(args.csv)
        else:
            data = simulate(args.scenario, args.altitude_m, args.noise, args.seed)
            truth = {name: data[name + '_true'] for name in names}
            label = (f'simulator scenario {args.scenario} at {args.altitude_m:g} m, '
                     f'noise {"0.2 %" if args.noise else "off"}')
        if args.print_ranges:
            print(ranges_yaml(names, data, 0.02))
            return 0
        if args.ranges_from_data:
            norm = Normalizer.from_data(names, np.c_[[data[n] for n in names]].T, 0.0)
            config = config.with_ranges(norm)
        report = identify(config, data, args.horizon, truth, args.start_state)
    except (InputError, OSError) as exc:
        print(f'identify_offline: error: {exc}', file=sys.stderr)
        return 2
    ident = report['identifier']
    counters = ident.counters()
    print(f'MLOS-ELM ({config.mode} mode, delta = {config.delta_pct:g} %, '
          f'lambda = {config.ridge_lambda:g}) on {label}')
    print(f'samples {counters["samples"]}, training pairs {counters["trained"]}, '
          f'updates {counters["updates"]}, rejected {sum(counters["rejected"].values())} '
          f'{ {k: v for k, v in counters["rejected"].items() if v} }')
    reference = 'noise-free simulator values' if truth is not None else 'the recorded values'
    print(format_stats(f'a-priori one-step error (Eq. 15) against {reference}',
                       report['one_step']))
    print(format_stats(f'k+{args.horizon} prediction error (Eq. 20, recorded inputs, '
                       f'{args.start_state} start)', report['ahead']))
    if args.save_state:
        ident.save(args.save_state)
        print(f'identifier state written to {args.save_state}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
