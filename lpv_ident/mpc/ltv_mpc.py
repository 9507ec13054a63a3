"""
Linear time-varying MPC of power-turbine speed on the published LPV model (pure numpy + OSQP).

Each sample k the controller takes the latest physical-units model of the identifier,
``x+ = A x + B u + f``, ``y = C x + D u + g`` (x = [ng_pct, np_pct], u = [wf_kgps],
y = [ng_pct, np_pct, p3_kpa, t44_k]), freezes it over the horizon (the scheduling value
alpha(k) held: the "frozen LPV" prediction), and solves one condensed QP in the fuel-flow moves.

Prediction (``input_delay_samples`` = d, 1 for the simulator: the command sent after sample k is
the fuel flow of sample k+1)::

    x(k+1..k+d)  from u(k) = the last command (already applied; ``input_source``)
    x(j+1) = A x(j) + B u(j) + f + w_hat        j = k+d .. k+d+N-1
    y(j)   = C x(j) + D u(j) + g + e_hat
    u(k+d+i) = u(k) + sum_{l<=i} du_l

``w_hat`` is the state disturbance (x(k) minus the model's one-step prediction from k-1) and
``e_hat`` the output disturbance (y(k) minus C x(k) + D u(k) + g), both low-pass filtered
and held over the horizon: the usual offset-free construction, which also absorbs the rotor
load steps the model does not see. Gains: np ``disturbance_gain`` (1: the load torque acts on
np), ng ``ng_disturbance_gain`` (0: an ng residual is model error, and feeding it back makes the
fuel flow chatter once a T44 limit is active), outputs ``output_disturbance_gain`` (0.3, for the
same reason through the fuel-to-T44 feed-through D).

Measured disturbances as model inputs: a model whose inputs go on after ``wf_kgps`` (e.g. an
identifier with ``input_names: [wf_kgps, load_kw]``) has B = [b | B_d], D = [d | D_d]; the
extra inputs are not decided but measured: their values v(k) of the sample (``measured`` of
:meth:`LTVMPC.step`) are held over the horizon, ``f + B_d v(k)`` and ``g + D_d v(k)``, and the
residual ``w_hat`` is taken with v(k-1).

Measured load without a model input (``load_inertia_kgm2`` J > 0, the load power per engine
at the power-turbine shaft L in ``measured``): its change since the first sample enters np's
equation as a measured disturbance, held over the horizon, ``f + w_hat + e_L (L(k) - L(0))``
with ``e_L = -1e5 (30/pi)^2 T / (J n_r^2)`` % per kW (the power balance dn/dt = (30/pi)^2 dP /
(J n) at the rated speed n_r: seed Eq. 2 with the factor in the numerator), so the fuel moves
as the load changes, before np sags. The residual ``w_hat`` is taken with the same term, so a
load the model's own offset f has already absorbed is not counted twice in the prediction; the
filtered start (``state_estimate`` 'filtered') runs its model with the term too.

QP in z = [du_0 .. du_{N-1} (g/s), s_ng, s_p3, s_t44]::

    min  sum_i q_np (np(k+d+i+1) - np_ref)^2 + r_du du_i^2 + sum_o (rho_lin s_o + rho_quad s_o^2)
    s.t. wf_min <= u(k+d+i) <= wf_max,  |du_i| <= wf_rate_max * T,
         (y_o(j) - y_o,max) / (0.01 y_o,max) <= s_o,  s_o >= 0      (soft: always feasible)

The slack is in percent of the limit. The sparsity pattern of the QP is fixed (dense blocks
kept with explicit zeros), so every sample only updates P, q, A, l, u in OSQP and warm-starts
from the previous solution. A model that is non-finite, has a spectral radius of A above
``max_spectral_radius`` or a fuel-to-ng/np step response of the wrong sign is refused; so is a
failed QP: the controller then holds the last safe command and, after ``release_after_s`` of
fallback, releases the plant (no command) so that the engine's own governor takes over.
"""

from collections import deque
from dataclasses import dataclass, fields, replace
from pathlib import Path
import time
from typing import Mapping, Optional, Union

from lpv_ident.identification.lpv_model import LPVModel, PhysicalLPVModel
from lpv_ident.identification.state_observer import StateObserver
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.validation import as_array, as_int, as_scalar, check_keys, InputError
import numpy as np
import osqp
from scipy import sparse

NODE_NAME = 'mpc_controller'
STATE_NAMES = ('ng_pct', 'np_pct')
INPUT_NAMES = ('wf_kgps',)
OUTPUT_NAMES = ('ng_pct', 'np_pct', 'p3_kpa', 't44_k')
#: Soft-limited outputs: (name, row of y, MPCConfig field of the upper limit).
SOFT_OUTPUTS = (('ng_pct', 0, 'ng_max_pct'), ('p3_kpa', 2, 'p3_max_kpa'),
                ('t44_k', 3, 't44_max_k'))
