"""
Compiled per-sample kernel of MLOS-ELM in product mode (numba).

Product mode keeps the paper's network (Eqs. 10-12: sigmoid hidden layer on alpha, a
multiplying layer, linear output weights) and its Remark 3 timing, and changes what noisy
field data needs (docs/identifier.md has the reasons and the measurements):

- a bias group: hidden nodes multiplying a constant 1, so the model carries affine offsets
  f, g (x(k+1) = A x + B u + f, y = C x + D u + g in normalized units);
- a persistence prior instead of the ridge start of Eq. 14: beta(0) gives A = I, B = C = D = 0
  and the first sample's outputs as offsets, with covariance ``prior_variance`` * I;
- a forgetting method for the update of Eq. 17: directional forgetting (Bittanti, Bolzern &
  Campi, "Convergence and exponential convergence of identification algorithms with
  directional forgetting factor", Automatica 26(5), 1990), exponential forgetting in Joseph
  form with a trace cap, or EFRA (Salgado, Goodwin & Middleton, "Modified least squares
  algorithm incorporating exponential resetting and forgetting", Int. J. Control 47(2), 1988);
- the output equation (y = C x + D u + g) has a covariance of its own, updated like the
  state equation's and, each update, increased by ``output_drift_variance`` * I: a random-walk
  model of its weights (the Kalman-filter tracker of Ljung & Gunnarsson, "Adaptation and
  tracking in system identification - a survey", Automatica 26(1), 1990), so that a direction
  of the output map unexcited since long (fuel off the steady line, at the ends of the speed
  ramps) adapts at once while the state equation keeps its memory (a diagonal entry grows
  only up to ``prior_variance``); 0 gives both equations the same covariance;
- the same first-order low-pass prefilter on every signal before training (filtering inputs
  and outputs alike leaves a linear model unchanged: Ljung, System Identification, 2nd ed.
  1999, Sec. 14.4) which cuts the measurement noise in the regressors, the cause of the
  errors-in-variables attenuation of least squares;
- optionally instrumental variables (regressors ``iv_delay`` samples older as instruments;
  Soederstroem & Stoica, Instrumental Variable Methods for System Identification, 1983;
  Ljung 1999 Sec. 11.2), consistent under errors in variables;
- sensor-fault gating: a sample whose a-priori error exceeds ``gate_sigma`` running RMS errors
  (an innovation test, as in Kalman-filter measurement gating) and ``gate_floor_pct``, or
  whose signal has repeated the same value for ``stuck_samples`` samples while the model's
  prediction of it moved by more than ``gate_floor_pct``, is flagged and kept out of training
  (a quantized or settled signal that the model also expects to stay is no fault);
- the published model is the local linearization of the identified map about the present
  operating point (or Eq. 9 frozen at alpha), with a health word for consumers.

Layouts (one float64 vector each): ``consts`` = [W, b, group, center, half_span];
``settings`` indexed by the ``S_*`` constants; ``weights`` = [beta | P] (P: the state
equation's covariance, the L x L ``p_output`` the output equation's); ``memory`` indexed by
:func:`memory_layout`; the output of :func:`product_step` has ``HEADER`` entries
[status, outcome, p_was_reset, alpha_norm, gated bits, health bits, excitation, noise %], then
y_prior, target, error_pct (n_out each), A, B, C, D (row-major), f (n_x), g (n_out) and the
running a-priori error (n_out, percent).
"""

import math

from lpv_ident.identification.mlos_elm_kernels import split_consts
from numba import njit
import numpy as np

HEADER = 8
STATUS_OK, STATUS_NON_FINITE, STATUS_OUT_OF_RANGE = 0, 1, 2
OUTCOME_NONE, OUTCOME_KEPT, OUTCOME_UPDATED, OUTCOME_DISCARDED, OUTCOME_INITIALIZED = range(5)
OUTCOME_GATED = 5
METHODS = ('directional', 'exponential', 'efra', 'none')
(S_ALPHA, S_LIMIT, S_DELTA, S_METHOD, S_FORGET, S_TRACE, S_RESET, S_EFRA_GAIN, S_EFRA_FLOOR,
 S_EFRA_DAMP, S_POLE, S_IV, S_IV_DELAY, S_FROZEN, S_HEALTH_DECAY, S_WARMUP, S_GATE_SIGMA,
 S_GATE_FLOOR, S_STUCK, S_RELEASE, S_BIAS, S_PRIOR, S_RADIUS, S_IV_FORGET, S_STUCK_NOISE,
 S_PERIOD, S_TAU, S_NOISE_REF, S_OUT_DRIFT, S_IV_AFTER, S_IV_GUARD, S_HEALTH_NOISE,
 S_HEALTH_PCT) = range(33)
#: Health bits of the published model (0 = valid).
HEALTH_WARMING_UP, HEALTH_ERROR_HIGH, HEALTH_COVARIANCE = 1, 2, 4
HEALTH_UNSTABLE, HEALTH_SENSOR_FAULT, HEALTH_LOW_EXCITATION = 8, 16, 32
HEALTH_REASONS = ((HEALTH_WARMING_UP, 'warming_up'), (HEALTH_ERROR_HIGH, 'error_high'),
                  (HEALTH_COVARIANCE, 'covariance'), (HEALTH_UNSTABLE, 'unstable'),
                  (HEALTH_SENSOR_FAULT, 'sensor_fault'),
                  (HEALTH_LOW_EXCITATION, 'low_excitation'))
