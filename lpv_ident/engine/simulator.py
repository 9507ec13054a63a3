"""
Engine simulator: atmosphere + inlet + rotor load + NP governor + T700 gas path + sensors.

One :class:`EngineSimulator` flies one scenario (:mod:`scenario`) with ``n_engines`` identical
T700 engines sharing the rotor load equally; by symmetry one engine is integrated and its
outputs stand for each engine. Per sample period (default 20 ms) the flight condition
(speed, altitude, acceleration, climb rate) at the start of the period is held. It is the
vehicle's actual one (:class:`~lpv_ident.engine.scenario.VehicleResponse`: the profile's
acceleration and climb rate through a critically damped lag of mean delay
``vehicle_accel_tau_s``, integrated once per sample period) or, with
``vehicle_accel_tau_s = 0``, the scenario profile itself (corners as instantaneous
acceleration steps). Per internal frame (default 10 ms, the report's real-time frame, pdf p.38;
``docs/simulator.md`` has the step-size study) the rotor load is evaluated at the current NP,
the governor (or the open-loop / external fuel command) gives the fuel flow and the engine
states advance: ``integrator='ab2'`` (default) is the 2nd-order Adams-Bashforth rule with one
gas-path solution per frame, ``'heun2'`` Heun's rule with two, ``'engine_step'`` the engine's
own ``T700Engine.step``. Sample outputs are y_n = g(x_n, Wf_n) (P3 and T4.5 respond to the
fuel flow at once).

Start: vehicle-level trim, i.e. steady flight at the scenario's first point -> inlet -> rotor
power per engine at 100 % NP -> engine trim (T700Engine.trim) -> bumpless governor
initialization.

Events (never silent NaN): ``overspeed_np`` (NP above ``np_overspeed_pct``), ``overspeed_ng``
(NG above ``ng_overspeed_pct``), ``overtemp`` (T4.5 above ``t45_limit_k``), ``flameout``
(engine flag), ``not_converged`` (gas-path iteration) and ``map_extrapolated`` (a component map
read outside its printed range, checked every ``map_check_every`` samples), each recorded once
when the condition starts, in :attr:`EngineSimulator.events`; the limit ones are also flagged on
every sample while they hold. A non-finite engine output raises :class:`SimulationError`.
"""

from dataclasses import dataclass, field, fields
import math
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

from lpv_ident.engine.atmosphere import Atmosphere, DELTA_T_RANGE_K, RECOVERY_RANGE
from lpv_ident.engine.governor import build_feed_forward, FeedForward, GovernorConfig, NpGovernor
from lpv_ident.engine.rotor_load import OMEGA_RESPONSES, RotorLoad, RotorParameters
from lpv_ident.engine.scenario import Scenario, TAU_RANGE_S, VehicleResponse
from lpv_ident.engine.sensors import MeasurementNoise
from lpv_ident.engine.t700 import T700Engine, T700Params
from lpv_ident.engine.trim import trim_engine
from lpv_ident.engine.units import K_PER_RANKINE, KPA_PER_PSI
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.validation import as_scalar, check_keys, InputError
import numpy as np

NODE_NAME = 'engine_simulator'
MODES = ('governor', 'open_loop', 'external')
INTEGRATORS = ('heun2', 'ab2', 'engine_step')
SIGNALS = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k', 'wf_kgps')
EVENT_KINDS = ('overspeed_np', 'overspeed_ng', 'overtemp', 'flameout', 'not_converged',
               'map_extrapolated')
_FEED_FORWARD_CACHE: Dict[str, FeedForward] = {}


class SimulationError(RuntimeError):
    """The engine model produced a non-finite output (reported, never passed on as NaN)."""


