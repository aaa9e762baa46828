"""The plant's optional physical effects (model/effects.py): off by default, each as documented."""

from __future__ import annotations

import math

from conftest import rclpy_available
from friction_arm.model import ArmParams, ModelError
from friction_arm.model.effects import Effects
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.sampled import PlantStepper
import numpy as np
import pytest
import yaml

P = ArmParams()
DT = 2e-4


def run(effects, u, steps, x0=(0.0, 0.0)):
    s = PlantStepper(ModelSpec(arm=P, effects=effects or Effects()), x0)
    return np.array([s.step(u, DT) for _ in range(steps)])


def test_no_effects_is_the_plain_plant():
    """
    Without effects the stepper is the switch-law arm, integrated here apart from the package.

    From rest under 0.8 N m (above Fs) the arm breaks away: J dx2/dt = u - D x2 - Fs inside
    the band |x2| <= eta, then u - D x2 - g(x2) in slip, g the Stribeck curve; scipy's
    solve_ivp (DOP853, an event at x2 = eta) gives the samples to 1e-9.
    """
    from independent_arm import Arm
    from scipy.integrate import solve_ivp

    arm, u, steps = Arm(), 0.8, 500
    t = DT * np.arange(1, steps + 1)

    def breaking(_, x):
        return [x[1], (u - arm.D * x[1] - arm.Fs) / arm.J]

    def slipping(_, x):
        return [x[1], (u - arm.D * x[1] - arm.g_pos(x[1])) / arm.J]

    def leaves_band(_, x):
        return x[1] - arm.eta
    leaves_band.terminal = True
    options = {'method': 'DOP853', 'rtol': 1e-12, 'atol': 1e-14}
    band = solve_ivp(breaking, (0.0, t[-1]), [0.0, 0.0], events=leaves_band, **options)
    t_out = band.t_events[0][0]
    slip = solve_ivp(slipping, (t_out, t[-1]), band.y_events[0][0], t_eval=t[t > t_out],
                     **options)
    assert t_out < t[0] and slip.success
    np.testing.assert_allclose(run(Effects(), u, steps), slip.y.T, rtol=0, atol=1e-9)
    assert Effects().active() == [] and Effects().sampled_only() == []


def test_offset_adds_to_the_torque():
    np.testing.assert_allclose(run(Effects(torque_offset=0.25), 0.5, 300),
                               run(None, 0.75, 300), rtol=0, atol=1e-12)


def test_gravity_breaks_away_only_above_the_static_level():
    at_90 = (math.pi / 2, 0.0)
    stays = run(Effects(gravity=0.45), 0.0, 500, at_90)     # 0.45 < Fs: sticks
    assert np.all(stays[:, 0] == math.pi / 2) and np.all(np.abs(stays[:, 1]) < 1e-4)
    falls = run(Effects(gravity=0.8), 0.0, 500, at_90)      # 0.8 > Fs: falls back
    assert falls[-1, 0] < math.pi / 2 - 1e-3 and falls[-1, 1] < 0


def test_cogging_depends_on_position():
    effects = Effects(cogging_amplitude=0.3, cogging_period=0.1)
    # a torque just below break-away: moves where cogging helps, sticks where it opposes
    helped = run(effects, 0.45, 300, (0.025, 0.0))     # sin(pi/2) = 1: +0.3 N m
    opposed = run(effects, 0.45, 300, (0.075, 0.0))    # sin(3 pi/2) = -1
    assert helped[-1, 1] > 0.01 and np.all(opposed[:, 0] == 0.075)


def test_negative_coulomb_level():
    effects = Effects(coulomb_negative=0.05)
    fwd_plain = run(None, 0.0, 2000, (0.0, 0.5))
    back_plain = run(None, 0.0, 2000, (0.0, -0.5))
    np.testing.assert_allclose(back_plain, -fwd_plain, atol=1e-12)   # symmetric without
    fwd = run(effects, 0.0, 2000, (0.0, 0.5))
    back = run(effects, 0.0, 2000, (0.0, -0.5))
    np.testing.assert_allclose(fwd, fwd_plain, rtol=1e-11, atol=1e-15)  # positive side unchanged
    assert abs(back[-1, 0]) < abs(fwd[-1, 0])                       # more friction going back