#: Time constant of the running innovation scale of the gate, in samples.
GATE_SCALE_SAMPLES = 500.0
#: A repeated value is stuck when the model's prediction of it moved by more than this (%) and
#: by more than gate_sigma running RMS errors since the repeats began.
STUCK_MOVE_PCT = 0.1
#: Samples whose outputs have repeated exactly for this many samples are not trained on.
STUCK_HOLD = 5
#: A regressor direction counts as excited when phi' P phi has fallen below this fraction of
#: its prior value prior_variance * |phi|^2.
EXCITATION_RATIO = 0.5
#: The noise estimate of the adaptive prefilter: a plain mean of |second difference| over
#: the first samples, then exponential with this time constant (samples).
NOISE_SAMPLES = 500.0
#: With the adaptive prefilter, training waits for this many noise estimates.
NOISE_MIN_SAMPLES = 25.0
#: E|n(k) - 2 n(k-1) + n(k-2)| = sqrt(6) sqrt(2/pi) sigma for white Gaussian noise of
#: standard deviation sigma: the second difference's mean absolute value over this factor
#: estimates sigma (smooth signals add their curvature, tiny at 50 Hz).
SECOND_DIFFERENCE_TO_SIGMA = math.sqrt(6.0) * math.sqrt(2.0 / math.pi)


def memory_layout(n_x: int, n_u: int, n_y: int, iv_delay: int) -> dict:
    """Return {name: (offset, size)} of the product-mode memory vector."""
    n_reg, n_sig, n_out = n_x + n_u, n_x + n_u + n_y, n_x + n_y
    sizes = (('zf_prev', n_reg), ('yf_prev', n_y), ('raw_prev', n_sig), ('zr_prev', n_reg),
             ('filt', n_sig), ('hist', (iv_delay + 1) * n_reg), ('err_ewma', n_out),
             ('sq_ewma', n_out), ('stuck', n_out), ('stuck_ref', n_out), ('raw_prev2', n_sig),
             ('noise_ewma', n_out), ('noise_level', n_out), ('counters', 9))
    layout, offset = {}, 0
    for name, size in sizes:
        layout[name] = (offset, size)
        offset += size
    layout['total'] = (offset, 0)
    return layout


# counters: [filter started, previous sample gated, gated run, trained pairs, history count,
#            history position, samples since the prefilter (re)started, noise estimates,
#            consecutive samples for the noise estimate]
(C_STARTED, C_PREV_GATED, C_GATED_RUN, C_TRAINED, C_HIST_COUNT, C_HIST_POS, C_FILTERED,
 C_NOISE_N, C_NOISE_RUN) = range(9)
#: Training waits this many prefilter time constants after the filter (re)starts: before, the
#: filtered signals do not obey the plant's equations (the filter's own transient).
SETTLE_TAUS = 6.0


@njit(cache=True)
def sigmoid(s):
    """Eq. 10 activation f(s) = 1/(1 + exp(-s))."""
    return 1.0 / (1.0 + math.exp(-s))


@njit(cache=True)
def regressor(w_in, b_in, group, z, alpha, out):
    """Eq. 11 with the bias group: out_j = f(W_j alpha + b_j) * [z, 1]_group(j)."""
    n_reg = z.size
    for j in range(w_in.size):
        g = int(group[j])
        value = z[g] if g < n_reg else 1.0
        out[j] = value * sigmoid(w_in[j] * alpha + b_in[j])


@njit(cache=True)
def _outputs(o_vec, weights, n_out, out):
    for m in range(n_out):
        total = 0.0
        for j in range(o_vec.size):
            total += o_vec[j] * weights[j, m]
        out[m] = total


@njit(cache=True)
def update_directional(p_mat, phi, mu):
    """
    Directional forgetting (Bittanti, Bolzern & Campi 1990), information form.

    R(k) = R(k-1) + eps phi phi^T with eps = mu - (1 - mu)/r, r = phi^T P phi: information is
    forgotten only along the new regressor, so unexcited directions keep their prior. By
    Sherman-Morrison P(k) = P - P phi phi^T P / (1/eps + r); returns the gain
    P(k) phi = P phi (1 - r / (1/eps + r)).
    """
    n = phi.size
    p_phi = _times(p_mat, phi)
    r = 0.0
    for a in range(n):
        r += phi[a] * p_phi[a]
    gain = p_phi.copy()
    if r > 1e-300:
        eps = mu - (1.0 - mu) / r
        denominator = 1.0 / eps + r
        for a in range(n):
            for c in range(n):
                p_mat[a, c] -= p_phi[a] * p_phi[c] / denominator
        # P(k) phi = P phi (1 - r / (1/eps + r)), without a second product
        scale = 1.0 - r / denominator
        for a in range(n):
            gain[a] = p_phi[a] * scale
    for a in range(n):
        for c in range(a + 1, n):
            mean = 0.5 * (p_mat[a, c] + p_mat[c, a])
            p_mat[a, c] = mean
            p_mat[c, a] = mean
    return gain


