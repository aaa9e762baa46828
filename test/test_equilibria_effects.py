"""
The equilibrium set at a held set point and with the effects of the flow (issue 31).

The second method is test/independent_arm.py, a loop written apart from the
package (its own friction law, stick band, effect torques and controller
regulating to its own reference): a point of a segment must be a rest state
of that loop, the arm in its stick mode, and a point just past an end must
not be. The package's own simulator checks where the loop comes to rest.
"""

import json
import math

from friction_arm import cli
from friction_arm.analysis.equilibria import equilibrium_set
from friction_arm.model import loop, ModelError
from friction_arm.model.friction import STICK
from friction_arm.model.params import Gains
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
from independent_arm import Arm, Ctrl, Loop
import numpy as np
import pytest

ROW1 = Gains((-0.26, -0.06), (2.3077, 1.4793))
LARGE = Gains((-3.016, -0.449), (21.2677, 101.8901))
GAINS = {'row1': ROW1, 'large': LARGE}
EPS = np.finfo(float).eps
COG_K, RIPPLE_K = 2 * math.pi / 0.5, 2 * math.pi / 0.7       # [1/rad]

# each effect twice: in the independent arm's own terms (Arm) and in the package's (Effects).
# The independent unbalance is -gravity sin(x1 - heavy), its cogging a cos(k (x1 - peak)) and
# its binding 1 + b cos(k (x1 - peak)): the package's sines at phase pi/2 - k peak.
EFFECTS = {
    'unbalance 0.2': ({'gravity': 0.2}, {'gravity': 0.2}),
    'unbalance 0.6': ({'gravity': 0.6}, {'gravity': 0.6}),        # more than Fs = 0.5005
    'tilted unbalance and offset': ({'gravity': 0.2, 'heavy': 0.4, 'offset': 0.05},
                                    {'gravity': 0.2, 'gravity_angle': -0.4,
                                     'torque_offset': 0.05}),
    'cogging': ({'cog': (0.08, COG_K, 0.1)},
                {'cogging_amplitude': 0.08, 'cogging_period': 0.5,
                 'cogging_phase': math.pi / 2 - COG_K * 0.1}),
    'ripple, asymmetric statics, unbalance': (
        {'bind': (0.2, RIPPLE_K, 0.3), 'dFs_neg': 0.05, 'dFc_neg': 0.03, 'gravity': 0.3},
        {'friction_ripple': 0.2, 'friction_ripple_period': 0.7,
         'friction_ripple_phase': math.pi / 2 - RIPPLE_K * 0.3, 'static_negative': 0.05,
         'coulomb_negative': 0.03, 'gravity': 0.3}),
    'offset': ({'offset': 0.05}, {'torque_offset': 0.05}),
}
ANGLE_FREE = ('offset',)        # held at other set points: the exact translation
CASES = [(name, y_d) for name in EFFECTS
         for y_d in ((1.0, -2.5) if name in ANGLE_FREE else (0.0, math.pi / 2, math.pi))]


def _spec(gains, name, y_d) -> ModelSpec:
    return ModelSpec(gains=gains).replace(setpoint=y_d, **EFFECTS[name][1])


def _independent(gains, name, y_d) -> Loop:
    """Return the independent loop with the effects ``name``, holding the set point y_d."""
    return Loop(Arm(**EFFECTS[name][0]), Ctrl(gains.N, gains.L, reference=lambda t: (y_d, 0.0)))


def _rounding(z, y_d, gains) -> float:
    """
    Return the rounding error allowed in the independent loop's derivatives at rest state z.

    16 eps times the sum of the magnitudes of the terms they add up (the
    observer's rows; the arm's is 0 exactly in stick): they cancel at rest.
    """
    (n1, n2), (l1, l2), arm = gains.N, gains.L, Arm()
    angles = abs(z[0]) + abs(z[2])
    terms = (abs(z[3]) + l1 * angles + l2 * angles
             + (abs(n1) * (abs(z[2]) + abs(y_d)) + (abs(n2) + arm.D) * abs(z[3])) / arm.J)
    return 16 * EPS * terms


