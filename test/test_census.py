"""
The attractor census of the bifurcation diagram, checked by other methods.

Near the torus points of the study's r family (alpha 1.2), between r = 3.5 and 4.5, the
census finds the stable branches, rest in the stable equilibrium set, and an attractor on no
branch that never settles; long simulations, measured by their own code, say the same.
"""

from friction_arm.analysis.bifurcation import diagram, EQUILIBRIA
from friction_arm.analysis.census import Attractor, merge, settle
from friction_arm.analysis.continuation import LOCATE_TOL
from friction_arm.analysis.response import limit_cycle, turning_points
from friction_arm.analysis.shooting import find_cycle
from friction_arm.model.gains import radius_gains
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
import numpy as np
import pytest

FAMILY = ModelSpec(gains=radius_gains(6.9))


@pytest.fixture(scope='module')
def result():
    return diagram(FAMILY, 'r', 3.5, 4.5, census=2)


def test_census_looks_between_every_two_bifurcations(result):
    values = [c.value for c in result.census]
    marks = sorted({round(b.value, 6) for b in result.bifurcations})
    assert len(marks) >= 4     # I at 3.849, the torus points 3.861 and 4.009, the fold 4.45
    for a, b in zip(marks[:-1], marks[1:]):
        assert b - a <= 2 * LOCATE_TOL or any(a < v < b for v in values), (a, b)
    assert values[0] == 3.5 and values[-1] == 4.5 and values == sorted(set(values))


def test_every_attractor_is_explained_or_named(result):
    """
    Each attractor is on a stable branch, at rest in the stable set, or never settles.

    A periodic one is on a stable branch: shooting at its r from the branch's nearest point
    converges to a cycle of its peak and period (to 1 %), and a simulation from the
    attractor's state, measured by response.limit_cycle, has them too (to 0.5 %).
    """
    for entry in result.census:
        assert sum(a.starts for a in entry.attractors) >= result.census_starts
        for a in entry.attractors:
            if a.kind == 'periodic':
                branch, = [b for b in result.branches if b.label == a.branch]
                assert branch.stable
                near = min(branch.points, key=lambda p: abs(p.value - entry.value))
                spec = FAMILY.replace(r=entry.value)
                shot = find_cycle(spec, (near.state, near.period))
                assert (shot.amplitude, shot.period) == pytest.approx((a.peak, a.period),
                                                                      rel=1e-2)
                measured = limit_cycle(simulate(spec, a.state, 30 * a.period), tail=0.5)
                assert (measured['amplitude'], measured['period']) == pytest.approx(
                    (a.peak, a.period), rel=5e-3)
            elif a.kind == 'rest':
                assert a.branch == EQUILIBRIA and a.peak < 1e-4
            else:
                assert a.kind == 'quasi-periodic' and a.branch is None


@pytest.mark.parametrize('r', [3.855, 3.935])
def test_near_the_torus_points_a_quasi_periodic_attractor(result, r):
    """
    At r = 3.855 (below the first torus point) and 3.935 a start settles on no cycle.

    The census calls it quasi-periodic: its largest Lyapunov exponent is near zero, and it
    returns its Poincare section. A 1500 s simulation from where it ended, its turning
    points found by response.turning_points, has maxima that never repeat (no lag up to 60
    maxima brings them within 1e-6 rad) and stay in the reported range: it is not a cycle
    still settling.
    """
    entry = min(result.census, key=lambda c: abs(c.value - r))
    assert abs(entry.value - r) < 5e-3
    odd = [a for a in entry.attractors if a.kind == 'quasi-periodic']
    assert len(odd) == 1
    a = odd[0]
    lo, hi = a.peak_range
    assert 0.08 < lo < 0.1 < 0.14 < hi < 0.16 and abs(a.lyapunov) < 0.02
    assert a.section.shape[1] == 2 and len(a.section) > 20
    traj = simulate(FAMILY.replace(r=entry.value), a.state, 1500.0)
    tp = turning_points(traj)
    maxima = tp.x1[tp.is_max][-300:]
    assert maxima.min() > lo * 0.98 and maxima.max() < hi * 1.02
    for lag in range(1, 61):
        assert np.abs(maxima[lag:] - maxima[:-lag]).max() > 1e-6, lag


def test_settle_tells_rest_cycles_and_their_repetition():
    """
    settle: rest past the fold III; the period-2 cycle at r = 3.0 with its own period.

    The cycle of r = 3.0 repeats only after two swings (peaks 0.1332 and, mirrored,
    0.5026): settle reports 6.626 s, not half; merging counts starts.
    """
    rest = settle(FAMILY.replace(r=18.5), (0.3, 0.0, 0.0, 0.0))
    assert rest.kind == 'rest' and rest.peak < 1e-4
    cycle = settle(FAMILY.replace(r=3.0), (1.0, 0.0, 0.0, 0.0))
    assert cycle.kind == 'periodic'
    assert (cycle.peak, cycle.period) == pytest.approx((0.1332, 6.626), abs=5e-4)
    same = merge([cycle, cycle, rest])
    assert [(x.kind, x.starts) for x in same] == [('periodic', 2), ('rest', 1)]
    assert isinstance(same[0], Attractor)


def test_a_cycle_no_branch_explains_seeds_a_branch():
    """
    An attractor the seeds miss is found by the census and traced.

    Over 2.5 <= r <= 4 (doublings not followed) the simulation seeds, at r = 2.83 and
    above, never reach the stable asymmetric pair with four stick phases that lives below
    r = 2.53. The census at r = 2.5 does; the pair is traced from it, and the census's
    attractors there are on it. Shooting at fixed r from its middle converges to it, and a
    simulation from there settles on it (response.limit_cycle, to 0.5 %).
    """
    def low_pair(result):
        return [b for b in result.branches if b.stable and not b.points[0].symmetric
                and b.start < 2.53]
    assert low_pair(diagram(FAMILY, 'r', 2.5, 4.0, max_multiple=1)) == []
    result = diagram(FAMILY, 'r', 2.5, 4.0, census=2, max_multiple=1)
    pair = low_pair(result)
    assert len(pair) == 2 and pair[0].mirror == pair[1].label
    assert all(b.sticks == {4} for b in pair)
    at_start = [a.branch for a in result.census[0].attractors if a.kind == 'periodic']
    assert {b.label for b in pair} <= set(at_start)
    for b in pair:
        p = b.points[len(b.points) // 2]
        spec = FAMILY.replace(r=p.value)
        shot = find_cycle(spec, (p.state * 1.001, p.period))
        assert (shot.amplitude, shot.period) == pytest.approx((p.peak, p.period), rel=1e-6)
        measured = limit_cycle(simulate(spec, p.state * 1.001, 40 * p.period), tail=0.3)
        assert measured['amplitude'] == pytest.approx(p.peak, rel=5e-3)