@njit(cache=True)
def _times(p_mat, phi):
    """Return p_mat @ phi by loops (no BLAS call: the matrices are a dozen rows)."""
    n = phi.size
    result = np.empty(n)
    for a in range(n):
        total = 0.0
        for c in range(n):
            total += p_mat[a, c] * phi[c]
        result[a] = total
    return result


@njit(cache=True)
def _row_times(phi, p_mat):
    """Return phi^T p_mat (a row, as a vector) by loops, as :func:`_times`."""
    n = phi.size
    result = np.empty(n)
    for c in range(n):
        total = 0.0
        for a in range(n):
            total += phi[a] * p_mat[a, c]
        result[c] = total
    return result


@njit(cache=True)
def update_exponential(p_mat, phi, lam, trace_max):
    """Exponential forgetting in Joseph form, P scaled down to ``trace_max`` when above it."""
    n = phi.size
    p_phi = p_mat @ phi
    gain = p_phi / (lam + phi @ p_phi)
    i_ko = np.eye(n) - np.outer(gain, phi)
    new = (i_ko @ p_mat @ i_ko.T + lam * np.outer(gain, gain)) / lam
    new = 0.5 * (new + new.T)
    trace = np.trace(new)
    if trace > trace_max:
        new *= trace_max / trace
    p_mat[:, :] = new
    return gain


@njit(cache=True)
def update_efra(p_mat, phi, lam, gain_factor, floor, damping):
    """
    EFRA (Salgado, Goodwin & Middleton 1988): P bounded above and below.

    K = a P phi / (1 + phi^T P phi); P(k) = P/lam - a P phi phi^T P/(1 + phi^T P phi)
    + floor I - damping P^2.
    """
    n = phi.size
    p_phi = p_mat @ phi
    r = phi @ p_phi
    gain = gain_factor * p_phi / (1.0 + r)
    new = p_mat / lam - np.outer(gain, p_phi) + floor * np.eye(n) - damping * (p_mat @ p_mat)
    p_mat[:, :] = 0.5 * (new + new.T)
    return gain


@njit(cache=True)
def update_plain(p_mat, phi):
    """Eq. 17 without forgetting: P(k) = P - P phi phi^T P/(1 + phi^T P phi); gain P(k) phi."""
    p_phi = p_mat @ phi
    gain = p_phi / (1.0 + phi @ p_phi)
    p_mat -= np.outer(gain, p_phi)
    return gain


@njit(cache=True)
def update_iv(p_mat, phi, zeta, lam, trace_max, guard):
    """
    Recursive instrumental variables (Ljung 1999 Sec. 11.2) with exponential forgetting.

    K = P zeta/(lam + phi^T P zeta), P(k) = (P - K phi^T P)/lam, capped at ``trace_max``.
    A weak instrument (lam + phi^T P zeta below ``guard`` * (lam + phi^T P phi), the least
    squares denominator; 0 = never) makes this one update least squares (zeta = phi): the
    gain of a nearly uncorrelated instrument has no bound. In place, by loops (no BLAS call
    or temporary matrix: the matrices are a dozen rows). Returns the gain and whether the
    instrument was weak.
    """
    n = phi.size
    phi_p = _row_times(phi, p_mat)
    p_zeta = _times(p_mat, zeta)
    denominator = lam
    ls_denominator = lam
    for a in range(n):
        denominator += phi[a] * p_zeta[a]
        ls_denominator += phi_p[a] * phi[a]
    weak = guard > 0.0 and not denominator >= guard * ls_denominator
    if weak:
        p_zeta = _times(p_mat, phi)
        denominator = ls_denominator
    gain = np.empty(n)
    for a in range(n):
        gain[a] = p_zeta[a] / denominator
    trace = 0.0
    for a in range(n):
        for c in range(n):
            p_mat[a, c] = (p_mat[a, c] - gain[a] * phi_p[c]) / lam
        trace += p_mat[a, a]
    if trace > trace_max or not trace > 0.0:
        scale = trace_max / max(abs(trace), 1e-300)
        for a in range(n):
            for c in range(n):
                p_mat[a, c] *= scale
    return gain, weak


@njit(cache=True)
def initialize_prior(w_in, b_in, group, n_x, n_u, bias, prior_variance, y_norm, weights):
    """
    Write the persistence prior: beta with A = I, B = C = D = 0, f = 0 and g = y(0).

    Each state group's nodes get the least-squares weights that sum its sigmoids to 1 over
    alpha in [-1.5, 1.5] (exactly 1 for mirrored pairs); so do the bias group's nodes, scaled
    by the first sample's normalized outputs. P(0) = prior_variance * I.
    """
    n_hidden = w_in.size
    n_out = weights.shape[1] - n_hidden
    weights[:, :] = 0.0
    grid = np.linspace(-1.5, 1.5, 61)
    n_groups = n_x + n_u + (1 if bias else 0)
    for g in range(n_groups):
        nodes = np.flatnonzero(group == g)
        if nodes.size == 0 or (n_x <= g < n_x + n_u):
            continue
        basis = np.empty((grid.size, nodes.size))
        for i in range(grid.size):
            for c in range(nodes.size):
                basis[i, c] = sigmoid(w_in[nodes[c]] * grid[i] + b_in[nodes[c]])
        unit = np.linalg.lstsq(basis, np.ones(grid.size))[0]
        for c in range(nodes.size):
            if g < n_x:
                weights[nodes[c], g] = unit[c]
            else:
                for m in range(n_out - n_x):
                    weights[nodes[c], n_x + m] = unit[c] * y_norm[m]
    for j in range(n_hidden):
        weights[j, n_out + j] = prior_variance


