"""
International Standard Atmosphere (troposphere, 0-11 km) and the engine inlet (station 2).

The ambient state follows the ISA of ICAO Doc 7488/3 (1993), identical below 11 km to the
U.S. Standard Atmosphere 1976 (NOAA-S/T 76-1562): a linear temperature lapse from the sea-level
values and hydrostatic pressure. Altitude is geopotential altitude (at 4 km it differs from the
geometric one by 2.5 m). An ISA temperature offset ``delta_t_k`` (an "ISA+dT day") shifts the
temperature at every altitude and leaves the pressure at that (pressure) altitude unchanged, the
usual convention of performance charts; density follows from the gas law.

The inlet brings the free stream to rest: total temperature from the adiabatic stagnation
relation, total pressure from the isentropic one times a stated total-pressure recovery. The
report's own model sets P2 = Pamb and T2 = Tamb because stagnation and inlet losses "roughly
offset" (TM-100991 Eqs. 1-2, pdf p.22); the default recovery of 1.0 keeps P2 = Pamb and
T2 = Tamb exactly in hover, as in the report's trims (Table B.1: P2 = 14.696 psia,
T2 = 518.67 R), and adds the ram rise in forward flight. Corrected parameters use
theta2 = T2 / 518.67 R (288.15 K) and delta2 = P2 / 14.696 psia (101.325 kPa), TM-100991
Eqs. 5 and 8 (pdf p.22).
"""

from dataclasses import dataclass
import math

from lpv_ident.utils.validation import as_scalar

# ICAO Doc 7488/3 Table A / US Standard Atmosphere 1976 Table 4 (sea level, troposphere).
T0_K = 288.15                      # sea-level temperature
P0_KPA = 101.325                   # sea-level pressure
RHO0_KGPM3 = 1.225                 # sea-level density (check value of the tables)
LAPSE_KPM = 0.0065                 # temperature gradient -dT/dh in the troposphere, K/m
G0_MPS2 = 9.80665                  # standard gravity
R_AIR_JPKGK = 287.05287            # specific gas constant of dry air (ICAO Doc 7488/3)
GAMMA_AIR = 1.4                    # ratio of specific heats (ICAO Doc 7488/3)
TROPOPAUSE_M = 11000.0             # upper end of the supported envelope
# Exponent g0 / (R L) of the troposphere pressure law p = p0 (T/T0)^(g0/(R L)).
PRESSURE_EXPONENT = G0_MPS2 / (R_AIR_JPKGK * LAPSE_KPM)

# TM-100991 Eqs. 5 and 8 (pdf p.22): standard-day reference for theta2 and delta2.
T_STD_K = 288.15                   # 518.67 deg R
P_STD_KPA = 101.325                # 14.696 psia

ALTITUDE_RANGE_M = (0.0, TROPOPAUSE_M)
SPEED_RANGE_MPS = (0.0, 100.0)     # UH-60A never-exceed speed is about 193 kt (99 m/s)
DELTA_T_RANGE_K = (-60.0, 60.0)
RECOVERY_RANGE = (0.9, 1.0)


@dataclass(frozen=True)
class Ambient:
    """Free-stream static state at one altitude (SI units, pressure in kPa)."""

    altitude_m: float
    t_amb_k: float
    p_amb_kpa: float
    rho_kgpm3: float
    speed_of_sound_mps: float


@dataclass(slots=True)
class InletState:
    """Ambient plus station-2 total state and the corrected-parameter ratios (read-only)."""

    ambient: Ambient
    speed_mps: float
    mach: float
    t2_k: float
    p2_kpa: float
    theta2: float
    delta2: float


def isa(altitude_m: float, delta_t_k: float = 0.0) -> Ambient:
    """
    Return the ISA(+delta_t_k) ambient state at a geopotential altitude in [0, 11000] m.

    T = T0 - L h + dT;  p = p0 (1 - L h / T0)^(g0/(R L));  rho = p / (R T).
    """
    h = as_scalar('altitude_m', altitude_m, *ALTITUDE_RANGE_M)
    d_t = as_scalar('delta_t_k', delta_t_k, *DELTA_T_RANGE_K)
    t_isa = T0_K - LAPSE_KPM * h
    p_kpa = P0_KPA * (t_isa / T0_K) ** PRESSURE_EXPONENT
    t_k = t_isa + d_t
    rho = p_kpa * 1e3 / (R_AIR_JPKGK * t_k)
    return Ambient(h, t_k, p_kpa, rho, math.sqrt(GAMMA_AIR * R_AIR_JPKGK * t_k))


def inlet(ambient: Ambient, speed_mps: float, recovery: float = 1.0) -> InletState:
    """
    Return the station-2 total state for a forward speed in [0, 100] m/s.

    T2 = Tamb (1 + (g-1)/2 M^2);  P2 = recovery * pamb (1 + (g-1)/2 M^2)^(g/(g-1)).
    """
    low, high = SPEED_RANGE_MPS
    v = speed_mps if (isinstance(speed_mps, float) and low <= speed_mps <= high) else as_scalar(
        'speed_mps', speed_mps, low, high)
    eta_low, eta_high = RECOVERY_RANGE
    eta = recovery if (isinstance(recovery, float) and eta_low <= recovery <= eta_high) else (
        as_scalar('recovery', recovery, eta_low, eta_high))
    mach = v / ambient.speed_of_sound_mps
    ram = 1.0 + 0.5 * (GAMMA_AIR - 1.0) * mach * mach
    t2_k = ambient.t_amb_k * ram
    p2_kpa = eta * ambient.p_amb_kpa * ram ** (GAMMA_AIR / (GAMMA_AIR - 1.0))
    return InletState(ambient, v, mach, t2_k, p2_kpa, t2_k / T_STD_K, p2_kpa / P_STD_KPA)


class Atmosphere:
    """ISA day with a fixed temperature offset and a fixed inlet recovery."""

    def __init__(self, delta_t_k: float = 0.0, recovery: float = 1.0):
        """Store the validated day offset (K) and inlet total-pressure recovery (-)."""
        self.delta_t_k = as_scalar('delta_t_k', delta_t_k, *DELTA_T_RANGE_K)
        self.recovery = as_scalar('recovery', recovery, *RECOVERY_RANGE)
        self._last_ambient = None

    def state(self, altitude_m: float, speed_mps: float) -> InletState:
        """Return ambient and inlet state at an altitude (m) and a forward speed (m/s)."""
        ambient = self._last_ambient
        if ambient is None or ambient.altitude_m != altitude_m:
            ambient = self._last_ambient = isa(altitude_m, self.delta_t_k)
        return inlet(ambient, speed_mps, self.recovery)
