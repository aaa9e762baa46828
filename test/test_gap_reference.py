"""
The model-gap workflow on bags whose controller followed a reference: holds, steps and ramps.

A trajectory bag (TRAJECTORY: a hold at 0, a step to 1 rad, a ramp of 0.5 rad/s
for 2 s to 2 rad, a hold there, a step to -1 rad) is written, as test_gap's
bags are, from the in-process sampled loop (the plant and controller nodes'
twin sample for sample) with the reference in every command. Its runs must
carry that reference, the closed-loop metrics must be measured about it and
simulated under it (the model that made the bag has no gap in any of them),
and a hidden effect must be named with the values the same effect gets on a
regulation bag (test_gap's: 1.5 s from the study's start at the origin).
Once, the bag comes from test/independent_arm.py instead, whose controller
follows a reference of its own making (steps_and_ramps). The separating
experiment's holds and ramps are experiment configs whose reference is the one
predicted.
"""

from __future__ import annotations

from friction_arm.bags import write_experiment, write_sampled_run
from friction_arm.gap import horizons as hz, metrics
from friction_arm.gap.runs import runs_from_bag
from friction_arm.model.controller import ControllerSettings
from friction_arm.model.effects import Effects
from friction_arm.model.gains import gains_from_poles
from friction_arm.model.params import ENCODER_RESOLUTION
from friction_arm.model.reference import Reference
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.sampled import sampled_loop
import numpy as np
import pytest

POLES = ((-5.0, 8.660254), (-6.0, 10.392305))          # r = 10, alpha = 1.2: test_gap's
SETTINGS = ControllerSettings(gains=gains_from_poles(*POLES))
TRAJECTORY = [[0.4, 0.0], [0.4, 1.0], [1.0, 1.0], [3.0, 2.0], [3.5, 2.0], [3.5, -1.0],
              [4.0, -1.0]]                               # rows [t s, y_d rad]
DURATION = 4.0
REGULATION = ((3.1, 0.0), (3.0, 0.0), 1.5)             # test_gap's bags: start, estimate, s
CASES = {'torque_offset': {'torque_offset': 0.04},
         'gravity': {'gravity': 0.2, 'gravity_angle': 0.7}}
PARAMETER_TOL = 0.2       # relative, against the truth (test_gap's)
ANGLE_TOL = 0.1           # rad
# the fits on both bags come within 0.5 % of the truth (measured: 0.04008 and 0.03994 N m;
# 0.19995 and 0.19944 N m at 0.6998 and 0.7013 rad): 2 % between them is that twice over
ALIKE = 0.02
COUNTS = 5                # encoder counts the augmented model's peaks may miss the data's by


def trajectory_bag(folder, effects: dict, name: str = 'trajectory'):
    """Write the bag of TRAJECTORY followed from rest at 0 by an arm with ``effects``."""
    run = sampled_loop(ModelSpec(effects=Effects(**effects)), SETTINGS, (0.0, 0.0), (0.0, 0.0),
                       DURATION, reference=Reference.from_rows(TRAJECTORY))
    return write_sampled_run(folder / name, run, SETTINGS), run


def regulation_bag(folder, effects: dict):
    """Write test_gap's bag: 1.5 s from the study's start, regulated to the origin."""
    x0, xhat0, duration = REGULATION
    run = sampled_loop(ModelSpec(effects=Effects(**effects)), SETTINGS, x0, xhat0, duration)
    return write_sampled_run(folder / 'regulation', run, SETTINGS)


@pytest.fixture(scope='module')
def sweep():
    from friction_arm.parallel import Sweep

    with Sweep(workers=2) as s:
        yield s


def _explain(bag, sweep):
    from friction_arm.gap.selection import explain

    return explain(runs_from_bag(bag), sweep=sweep)


def test_a_run_carries_the_reference_its_commands_regulated_to(tmp_path):
    """
    The run's reference is the sampled loop's, sample for sample; a bag without one: the origin.

    Run.followed() gives it back at the sampled loop's own sample times (a step
    lands on its sample); the same samples written in the layout before (no
    reference in the commands) read as the origin, which the reader notes.
    """
    from friction_arm.bags import read_bag

    bag, sim = trajectory_bag(tmp_path, {})
    run, = runs_from_bag(bag)
    np.testing.assert_array_equal(run.reference, sim.reference)
    assert np.ptp(run.reference[:, 0]) == 3.0 and set(run.reference[:, 1]) == {0.0, 0.5}
    y_d, v_d = run.followed().values(sim.t)
    np.testing.assert_array_equal(np.column_stack([y_d, v_d]), sim.reference)
    old = write_experiment(tmp_path / 'old', sim.t, sim.y, torque=sim.torque,
                           configs=[(0.0, SETTINGS.as_config())], estimate=sim.estimate)
    old_run, = runs_from_bag(old)
    assert not old_run.reference.any() and old_run.reference.shape == (sim.t.size, 2)
    assert 'read as the origin' in read_bag(old).reference_note


