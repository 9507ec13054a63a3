"""
The paper's Section 5 evaluation on our engine simulator, for MLOS-ELM and the baselines.

One *case* is the Figure 3 forward-speed scenario at one altitude, with or without measurement
noise. Every method sees the measured (possibly noisy) samples one by one, online; at every
sample k its current model makes an a-priori k+p forecast (Eq. 19-20) from the measured state
x(k) (product mode: from the predictor's filtered state, the default ``start_state``) with
the simulator's actual inputs u(k..k+p) (the paper's "input series of the CLM"). The
forecast of y(k+p) is compared with the simulator's NOISE-FREE y(k+p). Statistics are taken over
the samples k+p that every method could forecast (so all methods share one sample set).

The one-step approximation of Figure 4 is each method's a-priori estimate of the training
target [x(k), y(k-1)] from the data up to k-1 (for MLOS-ELM: the network output of Eq. 12
before the update of sample k), against the noise-free signals.

Methods: ``MLOS-ELM paper`` (paper mode, Eqs. 10-17, data ranges: the reproduction column),
``MLOS-ELM product`` (product mode with the shipped ``config/identifier.yaml``, the mode users
run), ``EME`` (fitted once at 1000 m, similarity transformation elsewhere) and ``RLS`` (one
affine model with forgetting). Besides Table 1 every case records the forecast errors against
the noisy measurement (a secondary metric) and, for the MLOS-ELM runs, the identified dynamics
at trims of the flight against the simulator's linearization (:mod:`.dynamics`).
"""

from dataclasses import dataclass, field
import multiprocessing
import time
from typing import Dict, List, Optional, Tuple

from lpv_ident.engine.atmosphere import Atmosphere
from lpv_ident.engine.scenario import Scenario
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.engine.t700 import T700Engine, T700Params
from lpv_ident.engine.trim import trim_engine
from lpv_ident.evaluation.baselines.eme import EMEData, EMEModel, fit_eme
from lpv_ident.evaluation.baselines.rls import RLSConfig, RLSIdentifier
from lpv_ident.evaluation.dynamics import (identified, noise_floor_pct, plant_truth,
                                           relative_error_pct)
from lpv_ident.evaluation.metrics import error_stats, ErrorStats
from lpv_ident.identification.config import IdentifierConfig, PAPER_RANGES
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.normalization import Normalizer
from lpv_ident.identification.prediction import predict
from lpv_ident.identification.state_observer import StateObserver
from lpv_ident.utils.validation import as_array, as_scalar, InputError
import numpy as np
from tqdm import tqdm

STATE_NAMES = ('ng_pct', 'np_pct')
INPUT_NAMES = ('wf_kgps',)
OUTPUT_NAMES = ('p3_kpa', 't44_k')
Y_NAMES = STATE_NAMES + OUTPUT_NAMES
# Normalised LPV entries plotted in Figures 6 and 8 (Eq. 8 names).
PARAMETER_NAMES = ('a11', 'a12', 'a21', 'a22', 'b1', 'b2',
                   'c31', 'c32', 'c41', 'c42', 'd3', 'd4')
PAPER = 'MLOS-ELM paper'
PRODUCT = 'MLOS-ELM product'
#: Names of the forecasts of MethodRun.variants.
MEASURED_START, FILTERED_START = 'measured start', 'filtered start'
#: Times (s) of the Figure 3 flight at which the identified dynamics are compared with the
#: simulator's linearization: the 30 m/s hold (50-110 s), once the vehicle has settled.
DYNAMICS_TIMES_S = (70.0, 90.0, 110.0)


@dataclass(frozen=True)
class ScenarioData:
    """
    One simulated case: true (noise-free) and measured signals on N samples.

    x (N, 2) = [ng_pct, np_pct], u (N, 1) = [wf_kgps], y (N, 2) = [p3_kpa, t44_k]; theta2 and
    delta2 (N,) are the inlet ratios (known exactly from altitude and air speed).
    """

    altitude_m: float
    noisy: bool
    t_s: np.ndarray
    x_true: np.ndarray
    u_true: np.ndarray
    y_true: np.ndarray
    x_meas: np.ndarray
    u_meas: np.ndarray
    y_meas: np.ndarray
    theta2: np.ndarray
    delta2: np.ndarray
    speed_mps: np.ndarray
    events: Tuple[str, ...] = ()

    def __post_init__(self):
        """Check shapes: every signal has N rows."""
        n = as_array('t_s', self.t_s, (None,)).size
        for name, width in (('x_true', 2), ('u_true', 1), ('y_true', 2), ('x_meas', 2),
                            ('u_meas', 1), ('y_meas', 2)):
            as_array(name, getattr(self, name), (n, width))
        for name in ('theta2', 'delta2', 'speed_mps'):
            as_array(name, getattr(self, name), (n,))
        if n < 10:
            raise InputError(f'a scenario needs at least 10 samples, got {n}')

    @property
    def n(self) -> int:
        """Return the number of samples N."""
        return self.t_s.size

    @property
    def y_full_true(self) -> np.ndarray:
        """Noise-free [ng, np, P3, T44] rows (the Table 1 outputs)."""
        return np.hstack((self.x_true, self.y_true))


