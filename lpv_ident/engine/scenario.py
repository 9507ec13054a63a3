"""
Flight and fuel profiles for the engine simulator.

Time tables of forward speed, altitude and (optionally, for open-loop runs) fuel flow,
interpolated in time:

- :meth:`Scenario.figure3`: the paper's Figure 3 profile, forward speed 0 -> 30 m/s linearly over
  0-50 s, held to 110 s, back to 0 linearly at 180 s, at a constant altitude.
- :meth:`Scenario.fuel_steps`: constant flight condition with a staircase of fuel flows (open
  loop), as in the report's Figures 9-10 fuel-step transients.
- :meth:`Scenario.from_file`: any profile from a CSV file (header ``time_s,speed_mps,altitude_m``
  and optionally ``wf_kgps``) or a YAML file (the same keys as lists, plus ``wf_hold``).

Speed and altitude are interpolated linearly; their segment slopes are the commanded
acceleration and climb rate. Fuel flow is interpolated linearly, or held from the last knot
(zero-order hold, ``wf_hold=True``: steps).

:class:`VehicleResponse` is the flight path the helicopter actually flies: its acceleration and
climb rate follow the commanded ones through a critically damped second-order lag, so the
profile's corners are rounded and the rotor load stays continuous.
"""

import bisect
import csv
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Optional, Sequence, Tuple, Union

from lpv_ident.engine.atmosphere import ALTITUDE_RANGE_M, SPEED_RANGE_MPS
from lpv_ident.utils.params_file import load_yaml
from lpv_ident.utils.validation import as_array, as_scalar, check_keys, InputError
import numpy as np

WF_RANGE_KGPS = (0.0, 0.2)     # WFMAX of the HMU is 785 lbm/hr = 0.099 kg/s (TM-100991 Table C.1)
COLUMNS = ('time_s', 'speed_mps', 'altitude_m', 'wf_kgps')
YAML_KEYS = COLUMNS + ('wf_hold',)
TAU_RANGE_S = (0.0, 30.0)       # vehicle_accel_tau_s, s
SETTLED_RATE = 1e-9             # lag states this close to the command (m/s^2, m/s) snap to it


@dataclass(slots=True)
class ScenarioPoint:
    """Flight condition and (open-loop) fuel command at one instant (treat as read-only)."""

    t_s: float
    speed_mps: float
    altitude_m: float
    accel_mps2: float
    climb_mps: float
    wf_kgps: Optional[float]


