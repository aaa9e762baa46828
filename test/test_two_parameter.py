"""
Two-parameter continuation of the study's bifurcations in the (r, alpha) plane.

The curves are checked against folds and symmetry-breaking points located
independently: one-parameter continuation in r at fixed alpha
(:class:`~friction_arm.analysis.continuation.Tracer`, located to LOCATE_TOL).
The fold boundary over alpha in [0.8, 3] is checked by a second method on
either side: ``verify`` past it, and below it the cycles of the fold's
branch, shot there and simulated independently.
"""

import json

from conftest import fixed_point_limit
from friction_arm import simulate
from friction_arm.analysis.bifurcation import diagram
from friction_arm.analysis.continuation import LOCATE_TOL, Tracer
from friction_arm.analysis.fold_boundary import fold_boundary
from friction_arm.analysis.shooting import find_cycle, ShootingError
from friction_arm.analysis.two_parameter import continue_bifurcation
from friction_arm.analysis.verify import verify
from friction_arm.model.gains import radius_gains
from friction_arm.model.params import ModelError
from friction_arm.model.spec import ModelSpec
import numpy as np
import pytest

FAMILY = ModelSpec(gains=radius_gains(6.9))      # alpha 1.2
ALPHAS = (1.0, 1.5, 2.0)
CHECKED = (1.0, 2.5, 3.0)                        # alphas where the boundary is verified
VERIFIED = (2.5,)               # ... and by verify too (where simulation misses III's cycles)


@pytest.fixture(scope='module')
def boundary():
    """Return the fold boundary over alpha in [0.8, 3], from III at alpha 1.2."""
    return fold_boundary(FAMILY, 0.8, 3.0, 2.0, 30.0)


@pytest.fixture(scope='module')
def changes():
    """Return the located changes on the symmetric curves of the diagram at alpha 1.2."""
    result = diagram(FAMILY, 'r', 2.0, 20.0)
    return [c for curve in result.curves if curve.half_map for c in curve.changes]


@pytest.fixture(scope='module')
def fold_iii(changes):
    return max((c for c in changes if c.kind == 'fold'), key=lambda c: c.at.value)


@pytest.fixture(scope='module')
def sb_i(changes):
    return min((c for c in changes if c.kind == 'symmetry-breaking'), key=lambda c: c.at.value)


def one_parameter(alpha: float, r: float, guess, kind: str):
    """
    Trace the symmetric cycles in r at fixed alpha, from just below r, past r.

    The cycle is shot from ``guess`` = (state, period) at 0.995 r. Return
    (the located changes of ``kind``, every value of r on the branch).
    """
    spec = FAMILY.replace(alpha=alpha, r=0.995 * r)
    tracer = Tracer(spec, 'r')
    first, _ = tracer.first_point(find_cycle(spec, guess), half=True)
    branch = tracer.trace(first, True, 0.99 * r, 1.01 * r, ds=0.005, ds_max=0.02,
                          stop=lambda p: 'past the fold' if p.tangent[5] < 0 else None)
    return ([c for c in branch.changes if c.kind == kind],
            np.array([p.value for p in branch.points]))


def test_fold_curve_agrees_with_one_parameter_folds(fold_iii):
    """
    III continued in alpha: at each alpha the fold of the one-parameter branch, within 1e-3.

    The curve's r is the largest r of that branch (to the tolerance).
    """
    start = FAMILY.replace(r=fold_iii.at.value)
    curve = continue_bifurcation(start, 'fold', 'r', 'alpha', fold_iii, 1.0, 2.0,
                                 through=ALPHAS)
    assert curve.reason == 'reached alpha = 1 | reached alpha = 2' and curve.half_map
    assert np.all(np.diff(curve.second_values) > 0)          # single-valued in alpha here
    at_start = np.flatnonzero(curve.second_values == start.value('alpha'))
    assert abs(curve.first_values[at_start[0]] - fold_iii.at.value) <= LOCATE_TOL
    for alpha in ALPHAS:
        k = np.flatnonzero(curve.second_values == alpha)[0]
        r = curve.first_values[k]
        folds, values = one_parameter(alpha, r, (curve.states[k], curve.periods[k]), 'fold')
        assert len(folds) == 1
        assert abs(folds[0].at.value - r) <= LOCATE_TOL
        assert values.max() <= r + 1e-6
    assert curve.first_values[0] > 21 and curve.first_values[-1] < 9    # III moves with alpha
    json.dumps(curve.as_dict())


