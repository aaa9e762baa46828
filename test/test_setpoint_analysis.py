"""
The analyses beyond single shooting, about a held set point (issue 31).

Where no effect depends on the angle, the loop held at y_d is the loop held at 0 moved by
y_d in x1 and xhat1: shooting, the census, verify, a small design and a short diagram in r
at y_d = 1 find what they find at 0, and every state they report, moved back by
[1, 0, 1, 0], is a cycle of the loop at 0 by its own flow map (or, shot there, has the same
peak and period). With an unbalance the set point changes what the loop does:
``bifurcation --parameter setpoint`` over [-pi, pi] finds cycles only near the hold where the
arm hangs straight down, and simulations from several starts at fixed holds, measured by
response.limit_cycle and shot from where they settle, say the same. A family odd-symmetric
about its set point is mirrored (about it); the unbalance's family over the set point is not.
"""

import contextlib
import io
import json
import math

from conftest import fixed_point_limit
from friction_arm import cli
from friction_arm.analysis.bifurcation import diagram, stays_symmetric
from friction_arm.analysis.census import attractors_task, CENSUS_STARTS, settle
from friction_arm.analysis.continuation import LOCATE_TOL
from friction_arm.analysis.design import design
from friction_arm.analysis.equilibria import equilibrium_set
from friction_arm.analysis.response import limit_cycle, steady_state_error
from friction_arm.analysis.shooting import find_cycle
from friction_arm.analysis.verify import verify
from friction_arm.model.effects import Effects
from friction_arm.model.gains import radius_gains
from friction_arm.model.params import LARGE_GAINS
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import flow, simulate
import numpy as np
import pytest

Y_D = 1.0                                    # rad: the set point held against 0
SHIFT = np.array([Y_D, 0.0, Y_D, 0.0])       # what the set point moves a state by
FAMILY = ModelSpec(gains=radius_gains(6.9))  # the study's r family, alpha 1.2
# the same number measured at y_d and at 0 by the same code: the integrator's error control
# sees |x1| near 1 instead of near 0, which moves what it computes by about its tolerance
# (1e-9) times the multipliers (peaks, periods measured within 1.5e-10; multipliers,
# through the variational equations, within 1.1e-7: MULTIPLIERS)
SAME = 1e-7
MULTIPLIERS = 1e-6
UNBALANCE = ModelSpec(effects=Effects(gravity=0.3))   # row-1 gains, hanging down at x1 = 0
ROW1 = ['--gains', '-0.26', '-0.06', '2.3077', '1.4793']
# about the set point: displaced either way, pushed, the study's start, a large swing
STARTS = ((0.3, 0.0, 0.0, 0.0), (-0.3, 0.0, 0.0, 0.0), (0.05, 0.0, 0.0, 0.0),
          (0.0, 0.5, 0.0, 0.0), (3.1, 0.0, 3.0, 0.0), (-1.0, 0.0, 0.0, 0.0))
SETTLE_TIME = 150.0       # s simulated from each start (the cycles near 1.5 s settle in 50)
# continuation stops at NEWTON_TOL (1e-8) relative to |xi - c| (c the set point's rest), an
# error that comes back through the multipliers: a point shot again agrees to this
CONTINUED = 1e-6
PNG = b'\x89PNG\r\n\x1a\n'


class Here:
    """The parallel map of the design, run in this process (the same tasks, in turn)."""

    def run(self, function, items, progress=None):
        return [function(item) for item in items]


def is_cycle(spec, state, period, point) -> bool:
    """
    Return whether ``state`` comes back to itself over ``period`` under ``spec``.

    To fixed_point_limit of ``point`` (a Cycle or BranchPoint: its multipliers, its state).
    """
    end = flow(spec, state, period).xi
    return float(np.linalg.norm(end - state)) <= fixed_point_limit(point)


