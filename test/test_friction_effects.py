"""
The friction effects beyond the switch law, each checked by a second method.

Asymmetric static levels and friction over the angle move the arm's stick
band: the switching functions, their gradients and so the saltation matrices
change, which the monodromy matrix against finite differences shows. LuGre
friction (frictional memory) is stepped by its own Runge-Kutta integrator,
checked against scipy's Radau on the equations written out here again, and
in steady sliding it is the switch law.
"""

import math

from friction_arm.analysis import shooting
from friction_arm.analysis.response import limit_cycle
from friction_arm.analysis.shooting import find_cycle
from friction_arm.model.effects import Effects
from friction_arm.model.gains import radius_gains
from friction_arm.model.params import ArmParams, ModelError, ROW1_GAINS
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
from friction_arm.sim.replay import replay
from friction_arm.sim.sampled import LugreStepper, PlantStepper
import numpy as np
import pytest
from scipy.integrate import solve_ivp

ROW1 = ModelSpec(gains=ROW1_GAINS)
MOVED_BAND = {'static_negative': -0.01, 'friction_ripple': 0.03, 'friction_ripple_period': 0.2,
              'gravity': 0.01}


def test_a_moved_stick_band_shoots_with_its_jumps():
    """
    Fs- != Fs+ and levels over the angle (r = 10, alpha = 1.2): the monodromy is the flow's.

    Shooting from simulation finds a stable cycle other than the nominal one
    (amplitude 0.03565 against 0.03509 rad); finite differences of the flow
    confirm its monodromy with the saltation matrices of the moved band (tol
    1e-12: the variational part has no error control of its own), and a
    simulation from near it stays on it.
    """
    base = ModelSpec(gains=radius_gains(10.0, 1.2))
    spec = base.replace(**MOVED_BAND)
    cycle = find_cycle(spec, tol=1e-12)
    assert cycle.stable
    assert cycle.amplitude - find_cycle(base).amplitude > 3e-4
    exact = shooting.flow(spec, cycle.state, cycle.period, 1e-12).jacobian
    fd = shooting.finite_difference_flow(spec, cycle.state, cycle.period, 1e-12,
                                         step=1e-6).jacobian
    assert np.abs(exact - fd).max() <= 1e-6 * np.abs(fd).max()
    traj = simulate(spec, cycle.state + 1e-4, 30.0)
    assert limit_cycle(traj)['amplitude'] == pytest.approx(cycle.amplitude, rel=1e-3)


@pytest.mark.parametrize('effects', [
    {'gravity': 0.2, 'gravity_angle': 0.9},
    {'cogging_amplitude': 0.03, 'cogging_period': 0.3, 'cogging_phase': -1.1},
    {'friction_ripple': 0.2, 'friction_ripple_period': 0.4, 'friction_ripple_phase': 1.3}])
def test_a_phase_enters_the_flow_and_its_jacobian(effects):
    """
    An effect at a phase: the flow's Jacobian (saltations included) is its finite differences.

    Over 2 s from the study's start at r = 10 (slip, stick, break-away), and
    the phase changes the end state (it acts).
    """
    base = ModelSpec(gains=radius_gains(10.0, 1.2)).replace(**effects)
    phase = next(name for name in effects if name.endswith(('_angle', '_phase')))
    xi0 = np.array([3.1, 0.0, 3.0, 0.0])
    exact = shooting.flow(base, xi0, 2.0, 1e-12)
    fd = shooting.finite_difference_flow(base, xi0, 2.0, 1e-12, step=1e-6).jacobian
    assert np.abs(exact.jacobian - fd).max() <= 1e-5 * np.abs(fd).max()
    unphased = shooting.flow(base.replace(**{phase: 0.0}), xi0, 2.0, 1e-12)
    assert np.abs(exact.xi - unphased.xi).max() > 1e-4


@pytest.mark.parametrize('effects', [{'static_negative': 0.08},
                                     {'friction_ripple': 0.3, 'friction_ripple_period': 0.25}])
def test_the_stick_band_holds_where_the_effect_puts_it(effects):
    """
    An arm at rest under a constant torque stays stuck just inside its band, slips just outside.

    static_negative: the negative level is Fs + 0.08; the ripple: the band at x1 = 1.3 rad is
    Fs (1 + 0.3 sin(2 pi 1.3 / 0.25)).
    """
    spec = ModelSpec().replace(**effects)
    x1 = 1.3
    m = 1.0 + spec.effects.friction_ripple * math.sin(
        2 * math.pi * x1 / spec.effects.friction_ripple_period) if spec.effects.friction_ripple \
        else 1.0
    fs = ArmParams().Fs
    for level, sign in ((m * (fs + spec.effects.static_negative), -1.0), (m * fs, 1.0)):
        inside, outside = PlantStepper(spec, (x1, 0.0)), PlantStepper(spec, (x1, 0.0))
        for _ in range(100):
            inside.step(sign * level * 0.999, 1e-3)
            outside.step(sign * level * 1.001, 1e-3)
        assert abs(inside.x[0] - x1) < 1e-12
        assert sign * (outside.x[0] - x1) > 1e-6


