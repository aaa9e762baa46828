"""
The ModelSpec: named access and variation, validation, YAML and pickle round trips.

Also the kernel layout shared by the arm and the loop, and what continuation needs from
shooting.
"""

import math
import pickle

from friction_arm.analysis import shooting
from friction_arm.analysis.shooting import find_cycle, ShootingError
from friction_arm.model import friction, layout
from friction_arm.model.controller import ControllerSettings, DiscreteController
from friction_arm.model.effects import Effects
from friction_arm.model.gains import controller_poles, radius_gains
from friction_arm.model.params import ArmParams, Gains, LARGE_GAINS, ModelError, ROW1_GAINS
from friction_arm.model.spec import load_model, ModelSpec, PARAMETER_NAMES
from friction_arm.sim.hybrid import simulate
from friction_arm.sim.sampled import PlantStepper
import numpy as np
import pytest

ROW1 = ModelSpec(gains=ROW1_GAINS)


def test_named_access_and_replace():
    assert ROW1.value('Fs') == 0.5005 and ROW1.value('n1') == -0.26 and ROW1.value('l2') == 1.4793
    changed = ROW1.replace(Fs=0.6, n2=-0.1, gravity=0.01)
    assert changed.arm.Fs == 0.6 and changed.gains.N == (-0.26, -0.1)
    assert changed.effects.gravity == 0.01 and changed.controller_model.Fs == 0.6
    assert ROW1.arm.Fs == 0.5005                      # immutable: the original is unchanged
    mismatch = ROW1.replace(**{'design.Fs': 0.45})
    assert mismatch.arm.Fs == 0.5005 and mismatch.controller_model.Fs == 0.45


def test_r_and_alpha_are_the_studys_family():
    spec = ModelSpec(gains=radius_gains(4.0, 1.2))
    assert spec.value('r') == pytest.approx(4.0, rel=1e-12)
    assert spec.value('alpha') == pytest.approx(1.2, rel=1e-12)
    for r, alpha in ((10.0, 1.2), (17.3, 1.2), (6.0, 2.5)):
        varied = spec.replace(r=r, alpha=alpha)
        np.testing.assert_allclose(varied.gains.as_array(), radius_gains(r, alpha).as_array(),
                                   rtol=1e-12)
    # on other gains r scales the poles and keeps their angle
    large = ModelSpec(gains=LARGE_GAINS)
    re, im = controller_poles(large.replace(r=2 * large.value('r')).gains.N)
    re0, im0 = controller_poles(LARGE_GAINS.N)
    assert (re, im) == pytest.approx((2 * re0, 2 * im0), rel=1e-12)


@pytest.mark.parametrize('changes, message', [
    ({'Fz': 1.0}, "unknown model parameter 'Fz' \\(did you mean Fs\\?\\)"),
    ({'Fs': float('nan')}, 'Fs must be finite'),
    ({'Fc': 0.6}, 'need Fs >= Fc'),
    ({'l2': -50.0}, 'unstable observer poles'),
    ({'r': -1.0}, 'r must be a positive number'),
    ({'coulomb_negative': -0.5}, 'negative-side levels'),
    ({'torque_delay': 1.5}, 'integer'),
])
def test_bad_variations_fail_with_one_line(changes, message):
    with pytest.raises(ModelError, match=message) as err:
        ROW1.replace(**changes)
    assert '\n' not in str(err.value)


def test_yaml_and_pickle_round_trips(tmp_path):
    spec = ModelSpec(arm=ArmParams(Fs=0.55), effects=Effects(gravity=0.02, torque_delay=2),
                     gains=LARGE_GAINS, compensation='none', design=ArmParams())
    path = spec.to_yaml(tmp_path / 'model.yaml')
    assert load_model(path) == spec
    assert pickle.loads(pickle.dumps(spec)) == spec
    copy = pickle.loads(pickle.dumps(ROW1))
    np.testing.assert_array_equal(copy.kernel_parameters, ROW1.kernel_parameters)
    # the --model format: model: plus effects:, the rest optional
    (tmp_path / 'short.yaml').write_text('model: {Fc: 0.4}\neffects: {torque_offset: 0.01}\n')
    short = load_model(tmp_path / 'short.yaml')
    assert short.arm.Fc == 0.4 and short.effects.torque_offset == 0.01
    assert short.gains == ROW1_GAINS and short.compensation == 'switch'


@pytest.mark.parametrize('text, message', [
    ('model: [1, 2]', 'model must be a mapping'),
    ('model: {J: 0.026}\nextra: 1', 'unknown key\\(s\\) extra'),
    ('effects: {friction: 1}', 'unknown effect\\(s\\): friction'),
    ('gains: {N: [1, 2]}', 'gains must be a mapping'),
    ('model: {J: -1}', 'J must be positive'),
    ('[unclosed', 'is not YAML'),
])
def test_bad_model_files(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ModelError, match=message) as err:
        load_model(path)
    assert '\n' not in str(err.value) and str(path) in str(err.value)


