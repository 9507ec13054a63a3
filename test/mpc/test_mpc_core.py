"""Tests of the LTV-MPC core on a known LTI plant (lpv_ident.mpc.ltv_mpc, no rclpy)."""

from dataclasses import replace
from pathlib import Path

from lpv_ident.identification.lpv_model import LPVModel, PhysicalLPVModel
from lpv_ident.mpc.ltv_mpc import (as_physical, GPS_PER_KGPS, LTVMPC, MPCConfig, NODE_NAME,
                                   plausibility)
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.validation import InputError
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
X0 = np.array([91.5, 100.0])
U0 = 0.053
Y0 = np.array([91.5, 100.0, 1100.0, 870.0])
TIGHT = {'eps_abs': 1e-9, 'eps_rel': 1e-9, 'max_iter': 100000}


def plant(a_np=0.99, b_np=2.5, b_ng=8.0, radius_ng=0.9) -> PhysicalLPVModel:
    """Return an engine-like LTI model trimmed at (X0, U0, Y0): x = [ng, np], u = wf."""
    A = np.array([[radius_ng, 0.0], [0.03, a_np]])
    B = np.array([[b_ng], [b_np]])
    C = np.vstack([np.eye(2), [[10.0, 0.0], [5.0, 0.0]]])
    D = np.array([[0.0], [0.0], [4000.0], [2000.0]])
    f = X0 - A @ X0 - B[:, 0] * U0
    g = Y0 - C @ X0 - D[:, 0] * U0
    return PhysicalLPVModel(A, B, C, D, f, g)


def controller(model=None, **changes) -> LTVMPC:
    """Return an LTVMPC on ``model`` (default :func:`plant`) with config changes."""
    mpc = LTVMPC(MPCConfig(**changes))
    mpc.set_model(plant() if model is None else model, 0.0)
    return mpc


def simulate(model: PhysicalLPVModel, x0, u_seq, u_applied, delay=1):
    """Return (states x(k+d+1..), outputs y(k+d..)) for the input sequence ``u_seq``."""
    x = np.asarray(x0, dtype=float)
    for _ in range(delay):
        x, _ = model.step(x, [u_applied])
    states, outputs = [], []
    for u in u_seq:
        x_next, y = model.step(x, [u])
        outputs.append(y)
        states.append(x_next)
        x = x_next
    return np.array(states), np.array(outputs)


