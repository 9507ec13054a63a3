"""
Compiled per-sample kernel of MLOS-ELM (numba).

The fast path of :mod:`lpv_ident.identification.mlos_elm`.

It computes exactly the equations of the numpy reference methods of ``MLOSELM`` (Eqs. 5,
10-17 and 9), written as loops over the few hidden nodes so that one sample costs a few
microseconds instead of the ~40 numpy calls of the reference. The two are tested against each
other; only the floating-point summation order differs.

Output layout of :func:`sample_step` (one float64 vector per sample): ``HEADER`` entries
[status, outcome, p_was_reset, alpha_norm], then y_prior, target, error_pct (n_out each),
then A, B, C, D row-major.
"""

import math

from numba import njit
import numpy as np

HEADER = 4
STATUS_OK, STATUS_NON_FINITE, STATUS_OUT_OF_RANGE = 0, 1, 2
OUTCOME_NONE, OUTCOME_KEPT, OUTCOME_UPDATED, OUTCOME_DISCARDED, OUTCOME_INITIALIZED = range(5)


@njit(cache=True)
def split_consts(consts, n_hidden, n_sig):
    """Return the views (W, b, group_of_node, center, half_span) of a kernel's ``consts``."""
    return (consts[:n_hidden], consts[n_hidden:2 * n_hidden], consts[2 * n_hidden:3 * n_hidden],
            consts[3 * n_hidden:3 * n_hidden + n_sig],
            consts[3 * n_hidden + n_sig:3 * n_hidden + 2 * n_sig])


@njit(cache=True)
def sample_step(x, u, y, consts, settings, weights, weights_prior, memory, train):
    """
    Validate, normalize, train on the pair (k-1 -> k) and read the model off, for one sample.

    ``consts`` = [W, b, group_of_node, center, half_span]; ``settings`` = [alpha_index, limit,
    delta_pct]; ``weights`` = [beta | P] (updated in
    place, previous values copied to ``weights_prior``); ``memory`` = [z_prev, raw_prev].
    Requires fitted weights (the ridge initialization of Eq. 14 is done by the caller).
    """
    n_x, n_u, n_y = x.size, u.size, y.size
    n_reg, n_out = n_x + n_u, n_x + n_y
    n_sig = n_reg + n_y
    n_hidden = weights.shape[0]
    w_in, b_in, group, center, half = split_consts(consts, n_hidden, n_sig)
    alpha_index = int(settings[0])
    out = np.zeros(HEADER + 3 * n_out + n_x * n_x + n_x * n_u + n_out * n_x + n_out * n_u)
    raw = np.empty(n_sig)
    raw[:n_x] = x
    raw[n_x:n_reg] = u
    raw[n_reg:] = y
    scaled = np.empty(n_sig)
    for i in range(n_sig):
        if not math.isfinite(raw[i]):
            out[0] = STATUS_NON_FINITE
            return out
        # Eq. 5
        scaled[i] = (raw[i] - center[i]) / half[i]
        if abs(scaled[i]) > settings[1]:
            out[0] = STATUS_OUT_OF_RANGE
    if out[0] != STATUS_OK:
        return out
    if train:
        out[1] = train_pair(w_in, b_in, group, alpha_index, memory, raw, center, half, n_x, n_u,
                            settings, weights, weights_prior, out)
    memory[:n_reg] = scaled[:n_reg]
    memory[n_reg:] = raw
    write_matrices(w_in, b_in, group, scaled[alpha_index], weights, n_x, n_u, out)
    return out