def test_shooting_and_the_census_at_a_set_point_are_the_translation():
    """
    Row 1's cycle at y_d = 1 is the one at 0 moved by [1, 0, 1, 0]; peak and period agree.

    Shot from the moved guess, state, peak and period agree to SAME, the Floquet
    multipliers to MULTIPLIERS; found from the search starts (about the set point) it has
    the same peak and period, its state on the cycle at 0 when moved back. The census's
    settle from a start about the set point ends on the same cycle, and at rest (from
    another start, and at r = 18.5) at the same distance from the set point.
    """
    at_zero, held = ModelSpec(), ModelSpec(setpoint=Y_D)
    c0 = find_cycle(at_zero)
    c1 = find_cycle(held, (c0.state + SHIFT, c0.period))
    assert c1.setpoint == Y_D and c1.as_dict()['setpoint'] == Y_D
    assert np.abs(c1.state - SHIFT - c0.state).max() < SAME
    assert (c1.amplitude, c1.period) == pytest.approx((c0.amplitude, c0.period), abs=SAME)
    assert np.abs(c1.floquet_multipliers - c0.floquet_multipliers).max() < MULTIPLIERS
    searched = find_cycle(held)
    assert (searched.amplitude, searched.period) == pytest.approx((c0.amplitude, c0.period),
                                                                  abs=SAME)
    assert is_cycle(at_zero, searched.state - SHIFT, searched.period, searched)
    a0, a1 = (settle(spec, (1.0, 0.0, 0.0, 0.0)) for spec in (at_zero, held))
    assert a0.kind == a1.kind == 'periodic'
    assert (a1.peak, a1.trough, a1.period) == pytest.approx((a0.peak, a0.trough, a0.period),
                                                            abs=SAME)
    assert a1.peak == pytest.approx(c0.amplitude, abs=SAME)
    for spec0, spec1, start in ((at_zero, held, (-0.2, 0.0, 0.0, 0.3)),
                                (FAMILY.replace(r=18.5), FAMILY.replace(r=18.5, setpoint=Y_D),
                                 (0.3, 0.0, 0.0, 0.0))):
        rest0, rest1 = settle(spec0, start), settle(spec1, start)
        assert rest0.kind == rest1.kind == 'rest', start
        assert rest1.peak == pytest.approx(rest0.peak, abs=SAME)
        assert abs(rest1.state[0] - Y_D) == pytest.approx(rest1.peak, abs=1e-15)


def test_verify_at_a_set_point_is_the_translation():
    """
    Verify the study's large gains at y_d = 1: the cycles, bound and folds of y_d = 0.

    The same cycles (peak and period to SAME, from the same starts about the set point, by
    the same methods), each a cycle of the loop at 0 when moved back; the same error bound;
    the folds continued in r within LOCATE_TOL (each is located to it by bisection).
    """
    v0, v1 = (verify(ModelSpec(gains=LARGE_GAINS, setpoint=y)) for y in (0.0, Y_D))
    assert v1.verdict == v0.verdict == 'limit-cycling' and len(v1.limit_cycles) == 2
    for f0, f1 in zip(v0.limit_cycles, v1.limit_cycles):
        assert (f1.start, f1.found_by) == (f0.start, f0.found_by)
        assert (f1.cycle.amplitude, f1.cycle.period) == pytest.approx(
            (f0.cycle.amplitude, f0.cycle.period), abs=SAME)
        assert is_cycle(ModelSpec(gains=LARGE_GAINS), f1.cycle.state - SHIFT, f1.cycle.period,
                        f1.cycle)
    assert v1.steady_state_error_bound == pytest.approx(v0.steady_state_error_bound, rel=1e-9)
    assert len(v1.folds) == len(v0.folds) > 0
    assert np.abs(np.subtract(v1.folds, v0.folds)).max() <= LOCATE_TOL
    assert v1.as_dict()['setpoint'] == Y_D and v0.as_dict()['setpoint'] == 0.0