def test_prediction_matches_simulation():
    mpc = controller()
    rng = np.random.default_rng(3)
    x = X0 + [0.2, -0.1]
    gains, const = mpc.prediction(x, U0)
    du = rng.normal(0.0, 0.5, mpc.config.horizon)          # g/s
    u_seq = U0 + np.cumsum(du) / GPS_PER_KGPS
    states, outputs = simulate(plant(), x, u_seq, U0)
    predicted = const + np.einsum('ijk,k->ij', gains, du)
    np.testing.assert_allclose(predicted[:, :2], states, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(predicted[:, 2:], outputs, rtol=1e-12, atol=1e-7)


def test_unconstrained_qp_equals_least_squares():
    """Small error, no limit active: the OSQP moves equal the regularized least squares."""
    mpc = controller(**TIGHT)
    x = X0 - [0.0, 0.02]
    result = mpc.step(0.0, x, Y0 - [0.0, 0.02, 0.0, 0.0], U0)
    assert result.status == 'ok'
    cfg, n = mpc.config, mpc.config.horizon
    # Independent build: np response to each unit move by simulation.
    base, _ = simulate(plant(), x, np.full(n, U0), U0)
    columns = []
    for j in range(n):
        du = np.zeros(n)
        du[j] = 1.0
        states, _ = simulate(plant(), x, U0 + np.cumsum(du) / GPS_PER_KGPS, U0)
        columns.append(states[:, 1] - base[:, 1])
    G = np.array(columns).T
    weights = np.full(n, cfg.q_np)
    weights[-1] *= cfg.terminal_weight
    lhs = np.vstack([np.sqrt(weights)[:, None] * G, np.sqrt(cfg.r_du) * np.eye(n)])
    rhs = np.concatenate([-np.sqrt(weights) * (base[:, 1] - cfg.np_ref_pct), np.zeros(n)])
    expected = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    assert np.max(np.abs(expected)) < cfg.du_max_gps        # really unconstrained
    np.testing.assert_allclose(mpc.z[:n], expected, rtol=1e-4, atol=2e-5)   # g/s
    np.testing.assert_allclose(result.command_kgps, U0 + expected[0] / GPS_PER_KGPS, atol=5e-8)
    np.testing.assert_allclose(result.slack, 0.0, atol=1e-7)


@pytest.mark.parametrize('np_error, sign', [(-0.3, 1.0), (0.3, -1.0)])
def test_command_moves_against_the_error(np_error, sign):
    mpc = controller()
    result = mpc.step(0.0, X0 + [0.0, np_error], Y0 + [0.0, np_error, 0.0, 0.0], U0)
    assert result.status == 'ok'
    assert sign * (result.command_kgps - U0) > 0.0


def test_rate_and_absolute_fuel_limits_bind():
    # Large np deficit: the controller wants much more fuel than one move allows.
    mpc = controller(wf_rate_max_kgps_per_s=0.05)
    result = mpc.step(0.0, X0 - [0.0, 2.0], Y0 - [0.0, 2.0, 0.0, 0.0], U0)
    du_max = 0.05 * mpc.config.sample_period_s
    np.testing.assert_allclose(result.command_kgps - U0, du_max, rtol=1e-2)
    assert np.all(np.abs(mpc.z[:mpc.config.horizon]) <= mpc.config.du_max_gps * (1 + 1e-2))
    mpc = controller(wf_max_kgps=U0 + 0.0005)
    result = mpc.step(0.0, X0 - [0.0, 2.0], Y0 - [0.0, 2.0, 0.0, 0.0], U0)
    assert result.command_kgps <= U0 + 0.0005 + 1e-9
    u_plan = U0 + np.cumsum(mpc.z[:mpc.config.horizon]) / GPS_PER_KGPS
    assert np.all(u_plan <= U0 + 0.0005 + 5e-6)


def test_t44_soft_limit_binds():
    """T44 limit a few kelvin above the present value: more fuel is capped by the limit."""
    x, y = X0 - [0.0, 1.0], Y0 - [0.0, 1.0, 0.0, 0.0]
    free = controller(**TIGHT).step(0.0, x, y, U0)
    limit = Y0[3] + 3.0
    mpc = controller(t44_max_k=limit, **TIGHT)
    bound = mpc.step(0.0, x, y, U0)
    assert bound.status == 'ok'
    assert bound.command_kgps < free.command_kgps
    n = mpc.config.horizon
    gains, const = mpc.prediction(x, U0)
    t44_pred = const[:, 5] + gains[:, 5, :] @ mpc.z[:n]
    assert np.max(t44_pred) > limit - 0.5                     # the limit is active ...
    assert np.max(t44_pred) < limit + 0.01                    # ... and respected
    np.testing.assert_allclose(bound.slack, 0.0, atol=1e-6)


def test_soft_limit_keeps_the_qp_feasible():
    """T44 far above its limit, beyond what the fuel moves can reach: solved with a slack."""
    mpc = controller(t44_max_k=Y0[3] - 50.0, wf_rate_max_kgps_per_s=0.1)
    result = mpc.step(0.0, X0, Y0, U0)
    assert result.status == 'ok'
    assert result.slack[2] > 0.5                               # percent of the limit
    assert result.command_kgps < U0                            # fuel cut to cool down


def test_warm_start_gives_the_cold_solution():
    rng = np.random.default_rng(7)
    warm = LTVMPC(MPCConfig(**TIGHT), warm_start=True)
    cold = LTVMPC(MPCConfig(**TIGHT), warm_start=False)
    x, u = X0.copy(), U0
    model = plant()
    for k in range(15):
        variant = replace(model, A=model.A * (1.0 + 0.002 * rng.standard_normal((2, 2))))
        for mpc in (warm, cold):
            mpc.set_model(variant, 0.02 * k)
        y = np.concatenate([x, Y0[2:]])
        a = warm.step(0.02 * k, x, y, u)
        b = cold.step(0.02 * k, x, y, u)
        assert a.status == b.status == 'ok'
        np.testing.assert_allclose(a.command_kgps, b.command_kgps, rtol=1e-6, atol=1e-9)
        x, _ = model.step(x, [u])
        x = x + [0.0, 0.05 * rng.standard_normal()]
        u = a.command_kgps


def test_warm_start_keeps_one_solver():
    mpc = controller()
    mpc.step(0.0, X0, Y0, U0)
    solver = mpc._solver
    mpc.set_model(replace(plant(), B=plant().B * 1.1), 0.02)
    mpc.step(0.02, X0, Y0, U0)
    assert mpc._solver is solver


def unstable():
    return plant(a_np=1.2)


def non_finite():
    model = plant()
    A = model.A.copy()
    A[0, 1] = np.nan
    return replace(model, A=A)


def wrong_sign():
    return plant(b_np=-5.0, b_ng=-1.0)


@pytest.mark.parametrize('make, status', [(non_finite, 'non_finite_model'),
                                          (unstable, 'unstable_model'),
                                          (wrong_sign, 'implausible_gain')])
def test_fallback_holds_the_last_safe_command(make, status):
    mpc = controller(release_after_s=0.1)
    first = mpc.step(0.0, X0 - [0.0, 0.1], Y0, U0)
    assert first.status == 'ok' and first.command_kgps > U0
    assert mpc.set_model(make(), 0.02) == status
    held = mpc.step(0.02, X0, Y0, first.command_kgps + 0.001)
    assert held.status == status and held.fallback
    assert held.command_kgps == first.command_kgps
    assert mpc.step(0.08, X0, Y0, U0).command_kgps == first.command_kgps
    released = mpc.step(0.14, X0, Y0, U0)
    assert released.command_kgps is None and 'released' in released.detail
    assert mpc.counts[status] == 3 and mpc.counts['released'] == 1
    # A plausible model again: back to solving, from the measured fuel flow.
    mpc.set_model(plant(), 0.16)
    assert mpc.step(0.16, X0, Y0, U0).status == 'ok'


def test_fallback_on_model_timeout_and_without_model():
    mpc = LTVMPC(MPCConfig(model_timeout_s=0.1))
    result = mpc.step(0.0, X0, Y0, U0)
    assert result.status == 'no_model' and result.command_kgps == U0
    mpc.set_model(plant(), 0.0)
    assert mpc.step(0.06, X0, Y0, U0).status == 'ok'
    late = mpc.step(0.2, X0, Y0, U0)
    assert late.status == 'model_timeout' and 'old' in late.detail


def test_qp_failure_falls_back():
    mpc = controller(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    result = mpc.step(0.0, X0 - [0.0, 0.5], Y0, U0)
    assert result.status == 'qp_failed' and result.command_kgps == U0


def test_plausibility_reports_the_radius():
    status, detail = plausibility(unstable(), MPCConfig())
    assert status == 'unstable_model' and '1.2' in detail
    assert plausibility(plant(), MPCConfig()) == ('ok', '')


@pytest.mark.parametrize('changes, match', [
    ({'horizon': 1}, 'horizon'),
    ({'horizon': 20.5}, 'horizon must be an integer'),
    ({'input_delay_samples': 2}, 'input_delay_samples'),
    ({'q_np': 0.0}, 'q_np'),
    ({'r_du': -1.0}, 'r_du'),
    ({'wf_max_kgps': 0.01}, 'wf_max_kgps'),
    ({'wf_rate_max_kgps_per_s': 0.0}, 'wf_rate_max_kgps_per_s'),
    ({'t44_max_k': float('nan')}, 't44_max_k must be finite'),
    ({'disturbance_gain': 1.5}, 'disturbance_gain'),
    ({'ng_disturbance_gain': -0.1}, 'ng_disturbance_gain'),
    ({'output_disturbance_gain': 2.0}, 'output_disturbance_gain'),
    ({'max_spectral_radius': 0.1}, 'max_spectral_radius'),
    ({'check_gain_signs': 'yes'}, 'check_gain_signs'),
    ({'terminal_weight': 0.5}, 'terminal_weight'),
    ({'input_source': 'sensor'}, 'input_source must be one of'),
    ({'state_estimate': 'kalman'}, 'state_estimate must be one of'),
    ({'load_inertia_kgm2': -0.5}, 'load_inertia_kgm2'),
    ({'np_rated_rpm': 0.0}, 'np_rated_rpm'),
    ({'r_du': '1e-3'}, 'r_du must be a number'),
])
def test_config_rejects_bad_values(changes, match):
    with pytest.raises(InputError, match=match):
        MPCConfig(**changes)


def test_config_yaml_is_the_default_and_unknown_keys_fail():
    node_only = ('diagnostics_period_s',)
    path = REPO / 'config' / 'mpc_controller.yaml'
    assert MPCConfig.from_yaml(path, ignore=node_only) == MPCConfig()
    params = load_ros_parameters(path, NODE_NAME)
    assert set(params) - set(MPCConfig.field_names()) == set(node_only)
    with pytest.raises(InputError, match='unknown mpc_controller parameter'):
        MPCConfig.from_dict({'horizn': 10})


def test_config_file_reads_exponents_without_a_dot_as_numbers_and_refuses_quoted_ones(
        tmp_path):
    # YAML 1.1 (PyYAML) reads `1e-2` as a string; rcl, which reads the same file for the
    # node, as a double. The loader follows rcl, and a quoted number is refused, not kept.
    path = tmp_path / 'mpc.yaml'
    path.write_text('mpc_controller:\n  ros__parameters:\n    r_du: 1e-2\n'
                    '    max_spectral_radius: 1.1E+0\n')
    config = MPCConfig.from_yaml(path)
    assert config.r_du == 0.01 and type(config.r_du) is float
    assert config.max_spectral_radius == 1.1
    path.write_text('mpc_controller:\n  ros__parameters:\n    r_du: "1e-2"\n')
    with pytest.raises(InputError, match="r_du must be a number, got '1e-2'"):
        MPCConfig.from_yaml(path)


@pytest.mark.parametrize('args, match', [
    ((0.0, [1.0], Y0, U0), 'x must have shape'),
    ((0.0, X0, Y0[:3], U0), 'y must have shape'),
    ((0.0, X0, Y0, float('nan')), 'u_meas must be finite'),
    ((0.0, [np.inf, 100.0], Y0, U0), 'x must be finite'),
])
def test_step_rejects_bad_measurements(args, match):
    with pytest.raises(InputError, match=match):
        controller().step(*args)


def test_as_physical_checks_shapes():
    with pytest.raises(InputError, match='B must have shape'):
        as_physical(replace(plant(), B=np.ones((2, 2))))
    assert controller().set_model(replace(plant(), B=np.ones(3)), 0.0) == 'invalid_model'


def test_reject_model_drops_the_model():
    mpc = controller()
    assert mpc.reject_model('bad layout') == 'invalid_model'
    result = mpc.step(0.0, X0, Y0, U0)
    assert result.status == 'invalid_model' and 'bad layout' in result.detail
    with pytest.raises(InputError, match='status must be one of'):
        mpc.reject_model('x', 'broken')


def test_disturbance_estimate_makes_the_prediction_offset_free():
    """A constant unmodelled np drift: after two samples the estimate equals it."""
    mpc = controller(state_estimate='measured')      # w_hat from the measured states
    drift = 0.01                                   # % per sample the model does not know
    x, u = X0.copy(), U0
    for k in range(3):
        command = mpc.step(0.02 * k, x, np.concatenate([x, Y0[2:]]), u).command_kgps
        x, _ = plant().step(x, [u])                # sample k's fuel; the command is k+1's
        x, u = x + [0.0, drift], command
    np.testing.assert_allclose(mpc.w_hat, [0.0, drift], atol=1e-12)


def noisy_loop(steps: int = 600, seed: int = 7, fuel_noise: bool = True, late_every: int = 0,
               **changes):
    """
    Close the loop on :func:`plant` with 0.2 % noise on every measurement.

    The fuel flow's reading is noisy after the first sample too, unless ``fuel_noise`` is
    False (the same draws either way). Every ``late_every``-th command (0: none) comes late:
    the plant applies the one before for another sample. The model is offered every sample,
    as the identifier does; a load step of -0.3 % np at sample 100 (what the model does not
    know). Returns (controller, true np, commands, the np each prediction started from).
    """
    mpc = controller(**{'r_du': 10.0, **changes})
    rng = np.random.default_rng(seed)
    model = plant()
    x, u = X0.copy(), U0
    nps, commands, starts = [], [], []
    for k in range(steps):
        y = model.step(x, [u])[1]
        noise = 0.002 * rng.standard_normal(5)
        mpc.set_model(model, 0.02 * k)
        result = mpc.step(0.02 * k, x * (1 + noise[:2]), y * (1 + noise[:4]),
                          u * (1 + noise[4] * (fuel_noise and k > 0)))
        nps.append(x[1])
        commands.append(result.command_kgps)
        starts.append(mpc.last_start[0][1])
        x = model.step(x, [u])[0] + ([0.0, -0.3 * (1 - 0.99)] if k >= 100 else 0.0)
        if not late_every or k % late_every:
            u = result.command_kgps
    return mpc, np.array(nps), np.array(commands), np.array(starts)


def test_the_applied_fuel_is_the_last_command_not_the_noisy_sensor():
    """With input_source 'command' the fuel sensor's noise does not reach the commands."""
    for start in ('filtered', 'measured'):
        _, _, commands, _ = noisy_loop(state_estimate=start)
        _, _, clean, _ = noisy_loop(fuel_noise=False, state_estimate=start)
        np.testing.assert_array_equal(commands, clean)
    # A light move weight drives the moves to the rate limit; the limit holds on what is
    # sent only when the increments start from the command (not from the noisy reading):
    # from the measured start, whose noise makes every move large.
    limit = MPCConfig().du_max_gps / GPS_PER_KGPS * (1 + 1e-9)
    _, _, fast, _ = noisy_loop(r_du=1e-3, state_estimate='measured')
    _, _, fast_measured, _ = noisy_loop(r_du=1e-3, input_source='measured',
                                        state_estimate='measured')
    assert np.max(np.abs(np.diff(fast))) <= limit
    assert np.sum(np.abs(np.diff(fast_measured)) > limit) > 50


def test_a_late_command_is_recognised_not_replaced_by_the_noisy_sensor():
    """
    Every 7th command comes late (moves of several percent a sample, ``r_du`` 1e-3).

    The measured fuel flow then matches the command before the last: the controller takes
    that one as applied instead of falling back to the noisy measurement (with only the last
    command remembered, as before, such samples were mismatches).
    """
    mpc = noisy_loop(r_du=1e-3, late_every=7)[0]
    assert mpc.n_input_mismatches == 0
    assert mpc.n_late_commands > 50                      # of 85 late ones in 600 samples
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr('lpv_ident.mpc.ltv_mpc.RECENT_COMMANDS', 1)
        assert noisy_loop(r_du=1e-3, late_every=7)[0].n_input_mismatches > 50


def test_the_applied_fuel_is_measured_again_after_a_release():
    mpc = controller(release_after_s=0.0)
    assert mpc.step(0.0, X0, Y0, U0).status == 'ok'
    mpc.reject_model('gone')
    assert mpc.step(0.02, X0, Y0, U0).command_kgps is None     # released
    assert mpc.command_kgps is None
    mpc.set_model(plant(), 0.04)
    mpc.step(0.04, X0, Y0, 0.06)
    assert mpc.last_start[1] == 0.06          # the measured fuel: the controller sent nothing


def test_filtered_state_estimate_under_noise():
    """The Kalman filter on the model: the prediction starts nearer the true np, moves less."""
    _, true_np, measured_cmd, measured_start = noisy_loop(state_estimate='measured')
    mpc, true_np_f, filtered_cmd, filtered_start = noisy_loop()    # the default
    assert mpc.observer is not None and mpc.observer.n_updates == true_np_f.size
    error_m = np.sqrt(np.mean((measured_start - true_np)[200:] ** 2))
    error_f = np.sqrt(np.mean((filtered_start - true_np_f)[200:] ** 2))
    assert error_m > 0.15                                  # ~ the 0.2-point noise of np
    assert error_f < 0.5 * error_m
    assert np.std(np.diff(filtered_cmd)) < 0.5 * np.std(np.diff(measured_cmd))
    # ... and still rejects the load step: np back within 0.1 points of 100 %
    assert abs(np.mean(true_np_f[-100:]) - 100.0) < 0.1


def test_a_plant_that_does_not_follow_the_commands_is_measured():
    """A measured fuel flow beyond input_mismatch_pct of the command is taken (and counted)."""
    mpc = controller()
    command = mpc.step(0.0, X0, Y0, U0).command_kgps
    mpc.step(0.02, X0, Y0, command * 1.015)          # within 2 %: sensor noise, the command
    assert mpc.last_start[1] == command and mpc.n_input_mismatches == 0
    command = mpc.command_kgps
    mpc.step(0.04, X0, Y0, command * 1.1)            # 10 % off: the governor has the plant
    assert mpc.last_start[1] == command * 1.1 and mpc.n_input_mismatches == 1
    with pytest.raises(InputError, match='input_mismatch_pct'):
        MPCConfig(input_mismatch_pct=-1.0)


#: The simulator's rotor (RotorLoad.inertia_per_engine_kgm2), kg m^2, and a 20 kW load step.
ROTOR_J = 0.781
LOAD_KW, LOAD_STEP_KW = 560.0, 20.0


def load_loop(steps: int = 300, noise: float = 0.0, plant_load: bool = True, **changes):
    """
    Close the loop on :func:`plant` whose np the load drives as the power balance says.

    The load steps by LOAD_STEP_KW at sample 50; the controller gets the load with the
    sample (``load_kw``; uniform noise of ``noise`` on every reading). Returns (controller,
    true np, the np residual w_hat of every step).
    """
    mpc = LTVMPC(MPCConfig(**{'load_inertia_kgm2': ROTOR_J, **changes}))
    e_load = MPCConfig(load_inertia_kgm2=ROTOR_J).load_np_pct_per_kw
    rng = np.random.default_rng(3)
    model = plant()
    x, u = X0.copy(), U0
    nps, residuals = [], []
    for k in range(steps):
        load = LOAD_KW + (LOAD_STEP_KW if k >= 50 else 0.0)
        y = model.step(x, [u])[1]
        n = noise * rng.uniform(-1.0, 1.0, 5)
        mpc.set_model(model, 0.02 * k)
        result = mpc.step(0.02 * k, x * (1 + n[:2]), y * (1 + n[:4]), u,
                          {'load_kw': load * (1 + n[4])})
        nps.append(x[1])
        residuals.append(mpc.w_hat[1])
        x = model.step(x, [u])[0] + [0.0, e_load * (load - LOAD_KW)]
        u = result.command_kgps
    return mpc, np.array(nps), np.array(residuals)


def test_the_load_coefficient_is_the_power_balance():
    """e_L: dn/dt = (30/pi)^2 dP / (J n) (seed Eq. 2, factor in the numerator), in % a sample."""
    config = MPCConfig(load_inertia_kgm2=ROTOR_J, np_rated_rpm=20900.0)
    rpm_per_s = (30.0 / np.pi) ** 2 * 1000.0 / (ROTOR_J * 20900.0)   # 1 kW more load
    assert config.load_np_pct_per_kw == pytest.approx(-rpm_per_s * 0.02 * 100.0 / 20900.0)
    assert MPCConfig().load_np_pct_per_kw == 0.0                      # off by default


def test_a_measured_load_step_moves_the_fuel_before_np_sags():
    """The load in the prediction: the residual stays zero and np dips 3x less (slow w_hat)."""
    mpc, with_load, residuals = load_loop(disturbance_gain=0.05)
    _, without, _ = load_loop(disturbance_gain=0.05, load_inertia_kgm2=0.0)
    # The load explains the np change at every step (a residual taken with this sample's
    # load instead of the last one's would show the step: 5e-4 points at sample 51).
    assert np.max(np.abs(residuals)) < 1e-10
    assert mpc.measured_w[1] == pytest.approx(mpc.config.load_np_pct_per_kw * LOAD_STEP_KW)
    dip, dip_without = (np.max(np.abs(v - 100.0)) for v in (with_load, without))
    assert dip < 0.35 * dip_without
    # The two samples before a command can act (input delay) are all that is left.
    assert dip < 2.5 * abs(mpc.measured_w[1])


def test_a_measured_load_under_noise_with_the_filtered_start():
    _, with_load, _ = load_loop(600, 0.002, state_estimate='filtered')
    _, without, _ = load_loop(600, 0.002, state_estimate='filtered', load_inertia_kgm2=0.0)
    assert np.max(np.abs(with_load - 100.0)) < 0.5 * np.max(np.abs(without - 100.0))


def test_a_missing_load_is_held_and_counted_and_a_bad_one_refused():
    mpc = LTVMPC(MPCConfig(load_inertia_kgm2=ROTOR_J))
    mpc.set_model(plant(), 0.0)
    mpc.step(0.0, X0, Y0, U0, {'load_kw': LOAD_KW})
    mpc.step(0.02, X0, Y0, U0, {'load_kw': LOAD_KW + LOAD_STEP_KW})
    held = mpc.measured_w.copy()
    mpc.step(0.04, X0, Y0, U0)                      # no load in this sample: the last is held
    np.testing.assert_array_equal(mpc.measured_w, held)
    assert mpc.n_missing_inputs == 1 and held[1] < 0.0
    counts = dict(mpc.counts)
    for bad in (float('nan'), -1.0):
        with pytest.raises(InputError, match='load_kw'):
            mpc.step(0.06, X0, Y0, U0, {'load_kw': bad})
    assert mpc.counts == counts and mpc.n_missing_inputs == 1
    np.testing.assert_array_equal(mpc.measured_w, held)
    off = controller()                               # without an inertia the load is unused
    off.step(0.0, X0, Y0, U0)
    assert off.n_missing_inputs == 0 and not off.measured_w.any()


def load_input_model(e_load: float) -> LPVModel:
    """:func:`plant` with the load (kW, trimmed at LOAD_KW) as a second input of np's row."""
    base = plant()
    B = np.hstack([base.B, [[0.0], [e_load]]])
    D = np.hstack([base.D, np.zeros((4, 1))])
    f = base.f - B[:, 1] * LOAD_KW
    physical = PhysicalLPVModel(base.A, B, base.C, D, f, base.g)
    # The MPC reads names and the physical model; the normalized matrices are not used.
    return LPVModel(0, 0.0, X0[0], 0.0, base.A, B, base.C, D, ('ng_pct', 'np_pct'),
                    ('wf_kgps', 'load_kw'), ('p3_kpa', 't44_k'), None, physical=physical)


def test_a_model_with_the_load_as_input_holds_the_measured_load_over_the_horizon():
    e_load = MPCConfig(load_inertia_kgm2=ROTOR_J).load_np_pct_per_kw
    model = load_input_model(e_load)
    mpc = LTVMPC(MPCConfig(disturbance_gain=0.05))
    assert mpc.set_model(model, 0.0) == 'ok'
    x, u = X0.copy(), U0
    nps, residual = [], 0.0
    for k in range(300):
        load = LOAD_KW + (LOAD_STEP_KW if k >= 50 else 0.0)
        y = model.physical.step(x, [u, load])[1]
        mpc.set_model(model, 0.02 * k)
        u_next = mpc.step(0.02 * k, x, y, u, {'load_kw': load}).command_kgps
        residual = max(residual, abs(mpc.w_hat[1]))
        nps.append(x[1])
        x = model.physical.step(x, [u, load])[0]
        u = u_next
    assert residual < 1e-10                     # the model explains every move, every step
    np.testing.assert_allclose(mpc.measured_w, model.physical.B[:, 1] * LOAD_KW
                               + [0.0, e_load * LOAD_STEP_KW])
    # The same dip as the physical load term on the fuel-only model (the same plant).
    _, physical_term, _ = load_loop(disturbance_gain=0.05)
    np.testing.assert_allclose(np.array(nps), physical_term, atol=1e-9)


def test_a_model_input_never_measured_falls_back_and_the_load_is_not_counted_twice():
    model = load_input_model(-5e-4)
    mpc = LTVMPC(MPCConfig())
    assert mpc.set_model(model, 0.0) == 'ok'
    result = mpc.step(0.0, X0, Y0, U0)                   # no load yet: nothing to hold
    assert result.status == 'missing_input' and 'load_kw' in result.detail
    assert mpc.step(0.02, X0, Y0, U0, {'load_kw': LOAD_KW}).status == 'ok'
    assert mpc.step(0.04, X0, Y0, U0).status == 'ok'     # held from now on, and counted
    assert mpc.n_missing_inputs == 2 and mpc.measured == {'load_kw': LOAD_KW}
    # A fuel-only model in between: the load is no longer held, and taken again only when
    # measured again (not the value of before the switch).
    assert mpc.set_model(plant(), 0.06) == 'ok'
    mpc.step(0.06, X0, Y0, U0, {'load_kw': LOAD_KW + 200.0})
    assert mpc.measured == {}
    assert mpc.set_model(model, 0.08) == 'ok'
    assert mpc.step(0.08, X0, Y0, U0).status == 'missing_input'
    both = LTVMPC(MPCConfig(load_inertia_kgm2=ROTOR_J))
    assert both.set_model(model, 0.0) == 'invalid_model'
    assert 'count twice' in both.model_status[1]
    with pytest.raises(InputError, match='inputs must be'):
        as_physical(replace(model, input_names=('load_kw', 'wf_kgps')))
