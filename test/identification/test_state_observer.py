"""Tests for lpv_ident.identification.state_observer: the filtered start state of forecasts."""

from lpv_ident.evaluation.experiment import MEASURED_START, PRODUCT, product_config, run_mlos_elm
from lpv_ident.evaluation.tuning import tuning_flight
from lpv_ident.identification.lpv_model import PhysicalLPVModel
from lpv_ident.identification.state_observer import StateObserver
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

NOISE = 0.002   # relative, uniform: the evaluation's 0.2 % sensors
SIGMA_PCT = 100 * NOISE / np.sqrt(3)

# An engine-like plant in physical units: ng [%], np [%], fuel [kg/s], P3 [kPa], T44 [K].
PLANT = PhysicalLPVModel(
    A=np.array([[0.96, 0.0], [0.004, 0.995]]), B=np.array([[40.0], [2.0]]),
    C=np.array([[1.0, 0.0], [0.0, 1.0], [12.0, 0.0], [6.0, 1.0]]),
    D=np.array([[0.0], [0.0], [300.0], [900.0]]),
    f=np.array([0.96 * 4 - 4.0 + 4.0 - 40.0 * 0.09 + 0.04 * 90, 0.5 - 0.004 * 90 - 0.2]),
    g=np.array([0.0, 0.0, -600.0, 300.0]))


