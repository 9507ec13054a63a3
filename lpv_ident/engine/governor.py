"""
Power-turbine speed governor: a simplified T700 ECU + HMU (TM-100991 Appendix C, pdf p.77-101).

Signal flow, one call of :meth:`NpGovernor.step` per frame (report units inside: %, psia, deg R,
lbm/hr; SI at the boundary):

1. Sensors: first-order lags on NP (CTPL = 0.010 s), NG (CNTL = 0.025 s) and Ps3
   (CTPS3 = 0.010 s), Table C.1; the hystereses CH and PS3HYS are left out.
2. ECU (Fig. C1): speed error e = PCPRF - PCNP through the governor lead-lag
   (T11 s + 1)/(CT2 s + 1), T11 = 0.87 s, CT2 = 0.088 s (Fig. C4, Table C.1), then a
   proportional-plus-integral path giving an NG trim (%NG): ng_trim = Kp e_lead + Ki int(e).
   The gains Kp, Ki are TUNED HERE for the UH-60A-class load of :mod:`rotor_load` (the report's
   ECU voltages, torque motor and rate-compensation circuits are not reproduced). The T4.5
   limiter (T45REF = 2004 R) lowers the trim by ``k_t45`` %NG per K above the limit.
3. HMU load-demand feed-forward (Figs. C9, C17): the report derives an NG set point PNG and a
   Wf/Ps3 bias WFQPS3 from the collective; here both come from the power the flight condition
   demands at 100 % NP (what the collective sets, independent of the instantaneous NP), through
   a table of engine trims in corrected form (NG/sqrt(theta2) and Wf/Ps3 versus
   P/(delta2 sqrt(theta2)), :func:`build_feed_forward`); cached while the demand is unchanged.
   ``load_feed_forward`` False holds the demand at its value of :meth:`NpGovernor.initialize`
   (a feedback-only governor, for comparison; not the T700).
4. HMU gas-generator loop (Fig. C9): WFPDM = WFQPS3 + KNDRP (NG_demand - NG), droop slope
   KNDRP = 0.25 lbm in^2/(lbf hr %) (Table C.1).
5. Limit selector (Fig. C18): HMUSEL = max(WFPDC, min(WFPAC, max(WFIDM, WFPDM))) with the
   acceleration schedule WFPAC = F_HM7(T2, PCNG) (Fig. C30), the deceleration schedule
   WFPDC = AWFP PCNG + BWFP within [WFPDCL, WFPDCH] (Fig. C22, Table C.1) and the idle line
   WFIDM = WFIRF(T2) + KNDRP (PCNGI(T2) - PCNG) (Figs. C20, C28-C29).
6. Metering valve (Fig. C19): Wf = HMUSEL Ps3 within [WFMIN, WFMAX] = [65, 785] lbm/hr, a
   first-order lag CLMV = 0.03 s and a transport delay of 0.015 s (whole frames, rounded).

Anti-windup: the integrator is clamped to ``integrator_limits_pct`` and frozen while a limit of
step 5 or 6 holds the fuel flow in the direction the error asks to move it.

Modes: ``'governor'`` (closed loop) or ``'open_loop'`` (the fuel flow set by
:meth:`set_fuel_command` is returned unchanged). Switching back to the governor is bumpless:
:meth:`initialize` back-calculates every state so that the first output equals the current
fuel flow.
"""

import bisect
from dataclasses import dataclass, fields
import math
import os
from typing import Dict, List, Sequence, Tuple

from lpv_ident.engine import units as u
from lpv_ident.engine.maps import read_csv_table, Table1D
from lpv_ident.engine.trim import trim_engine
from lpv_ident.utils.validation import as_scalar, InputError

SCHEDULE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data', 'schedules')
MODES = ('governor', 'open_loop')
LBMPH_PER_KGPS = u.SECONDS_PER_HOUR / u.KG_PER_LBM


