"""
Recursive least squares with exponential forgetting on one local affine model (a baseline).

The model has no scheduling: one set of matrices for the whole run, tracked by forgetting,

    x(k+1) = A x(k) + B u(k) + f,        y(k) = C x(k) + D u(k) + g,

which is what a control engineer would try first. Data timing follows the MLOS-ELM's
Remark 3: at sample k the pair (x(k-1), u(k-1)) is regressed onto the target
[x(k), y(k-1)], so both equations share the regressor phi = [x, u, 1] and one covariance P.
Regressor and target are centred and scaled (given ``center``/``scale``), so that P stays well
conditioned for signals of very different magnitude (ng ~ 100 %, Wf ~ 0.1 kg/s).

Update (textbook RLS with forgetting factor lam, e.g. Ljung, System Identification, 1999)::

    e = t - Theta^T phi                     (a-priori error)
    K = P phi / (lam + phi^T P phi)
    Theta <- Theta + K e^T
    P <- (P - K (P phi)^T) / lam, then P <- (P + P^T) / 2

The symmetrisation keeps P symmetric against round-off, which otherwise grows an
antisymmetric part that makes P indefinite over long runs; and because forgetting inflates P
in directions the data do not excite (steady state), trace(P) is capped at ``p_trace_max``
(covariance anti-windup) by scaling P down.

Predictions are a-priori: the model available at k (trained on data up to k) is run forward
from x(k) with the given inputs u(k..k+p), as in the paper's Eq. 19-20.
"""

from dataclasses import dataclass
from typing import NamedTuple, Optional, Sequence

from lpv_ident.identification.lpv_model import PhysicalLPVModel
from lpv_ident.identification.prediction import Forecast
from lpv_ident.utils.validation import as_array, as_scalar, InputError
import numpy as np


def predict_affine(model: PhysicalLPVModel, x0, u_future, p: int, k: int = 0) -> Forecast:
    """
    Run ``model`` forward p steps from x(k) = x0 with inputs u(k)..u(k+p) as rows (Eq. 19-20).

    x(k+j+1) = A x(k+j) + B u(k+j) + f and y(k+j) = C x(k+j) + D u(k+j) + g; y = [x, outputs].
    """
    nx, nu = model.B.shape
    steps = int(as_scalar('p', p, low=0))
    x = as_array('x0', x0, nx)
    u_rows = as_array('u_future', u_future, (steps + 1, nu))
    xs = np.empty((steps + 1, nx))
    xs[0] = x
    for j in range(steps):
        xs[j + 1] = model.A @ xs[j] + model.B @ u_rows[j] + model.f
    ys = xs @ model.C.T + u_rows @ model.D.T + model.g
    return Forecast(k=int(k), x=xs, y=ys, u=u_rows)


@dataclass(frozen=True)
class RLSConfig:
    """
    Settings of the RLS baseline.

    forgetting: lam in (0, 1]; p0: initial P = p0 I (normalised units); p_trace_max: cap on
    trace(P) against covariance wind-up under forgetting.
    """

    forgetting: float = 0.995
    p0: float = 1.0e4
    p_trace_max: float = 1.0e6

    def __post_init__(self):
        """Check the ranges."""
        as_scalar('forgetting', self.forgetting, low=0.0, high=1.0, low_inclusive=False)
        as_scalar('p0', self.p0, low=0.0, low_inclusive=False)
        as_scalar('p_trace_max', self.p_trace_max, low=0.0, low_inclusive=False)


class RLSStep(NamedTuple):
    """What one call of :meth:`RLSIdentifier.step` did."""

    k: int
    updated: bool
    y_prior: Optional[np.ndarray]    # a-priori estimate of [x(k), y(k-1)], physical
    target: Optional[np.ndarray]     # [x(k), y(k-1)], physical