def test_a_small_design_at_a_set_point_is_the_translation():
    """
    The design over alpha in [1.18, 1.22] at y_d = 1 recommends the gains it does at 0.

    The fold boundary (two-parameter continuation, converged to 1e-9) and the recommended
    radius agree to 1e-6 relative, the error bounds to 1e-9; verify calls both cycle-free;
    the JSON says the set point.
    """
    (chart0, d0), (chart1, d1) = (design(ModelSpec(setpoint=y), 1.18, 1.22, 1e-5, Here())
                                  for y in (0.0, Y_D))
    assert np.allclose(chart1.fold, chart0.fold, rtol=1e-6, atol=0)
    assert np.allclose(chart1.bounds, chart0.bounds, rtol=1e-9, atol=0)
    rec0, rec1 = d0['recommended'], d1['recommended']
    assert rec1['alpha'] == rec0['alpha']
    assert rec1['r'] == pytest.approx(rec0['r'], rel=1e-6)
    assert d1['verified']['verdict'] == d0['verified']['verdict'] == 'cycle-free'
    assert d1['setpoint'] == d1['verified']['setpoint'] == d1['model']['setpoint'] == Y_D


def test_a_diagram_in_r_at_a_set_point_is_the_translation_and_mirrored_about_it():
    """
    In r over [5, 5.8] at y_d = 1: the branches, II and census of y_d = 0, mirrored about 1.

    The same branches (labels, names, the study's letters C, D, E, mirror pairs) and
    bifurcations (kinds, branches; values within 2 LOCATE_TOL, both located to LOCATE_TOL);
    every point of every branch, moved back, shot at its r at y_d = 0 has its peak and period
    (to CONTINUED); the mirror images are cycles of the loop at 1 (its flow map), 2 c - xi of
    their originals; the census at r = 5 and 5.8 (its starts and those near the traced
    cycles, about the set point) finds the same attractors from as many starts.
    """
    d0, d1 = (diagram(FAMILY.replace(setpoint=y), 'r', 5.0, 5.8, census=2)
              for y in (0.0, Y_D))
    assert (d1.symmetric, d1.setpoint) == (True, Y_D)

    def named(d):
        return [(b.label, b.name, b.study_label, b.mirror) for b in d.branches]
    assert named(d1) == named(d0)
    assert {b.study_label for b in d1.branches} == {None, 'C', 'D', 'E'}
    assert [(f.kind, f.branches, f.study_label) for f in d1.bifurcations] == \
        [(f.kind, f.branches, f.study_label) for f in d0.bifurcations] != []
    for f0, f1 in zip(d0.bifurcations, d1.bifurcations):
        assert abs(f1.value - f0.value) <= 2 * LOCATE_TOL
    labels = {b.label: b for b in d1.branches}
    checked = 0
    for branch in d1.branches:
        for p in branch.points:
            shot = find_cycle(FAMILY.replace(r=p.value), (p.state - SHIFT, p.period))
            assert (shot.amplitude, shot.period) == pytest.approx((p.peak, p.period),
                                                                  abs=CONTINUED)
            checked += 1
        if branch.mirror is not None and "'" in branch.label:
            original = labels[branch.mirror]
            for p, q in zip(original.points, branch.points):
                assert np.abs(q.state - (2 * SHIFT - p.state)).max() < 1e-15    # rounding
                assert is_cycle(FAMILY.replace(r=q.value, setpoint=Y_D), q.state, q.period, q)
                checked += 1
    assert checked > 30
    assert [c.value for c in d1.census] == [c.value for c in d0.census] == [5.0, 5.8]
    found = [(a0, a1) for c0, c1 in zip(d0.census, d1.census)
             for a0, a1 in zip(c0.attractors, c1.attractors)]
    assert len(found) == sum(len(c.attractors) for c in d1.census) >= 2
    for a0, a1 in found:
        assert (a1.kind, a1.starts, a1.branch) == (a0.kind, a0.starts, a0.branch)
        assert (a1.peak, a1.period or 0.0) == pytest.approx((a0.peak, a0.period or 0.0),
                                                            abs=SAME)


