"""Product mode: placement, prior, forgetting, prefilter, IV, linearization, health, gating."""

from lpv_ident.identification import product_kernels as pk
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import mirrored_placement, MLOSELM
from lpv_ident.identification.prediction import predict
from lpv_plants import RANGES_MAX, RANGES_MIN
import numpy as np
import pytest


def product_config(**changes) -> IdentifierConfig:
    """
    Product mode over the synthetic plant's ranges, least squares unless ``changes`` say not.

    The plant's noise-free steps read as 0.1-1 % noise to the measured-noise estimate, so
    the shipped 'auto' would hand it to instrumental variables (see the weak-instrument test).
    """
    return IdentifierConfig(range_min=RANGES_MIN, range_max=RANGES_MAX,
                            estimator='ls').replace(**changes)


class AffinePlant:
    """
    A known LPV plant inside product mode's model class, in normalized units.

    x+ = A(a) x + B(a) u + f, y = C(a) x + D(a) u + g with coefficients affine in the
    mirrored sigmoid of alpha = x1 (slope ``slope``), which the bias group and the mirrored
    pairs represent exactly.
    """

    def __init__(self, config: IdentifierConfig, varying: bool = True):
        self.config = config
        self.norm = config.normalizer()
        self.varying = varying

    def coefficients(self, alpha):
        s = 1.0 / (1.0 + np.exp(-self.config.slope * alpha)) - 0.5 if self.varying else 0.0
        a = np.array([[0.90 + 0.04 * s, 0.02], [0.05 * s, 0.95]])
        b = np.array([[0.08 + 0.02 * s], [0.03]])
        c = np.array([[0.5 + 0.1 * s, 0.2], [0.3, -0.2 + 0.05 * s]])
        d = np.array([[0.3], [0.4 - 0.1 * s]])
        f = np.array([0.01, -0.02 + 0.01 * s])
        g = np.array([0.1 * s, 0.05])
        return a, b, c, d, f, g

    def simulate(self, n: int, seed: int = 3, hold: int = 9):
        """Return physical (x, u, y) of a run excited by random steps held ``hold`` samples."""
        rng = np.random.default_rng(seed)
        x = np.zeros((n, 2))
        u = np.zeros((n, 1))
        y = np.zeros((n, 2))
        level = 0.0
        for k in range(n):
            if k % hold == 0:
                level = rng.uniform(-0.6, 0.6)
            u[k, 0] = level
            a, b, c, d, f, g = self.coefficients(x[k, 0])
            y[k] = c @ x[k] + d @ u[k] + g
            if k + 1 < n:
                x[k + 1] = a @ x[k] + b @ u[k] + f
        return (self.norm.denormalize(x, index=[0, 1]), self.norm.denormalize(u, index=[2]),
                self.norm.denormalize(y, index=[3, 4]))


def run(ident, x, u, y, start=0):
    return [ident.step(start + k, x[k], u[k], y[k]) for k in range(len(x))]


# ------------------------------------------------------------------------------ structure
def test_mirrored_placement_is_seed_free_and_pairs_sum_to_one():
    w, b = mirrored_placement((2, 4, 3), slope=2.0)
    assert w.size == 9
    alpha = np.linspace(-2, 2, 11)
    h = 1.0 / (1.0 + np.exp(-(np.outer(alpha, w) + b)))
    for pair in ((0, 1), (2, 3), (4, 5), (6, 7)):
        np.testing.assert_allclose(h[:, pair[0]] + h[:, pair[1]], 1.0, rtol=1e-12)
    # centres of a 4-node group at -1/3 and +1/3, the odd node rising at 0
    np.testing.assert_allclose(-b[2:6:2] / w[2:6:2], [-1 / 3, 1 / 3])
    assert (w[8], b[8]) == (2.0, 0.0)
    one, two = MLOSELM(product_config(seed=1)), MLOSELM(product_config(seed=9))
    np.testing.assert_array_equal(one.W, two.W)
    np.testing.assert_array_equal(one.b, two.b)
    drawn = MLOSELM(product_config(placement='random', seed=9))
    assert not np.array_equal(drawn.W, one.W)


