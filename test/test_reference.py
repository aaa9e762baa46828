"""
The loop with a reference: set points, steps, ramps and cubic pieces, in model and simulator.

Checked against what does not share the package's code: the reference's
values against the formulas of straight lines and cubic Hermite pieces
written here, the closed loop against test/independent_arm.py (scipy's DOP853
with its own reference and events), the steady state along a ramp
(analysis.tracking, a root of the loop's balance) against both simulators,
and a set point against the loop at the origin moved by it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import friction_arm as fa
from friction_arm.analysis.equilibria import equilibrium_set
from friction_arm.analysis.response import limit_cycle
from friction_arm.analysis.shooting import find_cycle
from friction_arm.analysis.tracking import sliding
from friction_arm.model.params import ArmParams, LARGE_GAINS, ModelError, ROW1_GAINS
from friction_arm.model.reference import load_rows, load_trajectory, Point, Reference
from friction_arm.sim.hybrid import simulate
from independent_arm import Arm, Ctrl, flow, splines, steps_and_ramps
import numpy as np
import pytest

STUDY = (3.1, 0.0, 3.0, 0.0)
CLI = [sys.executable, '-m', 'friction_arm.cli']


def test_steps_ramps_and_cubic_pieces_take_the_values_of_their_formulas():
    """Rows with a step, a ramp, and points with velocities (Hermite cubics), from a set point."""
    ref = Reference.from_rows([[1.0, 0.5], [2.0, 0.5], [2.0, -1.0], [4.0, 1.0]], setpoint=0.2)
    # from the set point 0.2 at 0 s to 0.5 at 1 s, held, a step to -1 at 2 s, a ramp to 1 at 4 s
    for t, y, v in ((0.0, 0.2, 0.3), (0.5, 0.35, 0.3), (1.5, 0.5, 0.0), (2.0, -1.0, 1.0),
                    (3.0, 0.0, 1.0), (5.0, 1.0, 0.0)):
        assert ref.at(t) == pytest.approx((y, v), abs=1e-15), t
    assert ref.at(1.9999999) == pytest.approx((0.5, 0.0))
    cubic = Reference.from_rows([[1.0, 1.0, 0.5], [3.0, 2.0, 0.0]])
    h, (ya, va, yb, vb) = 2.0, (1.0, 0.5, 2.0, 0.0)
    for s in (0.3, 1.0, 1.7):                  # the Hermite basis, written out
        u = s / h
        y = ((2 * u ** 3 - 3 * u ** 2 + 1) * ya + (u ** 3 - 2 * u ** 2 + u) * h * va
             + (-2 * u ** 3 + 3 * u ** 2) * yb + (u ** 3 - u ** 2) * h * vb)
        assert cubic.at(1.0 + s)[0] == pytest.approx(y, abs=1e-14)
    y, v = cubic.values(np.array([0.5, 2.0, 9.0]))
    assert y.tolist() == pytest.approx([cubic.at(t)[0] for t in (0.5, 2.0, 9.0)])
    assert v.tolist() == pytest.approx([cubic.at(t)[1] for t in (0.5, 2.0, 9.0)])


def test_a_new_trajectory_starts_from_the_reference_in_force():
    """
    As joint_trajectory_controller: no jump unless the first point is at the start itself.

    Points counted from a stamp in the past are dropped where they lie before
    the start; the first one ahead is reached from the reference in force.
    """
    ramp = Reference.from_rows([[0.0, 0.0], [4.0, 2.0]])             # 0.5 rad/s
    moved = ramp.replaced([Point(1.0, 0.0)], start=2.0)
    assert moved.at(2.0) == pytest.approx((1.0, -1.0))            # from 1 rad, no jump
    assert moved.at(1.0) == ramp.at(1.0)                         # the past kept
    assert moved.at(3.5) == (0.0, 0.0)
    step = ramp.replaced([Point(0.0, -1.0)], start=2.0)
    assert step.at(2.0) == (-1.0, 0.0)
    late = ramp.replaced([Point(0.5, 5.0), Point(2.0, 3.0)], start=2.0, stamp=1.0)
    assert late.at(2.0) == pytest.approx((1.0, 2.0)) and late.at(3.0) == (3.0, 0.0)
    recent = late.since(2.5)                     # the pieces before 2.5 s dropped
    assert recent.starts.tolist() == [2.0, 3.0] and late.since(0.0) is late
    assert all(recent.at(t) == late.at(t) for t in (2.5, 2.9, 3.0, 7.0))


@pytest.mark.parametrize('points, limits, reason', [
    ([], None, 'empty trajectory'),
    ([Point(1.0, 0.0), Point(1.0, 1.0)], None, 'must increase'),
    ([Point(1.0, 0.0), Point(0.5, 1.0)], None, 'must increase'),
    ([Point(1.0, math.nan)], None, 'position must be finite'),
    ([Point(math.inf, 1.0)], None, 'time_from_start must be finite'),
    ([Point(1.0, 1.0, math.nan)], None, 'velocity must be finite'),
    ([Point(1.0, 1.0, 0.0), Point(2.0, 1.0)], None, 'all give a velocity or none'),
    ([Point(1.0, 1.0, 0.5)], None, 'must be at rest'),
    ([Point(-1.0, 1.0)], None, '>= 0'),
    ([Point(1.0, 4.0)], (-3.0, 3.0), 'outside the position limits'),
    ([Point(0.5, 1.0)], None, 'before it starts'),
])
def test_a_bad_trajectory_is_refused_in_one_line(points, limits, reason):
    start, stamp = (10.0, 1.0) if reason == 'before it starts' else (0.0, None)
    with pytest.raises(ModelError, match=reason) as err:
        Reference.hold(0.3).replaced(points, start=start, stamp=stamp, limits=limits)
    assert '\n' not in str(err.value)


def test_a_cubic_that_overshoots_the_limits_between_points_is_refused():
    """
    Position limits hold along the pieces, not only at the points.

    From rest, (1 s, 1.9 rad, 3 rad/s) then (2 s, 2 rad, at rest) peaks at 2.3719 rad
    between the points; a ramp at 1.8 rad/s met at 1.8 rad by (0.5 s, 1.9 rad, at rest)
    swings on to 1.9653 rad first (the cubic from the reference in force keeps its
    velocity). Each is refused with limits that hold its points but not its peak, and
    taken with wider ones, reaching that peak (sampled densely here).
    """
    ramp = Reference.from_rows([[0.0, 0.0], [10.0, 18.0]])
    cases = [(Reference.hold(0.0), [Point(1.0, 1.9, 3.0), Point(2.0, 2.0, 0.0)], 0.0, 2.3719,
              2.0),
             (ramp, [Point(0.5, 1.9, 0.0)], 1.0, 1.9653, 1.95)]
    for reference, points, start, peak, limit in cases:
        with pytest.raises(ModelError, match='outside the position limits .* overshoots'):
            reference.replaced(points, start=start, limits=(-limit, limit))
        taken = reference.replaced(points, start=start, limits=(-3.0, 3.0))
        y, _ = taken.values(np.linspace(start, start + 2.0, 20001))
        assert y.max() == pytest.approx(peak, abs=1e-4)


def test_trajectory_files_yaml_and_csv(tmp_path):
    (tmp_path / 'a.yaml').write_text('trajectory:\n- [0.0, 0.0]\n- [2.0, 0.0]\n- [2.0, 1.0]\n')
    (tmp_path / 'b.csv').write_text('t,position\n0,0\n2,0\n2,1\n')
    assert load_trajectory(tmp_path / 'a.yaml') == load_trajectory(tmp_path / 'b.csv')
    assert load_rows(tmp_path / 'b.csv') == [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    for name, text, reason in (('c.csv', 't,y\n0,0\n1,x\n', 'row 2 is not numbers'),
                               ('d.yaml', '- [0, 0]\n- [1]\n', 'row 1 must be'),
                               ('e.yaml', '- [0, 0]\n- [0, 1]\n- [0, 2]\n', 'three times'),
                               ('f.yaml', '- [1, 0]\n- [0.5, 1]\n', 'before 1 s'),
                               ('g.yaml', '{rows: []}\n', 'trajectory: only')):
        (tmp_path / name).write_text(text)
        with pytest.raises(ModelError, match=reason):
            load_trajectory(tmp_path / name)


def test_a_set_point_is_the_loop_at_the_origin_moved_by_it():
    """
    Without an effect that depends on the angle: states moved by [y, 0, y, 0], cycles alike.

    Simulation and shooting run at y_d = 1 and y_d = -2.5 from the study's start about the
    set point; the integrator's tolerance (1e-9) bounds the differences (the states differ
    by the rounding of x1 - y_d, which the step control sees).
    """
    row1 = fa.ModelSpec(gains=ROW1_GAINS)
    base = simulate(row1, STUDY, 10.0)
    cycle = find_cycle(row1)
    for y in (1.0, -2.5):
        held = row1.replace(setpoint=y)
        moved = simulate(held, held.center + STUDY, 10.0)
        assert np.abs(moved.xi[-1] - held.center - base.xi[-1]).max() < 1e-7
        shot = find_cycle(held)
        assert shot.amplitude == pytest.approx(cycle.amplitude, abs=1e-8)
        assert shot.period == pytest.approx(cycle.period, rel=1e-8)
        assert shot.setpoint == y and shot.as_dict()['setpoint'] == y
        np.testing.assert_allclose(np.abs(shot.floquet_multipliers),   # measured 1.1e-7
                                   np.abs(cycle.floquet_multipliers), atol=1e-6)
        assert shot.symmetric == cycle.symmetric
    with pytest.raises(ModelError, match='setpoint must be finite'):
        row1.replace(setpoint=math.nan)


def test_an_unbalance_makes_the_hold_matter():
    """
    With gravity the loop is symmetric only hanging straight down or up at the set point.

    Row 1 with an unbalance of 0.1 N m, from the study's start about the hold: hanging at
    0 it cycles (as shooting confirms); held at 1 rad the weak position gain leaves it at
    rest more than 0.5 rad short of the hold (0.57), at a rest state of the equilibrium
    set derived there (analysis.equilibria, with the unbalance), within its bound.
    """
    heavy = fa.ModelSpec(gains=ROW1_GAINS).replace(gravity=0.1)
    assert heavy.symmetric and heavy.replace(setpoint=math.pi).symmetric
    assert not heavy.replace(setpoint=1.0).symmetric
    down = simulate(heavy, STUDY, 60.0)
    cycle = limit_cycle(down)
    assert cycle is not None
    assert find_cycle(heavy).amplitude == pytest.approx(cycle['amplitude'], rel=1e-6)
    held = heavy.replace(setpoint=1.0)
    rest = simulate(held, held.center + STUDY, 60.0)
    assert limit_cycle(rest, setpoint=1.0) is None and abs(rest.xi[-1, 1]) < 1e-5
    error = rest.xi[-1, 0] - 1.0
    assert error < -0.5                               # held off its set point ...
    eqset = equilibrium_set(held)                     # ... in the set the equilibria derive
    assert any(s.x1_lo - 1e-6 <= rest.xi[-1, 0] <= s.x1_hi + 1e-6 for s in eqset.segments)
    assert eqset.bound >= abs(error)


@pytest.mark.parametrize('rows, gains, x0', [
    ([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]], LARGE_GAINS, (0.0, 0.0, 0.0, 0.0)),     # a step
    ([[0.0, 0.0], [1.0, 0.0], [3.0, 1.0]], LARGE_GAINS, (0.0, 0.0, 0.0, 0.0)),     # a ramp
    ([[0.0, 0.3], [1.0, 0.3], [2.5, -0.6], [2.5, 0.2]], ROW1_GAINS, (0.3, 0.0, 0.2, 0.0)),
    ([[0.0, 0.0, 0.0], [1.0, 0.5, 0.8], [2.5, 1.0, 0.0]], LARGE_GAINS, (0.0, 0.0, 0.0, 0.0)),
])
def test_the_independent_simulator_follows_the_same_reference(rows, gains, x0):
    """
    The package's simulator and test/independent_arm.py agree to 1e-8 given the reference.

    Both at tight tolerances (1e-11 here, rtol 1e-11 / atol 1e-13 there) over 4 s with
    steps, ramps and cubic pieces (there in the Hermite basis, written apart); measured:
    6e-13 to 7e-11.
    """
    x_d, knots = (steps_and_ramps if len(rows[0]) == 2 else splines)(rows)
    mine = simulate(fa.ModelSpec(gains=gains), x0, 4.0, tol=1e-11,
                    reference=Reference.from_rows(rows, setpoint=rows[0][1]))
    theirs, _ = flow(Arm(), Ctrl(gains.N, gains.L, reference=x_d, knots=knots), x0, 4.0)
    assert np.abs(mine.xi[-1] - theirs).max() < 1e-8


def test_the_tracking_error_along_a_ramp_is_the_models_steady_state():
    """
    analysis.tracking.sliding against both simulators, 3 s into ramps of +-0.5 rad/s.

    With the controller's model the arm's, the error is D v / n1 (-0.011771 rad for the
    large gains at 0.5 rad/s); with a controller designed with other friction levels and
    an arm with an offset and a larger negative Coulomb level, the steady state is the
    root of the loop's balance, which the simulations reach to 1e-8 rad (measured: the
    transient decays as exp(-8.5 t), 9e-9 rad left after 2 s, 1e-10 after 3 s).
    """
    matched = fa.ModelSpec(gains=LARGE_GAINS)
    assert sliding(matched, 0.5).error == pytest.approx(0.071 * 0.5 / -3.016, rel=1e-12)
    design = ArmParams(Fc=0.38, Fs=0.46)
    skewed = fa.ModelSpec(gains=LARGE_GAINS, design=design,
                          effects=fa.Effects(torque_offset=0.02, coulomb_negative=0.03))
    rig = Arm(offset=0.02, dFc_neg=0.03)
    for v in (0.5, -0.5):
        rows = [[0.0, 0.0], [1.0, 0.0], [4.5, 3.5 * v]]
        predicted = sliding(skewed, v)
        assert abs(predicted.error - v * 0.071 / -3.016) > 1e-3        # not the matched value
        ours = simulate(skewed, (0.0, 0.0, 0.0, 0.0), 4.0, reference=Reference.from_rows(rows))
        x_d, knots = steps_and_ramps(rows)
        theirs, _ = flow(rig, Ctrl(LARGE_GAINS.N, LARGE_GAINS.L, model=Arm(Fc=0.38, Fs=0.46),
                                   reference=x_d, knots=knots), (0.0, 0.0, 0.0, 0.0), 4.0)
        y_d = x_d(4.0)[0]
        assert ours.xi[-1, 0] - y_d == pytest.approx(predicted.error, abs=1e-8)
        assert theirs[0] - y_d == pytest.approx(predicted.error, abs=1e-8)
        assert ours.xi[-1, 3] == pytest.approx(predicted.estimate, abs=1e-7)
    with pytest.raises(ModelError, match='stick band'):
        sliding(matched, 1e-6)
    with pytest.raises(ModelError, match='depend on the angle'):
        sliding(matched.replace(gravity=0.1), 0.5)


def test_the_sampled_loop_reads_the_reference_at_its_samples():
    """
    The discrete controller regulates each sample to the reference at its time.

    Its torque is n1 (xhat1 - y_d) + n2 (xhat2 - dy_d/dt) plus the compensation at every
    sample, written out here from the estimate it reports; the step at 0.1 s acts at the
    sample of 0.1 s (the torque jumps by -n1 rad), the ramp after it moves y_d by 2.5 rad/s.
    """
    from friction_arm.model import friction
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.sim.sampled import sampled_loop

    ref = Reference.from_rows([[0.0, 0.0], [0.1, 0.0], [0.1, 1.0], [0.3, 1.5]])
    spec = fa.ModelSpec(gains=LARGE_GAINS)
    run = sampled_loop(spec, ControllerSettings.of(spec, 1000.0), (0.0, 0.0), (0.0, 0.0), 0.4,
                       reference=ref)
    (n1, n2), p = LARGE_GAINS.N, spec.arm.as_array()
    y_d = np.where(run.t < 0.1 - 5e-4, 0.0, np.minimum(1.0 + 2.5 * (run.t - 0.1), 1.5))
    v_d = np.where((run.t > 0.1 - 5e-4) & (run.t < 0.3 - 5e-4), 2.5, 0.0)
    ubar = n1 * (run.estimate[:, 0] - y_d) + n2 * (run.estimate[:, 1] - v_d)
    fhat = [friction.switch_friction(e, u, p, 0) for e, u in zip(run.estimate[:, 1], ubar)]
    np.testing.assert_allclose(run.torque, ubar + fhat, rtol=0, atol=1e-12)
    k = int(np.argmax(run.t > 0.1 - 5e-4))
    assert run.t[k] == pytest.approx(0.1) and run.torque[k] - run.torque[k - 1] > 2.0
    held = sampled_loop(spec.replace(setpoint=0.7), ControllerSettings.of(spec, 1000.0),
                        (0.0, 0.0), (0.0, 0.0), 0.1)
    ubar = n1 * (held.estimate[:, 0] - 0.7) + n2 * held.estimate[:, 1]
    fhat = [friction.switch_friction(e, u, p, 0) for e, u in zip(held.estimate[:, 1], ubar)]
    np.testing.assert_allclose(held.torque, ubar + fhat, rtol=0, atol=1e-12)


def test_simulate_follows_a_trajectory_file_and_measures_about_the_hold(tmp_path):
    """
    ``simulate --trajectory``: row 1 stepped to 1 rad at once cycles about it, as held there.

    The JSON holds the set point the measurement is about and the reference's pieces; a
    reference that still moves in the measured half measures nothing; a bad file or set
    point is refused in one line, nothing written.
    """
    row1 = ['--x0', '4.1', '0', '--xhat0', '4', '0', '--controller-poles', '-2.519', '1.911',
            '--observer-poles', '-2.519', '1.198', '--t-end', '40']
    (tmp_path / 'step.csv').write_text('t,position\n0,1\n')
    (tmp_path / 'ramp.yaml').write_text('- [0, 0]\n- [40, 1]\n')
    summaries = []
    for extra in (['--trajectory', str(tmp_path / 'step.csv')], ['--setpoint', '1'],
                  ['--trajectory', str(tmp_path / 'ramp.yaml')]):
        out = tmp_path / f'{len(summaries)}.json'
        done = subprocess.run(CLI + ['simulate', '--json', str(out)] + row1 + extra,
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        summaries.append(json.loads(out.read_text()))
    stepped, held, moving = summaries
    assert stepped['setpoint'] == held['setpoint'] == 1.0
    assert stepped['limit_cycle']['amplitude'] == pytest.approx(0.2082, abs=5e-4)
    assert stepped['limit_cycle']['period'] == pytest.approx(2.2292, rel=2e-3)
    assert stepped['limit_cycle']['amplitude'] == pytest.approx(
        held['limit_cycle']['amplitude'], abs=1e-9)
    assert stepped['reference']['coefficients'][-1] == [1.0, 0.0, 0.0, 0.0]
    assert held['reference'] is None and held['model']['setpoint'] == 1.0
    assert moving['setpoint'] is None and moving['limit_cycle'] is None
    (tmp_path / 'bad.csv').write_text('t,position\n0,0\n1,nan\n')
    for extra in (['--trajectory', str(tmp_path / 'bad.csv')], ['--setpoint', 'nan'],
                  ['--trajectory', str(tmp_path / 'none.csv')]):
        bad = tmp_path / 'bad.json'
        done = subprocess.run(CLI + ['simulate', '--json', str(bad)] + row1 + extra,
                              capture_output=True, text=True)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert not bad.exists()
