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

Product mode (``config.mode = 'product'``, the default) runs the kernel of
:mod:`lpv_ident.identification.product_kernels` (bias group, persistence prior, forgetting,
prefilter, gating, model health); its 'numpy' backend executes that kernel's Python source.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Tuple, Union

from lpv_ident.identification import mlos_elm_kernels as kernels
from lpv_ident.identification import product_kernels as product
from lpv_ident.identification.config import ESTIMATORS, IdentifierConfig
from lpv_ident.identification.lpv_model import LPVModel, ModelHealth
from lpv_ident.utils.state_archive import read_state, StateError, write_state
from lpv_ident.utils.validation import as_array, InputError
import numpy as np

REJECT_REASONS = ('wrong_size', 'non_finite', 'out_of_range', 'duplicate', 'out_of_order')
#: Version of the state file (2: checksummed, written atomically, validated on load; 3: the
#: product mode's state and counters; 4: the noise estimate of the adaptive prefilter; 5: the
#: output equation's covariance).
STATE_FORMAT_VERSION = 5
#: Largest max|P - P^T| accepted on load, relative to max(1, max|P|) (Eq. 17 keeps P
#: symmetric to rounding: about 1e-9 relative after 10^4 samples in paper mode).
P_SYMMETRY_TOLERANCE = 1e-6
#: Health bits -> reason names, filled on first use (few distinct words occur).
_REASONS: Dict[int, Tuple[str, ...]] = {}


def mirrored_placement(group_sizes, slope: float):
    """
    Seed-free hidden layer: mirrored sigmoid pairs with centres spread over alpha in [-1, 1].

    Each group of n nodes gets n // 2 pairs f(s (a - c)), f(-s (a - c)) with centres c evenly
    inside [-1, 1] (c = 0 for one pair) and, for odd n, one rising node at 0. A pair sums to 1,
    so every group can represent a constant coefficient exactly (the persistence prior) and
    one sigmoid step of slope ``slope`` per pair over the normalized scheduling range.
    Returns (W, b).
    """
    weights, biases = [], []
    for size in group_sizes:
        pairs = size // 2
        centres = np.linspace(-1.0, 1.0, pairs + 2)[1:-1] if pairs else []
        for centre in centres:
            weights += [slope, -slope]
            biases += [-slope * centre, slope * centre]
        if size % 2:
            weights.append(slope)
            biases.append(0.0)
    return np.array(weights), np.array(biases)


