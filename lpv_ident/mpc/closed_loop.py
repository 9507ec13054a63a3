"""
In-process closed loop: engine simulator ('external' mode) + MLOS-ELM online + LTV-MPC.

Used by the tests and by ``bench/bench_mpc.py``; no rclpy. Per sample k: the identifier
steps on sample k and publishes the model of k, the controller reads it and the sample and
sets the fuel command, which the simulator applies from sample k+1 on (one sample of input
delay, ``MPCConfig.input_delay_samples`` = 1). When the controller releases the plant (no
command), the loop does what the simulator node does after its command timeout: it hands
over to the governor (bumpless, ``EngineSimulator.set_mode``).

Before the test flight the identifier learns on an *identification flight* at the same
altitude (:func:`identification_flight`): a PI loop on np with a pseudo-random fuel dither,
out from hover through 10, 20 and 30 m/s and back through 15 m/s to hover. Closed-loop data
under tight np control does not tell the fuel-to-np effect apart from the offsets, so the
identifier used in the MPC loop runs with a larger Eq. 16 threshold (``MPC_DELTA_PCT``): it
keeps adapting where its one-step error is noticeable, and does not drift on uninformative
samples.
"""

from dataclasses import dataclass, field
from typing import Dict, Optional

from lpv_ident.engine.governor import GovernorConfig
from lpv_ident.engine.scenario import Scenario
from lpv_ident.engine.sensors import MeasurementNoise
from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig
from lpv_ident.identification.config import IdentifierConfig, PAPER_RANGES
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.mpc.ltv_mpc import LOAD_NAME, LTVMPC, MPCConfig
from lpv_ident.utils.validation import as_scalar, InputError
import numpy as np

#: Eq. 16 threshold (percent) of the identifier inside the MPC loop (paper: 0.005).
MPC_DELTA_PCT = 0.2
#: Identification flight: knots (s) and speeds (m/s), holds of 8 s joined by 8 s ramps, out to
#: 30 m/s and back to hover (where the test flight starts; see docs/mpc.md for the effect).
FLIGHT_SPEED_MPS = (0.0, 0.0, 10.0, 10.0, 20.0, 20.0, 30.0, 30.0, 15.0, 15.0, 0.0, 0.0)
FLIGHT_TIME_S = tuple(8.0 * i for i in range(len(FLIGHT_SPEED_MPS)))
#: Normalization range of the load power per engine (kW) as an identifier input: the
#: simulator's flights at 0-4000 m, hover to 40 m/s, with margin.
LOAD_RANGE_KW = (300.0, 900.0)
#: Health limit of A's spectral radius with the load as input (radius 1 = an integrator).
LOAD_INPUT_RADIUS = 1.01
#: Estimator of the identifier inside an MPC loop (:func:`for_mpc_loop`).
FEEDBACK_ESTIMATOR = 'ls'


def identifier_config(path: Optional[str] = None, **changes) -> IdentifierConfig:
    """Return the identifier configuration used in the MPC loop (shipped YAML + changes)."""
    base = IdentifierConfig.from_yaml(path) if path else IdentifierConfig(
        mode='paper', range_min=PAPER_RANGES[0], range_max=PAPER_RANGES[1])
    changes.setdefault('delta_pct', MPC_DELTA_PCT)
    return base.replace(**changes)


def with_load_input(config: IdentifierConfig) -> IdentifierConfig:
    """
    Return ``config`` with the load power per engine as a second input (``load_kw``).

    A measured disturbance of the model (the MPC holds it over its horizon): under feedback
    the fuel flow follows the load, and a model without it learns the load's effect as the
    fuel's (docs/mpc.md). Its hidden group is the fuel group's size; its range LOAD_RANGE_KW.
    The health limit on A's spectral radius becomes LOAD_INPUT_RADIUS: with the rotor's
    speed-dependent load an input, np's mode is the power turbine's own near-integrator.
    """
    if LOAD_NAME in config.input_names:
        return config
    at = len(config.state_names) + len(config.input_names)

    def inserted(values, value):
        return tuple(values[:at]) + (value,) + tuple(values[at:])
    return config.replace(input_names=config.input_names + (LOAD_NAME,),
                          hidden_per_group=tuple(config.hidden_per_group) + (
                              config.hidden_per_group[-1],),
                          range_min=inserted(config.range_min, LOAD_RANGE_KW[0]),
                          range_max=inserted(config.range_max, LOAD_RANGE_KW[1]),
                          max_spectral_radius=max(config.max_spectral_radius,
                                                  LOAD_INPUT_RADIUS))