@pytest.mark.parametrize('spec, name, lo, hi, symmetric', [
    (ModelSpec(), 'setpoint', -math.pi, math.pi, True),       # no effect: a translation
    (UNBALANCE, 'setpoint', -math.pi, math.pi, False),
    (UNBALANCE, 'r', 3.0, 6.0, True),                          # hanging straight down ...
    (UNBALANCE.replace(setpoint=math.pi), 'gravity', 0.1, 0.3, True),   # ... or up
    (UNBALANCE.replace(setpoint=math.pi / 2), 'r', 3.0, 6.0, False),
    (UNBALANCE, 'gravity_angle', 0.0, 1.0, False),
    (ModelSpec(), 'torque_offset', 0.0, 0.05, False),
    # symmetric at every one of 25 evenly spread values, but not between them
    (UNBALANCE, 'setpoint', -12 * math.pi, 12 * math.pi, False),
    (ModelSpec().replace(cogging_amplitude=0.05, cogging_period=0.1), 'setpoint', 0.0, 1.2,
     False),
])
def test_which_families_stay_symmetric_about_their_set_point(spec, name, lo, hi, symmetric):
    """
    The unbalance keeps the symmetry hanging down or up at the set point, else breaks it.

    A set point varied with an angle-dependent effect on is never symmetric, whatever
    values a sample of the range happens to hit (pi apart for the unbalance, a cogging
    period of 0.1 rad).
    """
    assert stays_symmetric(spec, name, lo, hi) is symmetric


def test_the_unbalance_family_is_traced_through_the_symmetric_hold_unmirrored():
    """
    Over y_d in [-0.15, 0.15] one stable branch runs from the seeds through y_d = 0.

    The seeds (at +-0.021, +-0.064, +-0.107) are asymmetric cycles; the family is not
    symmetric about its set point, so none is mirrored, and the branch passes the symmetric
    cycle at y_d = 0 (peak and trough balanced: peak + trough changes sign there, between
    two points within 0.05 rad of 0) without stopping there. Every fifth point and the two
    about 0 are cycles of the loop at their own set point (its flow map over the period
    returns them, fixed_point_limit).
    """
    d = diagram(UNBALANCE, 'setpoint', -0.15, 0.15)
    assert d.symmetric is False and d.branches
    assert all(b.mirror is None for b in d.branches)
    through, = [b for b in d.branches if b.stable and b.start < -0.14 and b.stop > 0.1]
    points = sorted(through.points, key=lambda p: p.value)
    about = [(a, b) for a, b in zip(points, points[1:])
             if (a.peak + a.trough) * (b.peak + b.trough) <= 0]
    assert len(about) == 1 and all(abs(p.value) < 0.05 for p in about[0]), \
        [(a.value, b.value) for a, b in about]
    checked = list(through.points[::5]) + list(about[0])
    for p in checked:
        assert is_cycle(UNBALANCE.replace(setpoint=p.value), p.state, p.period, p), p.value
    assert len(checked) > 6


def test_the_census_tells_rests_apart_by_the_segment_holding_them():
    """
    Held at y_d = 2, 15 census starts rest in the set point's segment, one swings over.

    The study's start (x1 = 5.1) comes to rest in the outer segment (x1 near 4.29); the
    census reports two rests, each with the segment of the equilibrium set that holds it
    (the diagram matches them to SE and UE), and the rest stays where it is for 500 s more
    of simulation (no turning point, x1 still to 1e-12). At -2, its mirror image, the same
    counts.
    """
    from friction_arm.analysis.bifurcation import _match, EQUILIBRIA, OUTER_EQUILIBRIA

    for y_d, held in ((2.0, (1, 15)), (-2.0, (15, 1))):
        spec = UNBALANCE.replace(setpoint=y_d)
        eqset = equilibrium_set(spec)
        segments = eqset.segments
        rests = attractors_task((spec, CENSUS_STARTS, 1e-9))
        assert [a.kind for a in rests] == ['rest', 'rest']
        assert tuple(a.starts for a in rests) == held and [a.segment for a in rests] == [0, 1]
        for a in rests:
            seg = segments[a.segment]
            assert seg.x1_lo <= a.state[0] <= seg.x1_hi, (y_d, a.state)
            assert _match(a, y_d, [], spec) == (EQUILIBRIA if seg is eqset.origin
                                                else OUTER_EQUILIBRIA)
            later = simulate(spec, a.state, 500.0)
            assert later.extrema_t.size == 0 and abs(later.final_state[0] - a.state[0]) < 1e-12


