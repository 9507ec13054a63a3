"""
Compiled steps of :class:`~lpv_ident.identification.state_observer.StateObserver`.

A predictor runs the filter once per sample; in plain numpy its dozens of small-array
operations cost ~250 us, compiled a few. Sizes are tiny (2 states, 4 measured signals), so
the loops are written out and S is factored by a Cholesky decomposition of its own (S is the
innovation covariance: symmetric positive definite whenever the filter is healthy).
"""

from numba import njit
import numpy as np


@njit(cache=True)
def _cholesky_solve(s, rhs, out):
    """Solve s out = rhs for SPD s (m x m) and rhs (m x n); False if s is not positive."""
    m = s.shape[0]
    low = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            total = s[i, j]
            for k in range(j):
                total -= low[i, k] * low[j, k]
            if i == j:
                if not total > 0.0:
                    return False
                low[i, i] = np.sqrt(total)
            else:
                low[i, j] = total / low[j, j]
    n = rhs.shape[1]
    for col in range(n):
        for i in range(m):   # forward: low y = rhs
            total = rhs[i, col]
            for k in range(i):
                total -= low[i, k] * out[k, col]
            out[i, col] = total / low[i, i]
        for i in range(m - 1, -1, -1):   # backward: low' out = y
            total = out[i, col]
            for k in range(i + 1, m):
                total -= low[k, i] * out[k, col]
            out[i, col] = total / low[i, i]
    return True


@njit(cache=True)
def _product(a, b, transpose_b):
    """Return a b (or a b' with ``transpose_b``) of small matrices, loops written out."""
    rows, inner = a.shape
    cols = b.shape[0] if transpose_b else b.shape[1]
    out = np.zeros((rows, cols))
    for i in range(rows):
        for j in range(cols):
            for k in range(inner):
                out[i, j] += a[i, k] * (b[j, k] if transpose_b else b[k, j])
    return out


@njit(cache=True)
def _covariances(c, apa, r0, mean_square, floor2, n):
    """Return P- (Q matched), C P- and S = C P- C' + R (output error matched) for this step."""
    p_prior = apa.copy()
    for i in range(n):
        p_prior[i, i] += max(floor2 * r0[i], mean_square[i] - r0[i] - apa[i, i])
    cp = _product(c, p_prior, False)
    s = _product(cp, c, True)
    for i in range(c.shape[0]):
        s[i, i] += r0[i] if i < n else max(r0[i], mean_square[i] - s[i, i])
    return p_prior, cp, s


@njit(cache=True)
def state_step(a, b, f, c, d, g, x, p, u_prev, u, z, r0, mean_square, weight, floor2,
               gate_sigma, gate_floor, exempt, gated, x_out, p_out):
    """
    One Kalman step of x with covariance-matched Q and output-equation error, in place.

    Prediction with the previous model (a, b, f) and input u_prev, correction with the present
    model's (c, d, g) and z = [x, outputs] measured. A channel is left out (``gated`` set)
    when its innovation exceeds ``gate_sigma`` predicted standard deviations and
    ``gate_floor`` times its value (an innovation test; ``gate_sigma`` <= 0: none; never for an
    ``exempt`` channel, whose innovation becomes its new error scale), or when ``gated`` comes
    in set; ``mean_square`` (the innovations' running mean square) is updated for the others.
    Return False when the result is not finite or S not positive.
    """
    n, m = x.size, z.size
    x_prior = f.copy()
    for i in range(n):
        for j in range(n):
            x_prior[i] += a[i, j] * x[j]
        for j in range(u_prev.size):
            x_prior[i] += b[i, j] * u_prev[j]
    apa = _product(_product(a, p, False), a, True)
    innovation = z - g
    for i in range(m):
        for j in range(n):
            innovation[i] -= c[i, j] * x_prior[j]
        for j in range(u.size):
            innovation[i] -= d[i, j] * u[j]
    if gate_sigma > 0.0:
        _, _, s = _covariances(c, apa, r0, mean_square, floor2, n)   # before this sample
        for i in range(m):
            size = abs(innovation[i])
            if (not exempt[i] and size > gate_sigma * np.sqrt(s[i, i])
                    and size > gate_floor * abs(z[i])):
                gated[i] = True
    for i in range(m):
        if not gated[i]:
            mean_square[i] = (1.0 - weight) * mean_square[i] + weight * innovation[i] ** 2
        if exempt[i]:   # a change taken as real: its size is the new error scale
            mean_square[i] = max(mean_square[i], innovation[i] ** 2)
    p_prior, cp, s = _covariances(c, apa, r0, mean_square, floor2, n)
    for i in range(m):
        if gated[i]:   # the channel drops out of this correction
            innovation[i] = 0.0
            for j in range(n):
                cp[i, j] = 0.0
            for j in range(m):
                s[i, j] = 0.0
                s[j, i] = 0.0
            s[i, i] = 1.0
    gain_t = np.empty((m, n))
    if not _cholesky_solve(s, cp, gain_t):
        return False
    for i in range(n):
        total = x_prior[i]
        for k in range(m):
            total += gain_t[k, i] * innovation[k]
        x_out[i] = total
    p_new = p_prior.copy()
    for i in range(n):
        for j in range(n):
            for k in range(m):
                p_new[i, j] -= gain_t[k, i] * cp[k, j]
    for i in range(n):
        for j in range(n):
            p_out[i, j] = 0.5 * (p_new[i, j] + p_new[j, i])
    return np.all(np.isfinite(x_out)) and np.all(np.isfinite(p_out))


