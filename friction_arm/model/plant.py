"""The arm on its own: J dx2/dt = u - D x2 - f(x2, u), dx1/dt = x2.

State x = [x1 (rad), x2 (rad/s)], shape (2,). Used with the torque u held
constant (one controller sample), ``p`` is ``plant_parameters(params, u)``:
[J, D, Fc, Fs, vs, eta, u, gravity, cogging amplitude, cogging wavenumber,
coulomb_negative]. The mode is the friction branch of
:mod:`friction_arm.model.friction`.

The last four entries are the optional physical effects of the true arm
(:mod:`friction_arm.model.effects`), all zero unless given: a torque
-gravity sin(x1) + amplitude sin(wavenumber x1) adds to u (so the torque w
that the friction law sees depends on x1), and for negative velocity the
Coulomb level is Fc + coulomb_negative. With them zero every function below
computes exactly what it did without them.
"""

import math

import numpy as np
from numba import njit

from . import friction
from .friction import D, J

U = 6
GRAVITY, COG_AMP, COG_K, FC_NEG = 7, 8, 9, 10      # effects (zero: off)
N_PARAMS = 11
N_STATES = 2
N_MODES = friction.N_MODES
N_GUARDS = friction.N_GUARDS
REQUIRED_SIGN = friction.REQUIRED_SIGN
NO_SIDES = np.zeros(N_GUARDS, dtype=np.int8)


def plant_parameters(params, u: float, effects=None) -> np.ndarray:
    """Kernel parameter array for ArmParams ``params``, held torque u [N m] and
    optional Effects ``effects`` (their kernel entries; zeros without)."""
    extra = effects.kernel_entries() if effects is not None else np.zeros(N_PARAMS - U - 1)
    return np.concatenate((params.as_array(), [float(u)], extra))


@njit(cache=True, inline="always")
def arm_torque(x, p):
    """w = u plus the position-dependent effect torques [N m]."""
    w = p[U]
    if p[GRAVITY] != 0.0:
        w -= p[GRAVITY] * math.sin(x[0])
    if p[COG_AMP] != 0.0:
        w += p[COG_AMP] * math.sin(p[COG_K] * x[0])
    return w


@njit(cache=True, inline="always")
def arm_torque_slope(x, p):
    """dw/dx1."""
    return -p[GRAVITY] * math.cos(x[0]) + p[COG_AMP] * p[COG_K] * math.cos(p[COG_K] * x[0])


@njit(cache=True, inline="always")
def asymmetry(mode, x2, p):
    """(extra friction, its slope d/dx2) of a negative-side Coulomb level Fc + coulomb_negative."""
    if mode != friction.SLIP_NEG or p[FC_NEG] == 0.0:
        return 0.0, 0.0
    e = math.exp(-(x2 / p[friction.VS]) ** 2)
    return -p[FC_NEG] * (1.0 - e), -p[FC_NEG] * 2.0 * x2 / p[friction.VS] ** 2 * e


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
    out[1] = acceleration(mode, x[1], arm_torque(x, p), p)
    if p[FC_NEG] != 0.0:
        out[1] -= asymmetry(mode, x[1], p)[0] / p[J]


@njit(cache=True, inline="always")
def tangent(mode, y, p, out):
    """dPhi/dt = Df(x) Phi for y = [x, vec(Phi)] (Phi (2, 2) row-major); writes out[2:6]."""
    da_dx2, da_dw = acceleration_slopes(mode, y[1], p)
    if p[FC_NEG] != 0.0:
        da_dx2 -= asymmetry(mode, y[1], p)[1] / p[J]
    for j in range(2):
        out[2 + j] = y[4 + j]
        out[4 + j] = da_dx2 * y[4 + j]
    if p[GRAVITY] != 0.0 or p[COG_AMP] != 0.0:
        da_dx1 = da_dw * arm_torque_slope(y, p)
        for j in range(2):
            out[4 + j] += da_dx1 * y[2 + j]


@njit(cache=True, inline="always")
def guards(mode, x, p, out):
    friction.guard_values(x[1], arm_torque(x, p), p, out)


@njit(cache=True)
def guard_grad(mode, x, p, k, out):
    out[:] = 0.0
    if k < 2:
        out[1] = 1.0
    elif p[GRAVITY] != 0.0 or p[COG_AMP] != 0.0:
        out[0] = arm_torque_slope(x, p)


@njit(cache=True)
def classify(x, p, k, sign, prev, near):
    """Mode at x after guard k (none if k < 0) was crossed to ``sign``.

    Guards within ``near`` of zero keep the side mode ``prev`` (none if < 0)
    required; see :func:`friction.sides`.
    """
    g = np.empty(N_GUARDS)
    friction.guard_values(x[1], arm_torque(x, p), p, g)
    keep = REQUIRED_SIGN[prev] if prev >= 0 else NO_SIDES
    return friction.mode_from_signs(friction.sides(g, k, sign, keep, near))


@njit(cache=True)
def mode_at(x, p):
    """Mode of a state seen afresh (boundaries count as inside the bands)."""
    return classify(x, p, -1, 0.0, -1, 0.0)