def simulate(n=3000, seed=0, noise=NOISE, plant=PLANT):
    """Return true and measured x, u, y of PLANT under a slow fuel sway about 0.09 kg/s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.02
    u = (0.09 + 0.01 * np.sin(0.6 * t) + 0.004 * np.sin(2.3 * t))[:, None]
    x = np.empty((n, 2))
    x[0] = [90.0, 100.0]
    for _ in range(500):   # settle
        x[0] = plant.A @ x[0] + plant.B @ u[0] + plant.f
    for k in range(1, n):
        x[k] = plant.A @ x[k - 1] + plant.B @ u[k - 1] + plant.f
    y = np.array([plant.C @ x[k] + plant.D @ u[k] + plant.g for k in range(n)])[:, 2:]

    def measure(v):
        return v * (1 + noise * rng.uniform(-1, 1, v.shape))
    return x, u, y, measure(x), measure(u), measure(y)


def run_observer(model, x_m, u_m, y_m, **kwargs):
    observer = StateObserver(2, 1, 2, **kwargs)
    return observer, np.array([observer.update(model, x_m[k], u_m[k], y_m[k])
                               for k in range(len(x_m))])


def test_noise_free_measurements_pass_unchanged():
    _, _, _, x_m, u_m, y_m = simulate(n=800, noise=0.0)
    observer, estimate = run_observer(PLANT, x_m, u_m, y_m)
    np.testing.assert_allclose(estimate, x_m, rtol=1e-7)
    assert observer.n_restarts == 0


def test_before_the_noise_is_known_the_estimate_averages_instead_of_copying():
    # The identifier's persistence prior (A = I, B = 0, f = 0): for a still engine the best
    # start, whatever the noise, is the mean of the samples so far.
    persistence = PhysicalLPVModel(A=np.eye(2), B=np.zeros((2, 1)), C=PLANT.C,
                                   D=np.zeros((4, 1)), f=np.zeros(2), g=np.zeros(4))
    rng = np.random.default_rng(3)
    x_m = np.array([90.0, 100.0]) * (1 + NOISE * rng.uniform(-1, 1, (3, 2)))
    observer = StateObserver(2, 1, 2)
    estimates = [observer.update(persistence, x_m[k], [0.09], PLANT.C[2:] @ x_m[k])
                 for k in range(3)]
    np.testing.assert_array_equal(estimates[0], x_m[0])
    np.testing.assert_allclose(estimates[1], x_m[:2].mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(estimates[2], x_m.mean(axis=0), rtol=1e-12)
    # On the plant's own model, over many noise realizations, the first samples' estimates
    # are closer to the truth than the measurements they come from.
    x, u, y, _, _, _ = simulate(n=3, noise=0.0)
    errors = []
    for seed in range(200):
        rng = np.random.default_rng(seed)
        x_m, u_m, y_m = (v * (1 + NOISE * rng.uniform(-1, 1, v.shape)) for v in (x, u, y))
        observer = StateObserver(2, 1, 2)
        est = np.array([observer.update(PLANT, x_m[k], u_m[k], y_m[k]) for k in range(3)])
        errors.append((np.abs(est[1:] - x[1:]).mean(), np.abs(x_m[1:] - x[1:]).mean()))
    filtered, measured = np.mean(errors, axis=0)
    assert filtered < 0.8 * measured, (filtered, measured)


def test_noisy_measurements_filtered_well_below_the_sensor_noise():
    x, _, _, x_m, u_m, y_m = simulate()
    observer, estimate = run_observer(PLANT, x_m, u_m, y_m)
    rms_meas = np.sqrt(np.mean(((x_m - x) / x) ** 2, axis=0))
    rms_filtered = np.sqrt(np.mean(((estimate[500:] - x[500:]) / x[500:]) ** 2, axis=0))
    assert np.all(rms_filtered < 0.3 * rms_meas), (rms_filtered, rms_meas)
    # The sensor noise estimate (percent sigma of every measured state and output).
    np.testing.assert_allclose(observer.noise_pct, SIGMA_PCT, rtol=0.15)


def test_a_wrong_model_still_tracks_the_state():
    # The model's fuel gain is 30 % low: covariance matching raises Q until the filter follows.
    x, _, _, x_m, u_m, y_m = simulate()
    wrong = PhysicalLPVModel(PLANT.A, 0.7 * PLANT.B, PLANT.C, PLANT.D, PLANT.f + 0.3 * 40 * 0.09
                             * np.array([1.0, 0.05]), PLANT.g)
    _, estimate = run_observer(wrong, x_m, u_m, y_m)
    _, stiff = run_observer(wrong, x_m, u_m, y_m, matching_samples=10**6, process_floor=0.01)
    error = np.abs(estimate[500:, 0] - x[500:, 0]) / x[500:, 0]
    error_stiff = np.abs(stiff[500:, 0] - x[500:, 0]) / x[500:, 0]
    assert error.max() < 3 * NOISE, error.max()
    assert error.max() < 0.5 * error_stiff.max()


def test_restart_and_bad_input():
    _, _, _, x_m, u_m, y_m = simulate(n=50)
    observer, _ = run_observer(PLANT, x_m[:40], u_m[:40], y_m[:40])
    before = observer.x.copy()
    for bad in ({'x_meas': [np.nan, 100.0]}, {'x_meas': [90.0]}, {'u': [0.1, 0.2]},
                {'y_meas': [1.0, np.inf]}):
        args = {'x_meas': x_m[40], 'u': u_m[40], 'y_meas': y_m[40]}
        args.update(bad)
        with pytest.raises(InputError):
            observer.update(PLANT, **args)
        np.testing.assert_array_equal(observer.x, before)
    short = PhysicalLPVModel(PLANT.A, PLANT.B, PLANT.C[:3], PLANT.D[:3], PLANT.f, PLANT.g[:3])
    with pytest.raises(InputError, match='observer needs'):
        observer.update(short, x_m[40], u_m[40], y_m[40])
    np.testing.assert_array_equal(observer.update(PLANT, x_m[41], u_m[41], y_m[41],
                                                  restart=True), x_m[41])
    assert observer.n_restarts == 1
    # A model that overflows: the filter starts again from the measurement, counted.
    huge = PhysicalLPVModel(1e300 * PLANT.A, PLANT.B, PLANT.C, PLANT.D, PLANT.f, PLANT.g)
    observer.update(huge, x_m[42], u_m[42], y_m[42])
    np.testing.assert_array_equal(observer.update(PLANT, x_m[43], u_m[43], y_m[43]), x_m[43])
    assert observer.n_restarts == 2
    for bad in ({'matching_samples': 0}, {'matching_samples': 2.5},
                {'process_floor': -0.1}, {'process_floor': np.nan}):
        with pytest.raises(InputError):
            StateObserver(2, 1, 2, **bad)


def test_filtered_start_on_a_noisy_simulator_flight():
    # A tuning flight (not a reported case), 60 s: the k+5 forecasts of the same product-mode
    # models from the filtered state against those from the measured state.
    data, _ = tuning_flight(1, True, duration_s=60.0)
    run = run_mlos_elm(data, product_config(data), 5, PRODUCT, (),
                       StateObserver(2, 1, 2))
    truth = data.y_full_true
    mask = np.all(np.isfinite(run.forecast), axis=1)

    def mean_error(rows):
        return np.mean(np.abs(rows[mask] - truth[mask]) / truth[mask], axis=0) * 100
    filtered, measured = mean_error(run.forecast), mean_error(run.variants[MEASURED_START])
    assert np.all(filtered < measured)
    assert filtered[2] < 0.4 * measured[2], (filtered, measured)   # P3


def test_the_output_disturbance_takes_up_a_wrong_output_equation():
    # The model's P3 offset is 1 % high and its T44 fuel term 20 % low: the disturbance
    # estimate takes up the difference, so the forecast outputs are right again.
    x, u, y, x_m, u_m, y_m = simulate()
    g = PLANT.g + np.array([0.0, 0.0, 0.01 * y[:, 0].mean(), 0.0])
    d = PLANT.D * np.array([[1.0], [1.0], [1.0], [0.8]])
    wrong = PhysicalLPVModel(PLANT.A, PLANT.B, PLANT.C, d, PLANT.f, g)
    observer = StateObserver(2, 1, 2)
    offsets = []
    for k in range(len(x)):
        observer.update(wrong, x_m[k], u_m[k], y_m[k])
        offsets.append(observer.disturbance)
    truth = y - (np.stack([wrong.C[2:] @ x[k] + wrong.D[2:] @ u[k] + wrong.g[2:]
                           for k in range(len(x))]))
    error = np.abs(np.array(offsets)[500:] - truth[500:]) / y[500:]
    assert np.all(error.mean(axis=0) < 0.3 * NOISE), error.mean(axis=0)
    # Without noise the disturbance is the present residual (within 0.001 % of the output;
    # the signals' curvature reads as a little noise).
    _, u, y, x_m, u_m, y_m = simulate(n=200, noise=0.0)
    observer = StateObserver(2, 1, 2)
    for k in range(200):
        observer.update(wrong, x_m[k], u_m[k], y_m[k])
        residual = y[k] - (wrong.C[2:] @ x_m[k] + wrong.D[2:] @ u_m[k] + wrong.g[2:])
        if k >= 20:
            assert np.all(np.abs(observer.disturbance - residual) < 1e-5 * y[k])
    observer.reset()
    np.testing.assert_array_equal(observer.disturbance, np.zeros(2))


def run_faulty(y_m, x_m, u_m, **kwargs):
    """Run the observer on PLANT; return it and the state estimates."""
    observer = StateObserver(2, 1, 2, **kwargs)
    return observer, np.array([observer.update(PLANT, x_m[k], u_m[k], y_m[k])
                               for k in range(len(x_m))])


def test_a_faulty_sensor_is_left_out_not_followed():
    x, u, y, x_m, u_m, y_m = simulate()
    _, clean = run_faulty(y_m, x_m, u_m)
    base_error = np.abs(clean[1000:1200, 0] - x[1000:1200, 0]).max()
    for kind in ('offset', 'stuck'):
        faulty = y_m.copy()
        faulty[1000:1200, 0] = 0.7 * y_m[1000:1200, 0] if kind == 'offset' else y_m[1000, 0]
        observer, estimate = run_faulty(faulty, x_m, u_m)
        expected_gated = 200 if kind == 'offset' else 200 - 50   # stuck: after 50 repeats
        assert observer.n_gated[2] == expected_gated, (kind, observer.n_gated)
        assert observer.n_gated[[0, 1, 3]].sum() == 0
        # The state does not follow the faulty P3 (a little more error while it is out)...
        error = np.abs(estimate[1000:1200, 0] - x[1000:1200, 0]).max()
        assert error < 3 * base_error + 0.2 * NOISE * x[1000, 0], (kind, error, base_error)
        # ...nor does the disturbance added to the P3 forecast, and it is over afterwards.
        _, ungated = run_faulty(faulty, x_m, u_m, gate_sigma=0.0)
        assert np.abs(estimate[1000:1200, 0] - x[1000:1200, 0]).max() <= np.abs(
            ungated[1000:1200, 0] - x[1000:1200, 0]).max()
        np.testing.assert_allclose(estimate[1600:], clean[1600:], rtol=2 * NOISE)


def test_a_lasting_change_is_accepted_after_the_release_time_and_a_still_source_is_no_fault():
    x, u, y, x_m, u_m, y_m = simulate(n=1500)
    faulty = y_m.copy()
    faulty[600:, 0] *= 0.9   # recalibrated, for good
    observer, _ = run_faulty(faulty, x_m, u_m)
    assert observer.n_gated[2] == 500   # then taken as real
    assert not observer.gated.any()
    # Every signal repeating (a source at rest, a paused simulation) is not a stuck sensor.
    still = StateObserver(2, 1, 2)
    for k in range(300):
        j = min(k, 100)
        still.update(PLANT, x_m[j], u_m[j], y_m[j])
    assert still.n_gated.sum() == 0
    observer, _ = run_faulty(faulty, x_m, u_m, gate_sigma=0.0)
    assert observer.n_gated.sum() == 0
