"""MLOS-ELM identifier: convergence on a known LPV plant, RLS = batch ridge, state safety."""

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM, REJECT_REASONS
from lpv_plants import synthetic_config
import numpy as np
import pytest


def run(ident, x, u, y, start=0):
    """Feed samples start.. into ``ident``; return the StepResults."""
    return [ident.step(start + k, x[k], u[k], y[k]) for k in range(len(x))]


def test_identifies_known_plant(teacher, teacher_data):
    x, u, y = teacher_data
    ident = MLOSELM(teacher.net.config)
    results = run(ident, x, u, y)
    errors = np.array([np.abs(r.error_pct) for r in results[1000:]])
    # One-step a-priori relative errors fall below 1e-6 relative (1e-4 %).
    assert errors.max() < 1e-4
    lo, hi = np.percentile(teacher.norm.normalize(x[:, 0], index=[0]), [5, 95])
    for alpha in np.linspace(lo, hi, 9):
        model = ident.model_at(teacher.norm.denormalize(alpha, index=0))
        a, b, c, d = teacher.matrices(alpha)
        np.testing.assert_allclose(model.A, a, atol=1e-6)
        np.testing.assert_allclose(model.B, b, atol=1e-6)
        np.testing.assert_allclose(model.C, c, atol=1e-6)
        np.testing.assert_allclose(model.D, d, atol=1e-6)


def test_remark3_timing_and_first_samples(teacher, teacher_data):
    x, u, y = teacher_data
    ident = MLOSELM(teacher.net.config)
    first = ident.step(0, x[0], u[0], y[0])
    assert first.accepted and not first.trained and first.model is None
    second = ident.step(1, x[1], u[1], y[1])
    # Ridge initialization (Eq. 14) on the pair 0 -> 1; no prior output existed yet.
    assert second.trained and second.updated and second.y_prior is None
    np.testing.assert_array_equal(second.target, np.r_[x[1], y[0]])
    assert second.model.k == 1
    expected_alpha = teacher.norm.normalize(x[1, 0], index=0)
    assert second.model.alpha_norm == pytest.approx(float(expected_alpha))
    third = ident.step(2, x[2], u[2], y[2])
    np.testing.assert_array_equal(third.target, np.r_[x[2], y[1]])
    o_vec = ident.regressor(teacher.norm.normalize(np.r_[x[1], u[1]], index=[0, 1, 2]))
    y_hat = o_vec @ ident.beta_prior
    expected = teacher.norm.denormalize(y_hat, index=[0, 1, 3, 4])
    np.testing.assert_allclose(third.y_prior, expected, rtol=1e-12)


def test_rls_equals_batch_ridge(teacher, teacher_data):
    x, u, y = teacher_data
    config = teacher.net.config.replace(ridge_lambda=1e-3, delta_pct=0.002)
    ident = MLOSELM(config)
    norm = config.normalizer()
    rows, targets = [], []
    for k in range(600):
        result = ident.step(k, x[k], u[k], y[k])
        if result.updated:
            z_prev = norm.normalize(np.r_[x[k - 1], u[k - 1]], index=[0, 1, 2])
            rows.append(ident.regressor(z_prev))
            targets.append(norm.normalize(result.target, index=[0, 1, 3, 4]))
    assert 10 < len(rows) < 599  # the Eq. 16 criterion skipped some samples
    o_mat, t_mat = np.array(rows), np.array(targets)
    gram = o_mat.T @ o_mat + config.ridge_lambda * np.eye(o_mat.shape[1])
    beta_batch = np.linalg.solve(gram, o_mat.T @ t_mat)
    np.testing.assert_allclose(ident.beta, beta_batch, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ident.P, np.linalg.inv(gram), rtol=1e-5, atol=1e-9)


def test_update_criterion_is_percent_of_physical_value(teacher, teacher_data):
    x, u, y = teacher_data
    strict = MLOSELM(teacher.net.config.replace(delta_pct=0.0))
    loose = MLOSELM(teacher.net.config.replace(delta_pct=0.005))
    strict_updates = sum(r.updated for r in run(strict, x[:1500], u[:1500], y[:1500]))
    results = run(loose, x[:1500], u[:1500], y[:1500])
    assert strict_updates == 1499
    for r in results[2:]:
        if r.trained:
            assert r.updated == bool(np.any(np.abs(r.error_pct) >= 0.005))
    assert sum(r.updated for r in results) < strict_updates


