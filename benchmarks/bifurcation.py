"""
Benchmark: the whole bifurcation diagram of the study's r family (alpha 1.2, 2.5 <= r <= 19).

Reports the wall time of the diagram (target < 10 s once numba's cache is warm; period
doublings followed up to 4x), the continuation points, the time per continuation step
and per shooting solve (a flow map with its monodromy matrix and the parameter
derivative), the whole diagram with the attractor census of 40 values on 2 Dask workers,
cluster start included (target < 60 s), and, as the
baseline run in the same process, natural-parameter continuation over the same
parameter values (shooting at each value from the cycle at the value before),
which costs about as much per point but fails at folds.

    python benchmarks/bifurcation.py
"""

import sys
import time

from friction_arm.analysis.bifurcation import diagram
import friction_arm.analysis.continuation as continuation
from friction_arm.analysis.shooting import find_cycle, ShootingError
from friction_arm.model.gains import radius_gains
from friction_arm.model.spec import ModelSpec
from friction_arm.parallel import Sweep
from friction_arm.sim.warmup import warm_up

TARGET = 10.0
CENSUS_TARGET = 60.0


def main() -> int:
    warm_up()
    family = ModelSpec(gains=radius_gains(6.9))
    solves = []
    system = continuation.Tracer._system

    def timed_system(self, z, half):
        start = time.perf_counter()
        try:
            return system(self, z, half)
        finally:
            solves.append(time.perf_counter() - start)

    continuation.Tracer._system = timed_system
    points = []
    start = time.perf_counter()
    result = diagram(family, 'r', 2.5, 19.0, progress=points.append)
    wall = time.perf_counter() - start
    continuation.Tracer._system = system
    print(f'whole diagram: {wall:.2f} s (target < {TARGET:g} s); {len(result.branches)} branches, '
          f'{len(result.bifurcations)} bifurcations, {len(points)} continuation points')
    print(f'per continuation step: {wall / len(points) * 1e3:.2f} ms; per shooting solve '
          f'(flow + monodromy + d phi/d r): {sum(solves) / len(solves) * 1e3:.3f} ms '
          f'({len(solves)} solves)')
    # baseline: natural-parameter continuation over the same values, curve by curve: shoot
    # at each point's parameter from the cycle before it (it cannot pass a fold)
    start, solved, failed = time.perf_counter(), 0, 0
    for curve in result.curves:
        for prev, p in zip(curve.points[:-1], curve.points[1:]):
            try:
                find_cycle(family.replace(r=p.value), (prev.state, prev.period))
                solved += 1
            except ShootingError:
                failed += 1
    natural = time.perf_counter() - start
    print(f'baseline, natural continuation at the same {solved + failed} values: {natural:.2f} s, '
          f'{failed} of them failed; pseudo-arclength (with seeding, switching and locating) '
          f'/ natural = {wall / natural:.2f}')
    start = time.perf_counter()
    with Sweep(workers=2) as sweep:
        whole = diagram(family, 'r', 2.5, 19.0, census=40, sweep=sweep)
    with_census = time.perf_counter() - start
    attractors = [a for c in whole.census for a in c.attractors]
    print(f'with the census on 2 workers: {with_census:.2f} s (target < {CENSUS_TARGET:g} s), '
          f'{len(whole.census)} values, {len(attractors)} attractors, '
          f'{sum(a.branch is not None for a in attractors)} on a branch or at rest in SE, '
          f"{sum(a.kind in ('quasi-periodic', 'chaotic') for a in attractors)} quasi-periodic "
          f'or chaotic; {len(whole.branches)} branches; / the diagram alone = '
          f'{with_census / wall:.1f}')
    return 0 if wall < TARGET and with_census < CENSUS_TARGET else 1


if __name__ == '__main__':
    sys.exit(main())
