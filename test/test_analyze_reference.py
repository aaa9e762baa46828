"""
analyze-bag on bags whose controller followed a reference: each hold and each ramp measured.

The bags are written from the in-process sampled loop (the nodes' twin, as in
test_gap) with the reference in every command. A hold's cycle is measured
about its set point and checked against the shooting method at that set point
(which simulates nothing of the bag); a ramp's tracking error against the
loop's steady state along it (analysis.tracking.sliding, a root of the loop's
torque balance); a bag without the reference (the layout before) is analysed
as it always was, one hold at 0 per segment.
"""

from __future__ import annotations

import json

from friction_arm.analysis.bag_analysis import analyze, part_kind, reference_parts
from friction_arm.analysis.shooting import find_cycle
from friction_arm.analysis.tracking import sliding
from friction_arm.bags import write_experiment, write_sampled_run
from friction_arm.model.controller import ControllerSettings
from friction_arm.model.params import ArmParams, ENCODER_RESOLUTION, LARGE_GAINS
from friction_arm.model.reference import Point, Reference
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.sampled import sampled_loop
import numpy as np
import pytest

# the study's large gains: a stable cycle (peak 0.0297 rad, period 0.610 s) beside the rest,
# and a loop that settles within 0.5 s (poles -10 +- 4i, -12 +- 4i) along a ramp
SETTINGS = ControllerSettings(gains=LARGE_GAINS)
ROWS = [[6.0, 1.0], [8.0, 2.0], [14.0, 2.0]]      # hold 1 rad, ramp 0.5 rad/s for 2 s, hold 2
DURATION = 14.0
CYCLE_TOL = 0.02      # relative: the sampled, quantised loop against shooting's exact cycle
#                       (measured 0.24 % in the peak, 0.01 % in the period)
TRACKING_TOL = 0.01   # relative: the measured tracking error against the steady state of the
#                       continuous loop (measured 0.43 %: the zero-order hold lags the arm by
#                       about half a sample, v dt / 2 = 5e-5 rad, and the encoder's floor by
#                       half a count, 1.9e-5 rad, of -0.0118 rad)


def _bag(tmp_path):
    """Write ROWS followed from the cycle about 1 rad (shooting's state moved there)."""
    spec = SETTINGS.spec
    start = find_cycle(spec).state + np.array([1.0, 0.0, 1.0, 0.0])
    run = sampled_loop(spec, SETTINGS, start[:2], start[2:], DURATION,
                       reference=Reference.from_rows(ROWS, setpoint=1.0))
    return write_sampled_run(tmp_path / 'bag', run, SETTINGS)


def test_holds_and_a_ramp_are_measured_against_shooting_and_the_steady_sliding(tmp_path,
                                                                               capsys):
    """
    Hold at 1 rad, a ramp of 0.5 rad/s for 2 s, hold at 2 rad: three parts of one segment.

    At the first hold (the run starts on the cycle there) the cycle about its
    set point within CYCLE_TOL of the one the shooting method finds at that set
    point (the same as at the origin: the loop held at y_d is the origin's
    moved, docs/model.md); along the ramp the arm slides at 0.5 rad/s, its
    tracking error over the ramp's last half within TRACKING_TOL of
    analysis.tracking.sliding's (D v / n1 = -0.01177 rad); at the second hold it
    comes to rest within a count of 2 rad. The command's table, JSON (the set
    point each measurement is about) and plot.
    """
    from friction_arm.cli import main

    out = tmp_path / 'report.json'
    assert main(['analyze-bag', str(_bag(tmp_path)), '--json', str(out), '--plot',
                 str(tmp_path / 'bag.png')]) == 0
    segment, = json.loads(out.read_text())['segments']
    assert [p['kind'] for p in segment['parts']] == ['hold', 'ramp', 'hold']
    assert segment['measured'] is None and segment['setpoint'] is None   # its parts hold them
    first, ramp, second = segment['parts']
    assert (first['t_end'], ramp['t_start'], ramp['t_end'], second['t_start']) == pytest.approx(
        (6.0, 6.0, 8.0, 8.0), abs=2e-4)
    at_origin = find_cycle(SETTINGS.spec)
    assert first['setpoint'] == 1.0 and first['predicted']['setpoint'] == 1.0
    assert first['predicted']['amplitude'] == pytest.approx(at_origin.amplitude, rel=1e-6)
    assert first['measured']['amplitude'] == pytest.approx(first['predicted']['amplitude'],
                                                           rel=CYCLE_TOL)
    assert first['measured']['period'] == pytest.approx(first['predicted']['period'],
                                                        rel=CYCLE_TOL)
    assert first['relative_error']['amplitude'] < CYCLE_TOL
    assert second['setpoint'] == 2.0 and second['measured'] is None
    assert second['steady_state_error'] <= 1.01 * ENCODER_RESOLUTION
    steady = sliding(SETTINGS.spec, 0.5)
    assert ramp['velocity'] == 0.5 and ramp['predicted']['error'] == pytest.approx(steady.error)
    assert ramp['tracking']['error'] == pytest.approx(steady.error, rel=TRACKING_TOL)
    assert ramp['tracking']['velocity'] == pytest.approx(0.5, rel=0.05)
    assert ramp['tracking']['since'] == pytest.approx(7.0)
    printed = capsys.readouterr().out
    assert '0.1   6.000-8.000' in printed and 'ramp +0.5/s' in printed and 'hold 2' in printed
    assert 'sliding predicts -0.011771 rad' in printed
    assert (tmp_path / 'bag.png').stat().st_size > 10_000