NP_ROW = 1
#: Where the controller takes the fuel flow being applied (``input_source``): its own last
#: command, or the measured fuel flow.
INPUT_SOURCES = ('command', 'measured')
#: Where it takes the present state (``state_estimate``): the measured ng and np, or a Kalman
#: filter on the model (:class:`~lpv_ident.identification.state_observer.StateObserver`).
STATE_ESTIMATES = ('measured', 'filtered')
GPS_PER_KGPS = 1000.0
#: Commands the controller remembers to recognise the one the plant applies when the last came
#: late (``input_source`` 'command').
RECENT_COMMANDS = 3
#: The sample's load power per engine at the power-turbine shaft (``load_inertia_kgm2``).
LOAD_NAME = 'load_kw'
#: Allowed range of a measured value by name (the load power, kW); others need only be finite.
MEASURED_BOUNDS = {LOAD_NAME: (0.0, 1e5)}
STATUSES = ('ok', 'no_model', 'model_timeout', 'invalid_model', 'untrusted_model',
            'non_finite_model', 'unstable_model', 'implausible_gain', 'missing_input',
            'qp_failed', 'released')


@dataclass(frozen=True)
class MPCConfig:
    """
    Validated MPC settings (``mpc_controller: ros__parameters:`` of config/mpc_controller.yaml).

    Weights: ``q_np`` per %^2 of np error, ``r_du`` per (g/s)^2 of fuel move, ``rho_lin`` and
    ``rho_quad`` per percent (and percent^2) of a soft-limit excess. Limits in physical units;
    ``wf_rate_max_kgps_per_s`` bounds every move. Fallback: ``max_spectral_radius`` of A,
    ``check_gain_signs`` (fuel-to-ng and fuel-to-np step responses over the horizon must be
    positive), ``use_model_health`` (a model the identifier marks as not valid, product
    mode's health word, is refused as 'untrusted_model'), ``model_timeout_s`` (older model =
    fallback), ``release_after_s`` (fallback duration after which no command is given any
    more). Noisy sensors: ``input_source`` 'command' (default) takes the fuel flow being
    applied as the controller's own last command, not the measured one (whose noise would
    otherwise pass into every command and its rate), as long as the two agree within
    ``input_mismatch_pct`` percent of the command (otherwise the plant is not following the
    commands and the measured value is used, counted in ``LTVMPC.n_input_mismatches``); a
    measured fuel flow that matches one of the RECENT_COMMANDS commands before the last (a
    command that came late, and the plant still applies the one before) is taken as that
    command for the state filter and the disturbance residuals (``LTVMPC.n_late_commands``);
    ``state_estimate`` 'filtered' starts the prediction from a Kalman filter of the state on
    the model instead of the measured ng, np. Measured load: ``load_inertia_kgm2`` (rotor
    and drive train inertia per engine reflected to the power-turbine shaft, kg m^2; 0 = no
    load feed-forward) and ``np_rated_rpm`` (the power turbine's 100 % speed).
    """

    horizon: int = 20
    sample_period_s: float = 0.02
    input_delay_samples: int = 1
    np_ref_pct: float = 100.0
    q_np: float = 1.0
    terminal_weight: float = 50.0
    r_du: float = 1.0e-3
    wf_min_kgps: float = 0.012
    wf_max_kgps: float = 0.0989
    wf_rate_max_kgps_per_s: float = 0.5
    ng_max_pct: float = 102.0
    p3_max_kpa: float = 1500.0
    t44_max_k: float = 1113.3333333333333
    rho_lin: float = 100.0
    rho_quad: float = 100.0
    disturbance_gain: float = 1.0
    ng_disturbance_gain: float = 0.0
    output_disturbance_gain: float = 0.3
    max_spectral_radius: float = 1.05
    check_gain_signs: bool = True
    use_model_health: bool = True
    model_timeout_s: float = 0.2
    release_after_s: float = 0.2
    eps_abs: float = 1.0e-3
    eps_rel: float = 1.0e-3
    osqp_rho: float = 0.1
    max_iter: int = 4000
    input_source: str = 'command'
    input_mismatch_pct: float = 2.0
    state_estimate: str = 'filtered'
    load_inertia_kgm2: float = 0.0
    np_rated_rpm: float = 20900.0

    def __post_init__(self):
        """Validate every field, naming the value and its allowed range."""
        for name, allowed in (('input_source', INPUT_SOURCES),
                              ('state_estimate', STATE_ESTIMATES)):
            if getattr(self, name) not in allowed:
                raise InputError(f'{name} must be one of {allowed}, got {getattr(self, name)!r}')
        for name, low, high in (('horizon', 2, 200), ('input_delay_samples', 0, 1),
                                ('max_iter', 10, 100000)):
            as_scalar(name, as_int(name, getattr(self, name)), low, high)
        as_scalar('sample_period_s', self.sample_period_s, 1e-4, 10.0, low_inclusive=False)
        as_scalar('np_ref_pct', self.np_ref_pct, 50.0, 120.0)
        for name in ('q_np', 'rho_lin', 'rho_quad', 'eps_abs', 'eps_rel', 'osqp_rho'):
            as_scalar(name, getattr(self, name), 0.0, 1e12, low_inclusive=False)
        as_scalar('terminal_weight', self.terminal_weight, 1.0, 1e6)
        as_scalar('r_du', self.r_du, 0.0, 1e12, low_inclusive=False)
        as_scalar('wf_min_kgps', self.wf_min_kgps, 0.0, 0.2)
        as_scalar('wf_max_kgps', self.wf_max_kgps, self.wf_min_kgps, 0.2, low_inclusive=False)
        as_scalar('wf_rate_max_kgps_per_s', self.wf_rate_max_kgps_per_s, 0.0, 100.0,
                  low_inclusive=False)
        as_scalar('ng_max_pct', self.ng_max_pct, 50.0, 130.0)
        as_scalar('p3_max_kpa', self.p3_max_kpa, 100.0, 5000.0)
        as_scalar('t44_max_k', self.t44_max_k, 300.0, 2000.0)
        as_scalar('disturbance_gain', self.disturbance_gain, 0.0, 1.0)
        as_scalar('ng_disturbance_gain', self.ng_disturbance_gain, 0.0, 1.0)
        as_scalar('output_disturbance_gain', self.output_disturbance_gain, 0.0, 1.0)
        as_scalar('max_spectral_radius', self.max_spectral_radius, 0.5, 2.0)
        as_scalar('model_timeout_s', self.model_timeout_s, 0.0, 1e6, low_inclusive=False)
        as_scalar('release_after_s', self.release_after_s, 0.0, 1e6)
        as_scalar('input_mismatch_pct', self.input_mismatch_pct, 0.0, 100.0)
        as_scalar('load_inertia_kgm2', self.load_inertia_kgm2, 0.0, 1e4)
        as_scalar('np_rated_rpm', self.np_rated_rpm, 100.0, 1e6)
        for name in ('check_gain_signs', 'use_model_health'):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f'{name} must be true or false, got {getattr(self, name)!r}')

    @property
    def load_np_pct_per_kw(self) -> float:
        """Return e_L, the np change (%) per sample per kW of added load (0: no inertia)."""
        if self.load_inertia_kgm2 == 0.0:
            return 0.0
        return (-100.0 * (30.0 / np.pi) ** 2 * 1e3 * self.sample_period_s
                / (self.load_inertia_kgm2 * self.np_rated_rpm ** 2))

    @property
    def du_max_gps(self) -> float:
        """Largest fuel move per sample, g/s."""
        return self.wf_rate_max_kgps_per_s * self.sample_period_s * GPS_PER_KGPS

    def limits(self) -> np.ndarray:
        """Upper limits of the soft outputs (ng %, P3 kPa, T44 K) in SOFT_OUTPUTS order."""
        return np.array([getattr(self, field) for _, _, field in SOFT_OUTPUTS])

    @classmethod
    def field_names(cls):
        """Return the names of all fields (the allowed configuration keys)."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, params: dict, ignore=()) -> 'MPCConfig':
        """Build from a parameter dict; unknown keys (other than ``ignore``) are rejected."""
        params = {k: v for k, v in params.items() if k not in set(ignore)}
        check_keys('mpc_controller parameter', list(params), cls.field_names())
        return cls(**params)

    @classmethod
    def from_yaml(cls, path: Union[str, Path], ignore=()) -> 'MPCConfig':
        """Load the ``mpc_controller: ros__parameters:`` section of a ROS params file."""
        return cls.from_dict(load_ros_parameters(path, NODE_NAME), ignore)


@dataclass
class MPCResult:
    """
    What one :meth:`LTVMPC.step` decided.

    ``command_kgps`` is the fuel flow to send, or None once released to the plant's governor;
    ``status`` one of :data:`STATUSES` ('ok' = fresh QP solution), ``detail`` the reason text.
    ``np_pred`` is the predicted np trajectory (None without a solution), ``slack`` the soft
    limit excess per soft output (percent of the limit), ``solve_time_s`` the OSQP solve time
    and ``iterations`` its ADMM iterations.
    """

    command_kgps: Optional[float]
    status: str
    detail: str = ''
    np_pred: Optional[np.ndarray] = None
    slack: Optional[np.ndarray] = None
    solve_time_s: float = 0.0
    iterations: int = 0

    @property
    def fallback(self) -> bool:
        """Whether the command is a held (or released) one instead of a fresh solution."""
        return self.status != 'ok'


def as_physical(model: Union[LPVModel, PhysicalLPVModel]) -> PhysicalLPVModel:
    """
    Return the physical-units model, checking names and shapes (x = ng, np; u = wf, ...; y = 4).

    An :class:`LPVModel` (e.g. from ``model_codec.decode_model``) must name its signals as
    :data:`STATE_NAMES`, :data:`OUTPUT_NAMES` and inputs starting with :data:`INPUT_NAMES`
    (further inputs, e.g. ``load_kw``, are measured disturbances: :func:`measured_input_names`);
    a :class:`PhysicalLPVModel` is taken in that order, with the fuel flow as its only input.
    """
    nu = len(INPUT_NAMES)
    if isinstance(model, LPVModel):
        nu = len(model.input_names)
        for what, got, want in (('states', model.state_names, STATE_NAMES),
                                ('inputs', model.input_names[:len(INPUT_NAMES)], INPUT_NAMES),
                                ('outputs', model.y_names, OUTPUT_NAMES)):
            if tuple(got) != want:
                raise InputError(f'model {what} must be {list(want)}, got {list(got)}')
        model = model.to_physical()
    nx, ny = len(STATE_NAMES), len(OUTPUT_NAMES)
    shapes = {'A': (nx, nx), 'B': (nx, nu), 'C': (ny, nx), 'D': (ny, nu), 'f': nx, 'g': ny}
    return PhysicalLPVModel(**{name: as_array(name, getattr(model, name), shape, finite=False)
                               for name, shape in shapes.items()})


def measured_input_names(model: Union[LPVModel, PhysicalLPVModel]) -> tuple:
    """Return the model's inputs after the fuel flow: disturbances measured, not decided."""
    return tuple(getattr(model, 'input_names', INPUT_NAMES)[len(INPUT_NAMES):])


