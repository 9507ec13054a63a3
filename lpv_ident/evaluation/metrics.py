"""
Error measures of the paper's Section 5: relative errors in percent and their statistics.

Relative error of one output (Eq. 15 form, applied to predictions as in Table 1):
``e = (predicted - true) / true * 100``. Table 1's "average error", "maximum error" and
"standard deviation" are taken here over the magnitude |e| of every evaluated sample: the mean
of |e|, the largest |e| and the (population, ddof=0) standard deviation of |e|.
"""

from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

from lpv_ident.utils.validation import as_array, InputError
import numpy as np

ERROR_TYPES = ('average', 'maximum', 'std')


def relative_errors_pct(predicted, true) -> np.ndarray:
    """Return (predicted - true) / true * 100 element-wise; both arrays of the same shape."""
    true = as_array('true values', true)
    predicted = as_array('predicted values', predicted, true.shape)
    if np.any(true == 0.0):
        raise InputError('true values must be non-zero for a relative error')
    return (predicted - true) / true * 100.0


@dataclass(frozen=True)
class ErrorStats:
    """Mean, maximum and standard deviation of |relative error| (percent) per output."""

    names: Tuple[str, ...]
    average: np.ndarray
    maximum: np.ndarray
    std: np.ndarray
    n_samples: int
    t_max: Optional[np.ndarray] = None   # time of each output's maximum, when times are given

    def get(self, error_type: str) -> Dict[str, float]:
        """Return {output name: value} for 'average', 'maximum' or 'std'."""
        if error_type not in ERROR_TYPES:
            raise InputError(f'error_type must be one of {ERROR_TYPES}, got {error_type!r}')
        return dict(zip(self.names, getattr(self, error_type).tolist()))


def error_stats(predicted, true, names: Sequence[str], times=None) -> ErrorStats:
    """
    Return the Table 1 statistics of predicted vs true rows (N, n_outputs).

    With ``times`` (N,), the time of each output's largest error is kept in ``t_max``.
    """
    names = tuple(names)
    true = as_array('true values', true, (None, len(names)))
    if true.shape[0] == 0:
        raise InputError('error statistics need at least one sample')
    magnitude = np.abs(relative_errors_pct(predicted, true))
    t_max = None
    if times is not None:
        t_max = as_array('times', times, (true.shape[0],))[np.argmax(magnitude, axis=0)]
    return ErrorStats(names, magnitude.mean(axis=0), magnitude.max(axis=0),
                      magnitude.std(axis=0), int(true.shape[0]), t_max)
