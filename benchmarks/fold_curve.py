"""
Benchmark: the fold boundary r(alpha) of the r family vs one-parameter diagrams.

The fold III is located on the diagram at alpha 1.2 (r in [2, 30]) and the
boundary of the gains without limit cycles is continued in (r, alpha) over
alpha in [0.8, 3] (friction_arm.analysis.fold_boundary.fold_boundary: III,
then the folds past each change of the fold cycle's switching sequence),
with points exactly at ALPHAS. The baseline computes the one-parameter
diagram in r at each of ALPHAS (through the Dask sweep, two workers) and
takes its last fold. Reported: both wall times and their ratio, the pieces
and where they meet, and at each alpha the boundary's r next to the
diagram's last fold (the diagram only knows the branches its simulations
seed: it misses III for alpha >= 1.8). A report; no timing is asserted.

    python benchmarks/fold_curve.py
"""

import sys
import time

from friction_arm.analysis.bifurcation import diagram
from friction_arm.analysis.fold_boundary import fold_boundary
from friction_arm.model.gains import radius_gains
from friction_arm.model.spec import ModelSpec
from friction_arm.parallel import Sweep
from friction_arm.sim.warmup import warm_up
import numpy as np

FAMILY = ModelSpec(gains=radius_gains(6.9))        # alpha 1.2
ALPHA_LO, ALPHA_HI = 0.8, 3.0
R_LO, R_HI = 2.0, 30.0
ALPHAS = tuple(np.round(np.linspace(ALPHA_LO, ALPHA_HI, 12), 6))
WORKERS = 2


def diagram_fold(alpha: float) -> float:
    """Return the last fold in r of the diagram at alpha (nan if it has none)."""
    result = diagram(FAMILY.replace(alpha=alpha), 'r', R_LO, R_HI)
    folds = [b.value for b in result.bifurcations if b.kind == 'fold']
    return max(folds) if folds else float('nan')


def main() -> int:
    warm_up()
    start = time.perf_counter()
    boundary = fold_boundary(FAMILY, ALPHA_LO, ALPHA_HI, R_LO, R_HI, alphas=ALPHAS)
    traced = time.perf_counter() - start
    lo, hi = boundary.covered
    print(f'fold boundary over alpha [{ALPHA_LO}, {ALPHA_HI}] from III at alpha 1.2: '
          f'{traced:.2f} s, {len(boundary.pieces)} pieces, {len(boundary.points())} points, '
          f'alpha {lo:.5g} .. {hi:.5g}')
    for stop in boundary.stops:
        print(f'  stops short: {stop}')
    for piece in boundary.pieces:
        print(f'  piece alpha {piece.second_values.min():.5f} .. {piece.second_values.max():.5f}, '
              f'r {piece.first_values.max():.5f} .. {piece.first_values.min():.5f}')
    for event in boundary.events:
        print(f"  meet at alpha {event['alpha']:.5f} (r {event['r']:.5f}) / "
              f"{event['next_alpha']:.5f} (r {event['next_r']:.5f}): {event['change']}")
    with Sweep(workers=WORKERS) as sweep:
        start = time.perf_counter()
        folds = sweep.run(diagram_fold, ALPHAS, progress='diagrams')
        diagrams = time.perf_counter() - start
    print(f'{len(ALPHAS)} one-parameter diagrams on {WORKERS} workers: {diagrams:.2f} s; '
          f'diagrams / boundary = {diagrams / traced:.2f}')
    print(f"{'alpha':>6} {'boundary r':>11} {'diagram last fold':>18}")
    for alpha, r_diagram in zip(ALPHAS, folds):
        print(f'{alpha:6.3f} {boundary.r_at(alpha):11.5f} {r_diagram:18.5f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