def for_mpc_loop(config: IdentifierConfig) -> IdentifierConfig:
    """
    Return ``config`` as the identifier whose models feed an MPC controlling the engine.

    The load power as a second input (:func:`with_load_input`) and least squares
    (``estimator`` FEEDBACK_ESTIMATOR): under the MPC's feedback with 0.2 % noise, the
    instrumental variables of the default 'auto' estimator gave models with a complex pair
    of poles in place of the NG and NP modes, and the loop was lost within 22-84 s on the
    tuning flights; least squares kept real, stable modes and every model in use (docs/mpc.md).
    """
    return with_load_input(config).replace(estimator=FEEDBACK_ESTIMATOR)


def identifier_inputs(identifier: MLOSELM, wf_kgps: float, load_kw: float) -> list:
    """Return the identifier's inputs of a sample: the fuel flow, and the load if it takes it."""
    values = {'wf_kgps': wf_kgps, LOAD_NAME: load_kw}
    unknown = [name for name in identifier.config.input_names if name not in values]
    if unknown:
        raise InputError(f'the closed loop has no input {unknown} (only {list(values)})')
    return [values[name] for name in identifier.config.input_names]


def load_sensor(config: SimulatorConfig) -> Optional[MeasurementNoise]:
    """Return the load reading's noise of a flight (its own seeded stream), None if noise-free."""
    return MeasurementNoise(config.noise_magnitude, (config.seed + 2) % 2 ** 63, 1) if (
        config.noise) else None


def read_load(sample, sensor: Optional[MeasurementNoise]) -> float:
    """Return the sample's load power per engine (kW) as measured."""
    return sample.load_kw if sensor is None else sensor.apply([sample.load_kw])[0]


def identification_flight(identifier: MLOSELM, altitude_m: float, seed: int = 0,
                          dither: float = 0.05, k0: int = 0, noise: bool = False) -> int:
    """
    Train ``identifier`` on a PI-controlled flight with a fuel dither; return the next k.

    PI on np (fuel per % np error and per %-s) plus a +-``dither`` (fraction of the trim fuel)
    pseudo-random binary sequence held 10 samples. With ``noise`` the identifier and the PI
    loop see the 0.2 % noisy measurements.
    """
    altitude_m = as_scalar('altitude_m', altitude_m, 0.0, 11000.0)
    scenario = Scenario(FLIGHT_TIME_S, FLIGHT_SPEED_MPS, [altitude_m] * len(FLIGHT_TIME_S))
    sim = EngineSimulator(SimulatorConfig(altitude_m=altitude_m, mode='external',
                                          noise=bool(noise), seed=int(seed)), scenario)
    rng = np.random.default_rng(seed)
    sample = sim.current
    sensor = load_sensor(sim.config)
    wf_trim = sample.wf_kgps
    integral = 0.0
    k = k0
    n = int(round((FLIGHT_TIME_S[-1] - FLIGHT_TIME_S[0]) / sim.config.sample_period_s))
    offset = 0.0
    for i in range(n):
        m = sample.measured
        identifier.step(k, [m.ng_pct, m.np_pct],
                        identifier_inputs(identifier, m.wf_kgps, read_load(sample, sensor)),
                        [m.p3_kpa, m.t44_k], t_s=sample.t_s)
        k += 1
        error = 100.0 - m.np_pct
        integral += error * sim.config.sample_period_s
        if i % 10 == 0:
            offset = rng.choice((-1.0, 1.0)) * dither * wf_trim
        wf = wf_trim + 0.01 * error + 0.01 * integral + offset
        sim.set_fuel_command(float(np.clip(wf, 0.0, 0.2)))
        sample = sim.step()
    return k


@dataclass
class LoopResult:
    """Traces and figures of one closed-loop run (true, noise-free signals)."""

    t_s: np.ndarray
    np_pct: np.ndarray
    ng_pct: np.ndarray
    p3_kpa: np.ndarray
    t44_k: np.ndarray
    wf_kgps: np.ndarray
    mode: np.ndarray
    solve_time_s: np.ndarray
    cold_solve_time_s: np.ndarray
    status_counts: Dict[str, int] = field(default_factory=dict)

    def figures(self, config: MPCConfig, np_ref_pct: float = 100.0) -> Dict[str, float]:
        """
        Max / rms np deviation (%), limit violations (samples), fuel used per engine (kg).

        ``wf_move_rms_gps``: the rms fuel-flow change from one sample to the next (g/s), the
        actuator's activity.
        """
        dev = self.np_pct - np_ref_pct
        dt = config.sample_period_s
        rate = np.abs(np.diff(self.wf_kgps)) / dt
        return {
            'np_max_dev_pct': float(np.max(np.abs(dev))),
            'np_rms_dev_pct': float(np.sqrt(np.mean(dev ** 2))),
            'ng_violations': int(np.sum(self.ng_pct > config.ng_max_pct)),
            'p3_violations': int(np.sum(self.p3_kpa > config.p3_max_kpa)),
            't44_violations': int(np.sum(self.t44_k > config.t44_max_k)),
            'wf_violations': int(np.sum((self.wf_kgps < config.wf_min_kgps - 1e-9)
                                        | (self.wf_kgps > config.wf_max_kgps + 1e-9))),
            'wf_rate_violations': int(np.sum(rate > config.wf_rate_max_kgps_per_s * 1.000001)),
            'fuel_kg': float(np.sum(self.wf_kgps[:-1]) * dt),
            'wf_move_rms_gps': float(np.sqrt(np.mean(np.diff(self.wf_kgps) ** 2)) * 1e3),
            'governor_samples': int(np.sum(self.mode == 0)),
        }