def on_boundary(boundary, alpha: float):
    """Return (r, state, period) of the boundary's fold cycle at one of its points' alpha."""
    for piece in boundary.pieces:
        k = np.flatnonzero(piece.second_values == alpha)
        if k.size:
            return piece.first_values[k[0]], piece.states[k[0]], piece.periods[k[0]]
    raise AssertionError(f'no boundary point at alpha = {alpha}')


def test_fold_boundary_covers_alpha_0_8_to_3(boundary):
    """Three pieces, no stop; points sorted; r_at interpolates inside the range only."""
    assert boundary.covered == (0.8, 3.0) and boundary.stops == () and len(boundary.pieces) == 3
    points = boundary.points()
    alphas, r = np.array([p['alpha'] for p in points]), np.array([p['r'] for p in points])
    assert set(points[0]) == {'alpha', 'r'} and np.all(np.diff(alphas) > 0)
    assert np.all(np.diff(r) < 0) and np.max(np.diff(alphas)) <= 0.02 + 1e-9
    assert boundary.r_at(0.8) == r[0] and boundary.r_at(3.0) == r[-1]
    assert 25 < r[0] < 26 and boundary.r_at(2.2) == pytest.approx(7.82475, abs=1e-4)
    for outside in (0.79, 3.01):
        with pytest.raises(ValueError, match='outside the range'):
            boundary.r_at(outside)
    json.dumps(boundary.as_dict())


def test_fold_boundary_agrees_with_one_parameter_folds(boundary, fold_iii):
    """
    At alpha 1.2, 2.5 and 3.0 the fold of the one-parameter branch, within 1e-3 in r.

    At 1.2 that is III on the diagram; at 2.5 and 3.0 (past both changes of
    the switching sequence) the branch traced through the boundary's r,
    whose largest r the boundary is.
    """
    assert abs(boundary.r_at(1.2) - fold_iii.at.value) <= LOCATE_TOL
    for alpha in (2.5, 3.0):
        r, state, period = on_boundary(boundary, alpha)
        assert boundary.r_at(alpha) == r
        folds, values = one_parameter(alpha, r, (state, period), 'fold')
        assert len(folds) == 1 and abs(folds[0].at.value - r) <= LOCATE_TOL
        assert values.max() <= r + 1e-6


def test_pieces_meet_where_the_switching_sequence_changes(boundary):
    """
    III ends where a stick phase appears; the fold of sticking cycles takes over.

    That fold ends where two switches swap order, and the next one goes on
    to alpha 3. Where pieces meet r(alpha) is continuous; in the gap between
    the first two the branch turns exactly where the stick phase appears:
    its largest r is the interpolated boundary.
    """
    first, middle, last = boundary.pieces
    stick, swap = boundary.events
    for event, alpha in ((stick, 2.139), (swap, 2.184)):
        assert abs(event['alpha'] - alpha) <= 1e-3 and abs(event['next_alpha'] - alpha) <= 1e-3
        assert 0 < event['next_alpha'] - event['alpha'] < 2e-4
        assert abs(event['next_r'] - event['r']) < 1e-3
    assert stick['change'].startswith('stick phases per period 0 -> 2; ')
    assert swap['change'].startswith('crossings per period: ')
    assert first.reason.startswith('reached alpha = 0.8 | the switching sequence changes at ')
    assert middle.second_values[[0, -1]] == pytest.approx([stick['next_alpha'], swap['alpha']])
    assert last.reason.endswith('reached alpha = 3')
    gap = 0.5 * (stick['alpha'] + stick['next_alpha'])
    spec = FAMILY.replace(alpha=gap, r=0.999 * stick['r'])
    tracer = Tracer(spec, 'r')
    start, _ = tracer.first_point(find_cycle(spec, (first.states[-1], first.periods[-1])))
    branch = tracer.trace(start, True, 0.99 * stick['r'], 1.01 * stick['r'], ds=5e-4,
                          ds_max=5e-4, stop=lambda p: 'turned' if p.tangent[5] < 0 else None)
    assert branch.ends == 'turned' and branch.changes[-1].kind == 'discontinuous'
    assert max(p.value for p in branch.points) == pytest.approx(boundary.r_at(gap), abs=1e-4)


