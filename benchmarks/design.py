"""
Benchmark: the design chart for alpha in [0.8, 3] with the uncertainty study, on 1 and 2 workers.

The chart (nominal fold boundary, one boundary per sampled arm with Fs, Fc,
vs and D within +-10 %, and the grid of steady-state error bounds) and the
recommendation with its verification, computed through the package's Dask
map on an embedded cluster of one and then of two worker processes. Reports
both wall times and their ratio (the speed-up of the second worker; at most
2 on this 2-core machine, less where one task is longer than the rest).

    python benchmarks/design.py [--samples N] [--compensation nominal|lower] [--max-error E]
"""

import argparse
import time

from friction_arm.analysis.design import design
from friction_arm.model.spec import ModelSpec
from friction_arm.parallel import Sweep


def run(workers: int, samples: int, compensation: str, max_error: float) -> tuple:
    """Return (cluster start-up s, design wall s, design JSON) on ``workers`` processes."""
    t0 = time.perf_counter()
    with Sweep(workers=workers) as sweep:
        t1 = time.perf_counter()
        _, result = design(ModelSpec(), 0.8, 3.0, max_error, sweep, uncertainty=0.1,
                           margin=1.0, samples=samples, compensation=compensation)
        t2 = time.perf_counter()
    return t1 - t0, t2 - t1, result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--samples', type=int, default=8, help='sampled arms (8)')
    parser.add_argument('--compensation', choices=('nominal', 'lower'), default='nominal',
                        help='what the controller compensates (see friction-arm design)')
    parser.add_argument('--max-error', type=float, default=1e-5,
                        help='allowed steady-state error bound [rad] (1e-5)')
    args = parser.parse_args()
    times = {}
    for workers in (1, 2):
        start, wall, result = run(workers, args.samples, args.compensation, args.max_error)
        times[workers] = wall
        rec = result['recommended']
        if rec is None:
            found = (f"no recommendation: {len(result['cycling_arms'])} of {args.samples} "
                     'sampled arms keep limit cycles past the cap')
        else:
            found = (f"recommended r = {rec['r']:.4f}, alpha = {rec['alpha']:.3f}, robust: "
                     f"{result['robust']}")
        print(f'{workers} worker(s): design {wall:.1f} s (+ {start:.1f} s to start the cluster); '
              + found)
    print(f'speed-up of 2 workers over 1: {times[1] / times[2]:.2f}x')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