@pytest.mark.parametrize('gains', GAINS.values(), ids=GAINS)
@pytest.mark.parametrize('name, y_d', CASES)
def test_every_segment_is_rest_of_the_independent_loop_and_breaks_away_past_its_ends(
        gains, name, y_d):
    """
    Inside a segment the independent loop's arm sticks and all four derivatives vanish.

    Seven points inside each segment, to the rounding of the terms the
    derivatives add up (:func:`_rounding`; they measured at most 2.3 % of it);
    just past each end (1e-7 of it, or of eta at an end in the band) its arm
    is in break-away, accelerating.
    """
    eqset = equilibrium_set(_spec(gains, name, y_d))
    other = _independent(gains, name, y_d)
    assert eqset.segments and eqset.line.state(0.0)[[0, 2]] == pytest.approx([y_d, y_d])
    for seg in eqset.segments:
        for xhat2 in np.linspace(seg.xhat2_lo, seg.xhat2_hi, 9)[1:-1]:
            z = eqset.line.state(xhat2)
            arm_mode, comp_mode = other.classify(z)
            assert arm_mode == 's', (seg, xhat2)
            assert np.abs(other.rhs(0.0, z, arm_mode, comp_mode, 0.0)).max() <= _rounding(
                z, y_d, gains)
        for end, outward in ((seg.xhat2_lo, -1.0), (seg.xhat2_hi, 1.0)):
            z = eqset.line.state(end + outward * 1e-7 * max(abs(end), Arm().eta))
            arm_mode, comp_mode = other.classify(z)
            assert arm_mode in ('B', 'b'), (seg, end)
            assert abs(other.rhs(0.0, z, arm_mode, comp_mode, 0.0)[1]) > 0


ANGLE_FREE_EFFECTS = {'none': {}, 'offset': {'torque_offset': 0.05},
                      'offset above Fs': {'torque_offset': 0.6},
                      'asymmetric friction': {'static_negative': 0.05, 'coulomb_negative': 0.03,
                                              'stribeck_exponent': 1.5}}


@pytest.mark.parametrize('gains', GAINS.values(), ids=GAINS)
@pytest.mark.parametrize('effects', ANGLE_FREE_EFFECTS.values(), ids=ANGLE_FREE_EFFECTS)
@pytest.mark.parametrize('y_d', [1.0, -2.5])
def test_without_angle_effects_the_set_moves_with_the_set_point(gains, effects, y_d):
    """The same segments in xhat2, x1 moved by y_d (1e-12: rounding of y_d + x1), same bound."""
    spec = ModelSpec(gains=gains).replace(**effects)
    assert not spec.effects.depends_on_angle()
    at_0, at_y = equilibrium_set(spec), equilibrium_set(spec.replace(setpoint=y_d))
    assert at_y.setpoint == y_d and len(at_y.segments) == len(at_0.segments) >= 1
    for seg, moved in zip(at_0.segments, at_y.segments):
        assert (moved.xhat2_lo, moved.xhat2_hi) == pytest.approx(
            (seg.xhat2_lo, seg.xhat2_hi), rel=1e-12, abs=1e-15)
        assert (moved.x1_lo, moved.x1_hi) == pytest.approx(
            (seg.x1_lo + y_d, seg.x1_hi + y_d), rel=0, abs=1e-12)
        assert (moved.ends, moved.stability, moved.around_origin) == (
            seg.ends, seg.stability, seg.around_origin)
    assert at_y.bound == pytest.approx(at_0.bound, rel=1e-12)
    xhat2 = 0.5 * (at_y.origin.xhat2_lo + at_y.origin.xhat2_hi)
    assert at_y.line.state(xhat2) == pytest.approx(
        at_0.line.state(xhat2) + [y_d, 0.0, y_d, 0.0], rel=0, abs=1e-12)


@pytest.mark.parametrize('gains', GAINS.values(), ids=GAINS)
def test_an_unbalance_above_the_static_friction_holds_the_arm_off_a_level_set_point(gains):
    """
    At y_d = pi/2 a 0.6 N m unbalance pulls with more than Fs: no rest at y_d.

    The independent arm breaks away at x1 = xhat1 = y_d, xhat2 = 0; the
    segment at the set point is the nearest stable one and bounds the error
    with more than 0.1 rad (a regression of the values docs/model.md quotes:
    0.7131 rad for the large gains, 1.4885 for row 1; its ends are checked on
    the independent loop by the tests above). Hanging straight (y_d = 0 or pi)
    the arm rests at y_d, and its set is mirrored about it (the loop is
    odd-symmetric there).
    """
    level = equilibrium_set(_spec(gains, 'unbalance 0.6', math.pi / 2))
    assert not level.rests_at_setpoint
    assert level.origin.stability == 'stable' and level.bound > 0.1
    assert level.bound == pytest.approx(0.7131 if gains is LARGE else 1.4885, abs=1e-4)
    assert min(abs(level.origin.xhat2_lo), abs(level.origin.xhat2_hi)) <= Arm().eta * (1 + 1e-9)
    other = _independent(gains, 'unbalance 0.6', math.pi / 2)
    z = level.line.state(0.0)
    assert other.classify(z)[0] == 'b'
    for y_d in (0.0, math.pi):
        spec = _spec(gains, 'unbalance 0.6', y_d)
        straight = equilibrium_set(spec)
        assert spec.symmetric and straight.rests_at_setpoint
        lows = [s.xhat2_lo for s in straight.segments]
        assert lows == pytest.approx([-s.xhat2_hi for s in reversed(straight.segments)],
                                     rel=1e-9, abs=1e-15)