def cycles_below(boundary, alpha: float, share: float) -> list:
    """
    Return the two cycles at share r_b of the branch through the boundary's fold at alpha.

    The branch is traced from the fold cycle down in r on both sides of the
    fold, each crossing of share r_b interpolated and shot.
    """
    r, state, period = on_boundary(boundary, alpha)
    spec = FAMILY.replace(alpha=alpha, r=0.999 * r)
    tracer = Tracer(spec, 'r')
    start, half = tracer.first_point(find_cycle(spec, (state, period)), half=True)
    below, cycles = share * r, []
    for direction in (-1.0, 1.0):
        branch = tracer.trace(start, half, 0.9 * below, 1.01 * r, direction=direction,
                              stop=lambda p: 'below' if p.value < below else None)
        assert branch.ends == 'below'
        a, b = branch.points[-2:]
        w = (below - a.value) / (b.value - a.value)
        guess = (1 - w) * a.state + w * b.state, (1 - w) * a.period + w * b.period
        cycles.append(find_cycle(FAMILY.replace(alpha=alpha, r=below), guess))
    return cycles


@pytest.mark.parametrize('alpha', CHECKED)
def test_cycles_below_the_boundary_die_past_it(boundary, alpha):
    """
    Below the boundary (0.98 r_b) the fold's two cycles; from them, at 1.02 r_b, rest.

    Each cycle is a fixed point of another simulator over one period
    (test/independent_arm.py, no code of the package's: to
    conftest.fixed_point_limit, what Newton's stop and the integration
    tolerance leave); at 1.02 r_b every simulation from them decays (what is left,
    a wobble of a few microradians in the friction band, is below a
    thousandth of the cycle's swing).
    """
    from independent_arm import Arm, Ctrl, flow

    cycles = cycles_below(boundary, alpha, 0.98)
    below = FAMILY.replace(alpha=alpha, r=0.98 * boundary.r_at(alpha))
    past = FAMILY.replace(alpha=alpha, r=1.02 * boundary.r_at(alpha))
    assert abs(cycles[0].amplitude - cycles[1].amplitude) > 1e-3
    for cycle in cycles:
        end, _ = flow(Arm(), Ctrl(below.gains.N, below.gains.L), cycle.state, cycle.period)
        assert np.linalg.norm(end - cycle.state) < fixed_point_limit(cycle)
        traj = simulate(past, cycle.state, 30.0)
        assert np.ptp(traj.xi[traj.t > 25.0, 0]) < 1e-3 * 2 * cycle.amplitude


def test_a_stable_cycle_lives_just_below_the_boundary(boundary):
    """At alpha 2.5, 0.98 r_b: the stable cycle of III (the one verify misses) keeps cycling."""
    stable = [c for c in cycles_below(boundary, 2.5, 0.98) if c.stable]
    assert len(stable) == 1 and stable[0].amplitude == pytest.approx(0.0264, abs=1e-4)
    traj = simulate(FAMILY.replace(alpha=2.5, r=0.98 * boundary.r_at(2.5)), stable[0].state, 40.0)
    assert np.ptp(traj.xi[traj.t > 35.0, 0]) == pytest.approx(2 * stable[0].amplitude, rel=1e-3)


@pytest.mark.parametrize('alpha', VERIFIED)
def test_verify_past_the_boundary_is_cycle_free(boundary, alpha):
    """Second method: many starts, shooting and continuation find no cycle at 1.02 r_b."""
    result = verify(FAMILY.replace(alpha=alpha, r=1.02 * boundary.r_at(alpha)))
    assert result.verdict == 'cycle-free'