def test_same_seed_bit_identical_and_seed_matters(teacher_data):
    x, u, y = teacher_data
    config = synthetic_config(seed=3)
    first, second = MLOSELM(config), MLOSELM(config)
    for k in range(800):
        first.step(k, x[k], u[k], y[k])
        second.step(k, x[k], u[k], y[k])
        assert np.array_equal(first.beta, second.beta) or first.beta is None
    assert np.array_equal(first.P, second.P)
    assert not np.array_equal(MLOSELM(synthetic_config(seed=4)).W, first.W)


def test_explicit_weights_are_used():
    w, b = np.linspace(-1, 1, 6), np.linspace(0.5, -0.5, 6)
    ident = MLOSELM(synthetic_config(), W=w, b=b)
    np.testing.assert_array_equal(ident.W, w)
    np.testing.assert_allclose(ident.hidden(0.3), 1 / (1 + np.exp(-(w * 0.3 + b))))
    with pytest.raises(ValueError, match='W must have shape'):
        MLOSELM(synthetic_config(), W=np.ones(5))


def test_general_group_structure():
    config = IdentifierConfig(state_names=('a', 'b', 'c'), input_names=('u1', 'u2'),
                              output_names=('y1',), scheduling_name='u1',
                              range_min=(-1,) * 6, range_max=(1,) * 6,
                              hidden_per_group=(1, 2, 3, 2, 1), delta_pct=0.0, mode='paper')
    rng = np.random.default_rng(0)
    ident = MLOSELM(config)
    result = None
    for k in range(50):
        result = ident.step(k, rng.uniform(-.5, .5, 3), rng.uniform(-.5, .5, 2),
                            rng.uniform(-.5, .5, 1))
    model = result.model
    assert ident.beta.shape == (9, 4)
    assert (model.A.shape, model.B.shape, model.C.shape, model.D.shape) == \
        ((3, 3), (3, 2), (4, 3), (4, 2))
    np.testing.assert_array_equal(model.C[:3], np.eye(3))
    np.testing.assert_array_equal(model.D[:3], np.zeros((3, 2)))


def test_save_restore_continues_bit_identically(tmp_path, teacher_data):
    x, u, y = teacher_data
    config = synthetic_config(mode='paper')
    reference, first = MLOSELM(config), MLOSELM(config)
    for k in range(700):
        reference.step(k, x[k], u[k], y[k])
        first.step(k, x[k], u[k], y[k])
    first.step(700, [np.nan, 1, 1], u[700], y[700])   # counters travel too
    reference.step(700, [np.nan, 1, 1], u[700], y[700])
    path = tmp_path / 'state.npz'
    first.save(path)
    restored = MLOSELM.load(path)
    assert restored.counters() == reference.counters()
    np.testing.assert_array_equal(restored.model.A, reference.model.A)
    for k in range(700, 1400):
        a = reference.step(k, x[k], u[k], y[k])
        b = restored.step(k, x[k], u[k], y[k])
        assert a.updated == b.updated
        np.testing.assert_array_equal(a.model.A, b.model.A)
        np.testing.assert_array_equal(a.model.D, b.model.D)
    np.testing.assert_array_equal(restored.beta, reference.beta)
    np.testing.assert_array_equal(restored.P, reference.P)
    assert restored.config == reference.config


def test_load_rejects_missing_file(tmp_path):
    with pytest.raises(ValueError, match='not found'):
        MLOSELM.load(tmp_path / 'nope.npz')


GOOD = ([90.0, 100.0], [0.1], [1100.0, 1000.0])


