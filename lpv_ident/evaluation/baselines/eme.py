"""
Equilibrium manifold expansion (EME) model, the seed paper's comparison model (refs. [35-37]).

The EME model (the seed paper's refs. [35-37]; for the two-step steady-state + dynamic
identification see also "Control-Oriented Modeling for Nonlinear MIMO Turbofan Engine Based on
Equilibrium Manifold Expansion Model", Energies 14(19):6277, 2021, doi:10.3390/en14196277)
is a nonlinear model built around the engine's equilibrium manifold: the steady states
x_e(alpha), u_e(alpha), y_e(alpha) as functions of a scheduling variable alpha, plus expansion
coefficients A(alpha), B(alpha), C(alpha), D(alpha) of the deviations from that manifold. Here,
as in the seed paper's Section 5.2, the discrete form is

    x(k+1) = x_e(a) + A(a) (x(k) - x_e(a)) + B(a) (u(k) - u_e(a)),
    y(k)   = y_e(a) + C(a) (x(k) - x_e(a)) + D(a) (u(k) - u_e(a)),    a = alpha(k) = ng(k),

built at one flight condition (1000 m) and carried to others by the similarity transformation
(corrected parameters) the paper names, which makes it a model of corrected quantities:

    ng_c = ng/sqrt(theta2), np_c = np/sqrt(theta2), Wf_c = Wf/(delta2 sqrt(theta2)),
    P3_c = P3/delta2, T44_c = T44/theta2,

with theta2 = T2/288.15 K and delta2 = P2/101.325 kPa at the engine inlet (TM-100991 Eqs. 5 and
8, pdf p.22). The corrected sampling time is taken equal to the physical one (no time scaling).

Fitting (pure numpy):
- the manifold is a natural cubic spline through the corrected trim points (so the model
  reproduces every trim exactly), extrapolated linearly beyond the trimmed range;
- each coefficient is a polynomial in the normalised scheduling variable, fitted by linear least
  squares on corrected dynamic data; the deviation of the scheduling state itself from the
  manifold is zero by construction (x_e1(a) = a), so its column of A and C carries no
  information and is not fitted (set to 0).
Predictions re-schedule alpha with the model's own predicted ng at every step (the EME is a
nonlinear model), with theta2, delta2 of sample k held over the horizon.
"""

from dataclasses import dataclass
from typing import NamedTuple, Sequence, Tuple

from lpv_ident.identification.prediction import Forecast
from lpv_ident.utils.validation import as_array, as_scalar, InputError
import numpy as np

# corrected = value / (theta2**a * delta2**b): name -> (a, b), the similarity relations above.
CORRECTION_EXPONENTS = {
    'ng_pct': (0.5, 0.0),
    'np_pct': (0.5, 0.0),
    'wf_kgps': (0.5, 1.0),
    'p3_kpa': (0.0, 1.0),
    't44_k': (1.0, 0.0),
}


class Similarity:
    """Corrected-parameter transformation of a fixed list of signals (see module docstring)."""

    def __init__(self, names: Sequence[str]):
        """Look up the theta2/delta2 exponents of each name."""
        unknown = [name for name in names if name not in CORRECTION_EXPONENTS]
        if unknown:
            raise InputError(f'no similarity relation for {unknown}; known: '
                             f'{sorted(CORRECTION_EXPONENTS)}')
        self.names = tuple(names)
        self.theta_exp = np.array([CORRECTION_EXPONENTS[n][0] for n in names])
        self.delta_exp = np.array([CORRECTION_EXPONENTS[n][1] for n in names])

    def factor(self, theta2, delta2) -> np.ndarray:
        """Return theta2^a delta2^b, shape (..., n) for scalar or per-sample (N,) ratios."""
        theta2 = np.asarray(theta2, dtype=np.float64)[..., None]
        delta2 = np.asarray(delta2, dtype=np.float64)[..., None]
        if np.any(theta2 <= 0.0) or np.any(delta2 <= 0.0):
            raise InputError('theta2 and delta2 must be > 0')
        return theta2 ** self.theta_exp * delta2 ** self.delta_exp

    def correct(self, values, theta2, delta2) -> np.ndarray:
        """Physical -> corrected."""
        return np.asarray(values, dtype=np.float64) / self.factor(theta2, delta2)

    def uncorrect(self, values, theta2, delta2) -> np.ndarray:
        """Corrected -> physical."""
        return np.asarray(values, dtype=np.float64) * self.factor(theta2, delta2)