class RLSIdentifier:
    """
    Online RLS identification of one affine model (see the module docstring).

    Attributes after each step: ``Theta`` (n_phi, n_t) in normalised units, ``P`` (n_phi,
    n_phi), their a-priori copies ``Theta_prior``/``P_prior``, ``n_updates``.
    """

    def __init__(self, nx: int, nu: int, n_outputs: int, config: RLSConfig = RLSConfig(),
                 x_center: Optional[Sequence[float]] = None,
                 x_scale: Optional[Sequence[float]] = None,
                 u_center: Optional[Sequence[float]] = None,
                 u_scale: Optional[Sequence[float]] = None,
                 y_center: Optional[Sequence[float]] = None,
                 y_scale: Optional[Sequence[float]] = None):
        """Create an identifier; centres default to 0 and scales to 1 (physical units)."""
        for name, value in (('nx', nx), ('nu', nu)):
            as_scalar(name, value, low=1)
        as_scalar('n_outputs', n_outputs, low=0)
        self.nx, self.nu, self.n_outputs = int(nx), int(nu), int(n_outputs)
        self.config = config
        self.x_center = self._vector('x_center', x_center, self.nx, 0.0)
        self.x_scale = self._scale('x_scale', x_scale, self.nx)
        self.u_center = self._vector('u_center', u_center, self.nu, 0.0)
        self.u_scale = self._scale('u_scale', u_scale, self.nu)
        self.y_center = self._vector('y_center', y_center, self.n_outputs, 0.0)
        self.y_scale = self._scale('y_scale', y_scale, self.n_outputs)
        n_phi = self.nx + self.nu + 1
        n_t = self.nx + self.n_outputs
        self.Theta = np.zeros((n_phi, n_t))
        self.P = config.p0 * np.eye(n_phi)
        self.Theta_prior = self.Theta.copy()
        self.P_prior = self.P.copy()
        self.n_updates = 0
        self.last_k = 0
        self._last = None     # (phi(k-1) normalised) kept for the next step

    @staticmethod
    def _vector(name, value, size, default):
        if value is None:
            return np.full(size, default)
        return as_array(name, value, size)

    @classmethod
    def _scale(cls, name, value, size):
        scale = cls._vector(name, value, size, 1.0)
        if np.any(scale <= 0.0):
            raise InputError(f'{name} must be > 0, got {scale.tolist()!r}')
        return scale

    def _phi(self, x, u):
        """Normalised regressor [x, u, 1]."""
        return np.concatenate(((x - self.x_center) / self.x_scale,
                               (u - self.u_center) / self.u_scale, [1.0]))

    def _target_scale(self):
        return (np.concatenate((self.x_center, self.y_center)),
                np.concatenate((self.x_scale, self.y_scale)))

    def step(self, k: int, x, u, y) -> RLSStep:
        """Take sample k (x(k), u(k), y(k), physical) and update on [x(k), y(k-1)]."""
        x = as_array('x', x, self.nx)
        u = as_array('u', u, self.nu)
        y = as_array('y', y, self.n_outputs)
        self.Theta_prior = self.Theta.copy()
        self.P_prior = self.P.copy()
        result = RLSStep(int(k), False, None, None)
        self.last_k = int(k)
        if self._last is not None:
            phi, y_last = self._last
            center, scale = self._target_scale()
            target = np.concatenate((x, y_last))
            t_norm = (target - center) / scale
            # e = t - Theta^T phi (a priori)
            estimate = self.Theta.T @ phi
            error = t_norm - estimate
            p_phi = self.P @ phi
            # K = P phi / (lam + phi^T P phi)
            gain = p_phi / (self.config.forgetting + phi @ p_phi)
            self.Theta = self.Theta + np.outer(gain, error)
            # P <- (P - K (P phi)^T) / lam, symmetrised against round-off
            p_new = (self.P - np.outer(gain, p_phi)) / self.config.forgetting
            p_new = 0.5 * (p_new + p_new.T)
            trace = np.trace(p_new)
            if trace > self.config.p_trace_max:
                # anti-windup: forgetting inflates P along unexcited directions
                p_new *= self.config.p_trace_max / trace
            self.P = p_new
            self.n_updates += 1
            result = RLSStep(int(k), True, estimate * scale + center, target)
        self._last = (self._phi(x, u), y)
        return result

    @property
    def fitted(self) -> bool:
        """Tell whether at least one update has been made."""
        return self.n_updates > 0

    @property
    def model(self) -> PhysicalLPVModel:
        """Return the current model in physical units; raise before the first update."""
        if not self.fitted:
            raise InputError('RLS model is not fitted yet: call step() with two samples first')
        nx, nu = self.nx, self.nu
        center, scale = self._target_scale()
        # t = S_t (Theta^T [S_x^-1 (x - c_x); S_u^-1 (u - c_u); 1]) + c_t
        theta_t = self.Theta.T * scale[:, None]
        a_full = theta_t[:, :nx] / self.x_scale
        b_full = theta_t[:, nx:nx + nu] / self.u_scale
        offset = theta_t[:, -1] + center - a_full @ self.x_center - b_full @ self.u_center
        c_mat = np.vstack((np.eye(nx), a_full[nx:]))
        d_mat = np.vstack((np.zeros((nx, nu)), b_full[nx:]))
        g_vec = np.concatenate((np.zeros(nx), offset[nx:]))
        return PhysicalLPVModel(a_full[:nx], b_full[:nx], c_mat, d_mat, offset[:nx], g_vec)

    def predict(self, x0, u_future, p: int) -> Forecast:
        """A-priori k+p forecast with the current model from x(k) (Eq. 19-20 form)."""
        return predict_affine(self.model, x0, u_future, p, self.last_k)
