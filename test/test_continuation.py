"""
Continuation of cycles and the bifurcation diagram of the study's r family (alpha 1.2).

What the tool finds is checked by other methods: shooting at fixed r from the branch's
points, simulation from many starts, and the multipliers on both sides of each
bifurcation.
"""

from friction_arm.analysis.bifurcation import diagram, MAX_MULTIPLE
from friction_arm.analysis.continuation import LOCATE_TOL, Tracer
from friction_arm.analysis.response import limit_cycle
from friction_arm.analysis.shooting import find_cycle, finite_difference_flow, ShootingError
from friction_arm.model.gains import radius_gains
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
import numpy as np
import pytest

FAMILY = ModelSpec(gains=radius_gains(6.9))
LO, HI = 2.5, 19.0
FOLD_III = 17.735      # r of the fold III, located to 1e-3 (the README's; AUTO-07p agrees)


@pytest.fixture(scope='module')
def result():
    return diagram(FAMILY, 'r', LO, HI)


def at(r: float) -> ModelSpec:
    return FAMILY.replace(r=r)


def branches_at(result, r, stable=True):
    """Return the branches whose parameter range covers r, with the given stability."""
    return [b for b in result.branches if b.points[0].stable == stable
            and min(p.value for p in b.points) < r < max(p.value for p in b.points)]


def point_at(branch, r):
    return min(branch.points, key=lambda p: abs(p.value - r))


def test_fold_of_the_stable_symmetric_branch(result):
    """
    III: the stable symmetric cycles without sticking fold with unstable symmetric ones.

    Shooting from the branch finds the stable cycle just below the fold and none just above;
    no cycle is on the diagram beyond it.
    """
    fold, = [b for b in result.bifurcations if b.kind == 'fold' and b.value > 10]
    assert fold.value == pytest.approx(FOLD_III, abs=2e-3)
    E = [b for b in result.branches if b.label in fold.branches and b.points[0].stable][0]
    assert E.points[0].symmetric and {p.stick_phases for p in E.points} == {0}
    near = [point_at(E, fold.value - d) for d in (0.05, 0.003)]
    farther, below = (find_cycle(at(p.value), (p.state, p.period)) for p in near)
    guess = (below.state, below.period)
    assert below.stable and below.symmetric
    mu = [max(abs(c.floquet_multipliers[1:])) for c in (farther, below)]
    assert 0.8 < mu[1] < 1.0 and mu[0] < mu[1]          # a multiplier rising towards +1
    with pytest.raises(ShootingError):
        find_cycle(at(fold.value + 0.02), guess)
    assert max(p.value for b in result.branches for p in b.points) <= fold.value + LOCATE_TOL


def test_symmetry_breaking_of_the_stable_symmetric_branch(result):
    """
    II: the stable symmetric branch without sticking ends where a half-map multiplier crosses -1.

    It ends there downwards in r, and two stable asymmetric mirror branches end on it there.
    """
    found = [b for b in result.bifurcations if b.kind == 'symmetry-breaking' and 5 < b.value < 6]
    assert len(found) == 1
    ii = found[0]
    labels = {b.label: b for b in result.branches}
    meeting = [labels[x] for x in ii.branches]
    asymmetric = [b for b in meeting if not b.points[0].symmetric]
    assert len(asymmetric) == 2 and all(b.points[0].stable for b in asymmetric)
    a, b = asymmetric
    pa, pb = point_at(a, 5.0), point_at(b, 5.0)
    assert pa.peak == pytest.approx(-pb.trough, rel=1e-9)      # mirror images
    # the multipliers on both sides, by shooting at fixed r from the diagram's points
    symmetric = [x for x in meeting if x.points[0].symmetric and x.points[0].stable][0]
    p = point_at(symmetric, ii.value + 0.05)
    above = find_cycle(at(ii.value + 0.03), (p.state, p.period))
    assert above.stable and above.symmetric
    q = point_at(a, ii.value - 0.05)
    below = find_cycle(at(ii.value - 0.05), (q.state, q.period))
    assert below.stable and not below.symmetric