def test_bias_group_multiplies_a_constant():
    ident = MLOSELM(product_config())
    assert ident.config.group_sizes == (2, 2, 2, 2)
    assert ident.W.size == 8 and list(ident.group_of_node) == [0, 0, 1, 1, 2, 2, 3, 3]
    z = np.array([0.3, -0.2, 0.5])
    o_vec = ident.regressor(z)
    np.testing.assert_allclose(o_vec[6:], ident.hidden(0.3)[6:])
    np.testing.assert_allclose(o_vec[:2], ident.hidden(0.3)[:2] * 0.3)
    assert MLOSELM(product_config(bias_nodes=0)).W.size == 6


def test_first_sample_gives_the_persistence_prior():
    plant = AffinePlant(product_config())
    x, u, y = plant.simulate(3)
    ident = MLOSELM(plant.config)
    first = ident.step(0, x[0], u[0], y[0])
    model = first.model
    assert first.accepted and first.updated and not first.trained
    np.testing.assert_allclose(model.A, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(model.B, 0.0, atol=1e-12)
    np.testing.assert_allclose(model.C[2:], 0.0, atol=1e-12)
    np.testing.assert_allclose(model.D, 0.0, atol=1e-12)
    f, g = model.offsets
    np.testing.assert_allclose(f, 0.0, atol=1e-12)
    np.testing.assert_allclose(g[2:], plant.norm.normalize(y[0], index=[3, 4]), atol=1e-12)
    np.testing.assert_allclose(ident.P, 1000.0 * np.eye(8))
    forecast = predict(model, x[0], 5, u0=u[0])
    np.testing.assert_allclose(forecast.x[-1], x[0], rtol=1e-12)
    np.testing.assert_allclose(forecast.y[-1], np.r_[x[0], y[0]], rtol=1e-12)
    assert model.health.reasons == ('warming_up', 'low_excitation')
    assert not model.valid


# ------------------------------------------------------------------------------ identification
@pytest.mark.parametrize('method, forgetting, drift, tol_pct, tol', [
    ('none', 1.0, 2e-2, 1e-4, 2e-4), ('directional', 1.0, 2e-2, 1e-4, 2e-4),
    # forgetting keeps adapting to the newest samples: close, not exact (exponential
    # forgetting widens P in every direction by itself: without the output random walk)
    ('directional', 0.97, 2e-2, 1e-3, 1e-3), ('exponential', 0.999, 0.0, 1e-2, 5e-3)])
def test_identifies_a_plant_in_its_model_class(method, forgetting, drift, tol_pct, tol):
    config = product_config(prefilter_tau_s=0.0, linearization='frozen', delta_pct=0.0,
                            forgetting_method=method, forgetting=forgetting,
                            prior_variance=1e6, output_drift_variance=drift)
    plant = AffinePlant(config)
    x, u, y = plant.simulate(4000)
    ident = MLOSELM(config)
    results = run(ident, x, u, y)
    errors = np.array([np.abs(r.error_pct) for r in results[2000:]])
    assert errors.max() < tol_pct
    lo, hi = np.percentile(plant.norm.normalize(x[:, 0], index=[0]), [10, 90])
    for alpha in np.linspace(lo, hi, 5):
        model = ident.model_at(plant.norm.denormalize(alpha, index=0))
        truth = plant.coefficients(alpha)
        for got, want in zip((model.A, model.B, model.C[2:], model.D[2:], *model.offsets),
                             truth[:4] + (truth[4], np.r_[0.0, 0.0, truth[5]])):
            np.testing.assert_allclose(got, want, atol=tol)
    assert results[-1].model.valid, results[-1].model.health


def test_directional_forgetting_with_factor_one_is_plain_rls():
    config = product_config(prefilter_tau_s=0.0, delta_pct=0.0)
    x, u, y = AffinePlant(config).simulate(600)
    plain = MLOSELM(config.replace(forgetting_method='none'))
    directional = MLOSELM(config.replace(forgetting_method='directional', forgetting=1.0))
    run(plain, x, u, y)
    run(directional, x, u, y)
    np.testing.assert_allclose(directional.beta, plain.beta, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(directional.P, plain.P, rtol=1e-7, atol=1e-10)


def test_directional_forgetting_keeps_the_prior_in_unexcited_directions():
    p_mat = 10.0 * np.eye(3)
    phi = np.array([1.0, 0.0, 0.0])
    for _ in range(200):
        pk.update_directional(p_mat, phi, 0.9)
    assert p_mat[0, 0] < 1.0            # the excited direction is learned (and forgotten)
    np.testing.assert_allclose(p_mat[1:, 1:], 10.0 * np.eye(2))   # the others keep the prior
    plain = 10.0 * np.eye(3)
    for _ in range(200):
        pk.update_exponential(plain, phi, 0.9, 1e9)
    assert plain[1, 1] > 1e6            # exponential forgetting winds up unexcited directions


def test_output_covariance_without_drift_is_the_state_covariance():
    config = product_config(output_drift_variance=0.0)
    x, u, y = AffinePlant(config).simulate(1500)
    x, u, y = _noisy(x, 4), _noisy(u, 5), _noisy(y, 6)
    shared, drifting = MLOSELM(config), MLOSELM(config.replace(output_drift_variance=2e-2))
    run(shared, x, u, y)
    run(drifting, x, u, y)
    np.testing.assert_array_equal(shared.P_output, shared.P)   # one covariance, bit for bit
    # the random walk touches the output equation only: the state equation is the same
    nx = 2
    np.testing.assert_array_equal(drifting.beta[:, :nx], shared.beta[:, :nx])
    np.testing.assert_array_equal(drifting.P, shared.P)
    assert not np.allclose(drifting.P_output, drifting.P)
    # ... whose diagonal grows only up to the prior variance
    assert np.diag(drifting.P_output).max() <= config.prior_variance + 2e-2
    assert drifting.covariance_health()['output_positive_definite']


def test_output_drift_follows_an_output_change_faster():
    peaks = {}
    for drift in (0.0, 2e-2):
        config = product_config(warmup_samples=50, gate_sigma=0.0, output_drift_variance=drift)
        plant = AffinePlant(config)
        x, u, y = plant.simulate(900)
        ident = MLOSELM(config)
        run(ident, x, u, y)
        shifted = run(ident, x, u, y * 1.05, start=900)   # outputs 5 % up at once
        peaks[drift] = max(r.model.health.error_pct[2:].max() for r in shifted[:300])
    # the running a-priori error of P3 and T44 peaks at a third (measured 0.82 against 2.41 %)
    assert peaks[2e-2] < 0.5 * peaks[0.0], peaks


def test_efra_keeps_p_between_its_bounds_without_excitation():
    p_mat = 1.0 * np.eye(2)
    phi = np.array([1.0, 0.0])
    for _ in range(20000):
        pk.update_efra(p_mat, phi, 0.99, 0.5, 0.005, 0.005)
    eig = np.linalg.eigvalsh(p_mat)
    assert 0.0 < eig[0] and eig[-1] < 20.0    # bounded above although direction 2 is idle


def test_prefilter_leaves_a_linear_model_unchanged():
    config = product_config(prefilter_tau_s=0.5, delta_pct=0.0, forgetting_method='none',
                            prior_variance=1e6, gate_sigma=0.0)
    plant = AffinePlant(config, varying=False)
    x, u, y = plant.simulate(4000, hold=1)   # white input: excitation left after filtering
    ident = MLOSELM(config)
    run(ident, x, u, y)
    truth = plant.coefficients(0.0)
    model = ident.model
    np.testing.assert_allclose(model.A, truth[0], atol=5e-4)
    np.testing.assert_allclose(model.B, truth[1], atol=5e-4)
    np.testing.assert_allclose(model.offsets[0], truth[4], atol=5e-4)


def _smooth_run(n, noise, seed=7):
    """Slow sinusoids inside the synthetic ranges, times (1 + noise u), u uniform on [-1, 1]."""
    t = np.arange(n) * 0.02
    wave = np.sin(2 * np.pi * t / 20.0)
    rows = np.column_stack([90 + 5 * wave, 100 + 0.5 * wave, 0.1 + 0.02 * wave,
                            1150 + 100 * wave, 1000 + 80 * wave])
    rng = np.random.default_rng(seed)
    rows = rows * (1.0 + noise * rng.uniform(-1.0, 1.0, rows.shape))
    return rows[:, :2], rows[:, 2:3], rows[:, 3:]


@pytest.mark.parametrize('noise', [0.0, 0.0005, 0.002])
def test_noise_estimate_measures_the_sensor_noise(noise):
    ident = MLOSELM(product_config())
    run(ident, *_smooth_run(3000, noise))
    sigma_pct = noise / np.sqrt(3.0) * 100.0     # uniform on [-noise, noise]
    if noise:
        assert ident.noise_pct == pytest.approx(sigma_pct, rel=0.1)
    else:
        assert ident.noise_pct < 1e-3   # the sinusoids' own curvature
    assert MLOSELM(product_config(mode='paper', range_min=RANGES_MIN,
                                  range_max=RANGES_MAX)).noise_pct is None


def test_a_gated_spike_does_not_count_as_noise():
    # 10 % on P3 for one sample of noise-free data: gated, and kept out of the estimate
    x, u, y = _smooth_run(2000, 0.0)
    y = y.copy()
    y[1500, 0] *= 1.1
    ident = MLOSELM(product_config())
    results = run(ident, x, u, y)
    assert 'p3_kpa' in results[1500].gated
    assert ident.noise_pct < 1e-3


def test_adaptive_prefilter_time_constant_follows_the_noise():
    config = product_config(prefilter_tau_s=0.2, prefilter_noise_pct=0.05)
    settings = MLOSELM._product_settings(config)
    full = np.exp(-0.02 / 0.2)
    assert pk.adaptive_pole(0.0, settings) == 0.0
    assert pk.adaptive_pole(0.05, settings) == pytest.approx(full)
    assert pk.adaptive_pole(0.5, settings) == pytest.approx(full)
    assert pk.adaptive_pole(0.025, settings) == pytest.approx(np.exp(-0.02 / 0.1))


def test_adaptive_prefilter_filters_noisy_data_and_leaves_clean_data_alone():
    # Noisy data: the adaptive filter is the fixed one once the estimate is in (same models
    # after the start); clean data: no filter, the models of prefilter_tau_s = 0.
    noisy = _smooth_run(1500, 0.002)
    clean = _smooth_run(1500, 0.0)
    fixed = MLOSELM(product_config(prefilter_noise_pct=0.0))
    adaptive = MLOSELM(product_config())
    run(fixed, *noisy)
    run(adaptive, *noisy)
    assert adaptive.noise_pct > 0.05
    np.testing.assert_allclose(adaptive.model.A, fixed.model.A, atol=0.02)
    unfiltered = MLOSELM(product_config(prefilter_tau_s=0.0, prefilter_noise_pct=0.0))
    adaptive = MLOSELM(product_config())
    a = run(unfiltered, *clean)
    b = run(adaptive, *clean)
    # training starts after 25 noise estimates instead of at once; afterwards the filter's
    # pole is below 1e-10, so the filtered signals equal the raw ones
    assert not any(r.trained for r in b[:26]) and b[40].trained
    late = [abs(r.error_pct).max() for r in a[1000:]], [abs(r.error_pct).max() for r in b[1000:]]
    assert np.mean(late[1]) <= 1.5 * np.mean(late[0])
    fixed = run(MLOSELM(product_config(prefilter_noise_pct=0.0)), *clean)
    assert np.mean(late[1]) < np.mean([abs(r.error_pct).max() for r in fixed[1000:]])


def test_instrumental_variables_are_consistent_where_least_squares_is_biased():
    # y = 0.8 x + e with x measured with noise as large as its signal: least squares is
    # attenuated by var(x)/(var(x) + var(noise)); delayed regressors as instruments are not.
    rng = np.random.default_rng(5)
    n = 40000
    signal = np.zeros(n)
    for k in range(1, n):
        signal[k] = 0.98 * signal[k - 1] + 0.2 * rng.standard_normal()
    measured = signal + 0.9 * rng.standard_normal(n)
    target = 0.8 * signal + 0.05 * rng.standard_normal(n)
    p_ls, p_iv = 1e3 * np.eye(1), 1e3 * np.eye(1)
    beta_ls = beta_iv = 0.0
    for k in range(3, n):
        phi = np.array([measured[k]])
        gain = pk.update_plain(p_ls, phi)
        beta_ls += gain[0] * (target[k] - phi[0] * beta_ls)
        gain, _ = pk.update_iv(p_iv, phi, np.array([measured[k - 3]]), 1.0, 1e9, 0.0)
        beta_iv += gain[0] * (target[k] - phi[0] * beta_iv)
    attenuation = signal.var() / (signal.var() + 0.81)
    assert beta_ls == pytest.approx(0.8 * attenuation, rel=0.1)
    assert beta_iv == pytest.approx(0.8, rel=0.05)


def test_local_linearization_is_the_jacobian_of_the_identified_map():
    config = product_config(prefilter_tau_s=0.0)
    x, u, y = AffinePlant(config).simulate(1500)
    ident = MLOSELM(config)
    run(ident, x, u, y)
    model = ident.model
    start = ident._layout['zf_prev'][0]
    z_op = ident._memory[start:start + 3].copy()

    def f_map(z):
        return ident.regressor(z) @ ident.beta

    eps = 1e-6
    jac = np.column_stack([(f_map(z_op + eps * e) - f_map(z_op - eps * e)) / (2 * eps)
                           for e in np.eye(3)])
    np.testing.assert_allclose(model.A, jac[:2, :2], atol=1e-7)
    np.testing.assert_allclose(model.B, jac[:2, 2:], atol=1e-7)
    np.testing.assert_allclose(model.C[2:], jac[2:, :2], atol=1e-7)
    np.testing.assert_allclose(model.D[2:], jac[2:, 2:], atol=1e-7)
    f, g = model.offsets
    # the affine model equals the identified map at the operating point
    np.testing.assert_allclose(model.A @ z_op[:2] + model.B @ z_op[2:] + f, f_map(z_op)[:2],
                               atol=1e-12)
    np.testing.assert_allclose((model.C @ z_op[:2] + model.D @ z_op[2:] + g)[2:],
                               f_map(z_op)[2:], atol=1e-12)
    frozen = MLOSELM(config.replace(linearization='frozen'))
    run(frozen, x, u, y)
    assert not np.allclose(frozen.model.A, model.A)


# ------------------------------------------------------------------------------ health, gating
def test_health_tells_warm_up_error_and_instability():
    config = product_config(warmup_samples=50)
    plant = AffinePlant(config)
    x, u, y = plant.simulate(900)
    ident = MLOSELM(config)
    results = run(ident, x, u, y)
    assert 'warming_up' in results[40].model.health.reasons
    assert results[-1].model.valid, results[-1].model.health
    assert results[-1].model.health.error_pct.shape == (4,)
    # an A with spectral radius ~0.95 is unstable for a limit of 0.5
    strict = MLOSELM(config.replace(max_spectral_radius=0.5))
    assert 'unstable' in run(strict, x, u, y)[-1].model.health.reasons
    # a plant that changes abruptly (outputs 5 % up): gated as a sensor fault first ...
    shifted = run(ident, x, u, y * 1.05, start=900)
    assert all('sensor_fault' in r.model.health.reasons for r in shifted[1:50])
    # ... and without the gate the running a-priori error goes above its limit (20 %: the
    # output equation's random walk absorbs a 5 % change within the error's time constant)
    open_gate = MLOSELM(config.replace(gate_sigma=0.0))
    run(open_gate, x, u, y)
    shifted = run(open_gate, x, u, y * 1.2, start=900)
    assert any('error_high' in r.model.health.reasons for r in shifted[:200])
    assert shifted[-1].model.valid


def _noisy(values, seed):
    rng = np.random.default_rng(seed)
    return values * (1.0 + 0.002 * rng.uniform(-1.0, 1.0, values.shape))


@pytest.mark.parametrize('fault', ['offset', 'stuck'])
def test_in_range_sensor_faults_are_flagged_not_learned(fault):
    config = product_config()
    x, u, y = AffinePlant(config).simulate(3000, seed=8)
    x, u, y = _noisy(x, 1), _noisy(u, 2), _noisy(y, 3)
    clean = MLOSELM(config)
    reference = run(clean, x, u, y)
    faulty_y = y.copy()
    window = slice(1500, 1750)     # 5 s at 50 Hz, inside the ranges
    faulty_y[window, 0] = y[window, 0] * 0.7 if fault == 'offset' else y[1500, 0]
    assert not MLOSELM(config).normalizer.out_of_range(
        np.r_[x[1600], u[1600], faulty_y[1600]], config.range_margin)
    ident = MLOSELM(config)
    results = run(ident, x, u, faulty_y)
    gated = [k for k, r in enumerate(results) if 'p3_kpa' in r.gated]
    first = 1500 if fault == 'offset' else 1500 + config.stuck_samples
    assert gated and gated[0] <= first + 1 and gated[-1] == 1749
    assert len(gated) >= 1749 - first
    assert all(not r.trained for r in results[first + 1:1750])
    assert all('sensor_fault' in r.model.health.reasons for r in results[first + 1:1750])
    assert ident.counters()['gated'] == len([r for r in results if r.gated])
    # 10 s after the fault the P3 one-step a-priori error is back within 1.5x of the
    # fault-free run's (the fault was not learned)
    late = slice(2250, 3000)
    faulty_error = np.mean([abs(r.error_pct[2]) for r in results[late]])
    clean_error = np.mean([abs(r.error_pct[2]) for r in reference[late]])
    assert faulty_error <= 1.5 * clean_error


def test_no_gating_on_clean_or_noisy_data_without_faults():
    config = product_config()
    x, u, y = AffinePlant(config).simulate(3000, seed=9)
    for data in ((x, u, y), (_noisy(x, 4), _noisy(u, 5), _noisy(y, 6))):
        ident = MLOSELM(config)
        run(ident, *data)
        assert ident.counters()['gated'] == 0


# ------------------------------------------------------------------------------ engineering
@pytest.mark.parametrize('changes', [
    {'estimator': 'iv'},
    # the shipped estimator, turning to instrumental variables only after the restore (the
    # plant's steps read as noise): the trained-sample count must survive the state file
    {'estimator': 'auto', 'auto_iv_after': 900}])
def test_save_restore_continues_bit_identically(tmp_path, changes):
    config = product_config(**changes)
    x, u, y = AffinePlant(config).simulate(1400)
    reference, first = MLOSELM(config), MLOSELM(config)
    run(reference, x[:700], u[:700], y[:700])
    run(first, x[:700], u[:700], y[:700])
    path = tmp_path / 'state.npz'
    first.save(path)
    restored = MLOSELM.load(path)
    assert restored.counters() == reference.counters()
    np.testing.assert_array_equal(restored.model.A, reference.model.A)
    assert restored.model.health.reasons == reference.model.health.reasons
    np.testing.assert_array_equal(restored.model.health.error_pct,
                                  reference.model.health.error_pct)
    for k in range(700, 1400):
        a = reference.step(k, x[k], u[k], y[k])
        b = restored.step(k, x[k], u[k], y[k])
        np.testing.assert_array_equal(a.model.A, b.model.A)
        np.testing.assert_array_equal(a.model.g, b.model.g)
    np.testing.assert_array_equal(restored.P, reference.P)
    np.testing.assert_array_equal(restored.P_output, reference.P_output)
    assert np.max(np.abs(reference.P - reference.P.T)) > 0.0   # instrumental variables ran


@pytest.mark.parametrize('changes', [{}, {'estimator': 'auto', 'auto_iv_after': 300}])
def test_compiled_kernel_matches_its_python_execution(changes):
    config = product_config(**changes)
    x, u, y = AffinePlant(config).simulate(800)
    x, u, y = _noisy(x, 7), _noisy(u, 8), _noisy(y, 9)
    fast = MLOSELM(config.replace(backend='numba'))
    slow = MLOSELM(config.replace(backend='numpy'))
    for k in range(800):
        a, b = fast.step(k, x[k], u[k], y[k]), slow.step(k, x[k], u[k], y[k])
        assert (a.updated, a.gated, a.model.health.reasons) == (
            b.updated, b.gated, b.model.health.reasons)
    np.testing.assert_allclose(fast.beta, slow.beta, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fast.model.A, slow.model.A, rtol=1e-10, atol=1e-12)
    if changes:   # instrumental variables ran in both
        assert np.max(np.abs(slow.P - slow.P.T)) > 0.0


@pytest.mark.parametrize('changes, match', [
    ({'mode': 'robust'}, 'mode must be one of'),
    ({'forgetting_method': 'magic'}, 'forgetting_method'),
    ({'placement': 'grid'}, 'placement'),
    ({'estimator': 'tls'}, 'estimator'),
    ({'linearization': 'none'}, 'linearization'),
    ({'health_error_pct': [1.0, 2.0]}, 'health_error_pct must have 1 or 4'),
    ({'bias_nodes': -1}, 'bias_nodes'),
    ({'iv_delay': 0}, 'iv_delay'),
    ({'warmup_samples': 2.5}, 'warmup_samples must be an integer'),
    ({'prefilter_tau_s': -0.1}, 'prefilter_tau_s'),
    ({'prior_variance': 0.0}, 'prior_variance'),
    ({'output_drift_variance': -1e-3}, 'output_drift_variance'),
    ({'output_drift_variance': 2.0}, 'output_drift_variance'),
])
def test_bad_product_settings_are_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        product_config(**changes)


def noisy_soak(ident, n_samples, x, u, y, seed=11):
    """Drive ``ident`` with noisy repetitions of (x, u, y); yield P's health every 10^4."""
    n = len(x)
    rng = np.random.default_rng(seed)
    for k in range(n_samples):
        j = k % n
        noise = 1.0 + 0.002 * rng.uniform(-1.0, 1.0, 5)
        ident.step(k, x[j] * noise[:2], u[j] * noise[2:3], y[j] * noise[3:])
        if k % 10000 == 9999:
            yield k, ident.covariance_health()


@pytest.mark.slow
@pytest.mark.parametrize('method', ['directional', 'exponential'])
def test_p_stays_spd_and_bounded_over_a_million_samples(method):
    config = product_config(forgetting_method=method,
                            forgetting=0.97 if method == 'directional' else 0.995)
    x, u, y = AffinePlant(config).simulate(20000, seed=12)
    ident = MLOSELM(config)
    for k, health in noisy_soak(ident, 1_000_000, x, u, y):
        assert health['positive_definite'], (k, health)
        assert health['asymmetry'] <= 1e-9 * health['max_eig'], (k, health)
        assert health['trace'] <= max(config.p_trace_max, 8 * config.prior_variance) * (1 + 1e-9)
        assert health['output_positive_definite'], (k, health)
        assert health['output_asymmetry'] <= 1e-9 * health['output_max_eig'], (k, health)
    assert ident.n_updates > 900_000
    assert np.all(np.isfinite(ident.beta))


# ------------------------------------------------------------------------------ estimator auto
def _models(config, data):
    """Every model (A, B, C, D stacked) and the trained-sample count, sample by sample."""
    ident = MLOSELM(config)
    out, trained = [], []
    for k in range(data.n):
        result = ident.step(k, data.x_meas[k], data.u_meas[k], data.y_meas[k],
                            t_s=float(data.t_s[k]))
        model = result.model
        out.append(np.concatenate([m.ravel() for m in (model.A, model.B, model.C, model.D)]))
        trained.append(ident.n_trained)
    return np.array(out), np.array(trained)


def test_auto_estimator_is_least_squares_without_noise_and_iv_after_its_warm_up_with_it():
    from lpv_ident.evaluation.experiment import product_config as shipped
    from lpv_ident.evaluation.tuning import tuning_flight
    clean, _ = tuning_flight(1, False, 20.0)
    base = shipped(clean).replace(estimator='ls')
    ls_clean, _ = _models(base, clean)
    auto_clean, _ = _models(base.replace(estimator='auto'), clean)
    assert np.array_equal(ls_clean, auto_clean)          # noise-free: least squares
    noisy, _ = tuning_flight(1, True, 20.0)
    ls_noisy, trained = _models(base, noisy)
    auto = base.replace(estimator='auto', auto_iv_after=300)
    auto_noisy, _ = _models(auto, noisy)
    switch = int(np.argmax(trained >= 300))
    assert 0 < switch < noisy.n - 100
    assert np.array_equal(ls_noisy[:switch + 1], auto_noisy[:switch + 1])
    assert not np.array_equal(ls_noisy[switch + 2:], auto_noisy[switch + 2:])
    iv_noisy, _ = _models(base.replace(estimator='iv'), noisy)
    assert not np.array_equal(ls_noisy[:switch], iv_noisy[:switch])   # iv from the start


def test_auto_estimator_stays_bounded_with_heavy_noise():
    # 1 % noise (five times Table 1's): instrumental variables from the prior diverged in the
    # first seconds; after the least-squares warm-up the forecasts stay near the noise bound
    from lpv_ident.evaluation import experiment as ex
    data = ex.simulate_figure3(2000.0, True, 1.0, 31, 30.0)
    run_auto = ex.run_mlos_elm(data, ex.product_config(data).replace(estimator='auto'), 5,
                               ex.PRODUCT, (), ex.product_observer())
    errors = np.abs(run_auto.forecast - data.y_full_true) / data.y_full_true * 100.0
    assert np.nanmax(errors) < 2.0


def test_weak_instruments_fall_back_to_least_squares():
    # Noise-free steps held 9 samples, prefilter off: the measured-noise estimate reads about
    # 0.3 % and 'auto' turns to instrumental variables, whose instruments 10 samples older are
    # nearly uncorrelated with the regressors; without the guard the weights run away
    config = product_config(prefilter_tau_s=0.0, linearization='frozen', delta_pct=0.0,
                            prior_variance=1e6, output_drift_variance=2e-2, estimator='auto')
    plant = AffinePlant(config)
    x, u, y = plant.simulate(4000, hold=9)
    worst = {}
    for guard in (0.0, config.iv_guard):
        ident = MLOSELM(config.replace(iv_guard=guard))
        results = run(ident, x, u, y)
        assert ident.noise_pct > config.prefilter_noise_pct
        errors = [np.max(np.abs(r.error_pct)) for r in results[2000:] if r.trained]
        worst[guard] = (max(errors), ident.n_gated, ident.n_iv_weak)
        assert ident.n_iv_updates > 400   # unguarded: until its runaway is gated
    assert worst[0.0][0] > 10.0 or worst[0.0][1] > 100        # unguarded: diverged or gated
    assert worst[config.iv_guard][0] < 0.5 and worst[config.iv_guard][1] == 0
    assert worst[0.0][2] == 0 and worst[config.iv_guard][2] > 0   # counted where it acts


def test_iv_guard_makes_a_weak_instruments_update_least_squares():
    rng = np.random.default_rng(2)
    phi, zeta = rng.standard_normal(6), rng.standard_normal(6)
    zeta_strong = phi + 0.1 * zeta
    p0 = 10.0 * np.eye(6)
    p_ls = p0.copy()
    gain_ls, _ = pk.update_iv(p_ls, phi, phi, 0.999, 1e9, 0.0)
    p_weak = p0.copy()
    gain_weak, weak = pk.update_iv(p_weak, phi, zeta, 0.999, 1e9, 0.7)
    assert weak
    np.testing.assert_array_equal(gain_weak, gain_ls)
    np.testing.assert_array_equal(p_weak, p_ls)
    p_strong, p_plain = p0.copy(), p0.copy()
    gain_strong, weak = pk.update_iv(p_strong, phi, zeta_strong, 0.999, 1e9, 0.7)
    assert not weak
    np.testing.assert_array_equal(gain_strong,
                                  pk.update_iv(p_plain, phi, zeta_strong, 0.999, 1e9, 0.0)[0])
    assert not np.allclose(p_strong, p_ls)


def test_error_limit_rises_with_the_measured_noise():
    # 1 % noise: instrumental variables' a-priori errors (which, unlike least squares', do not
    # fit the noise) sit above the fixed 1 % limit; the limit of 3 noise sigmas keeps their
    # models valid, and the noise-free start of the flight is unaffected
    from lpv_ident.evaluation.experiment import product_config as shipped
    from lpv_ident.evaluation.tuning import tuning_flight
    data, _ = tuning_flight(1, True, 120.0, noise_pct=1.0)
    invalid, error_high = {}, {}
    for factor in (0.0, 3.0):
        ident = MLOSELM(shipped(data).replace(health_noise_factor=factor))
        reasons = []
        for k in range(data.n):
            result = ident.step(k, data.x_meas[k], data.u_meas[k], data.y_meas[k],
                                t_s=float(data.t_s[k]))
            reasons.append(result.model.health.reasons if result.model else ('none',))
        invalid[factor] = np.mean([bool(r) for r in reasons])
        error_high[factor] = np.mean(['error_high' in r for r in reasons])
        assert ident.noise_pct > 0.5   # sigma of 1 % uniform noise: 0.58 %
        # every update after the 500-sample warm-up is instrumental variables', and on the
        # engine no instrument is weak
        assert ident.n_iv_updates == ident.n_trained - 500 and ident.n_iv_weak == 0
    assert error_high[0.0] > 0.2 and error_high[3.0] < 0.5 * error_high[0.0]
    assert invalid[3.0] < invalid[0.0]
    with pytest.raises(ValueError, match='health_noise_factor'):
        product_config(health_noise_factor=-1.0)


def test_auto_estimator_settings_are_validated():
    with pytest.raises(ValueError, match='auto_iv_after'):
        product_config(estimator='auto', auto_iv_after=-1)
    with pytest.raises(ValueError, match='estimator'):
        product_config(estimator='tls')
    with pytest.raises(ValueError, match='iv_guard'):
        product_config(iv_guard=1.5)