def plausibility(model: PhysicalLPVModel, config: MPCConfig):
    """
    Return ``(status, detail)``: 'ok' or why the model is refused.

    Checks: every entry finite; spectral radius of A <= ``max_spectral_radius``; with
    ``check_gain_signs``, the horizon-end responses of ng and np to a unit fuel step,
    sum_{i<N} A^i B, positive (more fuel, faster engine).
    """
    parts = (model.A, model.B, model.C, model.D, model.f, model.g)
    if not all(np.all(np.isfinite(p)) for p in parts):
        return 'non_finite_model', 'model has non-finite entries'
    radius = float(np.max(np.abs(np.linalg.eigvals(model.A))))
    if radius > config.max_spectral_radius:
        return 'unstable_model', (f'spectral radius of A {radius:.5f} > '
                                  f'{config.max_spectral_radius:g}')
    if config.check_gain_signs:
        response = np.zeros(len(STATE_NAMES))
        power_b = model.B[:, 0].copy()
        for _ in range(config.horizon):
            response += power_b
            power_b = model.A @ power_b
        if not np.all(response > 0.0):
            return 'implausible_gain', (f'fuel step response over the horizon (ng, np) '
                                        f'{response.tolist()} not positive')
    return 'ok', ''


class QPLayout:
    """
    Fixed sparsity pattern of the condensed QP and the index maps that fill its values.

    Variables z = [du_0..du_{N-1}, s_1..s_m]; constraint rows: N absolute fuel limits, N move
    limits, m*N soft output limits, m slack signs. Dense blocks keep every entry (zeros too),
    so the pattern, hence OSQP's factorization structure, never changes.
    """

    def __init__(self, horizon: int, n_soft: int):
        n, m = horizon, n_soft
        self.n, self.m = n, m
        self.n_var = n + m
        self.n_con = 2 * n + m * n + m
        p_mask = np.zeros((self.n_var, self.n_var), dtype=bool)
        p_mask[:n, :n] = np.triu(np.ones((n, n), dtype=bool))
        p_mask[np.arange(n, n + m), np.arange(n, n + m)] = True
        a_mask = np.zeros((self.n_con, self.n_var), dtype=bool)
        a_mask[:n, :n] = np.tril(np.ones((n, n), dtype=bool))          # u = u0 + S du
        a_mask[n:2 * n, :n] = np.eye(n, dtype=bool)                     # |du| <= rate
        for o in range(m):
            rows = slice(2 * n + o * n, 2 * n + (o + 1) * n)
            a_mask[rows, :n] = True                                     # G_o du
            a_mask[rows, n + o] = True                                  # - s_o
        a_mask[2 * n + m * n + np.arange(m), n + np.arange(m)] = True   # s >= 0
        # Column-major (CSC) order of the entries: transpose, then row-major nonzero.
        self.p_cols, self.p_rows = np.nonzero(p_mask.T)
        self.a_cols, self.a_rows = np.nonzero(a_mask.T)
        self.P_pattern = sparse.csc_matrix(
            (np.ones(self.p_rows.size), (self.p_rows, self.p_cols)), shape=p_mask.shape)
        self.A_pattern = sparse.csc_matrix(
            (np.ones(self.a_rows.size), (self.a_rows, self.a_cols)), shape=a_mask.shape)

    def P_values(self, dense: np.ndarray) -> np.ndarray:
        """Return the CSC data of the upper triangle of ``dense`` in the fixed pattern."""
        return dense[self.p_rows, self.p_cols]

    def A_values(self, dense: np.ndarray) -> np.ndarray:
        """Return the CSC data of ``dense`` in the fixed pattern."""
        return dense[self.a_rows, self.a_cols]