def test_stable_symmetric_branch_with_two_stick_phases_at_small_r(result):
    """
    A: stable symmetric cycles with two stick phases from the range's start.

    They last up to a symmetry-breaking bifurcation near r = 3.85, past which the symmetric
    branch is unstable (checked by shooting on either side).
    """
    first = [b for b in result.branches if min(p.value for p in b.points) < LO + 0.2
             and b.points[0].symmetric and b.points[0].stable]
    assert len(first) == 1
    A = first[0]
    assert {p.stick_phases for p in A.points} == {2}
    end = max(p.value for p in A.points)
    assert any(b.kind == 'symmetry-breaking' and abs(b.value - end) < 2 * LOCATE_TOL
               for b in result.bifurcations)
    p = point_at(A, end)
    stable_side = find_cycle(at(end - 0.02), (p.state, p.period))
    unstable_side = find_cycle(at(end + 0.02), (p.state, p.period))
    assert stable_side.stable and stable_side.symmetric
    assert not unstable_side.stable and unstable_side.symmetric


@pytest.mark.parametrize('r', [4.3, 8.0, 12.0, 16.0])
def test_stable_branches_against_simulation(result, r):
    """
    Each stable branch at r settles on a cycle of the same peak (to 0.5 %).

    Each is simulated from a point of the branch perturbed by 1 %; at each r the diagram has
    at least one stable branch.
    """
    branches = branches_at(result, r)
    assert branches
    for branch in branches:
        p = point_at(branch, r)
        spec = at(p.value)
        traj = simulate(spec, p.state * 1.01, 60 * p.period)
        measured = limit_cycle(traj, tail=0.2)
        assert measured is not None
        assert measured['amplitude'] == pytest.approx(p.peak, rel=5e-3)


# mirrored pairs of starts (the loop is odd: a start and its mirror reach mirror cycles)
STARTS = [(s * x, 0.0, 0.0, 0.0) for x in (0.01, 0.05, 0.1, 0.2, 0.3, 0.45) for s in (1, -1)] + \
    [(0.0, s * v, 0.0, 0.0) for v in (0.3, 1.0, 2.0) for s in (1, -1)] + \
    [(3.1, 0.0, 3.0, 0.0), (-3.1, 0.0, -3.0, 0.0)]


def settled(spec: ModelSpec, start):
    """
    Return where a simulation from ``start`` settles after 60 s: 'rest', (peak, period), or None.

    Rest: x1 swings less than 1e-4 rad over the last 20 s of 80; a cycle: what
    response.limit_cycle measures over the last quarter; None: neither.
    """
    traj = simulate(spec, start, 80.0)
    if np.ptp(traj.xi[traj.t > 60.0, 0]) < 1e-4:
        return 'rest'
    cycle = limit_cycle(traj, tail=0.25)
    return None if cycle is None else (cycle['amplitude'], cycle['period'])


def on_branch(branch, r):
    """Return (peak, period) of ``branch`` at r, interpolated between its points."""
    v, peak, period = (np.array(column) for column in
                       zip(*sorted((p.value, p.peak, p.period) for p in branch.points)))
    return float(np.interp(r, v, peak)), float(np.interp(r, v, period))


@pytest.mark.parametrize('r', [3.5, 4.3, 5.0, 10.0, 18.5])
def test_every_attractor_of_simulation_is_a_stable_branch(result, r):
    """
    Where simulations from 20 starts settle, between bifurcations, is what the diagram says.

    Simulation tells stability by itself: what it settles on attracts. Every start comes to
    rest or settles on a cycle (:func:`settled`; one that does neither fails). The distinct
    cycles are as many as the diagram's stable branches at r, each has the peak and period of
    one of them (interpolated in r, to 1 %), and every stable branch is reached. At r = 18.5,
    past the fold, the diagram has no stable branch and every start comes to rest.
    """
    spec = at(r)
    ends = [settled(spec, start) for start in STARTS]
    assert None not in ends, [start for start, end in zip(STARTS, ends) if end is None]
    cycles = []
    for end in ends:
        if end != 'rest' and not any(np.allclose(end, c, rtol=1e-3) for c in cycles):
            cycles.append(end)
    expected = [on_branch(b, r) for b in branches_at(result, r)]
    assert len(cycles) == len(expected), (cycles, expected)
    for peak, period in expected:
        assert any(np.allclose(c, (peak, period), rtol=1e-2, atol=0) for c in cycles), \
            ((peak, period), cycles)
    if r > FOLD_III:
        assert ends == ['rest'] * len(STARTS)


