"""
Per-sample cost of MLOS-ELM (update + matrix extraction) and of a k+5 prediction.

Baseline, run in the same process on the same data: pyoselm's OSELMRegressor.partial_fit
(6 hidden nodes, 4 outputs), one sample per call. Prints medians and ratios. Targets
(issue 2): update + extraction <= 10 us median, >= 30x faster than pyoselm.
"""

from pathlib import Path
import sys
import time
import warnings

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / 'test')]

from lpv_ident.identification.mlos_elm import MLOSELM  # noqa: E402
from lpv_ident.identification.prediction import predict  # noqa: E402
from lpv_plants import synthetic_config, TeacherPlant  # noqa: E402
import numpy as np  # noqa: E402

N_SAMPLES = 20000


def time_calls(func, n_calls: int) -> np.ndarray:
    """Return per-call wall times (s) of func(i) for i in range(n_calls)."""
    times = np.empty(n_calls)
    clock = time.perf_counter
    for i in range(n_calls):
        start = clock()
        func(i)
        times[i] = clock() - start
    return times


def mlos_costs(config, x, u, y):
    """Median per-sample step() time and k+5 prediction time."""
    ident = MLOSELM(config)
    for k in range(3):   # compile and initialize outside the timing
        ident.step(k, x[k], u[k], y[k])
    step_times = time_calls(lambda i: ident.step(i + 3, x[i + 3], u[i + 3], y[i + 3]),
                            len(x) - 3)
    model = ident.model
    u_future = u[-6:]
    predict_times = time_calls(lambda i: predict(model, x[-6], 5, u_future=u_future), 5000)
    return np.median(step_times), np.median(predict_times), ident.n_updates


def pyoselm_cost(config, x, u, y):
    """Median per-sample OSELMRegressor.partial_fit time on the same regressors and targets."""
    from pyoselm import OSELMRegressor
    norm = config.normalizer()
    features = norm.normalize(np.c_[x, u], index=[0, 1, 2])[:-1]
    targets = norm.normalize(np.c_[x[1:], y[:-1]], index=[0, 1, 3, 4])
    model = OSELMRegressor(n_hidden=6, activation_func='sigmoid', random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        model.partial_fit(features[:6], targets[:6])
        times = time_calls(lambda i: model.partial_fit(features[6 + i:7 + i],
                                                       targets[6 + i:7 + i]),
                           min(5000, len(features) - 7))
    return np.median(times)


#: Product mode as shipped, over the synthetic plant's ranges.
PRODUCT = {'mode': 'product', 'delta_pct': 0.005}


def main() -> None:
    plant = TeacherPlant(synthetic_config(delta_pct=0.0))
    x, u, y = plant.simulate(N_SAMPLES, seed=5)
    noise = 1.0 + 0.002 * np.random.default_rng(3).uniform(-1, 1, (N_SAMPLES, 5))
    x, u, y = x * noise[:, :2], u * noise[:, 2:3], y * noise[:, 3:]
    base = pyoselm_cost(plant.net.config, x, u, y)
    print(f'baseline pyoselm OSELMRegressor.partial_fit: {base * 1e6:8.2f} us/sample (median)')
    print(f'{"variant":44s} {"step us":>8s} {"x faster":>9s} {"k+5 us":>8s} {"updates":>8s}')
    for label, changes in [
            ('MLOS-ELM paper, every sample updated', {'delta_pct': 0.0}),
            ('MLOS-ELM paper, delta = 0.005 %', {'delta_pct': 0.005}),
            ('MLOS-ELM product (shipped settings)', PRODUCT),
            ('MLOS-ELM product, least squares', dict(PRODUCT, estimator='ls')),
            ('MLOS-ELM product, instrumental variables', dict(PRODUCT, estimator='iv')),
            ('numpy reference backend, every sample', {'delta_pct': 0.0, 'backend': 'numpy'})]:
        config = plant.net.config.replace(**changes)
        step, pred, updates = mlos_costs(config, x, u, y)
        print(f'{label:44s} {step * 1e6:8.2f} {base / step:9.1f} {pred * 1e6:8.2f} '
              f'{updates:8d}')
    print('step = validation + Eq. 15-17 update + Eq. 9 matrix extraction of one sample; '
          f'{N_SAMPLES} noisy samples (0.2 % uniform) of the synthetic LPV plant')


if __name__ == '__main__':
    main()
