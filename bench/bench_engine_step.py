"""
Benchmark: cost of one T700Engine.step per 20 ms sample (the paper's 180 s at 50 Hz = 9000).

The engine is trimmed in hover (TM-100991 Table B.1) and driven by a fuel flow and load that
change every sample (a +-10 % fuel sine at 0.2 Hz and a +-5 % load sine), so every step
re-solves the gas path. Printed: absolute microseconds per step, the real-time factor of the
engine alone, and ratios against baselines run in the same process:

* cold: the same steps with the pressure iterations cold-started every call;
* scipy: the Ps3 and P45 loops solved by scipy.optimize.brentq instead of the warm secant
  (one gas-path solve per call, the cost of a generic root finder).

Variants run in interleaved chunks and each figure is its fastest chunk scaled to the whole
(the cores are shared with other processes). Run:
``.venv/bin/python bench/bench_engine_step.py``.
"""

import math
from pathlib import Path
import sys
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))   # runs from a checkout, installed or not

from lpv_ident.engine import units as u  # noqa: E402
from lpv_ident.engine.t700 import T700Engine, T700Params  # noqa: E402
from lpv_ident.engine.trim import trim_engine  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

SL = (288.15, 101.325, 101.325)
N_STEPS = 9000
DT_S = 0.02


class Driver:
    """A trimmed engine and its input pattern, advanced chunk by chunk."""

    def __init__(self, engine: T700Engine):
        self.engine = engine
        self.load0 = u.hp_to_kw(911.1)
        self.wf0 = trim_engine(engine, 20900.0, self.load0, *SL).wf_kgps
        self.k = 0

    def chunk(self, n_steps: int) -> float:
        """Return wall seconds of the next ``n_steps`` steps."""
        eng, wf0, load0 = self.engine, self.wf0, self.load0
        t0 = time.perf_counter()
        for k in range(self.k, self.k + n_steps):
            t = k * DT_S
            wf = wf0 * (1.0 + 0.1 * math.sin(2.0 * math.pi * 0.2 * t))
            load = load0 * (1.0 + 0.05 * math.sin(2.0 * math.pi * 0.13 * t))
            eng.step(DT_S, wf, *SL, load, 10.0)
        self.k += n_steps
        return time.perf_counter() - t0


def run_interleaved(variants, n_steps: int = N_STEPS, n_chunks: int = 10):
    """
    Return {name: wall seconds for ``n_steps``} for engines run in interleaved chunks.

    Each variant runs ``n_chunks`` chunks of ``n_steps / n_chunks`` steps, the variants taking
    turns, and the fastest chunk is scaled to the whole: other processes on the shared cores
    then inflate every variant alike and the minimum as little as possible.
    """
    drivers = {name: Driver(eng) for name, eng in variants.items()}
    chunk = n_steps // n_chunks
    best = dict.fromkeys(drivers, float('inf'))
    for _ in range(n_chunks):
        for name, drv in drivers.items():
            best[name] = min(best[name], drv.chunk(chunk))
    return {name: b * n_chunks for name, b in best.items()}


def scipy_solve_cost(engine: T700Engine, n_calls: int = 300) -> float:
    """Return seconds per gas-path solve with brentq on the Ps3 residual (baseline)."""
    gp = engine.gas_path
    wf_lbmps = 476.3 / 3600.0

    def residual(ps3):
        pt = gp.solve(41638.0, wf_lbmps, 518.67, 14.696, 14.696, None, ps3, -1.0, None, -1.0)
        # one pass from the given Ps3: its residual is Kps3*P3 - Ps3
        return engine.params.kps3 * pt.p3_psia - ps3

    saved = engine.params.max_iter
    engine.params.max_iter = 1  # gas_path then stops after the first pass of each loop
    gp.refresh()
    cost = float('inf')
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n_calls // 3):
            brentq(residual, 20.0, 300.0, xtol=1e-9)
        cost = min(cost, (time.perf_counter() - t0) / (n_calls // 3))
    engine.params.max_iter = saved
    gp.refresh()
    return cost


def main():
    """Print the benchmark figures."""
    cold = T700Engine()
    cold.warm_start = False
    variants = {'heun (default)': T700Engine(),
                'euler': T700Engine(T700Params(integrator='euler')),
                'heun, cold start': cold,
                'heun, no heat sink': T700Engine(T700Params(heat_sink=False))}
    results = run_interleaved(variants)
    for name, wall in results.items():
        print(f'{name:22s}: {wall / N_STEPS * 1e6:7.1f} us/step, '
              f'{N_STEPS * DT_S / wall:7.0f}x real time (engine alone)')
    base = results['heun (default)']
    print(f'ratio cold-start / warm-start (heun): {results["heun, cold start"] / base:.2f}')
    print(f'ratio heun / euler: {base / results["euler"]:.2f}')
    eng = T700Engine()
    warm_solve = 0.0
    pt = eng.gas_path.solve(41638.0, 476.3 / 3600.0, 518.67, 14.696, 14.696)
    warm_solve = float('inf')
    for _ in range(5):
        t0 = time.perf_counter()
        for k in range(600):
            pt = eng.gas_path.solve(41638.0 + (k % 5), 476.3 / 3600.0, 518.67, 14.696, 14.696,
                                    None, pt.ps3_psia, pt.ps3_slope, pt.p45_psia / pt.p41_psia,
                                    pt.p45_slope)
        warm_solve = min(warm_solve, (time.perf_counter() - t0) / 600)
    scipy_cost = scipy_solve_cost(eng)
    print(f'gas-path solve: warm secant {warm_solve * 1e6:.1f} us, scipy brentq '
          f'{scipy_cost * 1e6:.1f} us, ratio {scipy_cost / warm_solve:.1f}')


if __name__ == '__main__':
    main()