def test_each_bifurcation_type_on_its_multipliers(result):
    """
    On the two located points either side of every change, the multipliers say what the type says.

    A fold flips the parameter's direction, symmetry-breaking moves a half-map multiplier
    across -1, a discontinuous change alters the switching sequence.
    """
    curves = result.curves
    kinds = set()
    for curve in curves:
        for change in curve.changes:
            a, b = change.before, change.after
            assert abs(a.value - b.value) <= LOCATE_TOL * 1.01 or change.kind == 'fold'
            kinds.add(change.kind)
            if change.kind == 'fold':
                assert np.sign(a.tangent[5]) != np.sign(b.tangent[5])
            elif change.kind == 'symmetry-breaking':
                near = [m for m in np.concatenate((a.half_multipliers, b.half_multipliers))
                        if m.real < 0 and abs(m.imag) < 1e-9]
                assert min(abs(abs(m) - 1.0) for m in near) < 0.05
                assert a.unstable_count != b.unstable_count
            elif change.kind == 'discontinuous':
                assert a.signature != b.signature and a.unstable_count != b.unstable_count
    assert {'fold', 'symmetry-breaking'} <= kinds


def test_tracer_rejects_unknown_parameters():
    with pytest.raises(Exception, match='unknown model parameter'):
        Tracer(FAMILY, 'radius')


def test_branch_switching_at_symmetry_breaking():
    """
    Over 5 <= r <= 19 the simulations seed only symmetric cycles.

    The asymmetric pair below II comes from branch switching along the half map's critical
    eigenvector, mirrored.
    """
    upper = diagram(FAMILY, 'r', 5.0, 19.0)
    asymmetric = [b for b in upper.branches if not b.points[0].symmetric]
    assert len(asymmetric) == 2 and all(b.points[0].stable for b in asymmetric)
    a, b = asymmetric
    assert point_at(a, 5.2).peak == pytest.approx(-point_at(b, 5.2).trough, rel=1e-9)
    q = point_at(a, 5.2)
    shot = find_cycle(at(q.value), (q.state, q.period))
    assert not shot.symmetric and shot.amplitude == pytest.approx(q.peak, rel=1e-6)


def test_continuation_in_alpha_holds_r():
    """
    --parameter alpha: the observer's poles move, the controller's stay.

    A traced point agrees with shooting at its alpha.
    """
    spec = ModelSpec(gains=radius_gains(10.0, 1.2))
    tracer = Tracer(spec, 'alpha')
    first, half = tracer.first_point(find_cycle(spec))
    branch = tracer.trace(first, half, 1.1, 1.6, direction=1.0)
    assert branch.ends == 'left the range' and branch.points[-1].value > 1.6
    p = point_at(branch, 1.4)
    varied = spec.replace(alpha=p.value)
    assert varied.value('r') == pytest.approx(10.0, rel=1e-12)
    shot = find_cycle(varied, (p.state, p.period))
    assert shot.period == pytest.approx(p.period, rel=1e-7)


def test_period_two_branch_through_r3(result):
    """
    Where the period-1 pair is unstable (r = 2.830 to 3.049), a cycle of twice its period attracts.

    The doubled branch from 3.049 passes r = 3.0 with peak 0.1332 rad (its mirror image
    0.5026) and period 6.626 s. Shooting at r = 3.0 from its point converges to a stable
    cycle whose multipliers (variational equations with saltation jumps) are the eigenvalues
    of the Jacobian of the flow by central differences of the flow map, 0.484 and 0.042
    beside the trivial one; half a period on, the state is far from where it was (not a
    period-1 cycle traversed twice).
    """
    doubled = [(peak, period, b) for b in result.branches if b.multiple == 2 and b.stable
               for peak, _, period in b.at(3.0)]
    (peak, period, branch), = [c for c in doubled if abs(c[0] - 0.1332) < 2e-3]
    assert period == pytest.approx(6.626, abs=5e-3)
    mirror, = [b for b in result.branches if b.label == branch.mirror]
    assert [p for p, _, _ in mirror.at(3.0)] == pytest.approx([0.5026], abs=2e-3)
    p = point_at(branch, 3.0)
    spec = at(3.0)
    cycle = find_cycle(spec, (p.state, p.period))
    assert cycle.stable and not cycle.symmetric
    assert (cycle.amplitude, cycle.period) == pytest.approx((0.1332, 6.626), abs=5e-4)
    by_differences = finite_difference_flow(spec, cycle.state, cycle.period)
    expected = np.sort(np.abs(np.linalg.eigvals(by_differences.jacobian)))[::-1]
    variational = np.sort(np.abs(cycle.floquet_multipliers))[::-1]
    assert variational == pytest.approx(expected, abs=2e-3)
    assert expected[1:3] == pytest.approx([0.484, 0.042], abs=3e-3)
    half = simulate(spec, cycle.state, cycle.period / 2).final_state
    assert np.linalg.norm(half - cycle.state) > 0.05