@njit(cache=True)
def write_model(w_in, b_in, group, z_op, alpha_index, weights, n_x, n_u, frozen, out, base,
                phi):
    """
    Write A, B, C, D, f, g about the operating point ``z_op`` (normalized [x, u]) at ``base``.

    ``phi`` receives the regressor (Eq. 11) at ``z_op``, a by-product of the expansion.

    frozen: Eq. 9 at alpha = z_op[alpha] with the bias group's sums as f, g. local: the
    first-order expansion of the identified map F(z) = O(z) beta about z_op, i.e. the Eq. 9
    matrices plus dF/dalpha in the scheduling column, and offsets f, g such that the affine
    model equals F at z_op. State rows of C, D are the identity and zero (Eq. 8).
    """
    n_hidden = w_in.size
    n_out = weights.shape[1] - n_hidden
    n_reg = n_x + n_u
    alpha = z_op[alpha_index]
    coeff = np.zeros((n_reg + 1, n_out))
    slope = np.zeros(n_out)
    value = np.zeros(n_out)
    for j in range(n_hidden):
        h = sigmoid(w_in[j] * alpha + b_in[j])
        g = int(group[j])
        zz = z_op[g] if g < n_reg else 1.0
        dh = h * (1.0 - h) * w_in[j]
        phi[j] = zz * h
        for m in range(n_out):
            coeff[g, m] += weights[j, m] * h
            slope[m] += weights[j, m] * dh * zz
            value[m] += weights[j, m] * h * zz
    jac = coeff[:n_reg].copy()         # jac[c, m] = dF_m/dz_c
    if not frozen:
        for m in range(n_out):
            jac[alpha_index, m] += slope[m]
    base_a = base
    base_b = base_a + n_x * n_x
    base_c = base_b + n_x * n_u
    base_d = base_c + n_out * n_x
    base_f = base_d + n_out * n_u
    base_g = base_f + n_x
    for r in range(n_out):
        if r < n_x:
            for c in range(n_x):
                out[base_a + r * n_x + c] = jac[c, r]
            for c in range(n_u):
                out[base_b + r * n_u + c] = jac[n_x + c, r]
            out[base_c + r * n_x + r] = 1.0
        else:
            for c in range(n_x):
                out[base_c + r * n_x + c] = jac[c, r]
            for c in range(n_u):
                out[base_d + r * n_u + c] = jac[n_x + c, r]
        if frozen:
            offset = coeff[n_reg, r] if n_hidden > 0 else 0.0
        else:
            offset = value[r]
            for c in range(n_reg):
                offset -= jac[c, r] * z_op[c]
        if r < n_x:
            out[base_f + r] = offset
        else:
            out[base_g + r] = offset


@njit(cache=True)
def spectral_radius(out, base, n_x):
    """Largest |eigenvalue| of the n_x x n_x matrix stored row-major at ``base``."""
    if n_x == 1:
        return abs(out[base])
    if n_x == 2:
        a, b, c, d = out[base], out[base + 1], out[base + 2], out[base + 3]
        half_trace = 0.5 * (a + d)
        disc = half_trace * half_trace - (a * d - b * c)
        if disc >= 0.0:
            root = math.sqrt(disc)
            return max(abs(half_trace + root), abs(half_trace - root))
        return math.sqrt(a * d - b * c)
    mat = out[base:base + n_x * n_x].copy().reshape(n_x, n_x)
    return np.max(np.abs(np.linalg.eigvals(mat.astype(np.complex128))))


