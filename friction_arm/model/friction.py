"""
The switch friction law (Leine) with its Stribeck curve: the one place it lives.

The same law serves the arm and the compensation: the arm's friction is
``switch_friction(x2, u)``, the controller's estimate ``switch_friction(xhat2, ubar)``
(the switch model with ubar in the role of u). ``switch_friction`` is a kernel
(:mod:`friction_arm.model.jit`); the rest are compiled into the kernels that call
them, and plain Python may call them too. ``p`` is a kernel parameter vector
and ``b`` the start of the block [J, D, Fc, Fs, vs, eta] the law reads in it
(:mod:`friction_arm.model.layout`: ``ARM`` for the true arm, ``DESIGN`` for
the controller's model; ``ArmParams.as_array()`` with b = 0 on its own).

The law has five smooth branches, the *modes* of one friction element:

    SLIP_NEG  v < -eta            f = -g(v)
    STICK     |v| <= eta, |w| <= Fs  f = w
    SLIP_POS  v > eta             f = g(v)
    BREAK_NEG |v| <= eta, w < -Fs    f = -Fs
    BREAK_POS |v| <= eta, w > Fs     f = Fs

Its four switching functions, in this order, are v - eta, v + eta, w - Fs, w + Fs;
``REQUIRED_SIGN[mode]`` holds the sign each must keep in that mode (0: not watched).
"""

import numpy as np

from .jit import allocating, jitable, kernel

J, D, FC, FS, VS, ETA = range(6)      # offsets inside a parameter block
SLIP_NEG, STICK, SLIP_POS, BREAK_NEG, BREAK_POS = range(5)
N_MODES = 5
N_GUARDS = 4
MODE_NAMES = ('slip-', 'stick', 'slip+', 'break-', 'break+')
GUARD_NAMES = ('v=+eta', 'v=-eta', 'w=+Fs', 'w=-Fs')

REQUIRED_SIGN = np.array([
    [0, -1, 0, 0],      # SLIP_NEG: v + eta < 0
    [-1, 1, -1, 1],     # STICK
    [1, 0, 0, 0],       # SLIP_POS: v - eta > 0
    [-1, 1, 0, -1],     # BREAK_NEG: in the band, w + Fs < 0
    [-1, 1, 1, 0],      # BREAK_POS: in the band, w - Fs > 0
], dtype=np.int8)


@jitable
def stribeck(v, p, b):
    """
    g(v) = Fc + (Fs - Fc) exp(-(v/vs)^2) [N m] for velocity v [rad/s].

    In plain Python v may be an array (np.exp), for a whole grid at once.
    """
    return p[b + FC] + (p[b + FS] - p[b + FC]) * np.exp(-(v / p[b + VS]) ** 2)


@jitable
def stribeck_slope(v, p, b):
    """dg/dv [N m s/rad]."""
    return (-2.0 * v / p[b + VS] ** 2 * (p[b + FS] - p[b + FC])
            * np.exp(-(v / p[b + VS]) ** 2))


@jitable
def mode_of(v, w, p, b):
    """
    Return the branch of the law at velocity v and input torque w.

    Boundaries count as inside the band.
    """
    if v > p[b + ETA]:
        return SLIP_POS
    if v < -p[b + ETA]:
        return SLIP_NEG
    if w > p[b + FS]:
        return BREAK_POS
    if w < -p[b + FS]:
        return BREAK_NEG
    return STICK


@jitable
def branch(mode, v, w, p, b):
    """Friction torque [N m] of one branch, extended smoothly beyond its region."""
    if mode == SLIP_POS:
        return stribeck(v, p, b)
    if mode == SLIP_NEG:
        return -stribeck(v, p, b)
    if mode == STICK:
        return w
    if mode == BREAK_POS:
        return p[b + FS]
    return -p[b + FS]


@jitable
def branch_slopes(mode, v, p, b):
    """(df/dv, df/dw) of one branch."""
    if mode == SLIP_POS:
        return stribeck_slope(v, p, b), 0.0
    if mode == SLIP_NEG:
        return -stribeck_slope(v, p, b), 0.0
    if mode == STICK:
        return 0.0, 1.0
    return 0.0, 0.0


@kernel
def switch_friction(v, w, p, b):
    """Evaluate the switch model f(v, w) [N m], the branch that the state selects."""
    return branch(mode_of(v, w, p, b), v, w, p, b)


@jitable
def guard_values(v, w, p, b, out, start):
    """Write the four switching functions at (v, w) into out[start:start + 4]."""
    out[start] = v - p[b + ETA]
    out[start + 1] = v + p[b + ETA]
    out[start + 2] = w - p[b + FS]
    out[start + 3] = w + p[b + FS]


@allocating
def sides(g, k, sign, keep, near):
    """
    Signs of the switching functions g, as classification should read them.

    Function k (none if k < 0) has just been crossed and takes ``sign``; any
    other within ``near`` of zero stays on the side ``keep`` requires (the
    REQUIRED_SIGN row of the mode before, 0 where it did not watch), so that
    two functions crossing at one instant are taken one after the other
    rather than flipping back and forth.
    """
    s = np.sign(g)
    for j in range(g.size):
        if keep[j] != 0 and abs(g[j]) <= near:
            s[j] = keep[j]
    if k >= 0:
        s[k] = sign
    return s


@jitable
def mode_from_signs(signs):
    """Branch from the signs of the four switching functions (0 counts as inside)."""
    if signs[0] > 0:
        return SLIP_POS
    if signs[1] < 0:
        return SLIP_NEG
    if signs[2] > 0:
        return BREAK_POS
    if signs[3] < 0:
        return BREAK_NEG
    return STICK