def test_the_model_that_made_a_trajectory_bag_has_no_closed_loop_gap(tmp_path):
    """
    The closed-loop metrics of the true model on its own bag of steps and ramps are all 0.

    The model's loop is simulated under the recorded reference from the run's
    start: with the data's white noise (none: a ramp's staircase of 2.6 counts a
    sample is not read as noise) it is the bag sample for sample, so every
    metric of the gap is 0; the nominal model, which misses the offset, is off
    in them. A second method: the bag itself.
    """
    true = ModelSpec(effects=Effects(torque_offset=0.04))
    bag, _ = trajectory_bag(tmp_path, {'torque_offset': 0.04})
    runs = runs_from_bag(bag)
    run, = runs
    assert hz.encoder(run.y) == (pytest.approx(ENCODER_RESOLUTION, rel=1e-9), 0.0)
    sim = metrics.simulate_run(true, run)
    np.testing.assert_array_equal(sim.y, run.y)
    np.testing.assert_array_equal(sim.torque, run.commands)
    J = true.arm.J
    data = metrics.data_features(runs, J)
    assert metrics.compare(data, metrics.model_features(true, runs, J)) == dict.fromkeys(
        metrics.METRICS[1:], 0.0)
    nominal = metrics.compare(data, metrics.model_features(ModelSpec(), runs, J))
    assert nominal['peak_positive'] > 10 * ENCODER_RESOLUTION
    assert nominal['friction_map'] > 0.01


def test_closed_loop_features_are_measured_about_the_set_point(tmp_path):
    """
    The nominal loop from the study's start at the origin and about a hold at ~1 rad: alike.

    With no effect of the angle, the loop held at y_d is the loop at the origin
    moved by y_d (docs/model.md). Two bags, simulated apart: from x = (3.1, 0)
    regulated to 0, and from (s + 3.1, 0) held at s, a whole number of encoder
    counts (26 042, 1.00001 rad), so that the encoders' staircases line up. Their
    features, about their set points, agree to a count (an angle on a count's
    edge may round either way) and a sample in time.
    """
    s = 26042 * ENCODER_RESOLUTION
    features = []
    for name, setpoint in (('origin', 0.0), ('held', s)):
        run = sampled_loop(ModelSpec(), SETTINGS, (setpoint + 3.1, 0.0), (setpoint + 3.0, 0.0),
                           1.5, reference=Reference.hold(setpoint))
        runs = runs_from_bag(write_sampled_run(tmp_path / name, run, SETTINGS))
        assert runs[0].reference[0, 0] == setpoint
        features.append(metrics.data_features(runs, ModelSpec().arm.J)[0])
    origin, held = features
    assert origin['peak_positive'] > 100 * ENCODER_RESOLUTION        # it swings about 0
    for name in ('peak_positive', 'peak_negative', 'steady_state_error'):
        assert held[name] == pytest.approx(origin[name], abs=1.01 * ENCODER_RESOLUTION), name
    for name in ('period', 'stick_duration'):
        assert held[name] == pytest.approx(origin[name], abs=2.01 / SETTINGS.sample_rate), name
    both = np.isfinite(origin['friction_map'])
    assert both.sum() >= 8
    np.testing.assert_allclose(held['friction_map'][both], origin['friction_map'][both],
                               atol=1e-3)


@pytest.mark.parametrize('case', list(CASES))
def test_a_hidden_effect_on_steps_and_ramps_is_named_as_on_a_regulation_bag(
        case, tmp_path, sweep):
    """
    explain-gap on TRAJECTORY and on test_gap's regulation bag, the same hidden effect in both.

    Both name it, with parameters within 20 % of the truth (the angle within 0.1
    rad) and within ALIKE of each other, on the same noise floor (the model's
    encoder: the ramp's staircase is no noise), and the short-horizon error
    shrinks five times. The augmented model's closed loop, run under the
    recorded reference, peaks about it within COUNTS encoder counts of the
    data (a loop regulated to the origin instead would miss the steps by rad).
    """
    effects = CASES[case]
    trajectory = _explain(trajectory_bag(tmp_path, effects)[0], sweep)
    regulation = _explain(regulation_bag(tmp_path, effects), sweep)
    for result in (trajectory, regulation):
        assert result.verdict == 'effect-found', result.reason
        assert result.missing_effect == case
        for name, value in effects.items():
            got = result.effect_parameters[name]
            if name.endswith('_angle'):
                assert abs(got - value) < ANGLE_TOL, name
            else:
                assert got == pytest.approx(value, rel=PARAMETER_TOL), name
        before, after = result.gap_before[metrics.MAIN], result.gap_after[metrics.MAIN]
        assert before >= 5 * after and after <= result.limit
    for name, value in regulation.effect_parameters.items():
        assert trajectory.effect_parameters[name] == pytest.approx(value, rel=ALIKE), name
    assert trajectory.floor == pytest.approx(regulation.floor, rel=1e-9)
    for name in ('peak_positive', 'peak_negative'):
        assert trajectory.gap_after[name] <= COUNTS * ENCODER_RESOLUTION, name