@dataclass
class MethodRun:
    """
    Per-sample results of one method on one case (rows = samples, NaN where none).

    ``forecast[i]`` is the prediction of y(i) = [ng, np, P3, T44] made at i - p;
    ``one_step[i]`` the a-priori one-step estimate of y(i); ``parameters[i]`` the normalised
    LPV entries of :data:`PARAMETER_NAMES` of the model of sample i (MLOS-ELM only).
    ``variants`` holds forecasts of the same models from the other start state ('measured
    start' or 'filtered start'), for comparison only.
    """

    name: str
    forecast: np.ndarray
    one_step: np.ndarray
    parameters: Optional[np.ndarray] = None
    info: Dict[str, float] = field(default_factory=dict)
    models: Dict[int, object] = field(default_factory=dict)   # sample index -> LPVModel
    variants: Dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class CaseResult:
    """All methods on one case, with Table 1 statistics and Figure 4 statistics."""

    altitude_m: float
    noisy: bool
    horizon: int
    warmup_s: float
    t_s: np.ndarray
    y_true: np.ndarray
    runs: Dict[str, MethodRun]
    stats: Dict[str, ErrorStats]
    one_step_stats: Dict[str, ErrorStats]
    eval_mask: np.ndarray
    one_step_mask: np.ndarray
    elapsed_s: float = 0.0
    events: Tuple[str, ...] = ()
    measured_stats: Dict[str, ErrorStats] = field(default_factory=dict)
    dynamics: List[dict] = field(default_factory=list)
    floor: Optional[ErrorStats] = None   # a perfect model from the noisy start (noisy cases)
    #: '<method>, <start state>' -> statistics of MethodRun.variants on the Table 1 samples.
    variant_stats: Dict[str, ErrorStats] = field(default_factory=dict)


def _empty(n: int, width: int = 4) -> np.ndarray:
    return np.full((n, width), np.nan)


def lpv_parameters(model) -> np.ndarray:
    """Flatten the normalised A, B, C (output rows), D (output rows) of an LPVModel."""
    nx = model.A.shape[0]
    return np.concatenate((model.A.ravel(), model.B.ravel(), model.C[nx:].ravel(),
                           model.D[nx:].ravel()))


def run_mlos_elm(data: ScenarioData, config: IdentifierConfig, horizon: int,
                 name: str = PAPER, keep=(), observer: Optional[StateObserver] = None
                 ) -> MethodRun:
    """
    Run MLOS-ELM online over the measured samples; forecast k+p at every sample.

    The models of the sample indices in ``keep`` are kept in ``run.models``. Forecasts start
    from the measured state x(k) (Eq. 20), or from ``observer``'s filtered state, with its
    output disturbance, when given (the predictor's ``start_state: filtered``).
    """
    n = data.n
    run = MethodRun(name, _empty(n), _empty(n), np.full((n, len(PARAMETER_NAMES)), np.nan))
    elm = MLOSELM(config)
    nx = len(STATE_NAMES)
    rejected = invalid = 0
    keep = {int(k) for k in keep}
    last = None
    if observer is not None:
        run.variants[MEASURED_START] = _empty(n)
    for k in range(n):
        result = elm.step(k, data.x_meas[k], data.u_meas[k], data.y_meas[k],
                          t_s=float(data.t_s[k]))
        if not result.accepted:
            rejected += 1
            continue
        if result.y_prior is not None:
            # target [x(k), y(k-1)] (Remark 3)
            run.one_step[k, :nx] = result.y_prior[:nx]
            run.one_step[k - 1, nx:] = result.y_prior[nx:]
        model = result.model
        if model is None:
            continue
        run.parameters[k] = lpv_parameters(model)
        invalid += not model.valid
        if k in keep:
            run.models[k] = model
        x0, offset = data.x_meas[k], None
        if observer is not None:
            x0 = observer.update(model.to_physical(), x0, data.u_meas[k], data.y_meas[k],
                                 restart=last != k - 1)
            offset = observer.disturbance
            last = k
        if k + horizon < n:
            u_future = data.u_true[k:k + horizon + 1]
            run.forecast[k + horizon] = predict(model, x0, horizon, u_future=u_future,
                                                output_offset=offset).y[-1]
            if observer is not None:
                run.variants[MEASURED_START][k + horizon] = predict(
                    model, data.x_meas[k], horizon, u_future=u_future).y[-1]
    run.info = {'n_updates': float(elm.n_updates), 'n_rejected': float(rejected),
                'update_fraction': elm.n_updates / max(elm.n_trained, 1),
                'n_gated': float(elm.n_gated), 'invalid_fraction': invalid / n}
    return run