def run_loop(altitude_m: float = 0.0, controller: str = 'mpc',
             mpc_config: MPCConfig = MPCConfig(), duration_s: float = 0.0,
             identifier: Optional[MLOSELM] = None, k0: int = 0, scenario: str = 'figure3',
             corrupt=None, cold_baseline: bool = False, noise: bool = False,
             seed: int = 0, governor_config: GovernorConfig = GovernorConfig(),
             profile: Optional[Scenario] = None) -> LoopResult:
    """
    Fly ``scenario`` at ``altitude_m`` under the governor or the MPC; return the traces.

    ``controller`` 'governor' runs the built-in governor only; 'mpc' needs a trained
    ``identifier`` (continued online from sample index ``k0``). ``duration_s`` 0 = whole
    scenario. ``corrupt(i, model)`` may replace the model handed to the controller (tests).
    ``cold_baseline`` runs a second, cold-started controller on the same inputs (its commands
    unused) and records its solve times: the same QPs solved without warm start. ``noise``
    puts 0.2 % measurement noise (seed ``seed``) on everything the identifier, the MPC and the
    governor see (the load power too, which the MPC and the identifier may take; the
    governor's load demand stays exact, as in the simulator); the traces and figures stay the
    true values. ``governor_config`` is the simulator's governor (e.g. without its load-demand
    feed-forward); ``profile`` a flight to fly instead of ``scenario`` (e.g. a tuning flight).
    """
    sim_cfg = SimulatorConfig(altitude_m=altitude_m, scenario=scenario,
                              mode='governor' if controller == 'governor' else 'external',
                              noise=bool(noise), governor_noise=bool(noise), seed=int(seed))
    sim = EngineSimulator(sim_cfg, profile, governor_config=governor_config)
    duration = duration_s or (sim.scenario.end_s - sim.t_s)
    n = int(round(duration / sim_cfg.sample_period_s))
    mpc = LTVMPC(mpc_config) if controller == 'mpc' else None
    cold = LTVMPC(mpc_config, warm_start=False) if cold_baseline and mpc else None
    rows = np.zeros((n + 1, 9))
    sensor = load_sensor(sim_cfg)
    sample = sim.current
    k = k0
    counts: Dict[str, int] = {}
    for i in range(n + 1):
        rows[i, :7] = (sample.t_s, sample.np_pct, sample.ng_pct, sample.p3_kpa, sample.t44_k,
                       sample.wf_kgps, 1.0 if sim.mode == 'external' else 0.0)
        if i == n:
            break
        if mpc is not None and sim.mode == 'external':
            m = sample.measured
            load_kw = read_load(sample, sensor)
            out = identifier.step(k, [m.ng_pct, m.np_pct],
                                  identifier_inputs(identifier, m.wf_kgps, load_kw),
                                  [m.p3_kpa, m.t44_k], t_s=sample.t_s)
            k += 1
            model = out.model
            if corrupt is not None and model is not None:
                model = corrupt(i, model)
            measured = (sample.t_s, [m.ng_pct, m.np_pct],
                        [m.ng_pct, m.np_pct, m.p3_kpa, m.t44_k], m.wf_kgps,
                        {LOAD_NAME: load_kw})
            if model is not None:
                mpc.set_model(model, sample.t_s)
            result = mpc.step(*measured)
            rows[i, 7] = result.solve_time_s
            if cold is not None:
                if model is not None:
                    cold.set_model(model, sample.t_s)
                rows[i, 8] = cold.step(*measured).solve_time_s
            counts[result.status] = counts.get(result.status, 0) + 1
            if result.command_kgps is None:
                sim.set_mode('governor')                # what the simulator node's timeout does
            else:
                sim.set_fuel_command(result.command_kgps)
        sample = sim.step()
    return LoopResult(*rows[:, :7].T, rows[:, 7], rows[:, 8], counts)
