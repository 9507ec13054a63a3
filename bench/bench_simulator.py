"""
Benchmark: simulated seconds per wall second of the whole engine simulator.

Scenario: the paper's Figure 3 (0 -> 30 -> 0 m/s over 180 s) at 0 m and 4,000 m, 50 Hz
sampling, NP governor closed, default :class:`SimulatorConfig` (10 ms frames, the report's,
with one gas-path solution each: Adams-Bashforth 2). Printed: wall seconds (best of
``REPEATS``; trim and setup excluded), microseconds per sample, the real-time factor
(baseline 1: real time = 1x; target >= 500x) and the ratio against baseline 2, run in the
same process: a naive fine fixed-step variant, the engine's own ``T700Engine.step`` (Heun with
its output conversion, every call) on 5 ms frames, half the report's 10 ms real-time frame.

Run: ``.venv/bin/python bench/bench_simulator.py``.
"""

import os
from pathlib import Path
import sys
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))   # runs from a checkout, installed or not

from lpv_ident.engine.simulator import EngineSimulator, SimulatorConfig  # noqa: E402

REPEATS = 5
TARGET_X = 500.0


def timed(config: SimulatorConfig, repeats: int) -> tuple:
    """Return the best (wall, process CPU) seconds of ``run()`` over fresh simulators."""
    best_wall = best_cpu = float('inf')
    for _ in range(repeats):
        sim = EngineSimulator(config)
        wall, cpu = time.perf_counter(), time.process_time()
        out = sim.run()
        best_cpu = min(best_cpu, time.process_time() - cpu)
        best_wall = min(best_wall, time.perf_counter() - wall)
        assert sim.events == [] and 99.8 < out['np_pct'].min(), 'benchmark run left its band'
    return best_wall, best_cpu


def main() -> None:
    """Print the figures for both altitudes."""
    print('engine simulator, paper Figure 3 scenario (180 s at 50 Hz = 9000 samples), '
          'governor closed')
    for altitude in (0.0, 4000.0):
        fast = SimulatorConfig(altitude_m=altitude)
        naive = SimulatorConfig(altitude_m=altitude, integrator='engine_step',
                                internal_dt_s=0.005)
        duration = 180.0
        t_fast, cpu_fast = timed(fast, REPEATS)
        t_naive, _ = timed(naive, 1)
        n = int(round(duration / fast.sample_period_s))
        ratio = duration / t_fast
        print(f'  altitude {altitude:6.0f} m: default {t_fast:6.3f} s wall '
              f'({1e6 * t_fast / n:6.1f} us/sample) -> {ratio:6.0f}x real time '
              f'[target >= {TARGET_X:.0f}x: {"met" if ratio >= TARGET_X else "NOT met"}]; '
              f'process CPU {cpu_fast:6.3f} s -> {duration / cpu_fast:6.0f}x')
        print(f'  {"":17s} naive (T700Engine.step, 5 ms frames) {t_naive:6.3f} s wall -> '
              f'{duration / t_naive:6.0f}x real time; default is {t_naive / t_fast:4.1f}x '
              'faster')
    print(f'  (load average while running: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; '
          'other processes slow the wall-clock figures)')


if __name__ == '__main__':
    main()