@dataclass(frozen=True)
class GovernorConfig:
    """Governor constants; Table C.1 values are named so, the rest are tuned here."""

    np_ref_pct: float = 100.0            # PCPRF
    kp_ng_per_np: float = 2.0            # tuned
    ki_ng_per_np_s: float = 1.5          # tuned
    lead_s: float = 0.87                 # T11, Table C.1
    lag_s: float = 0.088                 # CT2, Table C.1
    integrator_limits_pct: Tuple[float, float] = (-20.0, 20.0)
    kndrp: float = 0.25                  # KNDRP, Table C.1
    t45_limit_k: float = 2004.0 * u.K_PER_RANKINE   # T45REF, Table C.1
    k_t45: float = 0.2                   # %NG per K above T45REF, tuned
    awfp: float = 0.05909                # Table C.1
    bwfp: float = -3.927                 # Table C.1
    wfpdcl: float = 1.45                 # Table C.1
    wfpdch: float = 2.10                 # Table C.1
    wfmin_lbmph: float = 65.0            # Table C.1
    wfmax_lbmph: float = 785.0           # Table C.1
    valve_lag_s: float = 0.03            # CLMV, Table C.1
    transport_delay_s: float = 0.015     # Fig. C19
    np_sensor_s: float = 0.010           # CTPL, Table C.1
    ng_sensor_s: float = 0.025           # CNTL, Table C.1
    ps3_sensor_s: float = 0.010          # CTPS3, Table C.1
    # False: the load demand of step 3 is held at its value when the governor was initialized
    # (a feedback-only governor: a comparison case for controllers that see no collective).
    load_feed_forward: bool = True

    def __post_init__(self):
        """Validate every constant."""
        object.__setattr__(self, 'integrator_limits_pct',
                           tuple(float(v) for v in self.integrator_limits_pct))
        lo, hi = self.integrator_limits_pct if len(self.integrator_limits_pct) == 2 else (1, 0)
        if not lo < 0.0 < hi:
            raise InputError(f'integrator_limits_pct must be (low < 0, high > 0), got '
                             f'{self.integrator_limits_pct}')
        for f in fields(self):
            if f.name not in ('integrator_limits_pct', 'bwfp', 'load_feed_forward'):
                as_scalar(f.name, getattr(self, f.name), 0.0, 1e4)
        if not isinstance(self.load_feed_forward, bool):
            raise InputError(f'load_feed_forward must be true or false, got '
                             f'{self.load_feed_forward!r}')
        as_scalar('bwfp', self.bwfp, -100.0, 100.0)
        if self.wfpdcl > self.wfpdch or self.wfmin_lbmph > self.wfmax_lbmph:
            raise InputError('need wfpdcl <= wfpdch and wfmin_lbmph <= wfmax_lbmph')

    @classmethod
    def field_names(cls):
        """Return the names of all fields (the allowed configuration keys)."""
        return tuple(f.name for f in fields(cls))


def _strict(xs: Sequence[float]) -> List[float]:
    """Nudge repeated breakpoints (vertical steps of a digitized curve) to increase strictly."""
    out = []
    for x in xs:
        out.append(x if not out or x > out[-1] else out[-1] + 1e-6)
    return out


class AccelerationSchedule:
    """WFPAC = F_HM7(T2, PCNG), Fig. C30: linear in NG along each T2 curve, linear across T2."""

    def __init__(self, path: str = os.path.join(SCHEDULE_DIR, 'fhm7_accel_limit.csv')):
        """Read the digitized curves (clamped at both ends of NG and of T2)."""
        _, rows = read_csv_table(path)
        curves: Dict[float, List[Tuple[float, float]]] = {}
        for t2, ng, wfpac in rows:
            curves.setdefault(t2, []).append((ng, wfpac))
        self.t2_r = sorted(curves)
        self.curves = [Table1D(_strict([p[0] for p in curves[t]]), [p[1] for p in curves[t]],
                               'clamp', f'F_HM7(T2={t:g} R)') for t in self.t2_r]
        self._lookups = [c.lookup for c in self.curves]     # closures: the hot path
        self._t2_r = None
        self._weights = (self._lookups[0], self._lookups[0], 0.0)

    def __call__(self, t2_r: float, ng_pct: float) -> float:
        """Return WFPAC (lbm in^2 / (lbf hr)) at T2 (deg R) and NG (%)."""
        if t2_r != self._t2_r:
            self._bracket(t2_r)
        lower, upper, w = self._weights
        if w == 0.0:
            return lower(ng_pct)
        return (1.0 - w) * lower(ng_pct) + w * upper(ng_pct)

    def _bracket(self, t2_r: float) -> None:
        """Find the two T2 curves around ``t2_r`` and the blending weight (clamped)."""
        t2s, curves = self.t2_r, self._lookups
        self._t2_r = t2_r
        if t2_r <= t2s[0]:
            self._weights = (curves[0], curves[0], 0.0)
        elif t2_r >= t2s[-1]:
            self._weights = (curves[-1], curves[-1], 0.0)
        else:
            k = bisect.bisect_right(t2s, t2_r) - 1
            w = (t2_r - t2s[k]) / (t2s[k + 1] - t2s[k])
            self._weights = (curves[k], curves[k + 1], w)