@pytest.mark.parametrize('bad, message', [
    ({'torque_delay': -1}, 'torque_delay'), ({'torque_delay': 1.5}, 'integer'),
    ({'encoder_noise': -1e-5}, 'encoder_noise'), ({'cogging_amplitude': 0.1}, 'cogging_period'),
    ({'gravity': float('nan')}, 'finite'), ({'friction': 1}, 'unknown effect')])
def test_bad_effects(bad, message):
    with pytest.raises(ModelError, match=message):
        Effects.from_mapping(bad)


def test_effects_must_fit_the_arm():
    with pytest.raises(ModelError, match='negative-side levels'):
        Effects(coulomb_negative=-0.5).check(P)
    Effects(coulomb_negative=0.08).check(P)


@pytest.mark.ros
def test_plant_node_applies_effects(tmp_path, nodes):
    """Through the nodes: delay and offset show in the recorded effort, noise in the angle."""
    from conftest import rclpy_available
    from friction_arm.bags import read_bag

    if not rclpy_available():
        pytest.skip('rclpy (ros-jazzy wheels) missing')
    bag = tmp_path / 'bag'
    nodes.start('recorder', f'bag:={bag}')
    nodes.start('controller', 'use_sim_time:=true')
    plant = nodes.start('plant', 'duration:=0.5', 'wait_subscribers:=2',
                        'effects.torque_offset:=0.05', 'effects.torque_delay:=3',
                        'effects.encoder_noise:=1e-4', 'effects.seed:=7')
    try:
        assert plant.wait(180) == 0, nodes.log('plant')
    finally:
        nodes.stop_all(60.0)
    data = read_bag(bag)
    n = data.t.size
    assert n == 2501
    # effort of sample k = torque of sample k - 1 - delay, plus the offset; each torque is
    # placed by the sample it answers (a recorder started late on a busy machine may miss
    # the first ones)
    answered = np.round((data.torque_t - data.t[0]) * 5000.0).astype(int)
    later = answered + 4 < n
    assert later.sum() > 0.9 * n
    np.testing.assert_allclose(data.effort[answered[later] + 4], data.torque[later] + 0.05,
                               atol=1e-12)
    np.testing.assert_allclose(data.effort[1:4], 0.05, atol=1e-12)
    assert 'effects on: torque_offset, torque_delay, encoder_noise' in nodes.log('plant')


@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
@pytest.mark.ros
def test_plant_node_applies_an_effect_as_the_sampled_model_does(tmp_path):
    """
    A lockstep experiment whose arm has a Stribeck exponent of 1.5.

    The recorded encoder angle follows the sampled loop of the same ModelSpec (plant stepper
    and discrete controller in this process) to a few encoder counts, and not the nominal
    arm's.
    """
    from conftest import next_domain
    from friction_arm.bags import read_bag
    from friction_arm.experiment.config import load_config
    from friction_arm.experiment.runner import run_experiment
    from friction_arm.model.controller import DiscreteController

    config = tmp_path / 'c.yaml'
    config.write_text(yaml.safe_dump({
        'duration': 1.5, 'controller_poles': [-2.519, 1.911], 'observer_poles': [-2.519, 1.198],
        'initial_state': [0.3, 0.0], 'initial_estimate': [0.3, 0.0],
        'effects': {'stribeck_exponent': 1.5}}))
    cfg = load_config(config)
    run_experiment(cfg, tmp_path / 'bag', domain_id=next_domain(), quiet=True)
    bag = read_bag(tmp_path / 'bag')

    q = cfg.effects.encoder_resolution

    def replay(effects):
        stepper = PlantStepper(ModelSpec(effects=effects), cfg.initial_state)
        controller = DiscreteController(cfg.settings, cfg.initial_estimate)
        out = []
        for _ in range(bag.t.size):
            y = round(stepper.x[0] / q) * q
            out.append(y)
            stepper.step(controller.update(y)[0], 1.0 / cfg.sample_rate)
        return np.array(out)

    assert np.abs(bag.x1 - replay(cfg.effects)).max() <= 3 * q
    assert np.abs(bag.x1 - replay(Effects())).max() > 30 * q