@njit(cache=True)
def product_step(x, u, y, consts, settings, weights, weights_prior, p_output, memory, offsets,
                 train, iv_counts):
    """
    One sample in product mode: validate, gate, prefilter, train on (k-1 -> k), write the model.

    ``p_output`` is the output equation's own covariance (L x L), updated in place.

    ``offsets`` holds the memory offsets of :func:`memory_layout` in its order; ``train`` is
    False for the first sample of a stream (and after gaps), which only primes.
    """
    n_x, n_u, n_y = x.size, u.size, y.size
    n_reg, n_out, n_sig = n_x + n_u, n_x + n_y, n_x + n_u + n_y
    n_hidden = weights.shape[0]
    w_in, b_in, group, center, half = split_consts(consts, n_hidden, n_sig)
    alpha_index = int(settings[S_ALPHA])
    o_zf, o_yf, o_raw, o_zr, o_filt, o_hist, o_sq, o_stuck, o_sref = (
        offsets[0], offsets[1], offsets[2], offsets[3], offsets[4], offsets[5], offsets[7],
        offsets[8], offsets[9])
    o_raw2, o_noise, o_level, o_cnt = offsets[10], offsets[11], offsets[12], offsets[13]
    size_out = (HEADER + 3 * n_out + n_x * n_x + n_x * n_u + n_out * n_x + n_out * n_u + n_x
                + 2 * n_out)
    out = np.zeros(size_out)
    raw = np.empty(n_sig)
    raw[:n_x] = x
    raw[n_x:n_reg] = u
    raw[n_reg:] = y
    for i in range(n_sig):
        if not math.isfinite(raw[i]):
            out[0] = STATUS_NON_FINITE
            return out
        if abs((raw[i] - center[i]) / half[i]) > settings[S_LIMIT]:
            out[0] = STATUS_OUT_OF_RANGE
    if out[0] != STATUS_OK:
        return out
    started = memory[o_cnt + C_STARTED] > 0.5
    pole = settings[S_POLE]
    adaptive = settings[S_NOISE_REF] > 0.0
    z_raw = np.empty(n_reg)
    for i in range(n_reg):
        z_raw[i] = (raw[i] - center[i]) / half[i]
    o_vec = np.empty(n_hidden)
    phi_prev = np.empty(n_hidden)   # regressor of the previous raw sample (gate, a priori)
    pred = np.empty(n_out)
    predicted = np.zeros(n_out)
    # ---------------------------------------------------------------- sensor-fault gate
    gated_bits = 0
    stuck_bits = 0
    stuck_limit = settings[S_STUCK]
    trained = memory[o_cnt + C_TRAINED]
    innovation = np.zeros(n_out)
    # innovations are computed once a model has been trained (their scale is learned during
    # the warm-up), the gate acts after the warm-up
    watching = train and started and trained >= 1.0
    gate_ready = watching and trained >= settings[S_WARMUP]
    if watching:
        # states: one step from the previous raw sample; outputs: the output map at this one
        z_prev = memory[o_zr:o_zr + n_reg].copy()
        regressor(w_in, b_in, group, z_prev, z_prev[alpha_index], phi_prev)
        _outputs(phi_prev, weights, n_out, pred)
        predicted[:] = pred
        regressor(w_in, b_in, group, z_raw, z_raw[alpha_index], o_vec)
        _outputs(o_vec, weights, n_out, pred)
        predicted[n_x:] = pred[n_x:]
        sigma, floor = settings[S_GATE_SIGMA], settings[S_GATE_FLOOR]
        for m in range(n_out):
            signal = m if m < n_x else n_reg + m - n_x
            innovation[m] = (raw[signal] - center[signal]) / half[signal] - predicted[m]
            to_pct = half[signal] / abs(raw[signal]) * 100.0 if raw[signal] != 0.0 else 100.0
            # stuck: the same value again and again, from a sensor that has shown noise, or
            # while the model expects the value to move
            if raw[signal] == memory[o_raw + signal]:
                if memory[o_stuck + m] == 0.0:
                    memory[o_sref + m] = predicted[m]
                memory[o_stuck + m] += 1.0
            else:
                if stuck_limit > 0.0 and memory[o_stuck + m] >= stuck_limit:
                    # a signal moving again after a stuck stretch: the model is the stale
                    # party now, so the innovation test starts from this error
                    memory[o_sq + m] = max(memory[o_sq + m], innovation[m] * innovation[m])
                memory[o_stuck + m] = 0.0
                # sample-to-sample noise from second differences (percent of the value)
                second = raw[signal] - 2.0 * memory[o_raw + signal] + memory[o_raw2 + signal]
                noise_decay = 1.0 - 1.0 / GATE_SCALE_SAMPLES
                memory[o_noise + m] = noise_decay * memory[o_noise + m] + (
                    1.0 - noise_decay) * abs(second) * to_pct / half[signal]
            moved = abs(predicted[m] - memory[o_sref + m])
            if gate_ready and stuck_limit > 0.0 and memory[o_stuck + m] >= stuck_limit and (
                    memory[o_noise + m] > settings[S_STUCK_NOISE]
                    or (moved > sigma * math.sqrt(memory[o_sq + m])
                        and moved * to_pct > STUCK_MOVE_PCT)):
                stuck_bits |= 1 << signal
            # innovation test against the running RMS a-priori error
            scale = math.sqrt(memory[o_sq + m])
            if (gate_ready and sigma > 0.0 and abs(innovation[m]) > sigma * scale
                    and abs(innovation[m]) * to_pct > floor):
                gated_bits |= 1 << signal
    else:
        for m in range(n_out):
            memory[o_stuck + m] = 0.0
    # A value repeated exactly carries no new information, and may be a sensor sticking:
    # such samples are not trained on (the stuck test above then watches the model's view).
    repeating = False
    for m in range(n_out):
        if memory[o_stuck + m] >= STUCK_HOLD:
            repeating = True
    if gated_bits and not stuck_bits:
        memory[o_cnt + C_GATED_RUN] += 1.0
        release = settings[S_RELEASE]
        if release > 0.0 and memory[o_cnt + C_GATED_RUN] >= release:
            # A lasting change, not a fault: accept it and rescale the gate.
            for m in range(n_out):
                memory[o_sq + m] = innovation[m] * innovation[m]
            gated_bits = 0
            memory[o_cnt + C_GATED_RUN] = 0.0
    elif not gated_bits:
        memory[o_cnt + C_GATED_RUN] = 0.0
    gated_bits |= stuck_bits
    out[4] = gated_bits
    if gated_bits:
        # Keep the sample out of the filter and of training (the next pair is skipped too), but
        # keep the raw memory current: good channels as measured, gated states as predicted.
        memory[o_cnt + C_PREV_GATED] = 1.0
        # the noise estimate takes no second difference that spans the gated value
        memory[o_cnt + C_NOISE_RUN] = -1.0
        out[1] = OUTCOME_GATED
        for i in range(n_reg):
            if i < n_x and (gated_bits >> i) & 1:
                memory[o_zr + i] = predicted[i]
            else:
                memory[o_zr + i] = z_raw[i]
        for i in range(n_sig):
            memory[o_raw2 + i] = memory[o_raw + i] if started else raw[i]
            memory[o_raw + i] = raw[i]
    else:
        if watching:
            # running mean square of the innovations: a plain mean over the first samples,
            # then exponential with a time constant of GATE_SCALE_SAMPLES
            weight = max(1.0 / trained, 1.0 / GATE_SCALE_SAMPLES)
            for m in range(n_out):
                memory[o_sq + m] = (1.0 - weight) * memory[o_sq + m] + weight * (
                    innovation[m] * innovation[m])
        # ------------------------------------------------------------ prefilter
        # the filter restarts at the first sample of a stream and after a gap
        restart = not started or not train
        noise = update_noise_level(raw, memory, o_raw, o_raw2, o_level, o_cnt, n_x, n_reg,
                                   n_out, restart)
        out[7] = noise
        if adaptive:
            pole = adaptive_pole(noise, settings)
        for i in range(n_sig):
            if not restart and pole > 0.0:
                memory[o_filt + i] = pole * memory[o_filt + i] + (1.0 - pole) * raw[i]
            else:
                memory[o_filt + i] = raw[i]
        memory[o_cnt + C_FILTERED] = 0.0 if restart else memory[o_cnt + C_FILTERED] + 1.0
        settle = SETTLE_TAUS / -math.log(pole) if pole > 0.0 else 0.0
        noise_known = not adaptive or memory[o_cnt + C_NOISE_N] >= NOISE_MIN_SAMPLES
        z_f = np.empty(n_reg)
        for i in range(n_reg):
            z_f[i] = (memory[o_filt + i] - center[i]) / half[i]
        y_f = np.empty(n_y)
        for i in range(n_y):
            y_f[i] = (memory[o_filt + n_reg + i] - center[n_reg + i]) / half[n_reg + i]
        if not started:
            initialize_prior(w_in, b_in, group, n_x, n_u, settings[S_BIAS] > 0.5,
                             settings[S_PRIOR], y_f, weights)
            weights_prior[:, :] = weights
            p_output[:, :] = weights[:, n_out:]
            out[1] = OUTCOME_INITIALIZED
        elif (train and memory[o_cnt + C_PREV_GATED] < 0.5 and not repeating
              and memory[o_cnt + C_FILTERED] >= settle and noise_known):
            out[1] = _train(w_in, b_in, group, z_raw, raw, z_f, y_f, center, half, n_x, n_u,
                            settings, weights, weights_prior, p_output, memory, offsets,
                            phi_prev, watching, out, iv_counts)
            memory[o_cnt + C_TRAINED] += 1.0
        memory[o_cnt + C_PREV_GATED] = 0.0
        # history of filtered regressors for the instruments (ring buffer)
        depth = int(settings[S_IV_DELAY]) + 1
        pos = int(memory[o_cnt + C_HIST_POS])
        for i in range(n_reg):
            memory[o_hist + pos * n_reg + i] = z_f[i]
        memory[o_cnt + C_HIST_POS] = (pos + 1) % depth
        memory[o_cnt + C_HIST_COUNT] = min(memory[o_cnt + C_HIST_COUNT] + 1.0, depth)
        for i in range(n_reg):
            memory[o_zf + i] = z_f[i]
            memory[o_zr + i] = z_raw[i]
        for i in range(n_y):
            memory[o_yf + i] = y_f[i]
        for i in range(n_sig):
            memory[o_raw2 + i] = memory[o_raw + i] if started else raw[i]
            memory[o_raw + i] = raw[i]
        memory[o_cnt + C_STARTED] = 1.0
    # ---------------------------------------------------------------- model and health
    z_op = memory[o_zf:o_zf + n_reg].copy()
    model_and_health(w_in, b_in, group, z_op, weights, n_x, n_u, settings, memory, offsets,
                     gated_bits, out)
    return out