def test_layout_has_one_named_slot_per_entry():
    p = ModelSpec(arm=ArmParams(J=0.03), effects=Effects(torque_offset=0.1),
                  gains=LARGE_GAINS, design=ArmParams(J=0.02)).kernel_parameters
    assert p.size == layout.SIZE
    assert p[layout.ARM] == 0.03 and p[layout.DESIGN] == 0.02
    assert p[layout.N1] == LARGE_GAINS.N[0] and p[layout.L2] == LARGE_GAINS.L[1]
    assert p[layout.COMPENSATE] == 1.0 and p[layout.U] == 0.0
    assert p[layout.EFFECTS:layout.EFFECTS + layout.EFFECT_SLOTS].tolist().count(0.1) == 1


def _sampled_x1(spec, xi0, t_end, rate):
    """x1 at the samples of the sampled loop: the plant stepper and the discrete controller."""
    stepper = PlantStepper(spec, xi0[:2])
    settings = ControllerSettings.of(spec, rate)
    controller = DiscreteController(settings, xi0[2:])
    y, out = xi0[0], [xi0[0]]
    for _ in range(round(t_end * rate)):
        u, _, _ = controller.update(y)
        y = float(stepper.step(u, 1.0 / rate)[0])
        out.append(y)
    return np.arange(len(out)) / rate, np.array(out)


@pytest.mark.parametrize('effects', [
    Effects(gravity=0.05), Effects(cogging_amplitude=0.03, cogging_period=0.1),
    Effects(coulomb_negative=0.05), Effects(torque_offset=0.02),
    Effects(stribeck_exponent=1.5), Effects(static_negative=0.05),
    Effects(friction_ripple=0.2, friction_ripple_period=0.3)], ids=lambda e: e.active()[0])
def test_each_flow_effect_acts_alike_in_the_loop_and_the_sampled_plant(effects):
    """
    What an effect changes in x1 agrees in the exact and the sampled loop to 5 % of the change.

    The change is over 0.9 s of large motion, in the exact closed loop and in the sampled
    loop at 20 kHz (plant node's stepper, controller node's discretisation).
    """
    xi0, t_end, rate = np.array([0.3, 0.0, 0.3, 0.0]), 0.9, 20000.0
    plain, with_effect = ROW1, ROW1.replace(**effects.as_dict())
    t, sampled_plain = _sampled_x1(plain, xi0, t_end, rate)
    _, sampled_effect = _sampled_x1(with_effect, xi0, t_end, rate)

    def loop_x1(spec):
        traj = simulate(spec, xi0, t_end)
        return np.interp(t, traj.t, traj.xi[:, 0])

    change_loop = loop_x1(with_effect) - loop_x1(plain)
    change_sampled = sampled_effect - sampled_plain
    assert np.abs(change_loop).max() > 0.02
    assert np.abs(change_loop - change_sampled).max() <= 0.05 * np.abs(change_loop).max()


def test_sampled_loop_effects_are_refused_by_the_continuous_loop():
    spec = ROW1.replace(torque_delay=2)
    with pytest.raises(ModelError, match='torque_delay act on the sampled loop only'):
        simulate(spec, [0.1, 0, 0, 0], 1.0)
    with pytest.raises(ModelError, match='sampled loop only'):
        find_cycle(spec)


def test_no_compensation_is_the_linear_loop_between_arm_switches():
    """With compensation none, u = ubar: an arm in slip under the linear law."""
    spec = ModelSpec(gains=ROW1_GAINS, compensation='none')
    xi = np.array([0.2, 0.5, 0.1, 0.3])
    f = shooting.loop_field(spec, xi)
    ubar = ROW1_GAINS.N[0] * xi[2] + ROW1_GAINS.N[1] * xi[3]
    g = friction.stribeck(xi[1], ArmParams().as_array(), 0)
    assert f[1] == pytest.approx((ubar - 0.071 * xi[1] - g) / 0.026, rel=1e-12)
    assert shooting.loop_field(ROW1, xi)[1] != pytest.approx(f[1], rel=1e-3)


def test_bordered_system_and_parameter_derivative_predict_the_period():
    """
    The tangent of the cycle branch in r from the bordered system predicts dT/dr.

    The bordered system is the shooting matrix plus d phi/d r; the tangent predicts dT/dr
    as central differences of cycles found at r +- h do.
    """
    spec = ModelSpec(gains=radius_gains(4.0))
    cycle = find_cycle(spec)
    fl = shooting.flow(spec, cycle.state, cycle.period)
    f0 = shooting.loop_field(spec, cycle.state)
    f_end = shooting.loop_field(spec, fl.xi, fl.mode)
    dphi_dr = shooting.parameter_derivative(spec, 'r', cycle.state, cycle.period)
    n = cycle.state.size
    system = shooting.bordered(fl.jacobian - np.eye(n), [f_end], [f0])
    tangent = np.linalg.solve(system, -np.concatenate((dphi_dr, [0.0])))
    h = 1e-3
    periods = [find_cycle(spec.replace(r=4.0 + s * h), (cycle.state, cycle.period)).period
               for s in (1, -1)]
    assert tangent[n] == pytest.approx((periods[0] - periods[1]) / (2 * h), rel=1e-3)


