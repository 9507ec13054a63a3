"""
Seeded measurement noise for the simulator outputs.

Distribution: each measured value is the true value times (1 + m u) with u drawn independently
per channel and sample from the UNIFORM distribution on [-1, 1], m = ``magnitude`` (default
0.002, i.e. 0.2 %). So the relative error is bounded by +-m, has zero mean and standard
deviation m / sqrt(3) (0.115 % by default).

Why uniform: the paper adds "Random noises (magnitude 0.2%)" to the CLM data (Section 4.2) and
reports that the noisy-case errors "fluctuated around the magnitude of 0.2%", i.e. the magnitude
is a bound on the relative error, which a uniform law on +-magnitude meets exactly; a Gaussian
would need an arbitrary sigma-to-magnitude convention and has unbounded tails.

Draws come from ``numpy.random.default_rng(seed)`` in blocks; the stream is consumed in order,
so the same seed gives bit-identical noise whatever the block size.
"""

from typing import Sequence, Tuple

from lpv_ident.utils.validation import as_scalar
import numpy as np


class MeasurementNoise:
    """Multiplicative uniform noise on ``n_channels`` signals, seeded and reproducible."""

    def __init__(self, magnitude: float = 0.002, seed: int = 0, n_channels: int = 5,
                 block: int = 4096):
        """Store the bound ``magnitude`` (relative, in [0, 0.1]) and seed the generator."""
        self.magnitude = as_scalar('noise_magnitude', magnitude, 0.0, 0.1)
        self.seed = int(as_scalar('seed', seed, 0, 2 ** 63 - 1))
        self.n_channels = int(as_scalar('n_channels', n_channels, 1, 64))
        self.block = int(as_scalar('block', block, 1, 1 << 20))
        self.rng = np.random.default_rng(self.seed)
        self._buffer: list = []
        self._next = 0

    def factors(self) -> Tuple[float, ...]:
        """Return the next row of factors 1 + m u, u ~ U[-1, 1], one per channel."""
        if self._next >= len(self._buffer):
            draws = self.rng.uniform(-1.0, 1.0, size=(self.block, self.n_channels))
            self._buffer = (1.0 + self.magnitude * draws).tolist()
            self._next = 0
        row = self._buffer[self._next]
        self._next += 1
        return tuple(row)

    def apply(self, values: Sequence[float]) -> Tuple[float, ...]:
        """Return ``values`` with one row of noise applied (len must equal n_channels)."""
        return tuple(v * f for v, f in zip(values, self.factors()))