@njit(cache=True)
def train_pair(w_in, b_in, group, alpha_index, memory, raw, center, half, n_x, n_u, settings,
               weights, weights_prior, out):
    """Eqs. 11-17 on the pair (memory = sample k-1, raw = sample k); returns the outcome."""
    n_hidden = weights.shape[0]
    n_reg = n_x + n_u
    n_out = weights.shape[1] - n_hidden
    delta = settings[2]
    # Eq. 10-11: o_j = f(W_j alpha_bar(k-1) + b_j) * z_bar_group(j)(k-1)
    o_vec = np.empty(n_hidden)
    alpha = memory[alpha_index]
    for j in range(n_hidden):
        o_vec[j] = memory[int(group[j])] / (1.0 + math.exp(-(w_in[j] * alpha + b_in[j])))
    weights_prior[:, :] = weights
    y_hat = np.empty(n_out)
    target = np.empty(n_out)
    exceeded = False
    for i in range(n_out):
        # Eq. 12 target t = [x(k), y(k-1)]
        signal = i if i < n_x else n_reg + i - n_x
        phys = raw[i] if i < n_x else memory[n_reg + signal]
        target[i] = (phys - center[signal]) / half[signal]
        total = 0.0
        for j in range(n_hidden):
            total += o_vec[j] * weights_prior[j, i]
        y_hat[i] = total
        prior = total * half[signal] + center[signal]
        denominator = phys if phys != 0.0 else half[signal]
        error = (prior - phys) / denominator * 100.0   # Eq. 15
        out[HEADER + i] = prior
        out[HEADER + n_out + i] = phys
        out[HEADER + 2 * n_out + i] = error
        if not abs(error) < delta:
            exceeded = True
    if not exceeded:
        return OUTCOME_KEPT   # Eq. 16
    p_old = weights_prior[:, n_out:]
    p_new = weights[:, n_out:]
    p_o = np.empty(n_hidden)
    quad = 0.0
    for r in range(n_hidden):
        total = 0.0
        for c in range(n_hidden):
            total += p_old[r, c] * o_vec[c]
        p_o[r] = total
        quad += o_vec[r] * total
    # Eq. 17: P(k) = P - P O O^T P / (1 + O^T P O)
    gain = p_o / (1.0 + quad)
    for r in range(n_hidden):
        for c in range(n_hidden):
            p_new[r, c] = p_old[r, c] - gain[r] * p_o[c]
    # beta(k) = beta(k-1) + P(k) O (t - y_hat), with P(k) O = gain
    finite = True
    for j in range(n_hidden):
        for i in range(n_out):
            value = weights_prior[j, i] + gain[j] * (target[i] - y_hat[i])
            weights[j, i] = value
            finite = finite and math.isfinite(value)
        for c in range(n_hidden):
            finite = finite and math.isfinite(p_new[j, c])
    if not finite:
        weights[:, :] = weights_prior
        return OUTCOME_DISCARDED
    return OUTCOME_UPDATED


@njit(cache=True)
def write_matrices(w_in, b_in, group, alpha_norm, weights, n_x, n_u, out):
    """
    Eq. 9: A, B, C, D at alpha from coeff[g, m] = sum_{j in group g} beta_jm f(W_j alpha + b_j).

    Group g < n_x multiplies state g, the others the inputs; target m < n_x is x_m(k+1), the
    rest are the outputs. C and D carry the identity and zero rows of the states (Eq. 8).
    """
    n_hidden = weights.shape[0]
    n_out = weights.shape[1] - n_hidden
    coeff = np.zeros((n_x + n_u, n_out))
    for j in range(n_hidden):
        h = 1.0 / (1.0 + math.exp(-(w_in[j] * alpha_norm + b_in[j])))
        g = int(group[j])
        for m in range(n_out):
            coeff[g, m] += weights[j, m] * h
    out[3] = alpha_norm
    base_a = HEADER + 3 * n_out
    base_b = base_a + n_x * n_x
    base_c = base_b + n_x * n_u
    base_d = base_c + n_out * n_x
    for r in range(n_x):
        for c in range(n_x):
            out[base_a + r * n_x + c] = coeff[c, r]
        for c in range(n_u):
            out[base_b + r * n_u + c] = coeff[n_x + c, r]
        out[base_c + r * n_x + r] = 1.0
    for r in range(n_x, n_out):
        for c in range(n_x):
            out[base_c + r * n_x + c] = coeff[c, r]
        for c in range(n_u):
            out[base_d + r * n_u + c] = coeff[n_x + c, r]


@njit(cache=True)
def propagate(a_mat, b_mat, c_mat, d_mat, f_vec, g_vec, x0, u_seq):
    """Eqs. 19-20 in normalized units: x(j+1) = A x(j) + B u(j) + f, y(j) = C x(j) + D u(j) + g."""
    steps, n_x, n_u, n_out = u_seq.shape[0], x0.size, u_seq.shape[1], c_mat.shape[0]
    x_seq = np.empty((steps, n_x))
    y_seq = np.empty((steps, n_out))
    x_seq[0] = x0
    for j in range(steps):
        for r in range(n_out):
            total = g_vec[r]
            for c in range(n_x):
                total += c_mat[r, c] * x_seq[j, c]
            for c in range(n_u):
                total += d_mat[r, c] * u_seq[j, c]
            y_seq[j, r] = total
        if j + 1 < steps:
            for r in range(n_x):
                total = f_vec[r]
                for c in range(n_x):
                    total += a_mat[r, c] * x_seq[j, c]
                for c in range(n_u):
                    total += b_mat[r, c] * u_seq[j, c]
                x_seq[j + 1, r] = total
    return x_seq, y_seq
