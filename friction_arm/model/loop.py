"""
The observer-based closed loop: the one place its vector field lives.

State xi = [x1, x2, xhat1, xhat2] (rad, rad/s, rad, rad/s), shape (4,), at time t
[s]. ``p`` is the vector of :mod:`friction_arm.model.layout`: the true arm and its
effects, the controller's model (DESIGN), whether it compensates, the gains and
the reference x_d(t) = (y_d, dy_d/dt) the loop regulates to.

    ubar = N (xhat - x_d(t)),  fhat = f_switch(xhat2, ubar) (design model; 0 without
                                                             compensation)
    u = ubar + fhat,  w = u + effect torques(x1)
    dx1 = x2,  dx2 = acceleration of the arm under w     (model.plant)
    dxhat = (A - L C) xhat + B ubar + L x1           (since u - fhat = ubar)

Time enters only through the reference, and only additively in ubar: the
Jacobian (``tangent``) and the gradients of the switching functions
(``guard_grad``) do not depend on it. They are the derivatives at a fixed
time, which is all the saltation matrix needs while the reference holds (a
set point: the switching functions do not move in time), the only case in
which the package integrates the Jacobian.

A and B of the observer are the design model's. A mode is ``N_BRANCHES *
plant + comp``: the friction branch of the arm and that of the compensation.
The eight switching functions are the arm's four (v = x2, w) followed by the
compensation's four (v = xhat2, w = ubar).

As a system for :func:`friction_arm.sim.integrator.integrate` this module
provides rhs, tangent, guards, guard_grad, classify and REQUIRED_SIGN (the hot
ones with ``with_effects``, see :mod:`friction_arm.model.plant`). Python
callers have the kernels :func:`field`, :func:`mode_at` and :func:`command`
(at a held set point any t will do: pass 0).
"""

import numpy as np

from . import effects, friction, plant
from .friction import D, J
from .friction import N_GUARDS as _G
from .jit import allocating, jitable, kernel
from .layout import COMPENSATE, DESIGN, L1, L2, N1, N2, REF_C0, REF_C1, REF_C2, REF_C3, REF_T

