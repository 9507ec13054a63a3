"""
MLOS-ELM: online sequential extreme learning machine with a multiplying layer (paper Sec. 3-4).

One hidden layer of sigmoid nodes driven by the normalized scheduling parameter alpha
(Eq. 10), a multiplying layer that multiplies each hidden node by the normalized state or input
of its group (Eq. 11), and linear output weights beta (Eq. 12) trained by ridge-initialized
recursive least squares (Eqs. 14, 17) with an error-triggered update (Eqs. 15-16). The output
weights give the LPV matrices A, B, C, D at any alpha (Eq. 9).

Timing follows Remark 3: the sample of instant k brings x(k), u(k), y(k); the network is
trained on the pair (alpha(k-1), x(k-1), u(k-1)) -> t = [x(k), y(k-1)] and the model of
sample k is then read off at alpha(k) with the updated beta.

Threshold interpretation: Eq. 15 is evaluated on physical (Eq. 18 de-normalized) values and
``delta_pct`` is in percent, so the paper's delta = 0.005 means 0.005 % relative error.

Two backends compute the same equations: the numpy methods of this class (the readable
reference) and the compiled kernel
:func:`lpv_ident.identification.mlos_elm_kernels.sample_step` (default).
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Tuple, Union

from lpv_ident.identification import mlos_elm_kernels as kernels
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.lpv_model import LPVModel
from lpv_ident.utils.state_archive import read_state, StateError, write_state
from lpv_ident.utils.validation import as_array
import numpy as np

REJECT_REASONS = ('wrong_size', 'non_finite', 'out_of_range', 'duplicate', 'out_of_order')
#: Version of the state file (2: checksummed, written atomically, validated on load).
STATE_FORMAT_VERSION = 2
#: Largest max|P - P^T| accepted on load, relative to max(1, max|P|) (Eq. 17 keeps P
#: symmetric to rounding: about 1e-9 relative after 10^4 samples in paper mode).
P_SYMMETRY_TOLERANCE = 1e-6


@dataclass(slots=True)
class StepResult:
    """
    What one call of :meth:`MLOSELM.step` did (treat as read-only).

    ``accepted`` is False for a rejected sample (``reason`` in :data:`REJECT_REASONS`,
    ``detail`` says which value); the identifier state is then unchanged. ``trained`` tells
    whether a training pair (k-1 -> k) existed; ``y_prior`` is the a-priori network output for
    the target ``target`` = [x(k), y(k-1)] in physical units (None for the ridge-initializing
    pair, where no weights existed yet), ``error_pct`` its Eq. 15 relative error, ``updated``
    whether beta and P changed. ``model`` is the LPV model of sample k (None before the first
    training pair).
    """

    k: int
    accepted: bool
    reason: Optional[str] = None
    detail: str = ''
    trained: bool = False
    updated: bool = False
    y_prior: Optional[np.ndarray] = None
    target: Optional[np.ndarray] = None
    error_pct: Optional[np.ndarray] = None
    model: Optional[LPVModel] = None


class MLOSELM:
    """
    Online MLOS-ELM identifier of an LPV model with general group structure.

    Attributes named after the paper: ``W`` and ``b`` (Eq. 10, drawn once from
    ``config.seed`` unless given), ``beta`` (L x (nx + n_outputs), Eq. 12) and ``P`` (L x L,
    Eq. 17), both None until the first training pair, and their values before the latest
    training step, ``beta_prior`` and ``P_prior``. beta and P are updated in place.
    """

    def __init__(self, config: IdentifierConfig, W=None, b=None):
        self.config = config
        self.normalizer = config.normalizer()
        self.nx, self.nu = len(config.state_names), len(config.input_names)
        self.ny = len(config.output_names)
        n_hidden, n_out = config.n_hidden, self.nx + self.ny
        rng = np.random.default_rng(config.seed)
        scale = config.weight_scale
        # Step 1 of Sec. 4: hidden parameters drawn once (uniform in [-scale, scale]), then fixed.
        drawn_w = rng.uniform(-scale, scale, n_hidden)
        drawn_b = rng.uniform(-scale, scale, n_hidden)
        self.W = drawn_w if W is None else as_array('W', W, n_hidden).copy()
        self.b = drawn_b if b is None else as_array('b', b, n_hidden).copy()
        # Which regressor (state or input) each hidden node multiplies (Eq. 11).
        self.group_of_node = np.repeat(np.arange(self.nx + self.nu), config.hidden_per_group)
        self.group_matrix = (self.group_of_node[None, :]
                             == np.arange(self.nx + self.nu)[:, None]).astype(np.float64)
        self.alpha_index = (config.state_names + config.input_names).index(config.scheduling_name)
        # [beta | P] and its copy before the latest training step, updated in place.
        self._weights = np.zeros((n_hidden, n_out + n_hidden))
        self._weights_prior = np.zeros_like(self._weights)
        self._fitted = False
        # Previous accepted sample: normalized [x, u] then physical [x, u, y].
        self._memory = np.zeros(2 * (self.nx + self.nu) + self.ny)
        self._z_prev = self._memory[:self.nx + self.nu]
        self._raw_prev = self._memory[self.nx + self.nu:]
        self.model: Optional[LPVModel] = None
        self.last_k: Optional[int] = None
        self.last_t_s: Optional[float] = None
        self.n_samples = self.n_trained = self.n_updates = self.n_gaps = 0
        self.n_p_resets = self.n_numerical_skips = 0
        self.rejected: Dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        center, half = self.normalizer.center, self.normalizer.half_span
        self._center, self._half_span = center, half
        out_index = np.r_[np.arange(self.nx), self.nx + self.nu + np.arange(self.ny)]
        self._center_out, self._half_out = center[out_index].copy(), half[out_index].copy()
        self._limit = 1.0 + 2.0 * config.range_margin
        self._robust = config.mode == 'robust'
        self._compiled = config.backend == 'numba'
        self._consts = np.concatenate([self.W, self.b, self.group_of_node.astype(np.float64),
                                       center, half])
        self._settings = np.array([self.alpha_index, self._limit, config.delta_pct,
                                   float(self._robust), config.forgetting, config.p_trace_max,
                                   config.p_reset])
        sizes = [n_out] * 3 + [self.nx * self.nx, self.nx * self.nu, n_out * self.nx,
                               n_out * self.nu]
        self._offsets = np.cumsum([kernels.HEADER] + sizes).tolist()

    # ---------------------------------------------------------------------------- weights
    @property
    def beta(self) -> Optional[np.ndarray]:
        """Return the output weights (Eq. 12), a view updated in place; None before fitting."""
        return self._weights[:, :self.nx + self.ny] if self._fitted else None

    @beta.setter
    def beta(self, value) -> None:
        n_out = self.nx + self.ny
        self._weights[:, :n_out] = as_array('beta', value, (self._weights.shape[0], n_out))
        self._fitted = True

    @property
    def P(self) -> Optional[np.ndarray]:
        """Return the RLS matrix (Eq. 17), a view updated in place; None before the first pair."""
        return self._weights[:, self.nx + self.ny:] if self._fitted else None

    @property
    def beta_prior(self) -> Optional[np.ndarray]:
        """Return beta as it was before the latest training step."""
        return self._weights_prior[:, :self.nx + self.ny] if self._fitted else None

    @property
    def P_prior(self) -> Optional[np.ndarray]:
        """Return P as it was before the latest training step."""
        return self._weights_prior[:, self.nx + self.ny:] if self._fitted else None

    # ---------------------------------------------------------------------------- equations
    def hidden(self, alpha_norm: float) -> np.ndarray:
        """Eq. 10: H = f(W alpha_bar + b) with the sigmoid f(s) = 1/(1 + exp(-s))."""
        return 1.0 / (1.0 + np.exp(-(self.W * alpha_norm + self.b)))

    def regressor(self, z_norm: np.ndarray) -> np.ndarray:
        """Eq. 11: O = [h_j * (state or input of node j's group)] for normalized [x, u]."""
        return self.hidden(z_norm[self.alpha_index]) * z_norm[self.group_of_node]

    def step(self, k: int, x, u, y, t_s: Optional[float] = None) -> StepResult:
        """
        Process the sample of instant ``k``: validate, train on (k-1 -> k), read the model off.

        ``x``, ``u``, ``y`` are the physical states, inputs and outputs (besides the states) of
        instant k. ``t_s`` is its time stamp (default ``k * sample_period_s``). A sample whose
        index does not follow the previous one directly (a gap) primes a new pair without
        training; duplicate and older indices are rejected. Nothing changes on rejection.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            return self._reject(k, 'wrong_size', f'sample index k must be an integer, got {k!r}')
        parts = []
        for name, value, size in (('x', x, self.nx), ('u', u, self.nu), ('y', y, self.ny)):
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                return self._reject(k, 'wrong_size', f'{name} is not numeric: {value!r}')
            if arr.ndim != 1:
                arr = arr.reshape(-1)
            if arr.size != size:
                return self._reject(k, 'wrong_size',
                                    f'{name} must have {size} entries, got {arr.size}')
            parts.append(arr)
        last_k = self.last_k
        if last_k is not None and k <= last_k:
            reason = 'duplicate' if k == last_k else 'out_of_order'
            return self._reject(k, reason, f'sample index {k} after {last_k}')
        k = int(k)
        train = last_k is not None and k == last_k + 1
        if self._compiled and self._fitted:
            out = kernels.sample_step(parts[0], parts[1], parts[2], self._consts,
                                      self._settings, self._weights, self._weights_prior,
                                      self._memory, train)
            status, outcome = int(out[0]), int(out[1])
        else:
            status, outcome, out = self._sample_step_reference(np.concatenate(parts), train)
        if status != kernels.STATUS_OK:
            return self._reject_value(k, status, np.concatenate(parts))
        self.n_samples += 1
        self.last_k = k
        self.last_t_s = k * self.config.sample_period_s if t_s is None else float(t_s)
        if not train:
            if last_k is not None:
                self.n_gaps += 1
            self.model = self._model_from(out, k) if self._fitted else None
            return StepResult(k=k, accepted=True, model=self.model)
        self.n_trained += 1
        if outcome == kernels.OUTCOME_INITIALIZED:
            self.n_updates += 1
            self.model = self._model_from(out, k)
            ofs = self._offsets
            return StepResult(k=k, accepted=True, trained=True, updated=True,
                              target=out[ofs[1]:ofs[2]], model=self.model)
        self.n_p_resets += int(out[2])
        if outcome == kernels.OUTCOME_UPDATED:
            self.n_updates += 1
        elif outcome == kernels.OUTCOME_DISCARDED:
            self.n_numerical_skips += 1
        self.model = self._model_from(out, k)
        ofs = self._offsets
        return StepResult(k=k, accepted=True, trained=True,
                          updated=outcome == kernels.OUTCOME_UPDATED,
                          y_prior=out[ofs[0]:ofs[1]], target=out[ofs[1]:ofs[2]],
                          error_pct=out[ofs[2]:ofs[3]], model=self.model)

    def _reject(self, k, reason: str, detail: str) -> StepResult:
        self.rejected[reason] += 1
        return StepResult(k=k, accepted=False, reason=reason, detail=detail)

    def _reject_value(self, k, status: int, raw: np.ndarray) -> StepResult:
        if status == kernels.STATUS_NON_FINITE:
            bad = [n for n, v in zip(self.config.signal_names, raw) if not np.isfinite(v)]
            return self._reject(k, 'non_finite', f'non-finite value in {bad}')
        outside = self.normalizer.out_of_range(raw, self.config.range_margin)
        margin = self.config.range_margin
        return self._reject(k, 'out_of_range', f'{outside} outside the configured ranges by '
                                               f'more than {margin:g} of the span')

    def _model_from(self, out: np.ndarray, k: int) -> LPVModel:
        """Wrap the matrices written by a sample step into an :class:`LPVModel`."""
        ofs, nx, nu, n_out = self._offsets, self.nx, self.nu, self.nx + self.ny
        cfg = self.config
        alpha_norm = float(out[3])
        return LPVModel(k=k, t_s=self.last_t_s,
                        alpha=alpha_norm * self._half_span[self.alpha_index]
                        + self._center[self.alpha_index], alpha_norm=alpha_norm,
                        A=out[ofs[3]:ofs[4]].reshape(nx, nx),
                        B=out[ofs[4]:ofs[5]].reshape(nx, nu),
                        C=out[ofs[5]:ofs[6]].reshape(n_out, nx),
                        D=out[ofs[6]:ofs[7]].reshape(n_out, nu), state_names=cfg.state_names,
                        input_names=cfg.input_names, output_names=cfg.output_names,
                        normalizer=self.normalizer, scheduling_name=cfg.scheduling_name)

    # ---------------------------------------------------------------------------- reference
    def _sample_step_reference(self, raw: np.ndarray, train: bool):
        """
        Numpy reference of one sample (what :func:`kernels.sample_step` computes).

        Returns (status, outcome, out) with ``out`` laid out as the kernel's output.
        """
        ofs, nx, nu = self._offsets, self.nx, self.nu
        out = np.zeros(ofs[-1])
        if not np.all(np.isfinite(raw)):
            return kernels.STATUS_NON_FINITE, kernels.OUTCOME_NONE, out
        scaled = (raw - self._center) / self._half_span   # Eq. 5
        if np.any(np.abs(scaled) > self._limit):
            return kernels.STATUS_OUT_OF_RANGE, kernels.OUTCOME_NONE, out
        outcome = kernels.OUTCOME_NONE
        if train:
            # Eq. 12 target t = [x(k), y(k-1)], physical and normalized (Eq. 5).
            target_phys = np.concatenate((raw[:nx], self._raw_prev[nx + nu:]))
            target = (target_phys - self._center_out) / self._half_out
            o_vec = self.regressor(self._z_prev)
            out[ofs[1]:ofs[2]] = target_phys
            if not self._fitted:
                self._initialize(o_vec, target)
                outcome = kernels.OUTCOME_INITIALIZED
            else:
                outcome = self._train_reference(o_vec, target, target_phys, out)
        self._z_prev[:] = scaled[:nx + nu]
        self._raw_prev[:] = raw
        if self._fitted:
            self._write_matrices(scaled[self.alpha_index], out)
        return kernels.STATUS_OK, outcome, out

    def _train_reference(self, o_vec, target, target_phys, out) -> int:
        """Eqs. 15-17 on one pair; writes y_prior, error and the reset flag into ``out``."""
        ofs = self._offsets
        self._weights_prior[:] = self._weights
        y_hat = o_vec @ self.beta
        y_prior = y_hat * self._half_out + self._center_out
        # Eq. 15 on physical values (a target of exactly zero is measured against its span).
        denominator = np.where(target_phys != 0.0, target_phys, self._half_out)
        error_pct = (y_prior - target_phys) / denominator * 100.0
        out[ofs[0]:ofs[1]], out[ofs[2]:ofs[3]] = y_prior, error_pct
        # Eq. 16: keep beta when every |err_i| < delta_i.
        if np.all(np.abs(error_pct) < self.config.delta_pct):
            return kernels.OUTCOME_KEPT
        beta_new, p_new, reset = self._rls_update(o_vec, target - y_hat)
        out[2] = float(reset)
        if not (np.all(np.isfinite(beta_new)) and np.all(np.isfinite(p_new))):
            return kernels.OUTCOME_DISCARDED
        n_out = self.nx + self.ny
        self._weights[:, :n_out], self._weights[:, n_out:] = beta_new, p_new
        return kernels.OUTCOME_UPDATED

    def _initialize(self, o_vec: np.ndarray, target: np.ndarray) -> None:
        """Eq. 14: beta(1) = (O^T O + lambda I)^-1 O^T t, P(1) = (O^T O + lambda I)^-1."""
        gram = np.outer(o_vec, o_vec) + self.config.ridge_lambda * np.eye(o_vec.size)
        p_init = np.linalg.solve(gram, np.eye(o_vec.size))
        p_init = 0.5 * (p_init + p_init.T)   # the exact inverse of a symmetric matrix
        n_out = self.nx + self.ny
        self._weights[:, n_out:] = p_init
        self._weights[:, :n_out] = p_init @ np.outer(o_vec, target)
        self._weights_prior[:] = self._weights
        self._fitted = True

    def _rls_update(self, o_vec: np.ndarray, error: np.ndarray):
        """Eq. 17 (paper mode) or its forgetting / Joseph / bounded variant (robust)."""
        p_prev = self.P
        p_o = p_prev @ o_vec
        reset = False
        if not self._robust:
            # Eq. 17: P(k) = P - P O O^T P / (1 + O^T P O); beta += P(k) O (t - y_hat).
            gain = p_o / (1.0 + o_vec @ p_o)
            p_new = p_prev - np.outer(gain, p_o)
        else:
            lam = self.config.forgetting
            gain = p_o / (lam + o_vec @ p_o)
            # Joseph form (I - K O^T) P (I - K O^T)^T + lam K K^T keeps P symmetric and PSD.
            i_ko = np.eye(o_vec.size) - np.outer(gain, o_vec)
            p_new = (i_ko @ p_prev @ i_ko.T + lam * np.outer(gain, gain)) / lam
            p_new = 0.5 * (p_new + p_new.T)
            trace = np.trace(p_new)
            if trace > self.config.p_trace_max:
                p_new *= self.config.p_trace_max / trace
            if not np.all(np.diag(p_new) > 0.0):
                p_new = self.config.p_reset * np.eye(o_vec.size)
                reset = True
        return self.beta + np.outer(gain, error), p_new, reset

    def _write_matrices(self, alpha_norm: float, out: np.ndarray) -> None:
        """Eq. 9: sum each group's beta_jm h_j into the entries of A, B, C, D at alpha."""
        ofs, nx, nu, ny = self._offsets, self.nx, self.nu, self.ny
        coeff = self.group_matrix @ (self.hidden(alpha_norm)[:, None] * self.beta)
        # coeff[g, m]: group g (state or input) -> target m (x(k+1) rows, then outputs).
        c_full = np.zeros((nx + ny, nx))
        d_full = np.zeros((nx + ny, nu))
        c_full[:nx] = np.eye(nx)
        c_full[nx:] = coeff[:nx, nx:].T
        d_full[nx:] = coeff[nx:, nx:].T
        out[3] = alpha_norm
        out[ofs[3]:ofs[4]] = coeff[:nx, :nx].T.ravel()
        out[ofs[4]:ofs[5]] = coeff[nx:, :nx].T.ravel()
        out[ofs[5]:ofs[6]] = c_full.ravel()
        out[ofs[6]:ofs[7]] = d_full.ravel()

    # ---------------------------------------------------------------------------- queries
    def model_at(self, alpha: float, k: Optional[int] = None, t_s: float = float('nan')
                 ) -> LPVModel:
        """Return the LPV model at the physical scheduling value ``alpha`` (current beta)."""
        if not self._fitted:
            raise RuntimeError('MLOS-ELM is not fitted yet: it needs two consecutive accepted '
                               'samples before it has output weights')
        index = self.alpha_index
        alpha_norm = (float(alpha) - self._center[index]) / self._half_span[index]
        out = np.zeros(self._offsets[-1])
        if self._compiled:
            n_hidden = self.W.size
            kernels.write_matrices(self.W, self.b, self._consts[2 * n_hidden:3 * n_hidden],
                                   alpha_norm, self._weights, self.nx, self.nu, out)
        else:
            self._write_matrices(alpha_norm, out)
        model = self._model_from(out, self.last_k if k is None else k)
        model.t_s = t_s
        return model

    def covariance_health(self) -> dict:
        """Symmetry, smallest/largest eigenvalue and trace of P (for diagnostics)."""
        if not self._fitted:
            return {'fitted': False}
        p_mat = self.P
        eig = np.linalg.eigvalsh(0.5 * (p_mat + p_mat.T))
        return {'fitted': True, 'min_eig': float(eig[0]), 'max_eig': float(eig[-1]),
                'trace': float(np.trace(p_mat)),
                'asymmetry': float(np.max(np.abs(p_mat - p_mat.T))),
                'positive_definite': bool(eig[0] > 0.0)}

    def counters(self) -> dict:
        """Sample, update and rejection counters."""
        return {'samples': self.n_samples, 'trained': self.n_trained,
                'updates': self.n_updates, 'gaps': self.n_gaps, 'p_resets': self.n_p_resets,
                'numerical_skips': self.n_numerical_skips, 'rejected': dict(self.rejected)}

    # ---------------------------------------------------------------------------- persistence
    def state_arrays(self) -> Dict[str, np.ndarray]:
        """
        Return the arrays that make up the identifier's state, by name (live, not copies).

        :meth:`save` writes exactly these; :meth:`load` checks each against the same array of
        a fresh identifier of the stored configuration (shape, dtype, finite values) and
        restores it in place, so an array added here is saved, validated and restored.
        """
        return {'W': self.W, 'b': self.b, 'weights': self._weights,
                'weights_prior': self._weights_prior, 'memory': self._memory}

    def state(self) -> Tuple[dict, Dict[str, np.ndarray]]:
        """Return ``(meta, arrays)``: the complete state as JSON-able metadata and copies."""
        meta = {'format': STATE_FORMAT_VERSION, 'config': self.config.to_dict(),
                'counters': self.counters(), 'last_k': self.last_k, 'last_t_s': self.last_t_s,
                'fitted': self._fitted}
        return meta, {name: arr.copy() for name, arr in self.state_arrays().items()}

    def save(self, path: Union[str, Path]) -> None:
        """
        Write the complete state (weights, P, memory, counters, config) to ``path``.

        The file is a checksummed .npz written atomically; the file it replaces is kept as
        ``<path>.prev`` (:mod:`lpv_ident.utils.state_archive`).
        """
        write_state(path, *self.state())

    @classmethod
    def load(cls, path: Union[str, Path]) -> 'MLOSELM':
        """
        Restore an identifier written by :meth:`save`; it continues bit-identically.

        Anything but an intact, consistent state raises :class:`StateError` naming the file.
        """
        meta, arrays = read_state(path)
        return cls.from_state(meta, arrays, str(path))

    @classmethod
    def from_state(cls, meta: dict, arrays: Dict[str, np.ndarray],
                   source: str = 'state') -> 'MLOSELM':
        """Validate ``(meta, arrays)`` as :meth:`state` returns them and rebuild the identifier."""
        def refuse(problem: str) -> StateError:
            return StateError(f'{source}: {problem}')
        if meta.get('format') != STATE_FORMAT_VERSION:
            raise refuse(f'unsupported state format {meta.get("format")!r} (this version '
                         f'reads format {STATE_FORMAT_VERSION})')
        try:
            config = IdentifierConfig.from_dict(dict(meta['config']))
        except (KeyError, TypeError, ValueError) as exc:
            raise refuse(f'invalid configuration: {exc}') from exc
        try:
            template = cls(config)
        except (MemoryError, ValueError, OverflowError) as exc:
            raise refuse(f'configuration asks for an identifier that cannot be built: '
                         f'{type(exc).__name__}') from exc
        expected = template.state_arrays()
        if sorted(arrays) != sorted(expected):
            raise refuse(f'arrays {sorted(arrays)} differ from the expected {sorted(expected)}')
        for name, want in expected.items():
            got = arrays[name]
            if got.shape != want.shape or got.dtype != want.dtype:
                raise refuse(f'array {name!r} is {got.dtype}{list(got.shape)}, expected '
                             f'{want.dtype}{list(want.shape)}')
            if got.dtype.kind == 'f' and not np.all(np.isfinite(got)):
                raise refuse(f'array {name!r} holds non-finite values')
        counters = _checked_counters(meta.get('counters'), template.counters(), refuse)
        fitted, last_k, last_t_s = meta.get('fitted'), meta.get('last_k'), meta.get('last_t_s')
        if not isinstance(fitted, bool):
            raise refuse(f'fitted must be true or false, got {fitted!r}')
        if last_k is not None and not _is_count(last_k):
            raise refuse(f'last_k must be a non-negative integer, got {last_k!r}')
        if fitted and last_k is None:
            raise refuse('a fitted state must have a last sample index')
        if last_t_s is not None and (isinstance(last_t_s, bool)
                                     or not isinstance(last_t_s, (int, float))
                                     or not np.isfinite(last_t_s)):
            raise refuse(f'last_t_s must be a finite number, got {last_t_s!r}')
        ident = cls(config, W=arrays['W'], b=arrays['b'])
        for name, target in ident.state_arrays().items():
            target[...] = arrays[name]
        ident._fitted = fitted
        if fitted:
            p_mat = ident.P
            scale = max(1.0, float(np.max(np.abs(p_mat))))
            asymmetry = float(np.max(np.abs(p_mat - p_mat.T)))
            if asymmetry > P_SYMMETRY_TOLERANCE * scale:
                raise refuse(f'P is not symmetric (max |P - P^T| = {asymmetry:.3g})')
            min_eig = float(np.linalg.eigvalsh(0.5 * (p_mat + p_mat.T))[0])
            if not min_eig > 0.0:
                raise refuse(f'P is not positive definite (smallest eigenvalue {min_eig:.3g})')
        ident.last_k, ident.last_t_s = last_k, last_t_s
        ident.n_samples, ident.n_trained = counters['samples'], counters['trained']
        ident.n_updates, ident.n_gaps = counters['updates'], counters['gaps']
        ident.n_p_resets = counters['p_resets']
        ident.n_numerical_skips = counters['numerical_skips']
        ident.rejected = dict(counters['rejected'])
        if ident._fitted and ident.last_k is not None:
            ident.model = ident.model_at(ident._raw_prev[ident.alpha_index], ident.last_k,
                                         ident.last_t_s)
        return ident


def _is_count(value) -> bool:
    """Return whether ``value`` is a non-negative integer (and not a bool)."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _checked_counters(stored, template: dict, refuse) -> dict:
    """Check stored counters have the template's keys, each a non-negative integer."""
    if not isinstance(stored, dict) or sorted(stored) != sorted(template):
        shown = sorted(stored) if isinstance(stored, dict) else stored
        raise refuse(f'counters {shown} differ from the expected {sorted(template)}')
    for key, want in template.items():
        value = stored[key]
        if isinstance(want, dict):
            _checked_counters(value, want, refuse)
        elif not _is_count(value):
            raise refuse(f'counter {key!r} must be a non-negative integer, got {value!r}')
    return stored