@pytest.mark.parametrize('k, x, u, y, reason, match', [
    (5, [90.0], [0.1], [1100.0, 1000.0], 'wrong_size', 'x must have 2'),
    (5, [90.0, 100.0], [0.1, 0.2], [1100.0, 1000.0], 'wrong_size', 'u must have 1'),
    (5, [90.0, 100.0], [0.1], [1100.0], 'wrong_size', 'y must have 2'),
    (5, [90.0, 100.0], ['a'], [1100.0, 1000.0], 'wrong_size', 'not numeric'),
    (5.5, *GOOD, 'wrong_size', 'integer'),
    (5, [np.nan, 100.0], [0.1], [1100.0, 1000.0], 'non_finite', 'ng_pct'),
    (5, [90.0, 100.0], [np.inf], [1100.0, 1000.0], 'non_finite', 'wf_kgps'),
    (5, [90.0, 100.0], [0.1], [1100.0, 5000.0], 'out_of_range', 't44_k'),
    (5, [10.0, 100.0], [0.1], [1100.0, 1000.0], 'out_of_range', 'ng_pct'),
    (4, *GOOD, 'duplicate', 'sample index 4 after 4'),
    (2, *GOOD, 'out_of_order', 'sample index 2 after 4'),
])
def test_bad_samples_rejected_state_unchanged(teacher_data, k, x, u, y, reason, match):
    xs, us, ys = teacher_data
    ident = MLOSELM(synthetic_config())
    run(ident, xs[:5], us[:5], ys[:5])
    before = (ident.beta.copy(), ident.P.copy(), ident.model, ident.counters())
    result = ident.step(k, x, u, y)
    assert not result.accepted and result.reason == reason
    assert match in result.detail
    np.testing.assert_array_equal(ident.beta, before[0])
    np.testing.assert_array_equal(ident.P, before[1])
    assert ident.model is before[2]
    counters = ident.counters()
    assert counters['rejected'][reason] == before[3]['rejected'][reason] + 1
    assert counters['samples'] == before[3]['samples']
    assert set(counters['rejected']) == set(REJECT_REASONS)
    # The next good sample continues the sequence as if nothing had happened.
    assert ident.step(5, xs[5], us[5], ys[5]).trained


def test_gap_primes_without_training(teacher_data):
    x, u, y = teacher_data
    ident = MLOSELM(synthetic_config())
    run(ident, x[:5], u[:5], y[:5])
    beta = ident.beta.copy()
    result = ident.step(9, x[9], u[9], y[9])
    assert result.accepted and not result.trained and not result.updated
    np.testing.assert_array_equal(ident.beta, beta)
    assert ident.counters()['gaps'] == 1
    assert ident.step(10, x[10], u[10], y[10]).trained


def test_model_at_before_fit_is_a_clear_error():
    with pytest.raises(RuntimeError, match='not fitted'):
        MLOSELM(synthetic_config()).model_at(90.0)


def noisy_soak(ident, n_samples, teacher, seed=11):
    """Drive ``ident`` with n_samples of noisy teacher data; check P every 10^4 samples."""
    x, u, y = teacher.simulate(20000, seed=seed)
    rng = np.random.default_rng(seed)
    noise = 1.0 + 0.002 * rng.uniform(-1.0, 1.0, (20000, 5))
    x, u, y = x * noise[:, :2], u * noise[:, 2:3], y * noise[:, 3:]
    worst = np.inf
    for k in range(n_samples):
        j = k % 20000
        ident.step(k, x[j], u[j], y[j])
        if k % 10000 == 9999:
            health = ident.covariance_health()
            worst = min(worst, health['min_eig'])
            yield k, health


def test_compiled_kernels_match_numpy_reference(teacher):
    x, u, y = teacher.simulate(3000, seed=21)
    noise = 1.0 + 0.001 * np.random.default_rng(2).standard_normal((3000, 5))
    x, u, y = x * noise[:, :2], u * noise[:, 2:3], y * noise[:, 3:]
    config = teacher.net.config.replace(delta_pct=0.005)
    fast = MLOSELM(config.replace(backend='numba'))
    reference = MLOSELM(config.replace(backend='numpy'))
    for k in range(3000):
        a = fast.step(k, x[k], u[k], y[k])
        b = reference.step(k, x[k], u[k], y[k])
        assert a.updated == b.updated, k
        if a.error_pct is not None:
            # Percent errors are differences of near-equal numbers: compare them absolutely
            # (1e-5 % = 1e-7 of the physical value). Summation-order roundoff is amplified by
            # the ill-conditioned start (P(1) ~ 1/lambda = 1e8), hence not 1e-15.
            np.testing.assert_allclose(a.error_pct, b.error_pct, rtol=0, atol=1e-5)
    assert fast.n_updates == reference.n_updates > 100
    np.testing.assert_allclose(fast.beta, reference.beta, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(fast.model.A, reference.model.A, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(fast.model.D, reference.model.D, rtol=1e-5, atol=1e-8)
    # Both reject the same way.
    for ident in (fast, reference):
        assert ident.step(3000, [np.nan, 1.0], u[0], y[0]).reason == 'non_finite'
        assert ident.step(3000, [500.0, 100.0], u[0], y[0]).reason == 'out_of_range'
