"""
UH-60A-class rotor power required, split over the engines and seen at the power-turbine shaft.

Energy method of helicopter performance (e.g. Leishman, Principles of Helicopter Aerodynamics,
2nd ed., Ch. 5; Johnson, Helicopter Theory, Ch. 4): main-rotor power

    P_mr = kappa T v_i + P_0 (1 + K_mu mu^2) + D V + W V_c + m V dV/dt,
    P_0 = sigma Cd0 / 8 rho A (Omega R)^3,   D = 0.5 rho f V^2,

with the induced velocity from Glauert's inflow equation (solved by Newton's method)

    lambda = mu tan(alpha) + lambda_c + C_T / (2 sqrt(mu^2 + lambda^2)),  tan(alpha) = D / W,

and thrust T = W (level, trimmed). The tail rotor carries the main-rotor torque Q_mr / l_tr with
the same momentum + profile model; transmission efficiency and a constant accessory power close
the shaft power, which is shared equally by the installed engines.

Between two samples the flight condition is frozen (:meth:`RotorLoad.set_flight`) and the load
responds to the power-turbine speed: in ``'fixed_collective'`` mode (default) the trimmed power
coefficient is held, so rotor power goes with Omega^3 (torque with Omega^2), which is the
positive dQ_req/dNP of the report's Gen Hel load representation (TM-100991 Eq. 55, pdf p.27);
``'constant_thrust'`` re-evaluates the full model at the actual Omega with T = W (profile power
~Omega^3, induced and parasite power independent of Omega), i.e. a pilot who keeps re-trimming.

Sources of the defaults (:class:`RotorParameters`):

- Verified here against TM-100991 Table B.1 (pdf p.67): gross weight 16,825 lb in the report's
  trims; 100 % NP = 20,900 rpm (Table A.1); hub torque and horsepower per engine at hover,
  80 kt level and 80 kt 1000 ft/min descent. ``cd0`` = 0.00754 and ``flat_plate_m2`` = 5.04
  are CALIBRATED (least squares, kappa fixed) so that the model reproduces the Table B.1 hover
  and 80-kt shaft powers at 16,825 lb; the main-rotor share then matches the Table B.1 hub
  torques within 1.1 % and the descent power within 6 % (test). The calibrated f (54 ft^2) is
  larger than a clean UH-60A fuselage (about 26-35 ft^2): it also absorbs what this simple
  energy method leaves out (non-uniform inflow, hub and interference drag, fin and stabilator).
- Published UH-60A data, quoted from the open literature (Howlett, NASA CR-166309, the GenHel
  UH-60A math model; Leishman's UH-60A worked examples), NOT verified against a primary document
  here: main rotor radius 26.83 ft (8.18 m), 4 blades, chord 1.73 ft (0.527 m), 258 rpm
  (gear ratio 20,900 / 258 = 81.0); tail rotor radius 5.5 ft (1.68 m), 4 blades,
  solidity 0.188, 1,190 rpm, arm 32.6 ft (9.93 m) behind the main rotor shaft.
- Engineering estimates: induced factors kappa = 1.10 (main) / 1.20 (tail), K_mu = 4.65,
  tail-rotor Cd0 = 0.010, transmission efficiency 0.97, accessories 10 kW, tail-rotor inertia
  40 kg m^2. Main-rotor inertia 9,400 kg m^2 (blades and hub, a plausible value for four
  UH-60A blades) is CALIBRATED: with it, the NP row of our linearization at the three Table B.1
  trims (16,825 lb, fixed_collective) gives A(NP,NG) = 0.403 / 0.320 / 0.340 and
  A(NP,NP) = -0.596 / -0.402 / -0.259 1/s against the report's 2-DOF models (Appendix B
  Figs. B1, B3, B5: 0.3865 / 0.3128 / 0.3615 and -0.565 / -0.4461 / -0.3567), i.e. within 6 %
  for A(NP,NG) and 5 % / 10 % / 28 % for A(NP,NP) (test). The ``constant_thrust`` response
  would give only a third to a half of the report's A(NP,NP), which is why
  ``fixed_collective`` is the default. Inertias are reflected to the power-turbine shaft
  through the gear ratios and shared by the engines.
- Default gross mass 6,500 kg (14,330 lb, a mid-mission UH-60A weight), below the report's
  16,825 lb, chosen with the T700 model of :mod:`lpv_ident.engine.t700` so that the paper's
  Figure 3 scenario stays within the engine limits and inside the component maps up to
  4,000 m: the worst point, hover at 4,000 m, needs 623 kW per engine (NG 93.5 %, corrected
  NG 98.0 %, T4.5 895 K, 218 K below the ECU limit T45REF = 2004 R = 1113 K). At 16,825 lb the
  same hover needs 773 kW per engine and drives the corrected NG past the 100 % end of the
  compressor map (Fig. A1), i.e. into extrapolated engine data.
"""