def _schedule_1d(name: str, file: str) -> Table1D:
    """Return one clamped single-curve Appendix C schedule (x, y columns)."""
    names, rows = read_csv_table(os.path.join(SCHEDULE_DIR, file))
    ix, iy = names.index('x'), names.index('y')
    return Table1D([r[ix] for r in rows], [r[iy] for r in rows], 'clamp', name)


class FeedForward:
    """Corrected load-demand schedule: P/(delta2 sqrt(theta2)) -> (NG/sqrt(theta2), Wf/Ps3)."""

    def __init__(self, power_c_kw: Sequence[float], ng_c_pct: Sequence[float],
                 wfps3: Sequence[float]):
        """Store the schedule (corrected power strictly increasing, kW; NGc %; Wf/Ps3)."""
        self.ng_c = Table1D(power_c_kw, ng_c_pct, 'linear', 'feed-forward NGc')
        self.wfps3 = Table1D(power_c_kw, wfps3, 'linear', 'feed-forward Wf/Ps3')
        self._theta2, self._root = 1.0, 1.0
        self._ng_c, self._wfps3 = self.ng_c.lookup, self.wfps3.lookup
        self._key, self._value = None, (0.0, 0.0)

    def __call__(self, load_kw: float, theta2: float, delta2: float) -> Tuple[float, float]:
        """Return (NG %, Wf/Ps3 in lbm in^2/(lbf hr)) demanded by a load power per engine."""
        key = (load_kw, theta2, delta2)
        if key == self._key:
            return self._value
        if theta2 != self._theta2:
            self._theta2, self._root = theta2, math.sqrt(theta2)
        root = self._root
        p_c = load_kw / (delta2 * root)
        self._key, self._value = key, (self._ng_c(p_c) * root, self._wfps3(p_c))
        return self._value


FEED_FORWARD_POWERS_KW = (200.0, 420.0, 640.0, 860.0, 1080.0, 1300.0)


def build_feed_forward(engine, powers_kw: Sequence[float] = FEED_FORWARD_POWERS_KW
                       ) -> FeedForward:
    """
    Return a :class:`FeedForward` from sea-level standard-day trims of ``engine`` at 100 % NP.

    ``engine`` is a :class:`lpv_ident.engine.t700.T700Engine` (its state is left at the last
    trim). About 0.3 s per trim point.
    """
    powers, ng, wfps3 = [], [], []
    np_rpm = engine.params.np_design_rpm
    for p in powers_kw:
        try:
            out = trim_engine(engine, np_rpm, p, 288.15, 101.325, 101.325)
        except InputError:      # beyond what the engine can deliver: leave the point out
            continue
        powers.append(p)
        ng.append(out.ng_pct)
        wfps3.append(out.wf_kgps * LBMPH_PER_KGPS / (out.ps3_kpa / u.KPA_PER_PSI))
    if len(powers) < 2:
        raise InputError(f'feed-forward schedule: fewer than 2 of the powers {list(powers_kw)} '
                         'kW can be trimmed at sea level')
    return FeedForward(powers, ng, wfps3)


def _lag_gain(dt_s: float, tau_s: float) -> float:
    """Return 1 - exp(-dt/tau): exact discrete first-order lag for an input held over dt."""
    return 1.0 if tau_s <= 0.0 else 1.0 - math.exp(-dt_s / tau_s)