@njit(cache=True)
def update_noise_level(raw, memory, o_raw, o_raw2, o_level, o_cnt, n_x, n_reg, n_out, restart):
    """
    Update the running noise estimate of every measured state and output; return the largest.

    Each channel's sigma (percent of its value) from the mean absolute second difference of
    consecutive samples (a gap restarts the run: differences across it mean nothing).
    """
    run = 0.0 if restart else memory[o_cnt + C_NOISE_RUN] + 1.0
    memory[o_cnt + C_NOISE_RUN] = run
    if run >= 2.0:
        count = memory[o_cnt + C_NOISE_N] + 1.0
        memory[o_cnt + C_NOISE_N] = count
        weight = max(1.0 / count, 1.0 / NOISE_SAMPLES)
        for m in range(n_out):
            signal = m if m < n_x else n_reg + m - n_x
            value = abs(raw[signal])
            second = raw[signal] - 2.0 * memory[o_raw + signal] + memory[o_raw2 + signal]
            sigma = abs(second) / SECOND_DIFFERENCE_TO_SIGMA * 100.0 / value if value else 0.0
            memory[o_level + m] = (1.0 - weight) * memory[o_level + m] + weight * sigma
    return largest_noise_level(memory, o_level, n_out)


@njit(cache=True)
def largest_noise_level(memory, o_level, n_out):
    """Return the largest running noise estimate (sigma, %) of the states and outputs."""
    largest = 0.0
    for m in range(n_out):
        largest = max(largest, memory[o_level + m])
    return largest