from dataclasses import dataclass, fields
import math
from typing import Optional

from lpv_ident.engine.atmosphere import G0_MPS2
from lpv_ident.utils.validation import as_scalar, InputError

NP_RATED_RPM = 20900.0           # TM-100991 Table A.1, 100 % power-turbine speed
OMEGA_RESPONSES = ('fixed_collective', 'constant_thrust')
FLIGHT_NAMES = ('speed_mps', 'rho_kgpm3', 'accel_mps2', 'climb_mps')
FLIGHT_RANGES = ((0.0, 100.0), (0.2, 1.6), (-5.0, 5.0), (-10.0, 15.0))


@dataclass(frozen=True)
class RotorParameters:
    """Vehicle and rotor constants (SI); every value's source is in the module docstring."""

    gross_mass_kg: float = 6500.0          # chosen (4,000 m margin), report trims: 7,632
    radius_m: float = 8.178                # UH-60A, 26.83 ft (published, not re-verified)
    n_blades: int = 4                      # UH-60A
    chord_m: float = 0.527                 # UH-60A, 1.73 ft (published, not re-verified)
    rotor_rpm_100: float = 258.0           # UH-60A main rotor at 100 % NP
    kappa: float = 1.10                    # induced-power factor, engineering value
    cd0: float = 0.00754                   # calibrated: Table B.1 hover power
    k_mu: float = 4.65                     # profile-power advance-ratio factor
    flat_plate_m2: float = 5.04            # calibrated: Table B.1 80-kt power
    tail_radius_m: float = 1.676           # UH-60A, 5.5 ft (published, not re-verified)
    tail_solidity: float = 0.188           # UH-60A (published, not re-verified)
    tail_rpm_100: float = 1190.0           # UH-60A (published, not re-verified)
    tail_arm_m: float = 9.93               # UH-60A, 32.6 ft (published, not re-verified)
    tail_kappa: float = 1.20               # engineering value
    tail_cd0: float = 0.010                # engineering value
    transmission_efficiency: float = 0.97  # engineering value
    accessory_kw: float = 10.0             # engineering value
    rotor_inertia_kgm2: float = 9400.0     # calibrated: Appendix B NP row
    tail_inertia_kgm2: float = 40.0        # engineering estimate
    omega_response: str = 'fixed_collective'

    def __post_init__(self):
        """Validate every field against a physically sensible range."""
        ranges = {
            'gross_mass_kg': (3000.0, 11000.0), 'radius_m': (2.0, 15.0),
            'n_blades': (2, 8), 'chord_m': (0.1, 1.5), 'rotor_rpm_100': (100.0, 600.0),
            'kappa': (1.0, 1.5), 'cd0': (0.004, 0.03), 'k_mu': (3.0, 6.0),
            'flat_plate_m2': (0.5, 10.0), 'tail_radius_m': (0.5, 3.0),
            'tail_solidity': (0.05, 0.4), 'tail_rpm_100': (300.0, 3000.0),
            'tail_arm_m': (3.0, 20.0), 'tail_kappa': (1.0, 1.6), 'tail_cd0': (0.004, 0.03),
            'transmission_efficiency': (0.8, 1.0), 'accessory_kw': (0.0, 200.0),
            'rotor_inertia_kgm2': (100.0, 50000.0), 'tail_inertia_kgm2': (0.0, 1000.0),
        }
        for name, (low, high) in ranges.items():
            as_scalar(name, getattr(self, name), low, high)
        if self.omega_response not in OMEGA_RESPONSES:
            raise InputError(f'omega_response must be one of {OMEGA_RESPONSES}, '
                             f'got {self.omega_response!r}')

    @classmethod
    def field_names(cls):
        """Return the names of all fields (the allowed configuration keys)."""
        return tuple(f.name for f in fields(cls))


@dataclass(slots=True)
class RotorPower:
    """Power breakdown at one flight condition, kW (per_engine_kw at the PT shaft; read-only)."""

    induced_kw: float
    profile_kw: float
    parasite_kw: float
    kinematic_kw: float
    main_rotor_kw: float
    tail_rotor_kw: float
    transmission_loss_kw: float
    accessory_kw: float
    total_kw: float
    per_engine_kw: float
    inflow_ratio: float
    advance_ratio: float


