"""
Following a ramp: the steady state of the loop while the reference moves at constant velocity.

With y_d = y0 + v t the loop has a steady state in which the arm slides at
v (|v| > eta) with constant errors: the tracking error e = x1 - y_d, the
observer's error q = x1 - xhat1 and its velocity xhat2. Setting the
derivatives of the loop (docs/model.md) to their values there:

    dxhat1/dt = xhat2 + l1 q = v                  ->  xhat2 = v - l1 q
    dxhat2/dt = (ubar - D' xhat2)/J' + l2 q = 0   ->  ubar = D' xhat2 - J' l2 q
    J dx2/dt = ubar + fhat(xhat2, ubar) + o - D v - f(v) = 0

(J', D', fhat: the controller's model and compensation; o a torque offset;
f the arm's friction sliding at v, with its levels per direction and its
Stribeck shape), one equation in q, solved by brentq; then ubar = n1 (xhat1
- y_d) + n2 (xhat2 - v) gives e. With the controller's model the arm's and
its compensation on, q = 0 and e = D v / n1: the viscous torque D v is the
one the controller does not feed forward, so the arm lags (n1 < 0) by as
much as the position gain needs to supply it. An effect that depends on the
angle (an unbalance, cogging, a ripple) makes the error vary along the ramp;
it is refused, as are the effects of the sampled loop only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..model import effects, friction
from ..model.params import ModelError
from ..model.spec import ModelSpec

MAX_BRACKET = 60          # doublings of the search bracket for q, from 1e-9 rad


@dataclass(frozen=True)
class Sliding:
    """
    The steady state along a ramp of velocity ``velocity`` [rad/s].

    error: x1 - y_d [rad]; observer_error: x1 - xhat1 [rad]; estimate:
    xhat2 [rad/s]; torque: the command u [N m].
    """

    velocity: float
    error: float
    observer_error: float
    estimate: float
    torque: float


def _refused(spec: ModelSpec, velocity: float) -> None:
    """Raise a ModelError (one line) if the loop has no steady sliding at ``velocity``."""
    if not abs(velocity) > spec.arm.eta:
        raise ModelError(f'a ramp of {velocity:g} rad/s lies within the stick band '
                         f'(|v| <= eta = {spec.arm.eta:g} rad/s): the arm does not slide')
    if spec.effects.depends_on_angle() or spec.sampled_effects \
            or spec.effects.bristle_stiffness > 0:
        raise ModelError('the steady state along a ramp needs effects that do not depend on '
                         'the angle and act in the flow (offset, levels per direction, '
                         'Stribeck shape)')


def sliding(spec: ModelSpec, velocity: float) -> Sliding:
    """Return the steady state of loop ``spec`` following a ramp at ``velocity`` [rad/s]."""
    _refused(spec, velocity)
    v = float(velocity)
    design, p = spec.controller_model, spec.kernel_parameters
    (n1, n2), (l1, l2) = spec.gains.N, spec.gains.L
    s = 1.0 if v > 0 else -1.0
    load = spec.arm.D * v + s * effects.curve(0.0, abs(v), s, p)[0] - spec.effects.torque_offset
    compensate = 1.0 if spec.compensation == 'switch' else 0.0
    block = design.as_array()

    def command(q):
        xhat2 = v - l1 * q
        ubar = design.D * xhat2 - design.J * l2 * q
        return xhat2, ubar, ubar + compensate * friction.switch_friction(xhat2, ubar, block, 0)

    def balance(q):
        return command(q)[2] - load

    q = _root(balance)
    xhat2, ubar, u = command(q)
    error = (ubar - n2 * (xhat2 - v)) / n1 + q
    return Sliding(v, float(error), float(q), float(xhat2), float(u))


def _root(balance) -> float:
    """Return the q [rad] where balance(q) = 0, bracketed outwards from 0."""
    if balance(0.0) == 0.0:
        return 0.0
    width = 1e-9
    for _ in range(MAX_BRACKET):
        for lo, hi in ((-width, 0.0), (0.0, width)):
            if balance(lo) * balance(hi) <= 0.0:
                return brentq(balance, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        width *= 2.0
    raise ModelError('no steady state along the ramp: the torques do not balance for any '
                     'observer error')