@pytest.fixture(scope='module')
def over_setpoint(tmp_path_factory):
    """Return (JSON, stdout, figure path) of the unbalance's diagram over y_d in [-pi, pi]."""
    folder = tmp_path_factory.mktemp('setpoint')
    model = folder / 'unbalance.yaml'
    model.write_text('effects:\n  gravity: 0.3\n')
    out_json, out_png = folder / 'd.json', folder / 'd.png'
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = cli.main(['bifurcation', '--parameter', 'setpoint', '--model', str(model),
                         *ROW1, '--census', '5', '--workers', '1', '--no-progress',
                         '--json', str(out_json), '--plot', str(out_png)])
    assert code == 0
    return json.loads(out_json.read_text()), stdout.getvalue(), out_png


def stable_cycles(doc, y_d: float) -> list:
    """
    Return the cycles at ``y_d`` of every stable branch of the diagram's JSON.

    Each shot at y_d from the branch's point nearest it (its state and period).
    """
    spec = UNBALANCE.replace(setpoint=y_d)
    cycles = []
    for branch in doc['branches']:
        stable = [p for p in branch['points'] if p['stable']]
        values = [p['r'] for p in stable]
        if stable and min(values) <= y_d <= max(values):
            near = min(stable, key=lambda p: abs(p['r'] - y_d))
            cycles.append(find_cycle(spec, (near['state'], near['period'])))
    return cycles


def test_the_unbalance_cycles_near_hanging_down_only(over_setpoint):
    """
    The diagram over [-pi, pi]: cycles only within 0.18 rad of hanging down, none mirrored.

    The family is not symmetric about its set point (it moves against the unbalance), so no
    branch has a mirror image and none stops on meeting a symmetric cycle; a stable branch
    runs through y_d = 0, where the cycle is symmetric, to two folds near +-0.175. The
    census at -pi, -pi/2, 0, pi/2 and pi (16 starts each) finds a cycle at 0 only; the
    figure is written.
    """
    doc, out, png = over_setpoint
    assert doc['parameter'] == 'setpoint' and doc['range'] == [-math.pi, math.pi]
    assert doc['setpoint'] is None and doc['symmetric'] is False
    assert 'not odd-symmetric about its set point' in out
    values = [p['r'] for b in doc['branches'] for p in b['points']]
    assert values and max(abs(v) for v in values) < 0.18
    assert all(b['mirror'] is None and "'" not in b['label'] for b in doc['branches'])
    assert not any(b['ends'].startswith('meets the symmetric') for b in doc['branches'])
    folds = sorted(f['r'] for f in doc['bifurcations'] if f['type'] == 'fold')
    assert len(folds) == 2 and folds[0] < -0.17 and folds[1] > 0.17
    assert len(stable_cycles(doc, 0.0)) == 1
    census = {round(c['r'], 4): {a['kind'] for a in c['attractors']} for c in doc['census']}
    assert census == {-3.1416: {'rest'}, -1.5708: {'rest'}, 0.0: {'periodic'},
                      1.5708: {'rest'}, 3.1416: {'rest'}}
    assert png.read_bytes()[:8] == PNG


@pytest.mark.parametrize('y_d', [0.0, 0.1, -0.1])
def test_simulations_at_a_hold_near_hanging_down_settle_on_the_branch(over_setpoint, y_d):
    """
    At y_d = 0, 0.1, -0.1 the starts settle on a cycle of the diagram's stable branch.

    Each response is measured by response.limit_cycle about the set point (its turning
    points) and shot from where it ended with the period measured: shooting converges, its
    peak that of the measurement (1e-6 rad: both locate the turning points to the
    integration tolerance), and peak and period are those of the branch's cycle at y_d (shot
    there from the branch's nearest point: 1e-6). At y_d = -0.1 a rest coexists, reached
    from (0.05, 0, 0, 0); every other start cycles.
    """
    branch, = stable_cycles(over_setpoint[0], y_d)
    spec = UNBALANCE.replace(setpoint=y_d)
    cycled = []
    for start in STARTS:
        traj = simulate(spec, spec.center + np.array(start), SETTLE_TIME)
        measured = limit_cycle(traj, tail=0.3, setpoint=y_d)
        if measured is None:
            assert steady_state_error(traj, tail=0.3, setpoint=y_d) is not None, start
            continue
        shot = find_cycle(spec, (traj.final_state, measured['period']))
        assert shot.amplitude == pytest.approx(measured['amplitude'], abs=1e-6), start
        assert (shot.amplitude, shot.period) == pytest.approx((branch.amplitude, branch.period),
                                                              abs=1e-6), start
        cycled.append(start)
    assert len(cycled) >= len(STARTS) - 1, f'at y_d = {y_d} only {cycled} cycle'