@njit(cache=True)
def adaptive_pole(noise_pct, settings):
    """
    Return the prefilter pole for the noise: time constant tau * min(1, noise / reference).

    Noise-free data keeps its detail (no filter); noisy data gets the full time constant.
    """
    tau = settings[S_TAU] * min(1.0, noise_pct / settings[S_NOISE_REF])
    return math.exp(-settings[S_PERIOD] / tau) if tau > 0.0 else 0.0


@njit(cache=True)
def model_and_health(w_in, b_in, group, z_op, weights, n_x, n_u, settings, memory, offsets,
                     gated_bits, out):
    """Write alpha, the model about the operating point ``z_op`` and its health into ``out``."""
    n_hidden = w_in.size
    n_out = weights.shape[1] - n_hidden
    alpha_index = int(settings[S_ALPHA])
    o_err, o_cnt = offsets[6], offsets[13]
    ofs_model = HEADER + 3 * n_out
    ofs_health = out.size - n_out
    out[3] = z_op[alpha_index]
    o_vec = np.empty(n_hidden)   # the regressor at z_op, for the excitation measure below
    write_model(w_in, b_in, group, z_op, alpha_index, weights, n_x, n_u,
                settings[S_FROZEN] > 0.5, out, ofs_model, o_vec)
    health = 0
    if memory[o_cnt + C_TRAINED] < settings[S_WARMUP]:
        health |= HEALTH_WARMING_UP
    n_limits = int(settings.size - S_HEALTH_PCT)
    # no a-priori error is called high while it is within S_HEALTH_NOISE times the largest
    # measured noise standard deviation (%): the error of a right model on noisy data
    floor = settings[S_HEALTH_NOISE] * largest_noise_level(memory, offsets[12], n_out)
    for m in range(n_out):
        limit = max(settings[S_HEALTH_PCT + (m if n_limits > 1 else 0)], floor)
        out[ofs_health + m] = memory[o_err + m]
        if memory[o_err + m] > limit:
            health |= HEALTH_ERROR_HIGH
    p_mat = weights[:, n_out:]
    for j in range(n_hidden):
        if not (p_mat[j, j] > 0.0 and math.isfinite(p_mat[j, j])):
            health |= HEALTH_COVARIANCE
    if spectral_radius(out, ofs_model, n_x) > settings[S_RADIUS] + 1e-9:   # rounding
        health |= HEALTH_UNSTABLE
    if gated_bits or memory[o_cnt + C_PREV_GATED] > 0.5:
        health |= HEALTH_SENSOR_FAULT
    # excitation of the present operating point: phi' P phi against its prior value
    quad = 0.0
    norm2 = 0.0
    for a in range(n_hidden):
        total = 0.0
        for c in range(n_hidden):
            total += p_mat[a, c] * o_vec[c]
        quad += o_vec[a] * total
        norm2 += o_vec[a] * o_vec[a]
    ratio = quad / (settings[S_PRIOR] * norm2) if norm2 > 0.0 else 1.0
    out[6] = ratio
    if ratio > EXCITATION_RATIO:
        health |= HEALTH_LOW_EXCITATION
    out[5] = health


