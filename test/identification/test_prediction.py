"""Eq. 19-20 k+p prediction and the physical-units form of the LPV model."""

from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.prediction import predict, relative_error_pct
import numpy as np
import pytest


@pytest.fixture(scope='module')
def fitted(teacher, teacher_data):
    x, u, y = teacher_data
    ident = MLOSELM(teacher.net.config)
    for k in range(1200):
        ident.step(k, x[k], u[k], y[k])
    return ident, ident.model


def test_k_plus_p_matches_closed_form_eq20(fitted, teacher_data):
    _, model = fitted
    x, u, _ = teacher_data
    p, k = 5, 1199
    u_future = u[k:k + p + 1]
    forecast = predict(model, x[k], p, u_future=u_future)
    cx, sx, cu, su, cy, sy = model.scales()
    x0, ub = (x[k] - cx) / sx, (u_future - cu) / su
    a, b = model.A, model.B
    # Eq. 20: x(k+p) = A^p x(k) + sum_m A^(k+p-1-m) B u(m); y = C x(k+p) + D u(k+p)
    x_p = np.linalg.matrix_power(a, p) @ x0 + sum(
        np.linalg.matrix_power(a, p - 1 - m) @ b @ ub[m] for m in range(p))
    y_p = model.C @ x_p + model.D @ ub[p]
    np.testing.assert_allclose(forecast.x[p], x_p * sx + cx, rtol=1e-12)
    np.testing.assert_allclose(forecast.y[p], y_p * sy + cy, rtol=1e-12)
    np.testing.assert_allclose(forecast.x[0], x[k])
    assert forecast.horizon == p


def test_prediction_tracks_the_true_plant(fitted, teacher_data):
    _, model = fitted
    x, u, y = teacher_data
    k, p = 1199, 5
    forecast = predict(model, x[k], p, u_future=u[k:k + p + 1])
    # The frozen model at alpha(k) differs from the true LPV plant only through alpha's
    # drift over 5 samples: a small error, not zero.
    err = relative_error_pct(forecast.y[p], np.r_[x[k + p], y[k + p]])
    assert np.max(np.abs(err)) < 0.5


def test_zero_order_hold_equals_repeated_input(fitted, teacher_data):
    _, model = fitted
    x, u, _ = teacher_data
    held = predict(model, x[3], 8, u0=u[3])
    explicit = predict(model, x[3], 8, u_future=np.repeat(u[3:4], 9, axis=0))
    np.testing.assert_array_equal(held.y, explicit.y)


def test_physical_model_equals_simulating_the_normalized_one(fitted, teacher_data):
    _, model = fitted
    x, u, _ = teacher_data
    phys = model.to_physical()
    forecast = predict(model, x[10], 12, u_future=u[10:23])
    state = x[10]
    for j in range(12):
        nxt, out = phys.step(state, u[10 + j])
        np.testing.assert_allclose(out, forecast.y[j], rtol=1e-12)
        np.testing.assert_allclose(nxt, forecast.x[j + 1], rtol=1e-12)
        state = nxt
    # The state rows of the physical output map stay identity with zero offset.
    np.testing.assert_allclose(phys.C[:2], np.eye(2), atol=1e-12)
    np.testing.assert_allclose(phys.g[:2], 0.0, atol=1e-9)


@pytest.mark.parametrize('kwargs, match', [
    ({'p': -1, 'u0': [0.1]}, 'non-negative integer'),
    ({'p': 2.5, 'u0': [0.1]}, 'non-negative integer'),
    ({'p': 3}, 'u_future'),
    ({'p': 3, 'u_future': np.ones((3, 1))}, r'u_future must have shape \(4, 1\)'),
    ({'p': 3, 'u0': [np.nan]}, 'u0 must be finite'),
])
def test_bad_prediction_arguments(fitted, kwargs, match):
    _, model = fitted
    with pytest.raises(ValueError, match=match):
        predict(model, [90.0, 100.0], **kwargs)