class NaturalCubicSpline:
    """Vector-valued natural cubic spline through (x_i, y_i), linear beyond the end knots."""

    def __init__(self, x, y):
        """Solve for the knot second derivatives (natural ends: zero curvature)."""
        x = as_array('spline knots', x, (None,))
        y = as_array('spline values', y, (x.size, None))
        if x.size < 2 or np.any(np.diff(x) <= 0.0):
            raise InputError('spline knots must be at least 2 strictly increasing values, '
                             f'got {x.tolist()!r}')
        n = x.size
        h = np.diff(x)
        second = np.zeros_like(y)
        if n > 2:
            # h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (slope_i - slope_{i-1})
            system = np.zeros((n - 2, n - 2))
            idx = np.arange(n - 2)
            system[idx, idx] = 2.0 * (h[:-1] + h[1:])
            system[idx[1:], idx[:-1]] = h[1:-1]
            system[idx[:-1], idx[1:]] = h[1:-1]
            slopes = np.diff(y, axis=0) / h[:, None]
            second[1:-1] = np.linalg.solve(system, 6.0 * np.diff(slopes, axis=0))
        self.x, self.y, self.h, self.second = x, y, h, second
        # end slopes for the linear extrapolation
        self.slope_lo = (y[1] - y[0]) / h[0] - h[0] * (2.0 * second[0] + second[1]) / 6.0
        self.slope_hi = (y[-1] - y[-2]) / h[-1] + h[-1] * (second[-2] + 2.0 * second[-1]) / 6.0

    def __call__(self, xq) -> np.ndarray:
        """Evaluate at scalar or (N,) points; returns (m,) or (N, m)."""
        xq_arr = np.asarray(xq, dtype=np.float64)
        flat = np.atleast_1d(xq_arr)
        i = np.clip(np.searchsorted(self.x, flat) - 1, 0, self.x.size - 2)
        h = self.h[i][:, None]
        t_lo = (self.x[i + 1][:, None] - flat[:, None])
        t_hi = (flat[:, None] - self.x[i][:, None])
        m_lo, m_hi = self.second[i], self.second[i + 1]
        out = (m_lo * t_lo ** 3 + m_hi * t_hi ** 3) / (6.0 * h) \
            + (self.y[i] / h - m_lo * h / 6.0) * t_lo + (self.y[i + 1] / h - m_hi * h / 6.0) * t_hi
        below = flat < self.x[0]
        above = flat > self.x[-1]
        out[below] = self.y[0] + (flat[below] - self.x[0])[:, None] * self.slope_lo
        out[above] = self.y[-1] + (flat[above] - self.x[-1])[:, None] * self.slope_hi
        return out[0] if xq_arr.ndim == 0 else out


class EMEForecast(NamedTuple):
    """Forecasts of N start samples: x (N, p+1, nx), y (N, p+1, nx + n_outputs), physical."""

    x: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class EMEData:
    """Signals of one data set in physical units, with the inlet ratios of every row."""

    x: np.ndarray          # (N, nx), scheduling state first (ng)
    u: np.ndarray          # (N, nu)
    y: np.ndarray          # (N, n_outputs) outputs beyond the states (P3, T44)
    theta2: np.ndarray     # (N,)
    delta2: np.ndarray     # (N,)

    def __post_init__(self):
        """Check that every array has N rows."""
        n = np.asarray(self.x).shape[0]
        for name in ('x', 'u', 'y'):
            as_array(f'EMEData.{name}', getattr(self, name), (n, None))
        for name in ('theta2', 'delta2'):
            as_array(f'EMEData.{name}', getattr(self, name), (n,))