def run_rls(data: ScenarioData, config: RLSConfig, horizon: int,
            identifier: IdentifierConfig, observer: Optional[StateObserver] = None
            ) -> MethodRun:
    """
    Run the RLS baseline online (same data, timing and scaling as MLOS-ELM).

    Its forecasts start from the measured state; with ``observer`` the same models' forecasts
    from the filtered state are kept too (``variants['filtered start']``).
    """
    n = data.n
    run = MethodRun('RLS', _empty(n), _empty(n))
    if observer is not None:
        run.variants[FILTERED_START] = _empty(n)
    norm = identifier.normalizer()
    nx, nu = len(STATE_NAMES), len(INPUT_NAMES)
    center, scale = norm.center, norm.half_span
    rls = RLSIdentifier(nx, nu, len(OUTPUT_NAMES), config, x_center=center[:nx],
                        x_scale=scale[:nx], u_center=center[nx:nx + nu],
                        u_scale=scale[nx:nx + nu], y_center=center[nx + nu:],
                        y_scale=scale[nx + nu:])
    for k in range(n):
        result = rls.step(k, data.x_meas[k], data.u_meas[k], data.y_meas[k])
        if result.y_prior is not None:
            run.one_step[k, :nx] = result.y_prior[:nx]
            run.one_step[k - 1, nx:] = result.y_prior[nx:]
        if not rls.fitted:
            continue
        if observer is not None:
            x0 = observer.update(rls.model, data.x_meas[k], data.u_meas[k], data.y_meas[k])
            if k + horizon < n:
                row = rls.predict(x0, data.u_true[k:k + horizon + 1], horizon).y[-1]
                row[nx:] += observer.disturbance
                run.variants[FILTERED_START][k + horizon] = row
        if k + horizon < n:
            forecast = rls.predict(data.x_meas[k], data.u_true[k:k + horizon + 1], horizon)
            run.forecast[k + horizon] = forecast.y[-1]
    run.info = {'n_updates': float(rls.n_updates)}
    return run


def run_eme(data: ScenarioData, model: EMEModel, horizon: int) -> MethodRun:
    """Forecast with the fixed EME model from every measured state (vectorised)."""
    n = data.n
    run = MethodRun('EME', _empty(n), _empty(n))
    starts = np.arange(n - horizon)
    windows = np.stack([data.u_true[k:k + horizon + 1] for k in starts])
    forecast = model.predict_many(data.x_meas[starts], windows, data.theta2[starts],
                                  data.delta2[starts])
    run.forecast[starts + horizon] = forecast.y[:, -1]
    # one step from the measured sample k-1: x(k) and y(k-1)
    first = np.arange(n - 1)
    one = model.predict_many(data.x_meas[first], data.u_meas[np.stack((first, first), axis=1)],
                             data.theta2[first], data.delta2[first])
    nx = len(STATE_NAMES)
    run.one_step[first + 1, :nx] = one.x[:, 1]
    run.one_step[first, nx:] = one.y[:, 0, nx:]
    return run


def _valid(rows: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(rows), axis=1)


def summarize(data: ScenarioData, runs: Dict[str, MethodRun], warmup_s: float = 0.0
              ) -> Tuple[Dict[str, ErrorStats], Dict[str, ErrorStats], np.ndarray, np.ndarray]:
    """
    Return Table 1 statistics on the samples every method forecast, and Figure 4 likewise.

    Samples earlier than ``warmup_s`` after the start are left out (default: none).
    """
    stats, one, mask, one_mask, _ = summarize_all(data, runs, warmup_s)
    return stats, one, mask, one_mask