@pytest.mark.parametrize('y_d', [0.5, -1.0, 2.0, math.pi])
def test_no_cycle_at_holds_away_from_hanging_down(over_setpoint, y_d):
    """
    At y_d = 0.5, -1, 2 and pi every one of STARTS comes to rest: no cycle there.

    Each response settles over its last 30 % (response.steady_state_error) and has no
    settled cycle (response.limit_cycle); the diagram has no branch there either.
    """
    spec = UNBALANCE.replace(setpoint=y_d)
    for start in STARTS:
        traj = simulate(spec, spec.center + np.array(start), SETTLE_TIME)
        assert limit_cycle(traj, tail=0.3, setpoint=y_d) is None, (y_d, start)
        assert steady_state_error(traj, tail=0.3, setpoint=y_d) is not None, (y_d, start)
    assert stable_cycles(over_setpoint[0], y_d) == []


@pytest.mark.parametrize('argv, message', [
    (['bifurcation', '--parameter', 'setpoint', '--r-min', '1', '--r-max', '-1'],
     'need --r-min < --r-max, both finite, got 1 and -1'),
    (['bifurcation', '--parameter', 'setpoint', '--r-max', 'nan'],
     'need --r-min < --r-max, both finite, got -3.14159 and nan'),
    (['bifurcation', '--parameter', 'setpoint', '--setpoint', '0.5'],
     '--setpoint holds the set point; with --parameter setpoint give its range'),
    (['bifurcation', '--setpoint', 'nan'], 'setpoint must be finite'),
    (['bifurcation', *ROW1, '--setpoint', 'inf'], 'setpoint must be finite'),
    (['design', '--alpha-min', '1', '--alpha-max', '1.4', '--max-steady-state-error', '1e-5',
      '--setpoint', 'nan'], 'setpoint must be finite'),
    (['verify', *ROW1, '--setpoint', 'nan'], 'setpoint must be finite'),
    (['cycle', *ROW1, '--setpoint', 'nan'], 'setpoint must be finite'),
])
def test_a_bad_set_point_or_range_is_one_line(capsys, tmp_path, argv, message):
    """Refused before any work: exit 2, one line on stderr naming what is wrong, no file."""
    code = cli.main([*argv, '--json', str(tmp_path / 'out.json')])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / 'out.json').exists()


def test_no_symmetry_breaking_is_continued_in_a_parameter_that_moves_the_symmetry():
    """
    A symmetry-breaking is not continued where a parameter moves the symmetry.

    Its two-parameter continuation is on the half map, which needs a loop odd-symmetric
    over both parameters: the set point with the unbalance on is refused in one line,
    before the start is looked at.
    """
    from friction_arm.analysis.two_parameter import continue_bifurcation
    from friction_arm.model.params import ModelError

    start = (np.zeros(4), 1.0, 3.8)
    with pytest.raises(ModelError, match='moves the angle of an effect the symmetry needs'):
        continue_bifurcation(UNBALANCE, 'symmetry-breaking', 'r', 'setpoint', start, -0.1, 0.1)
    assert UNBALANCE.keeps_symmetry('r') and not UNBALANCE.keeps_symmetry('setpoint')
    assert ModelSpec().keeps_symmetry('setpoint')
    assert not UNBALANCE.keeps_symmetry('gravity_angle') and UNBALANCE.keeps_symmetry('gravity')
