"""The EME baseline: it reproduces its training trims and recovers a plant of its own form."""

from lpv_ident.evaluation.baselines.eme import (EMEData, EMEModel, fit_eme, NaturalCubicSpline,
                                                Similarity)
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

THETA_1000 = 0.97744     # ISA 1000 m: T = 281.65 K
DELTA_1000 = 0.88700     # ISA 1000 m: p = 89.87 kPa


def _trims(theta2, delta2):
    """Return physical trim points of a made-up smooth engine-like manifold."""
    ng_c = np.linspace(70.0, 100.0, 9)
    a = (ng_c - 85.0) / 15.0
    np_c = 100.0 / np.sqrt(THETA_1000) + 0.3 * a
    wf_c = 0.06 + 0.04 * a + 0.015 * a ** 2
    p3_c = 900.0 + 350.0 * a + 60.0 * a ** 2
    t44_c = 1000.0 + 180.0 * a + 40.0 * a ** 3
    x = np.column_stack((ng_c, np_c)) * np.sqrt(theta2)
    u = wf_c[:, None] * delta2 * np.sqrt(theta2)
    y = np.column_stack((p3_c * delta2, t44_c * theta2))
    n = len(ng_c)
    return EMEData(x, u, y, np.full(n, theta2), np.full(n, delta2))


def _truth(trims):
    """Return an EME model with known coefficients on the manifold of ``trims``."""
    model = fit_eme(trims, _dummy_dynamic(trims))
    q = model.A_coef.shape[0]
    model.A_coef = np.zeros((q, 2, 2))
    model.A_coef[0] = [[0.0, 0.02], [0.0, 0.93]]
    model.A_coef[1] = [[0.0, 0.005], [0.0, 0.02]]
    model.B_coef = np.zeros((q, 2, 1))
    model.B_coef[0] = [[60.0], [25.0]]
    model.B_coef[1] = [[-10.0], [5.0]]
    model.B_coef[2] = [[4.0], [0.0]]
    model.C_coef = np.zeros((q, 2, 2))
    model.C_coef[0] = [[0.0, 3.0], [0.0, -1.0]]
    model.D_coef = np.zeros((q, 2, 1))
    model.D_coef[0] = [[2000.0], [4000.0]]
    model.D_coef[1] = [[300.0], [-500.0]]
    return model


def _dummy_dynamic(trims):
    """Return trims as a 'dynamic' set (all deviations zero) to build a model skeleton."""
    return trims


def _simulate(model, rng, n, theta2, delta2):
    """Simulate a truth EME model under a random fuel schedule; return physical EMEData."""
    x_c = np.empty((n, 2))
    y_c = np.empty((n, 2))
    x_c[0] = [80.0, 100.0 / np.sqrt(THETA_1000)]
    x_e, u_e, _ = model.equilibrium(np.linspace(72.0, 98.0, n))
    u_c = u_e + 0.002 * rng.standard_normal((n, 1))
    for k in range(n):
        x_next, y_c[k] = model.step_corrected(x_c[k], u_c[k])
        if k + 1 < n:
            x_c[k + 1] = x_next
    sim_x = Similarity(model.state_names)
    sim_u = Similarity(model.input_names)
    sim_y = Similarity(model.output_names)
    return EMEData(sim_x.uncorrect(x_c, theta2, delta2), sim_u.uncorrect(u_c, theta2, delta2),
                   sim_y.uncorrect(y_c, theta2, delta2), np.full(n, theta2), np.full(n, delta2))


def test_reproduces_training_trims_exactly():
    rng = np.random.default_rng(4)
    trims = _trims(THETA_1000, DELTA_1000)
    truth = _truth(trims)
    dynamic = _simulate(truth, rng, 400, THETA_1000, DELTA_1000)
    model = fit_eme(trims, dynamic)
    for i in range(trims.x.shape[0]):
        forecast = model.predict(trims.x[i], np.repeat(trims.u[i:i + 1], 4, axis=0), 3,
                                 THETA_1000, DELTA_1000)
        np.testing.assert_allclose(forecast.x, np.repeat(trims.x[i:i + 1], 4, axis=0),
                                   rtol=1e-12)
        np.testing.assert_allclose(forecast.y[:, 2:], np.repeat(trims.y[i:i + 1], 4, axis=0),
                                   rtol=1e-12)