def _lugre_reference(spec, x0, torques, dt):
    """Integrate the LuGre arm, written out again with numpy, by Radau (rtol 1e-11)."""
    arm, e = spec.arm, spec.effects
    sigma0 = e.bristle_stiffness
    sigma1 = 2.0 * e.bristle_damping_ratio * math.sqrt(sigma0 * arm.J)

    def rhs(_, s, u):
        x1, x2, z = s
        g = arm.Fc + (arm.Fs - arm.Fc) * math.exp(-(x2 / arm.vs) ** 2)
        dz = x2 - sigma0 * abs(x2) * z / g
        f = sigma0 * z + sigma1 * dz
        return [x2, (u + e.torque_offset - arm.D * x2 - f) / arm.J, dz]

    s, out = np.array([*x0, 0.0]), []
    for u in torques:
        s = solve_ivp(rhs, (0.0, dt), s, method='Radau', args=(u,), rtol=1e-11,
                      atol=1e-13).y[:, -1]
        out.append(s[0])
    return np.array(out)


def test_lugre_steps_like_radau_on_the_equations_written_again():
    """
    The LuGre stepper against an independent integration: to 1e-8 rad over 0.2 s at 5 kHz.

    Torques ramp through break-away both ways, so that presliding, break-away and sliding
    are all crossed.
    """
    spec = ModelSpec().replace(bristle_stiffness=1500.0, torque_offset=0.02)
    dt, n = 2e-4, 1000
    torques = 0.9 * np.sin(np.linspace(0.0, 2 * np.pi, n))
    stepper = LugreStepper(spec, (0.1, 0.0))
    ours = np.array([stepper.step(u, dt)[0] for u in torques])
    reference = _lugre_reference(spec, (0.1, 0.0), torques, dt)
    assert np.abs(ours - reference).max() < 1e-8
    assert np.ptp(ours) > 0.01                       # it did slide


def test_lugre_slides_like_the_switch_law_and_deflects_below_break_away():
    """
    A LuGre arm slides at the switch law's speed; below break-away it creeps, then holds.

    Under a torque above Fs the LuGre arm reaches the switch arm's sliding speed (to 1e-5
    relative, after 3 s: eight time constants J / D); below Fs the switch arm is stuck, and
    the LuGre arm comes to rest with its bristles carrying the torque (z = w / sigma0) after
    a presliding creep.
    """
    lugre_spec = ModelSpec().replace(bristle_stiffness=1000.0)
    switch, lugre = PlantStepper(ModelSpec(), (0.0, 0.0)), LugreStepper(lugre_spec, (0.0, 0.0))
    for _ in range(3000):
        switch.step(0.7, 1e-3)
        lugre.step(0.7, 1e-3)
    assert lugre.x[1] == pytest.approx(switch.x[1], rel=1e-5)
    switch, lugre = PlantStepper(ModelSpec(), (0.0, 0.0)), LugreStepper(lugre_spec, (0.0, 0.0))
    for _ in range(1000):
        switch.step(0.3, 1e-3)
        lugre.step(0.3, 1e-3)
    assert switch.x[0] == 0.0
    assert lugre.z == pytest.approx(0.3 / 1000.0, rel=1e-4) and abs(lugre.x[1]) < 1e-6
    assert lugre.x[0] > lugre.z


def test_the_replay_steps_lugre_as_the_sampled_arm_does():
    """
    A horizon from the true state of an arm at rest is the sampled arm's to 1e-12 rad.

    At rest under a held torque the bristles' true deflection is the quasi-static one
    the replay starts them at (w / sigma0); the commands then break the arm away.
    """
    spec = ModelSpec().replace(bristle_stiffness=800.0)
    stepper = LugreStepper(spec, (0.0, 0.0))
    commands = np.concatenate([np.full(5000, 0.3), np.linspace(0.3, 0.9, 500)])
    for u in commands[:5000]:
        stepper.step(u, 2e-4)                          # at rest by now
    start = stepper.x.copy()
    truth = [stepper.step(u, 2e-4)[0] for u in commands[5000:5400]]
    predicted = replay(spec, commands, 2e-4, [5000], [start], [400])
    assert np.ptp(truth) > 1e-3
    np.testing.assert_allclose(predicted, truth, rtol=0, atol=1e-12)


def test_lugre_is_refused_where_the_switch_law_is_assumed():
    spec = ROW1.replace(bristle_stiffness=1000.0)
    with pytest.raises(ModelError, match='bristle_stiffness act on the sampled loop only'):
        find_cycle(spec)
    with pytest.raises(ModelError, match='needs a positive bristle_stiffness'):
        Effects(bristle_damping_ratio=0.5)
    with pytest.raises(ModelError, match='friction_ripple must lie in'):
        Effects(friction_ripple=1.2, friction_ripple_period=0.1)
    with pytest.raises(ModelError, match='negative-side levels'):
        Effects(static_negative=-0.2).check(ArmParams())
    with pytest.raises(ModelError, match='gravity_angle needs a nonzero gravity'):
        Effects(gravity_angle=0.5)