def test_every_doubled_branch_by_shooting_and_simulation(result):
    """
    A second method behind each branch born at a period doubling, at its middle point.

    Shooting at fixed r converges to a cycle of the branch's peak and period that is no
    shorter cycle traversed twice; a stable branch is where a simulation from that point,
    perturbed by 1e-3, settles (response.limit_cycle measures it, to 0.5 % in peak and 1 %
    in period). The doubled branches reach period 4.
    """
    doubled = [b for b in result.branches if b.multiple > 1 and not b.label.endswith("'")]
    assert {b.multiple for b in doubled} == {2, 4} and sum(b.stable for b in doubled) >= 4
    for b in doubled:
        p = b.points[len(b.points) // 2]
        spec = at(p.value)
        cycle = find_cycle(spec, (p.state, p.period))
        assert (cycle.amplitude, cycle.period) == pytest.approx((p.peak, p.period), rel=1e-6)
        half = simulate(spec, cycle.state, cycle.period / 2).final_state
        assert np.linalg.norm(half - cycle.state) > 1e-3 * (p.peak - p.trough), b.label
        if b.stable:
            traj = simulate(spec, p.state * (1 + 1e-3), 80 * p.period)
            measured = limit_cycle(traj, tail=0.2)
            assert measured is not None, b.label
            assert measured['amplitude'] == pytest.approx(p.peak, rel=5e-3), b.label
            assert measured['period'] == pytest.approx(p.period, rel=1e-2), b.label


def test_the_study_letters_follow_the_properties(result):
    """
    The study's A ... F and I, II, III, found by what they are, checked by shooting.

    A: stable symmetric with two stick phases; E: stable symmetric without sticking, F
    unstable symmetric, the two meeting at the fold III; B unstable symmetric born where A
    loses stability (I); C and D a stable asymmetric mirror pair ending on E (II). Each
    letter's cycle, shot at fixed r from the branch's middle, has the properties its letter
    says; the other branches carry no letter.
    """
    letters = {b.study_label: b for b in result.branches if b.study_label}
    assert sorted(letters) == list('ABCDEF')
    numerals = {f.study_label: f for f in result.bifurcations if f.study_label}
    assert sorted(numerals) == ['I', 'II', 'III']
    assert numerals['I'].kind == 'symmetry-breaking' and numerals['I'].value == \
        pytest.approx(3.849, abs=2e-3)
    assert numerals['II'].kind == 'symmetry-breaking' and numerals['II'].value == \
        pytest.approx(5.523, abs=2e-3)
    assert numerals['III'].kind == 'fold' and numerals['III'].value == \
        pytest.approx(FOLD_III, abs=2e-3)
    assert {letters[x].label for x in 'EF'} == set(numerals['III'].branches)
    assert {letters[x].label for x in 'AB'} <= set(numerals['I'].branches)
    assert {letters[x].label for x in 'CDE'} <= set(numerals['II'].branches)
    assert letters['C'].mirror == letters['D'].label
    says = {'A': (True, True, {2}), 'B': (False, True, None), 'C': (True, False, {0, 1}),
            'D': (True, False, {0, 1}), 'E': (True, True, {0}), 'F': (False, True, None)}
    for letter, (stable, symmetric, sticks) in says.items():
        b = letters[letter]
        p = b.points[len(b.points) // 2]
        cycle = find_cycle(at(p.value), (p.state, p.period))
        assert (cycle.stable, cycle.symmetric) == (stable, symmetric), letter
        assert sticks is None or cycle.stick_phases in sticks, letter
    assert letters['C'].name == 'stable asymmetric, 0 or 1 stick phases'


def test_a_period_doubling_names_the_branch_born_there(result):
    """
    Each followed period doubling lists the branch of twice the period born there.

    The doubled curve ends where it meets the cycles it doubled from instead of passing
    through them: no fold lies at a period doubling. The one at r = 2.798 on the
    period-4 cycles is not followed (period 8 > MAX_MULTIPLE).
    """
    multiple = {b.label: b.multiple for b in result.branches}
    doublings = [f for f in result.bifurcations if f.kind == 'period-doubling']
    followed = [f for f in doublings
                if 2 * min(multiple[x] for x in f.branches) <= MAX_MULTIPLE]
    assert len(followed) >= 8 and len(doublings) > len(followed)
    for f in followed:
        parent = min(multiple[x] for x in f.branches)
        assert 2 * parent in {multiple[x] for x in f.branches}, f
    for f in doublings:
        assert not any(g.kind == 'fold' and abs(g.value - f.value) < 2 * LOCATE_TOL
                       and abs(g.peak - f.peak) < 1e-2 for g in result.bifurcations), f