REST_AFTER = 5.0                # s without a switch at the end of the run: the loop is at rest
STARTS = [(0.3, 0, 0.3, 0), (-0.5, 0, -0.3, 0), (0.05, 0, 0, 0), (1.0, 0, 0.5, 0)]


@pytest.mark.parametrize('gains', GAINS.values(), ids=GAINS)
@pytest.mark.parametrize('name, y_d', [
    ('unbalance 0.2', math.pi / 2), ('unbalance 0.6', math.pi / 2), ('cogging', math.pi / 2),
    ('ripple, asymmetric statics, unbalance', math.pi / 2)])
def test_where_the_loop_comes_to_rest_lies_in_the_set(gains, name, y_d):
    """
    Simulations about y_d that come to rest end on a segment.

    At rest (no switch for the last REST_AFTER s, the arm stuck) x1 is
    frozen and the observer settles at the rest point of that angle,
    xhat2 = (x1 - y_d) / x1_slope: it must lie in a segment (to 1e-9
    relative, the simulator's tolerance), and the state be that rest state
    (to 1e-6: the stuck observer's transient after REST_AFTER s, measured
    at most 2.2e-9). Where the arm is held off its set point, within the bound.
    """
    spec = _spec(gains, name, y_d)
    eqset = equilibrium_set(spec)
    rested = 0
    for start in STARTS:
        run = simulate(spec, spec.center + start, 20.0)
        z = run.final_state
        if run.mode // loop.N_BRANCHES != STICK or (len(run.events)
                                                    and run.events.t[-1] > 20.0 - REST_AFTER):
            continue
        rested += 1
        xhat2 = (z[0] - y_d) / eqset.line.x1_slope
        slack = 1e-9 * max(abs(xhat2), Arm().eta)
        assert any(s.xhat2_lo - slack <= xhat2 <= s.xhat2_hi + slack for s in eqset.segments)
        assert z == pytest.approx(eqset.line.state(xhat2), rel=0, abs=1e-6)
        if not eqset.rests_at_setpoint:
            assert abs(z[0] - y_d) <= eqset.bound * (1 + 1e-9)
    assert rested >= 2


@pytest.mark.parametrize('spec, message', [
    (ModelSpec(gains=LARGE).replace(torque_delay=1), 'torque_delay act on the sampled loop'),
    (ModelSpec(gains=LARGE).replace(bristle_stiffness=50.0),
     'bristle_stiffness act on the sampled loop'),
    (ModelSpec(gains=LARGE, compensation='none'), 'switch-law compensation')],
    ids=['delay', 'LuGre', 'no compensation'])
def test_what_the_derivation_does_not_cover_is_refused_in_one_line(spec, message):
    with pytest.raises(ModelError, match=message) as refused:
        equilibrium_set(spec)
    assert '\n' not in str(refused.value)


@pytest.fixture
def run(capsys):
    def call(*argv):
        code = cli.main([str(a) for a in argv])
        captured = capsys.readouterr()
        return code, captured.out, captured.err
    return call


def test_the_command_reports_the_set_point_and_the_bound_about_it(run, tmp_path):
    """--setpoint 1: the JSON's set point, x1 moved by 1, the bound of the origin's set."""
    gains = ['--gains', *LARGE.N, *LARGE.L]
    code, out, err = run('equilibria', *gains, '--setpoint', 1, '--json', tmp_path / 'at1.json')
    assert code == 0, err
    assert 'set point y_d = 1 rad' in out and 'steady-state bound: |x1 - y_d| <=' in out
    doc = json.loads((tmp_path / 'at1.json').read_text())
    at_0 = equilibrium_set(ModelSpec(gains=LARGE))
    assert doc['setpoint'] == 1.0 and doc['rests_at_setpoint'] is True
    assert doc['steady_state_bound'] == pytest.approx(at_0.bound, rel=1e-12)
    assert np.array([s['x1'] for s in doc['segments']]) == pytest.approx(
        np.array([[s.x1_lo, s.x1_hi] for s in at_0.segments]) + 1.0, rel=0, abs=1e-12)
    code, out, err = run('equilibria', *gains, '--setpoint', 'nan')
    assert code != 0 and out == ''
    assert err.count('\n') == 1 and 'setpoint must be finite' in err