def test_fold_boundary_from_a_start_outside_the_range(boundary):
    """III is located at alpha 1.2 and continued to the range [1.25, 1.3] asked for."""
    part = fold_boundary(FAMILY, 1.25, 1.3, 2.0, 20.0, alphas=(1.27,))
    assert part.alpha_range == part.covered == (1.2, 1.3) and part.stops == ()
    assert part.r_at(1.27) == pytest.approx(boundary.r_at(1.27), rel=1e-4)
    assert part.r_at(1.3) == pytest.approx(boundary.r_at(1.3), abs=1e-6)
    with pytest.raises(ModelError, match='alpha_lo < alpha_hi'):
        fold_boundary(FAMILY, 3.0, 0.8, 2.0, 20.0)
    with pytest.raises(ModelError, match='spacing'):
        fold_boundary(FAMILY, 0.8, 3.0, 2.0, 20.0, spacing=0.0)


@pytest.mark.parametrize('alpha', VERIFIED)
def test_verify_below_the_boundary_finds_cycles(boundary, alpha):
    """Second method: verify finds the cycles at 0.98 r_b (shown above to exist)."""
    result = verify(FAMILY.replace(alpha=alpha, r=0.98 * boundary.r_at(alpha)))
    assert result.verdict == 'limit-cycling'


def test_symmetry_breaking_continues_in_alpha(sb_i):
    """
    I continued in alpha agrees with the one-parameter location at alpha 1.3.

    The curve's r lies between the two points that the one-parameter
    continuation located on either side of the crossing.
    """
    start = FAMILY.replace(r=sb_i.at.value)
    curve = continue_bifurcation(start, 'symmetry-breaking', 'r', 'alpha', sb_i, 1.2, 1.3)
    assert curve.reason == 'reached alpha = 1.3' and curve.second_values[0] == pytest.approx(1.2)
    r, alpha = curve.first_values[-1], curve.second_values[-1]
    assert abs(curve.first_values[0] - sb_i.at.value) <= LOCATE_TOL
    found, _ = one_parameter(alpha, r, (curve.states[-1], curve.periods[-1]),
                             'symmetry-breaking')
    assert len(found) == 1 and abs(found[0].at.value - r) <= LOCATE_TOL
    lo, hi = sorted((found[0].before.value, found[0].after.value))
    assert lo - 1e-6 <= r <= hi + 1e-6
    assert 3.6 < r < 3.8                                   # I moves to lower r


def one_line(error) -> str:
    message = str(error.value)
    assert '\n' not in message
    return message


@pytest.mark.parametrize('kind, second, lo, hi, message', [
    ('fold', 'alpah', 1.0, 2.0, "unknown model parameter 'alpah' (did you mean alpha?)"),
    ('fold', 'alpha', 2.0, 1.0, 'lo < hi'),
    ('fold', 'alpha', 1.5, 2.0, 'outside [1.5, 2.0]'),
    ('cusp', 'alpha', 1.0, 2.0, 'kind must be one of'),
    ('fold', 'n1', -20.0, 0.0, 'cannot be set independently'),
])
def test_bad_input_fails_with_one_line(fold_iii, kind, second, lo, hi, message):
    start = FAMILY.replace(r=fold_iii.at.value)
    with pytest.raises(ModelError) as error:
        continue_bifurcation(start, kind, 'r', second, fold_iii, lo, hi)
    assert message in one_line(error)


def test_a_start_away_from_the_bifurcation_fails(fold_iii, sb_i):
    """Newton finds no bifurcation of that kind near the start: a clear error."""
    start = FAMILY.replace(r=fold_iii.at.value)
    with pytest.raises(ShootingError) as error:
        continue_bifurcation(start, 'symmetry-breaking', 'r', 'alpha', fold_iii, 1.0, 2.0)
    assert 'not near a symmetry-breaking point of the half map' in one_line(error)
    regular = fold_iii.at
    below = find_cycle(FAMILY.replace(r=12.0), (regular.state, regular.period))
    with pytest.raises(ShootingError) as error:
        continue_bifurcation(FAMILY.replace(r=12.0), 'fold', 'r', 'alpha',
                             (below.state, below.period, 12.0), 1.0, 2.0)
    assert 'not near a fold point of the half map at r = 12' in one_line(error)
