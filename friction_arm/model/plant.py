"""
The arm: J dx2/dt = w - D x2 - f(x2, w), dx1/dt = x2, with w = u + effect torques.

State x = [x1 (rad), x2 (rad/s)], shape (2,). The arm's dynamics live here
once: the closed loop (:mod:`friction_arm.model.loop`) calls
:func:`torque_on_arm`, :func:`acceleration` and :func:`acceleration_slopes`
for its first two states. ``p`` is the vector of
:mod:`friction_arm.model.layout`; the arm reads its block ``ARM`` and the
effects (:mod:`friction_arm.model.effects`), and, used alone with the torque
u held over one controller sample, reads u at ``U``. The mode is the
friction branch of :mod:`friction_arm.model.friction`.

As a system for :func:`friction_arm.sim.integrator.integrate` this module
provides rhs, tangent, guards, guard_grad, classify and REQUIRED_SIGN. The
hot ones (rhs, tangent, guards) take ``with_effects``, a compile-time
constant of the integrator's dispatch: False leaves the effect terms out of
the compiled code (the slots are all zero then anyway), which keeps the
nominal loop as fast as it was without effects.
"""

from numba import njit
import numpy as np

from . import effects, friction
from .friction import D, J
from .layout import ARM, U

N_STATES = 2
N_MODES = friction.N_MODES
N_GUARDS = friction.N_GUARDS
REQUIRED_SIGN = friction.REQUIRED_SIGN
NO_SIDES = np.zeros(N_GUARDS, dtype=np.int8)


@njit(cache=True, inline='always')
def torque_on_arm(x1, u, p, with_effects):
    """
    Return w [N m], the command u plus the effect torques at angle x1.

    Without effects, w is u alone.
    """
    return effects.torque(x1, u, p) if with_effects else u


@njit(cache=True, inline='always')
def acceleration(mode, x2, w, p, with_effects):
    """dx2/dt [rad/s^2] in friction branch ``mode`` under the torque w on the arm."""
    a = (w - p[ARM + D] * x2 - friction.branch(mode, x2, w, p, ARM)) / p[ARM + J]
    if with_effects and effects.changes_friction(p):
        a -= effects.friction_change(mode, x2, p)[0] / p[ARM + J]
    return a


@njit(cache=True, inline='always')
def acceleration_slopes(mode, x2, p, with_effects):
    """(d accel/d x2, d accel/d w) in branch ``mode``."""
    df_dv, df_dw = friction.branch_slopes(mode, x2, p, ARM)
    da_dx2 = -(p[ARM + D] + df_dv) / p[ARM + J]
    if with_effects and effects.changes_friction(p):
        da_dx2 -= effects.friction_change(mode, x2, p)[1] / p[ARM + J]
    return da_dx2, (1.0 - df_dw) / p[ARM + J]


@njit(cache=True, inline='always')
def rhs(mode, x, p, out, with_effects):
    out[0] = x[1]
    out[1] = acceleration(mode, x[1], torque_on_arm(x[0], p[U], p, with_effects), p,
                          with_effects)


@njit(cache=True, inline='always')
def tangent(mode, y, p, out, with_effects):
    """dPhi/dt = Df(x) Phi for y = [x, vec(Phi)] (Phi (2, 2) row-major); writes out[2:6]."""
    da_dx2, da_dw = acceleration_slopes(mode, y[1], p, with_effects)
    for j in range(2):
        out[2 + j] = y[4 + j]
        out[4 + j] = da_dx2 * y[4 + j]
    if with_effects and effects.moves_with_angle(p):
        da_dx1 = da_dw * effects.torque_slope(y[0], p)
        for j in range(2):
            out[4 + j] += da_dx1 * y[2 + j]


@njit(cache=True, inline='always')
def guards(mode, x, p, out, with_effects):
    friction.guard_values(x[1], torque_on_arm(x[0], p[U], p, with_effects), p, ARM, out, 0)


@njit(cache=True)
def guard_grad(mode, x, p, k, out):
    out[:] = 0.0
    if k < 2:
        out[1] = 1.0
    elif effects.moves_with_angle(p):
        out[0] = effects.torque_slope(x[0], p)


@njit(cache=True)
def classify(x, p, k, sign, prev, near):
    """
    Mode at x after guard k (none if k < 0) was crossed to ``sign``.

    Guards within ``near`` of zero keep the side mode ``prev`` (none if < 0)
    required; see :func:`friction.sides`.
    """
    g = np.empty(N_GUARDS)
    friction.guard_values(x[1], torque_on_arm(x[0], p[U], p, True), p, ARM, g, 0)
    keep = REQUIRED_SIGN[prev] if prev >= 0 else NO_SIDES
    return friction.mode_from_signs(friction.sides(g, k, sign, keep, near))


@njit(cache=True)
def mode_at(x, p):
    """Mode of a state seen afresh (boundaries count as inside the bands)."""
    return classify(x, p, -1, 0.0, -1, 0.0)