def test_newton_step_solves_the_bordered_system():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(3, 3))
    f_end, f_start, r = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    dxi, dT = shooting.newton_step(m, f_end, f_start, r)
    np.testing.assert_allclose((m - np.eye(3)) @ dxi + f_end * dT, -r, atol=1e-12)
    assert f_start @ dxi == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ShootingError, match='singular'):
        shooting.newton_step(np.eye(3), np.zeros(3), np.zeros(3), r)


def test_every_documented_name_reads_back():
    spec = ModelSpec(gains=radius_gains(5.0), effects=Effects(
        gravity=0.1, cogging_amplitude=0.02, cogging_period=0.1, friction_ripple=0.1,
        friction_ripple_period=0.1, bristle_stiffness=1e3, torque_saturation=2.0))
    for name in PARAMETER_NAMES:
        value = spec.value(name)
        assert math.isfinite(value)
        if name in ('seed', 'torque_delay'):           # integers
            continue
        target = value * 1.01 if value != 0 else 1e-3
        assert spec.replace(**{name: target}).value(name) == pytest.approx(target, rel=1e-9)


def test_gains_must_be_gains():
    with pytest.raises(ModelError, match='gains must be Gains'):
        ModelSpec(gains=(1, 2, 3, 4))
    assert Gains.from_array(ModelSpec().gains.as_array()) == ROW1_GAINS


def test_an_effect_acts_in_simulation_and_shooting_with_its_jumps():
    """
    The Stribeck exponent (added as one entry in model/effects.py) changes row 1's cycle.

    Simulation reaches the changed cycle and shooting finds it, with a monodromy matrix that
    finite differences confirm (its variational part is not error-controlled, hence tol
    1e-12).
    """
    spec = ROW1.replace(stribeck_exponent=1.5)
    cycle = find_cycle(spec)
    nominal = find_cycle(ROW1)
    assert abs(cycle.amplitude - nominal.amplitude) > 1e-3 and cycle.stable
    traj = simulate(spec, [3.1, 0.0, 3.0, 0.0], 40.0)
    from friction_arm.analysis.response import limit_cycle
    assert limit_cycle(traj)['amplitude'] == pytest.approx(cycle.amplitude, rel=1e-4)
    exact = shooting.flow(spec, cycle.state, cycle.period, 1e-12).jacobian
    fd = shooting.finite_difference_flow(spec, cycle.state, cycle.period, 1e-12,
                                         step=1e-6).jacobian
    assert np.abs(exact - fd).max() <= 1e-6 * np.abs(fd).max()


def test_replace_is_order_independent_and_checks_types():
    """design.* starts from the arm as changed in the same call; wrong types are ModelErrors."""
    at_once = ROW1.replace(J=0.03, **{'design.D': 0.08})
    in_turns = ROW1.replace(J=0.03).replace(**{'design.D': 0.08})
    assert at_once == in_turns and at_once.controller_model.J == 0.03
    for bad in ({'r': 'abc'}, {'r': None}, {'n1': 'abc'}, {'alpha': float('inf')}):
        with pytest.raises(ModelError, match='must be'):
            ROW1.replace(**bad)


def test_yaml_keeps_the_noise_seed_and_names_the_design_block(tmp_path):
    noisy = ROW1.replace(encoder_noise=1e-4, seed=7)
    assert load_model(noisy.to_yaml(tmp_path / 'm.yaml')) == noisy
    (tmp_path / 'd.yaml').write_text('design: {foo: 1}\n')
    with pytest.raises(ModelError, match='unknown design parameter'):
        load_model(tmp_path / 'd.yaml')
    (tmp_path / 'k.yaml').write_text('1: 2\n')
    with pytest.raises(ModelError, match='unknown key'):
        load_model(tmp_path / 'k.yaml')
    (tmp_path / 'b.yaml').write_bytes(b'\xff\xfe\x00binary')
    with pytest.raises(ModelError, match='not YAML text'):
        load_model(tmp_path / 'b.yaml')


def test_an_inaccurate_monodromy_is_refused():
    """
    A steep Stribeck curve at the default tolerance.

    There the trivial multiplier is off by more than TRIVIAL_TOL, so shooting says so instead
    of judging stability; at a tighter tolerance it finds the cycle.
    """
    spec = ROW1.replace(stribeck_exponent=0.5)
    with pytest.raises(ShootingError, match='not accurate at tolerance'):
        find_cycle(spec)
    cycle = find_cycle(spec, tol=1e-12)
    assert abs(abs(cycle.floquet_multipliers[0]) - 1.0) < 1e-4