class NpGovernor:
    """Closed-loop NP governor (ECU + HMU, see module docstring) or open-loop fuel command."""

    def __init__(self, feed_forward: FeedForward, config: GovernorConfig = GovernorConfig(),
                 mode: str = 'governor'):
        """Load the Appendix C schedules; call :meth:`initialize` before the first step."""
        self.config = config
        self.feed_forward = feed_forward
        self.wfpac = AccelerationSchedule()
        self.wfirf = _schedule_1d('F_HM5 WFIRF', 'fhm5_idle_wfirf.csv')
        self.pcngi = _schedule_1d('F_HM6 PCNGI', 'fhm6_idle_pcngi.csv')
        self.set_mode(mode)
        self.wf_command_kgps = 0.0
        # states (created here, set by initialize)
        self.np_f = self.ng_f = self.ps3_f = 0.0
        self.e_lag = 0.0          # lag part of the lead-lag filter
        self.integral = 0.0       # %NG
        self.wf_valve_lbmph = 0.0
        self.delay_line: List[float] = []
        self.limit = 'none'       # which selector branch set the fuel flow
        self.wfps3_demand = 0.0
        self._held_load_kw = 0.0  # the load demand of initialize (load_feed_forward False)
        self.initialized = False
        self._dt_s = self._t2_k = None
        cfg = config
        self._lead_ratio = cfg.lead_s / cfg.lag_s if cfg.lag_s > 0.0 else 1.0

    def _set_frame(self, dt_s: float) -> None:
        """Precompute the discrete lag gains for a frame length."""
        cfg = self.config
        self._dt_s = dt_s
        self._gains = (_lag_gain(dt_s, cfg.np_sensor_s), _lag_gain(dt_s, cfg.ng_sensor_s),
                       _lag_gain(dt_s, cfg.ps3_sensor_s), _lag_gain(dt_s, cfg.lag_s))
        self._g_valve = _lag_gain(dt_s, cfg.valve_lag_s)

    def _set_inlet(self, t2_k: float) -> None:
        """Evaluate the T2-only schedules (idle line) for a new inlet temperature."""
        self._t2_k = t2_k
        self._t2_r = t2_k / u.K_PER_RANKINE
        self._wfirf = self.wfirf(self._t2_r)
        self._pcngi = self.pcngi(self._t2_r)

    def set_mode(self, mode: str) -> None:
        """Select 'governor' or 'open_loop' (use :meth:`initialize` when closing the loop)."""
        if mode not in MODES:
            raise InputError(f'governor mode must be one of {MODES}, got {mode!r}')
        self.mode = mode

    def set_fuel_command(self, wf_kgps: float) -> None:
        """Set the open-loop fuel flow (kg/s, >= 0)."""
        self.wf_command_kgps = as_scalar('wf_kgps', wf_kgps, 0.0, 1.0)

    def initialize(self, dt_s: float, wf_kgps: float, np_pct: float, ng_pct: float,
                   ps3_kpa: float, t2_k: float, t45_k: float, load_kw: float, theta2: float,
                   delta2: float) -> None:
        """Set all states so that the next output equals ``wf_kgps`` (bumpless transfer)."""
        cfg = self.config
        self.np_f, self.ng_f, self.ps3_f = np_pct, ng_pct, ps3_kpa / u.KPA_PER_PSI
        error = cfg.np_ref_pct - np_pct
        self.e_lag = error
        wf_lbmph = wf_kgps * LBMPH_PER_KGPS
        self.wf_valve_lbmph = wf_lbmph
        n_delay = int(round(cfg.transport_delay_s / dt_s))
        self.delay_line = [wf_lbmph] * n_delay
        self._held_load_kw = load_kw
        ng_ff, wfps3_ff = self.feed_forward(load_kw, theta2, delta2)
        ng_demand = ng_pct + (wf_lbmph / self.ps3_f - wfps3_ff) / cfg.kndrp
        trim = ng_demand - ng_ff - self._t45_trim(t45_k) - cfg.kp_ng_per_np * error
        lo, hi = cfg.integrator_limits_pct
        self.integral = min(max(trim, lo), hi)
        self.wf_command_kgps = wf_kgps
        self.initialized = True

    def _t45_trim(self, t45_k: float) -> float:
        """Return the T4.5 limiter's NG trim (<= 0), %NG."""
        cfg = self.config
        return -cfg.k_t45 * max(0.0, t45_k - cfg.t45_limit_k)

    def step(self, dt_s: float, np_pct: float, ng_pct: float, ps3_kpa: float, t2_k: float,
             t45_k: float, load_kw: float, theta2: float, delta2: float) -> float:
        """Advance the controller by one frame of ``dt_s`` and return the fuel flow (kg/s)."""
        if self.mode == 'open_loop':
            self.limit = 'open_loop'
            return self.wf_command_kgps
        if not self.initialized:
            raise InputError('NpGovernor.initialize must be called before step')
        cfg = self.config
        if dt_s != self._dt_s:
            self._set_frame(dt_s)
        g_np, g_ng, g_ps3, g_lag = self._gains
        # 1. sensor lags
        self.np_f += g_np * (np_pct - self.np_f)
        self.ng_f += g_ng * (ng_pct - self.ng_f)
        self.ps3_f += g_ps3 * (ps3_kpa / u.KPA_PER_PSI - self.ps3_f)
        ng = self.ng_f
        # 2. ECU: (T11 s + 1)/(CT2 s + 1) = T11/CT2 + (1 - T11/CT2)/(CT2 s + 1)
        error = cfg.np_ref_pct - self.np_f
        self.e_lag += g_lag * (error - self.e_lag)
        e_lead = self._lead_ratio * error + (1.0 - self._lead_ratio) * self.e_lag
        candidate = self.integral + cfg.ki_ng_per_np_s * error * dt_s
        # 3.-4. feed-forward and HMU droop loop
        demand_kw = load_kw if cfg.load_feed_forward else self._held_load_kw
        ng_ff, wfps3_ff = self.feed_forward(demand_kw, theta2, delta2)
        t45_trim = -cfg.k_t45 * (t45_k - cfg.t45_limit_k) if t45_k > cfg.t45_limit_k else 0.0
        ng_demand = ng_ff + cfg.kp_ng_per_np * e_lead + candidate + t45_trim
        wfpdm = wfps3_ff + cfg.kndrp * (ng_demand - ng)
        # 5. limit selector, Fig. C18
        if t2_k != self._t2_k:
            self._set_inlet(t2_k)
        wfidm = self._wfirf + cfg.kndrp * (self._pcngi - ng)
        wfpac = self.wfpac(self._t2_r, ng)
        wfpdc = cfg.awfp * ng + cfg.bwfp
        wfpdc = cfg.wfpdcl if wfpdc < cfg.wfpdcl else (cfg.wfpdch if wfpdc > cfg.wfpdch else wfpdc)
        sel, limit = wfpdm, 'none'
        if wfidm > sel:
            sel, limit = wfidm, 'idle'
        if wfpac < sel:
            sel, limit = wfpac, 'accel'
        if wfpdc > sel:
            sel, limit = wfpdc, 'decel'
        # 6. metering valve
        wf_cmd = sel * self.ps3_f
        if wf_cmd > cfg.wfmax_lbmph:
            wf_cmd, limit = cfg.wfmax_lbmph, 'wfmax'
        elif wf_cmd < cfg.wfmin_lbmph:
            wf_cmd, limit = cfg.wfmin_lbmph, 'wfmin'
        # anti-windup: integrate only if no limit holds fuel against the error's direction
        held_high = limit in ('accel', 'wfmax') and error > 0.0
        held_low = limit in ('idle', 'decel', 'wfmin') and error < 0.0
        if not (held_high or held_low):
            lo, hi = cfg.integrator_limits_pct
            self.integral = lo if candidate < lo else (hi if candidate > hi else candidate)
        self.limit = limit
        self.wfps3_demand = wfpdm
        self.wf_valve_lbmph += self._g_valve * (wf_cmd - self.wf_valve_lbmph)
        wf_out = self.wf_valve_lbmph
        if self.delay_line:
            self.delay_line.append(wf_out)
            wf_out = self.delay_line.pop(0)
        return wf_out / LBMPH_PER_KGPS
