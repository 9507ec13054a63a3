"""
Min-max normalization of every signal to [-1, 1] (paper Eq. 5) and its inverse (Eq. 18).

Online, the data's own minimum and maximum are not known in advance, so the ranges are fixed
in configuration (``d_min``, ``d_max`` per signal). :meth:`Normalizer.from_data` derives them
from a recorded window instead, which is what the paper's numbers rest on.

Choosing ranges: MLOS-ELM has no bias term (Eq. 7 is linear in the normalized states and
inputs), so a signal whose operating point normalizes to near zero while an output does not
cannot be explained. Ranges that just cover the expected excursion of each signal (its min and
max over a representative manoeuvre, plus a small pad) put the regressors away from a
degenerate all-zero point and give the best accuracy.
"""

from typing import Optional, Sequence

from lpv_ident.utils.validation import as_array, InputError
import numpy as np


class Normalizer:
    """
    Affine map of named signals between physical units and the normalized [-1, 1] scale.

    ``center = (d_max + d_min)/2`` and ``half_span = (d_max - d_min)/2``, so Eq. 5 reads
    ``d_bar = (d - center)/half_span`` and Eq. 18 ``d = d_bar*half_span + center``.
    """

    def __init__(self, names: Sequence[str], d_min, d_max):
        self.names = tuple(str(name) for name in names)
        n = len(self.names)
        if n == 0 or len(set(self.names)) != n:
            raise InputError(f'signal names must be non-empty and unique, got {self.names}')
        self.d_min = as_array('d_min', d_min, n).copy()
        self.d_max = as_array('d_max', d_max, n).copy()
        bad = [name for name, lo, hi in zip(self.names, self.d_min, self.d_max) if not hi > lo]
        if bad:
            raise InputError(f'normalization range must have d_max > d_min for {bad}')
        self.center = 0.5 * (self.d_max + self.d_min)
        self.half_span = 0.5 * (self.d_max - self.d_min)
        for values in (self.d_min, self.d_max, self.center, self.half_span):
            values.flags.writeable = False   # shared by models and the split cache below
        self._splits = {}

    def split(self, n_x: int, n_u: int):
        """
        Return (center, half_span) of x, u and y = [x, outputs] (Eq. 5 as an affine map).

        The signals are ordered states (``n_x``), inputs (``n_u``), outputs; the arrays are
        computed once per ``(n_x, n_u)`` and are read-only.
        """
        key = (n_x, n_u)
        out = self._splits.get(key)
        if out is None:
            c, s = self.center, self.half_span
            cy = np.concatenate([c[:n_x], c[n_x + n_u:]])
            sy = np.concatenate([s[:n_x], s[n_x + n_u:]])
            cy.flags.writeable = sy.flags.writeable = False
            out = (c[:n_x], s[:n_x], c[n_x:n_x + n_u], s[n_x:n_x + n_u], cy, sy)
            self._splits[key] = out
        return out

    @classmethod
    def from_data(cls, names: Sequence[str], data, pad_fraction: float = 0.0) -> 'Normalizer':
        """
        Take each signal's range from a window of recorded data (rows = samples).

        The range is widened by ``pad_fraction`` of its span on both sides; a signal that is
        constant over the window gets a span of 1e-6 of its magnitude (or 1e-6) instead of zero.
        """
        rows = as_array('data', data, (None, len(names)))
        if rows.shape[0] < 1:
            raise InputError('data must hold at least one sample to derive ranges')
        lo, hi = rows.min(axis=0), rows.max(axis=0)
        span = hi - lo
        flat = span <= 0.0
        span[flat] = 1e-6 * np.maximum(np.abs(hi[flat]), 1.0)
        pad = pad_fraction * span
        return cls(names, lo - pad - 0.5 * flat * span, hi + pad + 0.5 * flat * span)

    def subset(self, names: Sequence[str]) -> 'Normalizer':
        """Return a normalizer for ``names`` only, in that order."""
        index = [self.index(name) for name in names]
        return Normalizer(names, self.d_min[index], self.d_max[index])

    def index(self, name: str) -> int:
        """Position of ``name`` among the signals."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f'unknown signal {name!r}; known: {list(self.names)}') from None

    def normalize(self, values, index: Optional[Sequence[int]] = None) -> np.ndarray:
        """Eq. 5: d_bar = (2 d - d_max - d_min)/(d_max - d_min), elementwise (last axis)."""
        if index is None:
            return (np.asarray(values, dtype=np.float64) - self.center) / self.half_span
        return (np.asarray(values, dtype=np.float64) - self.center[index]) / self.half_span[index]

    def denormalize(self, values, index: Optional[Sequence[int]] = None) -> np.ndarray:
        """Eq. 18: d = (d_bar (d_max - d_min) + d_max + d_min)/2, elementwise (last axis)."""
        if index is None:
            return np.asarray(values, dtype=np.float64) * self.half_span + self.center
        return np.asarray(values, dtype=np.float64) * self.half_span[index] + self.center[index]

    def out_of_range(self, values, margin: float) -> list:
        """
        Names of the signals lying outside [d_min, d_max] by more than ``margin`` of the span.

        In normalized terms: ``|d_bar| > 1 + 2*margin``.
        """
        excess = np.abs(self.normalize(values)) > 1.0 + 2.0 * margin
        return [name for name, flag in zip(self.names, excess) if flag]

    def as_dict(self) -> dict:
        """Plain-data form (names, d_min, d_max) for configuration files and messages."""
        return {'names': list(self.names), 'd_min': self.d_min.tolist(),
                'd_max': self.d_max.tolist()}