def test_a_coarser_encoder_is_an_effect_of_the_sampled_loop_alone():
    """
    encoder_resolution quantises the sampled loop's samples; cycle refuses a coarser one.

    The rig's quantum is the default (no effect on); 0 measures the angle exactly, as the
    continuous-time loop does, which therefore takes it.
    """
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.sim.sampled import sampled_loop

    assert Effects().active() == []
    settings = ControllerSettings(gains=radius_gains(10.0, 1.2))
    runs = {q: sampled_loop(ModelSpec(effects=Effects(encoder_resolution=q)), settings,
                            (3.1, 0.0), (3.0, 0.0), 0.2) for q in (0.0, 3.84e-5, 4e-4)}
    for q in (3.84e-5, 4e-4):
        np.testing.assert_allclose(runs[q].y, np.round(runs[q].x[:, 0] / q) * q, rtol=0,
                                   atol=1e-15)
    np.testing.assert_array_equal(runs[0.0].y, runs[0.0].x[:, 0])
    with pytest.raises(ModelError, match='encoder_resolution act on the sampled loop only'):
        find_cycle(ROW1.replace(encoder_resolution=4e-4))
    exact = ROW1.replace(encoder_resolution=0.0)     # the continuous loop's own encoder
    assert exact.sampled_effects == () and exact.effects.active() == ['encoder_resolution']
    simulate(exact, [0.3, 0.0, 0.3, 0.0], 0.1)
    with pytest.raises(ModelError, match='encoder_resolution must be >= 0'):
        Effects(encoder_resolution=-1e-4)


@pytest.mark.parametrize('late', [0.37, 2.6])
def test_a_transport_latency_acts_from_each_commands_arrival(late):
    """
    The sampled arm's torque is the commands held from their arrival, the replay its angle.

    Latency late * dt: the arm's mean torque per sample is bags.timing.acting_torque of
    the commands arriving at t_k + late dt, plus the offset (the integral of the held
    commands, another method) to 1e-12 N m; the replay (the kernel's split of each period)
    predicts the sampled arm's angle to 1e-12 rad.
    """
    from friction_arm.bags.timing import acting_torque
    from friction_arm.sim.sampled import SampledArm

    dt, rng = 2e-4, np.random.default_rng(7)
    commands = 0.7 * np.sin(np.arange(2000) * dt * 9.0) + 0.05 * rng.standard_normal(2000)
    spec = ModelSpec().replace(transport_latency=late * dt, torque_offset=0.02,
                               encoder_resolution=0.0)
    arm = SampledArm(spec, (0.2, 0.0))
    torque, angle = [], []
    for u in commands:
        torque.append(arm.step(u, dt))
        angle.append(arm.x[0])
    t = np.arange(commands.size) * dt
    held = acting_torque(t, t, t + late * dt, commands)
    np.testing.assert_allclose(torque, held + 0.02, rtol=0, atol=1e-12)
    predicted = replay(spec, commands, dt, [0], [[0.2, 0.0]], [commands.size])
    assert np.ptp(angle) > 0.05
    np.testing.assert_allclose(predicted, angle, rtol=0, atol=1e-12)


def test_the_latency_jitters_with_its_standard_deviation():
    """
    latency_jitter draws each command's latency: read back from the torques, mean and spread.

    Latency 2.5 +- 0.15 samples: each period holds command k - 3 for a fraction f of it and
    k - 2 for the rest, so f (the latency's fraction) follows from the mean torque; over
    4000 samples its mean is 2.5 samples to 0.01 and its spread 0.15 to 10 %.
    """
    from friction_arm.sim.sampled import SampledArm

    dt, n = 2e-4, 4000
    commands = np.random.default_rng(3).uniform(-0.5, 0.5, n)
    spec = ModelSpec().replace(transport_latency=2.5 * dt, latency_jitter=0.15 * dt,
                               encoder_resolution=0.0, seed=11)
    arm = SampledArm(spec, (0.0, 0.0))
    torque = np.array([arm.step(u, dt) for u in commands])
    k = np.arange(3, n)
    old, new = commands[k - 3], commands[k - 2]
    usable = np.abs(old - new) > 0.1
    fraction = (torque[k] - new)[usable] / (old - new)[usable]
    latency = 2.0 + fraction
    assert np.mean(latency) == pytest.approx(2.5, abs=0.01)
    assert np.std(latency) == pytest.approx(0.15, rel=0.1)
    with pytest.raises(ModelError, match='latency_jitter must be >= 0 s'):
        Effects(latency_jitter=-1e-4)