def test_a_bag_without_the_reference_is_one_hold_at_the_origin(tmp_path):
    """
    The same samples with commands of the layout before and with [0, 0]: the same analysis.

    Row 1 on its cycle: one hold at 0 per segment, its measurements at
    the segment as they always were (and in its one part: the cycle of row 1,
    0.2082 rad), the old bag noted. (Shooting, the same at 0 as ever, is left out.)
    """
    settings = ControllerSettings()
    start = find_cycle(settings.spec).state                    # on the cycle from the start
    run = sampled_loop(settings.spec, settings, start[:2], start[2:], 10.0)
    new = analyze(write_sampled_run(tmp_path / 'new', run, settings), predict=False).as_dict()
    old = analyze(write_experiment(tmp_path / 'old', run.t, run.y, torque=run.torque,
                                   configs=[(0.0, settings.as_config())]),
                  predict=False).as_dict()
    assert new['reference_note'] is None and 'read as the origin' in old['reference_note']
    segment, = old['segments']
    assert segment == new['segments'][0]
    part, = segment['parts']
    assert part['kind'] == 'hold' and part['setpoint'] == segment['setpoint'] == 0.0
    assert segment['measured'] == part['measured'] and segment['measured'] is not None
    assert segment['measured']['amplitude'] == pytest.approx(0.2082, rel=0.02)
    assert segment['steady_state_error'] is None and segment['tail'] == part['tail'] == 0.5


def test_the_parts_are_where_the_reference_changes_shape():
    """
    A hold, a step, a ramp, a spline (a trajectory with velocities) and a hold: five parts.

    Cut at the samples where the reference steps or its velocity changes: a
    part starts at its first sample of its shape (the ramp's end, 1.5 rad at
    2 s, is the hold's first; the spline leaves 1.5 rad at rest at 3 s, so its
    first moving sample is 3.001 s). The spline's samples, whose velocity
    changes at every one, are one moving part.
    """
    reference = Reference.from_rows([[1.0, 0.5], [1.0, 1.0], [2.0, 1.5]], setpoint=0.5)
    reference = reference.replaced([Point(1.0, 0.5, 0.0)], start=3.0)   # a spline to 0.5 rad
    t = np.arange(0.0, 5.0, 1e-3)
    y_d, v_d = reference.values(t)
    bounds = reference_parts(t, np.column_stack([y_d, v_d]))
    kinds = [part_kind(np.column_stack([y_d, v_d])[a:b]) for a, b in bounds]
    assert kinds == ['hold', 'ramp', 'hold', 'moving', 'hold']
    assert [t[a] for a, _ in bounds] == pytest.approx([0.0, 1.0, 2.0, 3.001, 4.0], abs=1e-9)
    assert bounds[-1][1] == t.size


def test_a_ramp_with_a_command_lost_stays_one_ramp():
    """
    A ramp whose command at one sample was lost is one ramp still.

    Such a sample (a realtime bag loses some) takes the last command's reference moved on
    by its velocity: a 0.5 rad/s ramp without the command at 1 s is one part.
    """
    from friction_arm.bags.reader import Recording

    t = np.arange(10000) / 5000.0
    commanded = np.delete(t, 5000)
    seg = Recording(t=t, x1=np.zeros(t.size), effort=np.zeros(t.size), torque_t=commanded,
                    torque=np.zeros(commanded.size), arrival=commanded,
                    estimate_t=np.zeros(0), estimate=np.zeros((0, 2)),
                    reference=np.column_stack([0.5 * commanded, np.full(9999, 0.5)]))
    reference = seg.sample_reference()
    assert reference[:, 0] == pytest.approx(0.5 * t, abs=1e-12)
    assert reference_parts(t, reference) == [(0, t.size)]


def test_no_relative_error_against_a_model_that_predicts_no_lag():
    """A controller model without viscous friction (D = 0) predicts no lag: None, no division."""
    from friction_arm.analysis.bag_analysis import MeasuredTracking

    lossless = sliding(ModelSpec(arm=ArmParams(D=0.0), gains=LARGE_GAINS), 0.5)
    assert lossless.error == 0.0
    measured = MeasuredTracking(error=1e-4, error_spread=0.0, velocity=0.5, since=0.0)
    assert measured.relative_error(lossless) == {'error': None}
