"""The arm on its own: J dx2/dt = u - D x2 - f(x2, u), dx1/dt = x2.

State x = [x1 (rad), x2 (rad/s)], shape (2,). Used with the torque u held
constant (one controller sample), ``p`` is ``plant_parameters(params, u)``:
[J, D, Fc, Fs, vs, eta, u]. The mode is the friction branch of
:mod:`friction_arm.model.friction`.
"""

import numpy as np
from numba import njit

from . import friction
from .friction import D, J

U = 6
N_STATES = 2
N_MODES = friction.N_MODES
N_GUARDS = friction.N_GUARDS
REQUIRED_SIGN = friction.REQUIRED_SIGN
NO_SIDES = np.zeros(N_GUARDS, dtype=np.int8)


def plant_parameters(params, u: float) -> np.ndarray:
    """Kernel parameter array for ArmParams ``params`` and held torque u [N m]."""
    return np.append(params.as_array(), float(u))


@njit(cache=True, inline="always")
def acceleration(mode, x2, u, p):
    """dx2/dt [rad/s^2] in friction branch ``mode`` under torque u."""
    return (u - p[D] * x2 - friction.branch(mode, x2, u, p)) / p[J]


@njit(cache=True, inline="always")
def acceleration_slopes(mode, x2, p):
    """(d accel/d x2, d accel/d u) in branch ``mode``."""
    df_dv, df_dw = friction.branch_slopes(mode, x2, p)
    return -(p[D] + df_dv) / p[J], (1.0 - df_dw) / p[J]


@njit(cache=True, inline="always")
def rhs(mode, x, p, out):
    out[0] = x[1]
    out[1] = acceleration(mode, x[1], p[U], p)


@njit(cache=True, inline="always")
def tangent(mode, y, p, out):
    """dPhi/dt = Df(x) Phi for y = [x, vec(Phi)] (Phi (2, 2) row-major); writes out[2:6]."""
    da_dx2 = acceleration_slopes(mode, y[1], p)[0]
    for j in range(2):
        out[2 + j] = y[4 + j]
        out[4 + j] = da_dx2 * y[4 + j]


@njit(cache=True, inline="always")
def guards(mode, x, p, out):
    friction.guard_values(x[1], p[U], p, out)


@njit(cache=True)
def guard_grad(mode, x, p, k, out):
    out[:] = 0.0
    if k < 2:
        out[1] = 1.0


@njit(cache=True)
def classify(x, p, k, sign, prev, near):
    """Mode at x after guard k (none if k < 0) was crossed to ``sign``.

    Guards within ``near`` of zero keep the side mode ``prev`` (none if < 0)
    required; see :func:`friction.sides`.
    """
    g = np.empty(N_GUARDS)
    friction.guard_values(x[1], p[U], p, g)
    keep = REQUIRED_SIGN[prev] if prev >= 0 else NO_SIDES
    return friction.mode_from_signs(friction.sides(g, k, sign, keep, near))


@njit(cache=True)
def mode_at(x, p):
    """Mode of a state seen afresh (boundaries count as inside the bands)."""
    return classify(x, p, -1, 0.0, -1, 0.0)
