"""
Evaluation that cannot flatter: seeds, noise realizations, long runs, the two-state plant.

- :func:`seed_sweep`: product mode on the noisy Figure 3 cases over many noise realizations
  (``kind='noise'``: the mirrored hidden layer is seed-free, so the noise is what varies) or
  over hidden-layer seeds of the random placement option (``kind='placement'``).
- :func:`long_run`: ``flights`` Figure 3 flights back to back with fresh noise (30 min for 10),
  the identifier never reset; per-flight statistics show any drift.
- :func:`two_state_dynamics`: the identified NG and NP modes and NG gain against the
  linearization of the two-state plant (no heat-sink lag), where the identifier's two-state
  structure can be exact.
- :func:`noise_level_sweep`: product mode (shipped, and with ``estimator: ls``), RLS and
  paper mode on one Figure 3 flight with the sensor-noise bound from 0.05 % to 1 % (Table 1
  has 0.2 % only): how the errors scale with noise a user's sensors may have.

Every figure is a-priori (forecasts of the model available at k) against the noise-free
simulator, as in :mod:`lpv_ident.evaluation.experiment`.
"""

from dataclasses import dataclass, replace
import multiprocessing
from typing import Dict, List, Sequence, Tuple

from lpv_ident.evaluation.baselines.rls import RLSConfig
from lpv_ident.evaluation.experiment import (case_seed, dynamics_rows, DYNAMICS_TIMES_S,
                                             EvaluationSettings, identifier_config, PAPER,
                                             PRODUCT, product_config, product_observer,
                                             run_mlos_elm, run_rls, simulate_figure3, Y_NAMES)
from lpv_ident.evaluation.metrics import error_stats, ErrorStats
from lpv_ident.utils.validation import as_array, as_scalar, InputError
import numpy as np


@dataclass(frozen=True)
class SweepResult:
    """One run of the sweep: altitude, seed and its k+p statistics."""

    kind: str
    altitude_m: float
    seed: int
    stats: ErrorStats
    invalid_fraction: float


def _map(function, jobs: Sequence, workers: int) -> List:
    """Run ``function`` over ``jobs`` in ``workers`` forked processes (order kept)."""
    if workers <= 1 or len(jobs) <= 1:
        return [function(job) for job in jobs]
    with multiprocessing.get_context('fork').Pool(min(workers, len(jobs))) as pool:
        return pool.map(function, jobs)


def _statistics(data, run) -> ErrorStats:
    mask = np.all(np.isfinite(run.forecast), axis=1)
    return error_stats(run.forecast[mask], data.y_full_true[mask], Y_NAMES, data.t_s[mask])


def _sweep_job(job) -> SweepResult:
    kind, altitude_m, seed, settings = job
    noise_seed = case_seed(altitude_m, True, settings.seed + (seed + 1 if kind == 'noise' else 0))
    data = simulate_figure3(altitude_m, True, settings.noise_pct, noise_seed,
                            settings.duration_s)
    config = product_config(data)
    if kind == 'placement':
        config = config.replace(placement='random', seed=int(seed))
    run = run_mlos_elm(data, config, int(settings.horizon), PRODUCT, (), product_observer())
    return SweepResult(kind, float(altitude_m), int(seed), _statistics(data, run),
                       run.info['invalid_fraction'])


def seed_sweep(settings: EvaluationSettings, n_seeds: int, kind: str = 'noise',
               workers: int = 2) -> List[SweepResult]:
    """Product mode over ``n_seeds`` noise realizations or hidden-layer seeds, every altitude."""
    n_seeds = int(as_scalar('n_seeds', n_seeds, 1, 1000))
    if kind not in ('noise', 'placement'):
        raise ValueError(f"kind must be 'noise' or 'placement', got {kind!r}")
    jobs = [(kind, altitude, seed, settings) for altitude in settings.altitudes_m
            for seed in range(n_seeds)]
    return _map(_sweep_job, jobs, workers)


def worst_over_seeds(results: Sequence[SweepResult]) -> Dict[float, Tuple[np.ndarray, ...]]:
    """Return {altitude: (worst average, worst maximum, seed of the worst P3 max)}."""
    out = {}
    for altitude in sorted({r.altitude_m for r in results}):
        runs = [r for r in results if r.altitude_m == altitude]
        averages = np.array([r.stats.average for r in runs])
        maxima = np.array([r.stats.maximum for r in runs])
        out[altitude] = (averages.max(axis=0), maxima.max(axis=0),
                         runs[int(np.argmax(maxima[:, 2]))].seed)
    return out


@dataclass(frozen=True)
class LongRunResult:
    """Per-flight k+p statistics of one identifier over back-to-back flights."""

    altitude_m: float
    flights: List[ErrorStats]
    invalid_fraction: float
    gated: int


