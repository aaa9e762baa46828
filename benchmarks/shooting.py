"""
Benchmark: the study's Table 3 by shooting, variational monodromy vs finite differences.

Both solvers run the same Newton iteration from the same guesses; they differ
only in how the Jacobian of the flow map is built: the variational equations
with saltation jumps (one integration of 4 + 16 states) or central finite
differences (eight extra integrations of the 4 states). Reported: the whole
table (guess search included) with the variational solver, target < 1 s once
numba's cache is warm, and the ratio of the shooting times, target >= 5.

    python benchmarks/shooting.py
"""

import sys
import time

from friction_arm.analysis.reference import reproduce_table3, TABLE3
from friction_arm.analysis.shooting import find_cycle, finite_difference_flow, search_guess
from friction_arm.model import gains_from_poles
from friction_arm.model.spec import ModelSpec
import numpy as np


def best_time(fn, repeats=5):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> int:
    model = ModelSpec()
    reproduce_table3(model)   # warm up numba's cache and every code path
    rows = [model.with_gains(gains_from_poles(r['controller_poles'], r['observer_poles'],
                                              model.arm)) for r in TABLE3]
    t_table, table = best_time(lambda: reproduce_table3(model))
    t_table_fd, _ = best_time(lambda: reproduce_table3(model, variational=finite_difference_flow))
    guesses = [search_guess(spec) for spec in rows]
    # start Newton a little off the simulated cycle so that it has work to do
    guesses = [(1.01 * xi, 1.01 * T) for xi, T in guesses]

    def shoot(variational):
        return [find_cycle(spec, guess, variational=variational)
                for spec, guess in zip(rows, guesses)]

    t_var, with_var = best_time(lambda: shoot(None))
    t_fd, with_fd = best_time(lambda: shoot(finite_difference_flow))
    print(f"{'row':>3} {'amplitude':>10} {'period':>8} {'Newton it (var/fd)':>19} "
          f"{'max |mu| diff':>14}")
    worst = 0.0
    for k, (a, b) in enumerate(zip(with_var, with_fd)):
        diff = np.abs(np.sort(np.abs(a.floquet_multipliers))
                      - np.sort(np.abs(b.floquet_multipliers))).max()
        worst = max(worst, abs(a.amplitude - b.amplitude) / a.amplitude,
                    abs(a.period - b.period) / a.period)
        print(f'{k + 1:>3} {a.amplitude:>10.5f} {a.period:>8.5f} '
              f'{a.newton_iterations:>9d}/{b.newton_iterations:<9d} {diff:>14.2e}')
    print(f'whole table (guess search + shooting + multipliers): {t_table * 1e3:.1f} ms '
          f'(target < 1000 ms); with finite differences {t_table_fd * 1e3:.1f} ms: '
          f'ratio {t_table_fd / t_table:.1f}x')
    print(f'shooting alone from the same guesses: variational monodromy {t_var * 1e3:.1f} ms, '
          f'finite-difference Jacobian {t_fd * 1e3:.1f} ms: ratio {t_fd / t_var:.1f}x '
          '(target >= 5x)')
    ok = t_table < 1.0 and worst < 1e-6 and all(r['stable'] for r in table)
    if not ok:
        print('FAILED: table too slow, or the two solvers disagree', file=sys.stderr)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