class EMEModel:
    """
    EME model in corrected quantities (see module docstring); use :func:`fit_eme` to build it.

    ``manifold(alpha_c)`` returns [x_e, u_e, y_e] (corrected); ``A_coef`` (q+1, nx, nx) etc.
    are the polynomial coefficients of A(a) = sum_i A_coef[i] a_n^i, a_n normalised alpha.
    """

    def __init__(self, state_names, input_names, output_names, manifold: NaturalCubicSpline,
                 alpha_center: float, alpha_half_span: float, a_coef, b_coef, c_coef, d_coef):
        """Store the fitted parts; no fitting here."""
        self.state_names = tuple(state_names)
        self.input_names = tuple(input_names)
        self.output_names = tuple(output_names)
        self.nx, self.nu = len(self.state_names), len(self.input_names)
        self.n_outputs = len(self.output_names)
        self.x_sim = Similarity(self.state_names)
        self.u_sim = Similarity(self.input_names)
        self.y_sim = Similarity(self.output_names)
        self.manifold = manifold
        self.alpha_center = float(alpha_center)
        self.alpha_half_span = float(alpha_half_span)
        self.A_coef, self.B_coef = np.asarray(a_coef), np.asarray(b_coef)
        self.C_coef, self.D_coef = np.asarray(c_coef), np.asarray(d_coef)

    def powers(self, alpha_c) -> np.ndarray:
        """Return the powers a_n^i, i = 0..q, of the normalised scheduling value(s)."""
        a_n = (np.asarray(alpha_c, dtype=np.float64) - self.alpha_center) / self.alpha_half_span
        return a_n[..., None] ** np.arange(self.A_coef.shape[0])

    def equilibrium(self, alpha_c) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return corrected (x_e, u_e, y_e) at a corrected scheduling value (x_e[0] = alpha)."""
        values = self.manifold(alpha_c)
        nx, nu = self.nx, self.nu
        alpha = np.asarray(alpha_c, dtype=np.float64)[..., None]
        x_e = np.concatenate((alpha, values[..., :nx - 1]), axis=-1)
        return x_e, values[..., nx - 1:nx - 1 + nu], values[..., nx - 1 + nu:]

    def coefficients(self, alpha_c) -> Tuple[np.ndarray, ...]:
        """Return A(a), B(a), C(a), D(a) (corrected units) at one or N scheduling values."""
        powers = self.powers(alpha_c)
        return tuple(np.tensordot(powers, coef, axes=(-1, 0))
                     for coef in (self.A_coef, self.B_coef, self.C_coef, self.D_coef))

    def step_corrected(self, x_c, u_c):
        """One EME step in corrected units: return (x_c(k+1), y_out_c(k)); rows may be (N, .)."""
        x_c = np.asarray(x_c, dtype=np.float64)
        u_c = np.asarray(u_c, dtype=np.float64)
        x_e, u_e, y_e = self.equilibrium(x_c[..., 0])
        a_mat, b_mat, c_mat, d_mat = self.coefficients(x_c[..., 0])
        dx = (x_c - x_e)[..., None]
        du = (u_c - u_e)[..., None]
        x_next = x_e + (a_mat @ dx + b_mat @ du)[..., 0]
        y_out = y_e + (c_mat @ dx + d_mat @ du)[..., 0]
        return x_next, y_out

    def predict(self, x0, u_future, p: int, theta2: float, delta2: float,
                k: int = 0) -> Forecast:
        """
        Run the EME p steps from x(k) = x0 with inputs u(k..k+p) (rows), physical units.

        The scheduling variable follows the predicted ng; theta2, delta2 are held at k.
        Returned y = [x, outputs] rows k..k+p, as the LPV forecast.
        """
        steps = int(as_scalar('p', p, low=0))
        x0 = as_array('x0', x0, self.nx)
        u_rows = as_array('u_future', u_future, (steps + 1, self.nu))
        theta2 = as_scalar('theta2', theta2, low=0.0, low_inclusive=False)
        delta2 = as_scalar('delta2', delta2, low=0.0, low_inclusive=False)
        x_c = np.empty((steps + 1, self.nx))
        y_c = np.empty((steps + 1, self.n_outputs))
        x_c[0] = self.x_sim.correct(x0, theta2, delta2)
        u_c = self.u_sim.correct(u_rows, theta2, delta2)
        for j in range(steps + 1):
            x_next, y_c[j] = self.step_corrected(x_c[j], u_c[j])
            if j < steps:
                x_c[j + 1] = x_next
        x_phys = self.x_sim.uncorrect(x_c, theta2, delta2)
        y_phys = self.y_sim.uncorrect(y_c, theta2, delta2)
        return Forecast(k=int(k), x=x_phys, y=np.concatenate((x_phys, y_phys), axis=1), u=u_rows)

    def predict_many(self, x0, u_future, theta2, delta2) -> EMEForecast:
        """
        Vectorised :meth:`predict` for N start samples at once.

        x0 (N, nx), u_future (N, p+1, nu), theta2 and delta2 (N,); returns x (N, p+1, nx) and
        y (N, p+1, nx + n_outputs). Same result as N calls of :meth:`predict`.
        """
        x0 = as_array('x0', x0, (None, self.nx))
        n = x0.shape[0]
        u_rows = as_array('u_future', u_future, (n, None, self.nu))
        theta2 = as_array('theta2', theta2, (n,))
        delta2 = as_array('delta2', delta2, (n,))
        steps = u_rows.shape[1] - 1
        factor_x = self.x_sim.factor(theta2, delta2)[:, None, :]
        factor_u = self.u_sim.factor(theta2, delta2)[:, None, :]
        factor_y = self.y_sim.factor(theta2, delta2)[:, None, :]
        u_c = u_rows / factor_u
        x_c = np.empty((n, steps + 1, self.nx))
        y_c = np.empty((n, steps + 1, self.n_outputs))
        x_c[:, 0] = x0 / factor_x[:, 0]
        for j in range(steps + 1):
            x_next, y_c[:, j] = self.step_corrected(x_c[:, j], u_c[:, j])
            if j < steps:
                x_c[:, j + 1] = x_next
        x_phys = x_c * factor_x
        return EMEForecast(x_phys, np.concatenate((x_phys, y_c * factor_y), axis=2))


def _regression(model: EMEModel, data: EMEData, x_sim: Similarity, u_sim: Similarity,
                y_sim: Similarity) -> dict:
    """
    Build the least-squares rows of one corrected time series.

    x(k+1) - x_e(a(k)) = A dx + B du and y(k) - y_e(a(k)) = C dx + D du, with the deviations
    dx (the scheduling state's own deviation, always 0, left out) and du from the manifold,
    and each coefficient a polynomial in the normalised a: regressor = powers(a) (x) [dx, du].
    """
    dx_c = x_sim.correct(data.x, data.theta2, data.delta2)
    du_c = u_sim.correct(data.u, data.theta2, data.delta2)
    dy_c = y_sim.correct(data.y, data.theta2, data.delta2)
    x_e, u_e, y_e = model.equilibrium(dx_c[:, 0])
    deviations = np.hstack((dx_c[:, 1:] - x_e[:, 1:], du_c - u_e))
    powers = model.powers(dx_c[:, 0])
    regressor = (powers[:, :, None] * deviations[:, None, :]).reshape(len(dx_c), -1)
    return {'state': (dx_c[1:] - x_e[:-1], regressor[:-1]), 'output': (dy_c - y_e, regressor)}


def fit_eme(trims: EMEData, dynamic, state_names=('ng_pct', 'np_pct'),
            input_names=('wf_kgps',), output_names=('p3_kpa', 't44_k'),
            coef_degree: int = 2) -> EMEModel:
    """
    Fit an EME model: manifold from the trims, coefficients from the dynamic data.

    Both data sets are corrected with their own theta2, delta2 first. ``dynamic`` is one
    :class:`EMEData` time series sampled at the model's sampling time (row k+1 follows row k)
    or a sequence of such series (separate runs; no transition is formed across them).
    """
    degree = int(as_scalar('coef_degree', coef_degree, low=0, high=5))
    nx, nu, ny = len(state_names), len(input_names), len(output_names)
    x_sim, u_sim, y_sim = Similarity(state_names), Similarity(input_names), \
        Similarity(output_names)
    segments = [dynamic] if isinstance(dynamic, EMEData) else list(dynamic)
    for label, data in [('trims', trims)] + [('dynamic', seg) for seg in segments]:
        if data.x.shape[1] != nx or data.u.shape[1] != nu or data.y.shape[1] != ny:
            raise InputError(f'{label} data must have {nx} states, {nu} inputs, {ny} outputs, '
                             f'got {data.x.shape[1]}, {data.u.shape[1]}, {data.y.shape[1]}')
    # equilibrium manifold through the corrected trims, sorted by the scheduling variable
    tx = x_sim.correct(trims.x, trims.theta2, trims.delta2)
    tu = u_sim.correct(trims.u, trims.theta2, trims.delta2)
    ty = y_sim.correct(trims.y, trims.theta2, trims.delta2)
    order = np.argsort(tx[:, 0])
    manifold = NaturalCubicSpline(tx[order, 0], np.hstack((tx[order, 1:], tu[order],
                                                          ty[order])))
    a_lo, a_hi = tx[order[0], 0], tx[order[-1], 0]
    model = EMEModel(state_names, input_names, output_names, manifold, 0.5 * (a_lo + a_hi),
                     max(0.5 * (a_hi - a_lo), 1e-9), np.zeros((degree + 1, nx, nx)),
                     np.zeros((degree + 1, nx, nu)), np.zeros((degree + 1, ny, nx)),
                     np.zeros((degree + 1, ny, nu)))
    # expansion coefficients from the corrected dynamic data (one or several time series)
    if not segments or min(seg.x.shape[0] for seg in segments) < 3:
        raise InputError('dynamic data must be one or more time series of at least 3 samples')
    blocks = [_regression(model, seg, x_sim, u_sim, y_sim) for seg in segments]
    n_dev = nx - 1 + nu
    for key in ('state', 'output'):
        target = np.vstack([block[key][0] for block in blocks])
        reg = np.vstack([block[key][1] for block in blocks])
        col_scale = np.maximum(np.abs(reg).max(axis=0), 1e-12)
        theta, *_ = np.linalg.lstsq(reg / col_scale, target, rcond=None)
        theta = (theta / col_scale[:, None]).reshape(degree + 1, n_dev, -1)
        coef_x = np.zeros((degree + 1, target.shape[1], nx))
        coef_x[:, :, 1:] = np.transpose(theta[:, :nx - 1], (0, 2, 1))
        coef_u = np.transpose(theta[:, nx - 1:], (0, 2, 1))
        if key == 'state':
            model.A_coef, model.B_coef = coef_x, coef_u
        else:
            model.C_coef, model.D_coef = coef_x, coef_u
    return model