@dataclass(frozen=True)
class SimulatorConfig:
    """
    Validated simulator settings (ROS parameter names of ``config/engine_simulator.yaml``).

    ``scenario``: 'figure3' (paper Figure 3 at ``altitude_m``, peak ``peak_speed_mps``),
    'fuel_steps' (open loop; fuel = trim fuel times ``fuel_step_ratios`` from
    ``fuel_step_times_s``, for ``fuel_step_duration_s``, at ``altitude_m`` and
    ``fuel_step_speed_mps``) or a path to a CSV/YAML profile. ``duration_s`` = 0 runs to the
    scenario end. ``mode``: 'governor', 'open_loop' (fuel from the scenario's wf_kgps column)
    or 'external' (fuel from :meth:`EngineSimulator.set_fuel_command`).
    ``vehicle_accel_tau_s``: mean delay (s) of the vehicle's acceleration and climb-rate
    response to the profile (:class:`~lpv_ident.engine.scenario.VehicleResponse`); 0 flies the
    profile's piecewise-constant slopes exactly (instantaneous acceleration steps).
    ``noise`` puts measurement noise of bound ``noise_magnitude`` on the published samples;
    ``governor_noise`` puts it on the governor's own NP, NG, PS3 and T4.5 sensors too (every
    frame, a second seeded stream), as on a real engine.
    """

    sample_period_s: float = 0.02
    internal_dt_s: float = 0.01
    scenario: str = 'figure3'
    altitude_m: float = 0.0
    peak_speed_mps: float = 30.0
    delta_t_k: float = 0.0
    inlet_recovery: float = 1.0
    duration_s: float = 0.0
    mode: str = 'governor'
    n_engines: int = 2
    gross_mass_kg: float = 6500.0
    omega_response: str = 'fixed_collective'
    noise: bool = False
    noise_magnitude: float = 0.002
    governor_noise: bool = False
    seed: int = 0
    heat_sink: bool = True
    fuel_step_ratios: Tuple[float, ...] = (1.0, 1.1, 1.0)
    fuel_step_times_s: Tuple[float, ...] = (0.0, 2.0, 12.0)
    fuel_step_duration_s: float = 22.0
    fuel_step_speed_mps: float = 0.0
    vehicle_accel_tau_s: float = 1.25
    np_overspeed_pct: float = 120.0
    ng_overspeed_pct: float = 105.0
    t45_limit_k: float = 2004.0 * 5.0 / 9.0
    integrator: str = 'ab2'
    map_check_every: int = 10

    def __post_init__(self):
        """Normalize tuples and validate every field, naming the value and its range."""
        for name in ('fuel_step_ratios', 'fuel_step_times_s'):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        ts = as_scalar('sample_period_s', self.sample_period_s, 1e-3, 1.0)
        dt = as_scalar('internal_dt_s', self.internal_dt_s, 1e-4, ts)
        frames = ts / dt
        if abs(frames - round(frames)) > 1e-9 * frames:
            raise InputError(f'sample_period_s / internal_dt_s must be an integer, got '
                             f'{ts:g} / {dt:g} = {frames:g}')
        as_scalar('altitude_m', self.altitude_m, 0.0, 11000.0)
        as_scalar('peak_speed_mps', self.peak_speed_mps, 0.0, 100.0)
        as_scalar('delta_t_k', self.delta_t_k, *DELTA_T_RANGE_K)
        as_scalar('inlet_recovery', self.inlet_recovery, *RECOVERY_RANGE)
        as_scalar('duration_s', self.duration_s, 0.0, 1e6)
        as_scalar('n_engines', self.n_engines, 1, 4)
        if int(self.n_engines) != self.n_engines:
            raise InputError(f'n_engines must be an integer, got {self.n_engines!r}')
        as_scalar('noise_magnitude', self.noise_magnitude, 0.0, 0.1)
        as_scalar('map_check_every', self.map_check_every, 0, 1000)
        if int(self.map_check_every) != self.map_check_every:
            raise InputError(f'map_check_every must be an integer, got {self.map_check_every!r}')
        as_scalar('seed', self.seed, 0, 2 ** 63 - 1)
        as_scalar('fuel_step_duration_s', self.fuel_step_duration_s, 0.0, 1e6,
                  low_inclusive=False)
        as_scalar('fuel_step_speed_mps', self.fuel_step_speed_mps, 0.0, 100.0)
        as_scalar('vehicle_accel_tau_s', self.vehicle_accel_tau_s, *TAU_RANGE_S)
        as_scalar('np_overspeed_pct', self.np_overspeed_pct, 100.0, 150.0)
        as_scalar('ng_overspeed_pct', self.ng_overspeed_pct, 90.0, 120.0)
        as_scalar('t45_limit_k', self.t45_limit_k, 800.0, 1500.0)
        if self.mode not in MODES:
            raise InputError(f'mode must be one of {MODES}, got {self.mode!r}')
        if self.integrator not in INTEGRATORS:
            raise InputError(f'integrator must be one of {INTEGRATORS}, got {self.integrator!r}')
        if self.omega_response not in OMEGA_RESPONSES:
            raise InputError(f'omega_response must be one of {OMEGA_RESPONSES}, '
                             f'got {self.omega_response!r}')
        for name in ('noise', 'heat_sink', 'governor_noise'):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f'{name} must be true or false, got {getattr(self, name)!r}')
        if len(self.fuel_step_ratios) != len(self.fuel_step_times_s) or not self.fuel_step_ratios:
            raise InputError('fuel_step_ratios and fuel_step_times_s need the same non-zero '
                             f'length, got {len(self.fuel_step_ratios)} and '
                             f'{len(self.fuel_step_times_s)}')
        for ratio in self.fuel_step_ratios:
            as_scalar('fuel_step_ratios entry', ratio, 0.0, 3.0)
        if self.scenario not in ('figure3', 'fuel_steps') and not Path(self.scenario).is_file():
            raise InputError(f"scenario must be 'figure3', 'fuel_steps' or an existing CSV/YAML "
                             f'file, got {self.scenario!r}')
        RotorParameters(gross_mass_kg=self.gross_mass_kg)   # validates the mass range

    @classmethod
    def from_dict(cls, params: dict) -> 'SimulatorConfig':
        """Build from a parameter dict; unknown keys are rejected."""
        check_keys('engine_simulator parameter', list(params), [f.name for f in fields(cls)])
        return cls(**params)

    @classmethod
    def from_yaml(cls, path: Union[str, Path]) -> 'SimulatorConfig':
        """Load the ``engine_simulator: ros__parameters:`` section of a ROS params file."""
        return cls.from_dict(load_ros_parameters(path, NODE_NAME))


