"""
k+p prediction with the LPV model of sample k (paper Eqs. 19-20).

The model identified at k is frozen and run forward from the measured state x(k):
``x(k+j+1) = A x(k+j) + B u(k+j) + f`` and ``y(k+j) = C x(k+j) + D u(k+j) + g``, in normalized
coordinates, then de-normalized (Eq. 18). Future inputs u(k..k+p) are given, or held at u(k)
(zero-order hold) when unknown.
"""

from dataclasses import dataclass


from lpv_ident.identification.lpv_model import LPVModel
from lpv_ident.identification.mlos_elm_kernels import propagate
from lpv_ident.utils.validation import as_array, InputError
import numpy as np


@dataclass(frozen=True)
class Forecast:
    """Predicted trajectories in physical units; row j is instant k+j (row 0 is instant k)."""

    k: int
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray

    @property
    def horizon(self) -> int:
        """Return the number of steps ahead p."""
        return self.x.shape[0] - 1


def predict(model: LPVModel, x0, p: int, u_future=None, u0=None,
            output_offset=None) -> Forecast:
    """
    Eq. 20: predict x and y at k..k+p from x(k) = ``x0`` with the model of sample k.

    ``u_future`` holds u(k), ..., u(k+p) as p+1 rows (physical). When it is None, ``u0`` = u(k)
    is held over the horizon (zero-order hold). ``output_offset`` (physical, one per output)
    is added to the outputs at every step: the output disturbance of
    :class:`~lpv_ident.identification.state_observer.StateObserver`.
    """
    if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 0:
        raise InputError(f'prediction horizon p must be a non-negative integer, got {p!r}')
    nx, nu = len(model.state_names), len(model.input_names)
    x0 = as_array('x0', x0, nx)
    if u_future is None:
        if u0 is None:
            raise InputError('give either u_future (p+1 rows) or u0 for a zero-order hold')
        u_phys = np.repeat(as_array('u0', u0, nu)[None, :], p + 1, axis=0)
    else:
        u_phys = as_array('u_future', u_future, (p + 1, nu))
    cx, sx, cu, su, cy, sy = model.scales()
    # Eq. 19-20 from x_bar(k) with u_bar(k..k+p), in normalized units (compiled loop); the
    # offsets f, g of product mode's bias group are zero in paper mode.
    f, g = model.offsets
    x_bar, y_bar = propagate(model.A, model.B, model.C, model.D, f, g, (x0 - cx) / sx,
                             (u_phys - cu) / su)
    y = y_bar * sy + cy
    if output_offset is not None:
        y[:, nx:] += as_array('output_offset', output_offset, len(model.output_names))
    return Forecast(k=model.k, x=x_bar * sx + cx, y=y, u=u_phys)


def relative_error_pct(predicted, actual) -> np.ndarray:
    """Relative error in percent, (predicted - actual)/actual * 100, as in Eq. 15 and Table 1."""
    predicted = np.asarray(predicted, dtype=np.float64)
    actual = np.asarray(actual, dtype=np.float64)
    return (predicted - actual) / actual * 100.0
