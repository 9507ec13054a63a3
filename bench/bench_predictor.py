"""
Benchmark: the predictor's cost per sample with the filtered start against the measured one.

A PredictorStage takes the samples and models of a product-mode run of the Figure 3 flight
(2000 m, 0.2 % noise, the first 60 s) in arrival order, as the predictor node does: pairing,
the state observer (``start_state: filtered``), the k+5 forecast and its scoring. Printed:
microseconds per sample for ``measured`` (paper Eq. 20, the baseline) and ``filtered`` in the
same process, their ratio, and the observer's own step. Variants run in interleaved rounds and
each figure is its fastest round (the cores are shared with other processes). Run:
``.venv/bin/python bench/bench_predictor.py``.
"""

from pathlib import Path
import sys
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))   # runs from a checkout, installed or not

from lpv_ident.evaluation.experiment import product_config, simulate_figure3  # noqa: E402
from lpv_ident.identification.mlos_elm import MLOSELM  # noqa: E402
from lpv_ident.identification.state_observer import StateObserver  # noqa: E402
from lpv_ident.ros.sample_codec import DecodedSample  # noqa: E402
from lpv_ident.ros.stages import PredictorStage  # noqa: E402

ROUNDS = 5
NAMES = ('ng_pct', 'np_pct', 'wf_kgps', 'p3_kpa', 't44_k')


def workload(duration_s: float = 60.0):
    """Return (samples, models) of a product-mode run over a noisy Figure 3 flight."""
    data = simulate_figure3(2000.0, True, 0.2, 1, duration_s)
    elm = MLOSELM(product_config(data))
    samples, models = [], []
    for k in range(data.n):
        x, u, y = data.x_meas[k], data.u_meas[k], data.y_meas[k]
        result = elm.step(k, x, u, y, t_s=float(data.t_s[k]))
        samples.append(DecodedSample(k=k, stamp_ns=int(round(data.t_s[k] * 1e9)),
                                     values=dict(zip(NAMES, (*x, *u, *y)))))
        models.append(result.model)
    return samples, models


def run_stage(start_state: str, samples, models) -> float:
    """Return seconds for one pass of the stage over the workload."""
    stage = PredictorStage(horizon=5, start_state=start_state)
    stage.warm_up()
    start = time.perf_counter()
    for sample, model in zip(samples, models):
        stage.add_sample(sample)
        if model is not None:
            stage.add_model(model)
    elapsed = time.perf_counter() - start
    assert stage.n_forecasts == sum(m is not None for m in models)
    return elapsed


def run_observer(samples, models) -> float:
    """Return seconds for the observer steps alone (models converted beforehand)."""
    physical = [(m.to_physical(), s) for m, s in zip(models, samples) if m is not None]
    observer = StateObserver(2, 1, 2)
    start = time.perf_counter()
    for model, sample in physical:
        values = sample.values
        observer.update(model, (values['ng_pct'], values['np_pct']), (values['wf_kgps'],),
                        (values['p3_kpa'], values['t44_k']))
    return time.perf_counter() - start


def main() -> int:
    samples, models = workload()
    n = len(samples)
    best = {'measured': float('inf'), 'filtered': float('inf'), 'observer': float('inf')}
    for _ in range(ROUNDS):
        for name in ('measured', 'filtered'):
            best[name] = min(best[name], run_stage(name, samples, models))
        best['observer'] = min(best['observer'], run_observer(samples, models))
    us = {name: seconds / n * 1e6 for name, seconds in best.items()}
    print(f'predictor stage per sample over {n} samples (fastest of {ROUNDS} rounds):')
    print(f"  measured start (baseline)  {us['measured']:8.1f} us")
    print(f"  filtered start             {us['filtered']:8.1f} us   "
          f"{us['filtered'] / us['measured']:.2f}x the baseline")
    print(f"  observer step alone        {us['observer']:8.1f} us   "
          f"{us['observer'] / us['measured']:.2f}x the baseline")
    return 0


if __name__ == '__main__':
    sys.exit(main())
