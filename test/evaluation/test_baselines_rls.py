"""The RLS baseline identifies an LTI affine plant exactly and predicts with it."""

from lpv_ident.evaluation.baselines.rls import predict_affine, RLSConfig, RLSIdentifier
from lpv_ident.identification.lpv_model import PhysicalLPVModel
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest


def _plant(rng):
    """Return a stable two-state, one-input affine plant with two extra outputs."""
    a_mat = np.array([[0.95, 0.02], [0.03, 0.90]])
    b_mat = np.array([[40.0], [15.0]])
    f_vec = np.array([2.0, 8.0])
    c_out = np.array([[5.0, -1.0], [2.0, 0.5]])
    d_out = np.array([[300.0], [900.0]])
    g_out = np.array([100.0, 400.0])
    return a_mat, b_mat, f_vec, c_out, d_out, g_out


def _simulate(rng, n_samples):
    a_mat, b_mat, f_vec, c_out, d_out, g_out = _plant(rng)
    u = 0.1 + 0.02 * rng.standard_normal((n_samples, 1))
    x = np.empty((n_samples, 2))
    x[0] = [90.0, 100.0]
    for k in range(n_samples - 1):
        x[k + 1] = a_mat @ x[k] + b_mat @ u[k] + f_vec
    y = x @ c_out.T + u @ d_out.T + g_out
    return x, u, y


def _identifier(forgetting=1.0):
    return RLSIdentifier(2, 1, 2, RLSConfig(forgetting=forgetting, p0=1e10, p_trace_max=1e12),
                         x_center=[90.0, 100.0], x_scale=[10.0, 10.0], u_center=[0.1],
                         u_scale=[0.05], y_center=[500.0, 600.0], y_scale=[100.0, 100.0])


@pytest.mark.parametrize('forgetting', [1.0, 0.98])
def test_identifies_lti_plant_exactly(forgetting):
    rng = np.random.default_rng(1)
    a_mat, b_mat, f_vec, c_out, d_out, g_out = _plant(rng)
    x, u, y = _simulate(rng, 200)
    rls = _identifier(forgetting)
    for k in range(len(x)):
        rls.step(k, x[k], u[k], y[k])
    model = rls.model
    np.testing.assert_allclose(model.A, a_mat, atol=1e-6)
    np.testing.assert_allclose(model.B, b_mat, rtol=1e-6)
    np.testing.assert_allclose(model.f, f_vec, rtol=1e-6)
    np.testing.assert_allclose(model.C[2:], c_out, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(model.D[2:], d_out, rtol=1e-6)
    np.testing.assert_allclose(model.g[2:], g_out, rtol=1e-6)
    np.testing.assert_allclose(model.C[:2], np.eye(2))
    np.testing.assert_allclose(rls.P, rls.P.T, rtol=0, atol=0)
    assert rls.n_updates == len(x) - 1


def test_prediction_matches_plant():
    rng = np.random.default_rng(2)
    x, u, y = _simulate(rng, 120)
    rls = _identifier()
    for k in range(100):
        rls.step(k, x[k], u[k], y[k])
    forecast = rls.predict(x[99], u[99:105], 5)
    np.testing.assert_allclose(forecast.x, x[99:105], rtol=1e-7)
    np.testing.assert_allclose(forecast.y[:, 2:], y[99:105], rtol=1e-7)
    np.testing.assert_allclose(forecast.y[:, :2], x[99:105], rtol=1e-7)
    assert forecast.k == 99 and forecast.horizon == 5


def test_a_priori_estimate_is_before_update():
    rng = np.random.default_rng(3)
    x, u, y = _simulate(rng, 3)
    rls = _identifier()
    first = rls.step(0, x[0], u[0], y[0])
    assert not first.updated and first.y_prior is None
    second = rls.step(1, x[1], u[1], y[1])
    # Theta was zero before the first update: the a-priori estimate is the centre values.
    np.testing.assert_allclose(second.y_prior, [90.0, 100.0, 500.0, 600.0])
    np.testing.assert_allclose(second.target, np.concatenate((x[1], y[0])))


def test_trace_cap_bounds_covariance_under_forgetting():
    rls = RLSIdentifier(2, 1, 2, RLSConfig(forgetting=0.9, p0=1.0, p_trace_max=50.0))
    for k in range(200):     # constant data: forgetting alone would blow P up
        rls.step(k, [1.0, 2.0], [0.5], [3.0, 4.0])
    assert np.trace(rls.P) <= 50.0 * (1 + 1e-12)
    assert np.all(np.linalg.eigvalsh(rls.P) > 0.0)


@pytest.mark.parametrize('kwargs, match', [
    ({'forgetting': 0.0}, 'forgetting'),
    ({'forgetting': 1.5}, 'forgetting'),
    ({'p0': -1.0}, 'p0'),
    ({'p_trace_max': 0.0}, 'p_trace_max'),
])
def test_bad_config(kwargs, match):
    with pytest.raises(InputError, match=match):
        RLSConfig(**kwargs)


@pytest.mark.parametrize('args, match', [
    ((0, [1.0], [0.1], [1.0, 2.0]), r'x must have shape \(2,\)'),
    ((0, [1.0, 2.0], [np.nan], [1.0, 2.0]), 'u must be finite'),
    ((0, [1.0, 2.0], [0.1], [1.0]), r'y must have shape \(2,\)'),
])
def test_bad_step_inputs(args, match):
    with pytest.raises(InputError, match=match):
        _identifier().step(*args)


def test_model_before_fit_raises():
    with pytest.raises(InputError, match='not fitted'):
        _identifier().model
    with pytest.raises(InputError, match='x_scale must be > 0'):
        RLSIdentifier(2, 1, 2, x_scale=[1.0, 0.0])


def test_predict_affine_checks_shapes():
    model = PhysicalLPVModel(np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1)), np.zeros(2),
                             np.zeros(2))
    with pytest.raises(InputError, match='u_future'):
        predict_affine(model, [0.0, 0.0], np.zeros((3, 1)), 5)
