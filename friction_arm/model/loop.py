"""The observer-based closed loop: the one place its vector field lives.

State xi = [x1, x2, xhat1, xhat2] (rad, rad/s, rad, rad/s), shape (4,).
``p`` is ``loop_parameters(params, gains)``: [J, D, Fc, Fs, vs, eta, n1, n2, l1, l2].

    ubar = N xhat,  fhat = f_switch(xhat2, ubar),  u = ubar + fhat
    dx1 = x2,  J dx2 = u - D x2 - f_switch(x2, u)
    dxhat = (A - L C) xhat + B ubar + L x1           (since u - fhat = ubar)

A mode is ``N_BRANCHES * plant + comp``: the friction branch of the arm and
that of the compensation. The eight switching functions are the arm's four
(v = x2, w = u) followed by the compensation's four (v = xhat2, w = ubar).
"""

import numpy as np
from numba import njit

from . import friction, plant
from .friction import D, J, N_GUARDS as _G

N1, N2, L1, L2 = 6, 7, 8, 9
N_STATES = 4
N_BRANCHES = friction.N_MODES
N_MODES = N_BRANCHES * N_BRANCHES
N_GUARDS = 2 * _G
REQUIRED_SIGN = np.array(
    [np.concatenate((friction.REQUIRED_SIGN[m // N_BRANCHES], friction.REQUIRED_SIGN[m % N_BRANCHES]))
     for m in range(N_MODES)], dtype=np.int8)
NO_SIDES = np.zeros(N_GUARDS, dtype=np.int8)


def loop_parameters(params, gains) -> np.ndarray:
    """Kernel parameter array for ArmParams ``params`` and Gains ``gains``."""
    return np.concatenate((params.as_array(), gains.as_array()))


def mode_name(mode: int) -> str:
    """'arm/compensation' branch names, e.g. 'slip+/stick'."""
    return f"{friction.MODE_NAMES[mode // N_BRANCHES]}/{friction.MODE_NAMES[mode % N_BRANCHES]}"


GUARD_NAMES = ("x2=+eta", "x2=-eta", "u=+Fs", "u=-Fs",
               "xhat2=+eta", "xhat2=-eta", "ubar=+Fs", "ubar=-Fs")


@njit(cache=True, inline="always")
def nominal_control(xi, p):
    """ubar = N xhat [N m]."""
    return p[N1] * xi[2] + p[N2] * xi[3]


@njit(cache=True, inline="always")
def torque(comp, xi, p):
    """u = ubar + fhat [N m] with the compensation in branch ``comp``."""
    ubar = nominal_control(xi, p)
    return ubar + friction.branch(comp, xi[3], ubar, p)


@njit(cache=True, inline="always")
def torque_slopes(comp, xi, p):
    """(du/dxhat1, du/dxhat2) in branch ``comp``; u does not depend on x1, x2."""
    df_dv, df_dw = friction.branch_slopes(comp, xi[3], p)
    return p[N1] * (1.0 + df_dw), p[N2] * (1.0 + df_dw) + df_dv


@njit(cache=True, inline="always")
def rhs(mode, xi, p, out):
    arm, comp = mode // N_BRANCHES, mode % N_BRANCHES
    u = torque(comp, xi, p)
    err = xi[0] - xi[2]
    out[0] = xi[1]
    out[1] = plant.acceleration(arm, xi[1], u, p)
    out[2] = xi[3] + p[L1] * err
    out[3] = (nominal_control(xi, p) - p[D] * xi[3]) / p[J] + p[L2] * err


@njit(cache=True, inline="always")
def tangent(mode, y, p, out):
    """The variational equation dPhi/dt = Df(xi) Phi in ``mode``.

    y = [xi, vec(Phi)] with Phi (4, 4) row-major after the state; writes
    vec(dPhi/dt) into out[4:20]. The Jacobian Df is applied row by row with
    its zeros left out:

        row x1:    Phi[x2]
        row x2:    da/dx2 Phi[x2] + da/du (du/dxhat1 Phi[xhat1] + du/dxhat2 Phi[xhat2])
        row xhat1: l1 (Phi[x1] - Phi[xhat1]) + Phi[xhat2]
        row xhat2: l2 Phi[x1] + (n1/J - l2) Phi[xhat1] + (n2 - D)/J Phi[xhat2]
    """
    arm, comp = mode // N_BRANCHES, mode % N_BRANCHES
    du1, du2 = torque_slopes(comp, y, p)
    da_dx2, da_du = plant.acceleration_slopes(arm, y[1], p)
    u1, u2 = da_du * du1, da_du * du2              # d accel / d xhat1, d xhat2
    o1 = p[N1] / p[J] - p[L2]
    o2 = (p[N2] - p[D]) / p[J]
    for j in range(4):
        phi0, phi1, phi2, phi3 = y[4 + j], y[8 + j], y[12 + j], y[16 + j]
        out[4 + j] = phi1
        out[8 + j] = da_dx2 * phi1 + u1 * phi2 + u2 * phi3
        out[12 + j] = p[L1] * (phi0 - phi2) + phi3
        out[16 + j] = p[L2] * phi0 + o1 * phi2 + o2 * phi3


@njit(cache=True, inline="always")
def guards(mode, xi, p, out):
    comp = mode % N_BRANCHES
    friction.guard_values(xi[1], torque(comp, xi, p), p, out, 0)
    friction.guard_values(xi[3], nominal_control(xi, p), p, out, _G)


@njit(cache=True)
def guard_grad(mode, xi, p, k, out):
    """Gradient of switching function k in ``mode``, shape (4,)."""
    out[:] = 0.0
    if k < 2:
        out[1] = 1.0
    elif k < 4:
        out[2], out[3] = torque_slopes(mode % N_BRANCHES, xi, p)
    elif k < 6:
        out[3] = 1.0
    else:
        out[2] = p[N1]
        out[3] = p[N2]


@njit(cache=True)
def classify(xi, p, k, sign, prev, near):
    """Mode at xi after switching function k (none if k < 0) was crossed to ``sign``.

    Functions within ``near`` of zero keep the side mode ``prev`` (none if
    < 0) required; see :func:`friction.sides`. The compensation branch is
    found first, since u and so the arm's switching functions depend on it.
    """
    keep = REQUIRED_SIGN[prev] if prev >= 0 else NO_SIDES
    g = np.empty(_G)
    friction.guard_values(xi[3], nominal_control(xi, p), p, g)
    comp = friction.mode_from_signs(friction.sides(g, k - _G, sign, keep[_G:], near))
    friction.guard_values(xi[1], torque(comp, xi, p), p, g)
    arm = friction.mode_from_signs(friction.sides(g, k if k < _G else -1, sign, keep[:_G], near))
    return N_BRANCHES * arm + comp


@njit(cache=True)
def mode_at(xi, p):
    """Mode of a state seen afresh (boundaries count as inside the bands)."""
    return classify(xi, p, -1, 0.0, -1, 0.0)