N_STATES = 4
N_BRANCHES = friction.N_MODES
N_MODES = N_BRANCHES * N_BRANCHES
N_GUARDS = 2 * _G
REQUIRED_SIGN = np.array(
    [np.concatenate((friction.REQUIRED_SIGN[m // N_BRANCHES],
                     friction.REQUIRED_SIGN[m % N_BRANCHES]))
     for m in range(N_MODES)], dtype=np.int8)
NO_SIDES = np.zeros(N_GUARDS, dtype=np.int8)


def mode_name(mode: int) -> str:
    """'arm/compensation' branch names, e.g. 'slip+/stick'."""
    return f'{friction.MODE_NAMES[mode // N_BRANCHES]}/{friction.MODE_NAMES[mode % N_BRANCHES]}'


GUARD_NAMES = ('x2=+eta', 'x2=-eta', 'u=+Fs', 'u=-Fs',
               'xhat2=+eta', 'xhat2=-eta', 'ubar=+Fs', 'ubar=-Fs')


@jitable
def reference(t, p):
    """
    Return (y_d [rad], dy_d/dt [rad/s]), the reference at time t [s].

    The cubic piece of ``p`` (layout.REF_T ... REF_C3): a set point is c0 alone.
    """
    s = t - p[REF_T]
    y = p[REF_C0] + s * (p[REF_C1] + s * (p[REF_C2] + s * p[REF_C3]))
    return y, p[REF_C1] + s * (2.0 * p[REF_C2] + 3.0 * s * p[REF_C3])


@jitable
def nominal_control(t, xi, p):
    """Return the nominal control ubar = N (xhat - x_d(t)) [N m]."""
    y, v = reference(t, p)
    return p[N1] * (xi[2] - y) + p[N2] * (xi[3] - v)


@jitable
def torque(comp, ubar, xi, p):
    """Return the command u = ubar + fhat [N m] of ``ubar``, the compensation in ``comp``."""
    return ubar + p[COMPENSATE] * friction.branch(comp, xi[3], ubar, p, DESIGN)


@jitable
def torque_slopes(comp, xi, p):
    """(du/dxhat1, du/dxhat2) in branch ``comp``; u does not depend on x1, x2."""
    df_dv, df_dw = friction.branch_slopes(comp, xi[3], p, DESIGN)
    c = p[COMPENSATE]
    return p[N1] * (1.0 + c * df_dw), p[N2] * (1.0 + c * df_dw) + c * df_dv


@jitable
def rhs(mode, t, xi, p, out, with_effects):
    arm, comp = mode // N_BRANCHES, mode % N_BRANCHES
    ubar = nominal_control(t, xi, p)
    w = plant.torque_on_arm(xi[0], torque(comp, ubar, xi, p), p, with_effects)
    err = xi[0] - xi[2]
    out[0] = xi[1]
    out[1] = plant.acceleration(arm, xi[0], xi[1], w, p, with_effects)
    out[2] = xi[3] + p[L1] * err
    out[3] = (ubar - p[DESIGN + D] * xi[3]) / p[DESIGN + J] + p[L2] * err


@jitable
def tangent(mode, y, p, out, with_effects):
    """
    Evaluate the variational equation dPhi/dt = Df(xi) Phi in ``mode``.

    y = [xi, vec(Phi)] with Phi (4, 4) row-major after the state; writes
    vec(dPhi/dt) into out[4:20]. The Jacobian Df is applied row by row with
    its zeros left out:

        row x1:    Phi[x2]
        row x2:    da/dx2 Phi[x2] + da/dw (du/dxhat1 Phi[xhat1] + du/dxhat2 Phi[xhat2]
                   + dw/dx1 Phi[x1])   (dw/dx1: the effect torques, often zero)
        row xhat1: l1 (Phi[x1] - Phi[xhat1]) + Phi[xhat2]
        row xhat2: l2 Phi[x1] + (n1/J - l2) Phi[xhat1] + (n2 - D)/J Phi[xhat2]

    (J and D of the last row are the design model's.)
    """
    arm, comp = mode // N_BRANCHES, mode % N_BRANCHES
    du1, du2 = torque_slopes(comp, y, p)
    da_dx2, da_du, da_dx1 = plant.acceleration_slopes(arm, y[0], y[1], p, with_effects)
    u1, u2 = da_du * du1, da_du * du2              # d accel / d xhat1, d xhat2
    o1 = p[N1] / p[DESIGN + J] - p[L2]
    o2 = (p[N2] - p[DESIGN + D]) / p[DESIGN + J]
    for j in range(4):
        phi0, phi1, phi2, phi3 = y[4 + j], y[8 + j], y[12 + j], y[16 + j]
        out[4 + j] = phi1
        out[8 + j] = da_dx1 * phi0 + da_dx2 * phi1 + u1 * phi2 + u2 * phi3
        out[12 + j] = p[L1] * (phi0 - phi2) + phi3
        out[16 + j] = p[L2] * phi0 + o1 * phi2 + o2 * phi3


@jitable
def guards(mode, t, xi, p, out, with_effects):
    comp = mode % N_BRANCHES
    ubar = nominal_control(t, xi, p)
    w = plant.torque_on_arm(xi[0], torque(comp, ubar, xi, p), p, with_effects)
    plant.arm_guards(xi[0], xi[1], w, p, out, 0, with_effects)
    friction.guard_values(xi[3], ubar, p, DESIGN, out, _G)


@jitable
def guard_grad(mode, xi, p, k, out):
    """Gradient of switching function k in ``mode``, shape (4,)."""
    out[:] = 0.0
    if k < 2:
        out[1] = 1.0
    elif k < 4:
        out[2], out[3] = torque_slopes(mode % N_BRANCHES, xi, p)
        if effects.moves_with_angle(p):
            out[0] = plant.stick_guard_slope(k, xi[0], p)
    elif k < 6:
        out[3] = 1.0
    else:
        out[2] = p[N1]
        out[3] = p[N2]


@allocating
def classify(t, xi, p, k, sign, prev, near):
    """
    Mode at (t, xi) after switching function k (none if k < 0) was crossed to ``sign``.

    Functions within ``near`` of zero keep the side mode ``prev`` (none if
    < 0) required; see :func:`friction.sides`. The compensation branch is
    found first, since u and so the arm's switching functions depend on it.
    """
    keep = REQUIRED_SIGN[prev] if prev >= 0 else NO_SIDES
    g = np.empty(_G)
    ubar = nominal_control(t, xi, p)
    friction.guard_values(xi[3], ubar, p, DESIGN, g, 0)
    comp = friction.mode_from_signs(friction.sides(g, k - _G, sign, keep[_G:], near))
    plant.arm_guards(xi[0], xi[1], plant.torque_on_arm(xi[0], torque(comp, ubar, xi, p), p, True),
                     p, g, 0, True)
    arm = friction.mode_from_signs(friction.sides(g, k if k < _G else -1, sign, keep[:_G], near))
    return N_BRANCHES * arm + comp


@kernel
def mode_at(t, xi, p):
    """Mode of a state at time t [s] seen afresh (boundaries count as inside the bands)."""
    return classify(t, xi, p, -1, 0.0, -1, 0.0)


@kernel
def mode_after(t, xi, p, prev, near):
    """
    Mode at (t, xi) where the reference changed its piece, the mode before being ``prev``.

    Switching functions within ``near`` of zero keep the side ``prev`` required
    (:func:`classify`): a state on a surface stays on the side it came from.
    """
    return classify(t, xi, p, -1, 0.0, prev, near)


@kernel
def field(mode, t, xi, p, out):
    """Write the vector field at (t [s], xi (4,)) in ``mode`` into out (4,), effects included."""
    rhs(mode, t, xi, p, out, True)


@kernel
def command(t, xi, p):
    """Return the command u [N m] at (t, xi), the compensation in the branch the state selects."""
    ubar = nominal_control(t, xi, p)
    return ubar + p[COMPENSATE] * friction.switch_friction(xi[3], ubar, p, DESIGN)