@njit(cache=True)
def stuck_channels(z, z_prev, has_prev, repeats, expected, expected_at_change, noise_pct,
                   gate_floor, stuck_samples, stuck_noise_pct, stuck):
    """
    Count each channel's repeats of one value and set ``stuck`` where it should have moved.

    In place: ``repeats`` (0 when the value changed, else +1; all 0 without ``has_prev``),
    ``expected_at_change`` (the filter's expectation when the value last changed), ``z_prev``
    (becomes ``z``). A channel is stuck after ``stuck_samples`` repeats while its noise
    estimate is at least ``stuck_noise_pct`` or the expectation moved by more than
    ``gate_floor`` of the value; never while every channel repeats (a source at rest), which
    also restarts every count.
    """
    m = z.size
    any_changed = False
    for i in range(m):
        repeats[i] = repeats[i] + 1 if has_prev and z[i] == z_prev[i] else 0
        if repeats[i] == 0:
            expected_at_change[i] = expected[i]
            any_changed = True
        z_prev[i] = z[i]
    for i in range(m):
        if not any_changed:
            repeats[i] = 0
            stuck[i] = False
        else:
            moved = abs(expected[i] - expected_at_change[i]) > gate_floor * abs(z[i])
            stuck[i] = repeats[i] >= stuck_samples and (noise_pct[i] >= stuck_noise_pct
                                                        or moved)


@njit(cache=True)
def disturbance_step(residual, r0, d, p_d, mean_square, weight, floor2, gated):
    """
    One scalar random-walk Kalman step per output disturbance, walk variance matched, in place.

    A ``gated`` output keeps its disturbance. Return False (nothing changed) when the residual
    or the result is not finite.
    """
    m = d.size
    new_d = d.copy()
    new_p = p_d.copy()
    new_ms = mean_square.copy()
    for i in range(m):
        if gated[i]:
            continue
        innovation = residual[i] - d[i]
        new_ms[i] = (1.0 - weight) * mean_square[i] + weight * innovation * innovation
        walk = max(floor2 * r0[i], new_ms[i] - r0[i] - p_d[i])
        p_prior = p_d[i] + walk
        gain = p_prior / (p_prior + r0[i])
        new_d[i] = d[i] + gain * innovation
        new_p[i] = (1.0 - gain) * p_prior
        if not (np.isfinite(new_d[i]) and np.isfinite(new_p[i]) and np.isfinite(new_ms[i])):
            return False
    d[:] = new_d
    p_d[:] = new_p
    mean_square[:] = new_ms
    return True