class Scenario:
    """Piecewise-linear time table of speed, altitude and optional fuel flow."""

    def __init__(self, time_s: Sequence[float], speed_mps: Sequence[float],
                 altitude_m: Sequence[float], wf_kgps: Optional[Sequence[float]] = None,
                 wf_hold: bool = False):
        """Validate the table: >= 2 strictly increasing times from >= 0, values in range."""
        t = as_array('time_s', time_s, shape=(None,))
        if t.size < 2:
            raise InputError(f'time_s needs at least 2 knots, got {t.size}')
        if t[0] < 0.0 or np.any(np.diff(t) <= 0.0):
            raise InputError(f'time_s must start at >= 0 and increase strictly, got {t.tolist()}')
        columns = {'speed_mps': (speed_mps, SPEED_RANGE_MPS),
                   'altitude_m': (altitude_m, ALTITUDE_RANGE_M)}
        if wf_kgps is not None:
            columns['wf_kgps'] = (wf_kgps, WF_RANGE_KGPS)
        values = {}
        for name, (column, (low, high)) in columns.items():
            arr = as_array(name, column, shape=(t.size,))
            bad = (arr < low) | (arr > high)
            if np.any(bad):
                k = int(np.argmax(bad))
                raise InputError(f'{name}[{k}] = {arr[k]:g} is outside the allowed range '
                                 f'[{low:g}, {high:g}]')
            values[name] = arr.tolist()
        self.time_s = t.tolist()
        self.speed_mps = values['speed_mps']
        self.altitude_m = values['altitude_m']
        self.wf_kgps = values.get('wf_kgps')
        self.wf_hold = bool(wf_hold)

    @property
    def start_s(self) -> float:
        """Return the first time knot (s)."""
        return self.time_s[0]

    @property
    def end_s(self) -> float:
        """Return the last time knot (s)."""
        return self.time_s[-1]

    @property
    def has_fuel(self) -> bool:
        """Return True when the table carries an open-loop fuel-flow column."""
        return self.wf_kgps is not None

    def at(self, t_s: float) -> ScenarioPoint:
        """Return the interpolated point at ``t_s`` (held constant beyond the last knot)."""
        t = t_s if (isinstance(t_s, float) and t_s >= self.time_s[0]) else as_scalar(
            't_s', t_s, self.start_s)
        times = self.time_s
        k = min(bisect.bisect_right(times, t) - 1, len(times) - 2)
        t0, t1 = times[k], times[k + 1]
        frac = (t - t0) / (t1 - t0)
        if frac > 1.0:
            frac = 1.0
        beyond = t >= times[-1]
        speed, alt = self.speed_mps, self.altitude_m
        accel = 0.0 if beyond else (speed[k + 1] - speed[k]) / (t1 - t0)
        climb = 0.0 if beyond else (alt[k + 1] - alt[k]) / (t1 - t0)
        wf = None
        col = self.wf_kgps
        if col is not None:
            if not self.wf_hold:
                wf = col[k] + frac * (col[k + 1] - col[k])
            else:
                wf = col[k + 1] if frac >= 1.0 else col[k]
        return ScenarioPoint(t, speed[k] + frac * (speed[k + 1] - speed[k]),
                             alt[k] + frac * (alt[k + 1] - alt[k]), accel, climb, wf)

    @classmethod
    def figure3(cls, altitude_m: float = 0.0, peak_speed_mps: float = 30.0) -> 'Scenario':
        """Return the paper's Figure 3 speed profile (0-50-110-180 s) at a fixed altitude."""
        h = as_scalar('altitude_m', altitude_m, *ALTITUDE_RANGE_M)
        v = as_scalar('peak_speed_mps', peak_speed_mps, *SPEED_RANGE_MPS)
        return cls([0.0, 50.0, 110.0, 180.0], [0.0, v, v, 0.0], [h] * 4)

    @classmethod
    def fuel_steps(cls, wf_kgps: Sequence[float], step_times_s: Sequence[float],
                   duration_s: float, altitude_m: float = 0.0,
                   speed_mps: float = 0.0) -> 'Scenario':
        """
        Return an open-loop staircase: ``wf_kgps[i]`` from ``step_times_s[i]`` on.

        ``step_times_s[0]`` must be 0 (the trim fuel flow); the flight condition is constant.
        """
        levels = as_array('wf_kgps', wf_kgps, shape=(None,))
        times = as_array('step_times_s', step_times_s, shape=(levels.size,))
        if times[0] != 0.0:
            raise InputError(f'step_times_s[0] must be 0, got {times[0]:g}')
        end = as_scalar('duration_s', duration_s, float(times[-1]), low_inclusive=False)
        knots = times.tolist() + [end]
        n = len(knots)
        return cls(knots, [speed_mps] * n, [altitude_m] * n,
                   levels.tolist() + [float(levels[-1])], wf_hold=True)

    @classmethod
    def from_file(cls, path: Union[str, Path]) -> 'Scenario':
        """Load a profile from ``.csv`` or ``.yaml``/``.yml``; unknown keys are rejected."""
        file_path = Path(path)
        if not file_path.is_file():
            raise InputError(f'scenario file not found: {file_path}')
        suffix = file_path.suffix.lower()
        if suffix == '.csv':
            with file_path.open('r', encoding='utf-8', newline='') as stream:
                rows = [r for r in csv.reader(stream) if r and not r[0].lstrip().startswith('#')]
            if not rows:
                raise InputError(f'{file_path}: empty scenario file')
            header = [h.strip() for h in rows[0]]
            check_keys(f'scenario column ({file_path.name})', header, COLUMNS)
            table = {}
            for j, name in enumerate(header):
                try:
                    table[name] = [float(r[j]) for r in rows[1:]]
                except (IndexError, ValueError) as exc:
                    raise InputError(f'{file_path}: column {name!r} has a missing or '
                                     f'non-numeric entry') from exc
        elif suffix in ('.yaml', '.yml'):
            with file_path.open('r', encoding='utf-8') as stream:
                table = load_yaml(stream)
            if not isinstance(table, dict):
                raise InputError(f'{file_path}: expected a mapping of {list(YAML_KEYS)}')
            check_keys(f'scenario ({file_path.name})', list(table), YAML_KEYS)
        else:
            raise InputError(f'scenario file must be .csv, .yaml or .yml, got {file_path.name}')
        missing = [c for c in COLUMNS[:3] if c not in table]
        if missing:
            raise InputError(f'{file_path}: missing scenario key(s) {missing}')
        return cls(table['time_s'], table['speed_mps'], table['altitude_m'],
                   table.get('wf_kgps'), bool(table.get('wf_hold', False)))


def _lag_step(position: float, rate: float, inner: float, command: float, period_s: float,
              coefficients: tuple) -> Tuple[float, float, float]:
    """
    Advance one axis of :class:`VehicleResponse` by one period; exact for a held command.

    Rate r (acceleration or climb rate) behind the command u through two equal first-order
    lags with poles at p = 2 / tau:  b' = p (u - b),  r' = p (b - r),  position' = r.
    For u held over a period T, with e = exp(-p T), x_b = b - u and x_r = r - u:
    b+ = u + e x_b,  r+ = u + e x_r + e p T x_b,
    position+ = position + u T + (1 - e) / p x_r + (1 - e (1 + p T)) / p x_b.
    Returns (position+, r+, b+); lag states within SETTLED_RATE of u are set to u.
    """
    x_b, x_r = inner - command, rate - command
    position += command * period_s
    if -SETTLED_RATE < x_b < SETTLED_RATE and -SETTLED_RATE < x_r < SETTLED_RATE:
        # settled: exact steady state (keeps the rotor's frozen flight condition cached)
        return position, command, command
    decay, decay_pt, c_r, c_b = coefficients
    return (position + c_r * x_r + c_b * x_b, command + decay * x_r + decay_pt * x_b,
            command + decay * x_b)


