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


@njit(cache=True)
def torque_gradient(comp, xi, p, out):
    """du/dxi in branch ``comp``, shape (4,)."""
    df_dv, df_dw = friction.branch_slopes(comp, xi[3], p)
    out[0] = 0.0
    out[1] = 0.0
    out[2] = p[N1] * (1.0 + df_dw)
    out[3] = p[N2] * (1.0 + df_dw) + df_dv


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
def jac(mode, xi, p, out):
    """Jacobian of rhs in ``mode``, written into out (4, 4)."""
    arm, comp = mode // N_BRANCHES, mode % N_BRANCHES
    df_dv, df_dw = friction.branch_slopes(comp, xi[3], p)
    da_dx2, da_du = plant.acceleration_slopes(arm, xi[1], p)
    out[:, :] = 0.0
    out[0, 1] = 1.0
    out[1, 1] = da_dx2
    out[1, 2] = da_du * p[N1] * (1.0 + df_dw)            # du/dxhat1
    out[1, 3] = da_du * (p[N2] * (1.0 + df_dw) + df_dv)  # du/dxhat2
    out[2, 0] = p[L1]
    out[2, 2] = -p[L1]
    out[2, 3] = 1.0
    out[3, 0] = p[L2]
    out[3, 2] = p[N1] / p[J] - p[L2]
    out[3, 3] = (p[N2] - p[D]) / p[J]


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
        torque_gradient(mode % N_BRANCHES, xi, p, out)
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