def summarize_all(data: ScenarioData, runs: Dict[str, MethodRun], warmup_s: float = 0.0):
    """:func:`summarize` plus the k+p statistics against the noisy measurement."""
    truth = data.y_full_true
    mask = data.t_s >= data.t_s[0] + warmup_s
    one_mask = mask.copy()
    for run in runs.values():
        mask &= _valid(run.forecast)
        one_mask &= _valid(run.one_step)
    if not mask.any():
        raise InputError('no sample was forecast by every method; is the scenario too short?')
    stats = {name: error_stats(run.forecast[mask], truth[mask], Y_NAMES, data.t_s[mask])
             for name, run in runs.items()}
    one = {name: error_stats(run.one_step[one_mask], truth[one_mask], Y_NAMES,
                             data.t_s[one_mask])
           for name, run in runs.items()} if one_mask.any() else {}
    measured = np.hstack((data.x_meas, data.y_meas))
    vs_measured = {name: error_stats(run.forecast[mask], measured[mask], Y_NAMES,
                                     data.t_s[mask]) for name, run in runs.items()}
    return stats, one, mask, one_mask, vs_measured


def dynamics_rows(data: ScenarioData, run: MethodRun, heat_sink: bool = True) -> List[dict]:
    """Compare the models kept in ``run`` with the simulator's linearization at those trims."""
    period = float(np.median(np.diff(data.t_s)))
    rows = []
    for k, model in sorted(run.models.items()):
        truth = plant_truth(float(data.altitude_m), float(round(data.speed_mps[k], 6)),
                            heat_sink)
        ident = identified(model, period)
        rows.append({'method': run.name, 'altitude_m': data.altitude_m, 'noisy': data.noisy,
                     't_s': float(data.t_s[k]), 'speed_mps': float(data.speed_mps[k]),
                     'heat_sink': heat_sink, 'valid': bool(model.valid),
                     'ng_eig_true': truth.ng_eig, 'ng_eig': ident.ng_eig,
                     'ng_eig_error_pct': relative_error_pct(ident.ng_eig, truth.ng_eig),
                     'np_eig_true': truth.np_eig, 'np_eig': ident.np_eig,
                     'np_eig_error_pct': relative_error_pct(ident.np_eig, truth.np_eig),
                     'ng_gain_true': truth.ng_gain, 'ng_gain': ident.ng_gain,
                     'ng_gain_error_pct': relative_error_pct(ident.ng_gain, truth.ng_gain)})
    return rows


# ------------------------------------------------------------------------- simulator side
# Simulator events that make a case meaningless; others (limits, map extrapolation) are reported.
FATAL_EVENTS = ('flameout', 'not_converged')


