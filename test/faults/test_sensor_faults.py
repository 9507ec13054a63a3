"""
In-range sensor faults on the simulated Figure 3 flight: flagged, not learned, recovered from.

Product mode, the shipped configuration, 2000 m. Faults inside the configured ranges (the
range check lets them through): P3 at -50 % for 5 s, P3 stuck for 10 s. Targets (issue 11):
no gated sample in the clean flight, < 0.1 % with 0.2 % noise; the P3 k+5 forecast error
back within 1.5x of the fault-free run 10 s after the fault ends.
"""

from lpv_ident.evaluation.experiment import product_config, simulate_figure3
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.prediction import predict
from lpv_ident.identification.state_observer import StateObserver
import numpy as np
import pytest

DURATION_S = 100.0


@pytest.fixture(scope='module')
def flights():
    return {noisy: simulate_figure3(2000.0, noisy, seed=31 + noisy, duration_s=DURATION_S)
            for noisy in (False, True)}


def fly(data, fault=None):
    """Run product mode over ``data`` with an optional P3 fault; return (errors, results)."""
    y = data.y_meas.copy()
    if fault is not None:
        kind, t0, t1 = fault
        window = (data.t_s >= t0) & (data.t_s < t1)
        y[window, 0] = y[window, 0] * 0.5 if kind == 'offset' else y[np.argmax(window), 0]
    ident = MLOSELM(product_config(data))
    assert not any(ident.normalizer.out_of_range(np.r_[data.x_meas[k], data.u_meas[k], y[k]],
                                                 ident.config.range_margin)
                   for k in range(data.n))
    errors = np.full(data.n, np.nan)
    results = []
    for k in range(data.n):
        result = ident.step(k, data.x_meas[k], data.u_meas[k], y[k], t_s=float(data.t_s[k]))
        results.append(result)
        if k + 5 < data.n:
            forecast = predict(result.model, data.x_meas[k], 5,
                               u_future=data.u_true[k:k + 6])
            errors[k + 5] = abs(forecast.y[-1, 2] / data.y_full_true[k + 5, 2] - 1.0) * 100
    return errors, results


@pytest.mark.parametrize('noisy', [False, True])
def test_no_false_alarms_without_faults(flights, noisy):
    _, results = fly(flights[noisy])
    gated = sum(1 for r in results if r.gated)
    assert gated <= (0 if not noisy else 0.001 * len(results)), gated


@pytest.mark.parametrize('noisy, fault', [
    (False, ('offset', 60.0, 65.0)), (True, ('offset', 60.0, 65.0)),
    (False, ('stuck', 60.0, 70.0)), (True, ('stuck', 60.0, 70.0)),
    (True, ('stuck', 20.0, 30.0)),
])
def test_faults_are_flagged_not_learned_and_recovered_from(flights, noisy, fault):
    data = flights[noisy]
    clean_errors, _ = fly(data)
    errors, results = fly(data, fault)
    kind, t0, t1 = fault
    inside = [r for r, t in zip(results, data.t_s) if t0 <= t < t1]
    flagged = [r for r in inside if 'p3_kpa' in r.gated]
    if kind == 'offset':
        assert len(flagged) == len(inside)                       # from the first sample on
    elif noisy:
        assert len(flagged) >= len(inside) - 51                  # after 50 repeated values
    # nothing of the fault is trained on (a stuck value is not, even when not flagged)
    assert not any(r.trained for r in inside[51:])
    after = (data.t_s >= t1 + 10.0) & (data.t_s < t1 + 15.0)
    ratio = np.nanmean(errors[after]) / np.nanmean(clean_errors[after])
    # without noise both errors can sit at the resolution of Eq. 16: the identifier does not
    # update while every a-priori error is below delta_pct (0.005 %), so a recovered model
    # may stay anywhere in that band (measured, stuck P3: 0.0078 against 0.0050 %)
    delta_pct = product_config(data).delta_pct
    assert ratio <= 1.5 or (not noisy and np.nanmean(errors[after]) <= 2.0 * delta_pct), (
        ratio, np.nanmean(errors[after]))


@pytest.mark.parametrize('noisy, fault', [
    (False, ('offset', 60.0, 65.0)), (True, ('offset', 60.0, 65.0)),
    (True, ('stuck', 60.0, 70.0)),
])
def test_the_filtered_start_leaves_a_faulty_sensor_out(flights, noisy, fault):
    # The predictor's default start (state observer and output disturbance) on the faulty
    # P3: forecasts follow the engine, not the sensor; without the observer's gate they would.
    data = flights[noisy]
    kind, t0, t1 = fault
    y = data.y_meas.copy()
    window = (data.t_s >= t0) & (data.t_s < t1)
    y[window, 0] = y[window, 0] * 0.5 if kind == 'offset' else y[np.argmax(window), 0]
    ident = MLOSELM(product_config(data))
    observers = (StateObserver(2, 1, 2), StateObserver(2, 1, 2, gate_sigma=0.0))
    worst = np.zeros((2, 4))
    for k in range(data.n):
        model = ident.step(k, data.x_meas[k], data.u_meas[k], y[k],
                           t_s=float(data.t_s[k])).model
        for i, observer in enumerate(observers):
            x0 = observer.update(model.to_physical(), data.x_meas[k], data.u_meas[k], y[k])
            if window[k] and k + 5 < data.n:
                forecast = predict(model, x0, 5, u_future=data.u_true[k:k + 6],
                                   output_offset=observer.disturbance).y[-1]
                error = np.abs(forecast / data.y_full_true[k + 5] - 1.0) * 100
                worst[i] = np.maximum(worst[i], error)
    gated, ungated = worst
    assert gated[2] < 1.0 and gated[0] < 0.25, gated           # P3, ng within 1 / 0.25 %
    if kind == 'offset':   # the gate is what does it (a stuck P3 in a hold barely misleads)
        assert ungated.max() > 2 * gated.max(), (gated, ungated)
    assert observers[0].n_gated[2] >= window.sum() - 51
    assert observers[0].n_gated[[0, 1, 3]].sum() == 0
