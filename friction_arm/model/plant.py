"""
The arm: J dx2/dt = w - D x2 - f(x2, w), dx1/dt = x2, with w = u + effect torques.

State x = [x1 (rad), x2 (rad/s)], shape (2,). The arm's dynamics live here
once: the closed loop (:mod:`friction_arm.model.loop`) calls
:func:`torque_on_arm`, :func:`acceleration`, :func:`acceleration_slopes`,
:func:`arm_guards` and :func:`stick_guard_slope` for its first two states. ``p`` is the vector of
:mod:`friction_arm.model.layout`; the arm reads its block ``ARM`` and the
effects (:mod:`friction_arm.model.effects`), and, used alone with the torque
u held over one controller sample, reads u at ``U``. The mode is the
friction branch of :mod:`friction_arm.model.friction`.

As a system for :func:`friction_arm.sim.integrator.integrate` this module
provides rhs, tangent, guards, guard_grad, classify and REQUIRED_SIGN. The
hot ones (rhs, tangent, guards) take ``with_effects``: False skips the
effect terms (the slots are all zero then anyway, so the result is the
same), which keeps the nominal loop as fast as the switch law alone; the
integrator sets it once per run from ``p``. The arm alone is autonomous: its
functions take the time t [s] as every system's do, and ignore it.
"""

import numpy as np

from . import effects, friction
from .friction import D, J
from .jit import allocating, jitable
from .layout import ARM, U

N_STATES = 2
N_MODES = friction.N_MODES
N_GUARDS = friction.N_GUARDS
REQUIRED_SIGN = friction.REQUIRED_SIGN
NO_SIDES = np.zeros(N_GUARDS, dtype=np.int8)


@jitable
def torque_on_arm(x1, u, p, with_effects):
    """
    Return w [N m], the command u plus the effect torques at angle x1.

    Without effects, w is u alone.
    """
    return effects.torque(x1, u, p) if with_effects else u


@jitable
def arm_friction(mode, x1, x2, w, p, with_effects):
    """(f [N m], df/dx2, df/dw, df/dx1) of the arm's friction in branch ``mode``."""
    if with_effects and effects.changes_friction(p):
        return effects.arm_friction(mode, x1, x2, w, p)
    df_dv, df_dw = friction.branch_slopes(mode, x2, p, ARM)
    return friction.branch(mode, x2, w, p, ARM), df_dv, df_dw, 0.0


@jitable
def acceleration(mode, x1, x2, w, p, with_effects):
    """dx2/dt [rad/s^2] in friction branch ``mode`` at angle x1 under the torque w on the arm."""
    f = arm_friction(mode, x1, x2, w, p, with_effects)[0]
    return (w - p[ARM + D] * x2 - f) / p[ARM + J]


@jitable
def acceleration_slopes(mode, x1, x2, p, with_effects):
    """
    (d accel/d x2, d accel/d w, d accel/d x1) in branch ``mode``.

    d accel/d x1 holds what the angle changes through the effect torques and
    the friction levels (zero without effects).
    """
    # the slopes of friction do not depend on w
    _, df_dv, df_dw, df_dx1 = arm_friction(mode, x1, x2, 0.0, p, with_effects)
    da_dw = (1.0 - df_dw) / p[ARM + J]
    da_dx1 = 0.0
    if with_effects and effects.moves_with_angle(p):
        da_dx1 = da_dw * effects.torque_slope(x1, p) - df_dx1 / p[ARM + J]
    return -(p[ARM + D] + df_dv) / p[ARM + J], da_dw, da_dx1


@jitable
def rhs(mode, t, x, p, out, with_effects):
    out[0] = x[1]
    out[1] = acceleration(mode, x[0], x[1], torque_on_arm(x[0], p[U], p, with_effects), p,
                          with_effects)


@jitable
def tangent(mode, y, p, out, with_effects):
    """dPhi/dt = Df(x) Phi for y = [x, vec(Phi)] (Phi (2, 2) row-major); writes out[2:6]."""
    da_dx2, _, da_dx1 = acceleration_slopes(mode, y[0], y[1], p, with_effects)
    for j in range(2):
        out[2 + j] = y[4 + j]
        out[4 + j] = da_dx2 * y[4 + j] + da_dx1 * y[2 + j]


@jitable
def arm_guards(x1, x2, w, p, out, start, with_effects):
    """
    Write the arm's four switching functions into out[start:start + 4].

    Those of the friction law (:func:`friction.guard_values`), with the
    stick band -Fs- <= w <= Fs+ the effects give at angle x1 [rad].
    """
    friction.guard_values(x2, w, p, ARM, out, start)
    if with_effects and effects.changes_statics(p):
        fs_pos, fs_neg, _, _ = effects.static_levels(x1, p)
        out[start + 2] = w - fs_pos
        out[start + 3] = w + fs_neg


@jitable
def stick_guard_slope(k, x1, p):
    """d/dx1 of the arm's switching function k (2: w - Fs+, 3: w + Fs-) [N m/rad]."""
    _, _, dfs_pos, dfs_neg = effects.static_levels(x1, p)
    return effects.torque_slope(x1, p) + (-dfs_pos if k == 2 else dfs_neg)


@jitable
def guards(mode, t, x, p, out, with_effects):
    arm_guards(x[0], x[1], torque_on_arm(x[0], p[U], p, with_effects), p, out, 0, with_effects)


@jitable
def guard_grad(mode, x, p, k, out):
    out[:] = 0.0
    if k < 2:
        out[1] = 1.0
    elif effects.moves_with_angle(p):
        out[0] = stick_guard_slope(k, x[0], p)


@allocating
def classify(t, x, p, k, sign, prev, near):
    """
    Mode at x after guard k (none if k < 0) was crossed to ``sign``.

    Guards within ``near`` of zero keep the side mode ``prev`` (none if < 0)
    required; see :func:`friction.sides`.
    """
    g = np.empty(N_GUARDS)
    arm_guards(x[0], x[1], torque_on_arm(x[0], p[U], p, True), p, g, 0, True)
    keep = REQUIRED_SIGN[prev] if prev >= 0 else NO_SIDES
    return friction.mode_from_signs(friction.sides(g, k, sign, keep, near))