def long_run(settings: EvaluationSettings, flights: int = 10,
             altitude_m: float = 2000.0) -> LongRunResult:
    """Fly ``flights`` Figure 3 flights back to back (fresh noise), never resetting."""
    flights = int(as_scalar('flights', flights, 1, 1000))
    data = simulate_figure3(altitude_m, True, settings.noise_pct,
                            case_seed(altitude_m, True, settings.seed + 7919), 0.0, flights)
    run = run_mlos_elm(data, product_config(data), int(settings.horizon), PRODUCT, (),
                       product_observer())
    per = (data.n - 1) // flights
    stats = []
    for i in range(flights):
        rows = slice(i * per, (i + 1) * per)
        forecast, truth = run.forecast[rows], data.y_full_true[rows]
        mask = np.all(np.isfinite(forecast), axis=1)
        stats.append(error_stats(forecast[mask], truth[mask], Y_NAMES))
    return LongRunResult(float(altitude_m), stats, run.info['invalid_fraction'],
                         int(run.info['n_gated']))


def _two_state_job(job) -> List[dict]:
    altitude_m, noisy, settings = job
    data = simulate_figure3(altitude_m, noisy, settings.noise_pct,
                            case_seed(altitude_m, noisy, settings.seed + 104729), 0.0,
                            heat_sink=False)
    keep = [int(np.argmin(np.abs(data.t_s - t))) for t in DYNAMICS_TIMES_S]
    rows = []
    runs = (run_mlos_elm(data, product_config(data), int(settings.horizon), PRODUCT, keep),
            run_mlos_elm(data, identifier_config(data, settings), int(settings.horizon),
                         PAPER, keep))
    for run in runs:
        rows += dynamics_rows(data, run, heat_sink=False)
    return rows


def two_state_dynamics(settings: EvaluationSettings, workers: int = 2) -> List[dict]:
    """Dynamics rows on the two-state plant (heat sink off) at every case of ``settings``."""
    flat = replace(settings, heat_sink=False)
    jobs = [(altitude, noisy, flat) for altitude, noisy in settings.cases()]
    return [row for rows in _map(_two_state_job, jobs, workers) for row in rows]


#: Sensor-noise bounds of :func:`noise_level_sweep`, % (uniform +-bound, as Table 1's 0.2 %).
NOISE_LEVELS_PCT = (0.05, 0.1, 0.2, 0.5, 1.0)
#: Altitude of the noise-level sweep, m (the long run's).
NOISE_LEVEL_ALTITUDE_M = 2000.0
#: Offset of the sweep's noise seed from the Table 1 case's (one draw, scaled per level).
NOISE_LEVEL_SEED_OFFSET = 15485863
#: Name of the sweep's product-mode run with ``estimator: ls`` (before 'auto' was the default).
PRODUCT_LS = f'{PRODUCT} (estimator ls)'


@dataclass(frozen=True)
class NoiseLevelResult:
    """One noise level: k+p statistics per method, invalid-model fraction per product run."""

    noise_pct: float
    altitude_m: float
    stats: Dict[str, ErrorStats]
    invalid_fraction: Dict[str, float]


def _noise_level_job(job) -> NoiseLevelResult:
    noise_pct, altitude_m, settings = job
    seed = case_seed(altitude_m, True, settings.seed + NOISE_LEVEL_SEED_OFFSET)
    data = simulate_figure3(altitude_m, True, noise_pct, seed, settings.duration_s)
    horizon = int(settings.horizon)
    paper_config = identifier_config(data, settings)
    config = product_config(data)
    runs = (run_mlos_elm(data, config, horizon, PRODUCT, (), product_observer()),
            run_mlos_elm(data, config.replace(estimator='ls'), horizon, PRODUCT_LS, (),
                         product_observer()),
            run_rls(data, RLSConfig(forgetting=settings.rls_forgetting), horizon, paper_config),
            run_mlos_elm(data, paper_config, horizon, PAPER))
    return NoiseLevelResult(float(noise_pct), float(altitude_m),
                            {run.name: _statistics(data, run) for run in runs},
                            {run.name: run.info['invalid_fraction'] for run in runs[:2]})


def noise_levels(levels_pct: Sequence[float]) -> np.ndarray:
    """Return ``levels_pct`` as an array, or raise InputError unless each is in (0, 10] %."""
    levels = as_array('levels_pct', levels_pct, (None,))
    if levels.size == 0 or not np.all((levels > 0.0) & (levels <= 10.0)):
        raise InputError(f'noise levels must be in (0, 10] %, got {levels.tolist()}')
    return levels


def noise_level_sweep(settings: EvaluationSettings, levels_pct: Sequence[float] = NOISE_LEVELS_PCT,
                      altitude_m: float = NOISE_LEVEL_ALTITUDE_M,
                      workers: int = 2) -> List[NoiseLevelResult]:
    """
    Fly the Figure 3 flight at ``altitude_m`` once per noise bound in ``levels_pct`` (%).

    Every level uses the same noise seed, so the draws are the same and only their bound
    changes. Product mode (both estimators) forecasts from the filtered start, RLS and paper
    mode from the measured state (as in Table 1).
    """
    levels = noise_levels(levels_pct)
    altitude_m = as_scalar('altitude_m', altitude_m, -500.0, 6000.0)
    jobs = [(float(level), altitude_m, settings) for level in levels]
    return _map(_noise_level_job, jobs, workers)