@dataclass(frozen=True)
class Measured:
    """Measured (noisy) copies of the five engine signals."""

    ng_pct: float
    np_pct: float
    p3_kpa: float
    t44_k: float
    wf_kgps: float


@dataclass(frozen=True)
class Sample:
    """
    One output sample; engine values are noise-free ("true"), ``measured`` holds the noisy ones.

    t44_k is the report's T4.5, the power-turbine inlet total temperature; wf_kgps the fuel flow
    into each engine; load_kw the rotor load per engine at the power-turbine shaft;
    governor_limit the HMU selector branch that set the fuel flow ('none', 'accel', 'decel',
    'idle', 'wfmax', 'wfmin' or 'open_loop').
    """

    k: int
    t_s: float
    ng_pct: float
    np_pct: float
    p3_kpa: float
    t44_k: float
    wf_kgps: float
    altitude_m: float
    speed_mps: float
    load_kw: float
    measured: Measured
    overspeed: bool = False
    overtemp: bool = False
    flameout: bool = False
    governor_limit: str = 'none'


@dataclass(frozen=True)
class Event:
    """Start of a limit exceedance or engine failure."""

    k: int
    t_s: float
    kind: str
    value: float
    message: str = field(default='')


def _feed_forward(params: T700Params) -> FeedForward:
    """Return the governor load schedule for these engine constants (trimmed once, cached)."""
    key = repr(params)
    if key not in _FEED_FORWARD_CACHE:
        _FEED_FORWARD_CACHE[key] = build_feed_forward(T700Engine(params))
    return _FEED_FORWARD_CACHE[key]


