"""Model parameters, gains and poles (issue 2)."""

import math

from friction_arm.model import (
    ArmParams, check_stable, controller_poles, friction, Gains, gains_from_poles, ModelError,
    observer_poles, radius_gains
)
import numpy as np
import pytest

P = ArmParams()
PAIRS = [(-2.519, 1.911), (-2.519, 1.198), (-7.0, 3.0), (-6.519, 1.26), (-12.0, 4.0),
         (-0.3, 25.0), (-40.0, 0.5)]


@pytest.mark.parametrize('pair', PAIRS)
def test_gains_poles_round_trip(pair):
    other = (1.5 * pair[0], pair[1])
    gains = gains_from_poles(pair, other, P)
    assert controller_poles(gains.N, P) == pytest.approx(pair, rel=1e-12, abs=1e-12)
    assert observer_poles(gains.L, P) == pytest.approx(other, rel=1e-12, abs=1e-12)
    back = gains_from_poles(controller_poles(gains.N, P), observer_poles(gains.L, P), P)
    assert back.as_array() == pytest.approx(gains.as_array(), rel=1e-12)


def test_poles_are_the_eigenvalues_of_the_closed_loop_matrices():
    gains = gains_from_poles((-7.0, 3.0), (-12.0, 4.0), P)
    A = np.array([[0.0, 1.0], [0.0, -P.D / P.J]])
    B = np.array([[0.0], [1.0 / P.J]])
    C = np.array([[1.0, 0.0]])
    ctrl = np.linalg.eigvals(A + B @ np.array([gains.N]))
    obs = np.linalg.eigvals(A - np.array([gains.L]).T @ C)
    assert sorted(ctrl, key=lambda z: z.imag) == pytest.approx([-7 - 3j, -7 + 3j], abs=1e-9)
    assert sorted(obs, key=lambda z: z.imag) == pytest.approx([-12 - 4j, -12 + 4j], abs=1e-9)


@pytest.mark.parametrize('gain, kind, expected', [
    ((-0.26, -0.06), 'controller', (-2.519, 1.911)),
    ((2.3077, 1.4793), 'observer', (-2.519, 1.198)),
    ((-3.016, -0.449), 'controller', (-10.0, 4.0)),
    ((21.2677, 101.8901), 'observer', (-12.0, 4.0)),
])
def test_reference_check_values_to_the_printed_digits(gain, kind, expected):
    poles = (controller_poles if kind == 'controller' else observer_poles)(gain, P)
    digits = 3 if expected[0] != round(expected[0]) else 2
    assert round(poles[0], digits) == pytest.approx(expected[0])
    assert round(poles[1], digits) == pytest.approx(expected[1])


def test_radius_family_places_poles_on_the_rays():
    gains = radius_gains(5.0, 1.2, P)
    re, im = controller_poles(gains.N, P)
    assert math.hypot(re, im) == pytest.approx(5.0)
    assert math.atan2(im, re) == pytest.approx(2 * math.pi / 3)
    re, im = observer_poles(gains.L, P)
    assert math.hypot(re, im) == pytest.approx(6.0)


def test_unstable_poles_are_rejected():
    with pytest.raises(ModelError, match='unstable'):
        gains_from_poles((1.0, 2.0), (-1.0, 1.0), P)
    with pytest.raises(ModelError, match='unstable controller'):
        check_stable(Gains((0.1, -0.06), (2.3077, 1.4793)), P)      # n1 > 0: a pole in the RHP
    with pytest.raises(ModelError, match='unstable observer'):
        check_stable(Gains((-0.26, -0.06), (-5.0, 1.0)), P)
    check_stable(Gains((-0.26, -0.06), (2.3077, 1.4793)), P)        # the study's gains pass


@pytest.mark.parametrize('changes, message', [
    ({'J': 0.0}, 'J must be positive'),
    ({'D': -0.1}, 'D must be non-negative'),
    ({'Fs': 0.3}, 'Fs >= Fc'),
    ({'Fc': 0.0}, 'Fs >= Fc > 0'),
    ({'vs': -1.0}, 'vs must be positive'),
    ({'eta': 0.0}, 'eta must be positive'),
    ({'J': float('nan')}, 'finite'),
    ({'D': 'abc'}, 'must be a number'),
])
def test_arm_params_validation(changes, message):
    with pytest.raises(ModelError, match=message):
        ArmParams(**changes)


def test_arm_params_defaults_and_mapping():
    assert P.as_array().tolist() == [0.026, 0.071, 0.4195, 0.5005, 0.15, 1e-5]
    assert ArmParams.from_mapping({'J': 0.03}).J == 0.03
    assert ArmParams.from_mapping(None) == P
    with pytest.raises(ModelError, match='unknown model parameter'):
        ArmParams.from_mapping({'mass': 1.0})
    with pytest.raises(ModelError, match='mapping'):
        ArmParams.from_mapping([1, 2])


def test_gains_validation():
    with pytest.raises(ModelError, match='2 entries'):
        Gains((1.0, 2.0, 3.0), (1.0, 2.0))
    with pytest.raises(ModelError, match='4 numbers'):
        Gains.from_array([1.0, 2.0, 3.0])
    with pytest.raises(ModelError, match='finite'):
        Gains((float('inf'), 0.0), (1.0, 2.0))
    assert Gains.from_array([1, 2, 3, 4]).as_array().tolist() == [1.0, 2.0, 3.0, 4.0]


def test_switch_friction_is_odd_and_continuous_in_velocity():
    p = P.as_array()
    for v, w in [(0.3, 0.1), (1e-6, 0.2), (1e-6, 0.9), (2e-5, -0.4), (0.0, 0.5005)]:
        assert friction.switch_friction(-v, -w, p, 0) == -friction.switch_friction(v, w, p, 0)
    assert friction.stribeck(0.0, p, 0) == pytest.approx(P.Fs)
    assert friction.stribeck(10.0, p, 0) == pytest.approx(P.Fc)
    assert friction.switch_friction(5e-6, 0.3, p, 0) == 0.3            # stick: f = u
    assert friction.switch_friction(5e-6, 0.9, p, 0) == P.Fs           # breaking away