class LTVMPC:
    """
    The controller: :meth:`set_model` whenever a model arrives, :meth:`step` once per sample.

    State (inspectable): ``model`` and ``model_t_s`` (latest accepted model and its time),
    ``w_hat`` / ``e_hat`` (filtered state / output disturbance), ``u_safe`` (last safe
    command, kg/s), ``fallback_since_s`` (start of the current fallback, None when solving),
    ``counts`` (steps per status), the last QP solution ``z``, ``command_kgps`` (the last
    command sent), ``n_input_mismatches``, ``n_late_commands``, ``observer`` (the state filter with
    ``state_estimate`` 'filtered'), ``measured_w`` / ``measured_g`` (the measured
    disturbances' terms of the state and output equations at the last step: the model's
    inputs after the fuel flow, and the load of ``load_inertia_kgm2``), ``measured`` (their
    latest values by name) and ``n_missing_inputs`` (steps whose sample lacked one: its last
    value is held; before any value the controller falls back, 'missing_input').
    """

    def __init__(self, config: MPCConfig = MPCConfig(), warm_start: bool = True):
        self.config = config
        self.warm = warm_start
        self.layout = QPLayout(config.horizon, len(SOFT_OUTPUTS))
        self.model: Optional[PhysicalLPVModel] = None
        self.model_t_s: Optional[float] = None
        self.model_status = ('no_model', 'no model received yet')
        self.w_hat = np.zeros(len(STATE_NAMES))
        self.e_hat = np.zeros(len(OUTPUT_NAMES))
        self.u_safe: Optional[float] = None
        self.fallback_since_s: Optional[float] = None
        self.counts = dict.fromkeys(STATUSES, 0)
        self.z: Optional[np.ndarray] = None
        self._prev = None          # (x, u) of the previous step
        self.measured_w = np.zeros(len(STATE_NAMES))
        self.measured_g = np.zeros(len(OUTPUT_NAMES))
        self.measured: dict = {}
        self._measured_prev: dict = {}
        self.n_missing_inputs = 0
        self._load0_kw: Optional[float] = None
        self._measured_names: tuple = ()     # the accepted model's inputs after the fuel
        #: The last command sent (None before the first and once released), and the samples
        #: whose measured fuel flow was used instead because it differed from it.
        self.command_kgps: Optional[float] = None
        self.n_input_mismatches = 0
        #: Steps whose measured fuel flow was an earlier command: the last one came late.
        self.n_late_commands = 0
        self._recent_commands = deque(maxlen=RECENT_COMMANDS)
        self.observer = (StateObserver(len(STATE_NAMES), len(INPUT_NAMES),
                                       len(OUTPUT_NAMES) - len(STATE_NAMES))
                         if config.state_estimate == 'filtered' else None)
        self._solver = None
        n = config.horizon
        self._S = np.tril(np.ones((n, n)))     # u_i = u0 + sum_{l<=i} du_l
        lag = np.subtract.outer(np.arange(n), np.arange(n))          # i - l
        self._lag, self._causal = np.maximum(lag, 0), (lag >= 0).astype(np.float64)
        self._settings = {'eps_abs': config.eps_abs, 'eps_rel': config.eps_rel,
                          'max_iter': config.max_iter, 'rho': config.osqp_rho,
                          'polishing': False, 'verbose': False, 'warm_starting': warm_start,
                          'check_termination': 10}

    @property
    def last_start(self) -> Optional[tuple]:
        """(x, u) of the last step: the state it started from, and the fuel flow taken, kg/s."""
        return None if self._prev is None else (self._prev[0].copy(), self._prev[1])

    # ------------------------------------------------------------------ model
    def set_model(self, model: Union[LPVModel, PhysicalLPVModel], t_s: float) -> str:
        """
        Offer a new model of time ``t_s``; return its plausibility status ('ok' = accepted).

        A refused model is not used; the controller falls back until a plausible one arrives
        (the previous model is dropped too: a plant that just looked implausible is not
        trusted on an older estimate).
        """
        t_s = as_scalar('t_s', t_s)
        health = getattr(model, 'health', None)
        if self.config.use_model_health and health is not None and not health.valid:
            # the identifier says not to trust it (product mode's health word)
            self.model, self.model_t_s = None, t_s
            self.model_status = ('untrusted_model', 'identifier health: '
                                 + ', '.join(health.reasons))
            return 'untrusted_model'
        try:
            phys = as_physical(model)
        except InputError as exc:
            self.model, self.model_t_s = None, t_s
            self.model_status = ('invalid_model', str(exc))
            return 'invalid_model'
        status, detail = plausibility(phys, self.config)
        names = measured_input_names(model)
        if status == 'ok' and LOAD_NAME in names and self.config.load_inertia_kgm2 > 0.0:
            status, detail = 'invalid_model', (f'the model has {LOAD_NAME} as an input: with '
                                               'load_inertia_kgm2 > 0 the load would count twice')
        self.model_status = (status, detail)
        self.model_t_s = t_s
        self.model = phys if status == 'ok' else None
        if self.model is not None:
            self._measured_names = names
        return status

    def reject_model(self, detail: str, status: str = 'invalid_model') -> str:
        """Record a model that could not even be read (e.g. a malformed message); drop it."""
        if status not in STATUSES:
            raise InputError(f'status must be one of {STATUSES}, got {status!r}')
        self.model = None
        self.model_status = (status, detail)
        return status

    # ------------------------------------------------------------------ prediction
    def prediction(self, x, u0: float):
        """
        Return the condensed prediction ``(G, c)``: y_pred = c + G du (du in g/s).

        ``G`` has shape (N, ny_all, N) over the rows [states at k+d+i+1 (ng, np), outputs at
        k+d+i (4)], ``c`` (N, 6); the frozen model with the disturbance estimates added.
        """
        model, cfg = self.model, self.config
        n, d = cfg.horizon, cfg.input_delay_samples
        A, B, C, D = model.A, model.B[:, 0], model.C, model.D[:, 0]
        w = model.f + self.w_hat + self.measured_w
        g = model.g + self.e_hat + self.measured_g
        # x(k+d) from the input already applied.
        x_c = np.asarray(x, dtype=np.float64)
        for _ in range(d):
            x_c = A @ x_c + B * u0 + w
        # Free response (u held at u0): x(k+d+i+1) in rows :2, y(k+d+i) in rows 2:.
        nx = len(x_c)
        states = np.empty((n + 1, nx))
        states[0] = x_c
        drive = B * u0 + w
        for i in range(n):
            states[i + 1] = A @ states[i] + drive
        const = np.empty((n, 6))
        const[:, :2] = states[1:]
        const[:, 2:] = states[:-1] @ C.T + D * u0 + g
        # Forced response: a move du_l shifts u from step l on (a step), so the gains are a
        # Toeplitz arrangement of the step responses S_x[m] = sum_{p<=m} A^p B (state one
        # sample later) and S_y[m] = C S_x[m-1] + D (output at the same sample).
        step_x = np.empty((n, nx))
        total = np.zeros(nx)
        power_b = B.copy()
        for i in range(n):
            total = total + power_b
            step_x[i] = total
            power_b = A @ power_b
        step_y = np.vstack([np.zeros(nx), step_x[:-1]]) @ C.T + D
        responses = np.concatenate([step_x, step_y], axis=1) / GPS_PER_KGPS   # (N, 6)
        gains = responses[self._lag] * self._causal[..., None]               # (N, N, 6)
        gains = gains.transpose(0, 2, 1)
        return gains, const

    def _qp(self, x, u0: float):
        """Return the dense QP (P, q, A, l, u) of the present sample."""
        cfg, lay = self.config, self.layout
        n, m = lay.n, lay.m
        gains, const = self.prediction(x, u0)
        weights = np.full(n, cfg.q_np)
        weights[-1] *= cfg.terminal_weight
        g_np = gains[:, NP_ROW, :]                      # (N, N)
        e_np = const[:, NP_ROW] - cfg.np_ref_pct
        P = np.zeros((lay.n_var, lay.n_var))
        q = np.zeros(lay.n_var)
        # 1/2 z'Pz + q'z = sum w (g du + e)^2 + r du^2 + rho_lin s + rho_quad s^2
        P[:n, :n] = 2.0 * (g_np.T * weights) @ g_np + 2.0 * cfg.r_du * np.eye(n)
        q[:n] = 2.0 * (g_np.T * weights) @ e_np
        P[n:, n:] = 2.0 * cfg.rho_quad * np.eye(m)
        q[n:] = cfg.rho_lin
        A = np.zeros((lay.n_con, lay.n_var))
        low = np.zeros(lay.n_con)
        high = np.zeros(lay.n_con)
        A[:n, :n] = self._S
        low[:n] = (cfg.wf_min_kgps - u0) * GPS_PER_KGPS
        high[:n] = (cfg.wf_max_kgps - u0) * GPS_PER_KGPS
        A[n:2 * n, :n] = np.eye(n)
        low[n:2 * n], high[n:2 * n] = -cfg.du_max_gps, cfg.du_max_gps
        for o, (limit, (_, row, _)) in enumerate(zip(cfg.limits(), SOFT_OUTPUTS)):
            rows = slice(2 * n + o * n, 2 * n + (o + 1) * n)
            scale = 0.01 * limit                       # slack in percent of the limit
            # ng as the state x(k+d+i+1), P3 and T44 as the outputs y(k+d+i).
            y_row = 2 + row if row >= 2 else row
            A[rows, :n] = gains[:, y_row, :] / scale
            A[rows, n + o] = -1.0
            low[rows] = -np.inf
            high[rows] = (limit - const[:, y_row]) / scale
        tail = 2 * n + m * n
        A[tail + np.arange(m), n + np.arange(m)] = 1.0
        low[tail:], high[tail:] = 0.0, np.inf
        return P, q, A, low, high, gains, const

    def _solve(self, P, q, A, low, high):
        """Solve with OSQP: set up once, then update values (same pattern) and warm-start."""
        lay = self.layout
        p_values, a_values = lay.P_values(P), lay.A_values(A)
        if self._solver is None or not self.warm:
            P_mat = lay.P_pattern.copy()
            P_mat.data = p_values
            A_mat = lay.A_pattern.copy()
            A_mat.data = a_values
            self._solver = osqp.OSQP()
            self._solver.setup(P_mat, q, A_mat, low, high, **self._settings)
        else:
            self._solver.update(q=q, l=low, u=high, Px=p_values, Ax=a_values)
        start = time.perf_counter()
        result = self._solver.solve(raise_error=False)
        return result, time.perf_counter() - start

    # ------------------------------------------------------------------ step
    def step(self, t_s: float, x, y, u_meas: float,
             measured: Optional[Mapping[str, float]] = None) -> MPCResult:
        """
        Decide the fuel command after the sample of time ``t_s``.

        ``x`` = [ng_pct, np_pct], ``y`` = [ng_pct, np_pct, p3_kpa, t44_k] and ``u_meas`` the
        fuel flow of that sample (the input being applied); ``measured`` the sample's other
        named values: those the model takes as inputs after the fuel flow, and ``load_kw`` (the
        load power per engine at the power-turbine shaft) with ``load_inertia_kgm2`` > 0; one
        missing is held at its last value. Returns the command or a fallback.
        """
        result = self._step(t_s, x, y, u_meas, measured or {})
        self.command_kgps = result.command_kgps
        if result.command_kgps is None:
            self._recent_commands.clear()
        else:
            self._recent_commands.append(result.command_kgps)
        return result

    def _take_measured(self, measured: Mapping[str, float]) -> list:
        """Validate and hold the measured disturbances needed; return those never seen."""
        names = self._measured_names + (
            (LOAD_NAME,) if self.config.load_inertia_kgm2 > 0.0 else ())
        values = {name: as_scalar(name, measured[name], *MEASURED_BOUNDS.get(name, ()))
                  for name in names if name in measured}
        if len(values) < len(names):
            self.n_missing_inputs += 1
        # Only what is in use is held: an input a later model takes again starts unseen.
        held = {name: value for name, value in self.measured.items() if name in names}
        self._measured_prev, self.measured = held, {**held, **values}
        return [name for name in self._measured_names if name not in self.measured]

    def _measured_terms(self, model: PhysicalLPVModel, values: Mapping[str, float]):
        """Return the measured disturbances' terms (state, output) of ``values`` on ``model``."""
        w, g = np.zeros(len(STATE_NAMES)), np.zeros(len(OUTPUT_NAMES))
        if self._measured_names and all(name in values for name in self._measured_names):
            v = np.array([values[name] for name in self._measured_names])
            w += model.B[:, len(INPUT_NAMES):] @ v
            g += model.D[:, len(INPUT_NAMES):] @ v
        gain = self.config.load_np_pct_per_kw
        if gain != 0.0 and LOAD_NAME in values:
            if self._load0_kw is None:
                self._load0_kw = values[LOAD_NAME]
            w[NP_ROW] += gain * (values[LOAD_NAME] - self._load0_kw)
        return w, g

    def _step(self, t_s: float, x, y, u_meas: float, measured: Mapping[str, float]
              ) -> MPCResult:
        cfg = self.config
        t_s = as_scalar('t_s', t_s)
        x = as_array('x', x, len(STATE_NAMES))
        y = as_array('y', y, len(OUTPUT_NAMES))
        u0 = as_scalar('u_meas', u_meas, 0.0, 0.2)
        never_seen = self._take_measured(measured)
        applied = u0                   # the fuel flow of this sample (filter, residuals)
        if cfg.input_source == 'command' and self.command_kgps is not None:
            # What is being applied, without the sensor's noise; unless the plant is not
            # following the commands (its governor took over, a command was lost).
            match = self._applied_command(u0)
            if match is None:
                self.n_input_mismatches += 1
            else:
                u0 = self.command_kgps     # the base of the moves: the last command sent
                applied = match
                self.n_late_commands += int(match != self.command_kgps)
        if self.u_safe is None:
            self.u_safe = u0
        status, detail = self.model_status
        model = self.model
        if model is not None and t_s - self.model_t_s > cfg.model_timeout_s:
            status, detail = 'model_timeout', (f'latest model is {t_s - self.model_t_s:.3f} s '
                                               f'old > {cfg.model_timeout_s:g} s')
            model = None
        if model is not None and never_seen:
            status, detail = 'missing_input', (f'the model takes {never_seen} as inputs, and '
                                               'no sample has had them yet')
            model = None
        if model is not None:
            # The measured disturbances' terms: of the last sample (the transition to this
            # one; a value first seen now stands for its past) and of this one (prediction).
            w_prev = self._measured_terms(model, {**self.measured, **self._measured_prev})[0]
            self.measured_w, self.measured_g = self._measured_terms(model, self.measured)
        if self.observer is not None:
            if model is None:
                self.observer.reset()          # restart from the measurement with a model
            else:
                outputs = y[len(STATE_NAMES):]   # P3, T44 (y's state rows are x)
                # The fuel-only model with this sample's measured terms: the filter predicts
                # the next sample with it, and reads this one's outputs.
                fuel_only = replace(model, B=model.B[:, :len(INPUT_NAMES)],
                                    D=model.D[:, :len(INPUT_NAMES)], f=model.f + self.measured_w,
                                    g=model.g + self.measured_g)
                x = self.observer.update(fuel_only, x, [applied], outputs)
                y = np.concatenate((x, outputs))
        prev, self._prev = self._prev, (x.copy(), applied)
        if model is None:
            return self._fallback(t_s, status, detail)
        # Disturbance estimates (offset-free MPC): one-step state residual, output residual.
        gain = np.array([cfg.ng_disturbance_gain, cfg.disturbance_gain])
        if prev is not None:
            w_raw = x - (model.A @ prev[0] + model.B[:, 0] * prev[1] + model.f + w_prev)
            self.w_hat += gain * (w_raw - self.w_hat)
        e_raw = y - (model.C @ x + model.D[:, 0] * applied + model.g + self.measured_g)
        self.e_hat += cfg.output_disturbance_gain * (e_raw - self.e_hat)
        P, q, A, low, high, gains, const = self._qp(x, u0)
        try:
            result, solve_s = self._solve(P, q, A, low, high)
        except (ValueError, osqp.OSQPException) as exc:
            self._solver = None
            return self._fallback(t_s, 'qp_failed', f'OSQP error: {exc}')
        status_val = result.info.status_val
        if status_val not in (osqp.SolverStatus.OSQP_SOLVED,
                              osqp.SolverStatus.OSQP_SOLVED_INACCURATE) or not np.all(
                np.isfinite(result.x)):
            self._solver = None                        # next sample: fresh setup
            return self._fallback(t_s, 'qp_failed', f'OSQP status {result.info.status}',
                                  solve_s)
        z = result.x
        self.z = z
        n = cfg.horizon
        du0 = float(np.clip(z[0], -cfg.du_max_gps, cfg.du_max_gps))
        command = float(np.clip(u0 + du0 / GPS_PER_KGPS, cfg.wf_min_kgps, cfg.wf_max_kgps))
        self.u_safe = command
        self.fallback_since_s = None
        self.counts['ok'] += 1
        np_pred = const[:, NP_ROW] + gains[:, NP_ROW, :] @ z[:n]
        return MPCResult(command, 'ok', '', np_pred, np.maximum(z[n:], 0.0), solve_s,
                         int(result.info.iter))

    def _applied_command(self, u_meas: float) -> Optional[float]:
        """
        Return the newest remembered command the measured fuel flow matches, or None.

        Newest first: the last command whenever it matches (its sensor noise, 0.2 %, is far
        inside the tolerance), an earlier one only when the last is out of reach.
        """
        tolerance = 0.01 * self.config.input_mismatch_pct
        for command in reversed(self._recent_commands):
            if abs(u_meas - command) <= tolerance * command:
                return command
        return None

    def _fallback(self, t_s: float, status: str, detail: str,
                  solve_s: float = 0.0) -> MPCResult:
        """Hold the last safe command; release the plant after ``release_after_s``."""
        if self.fallback_since_s is None:
            self.fallback_since_s = t_s
        self.counts[status] += 1
        if t_s - self.fallback_since_s >= self.config.release_after_s:
            self.counts['released'] += 1
            return MPCResult(None, status, f'{detail}; released to the plant governor',
                             solve_time_s=solve_s)
        return MPCResult(self.u_safe, status, f'{detail}; holding {self.u_safe:.5f} kg/s',
                         solve_time_s=solve_s)