@dataclass(slots=True)
class StepResult:
    """
    What one call of :meth:`MLOSELM.step` did (treat as read-only).

    ``accepted`` is False for a rejected sample (``reason`` in :data:`REJECT_REASONS`,
    ``detail`` says which value); the identifier state is then unchanged. ``gated`` names
    the signals product mode flagged as faulty in an accepted sample (kept out of training).
    ``trained`` tells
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
    gated: Tuple[str, ...] = ()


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
        self._product = config.product
        if self._product and config.placement == 'mirrored':
            drawn_w, drawn_b = mirrored_placement(config.group_sizes, config.slope)
        else:
            rng = np.random.default_rng(config.seed)
            scale = config.weight_scale
            # Step 1 of Sec. 4: hidden parameters drawn once (uniform in [-scale, scale]).
            drawn_w = rng.uniform(-scale, scale, n_hidden)
            drawn_b = rng.uniform(-scale, scale, n_hidden)
        self.W = drawn_w if W is None else as_array('W', W, n_hidden).copy()
        self.b = drawn_b if b is None else as_array('b', b, n_hidden).copy()
        # Which regressor (state, input, or the bias group's constant 1) each hidden node
        # multiplies (Eq. 11).
        n_groups = len(config.group_sizes)
        self.group_of_node = np.repeat(np.arange(n_groups), config.group_sizes)
        self.group_matrix = (self.group_of_node[None, :]
                             == np.arange(n_groups)[:, None]).astype(np.float64)
        self.alpha_index = (config.state_names + config.input_names).index(config.scheduling_name)
        # [beta | P] and its copy before the latest training step, updated in place.
        self._weights = np.zeros((n_hidden, n_out + n_hidden))
        self._weights_prior = np.zeros_like(self._weights)
        # product mode: the output equation's own covariance (the state equation's is in P)
        self._p_output = np.zeros((n_hidden, n_hidden) if self._product else (0, 0))
        self._fitted = False
        # Previous accepted sample: normalized [x, u] then physical [x, u, y].
        if self._product:
            layout = product.memory_layout(self.nx, self.nu, self.ny, config.iv_delay)
            self._layout = layout
            self._memory = np.zeros(layout['total'][0])
            self._memory_offsets = np.array([layout[name][0] for name in (
                'zf_prev', 'yf_prev', 'raw_prev', 'zr_prev', 'filt', 'hist', 'err_ewma',
                'sq_ewma', 'stuck', 'stuck_ref', 'raw_prev2', 'noise_ewma', 'noise_level',
                'counters')],
                dtype=np.int64)
            start, size = layout['raw_prev']
            self._raw_prev = self._memory[start:start + size]
        else:
            self._memory = np.zeros(2 * (self.nx + self.nu) + self.ny)
            self._z_prev = self._memory[:self.nx + self.nu]
            self._raw_prev = self._memory[self.nx + self.nu:]
        self.model: Optional[LPVModel] = None
        self.last_k: Optional[int] = None
        self.last_t_s: Optional[float] = None
        self.n_samples = self.n_trained = self.n_updates = self.n_gaps = 0
        self.n_p_resets = self.n_numerical_skips = self.n_gated = 0
        # product mode, since this object was made (not in the state file): updates by
        # instrumental variables, and those of them with a weak instrument (``iv_guard``)
        self._iv_counts = np.zeros(2)
        self.rejected: Dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        center, half = self.normalizer.center, self.normalizer.half_span
        self._center, self._half_span = center, half
        out_index = np.r_[np.arange(self.nx), self.nx + self.nu + np.arange(self.ny)]
        self._center_out, self._half_out = center[out_index].copy(), half[out_index].copy()
        self._limit = 1.0 + 2.0 * config.range_margin
        self._compiled = config.backend == 'numba'
        self._consts = np.concatenate([self.W, self.b, self.group_of_node.astype(np.float64),
                                       center, half])
        if self._product:
            self._settings = self._product_settings(config)
            self._step_kernel = product.product_step if self._compiled else (
                product.product_step.py_func)
            header = product.HEADER
        else:
            self._settings = np.array([self.alpha_index, self._limit, config.delta_pct])
            header = kernels.HEADER
        sizes = [n_out] * 3 + [self.nx * self.nx, self.nx * self.nu, n_out * self.nx,
                               n_out * self.nu]
        if self._product:
            sizes += [self.nx, n_out, n_out]   # f, g, running a-priori error
        self._offsets = ofs = np.cumsum([header] + sizes).tolist()
        # slices of A, B, C, D (and f, g, running error in product mode) in a kernel's output
        self._slices = tuple(slice(ofs[i], ofs[i + 1]) for i in range(3, 7)) + (
            tuple(slice(ofs[i], ofs[i + 1]) for i in range(7, 10)) if self._product
            else (None, None, None))
        self._shapes = ((self.nx, self.nx), (self.nx, self.nu), (n_out, self.nx),
                        (n_out, self.nu))
        self._alpha_scale = (float(self._half_span[self.alpha_index]),
                             float(self._center[self.alpha_index]))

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
    def P_output(self) -> Optional[np.ndarray]:
        """Product mode: the output equation's covariance (L x L; None before fitting)."""
        return self._p_output if self._fitted and self._product else None

    @property
    def P_prior(self) -> Optional[np.ndarray]:
        """Return P as it was before the latest training step."""
        return self._weights_prior[:, self.nx + self.ny:] if self._fitted else None

    # ---------------------------------------------------------------------------- equations
    def hidden(self, alpha_norm: float) -> np.ndarray:
        """Eq. 10: H = f(W alpha_bar + b) with the sigmoid f(s) = 1/(1 + exp(-s))."""
        return 1.0 / (1.0 + np.exp(-(self.W * alpha_norm + self.b)))

    def regressor(self, z_norm: np.ndarray) -> np.ndarray:
        """
        Eq. 11: O = [h_j * (state or input of node j's group)] for normalized [x, u].

        The nodes of product mode's bias group multiply a constant 1.
        """
        padded = np.append(np.asarray(z_norm, dtype=np.float64), 1.0)
        return self.hidden(z_norm[self.alpha_index]) * padded[self.group_of_node]

    @staticmethod
    def _product_settings(config: IdentifierConfig) -> np.ndarray:
        """Return the settings vector of :func:`product_kernels.product_step`."""
        names = config.state_names + config.input_names
        period = config.sample_period_s
        pole = float(np.exp(-period / config.prefilter_tau_s)) if config.prefilter_tau_s else 0.0
        values = {
            product.S_ALPHA: names.index(config.scheduling_name),
            product.S_LIMIT: 1.0 + 2.0 * config.range_margin,
            product.S_DELTA: config.delta_pct,
            product.S_METHOD: product.METHODS.index(config.forgetting_method),
            product.S_FORGET: config.forgetting, product.S_TRACE: config.p_trace_max,
            product.S_RESET: config.p_reset, product.S_EFRA_GAIN: config.efra_gain,
            product.S_EFRA_FLOOR: config.efra_floor, product.S_EFRA_DAMP: config.efra_damping,
            product.S_POLE: pole, product.S_IV: float(ESTIMATORS.index(config.estimator)),
            product.S_IV_DELAY: config.iv_delay,
            product.S_FROZEN: float(config.linearization == 'frozen'),
            product.S_HEALTH_DECAY: float(np.exp(-period / config.health_tau_s)),
            product.S_WARMUP: config.warmup_samples, product.S_GATE_SIGMA: config.gate_sigma,
            product.S_GATE_FLOOR: config.gate_floor_pct, product.S_STUCK: config.stuck_samples,
            product.S_RELEASE: config.gate_release_samples,
            product.S_BIAS: float(config.bias_nodes > 0), product.S_PRIOR: config.prior_variance,
            product.S_RADIUS: config.max_spectral_radius,
            product.S_IV_FORGET: config.iv_forgetting,
            product.S_STUCK_NOISE: config.stuck_noise_pct,
            product.S_PERIOD: period, product.S_TAU: config.prefilter_tau_s,
            product.S_NOISE_REF: config.prefilter_noise_pct,
            product.S_OUT_DRIFT: config.output_drift_variance,
            product.S_IV_AFTER: config.auto_iv_after, product.S_IV_GUARD: config.iv_guard,
            product.S_HEALTH_NOISE: config.health_noise_factor,
        }
        settings = np.zeros(product.S_HEALTH_PCT + len(config.health_error_pct))
        for index, value in values.items():
            settings[index] = value
        settings[product.S_HEALTH_PCT:] = config.health_error_pct
        return settings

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
        if self._product:
            return self._step_product(k, parts, train, t_s)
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

    def _step_product(self, k: int, parts, train: bool, t_s: Optional[float]) -> StepResult:
        """Product mode: one call of the product kernel, then the bookkeeping of :meth:`step`."""
        out = self._step_kernel(parts[0], parts[1], parts[2], self._consts, self._settings,
                                self._weights, self._weights_prior, self._p_output,
                                self._memory, self._memory_offsets, train, self._iv_counts)
        status, outcome = int(out[0]), int(out[1])
        if status != product.STATUS_OK:
            return self._reject_value(k, status, np.concatenate(parts))
        last_k = self.last_k
        self.n_samples += 1
        self.last_k = k
        self.last_t_s = k * self.config.sample_period_s if t_s is None else float(t_s)
        self._fitted = True
        gated = ()
        if outcome == product.OUTCOME_GATED:
            self.n_gated += 1
            bits = int(out[4])
            gated = tuple(name for i, name in enumerate(self.config.signal_names)
                          if (bits >> i) & 1)
        elif not train and last_k is not None:
            self.n_gaps += 1
        self.model = self._model_from(out, k)
        if outcome == product.OUTCOME_INITIALIZED:
            return StepResult(k=k, accepted=True, updated=True, model=self.model)
        if outcome in (product.OUTCOME_NONE, product.OUTCOME_GATED):
            return StepResult(k=k, accepted=True, model=self.model, gated=gated)
        self.n_trained += 1
        self.n_p_resets += int(out[2])
        if outcome == product.OUTCOME_UPDATED:
            self.n_updates += 1
        elif outcome == product.OUTCOME_DISCARDED:
            self.n_numerical_skips += 1
        ofs = self._offsets
        return StepResult(k=k, accepted=True, trained=True,
                          updated=outcome == product.OUTCOME_UPDATED,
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
        a, b, c, d, f, g, error = self._slices
        cfg = self.config
        alpha_norm = float(out[3])
        shapes = self._shapes
        health = None
        if self._product:
            bits = int(out[5])
            reasons = _REASONS.get(bits)
            if reasons is None:
                reasons = _REASONS[bits] = tuple(name for bit, name in product.HEALTH_REASONS
                                                 if bits & bit)
            health = ModelHealth(not reasons, reasons, out[error], float(out[6]))
            f, g = out[f], out[g]
        return LPVModel(k, self.last_t_s, alpha_norm * self._alpha_scale[0] + self._alpha_scale[1],
                        alpha_norm, out[a].reshape(shapes[0]), out[b].reshape(shapes[1]),
                        out[c].reshape(shapes[2]), out[d].reshape(shapes[3]), cfg.state_names,
                        cfg.input_names, cfg.output_names, self.normalizer,
                        cfg.scheduling_name, f, g, health)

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
        """Eq. 17: P(k) = P - P O O^T P / (1 + O^T P O); beta += P(k) O (t - y_hat)."""
        p_prev = self.P
        p_o = p_prev @ o_vec
        gain = p_o / (1.0 + o_vec @ p_o)
        p_new = p_prev - np.outer(gain, p_o)
        return self.beta + np.outer(gain, error), p_new, False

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
    def model_at(self, alpha: Optional[float], k: Optional[int] = None,
                 t_s: float = float('nan')) -> LPVModel:
        """
        Return the LPV model at the physical scheduling value ``alpha`` (current beta).

        In product mode the model is taken about the present (filtered) operating point with
        its scheduling entry set to ``alpha``; ``alpha=None`` keeps the operating point as is.
        """
        if not self._fitted:
            raise RuntimeError('MLOS-ELM is not fitted yet: it needs two consecutive accepted '
                               'samples (one in product mode) before it has output weights')
        index = self.alpha_index
        if alpha is None and not self._product:
            raise InputError('alpha is required in paper mode')
        alpha_norm = (float('nan') if alpha is None else
                      (float(alpha) - self._center[index]) / self._half_span[index])
        out = np.zeros(self._offsets[-1])
        if self._product:
            # about the present (filtered) operating point, its scheduling entry set to alpha
            start = self._layout['zf_prev'][0]
            z_op = self._memory[start:start + self.nx + self.nu].copy()
            if alpha is not None:
                z_op[index] = alpha_norm
            function = product.model_and_health if self._compiled else (
                product.model_and_health.py_func)
            n_hidden = self.W.size
            function(self.W, self.b, self._consts[2 * n_hidden:3 * n_hidden], z_op,
                     self._weights, self.nx, self.nu, self._settings, self._memory,
                     self._memory_offsets, 0, out)
        elif self._compiled:
            n_hidden = self.W.size
            kernels.write_matrices(self.W, self.b, self._consts[2 * n_hidden:3 * n_hidden],
                                   alpha_norm, self._weights, self.nx, self.nu, out)
        else:
            self._write_matrices(alpha_norm, out)
        model = self._model_from(out, self.last_k if k is None else k)
        model.t_s = t_s
        return model

    def covariance_health(self) -> dict:
        """
        Symmetry, smallest/largest eigenvalue and trace of P (for diagnostics).

        In product mode the same figures of the output equation's covariance follow, their
        keys prefixed ``output_``.
        """
        if not self._fitted:
            return {'fitted': False}
        health = {'fitted': True}
        for prefix, p_mat in (('', self.P), ('output_', self._p_output)):
            if p_mat.size == 0:
                continue
            eig = np.linalg.eigvalsh(0.5 * (p_mat + p_mat.T))
            health.update({prefix + 'min_eig': float(eig[0]),
                           prefix + 'max_eig': float(eig[-1]),
                           prefix + 'trace': float(np.trace(p_mat)),
                           prefix + 'asymmetry': float(np.max(np.abs(p_mat - p_mat.T))),
                           prefix + 'positive_definite': bool(eig[0] > 0.0)})
        return health

    @property
    def n_iv_updates(self) -> int:
        """Product mode: updates by instrumental variables since this object was made."""
        return int(self._iv_counts[0])

    @property
    def n_iv_weak(self) -> int:
        """Of :attr:`n_iv_updates`, those with a weak instrument, done as least squares."""
        return int(self._iv_counts[1])

    @property
    def noise_pct(self) -> Optional[float]:
        """
        Product mode: the largest measured noise standard deviation of the states and outputs.

        In percent of the value, estimated from second differences (the adaptive prefilter's
        input, docs/identifier.md); None in paper mode.
        """
        if not self._product:
            return None
        start, size = self._layout['noise_level']
        return float(np.max(self._memory[start:start + size]))

    def counters(self) -> dict:
        """Sample, update and rejection counters."""
        return {'samples': self.n_samples, 'trained': self.n_trained,
                'updates': self.n_updates, 'gaps': self.n_gaps, 'p_resets': self.n_p_resets,
                'numerical_skips': self.n_numerical_skips, 'gated': self.n_gated,
                'rejected': dict(self.rejected)}

    # ---------------------------------------------------------------------------- persistence
    def state_arrays(self) -> Dict[str, np.ndarray]:
        """
        Return the arrays that make up the identifier's state, by name (live, not copies).

        :meth:`save` writes exactly these; :meth:`load` checks each against the same array of
        a fresh identifier of the stored configuration (shape, dtype, finite values) and
        restores it in place, so an array added here is saved, validated and restored.
        """
        arrays = {'W': self.W, 'b': self.b, 'weights': self._weights,
                  'weights_prior': self._weights_prior, 'memory': self._memory}
        if self._product:
            arrays['p_output'] = self._p_output
        return arrays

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
        if fitted and config.product and config.estimator != 'ls':
            # instrumental variables: P is not symmetric by construction (Ljung 1999, 11.2)
            for name, p_mat in (('P', ident.P), ('p_output', ident._p_output)):
                if not np.all(np.diag(p_mat) > 0.0):
                    raise refuse(f'{name} has a diagonal entry that is not positive')
        elif fitted:
            covariances = [('P', ident.P)]
            if config.product:
                covariances.append(('p_output', ident._p_output))
            for name, p_mat in covariances:
                scale = max(1.0, float(np.max(np.abs(p_mat))))
                asymmetry = float(np.max(np.abs(p_mat - p_mat.T)))
                if asymmetry > P_SYMMETRY_TOLERANCE * scale:
                    raise refuse(f'{name} is not symmetric (max |{name} - {name}^T| = '
                                 f'{asymmetry:.3g})')
                min_eig = float(np.linalg.eigvalsh(0.5 * (p_mat + p_mat.T))[0])
                if not min_eig > 0.0:
                    raise refuse(f'{name} is not positive definite (smallest eigenvalue '
                                 f'{min_eig:.3g})')
        ident.last_k, ident.last_t_s = last_k, last_t_s
        ident.n_samples, ident.n_trained = counters['samples'], counters['trained']
        ident.n_updates, ident.n_gaps = counters['updates'], counters['gaps']
        ident.n_p_resets = counters['p_resets']
        ident.n_gated = int(counters.get('gated', 0))
        ident.n_numerical_skips = counters['numerical_skips']
        ident.rejected = dict(counters['rejected'])
        if ident._fitted and ident.last_k is not None:
            alpha = None if ident._product else ident._raw_prev[ident.alpha_index]
            ident.model = ident.model_at(alpha, ident.last_k, ident.last_t_s)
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