def inlet_ratios(altitude_m: np.ndarray, speed_mps: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return theta2, delta2 (N,) at the engine inlet for each sample's altitude and speed."""
    atmosphere = Atmosphere()
    states = [atmosphere.state(float(h), float(v)) for h, v in zip(altitude_m, speed_mps)]
    return (np.array([s.theta2 for s in states]), np.array([s.delta2 for s in states]))


def scenario_data(run: Dict[str, np.ndarray], altitude_m: float, noisy: bool,
                  events: Tuple[str, ...] = ()) -> ScenarioData:
    """Convert an :meth:`EngineSimulator.run` table into :class:`ScenarioData`."""
    theta2, delta2 = inlet_ratios(run['altitude_m'], run['speed_mps'])

    def columns(names, suffix=''):
        return np.column_stack([run[name + suffix] for name in names])

    return ScenarioData(
        altitude_m=float(altitude_m), noisy=bool(noisy), t_s=run['t_s'],
        x_true=columns(STATE_NAMES), u_true=columns(INPUT_NAMES), y_true=columns(OUTPUT_NAMES),
        x_meas=columns(STATE_NAMES, '_meas'), u_meas=columns(INPUT_NAMES, '_meas'),
        y_meas=columns(OUTPUT_NAMES, '_meas'), theta2=theta2, delta2=delta2,
        speed_mps=run['speed_mps'], events=tuple(events))


def simulate_figure3(altitude_m: float, noisy: bool, noise_pct: float = 0.2, seed: int = 0,
                     duration_s: float = 0.0, flights: int = 1,
                     heat_sink: bool = True) -> ScenarioData:
    """
    Fly the paper's Figure 3 scenario at one altitude (duration 0 = the full 180 s).

    ``flights`` > 1 flies the profile that many times back to back (noise keeps running).
    """
    scenario = None
    if flights > 1:
        one = Scenario.figure3(float(altitude_m))
        times, speeds = [], []
        for i in range(int(flights)):
            start = i * one.end_s
            for t, v in zip(one.time_s[1 if i else 0:], one.speed_mps[1 if i else 0:]):
                times.append(start + t)
                speeds.append(v)
        scenario = Scenario(times, speeds, [float(altitude_m)] * len(times))
    return simulate_scenario(scenario, altitude_m, noisy, noise_pct, seed, duration_s, heat_sink)


def simulate_scenario(scenario: Optional[Scenario], altitude_m: float, noisy: bool,
                      noise_pct: float = 0.2, seed: int = 0, duration_s: float = 0.0,
                      heat_sink: bool = True) -> ScenarioData:
    """Fly ``scenario`` (None = Figure 3) closed loop; raise on a flame-out or divergence."""
    config = SimulatorConfig(scenario='figure3', altitude_m=float(altitude_m), noise=bool(noisy),
                             noise_magnitude=noise_pct / 100.0, seed=int(seed),
                             duration_s=float(duration_s), heat_sink=bool(heat_sink))
    simulator = EngineSimulator(config, scenario)
    run = simulator.run()
    failures = [e for e in simulator.events if e.kind in FATAL_EVENTS]
    if failures:
        raise InputError(f'simulation at {altitude_m:g} m failed: {failures}')
    events = tuple(f'{e.kind} at {e.t_s:g} s: {e.message}' for e in simulator.events)
    return scenario_data(run, altitude_m, noisy, events)


# ------------------------------------------------------------------------- EME training
# Steady-state points of the EME: loads per engine (kW) at 100 % NP, hover inlet at 1000 m.
EME_TRIM_LOADS_KW = tuple(float(v) for v in np.linspace(100.0, 1000.0, 19))
# Dynamic training flight at 1000 m (closed loop, NOT the Figure 3 test profile): a speed
# profile of ramps of different rates between 0 and 45 m/s, time_s -> speed_mps.
EME_TRAINING_PROFILE = ((0.0, 0.0), (15.0, 20.0), (35.0, 45.0), (55.0, 45.0), (65.0, 15.0),
                        (85.0, 35.0), (100.0, 5.0), (115.0, 25.0), (135.0, 0.0), (150.0, 0.0))


def eme_trims(altitude_m: float = 1000.0,
              loads_kw: Tuple[float, ...] = EME_TRIM_LOADS_KW) -> EMEData:
    """Trim the engine at 100 % NP for each load (hover inlet at ``altitude_m``)."""
    engine = T700Engine(T700Params())
    state = Atmosphere().state(float(altitude_m), 0.0)
    rows = []
    for load in loads_kw:
        out = trim_engine(engine, engine.params.np_design_rpm, load, state.t2_k, state.p2_kpa,
                          state.ambient.p_amb_kpa)
        rows.append((out.ng_pct, out.np_pct, out.wf_kgps, out.p3_kpa, out.t45_k))
    table = np.array(rows)
    n = table.shape[0]
    return EMEData(table[:, :2], table[:, 2:3], table[:, 3:], np.full(n, state.theta2),
                   np.full(n, state.delta2))


def eme_dynamic(altitude_m: float = 1000.0) -> EMEData:
    """Fly the EME training profile (noise-free, closed loop) and return it as EMEData."""
    times, speeds = zip(*EME_TRAINING_PROFILE)
    scenario = Scenario(list(times), list(speeds), [float(altitude_m)] * len(times))
    simulator = EngineSimulator(SimulatorConfig(altitude_m=float(altitude_m)), scenario)
    data = scenario_data(simulator.run(), altitude_m, False)
    return EMEData(data.x_true, data.u_true, data.y_true, data.theta2, data.delta2)


def build_eme(altitude_m: float = 1000.0, coef_degree: int = 2) -> EMEModel:
    """Fit the EME baseline at one altitude (the paper: 1000 m) from trims and a flight."""
    return fit_eme(eme_trims(altitude_m), eme_dynamic(altitude_m), STATE_NAMES, INPUT_NAMES,
                   OUTPUT_NAMES, coef_degree)


# ------------------------------------------------------------------------- the evaluation
RANGE_POLICIES = ('data', 'full_scale', 'shipped')
# 'full_scale': fixed Eq. 5 ranges for every case, like sensor full scales (states, input,
# outputs): every signal normalises to a clearly non-zero operating point.
FULL_SCALE_RANGES = ((0.0, 0.0, 0.0, 0.0, 0.0), (110.0, 110.0, 0.1, 1600.0, 1200.0))


@dataclass(frozen=True)
class EvaluationSettings:
    """
    What to run: cases (altitudes x noise flags), horizon p, noise, and method settings.

    ``ranges``: Eq. 5 normalisation ranges of paper-mode MLOS-ELM and RLS; 'data' = min/max of
    the case's measured signals widened by ``range_pad`` of the span (the paper's Eq. 5
    convention), 'full_scale' = :data:`FULL_SCALE_RANGES` for every case, 'shipped' = the
    paper-mode ranges :data:`~lpv_ident.identification.config.PAPER_RANGES`. Product mode always
    runs the shipped ``config/identifier.yaml`` (the ``IdentifierConfig`` defaults), as users
    do; ``product=False`` leaves it out. ``heat_sink=False`` flies the two-state plant.
    ``duration_s`` = 0 flies the whole 180 s of Figure 3. ``warmup_s`` leaves the first
    seconds out of the statistics (default 0: every sample counts, start-up of the online
    identifiers included).
    """

    altitudes_m: Tuple[float, ...] = (0.0, 1000.0, 2000.0, 3000.0, 4000.0)
    noise: Tuple[bool, ...] = (False, True)
    horizon: int = 5
    noise_pct: float = 0.2
    seed: int = 0
    duration_s: float = 0.0
    ranges: str = 'data'
    range_pad: float = 0.05
    product: bool = True
    heat_sink: bool = True
    rls_forgetting: float = 0.995
    eme_altitude_m: float = 1000.0
    warmup_s: float = 0.0

    def __post_init__(self):
        """Validate the settings."""
        object.__setattr__(self, 'altitudes_m', tuple(float(a) for a in self.altitudes_m))
        object.__setattr__(self, 'noise', tuple(bool(n) for n in self.noise))
        if not self.altitudes_m or not self.noise:
            raise InputError('at least one altitude and one noise setting are required')
        for altitude in self.altitudes_m:
            as_scalar('altitude_m', altitude, 0.0, 6000.0)
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon:
            raise InputError(f'horizon must be an integer, got {self.horizon!r}')
        as_scalar('horizon', self.horizon, 1, 100)
        as_scalar('noise_pct', self.noise_pct, 0.0, 10.0)
        as_scalar('duration_s', self.duration_s, 0.0, 180.0)
        if self.ranges not in RANGE_POLICIES:
            raise InputError(f'ranges must be one of {RANGE_POLICIES}, got {self.ranges!r}')
        as_scalar('range_pad', self.range_pad, 0.0, 1.0)
        as_scalar('warmup_s', self.warmup_s, 0.0, 100.0)
        as_scalar('rls_forgetting', self.rls_forgetting, 0.0, 1.0, low_inclusive=False)

    def cases(self) -> Tuple[Tuple[float, bool], ...]:
        """All (altitude_m, noisy) pairs in table order."""
        return tuple((a, n) for a in self.altitudes_m for n in self.noise)


def identifier_config(data: ScenarioData, settings: EvaluationSettings) -> IdentifierConfig:
    """Return the paper-mode identifier configuration of one case (ranges per the policy)."""
    base = IdentifierConfig(mode='paper', range_min=PAPER_RANGES[0], range_max=PAPER_RANGES[1],
                            sample_period_s=float(np.median(np.diff(data.t_s))))
    if settings.ranges == 'data':
        rows = np.hstack((data.x_meas, data.u_meas, data.y_meas))
        return base.with_ranges(Normalizer.from_data(base.signal_names, rows,
                                                     settings.range_pad))
    if settings.ranges == 'shipped':
        return base
    low, high = FULL_SCALE_RANGES
    return base.replace(range_min=list(low), range_max=list(high))


def product_observer() -> StateObserver:
    """Return the predictor's default start-state filter (config/predictor.yaml)."""
    return StateObserver(len(STATE_NAMES), len(INPUT_NAMES), len(OUTPUT_NAMES))


def product_config(data: ScenarioData) -> IdentifierConfig:
    """Return the product-mode configuration users run: the shipped defaults."""
    return IdentifierConfig(sample_period_s=float(np.median(np.diff(data.t_s))))


def case_seed(altitude_m: float, noisy: bool, seed: int) -> int:
    """Return the noise seed of one Table 1 case for the evaluation seed ``seed``."""
    return seed * 100003 + int(round(altitude_m)) * 2 + int(noisy)


def evaluate_case(altitude_m: float, noisy: bool, settings: EvaluationSettings,
                  eme: EMEModel) -> CaseResult:
    """Simulate one case and run every method on it."""
    start = time.perf_counter()
    data = simulate_figure3(altitude_m, noisy, settings.noise_pct,
                            case_seed(altitude_m, noisy, settings.seed), settings.duration_s,
                            heat_sink=settings.heat_sink)
    horizon = int(settings.horizon)
    config = identifier_config(data, settings)
    keep = [int(np.argmin(np.abs(data.t_s - t))) for t in DYNAMICS_TIMES_S
            if t <= data.t_s[-1]]
    runs = {PAPER: run_mlos_elm(data, config, horizon, PAPER, keep)}
    if settings.product:
        runs[PRODUCT] = run_mlos_elm(data, product_config(data), horizon, PRODUCT, keep,
                                     product_observer())
    runs['EME'] = run_eme(data, eme, horizon)
    runs['RLS'] = run_rls(data, RLSConfig(forgetting=settings.rls_forgetting), horizon, config,
                          product_observer())
    stats, one_step, mask, one_mask, measured = summarize_all(data, runs, settings.warmup_s)
    variant_stats = {f'{name}, {variant}': error_stats(rows[mask], data.y_full_true[mask],
                                                       Y_NAMES, data.t_s[mask])
                     for name, run in runs.items() for variant, rows in run.variants.items()}
    dynamics = [row for name in (PAPER, PRODUCT) if name in runs
                for row in dynamics_rows(data, runs[name], settings.heat_sink)]
    floor = None
    if noisy:
        errors = noise_floor_pct(data.x_true, data.x_meas, data.y_full_true, data.speed_mps,
                                 altitude_m, horizon, float(np.median(np.diff(data.t_s))),
                                 settings.heat_sink)
        floor = _floor_stats(errors[mask])
    return CaseResult(float(altitude_m), bool(noisy), horizon, settings.warmup_s, data.t_s,
                      data.y_full_true, runs,
                      stats, one_step, mask, one_mask, time.perf_counter() - start, data.events,
                      measured, dynamics, floor, variant_stats)


def _floor_stats(errors_pct: np.ndarray) -> ErrorStats:
    """Table 1 statistics of already relative, absolute errors (%)."""
    return ErrorStats(Y_NAMES, errors_pct.mean(axis=0), errors_pct.max(axis=0),
                      errors_pct.std(axis=0), int(errors_pct.shape[0]))


def _evaluate_job(job) -> CaseResult:
    """Worker entry point (module level so that multiprocessing can pickle it)."""
    altitude_m, noisy, settings, eme = job
    return evaluate_case(altitude_m, noisy, settings, eme)


def run_evaluation(settings: EvaluationSettings = EvaluationSettings(), workers: int = 2,
                   progress: bool = True) -> List[CaseResult]:
    """Fit the EME once, then evaluate every case (``workers`` processes); table order."""
    workers = int(as_scalar('workers', workers, 1, 16))
    cases = settings.cases()
    bar = tqdm(total=len(cases) + 1, desc='evaluation', unit='case', disable=not progress)
    bar.set_postfix_str('fitting EME')
    eme = build_eme(settings.eme_altitude_m)
    bar.update(1)
    jobs = [(altitude, noisy, settings, eme) for altitude, noisy in cases]
    results = []
    if workers == 1:
        for job in jobs:
            bar.set_postfix_str(f'{job[0]:g} m {"noisy" if job[1] else "clean"}')
            results.append(_evaluate_job(job))
            bar.update(1)
    else:
        with multiprocessing.get_context('fork').Pool(min(workers, len(jobs))) as pool:
            for result in pool.imap_unordered(_evaluate_job, jobs):
                bar.set_postfix_str(f'{result.altitude_m:g} m '
                                    f'{"noisy" if result.noisy else "clean"} done')
                results.append(result)
                bar.update(1)
    bar.close()
    return sorted(results, key=lambda r: (r.altitude_m, r.noisy))