class VehicleResponse:
    """
    Speed and altitude flown by the helicopter: the profile through a critically damped lag.

    A helicopter changes its acceleration by tilting the rotor thrust, i.e. by a pitch-attitude
    change (a ~ g theta), which the pilot and the attitude dynamics make in a second or two,
    not in one sample. The actual acceleration (and climb rate) follows the commanded one u,
    the mean slope of the profile over each sample period, through

        a(s) / u(s) = 1 / (1 + s tau / 2)^2,

    two equal real poles at 2 / tau: critically damped, so a and its rate (the pitch rate)
    are continuous and never overshoot. ``tau`` (``vehicle_accel_tau_s``) is the response's
    mean delay: on a ramp the actual speed lags the command by tau x slope, as behind a
    first-order lag of time constant tau. Speed and altitude are the exact integrals of the
    actual rates (exact for a command held over the period) from the profile's first knot;
    the vehicle starts in steady flight (zero acceleration and climb rate). ``tau_s = 0`` is
    not handled here: the simulator then uses :meth:`Scenario.at` directly (the profile itself).
    """

    def __init__(self, scenario: Scenario, tau_s: float):
        """Validate ``tau_s`` (s, > 0 and <= 30) and start at the scenario's first knot."""
        self.tau_s = as_scalar('vehicle_accel_tau_s', tau_s, 0.0, TAU_RANGE_S[1],
                               low_inclusive=False)
        self.pole = 2.0 / self.tau_s
        self.scenario = scenario
        self._period_s, self._coefficients = 0.0, ()
        self.start()

    def _discretize(self, period_s: float) -> tuple:
        """Return (e, e p T, (1 - e) / p, (1 - e (1 + p T)) / p) for the period T."""
        pole = self.pole
        p_t = pole * period_s
        decay = math.exp(-p_t)
        # 1 - e (1 + pT) = -expm1(-pT) - pT e, accurate for small pT
        return (decay, decay * p_t, -math.expm1(-p_t) / pole,
                (-math.expm1(-p_t) - p_t * decay) / pole)

    def start(self) -> ScenarioPoint:
        """Reset to steady flight at the first knot and return that point."""
        command = self.scenario.at(self.scenario.start_s)
        self._command = (command.t_s, command.speed_mps, command.altitude_m)
        # (position, rate, inner lag state) of the speed and the altitude axis
        self.speed_state = (command.speed_mps, 0.0, 0.0)
        self.altitude_state = (command.altitude_m, 0.0, 0.0)
        self.point = ScenarioPoint(command.t_s, command.speed_mps, command.altitude_m, 0.0, 0.0,
                                   command.wf_kgps)
        return self.point

    def advance(self, command: ScenarioPoint) -> ScenarioPoint:
        """
        Fly from the last point to the profile point ``command`` (later in time).

        The commanded rates over the period are the mean profile slopes
        (command - previous command) / T, exact when the knots lie on the sample grid.
        Speed and altitude are clipped to the scenario ranges against rounding only: the
        response is a weighted average of the commanded path (non-negative impulse response).
        """
        t0, v0, h0 = self._command
        period = command.t_s - t0
        if not period > 0.0:
            raise InputError(f'VehicleResponse.advance needs a later time than {t0:g} s, '
                             f'got {command.t_s:g} s')
        if abs(period - self._period_s) > 1e-9 * period:   # sample times jitter by rounding
            self._period_s, self._coefficients = period, self._discretize(period)
        coefficients = self._coefficients
        speed, accel, accel_inner = self.speed_state
        if command.speed_mps != v0 or accel != 0.0 or accel_inner != 0.0:  # else: steady
            speed, accel, accel_inner = _lag_step(speed, accel, accel_inner,
                                                  (command.speed_mps - v0) / period, period,
                                                  coefficients)
            speed = min(max(speed, SPEED_RANGE_MPS[0]), SPEED_RANGE_MPS[1])
            self.speed_state = (speed, accel, accel_inner)
        altitude, climb, climb_inner = self.altitude_state
        if command.altitude_m != h0 or climb != 0.0 or climb_inner != 0.0:
            altitude, climb, climb_inner = _lag_step(altitude, climb, climb_inner,
                                                     (command.altitude_m - h0) / period, period,
                                                     coefficients)
            altitude = min(max(altitude, ALTITUDE_RANGE_M[0]), ALTITUDE_RANGE_M[1])
            self.altitude_state = (altitude, climb, climb_inner)
        self._command = (command.t_s, command.speed_mps, command.altitude_m)
        self.point = ScenarioPoint(command.t_s, speed, altitude, accel, climb, command.wf_kgps)
        return self.point