def test_an_independent_rig_following_steps_and_ramps_is_explained(tmp_path, sweep):
    """
    A bag of test/independent_arm.py, its controller following TRAJECTORY: gravity named.

    The other simulator (its own integrator, a continuous controller regulating
    to its own steps_and_ramps reference, noise 1.5e-5 rad) with an unbalance
    of 0.2 N m hanging at -0.7 rad (the package's gravity_angle is minus it);
    the bag's commands carry the reference at each sample. Named, 20 % and
    0.1 rad, the error shrinking five times, as on test_gap_rigs' regulation
    runs.
    """
    from independent_arm import Arm, Ctrl, run, steps_and_ramps

    x_d, knots = steps_and_ramps([[0.0, 0.0], *TRAJECTORY])
    gains = SETTINGS.gains
    r = run(Arm(gravity=0.2, heavy=-0.7), Ctrl(gains.N, gains.L, reference=x_d, knots=knots),
            (0.0, 0.0), (0.0, 0.0), DURATION, noise_std=1.5e-5, seed=7)
    reference = np.array([x_d(t) for t in r['t']])
    assert np.ptp(reference[:, 0]) == 3.0 and np.any(reference[:, 1] == 0.5)
    bag = write_experiment(tmp_path / 'rig', r['t'], r['y'], torque=r['u'],
                           configs=[(0.0, SETTINGS.as_config())], effort=r['w'],
                           estimate=r['xhat'], reference=reference)
    result = _explain(bag, sweep)
    assert result.verdict == 'effect-found', result.reason
    assert result.missing_effect == 'gravity'
    assert result.effect_parameters['gravity'] == pytest.approx(0.2, rel=PARAMETER_TOL)
    assert abs(result.effect_parameters['gravity_angle'] - 0.7) < ANGLE_TOL
    assert result.gap_before[metrics.MAIN] >= 5 * result.gap_after[metrics.MAIN]


def test_the_separating_holds_and_ramps_are_configs_of_the_reference_predicted(tmp_path):
    """
    The separation's holds and ramps load as experiment configs that follow what was predicted.

    Each of the library's runs with a reference, written by Separation.config
    and loaded by the experiment's config loader, has the reference the
    prediction simulated (setpoint and trajectory rows), its start and gains;
    and for a tie of an unbalance near the horizontal with an offset (test_gap_rigs'
    tie), some hold or ramp tells them apart by more than SEPARATES floors.
    """
    import yaml
    from friction_arm.experiment.config import load_config
    from friction_arm.gap.separation import (DURATION as RUN, predict, proposals,
                                             reference_proposals, Separation, SEPARATES)

    tracking = reference_proposals(SETTINGS)
    assert len(tracking) == 12 and len(proposals(SETTINGS)) == 18
    for proposal in tracking:
        config = tmp_path / 'separate.yaml'
        config.write_text(yaml.safe_dump(Separation(proposal, 50.0, {}, np.zeros(0),
                                                    {}).config('separates a and b')))
        cfg = load_config(config)
        assert cfg.reference == proposal.reference(), proposal.label
        assert cfg.initial_state == proposal.x0 and cfg.settings.gains == proposal.settings.gains
        t = np.arange(int(RUN * SETTINGS.sample_rate) + 1) / SETTINGS.sample_rate
        assert cfg.reference.values(t)[0][0] == proposal.x0[0]      # it starts at rest there
    gravity = ModelSpec(effects=Effects(gravity=0.2, gravity_angle=1.45))
    offset = ModelSpec(effects=Effects(torque_offset=-0.2 * np.sin(0.3 + 1.45)))
    floor = ENCODER_RESOLUTION / np.sqrt(12.0)
    contrasts = [np.sqrt(np.mean((predict((gravity, p)) - predict((offset, p))) ** 2)) / floor
                 for p in tracking]
    assert max(contrasts) > SEPARATES
