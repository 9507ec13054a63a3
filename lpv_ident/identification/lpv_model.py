"""
The LPV state-space model read off MLOS-ELM at one sample (paper Eqs. 8-9).

It converts to physical units too.

Normalized form (Eq. 4/8): ``x_bar(k+1) = A x_bar(k) + B u_bar(k) + f``,
``y_bar(k) = C x_bar(k) + D u_bar(k) + g`` with y = [x, outputs] (the state rows of C, D are
the constant identity and zero rows of Eq. 8, those of g zero). The offsets f, g come from
product mode's bias group and are zero in paper mode (Eq. 4 has none). Because Eq. 5 is
affine, the same model in physical units carries offsets in either mode:
``x(k+1) = A_p x + B_p u + f_p``, ``y = C_p x + D_p u + g_p``.
"""

from dataclasses import dataclass, field
from typing import NamedTuple, Optional, Tuple

from lpv_ident.identification.normalization import Normalizer
import numpy as np


@dataclass(frozen=True)
class PhysicalLPVModel:
    """Affine state-space model in physical units: x+ = A x + B u + f, y = C x + D u + g."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    f: np.ndarray
    g: np.ndarray

    def step(self, x, u) -> Tuple[np.ndarray, np.ndarray]:
        """Return (x(k+1), y(k)) for state x(k) and input u(k)."""
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        return self.A @ x + self.B @ u + self.f, self.C @ x + self.D @ u + self.g


class ModelHealth(NamedTuple):
    """
    Whether a consumer should trust a model, and why not (product mode).

    ``valid`` is True when ``reasons`` is empty. Reasons: ``warming_up`` (fewer trained
    samples than ``warmup_samples``), ``error_high`` (the running a-priori error of an output
    above ``health_error_pct``), ``covariance`` (P not positive), ``unstable`` (spectral radius
    of A above ``max_spectral_radius``), ``sensor_fault`` (the sample, or the one before, was
    gated),
    ``low_excitation`` (the present operating point is hardly better known than the prior:
    phi' P phi above half its prior value). ``error_pct`` is the running mean |a-priori error|
    of every output in percent (time constant ``health_tau_s``), ``excitation`` that ratio.
    """

    valid: bool
    reasons: Tuple[str, ...]
    error_pct: np.ndarray
    excitation: float


@dataclass(slots=True)
class LPVModel:
    """
    Normalized matrices A, B, C, D of Eq. 9 at sample ``k`` (time ``t_s``), frozen at alpha(k).

    Treat it as read-only: the identifier builds a new one for every sample.

    ``normalizer`` holds the Eq. 5 ranges of the signals in the order states, inputs, outputs,
    which is everything a consumer needs to rebuild the physical-units model.
    """

    k: int
    t_s: float
    alpha: float
    alpha_norm: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: Tuple[str, ...]
    input_names: Tuple[str, ...]
    output_names: Tuple[str, ...]
    normalizer: Normalizer
    #: Signal that alpha is (a state or input name, Remark 2); '' when the maker did not say.
    scheduling_name: str = ''
    #: Normalized offsets (n_x and n_y entries); None means zero (paper mode).
    f: Optional[np.ndarray] = None
    g: Optional[np.ndarray] = None
    #: Trust information of product mode; None when the maker gives none (paper mode).
    health: Optional[ModelHealth] = None
    #: The same model in physical units once known (:meth:`to_physical` computes and keeps
    #: it; a decoded model message brings it along).
    physical: Optional[PhysicalLPVModel] = field(default=None, repr=False, compare=False)

    @property
    def offsets(self) -> Tuple[np.ndarray, np.ndarray]:
        """Give the normalized offsets f and g, zeros when the model has none."""
        f = self.f if self.f is not None else np.zeros(len(self.state_names))
        g = self.g if self.g is not None else np.zeros(len(self.y_names))
        return f, g

    @property
    def valid(self) -> bool:
        """Return the health flag; models without health information count as valid."""
        return self.health is None or self.health.valid

    @property
    def y_names(self) -> Tuple[str, ...]:
        """Names of the full output vector y = [x, outputs] (rows of C and D)."""
        return self.state_names + self.output_names

    def scales(self) -> Tuple[np.ndarray, ...]:
        """Return (center, half_span) of x, u and y, in that order (Eq. 5 as an affine map)."""
        return self.normalizer.split(len(self.state_names), len(self.input_names))

    def to_physical(self) -> PhysicalLPVModel:
        """
        Convert to physical units by substituting Eq. 5 into Eq. 4 (computed once, then kept).

        With x_bar = (x - c_x)/s_x etc.: A_p = S_x A S_x^-1, B_p = S_x B S_u^-1,
        f_p = S_x f + c_x - A_p c_x - B_p c_u, and likewise C_p, D_p, g_p with S_y.
        """
        if self.physical is not None:
            return self.physical
        cx, sx, cu, su, cy, sy = self.scales()
        f, g = self.offsets
        a_p = self.A * sx[:, None] / sx[None, :]
        b_p = self.B * sx[:, None] / su[None, :]
        c_p = self.C * sy[:, None] / sx[None, :]
        d_p = self.D * sy[:, None] / su[None, :]
        f_p = sx * f + cx - a_p @ cx - b_p @ cu
        g_p = sy * g + cy - c_p @ cx - d_p @ cu
        self.physical = PhysicalLPVModel(a_p, b_p, c_p, d_p, f_p, g_p)
        return self.physical