def glauert_inflow(mu: float, c_t: float, lambda_extra: float,
                   start: Optional[float] = None) -> float:
    """
    Return the total inflow ratio lambda solving Glauert's equation by Newton's method.

    f(lambda) = lambda - lambda_extra - C_T / (2 sqrt(mu^2 + lambda^2)) = 0, started from
    ``start`` or the hover value sqrt(C_T/2) + lambda_extra; f is monotonic increasing for
    lambda > 0 (climb, level and moderate descent), so the iteration converges in a few steps.
    """
    lam = math.sqrt(0.5 * c_t) + max(lambda_extra, 0.0) if start is None else start
    for _ in range(50):
        root = math.sqrt(mu * mu + lam * lam)
        f = lam - lambda_extra - 0.5 * c_t / root
        df = 1.0 + 0.5 * c_t * lam / root ** 3
        step = f / df
        lam -= step
        if abs(step) < 1e-11 * abs(lam):
            return lam
    raise InputError(f'Glauert inflow did not converge (mu={mu:g}, C_T={c_t:g}, '
                     f'lambda_c + mu tan(alpha)={lambda_extra:g}); descent rate too high?')


class RotorLoad:
    """Power required by the rotors of one helicopter, delivered by ``n_engines`` engines."""

    def __init__(self, params: RotorParameters = RotorParameters(), n_engines: int = 2):
        """Derive rotor geometry, gear ratios and reflected inertia from the parameters."""
        self.params = params
        self.n_engines = int(as_scalar('n_engines', n_engines, 1, 4))
        p = params
        self.area_m2 = math.pi * p.radius_m ** 2
        self.solidity = p.n_blades * p.chord_m / (math.pi * p.radius_m)
        self.omega_100_radps = p.rotor_rpm_100 * math.pi / 30.0
        self.tail_area_m2 = math.pi * p.tail_radius_m ** 2
        self.tail_omega_100_radps = p.tail_rpm_100 * math.pi / 30.0
        self.gear_ratio = NP_RATED_RPM / p.rotor_rpm_100
        tail_to_main = p.tail_rpm_100 / p.rotor_rpm_100
        # J seen at the PT shaft: sum(J_i (omega_i / omega_PT)^2), shared by the engines.
        self.inertia_pt_kgm2 = ((p.rotor_inertia_kgm2 + p.tail_inertia_kgm2 * tail_to_main ** 2)
                                / self.gear_ratio ** 2)
        self.inertia_per_engine_kgm2 = self.inertia_pt_kgm2 / self.n_engines
        self.weight_n = p.gross_mass_kg * G0_MPS2
        # leading factors of the power terms, evaluated in the same order as written out
        self._kappa_weight = p.kappa * self.weight_n              # kappa W
        self._profile_factor = self.solidity * p.cd0 / 8.0        # sigma Cd0 / 8
        self.flight_ = None
        self.reference_ = None
        self._constant_thrust = params.omega_response == 'constant_thrust'
        self._rotors_ref_kw = self._accessory_kw = 0.0   # of reference_, for the hot path
        self._lam_start = self._tail_lam_start = None
        self.demand_kw = 0.0     # power per engine at 100 % NP of the frozen flight condition

    def power(self, speed_mps: float, rho_kgpm3: float, np_pct: float = 100.0,
              accel_mps2: float = 0.0, climb_mps: float = 0.0) -> RotorPower:
        """Return the full power breakdown at thrust = weight and the given rotor speed."""
        v, rho, accel, climb = (as_scalar(name, value, *bounds) for name, value, bounds in zip(
            FLIGHT_NAMES, (speed_mps, rho_kgpm3, accel_mps2, climb_mps), FLIGHT_RANGES))
        return self._power(v, rho, as_scalar('np_pct', np_pct, 50.0, 130.0) / 100.0, accel,
                           climb)

    def _power(self, v: float, rho: float, ratio: float, accel: float,
               climb: float) -> RotorPower:
        """Compute :meth:`power` from checked values (``ratio`` = NP / 100 %)."""
        p, weight = self.params, self.weight_n
        omega = self.omega_100_radps * ratio
        omega_r = omega * p.radius_m
        mu = v / omega_r
        c_t = weight / (rho * self.area_m2 * omega_r ** 2)
        drag_n = 0.5 * rho * p.flat_plate_m2 * v * v
        tilt = mu * drag_n / weight            # mu tan(alpha), tan(alpha) = D / W
        lambda_c = climb / omega_r
        lam = glauert_inflow(mu, c_t, tilt + lambda_c, self._lam_start)
        self._lam_start = lam
        lam_i = lam - tilt - lambda_c
        induced = self._kappa_weight * lam_i * omega_r
        profile = (self._profile_factor * rho * self.area_m2 * omega_r ** 3
                   * (1.0 + p.k_mu * mu * mu))
        parasite = drag_n * v
        kinematic = weight * climb + p.gross_mass_kg * accel * v
        main = induced + profile + parasite + kinematic
        tail = self._tail_rotor_w(main / omega, v, rho, ratio)
        rotors = max(main, 0.0) + tail
        loss = rotors * (1.0 / p.transmission_efficiency - 1.0)
        total = rotors + loss + p.accessory_kw * 1e3
        return RotorPower(induced / 1e3, profile / 1e3, parasite / 1e3, kinematic / 1e3,
                          main / 1e3, tail / 1e3, loss / 1e3, p.accessory_kw, total / 1e3,
                          total / 1e3 / self.n_engines, lam, mu)

    def _tail_rotor_w(self, torque_nm: float, v: float, rho: float, ratio: float) -> float:
        """Return tail-rotor power (W) for anti-torque thrust Q_mr / l_tr (edgewise flow)."""
        p = self.params
        omega_r = self.tail_omega_100_radps * ratio * p.tail_radius_m
        thrust = max(torque_nm, 0.0) / p.tail_arm_m
        mu = v / omega_r
        profile = (p.tail_solidity * p.tail_cd0 / 8.0 * rho * self.tail_area_m2 * omega_r ** 3
                   * (1.0 + p.k_mu * mu * mu))
        if thrust <= 0.0:
            return profile
        c_t = thrust / (rho * self.tail_area_m2 * omega_r ** 2)
        lam_i = glauert_inflow(mu, c_t, 0.0, self._tail_lam_start)
        self._tail_lam_start = lam_i
        return p.tail_kappa * thrust * lam_i * omega_r + profile

    def set_flight(self, speed_mps: float, rho_kgpm3: float, accel_mps2: float = 0.0,
                   climb_mps: float = 0.0) -> RotorPower:
        """Freeze the flight condition for the following :meth:`shaft_power_kw` calls."""
        flight = (speed_mps, rho_kgpm3, accel_mps2, climb_mps)
        if flight != self.flight_:
            (v_lo, v_hi), (rho_lo, rho_hi), (a_lo, a_hi), (c_lo, c_hi) = FLIGHT_RANGES
            try:     # one chained test on the hot path (False for NaN)
                valid = bool(v_lo <= speed_mps <= v_hi and rho_lo <= rho_kgpm3 <= rho_hi
                             and a_lo <= accel_mps2 <= a_hi and c_lo <= climb_mps <= c_hi)
            except (TypeError, ValueError):
                valid = False
            if not valid:
                for name, value, (low, high) in zip(FLIGHT_NAMES, flight, FLIGHT_RANGES):
                    as_scalar(name, value, low, high)     # raises, naming value and range
            flight = (float(speed_mps), float(rho_kgpm3), float(accel_mps2), float(climb_mps))
            self.reference_ = self._power(flight[0], flight[1], 1.0, flight[2], flight[3])
            self.flight_ = flight
            self.demand_kw = self.reference_.per_engine_kw
            self._rotors_ref_kw = self.reference_.total_kw - self.reference_.accessory_kw
            self._accessory_kw = self.reference_.accessory_kw
        return self.reference_

    def shaft_power_kw(self, np_pct: float) -> float:
        """
        Return the load power per engine (kW) at the power-turbine speed ``np_pct``.

        fixed_collective: P = (P_rotors,ref (NP/100)^3) / eta + P_acc (C_P held at trim);
        constant_thrust: full re-evaluation at the actual rotor speed with T = W.
        """
        if self.reference_ is None:
            raise InputError('RotorLoad.set_flight must be called before shaft_power_kw')
        if self._constant_thrust:
            v, rho, accel, climb = self.flight_
            return self._power(v, rho, np_pct / 100.0, accel, climb).per_engine_kw
        ratio = np_pct / 100.0
        rotors = self._rotors_ref_kw * ratio * ratio * ratio
        return (rotors + self._accessory_kw) / self.n_engines