class EngineSimulator:
    """Closed- or open-loop T700 + UH-60A-class rotor simulation, one sample per :meth:`step`."""

    def __init__(self, config: SimulatorConfig = SimulatorConfig(),
                 scenario: Optional[Scenario] = None,
                 governor_config: GovernorConfig = GovernorConfig(),
                 engine_params: Optional[T700Params] = None):
        """Build the components, trim at the scenario start and initialize the governor."""
        self.config = cfg = config
        self.engine = T700Engine(T700Params(heat_sink=cfg.heat_sink) if engine_params is None
                                 else engine_params)
        self.atmosphere = Atmosphere(cfg.delta_t_k, cfg.inlet_recovery)
        self.rotor = RotorLoad(RotorParameters(gross_mass_kg=cfg.gross_mass_kg,
                                               omega_response=cfg.omega_response),
                               int(cfg.n_engines))
        self.governor = NpGovernor(_feed_forward(self.engine.params), governor_config,
                                   'governor' if cfg.mode == 'governor' else 'open_loop')
        self.noise = MeasurementNoise(cfg.noise_magnitude, cfg.seed, len(SIGNALS)) if (
            cfg.noise) else None
        # The governor's own sensors (NP, NG, PS3, T4.5), noisy per frame, on a second stream.
        self.governor_noise = MeasurementNoise(
            cfg.noise_magnitude, (cfg.seed + 1) % 2 ** 63, 4) if cfg.governor_noise else None
        self.frames = int(round(cfg.sample_period_s / cfg.internal_dt_s))
        self.dt_s = cfg.sample_period_s / self.frames
        self.events: List[Event] = []
        self._states = (False,) * len(EVENT_KINDS)
        self._map_names: Tuple[str, ...] = ()
        self._overspeed = self._overtemp = False
        self.integrator = cfg.integrator
        self._k_prev = None
        self._inertia = self.rotor.inertia_per_engine_kgm2
        self.mode = cfg.mode
        self.k = 0
        self.point = None
        prm = self.engine.params
        # fixed per run: the frame loop's constants (derivatives, inertia, dt, flameout latch,
        # NG and NP scales to %, AB2 or not, frames per sample)
        self._constants = (self.engine.derivatives, self._inertia, self.dt_s, prm.flameout_latch,
                           100.0 / prm.ng_design_rpm, 100.0 / prm.np_design_rpm,
                           self.integrator == 'ab2', self.frames)
        if scenario is None:
            scenario = self._build_scenario()
        self.scenario = scenario
        self.vehicle = VehicleResponse(scenario, cfg.vehicle_accel_tau_s) if (
            cfg.vehicle_accel_tau_s > 0.0) else None
        if cfg.mode == 'open_loop' and not scenario.has_fuel:
            raise InputError("mode 'open_loop' needs a scenario with a wf_kgps column "
                             "(e.g. scenario 'fuel_steps'); use mode 'external' otherwise")
        self.current = self._trim()

    # ------------------------------------------------------------------ setup
    def _build_scenario(self) -> Scenario:
        """Return the configured scenario (fuel steps are built after a trim for their base)."""
        cfg = self.config
        if cfg.scenario == 'figure3':
            return Scenario.figure3(cfg.altitude_m, cfg.peak_speed_mps)
        if cfg.scenario == 'fuel_steps':
            state = self.atmosphere.state(cfg.altitude_m, cfg.fuel_step_speed_mps)
            self.rotor.set_flight(cfg.fuel_step_speed_mps, state.ambient.rho_kgpm3)
            trim = self._engine_trim(state, self.rotor.shaft_power_kw(100.0))
            levels = [r * trim.wf_kgps for r in cfg.fuel_step_ratios]
            return Scenario.fuel_steps(levels, cfg.fuel_step_times_s, cfg.fuel_step_duration_s,
                                       cfg.altitude_m, cfg.fuel_step_speed_mps)
        return Scenario.from_file(cfg.scenario)

    def _engine_trim(self, state, load_kw: float):
        """Trim the engine at 100 % NP for a load per engine; errors name the condition."""
        return trim_engine(self.engine, self.engine.params.np_design_rpm, load_kw, state.t2_k,
                           state.p2_kpa, state.ambient.p_amb_kpa)

    def _trim(self) -> Sample:
        """Vehicle-level trim at the scenario start; return sample 0."""
        if self.vehicle is None:
            point = self.scenario.at(self.scenario.start_s)
        else:
            point = self.vehicle.start()
        self.t_s = self.scenario.start_s
        self._set_flight(point)
        load = self.rotor.shaft_power_kw(100.0)
        out = self._engine_trim(self.state, load)
        self.outputs = out
        self.wf_kgps, self.load_kw = out.wf_kgps, load
        self._x = [float(v) for v in self.engine.x]
        self._sensed = (out.ps3_kpa, out.t45_k)
        self._initialize_governor()
        if self.mode == 'open_loop':
            self.governor.set_fuel_command(point.wf_kgps)
            self.wf_kgps = point.wf_kgps
        self._evaluate(self.wf_kgps, load)
        return self._sample()

    def _set_flight(self, point) -> None:
        """Freeze inlet state and rotor flight condition (the flown point) for one period."""
        last, self.point = self.point, point
        if last is None or (point.altitude_m, point.speed_mps) != (last.altitude_m,
                                                                   last.speed_mps):
            self.state = self.atmosphere.state(point.altitude_m, point.speed_mps)
        self.rotor.set_flight(point.speed_mps, self.state.ambient.rho_kgpm3, point.accel_mps2,
                              point.climb_mps)

    def _initialize_governor(self) -> None:
        """Bumpless start of the governor from the present engine state and fuel flow."""
        st, prm = self.state, self.engine.params
        self.governor.initialize(self.dt_s, self.wf_kgps, 100.0 * self._x[1] / prm.np_design_rpm,
                                 100.0 * self._x[0] / prm.ng_design_rpm, self._sensed[0],
                                 st.t2_k, self._sensed[1], self.rotor.demand_kw, st.theta2,
                                 st.delta2)

    # ------------------------------------------------------------------ inputs
    def set_mode(self, mode: str) -> None:
        """Switch between 'governor', 'open_loop' and 'external' without a fuel-flow bump."""
        if mode not in MODES:
            raise InputError(f'mode must be one of {MODES}, got {mode!r}')
        if mode == 'open_loop' and not self.scenario.has_fuel:
            raise InputError("mode 'open_loop' needs a scenario with a wf_kgps column")
        if mode == 'governor' and self.mode != 'governor':
            self.governor.set_mode('governor')
            self._initialize_governor()
        elif mode != 'governor':
            self.governor.set_mode('open_loop')
            self.governor.set_fuel_command(self.wf_kgps)
        self.mode = mode

    def set_fuel_command(self, wf_kgps: float) -> None:
        """Set the external fuel flow (kg/s, in [0, 0.2]); used while mode is 'external'."""
        self.governor.set_fuel_command(as_scalar('wf_kgps', wf_kgps, 0.0, 0.2))

    # ------------------------------------------------------------------ stepping
    def _frame_heun2(self, dt: float, load: float, wf: float) -> None:
        """
        Advance the engine one frame by Heun's method with two gas-path solutions.

        k1 at (x_n, wf_n) is the evaluation stored by the previous frame; k2 at the Euler
        predictor; the solution at x_n+1 with the next frame's fuel flow becomes the next k1,
        so every gas-path solution is used once (the engine's own ``step`` solves a third time
        for its outputs). Flameout latching as in ``T700Engine.step``.
        """
        engine, st = self.engine, self.state
        x = self._x
        k1 = self._k1
        xp = [x[i] + dt * k1[i] for i in range(len(x))]
        k2, pt2 = engine.derivatives(xp, wf, st.t2_k, st.p2_kpa, st.ambient.p_amb_kpa, load,
                                     self._inertia)
        self._x = [x[i] + 0.5 * dt * (k1[i] + k2[i]) for i in range(len(x))]
        self._sensed = (pt2.ps3_psia * KPA_PER_PSI, pt2.t45_r * K_PER_RANKINE)
        if pt2.flameout and engine.params.flameout_latch and wf > 0.0:
            engine.flamed_out = True

    def _evaluate(self, wf: float, load: float) -> None:
        """Solve the gas path at the present state with fuel ``wf`` (the frame's k1, outputs)."""
        engine, st = self.engine, self.state
        self._k1, self._pt = engine.derivatives(self._x, wf, st.t2_k, st.p2_kpa,
                                                st.ambient.p_amb_kpa, load, self._inertia)
        self.wf_kgps, self.load_kw = wf, load
        if self._pt.flameout and engine.params.flameout_latch and wf > 0.0:
            engine.flamed_out = True

    def _advance(self) -> None:
        """Advance one sample period (frames of ``dt_s``) and evaluate the new sample point."""
        self.k += 1
        if self.integrator == 'engine_step':
            self._advance_engine_step()
        else:
            self._advance_own()

    def _advance_own(self) -> None:
        """Frames with this module's integrators (ab2 or heun2) on ``T700Engine.derivatives``."""
        st, gov, rotor, engine = self.state, self.governor, self.rotor, self.engine
        derivatives, inertia, dt, latch, ng_scale, np_scale, ab2, frames = self._constants
        t2, p2, pamb = st.t2_k, st.p2_kpa, st.ambient.p_amb_kpa
        x, k1, k_prev, pt = self._x, self._k1, self._k_prev, self._pt
        wf, load = self.wf_kgps, self.load_kw
        last = frames - 1
        for frame in range(frames):
            if ab2 and k_prev is not None:
                # AB2: x_n+1 = x_n + dt (3/2 k_n - 1/2 k_n-1); sensors from k_n's solution
                x = [xi + dt * (1.5 * ki - 0.5 * kp) for xi, ki, kp in zip(x, k1, k_prev)]
                ps3_kpa, t45_k = pt.ps3_psia * KPA_PER_PSI, pt.t45_r * K_PER_RANKINE
            else:
                self._x, self._k1 = x, k1
                self._frame_heun2(dt, load, wf)
                x = self._x
                ps3_kpa, t45_k = self._sensed
            k_prev = k1
            if frame == last:
                self._next_point()
                st = self.state
                t2, p2, pamb = st.t2_k, st.p2_kpa, st.ambient.p_amb_kpa
            np_pct = x[1] * np_scale
            load = rotor.shaft_power_kw(np_pct)
            sensed = (np_pct, x[0] * ng_scale, ps3_kpa, t45_k)
            if self.governor_noise is not None:
                sensed = self.governor_noise.apply(sensed)
            wf = gov.step(dt, sensed[0], sensed[1], sensed[2], t2, sensed[3], rotor.demand_kw,
                          st.theta2, st.delta2)
            # the next frame's k_n and this sample's outputs y = g(x, wf)
            k1, pt = derivatives(x, wf, t2, p2, pamb, load, inertia)
            if pt.flameout and latch and wf > 0.0:
                engine.flamed_out = True
        self._x, self._k1, self._k_prev, self._pt = x, k1, k_prev, pt
        self._sensed = (ps3_kpa, t45_k)
        self.wf_kgps, self.load_kw = wf, load
        engine.x[:] = x
        engine.last_point = pt

    def _advance_engine_step(self) -> None:
        """Frames with ``T700Engine.step`` (three gas-path solutions each; reference)."""
        st, gov, rotor, engine = self.state, self.governor, self.rotor, self.engine
        last = self.frames - 1
        for frame in range(self.frames):
            out = self.outputs
            load = rotor.shaft_power_kw(out.np_pct)
            sensed = (out.np_pct, out.ng_pct, out.ps3_kpa, out.t45_k)
            if self.governor_noise is not None:
                sensed = self.governor_noise.apply(sensed)
            wf = gov.step(self.dt_s, sensed[0], sensed[1], sensed[2], st.t2_k, sensed[3],
                          rotor.demand_kw, st.theta2, st.delta2)
            self.outputs = engine.step(self.dt_s, wf, st.t2_k, st.p2_kpa, st.ambient.p_amb_kpa,
                                       load, self._inertia)
            self.wf_kgps, self.load_kw = wf, load
            self._x = [float(v) for v in engine.x]
            self._sensed = (self.outputs.ps3_kpa, self.outputs.t45_k)
            if frame == last:
                self._next_point()

    def _next_point(self) -> None:
        """Move the flight condition (and the open-loop fuel command) to the new sample time."""
        self.t_s = self.scenario.start_s + self.k * self.config.sample_period_s
        point = self.scenario.at(self.t_s)
        if self.vehicle is not None:
            point = self.vehicle.advance(point)
        self._set_flight(point)
        if self.mode == 'open_loop':
            self.governor.set_fuel_command(point.wf_kgps)

    def _values(self) -> Tuple[float, ...]:
        """Return the present true signals (NG, NP, P3, T4.5, Wf); raise on non-finite ones."""
        if self.integrator != 'engine_step':
            pt, x, params = self._pt, self._x, self.engine.params
            true = (x[0] * 100.0 / params.ng_design_rpm, x[1] * 100.0 / params.np_design_rpm,
                    pt.p3_psia * KPA_PER_PSI, pt.t45_r * K_PER_RANKINE, self.wf_kgps)
            flameout, converged = bool(pt.flameout or self.engine.flamed_out), pt.converged
        else:
            out = self.outputs
            true = (out.ng_pct, out.np_pct, out.p3_kpa, out.t45_k, self.wf_kgps)
            flameout, converged = bool(out.flameout), out.converged
        if not math.isfinite(sum(true)):   # a sum is finite iff every term is
            raise SimulationError(f'non-finite engine output at t = {self.t_s:g} s: '
                                  f'{dict(zip(SIGNALS, true))}')
        self._check_events(true, flameout, converged)
        return true + (flameout,)

    def step(self) -> Sample:
        """Advance one sample period and return the new sample."""
        self._advance()
        self.current = self._sample()
        return self.current

    def _sample(self) -> Sample:
        """Build the sample at the present state (noise applied, events recorded)."""
        values = self._values()
        true, flameout = values[:5], values[5]
        measured = self.noise.apply(true) if self.noise is not None else true
        point = self.point
        return Sample(self.k, self.t_s, *true, point.altitude_m, point.speed_mps,
                      self.load_kw, Measured(*measured), self._overspeed, self._overtemp,
                      flameout, self.governor.limit)

    def _check_events(self, true, flameout: bool, converged: bool) -> None:
        """Update the limit flags and record events that start at this sample."""
        cfg = self.config
        ng, np_pct, t45 = true[0], true[1], true[3]
        over_np = np_pct > cfg.np_overspeed_pct
        over_ng = ng > cfg.ng_overspeed_pct
        self._overspeed = over_np or over_ng
        self._overtemp = t45 > cfg.t45_limit_k
        every = cfg.map_check_every
        if every and self.k % every == 0:
            self._map_names = self._maps_out_of_range()
        states = (over_np, over_ng, self._overtemp, flameout, not converged,
                  bool(self._map_names))
        if states == self._states:
            return
        values = (np_pct, ng, t45, self.wf_kgps, 0.0, float(len(self._map_names)))
        for kind, active, value, was in zip(EVENT_KINDS, states, values, self._states):
            if active and not was:
                self.events.append(Event(self.k, self.t_s, kind, float(value),
                                         self._message(kind, value)))
        self._states = states

    def _message(self, kind: str, value: float) -> str:
        """Return the human-readable text of an event."""
        cfg = self.config
        return {
            'overspeed_np': f'NP {value:.2f} % > {cfg.np_overspeed_pct:g} %',
            'overspeed_ng': f'NG {value:.2f} % > {cfg.ng_overspeed_pct:g} %',
            'overtemp': f'T4.5 {value:.1f} K > {cfg.t45_limit_k:.1f} K',
            'flameout': f'combustor flameout (fuel command {value:.5f} kg/s)',
            'not_converged': 'gas-path pressure iteration did not converge',
            'map_extrapolated': f'component maps read outside their range: {self._map_names}',
        }[kind]

    def _maps_out_of_range(self) -> Tuple[str, ...]:
        """Return the names of the component maps read outside their printed range now."""
        if self.integrator == 'engine_step':
            return tuple(self.outputs.map_extrapolated)
        pt = self._pt
        return self.engine.maps.check_range(
            pt.ps3_psia / pt.p2_psia, pt.ngc_pct, pt.wa2c_lbmps, pt.far,
            pt.p45_psia / pt.p41_psia, pt.p49_psia / pt.p45_psia, pt.pamb_psia / pt.p45_psia
        ).names

    def run(self, duration_s: Optional[float] = None) -> Dict[str, np.ndarray]:
        """
        Step until ``duration_s`` after the present time (default: config or scenario end).

        Returns arrays over the present sample and all new ones: k, t_s, the five true
        signals, their ``*_meas`` copies, altitude_m, speed_mps, load_kw and the
        overspeed/overtemp/flameout flags (no Sample objects are built on the way).
        """
        if duration_s is None:
            duration_s = self.config.duration_s or max(self.scenario.end_s - self.t_s, 0.0)
        duration_s = as_scalar('duration_s', duration_s, 0.0, 1e6)
        n = int(round(duration_s / self.config.sample_period_s))
        cur = self.current
        rows = [(cur.k, cur.t_s, cur.ng_pct, cur.np_pct, cur.p3_kpa, cur.t44_k, cur.wf_kgps,
                 cur.altitude_m, cur.speed_mps, cur.load_kw) + tuple(
                     getattr(cur.measured, name) for name in SIGNALS) + (
                     cur.overspeed, cur.overtemp, cur.flameout)]
        noise = self.noise
        for _ in range(n):
            self._advance()
            values = self._values()
            true = values[:5]
            measured = noise.apply(true) if noise is not None else true
            point = self.point
            rows.append((self.k, self.t_s, *true, point.altitude_m, point.speed_mps,
                         self.load_kw, *measured, self._overspeed, self._overtemp, values[5]))
        if n:
            self.current = self._sample_from_row(rows[-1])
        table = np.array(rows, dtype=float)
        names = ('k', 't_s') + SIGNALS + ('altitude_m', 'speed_mps', 'load_kw') + tuple(
            name + '_meas' for name in SIGNALS)
        result = {name: table[:, j] for j, name in enumerate(names)}
        result['k'] = result['k'].astype(int)
        for j, name in enumerate(('overspeed', 'overtemp', 'flameout')):
            result[name] = table[:, len(names) + j].astype(bool)
        return result

    def _sample_from_row(self, row) -> Sample:
        """Rebuild the Sample of the last run() row."""
        return Sample(int(row[0]), row[1], *row[2:10], Measured(*row[10:15]),
                      bool(row[15]), bool(row[16]), bool(row[17]), self.governor.limit)