@njit(cache=True)
def _train(w_in, b_in, group, z_raw, raw, z_f, y_f, center, half, n_x, n_u, settings, weights,
           weights_prior, p_output, memory, offsets, o_vec, o_vec_ready, out, iv_counts):
    """
    Eqs. 12, 15-17 on the filtered pair (k-1 -> k); returns the outcome.

    ``o_vec`` is the regressor of the previous raw sample, already computed by the sensor
    gate when ``o_vec_ready`` (same sample, same weights), otherwise computed here.
    """
    n_hidden = w_in.size
    n_reg = n_x + n_u
    n_out = weights.shape[1] - n_hidden
    o_zf, o_yf, o_raw, o_zr = offsets[0], offsets[1], offsets[2], offsets[3]
    o_hist, o_err, o_cnt = offsets[5], offsets[6], offsets[13]
    weights_prior[:, :] = weights
    # Honest a-priori output (Eq. 12 before the update) from the previous RAW sample, against
    # the raw target t = [x(k), y(k-1)] (Eq. 15); training uses the filtered pair below.
    alpha_index = int(settings[S_ALPHA])
    if not o_vec_ready:
        z_prev = memory[o_zr:o_zr + n_reg].copy()
        regressor(w_in, b_in, group, z_prev, z_prev[alpha_index], o_vec)
    decay = settings[S_HEALTH_DECAY]
    exceeded = False
    for m in range(n_out):
        signal = m if m < n_x else n_reg + m - n_x
        phys = raw[m] if m < n_x else memory[o_raw + signal]
        total = 0.0
        for j in range(n_hidden):
            total += o_vec[j] * weights[j, m]
        prior = total * half[signal] + center[signal]
        denominator = phys if phys != 0.0 else half[signal]
        error = (prior - phys) / denominator * 100.0
        out[HEADER + m] = prior
        out[HEADER + n_out + m] = phys
        out[HEADER + 2 * n_out + m] = error
        memory[o_err + m] = decay * memory[o_err + m] + (1.0 - decay) * abs(error)
        if not abs(error) < settings[S_DELTA]:
            exceeded = True
    if not exceeded:
        return OUTCOME_KEPT   # Eq. 16
    # filtered pair: phi from z_f(k-1), target [x_f(k), y_f(k-1)]
    phi = np.empty(n_hidden)
    zp = memory[o_zf:o_zf + n_reg].copy()
    regressor(w_in, b_in, group, zp, zp[alpha_index], phi)
    error_vec = np.empty(n_out)
    for m in range(n_out):
        target = z_f[m] if m < n_x else memory[o_yf + m - n_x]
        total = 0.0
        for j in range(n_hidden):
            total += phi[j] * weights[j, m]
        error_vec[m] = target - total
    p_mat = weights[:, n_out:].copy()
    p_out = p_output.copy()
    depth = int(settings[S_IV_DELAY]) + 1
    # estimator (config.ESTIMATORS): 0 least squares, 1 instrumental variables, 2 'auto':
    # instrumental variables on noisy data (the measured noise, out[7], at or above the
    # prefilter's reference), where least squares is biased by the noise on the regressors
    # (errors in variables), once S_IV_AFTER samples were trained by least squares (from the
    # prior, instrumental variables diverged in the first seconds with 1 % noise)
    estimator = settings[S_IV]
    want_iv = 0.5 < estimator < 1.5 or (
        estimator > 1.5 and out[7] >= settings[S_NOISE_REF]
        and memory[o_cnt + C_TRAINED] >= settings[S_IV_AFTER])
    use_iv = want_iv and memory[o_cnt + C_HIST_COUNT] >= depth
    zeta = phi
    if use_iv:
        # instrument: the regressor of the filtered sample iv_delay samples before k-1
        pos = int(memory[o_cnt + C_HIST_POS])   # the oldest entry of the ring
        zi = memory[o_hist + pos * n_reg:o_hist + (pos + 1) * n_reg].copy()
        zeta = np.empty(n_hidden)
        regressor(w_in, b_in, group, zi, zi[alpha_index], zeta)
    # the state equation's covariance, then the output equation's: the same update, plus
    # the random-walk variance of the output weights (Ljung & Gunnarsson 1990)
    gain, weak = update_covariance(p_mat, phi, zeta, use_iv, settings)
    gain_out, weak_out = update_covariance(p_out, phi, zeta, use_iv, settings)
    if use_iv:   # updates by instrumental variables, and those with a weak instrument
        iv_counts[0] += 1.0
        if weak or weak_out:
            iv_counts[1] += 1.0
    drift = settings[S_OUT_DRIFT]
    reset = False
    reset_out = False
    for j in range(n_hidden):
        if p_out[j, j] < settings[S_PRIOR]:   # never less certain than the prior
            p_out[j, j] += drift
        if not p_mat[j, j] > 0.0:
            reset = True
        if not p_out[j, j] > 0.0:
            reset_out = True
    if reset:
        p_mat[:, :] = settings[S_RESET] * np.eye(n_hidden)
    if reset or reset_out:
        p_out[:, :] = settings[S_RESET] * np.eye(n_hidden)
        out[2] = 1.0
    finite = True
    for j in range(n_hidden):
        for m in range(n_out):
            value = weights[j, m] + (gain[j] if m < n_x else gain_out[j]) * error_vec[m]
            weights[j, m] = value
            finite = finite and math.isfinite(value)
        for c in range(n_hidden):
            weights[j, n_out + c] = p_mat[j, c]
            finite = finite and math.isfinite(p_mat[j, c]) and math.isfinite(p_out[j, c])
    if not finite:
        weights[:, :] = weights_prior
        return OUTCOME_DISCARDED
    p_output[:, :] = p_out
    return OUTCOME_UPDATED


@njit(cache=True)
def update_covariance(p_mat, phi, zeta, use_iv, settings):
    """
    Update ``p_mat`` in place by the configured method (Eq. 17's P).

    Returns the gain and whether an instrumental-variables update found its instrument weak.
    """
    method = int(settings[S_METHOD])
    if use_iv:
        return update_iv(p_mat, phi, zeta, settings[S_IV_FORGET], settings[S_TRACE],
                         settings[S_IV_GUARD])
    if method == 0:
        return update_directional(p_mat, phi, settings[S_FORGET]), False
    if method == 1:
        return update_exponential(p_mat, phi, settings[S_FORGET], settings[S_TRACE]), False
    if method == 2:
        return update_efra(p_mat, phi, settings[S_FORGET], settings[S_EFRA_GAIN],
                           settings[S_EFRA_FLOOR], settings[S_EFRA_DAMP]), False
    return update_plain(p_mat, phi), False