def test_recovers_coefficients_of_own_form():
    rng = np.random.default_rng(5)
    trims = _trims(THETA_1000, DELTA_1000)
    truth = _truth(trims)
    data = _simulate(truth, rng, 600, THETA_1000, DELTA_1000)
    halves = [EMEData(data.x[part], data.u[part], data.y[part], data.theta2[part],
                      data.delta2[part]) for part in (slice(0, 300), slice(300, 600))]
    model = fit_eme(trims, halves)
    for fitted, true in ((model.A_coef, truth.A_coef), (model.B_coef, truth.B_coef),
                         (model.C_coef, truth.C_coef), (model.D_coef, truth.D_coef)):
        np.testing.assert_allclose(fitted, true, atol=1e-6 * np.abs(true).max())


def test_similarity_carries_model_to_other_altitude():
    rng = np.random.default_rng(6)
    truth = _truth(_trims(THETA_1000, DELTA_1000))
    theta_4000, delta_4000 = 0.90977, 0.60834
    model = fit_eme(_trims(THETA_1000, DELTA_1000),
                    _simulate(truth, rng, 500, THETA_1000, DELTA_1000))
    test = _simulate(truth, rng, 60, theta_4000, delta_4000)
    forecast = model.predict_many(test.x[:50], np.stack([test.u[k:k + 6] for k in range(50)]),
                                  test.theta2[:50], test.delta2[:50])
    expected_x = np.stack([test.x[k:k + 6] for k in range(50)])
    expected_y = np.stack([test.y[k:k + 6] for k in range(50)])
    np.testing.assert_allclose(forecast.x, expected_x, rtol=1e-8)
    np.testing.assert_allclose(forecast.y[:, :, 2:], expected_y, rtol=1e-8)
    single = model.predict(test.x[7], test.u[7:13], 5, theta_4000, delta_4000)
    np.testing.assert_allclose(single.y, forecast.y[7], rtol=1e-12)


def test_spline_interpolates_and_extrapolates_linearly():
    x = np.array([0.0, 1.0, 2.5, 4.0])
    y = np.column_stack((np.sin(x), x ** 2))
    spline = NaturalCubicSpline(x, y)
    np.testing.assert_allclose(spline(x), y, atol=1e-12)
    # a straight line is reproduced everywhere, including outside the knots
    line = NaturalCubicSpline(x, (3.0 * x - 1.0)[:, None])
    xq = np.array([-2.0, 0.3, 3.3, 7.0])
    np.testing.assert_allclose(line(xq)[:, 0], 3.0 * xq - 1.0, atol=1e-12)
    beyond = spline(np.array([5.0, 6.0]))
    np.testing.assert_allclose(beyond[1] - beyond[0], spline.slope_hi, atol=1e-12)


@pytest.mark.parametrize('build, match', [
    (lambda: NaturalCubicSpline([0.0, 0.0, 1.0], np.zeros((3, 1))), 'strictly increasing'),
    (lambda: Similarity(['ng_pct', 'torque_nm']), 'no similarity relation'),
    (lambda: Similarity(['ng_pct']).correct([1.0], 0.0, 1.0), 'theta2 and delta2'),
    (lambda: EMEData(np.zeros((3, 2)), np.zeros((2, 1)), np.zeros((3, 2)), np.ones(3),
                     np.ones(3)), r'EMEData.u must have shape'),
])
def test_bad_inputs(build, match):
    with pytest.raises(InputError, match=match):
        build()


def test_fit_rejects_wrong_signal_count():
    trims = _trims(THETA_1000, DELTA_1000)
    short = EMEData(trims.x, trims.u, trims.y[:, :1], trims.theta2, trims.delta2)
    with pytest.raises(InputError, match='2 states, 1 inputs, 2 outputs'):
        fit_eme(short, trims)
    assert isinstance(fit_eme(trims, trims), EMEModel)
