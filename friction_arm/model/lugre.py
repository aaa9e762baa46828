"""
Frictional memory: the arm with LuGre friction (bristles), the one place it lives.

With ``bristle_stiffness`` sigma0 > 0 (:mod:`friction_arm.model.effects`)
the arm's friction is not the switch law but the LuGre model (Canudas de
Wit et al. 1995): an internal state z [rad], the mean deflection of the
contact's bristles, with

    dz/dt = x2 - sigma0 |x2| z / g(x1, x2)
    f     = sigma0 z + sigma1 dz/dt          (viscous D x2 stays the arm's)
    J dx2/dt = w - D x2 - f

g is the arm's steady-sliding curve with every effect on the friction levels
(levels per direction, Stribeck exponent, ripple over the angle:
:func:`friction_arm.model.effects.curve`), so that in steady sliding
LuGre gives the switch law's friction; below break-away the arm is not stuck
but deflects like a spring (presliding: about w / sigma0 rad). The bristle
damping is sigma1 = 2 zeta sqrt(sigma0 J) with ``bristle_damping_ratio``
zeta (1: the arm critically damped on its bristles).

The flow is smooth but stiff (rates up to sigma0 |x2| / g and sigma1 / J),
so it is stepped by classical Runge-Kutta with steps of at most ``H`` and at
most half the inverse of those rates at the step's start (tested against
scipy's Radau). It has no switching surfaces, so the shooting method (built
on the switch law's saltation matrices) does not apply to it: the effect is
of kind ``sample`` and lives in the sampled arm (plant node, sampled loop,
replay).

State layout: s = [x1 (rad), x2 (rad/s), z (rad)], shape (3,).
"""

import math


from . import effects
from .effects import SIGMA0, ZETA
from .friction import D, ETA, J
from .jit import jitable, kernel
from .layout import ARM

H = 5e-6      # s, the largest Runge-Kutta step


@jitable
def bristle_damping(p):
    """sigma1 = 2 zeta sqrt(sigma0 J) [N m s/rad]."""
    return 2.0 * p[ZETA] * math.sqrt(p[SIGMA0] * p[ARM + J])


@jitable
def derivative(s, u, p, sigma1, out):
    """Write ds/dt of state s (3,) under command u [N m] into out (3,); sigma1: bristle_damping."""
    x1, x2, z = s[0], s[1], s[2]
    g = effects.curve(x1, abs(x2), 1.0 if x2 >= 0.0 else -1.0, p)[0]
    dz = x2 - p[SIGMA0] * abs(x2) * z / g
    f = p[SIGMA0] * z + sigma1 * dz
    out[0] = x2
    out[1] = (effects.torque(x1, u, p) - p[ARM + D] * x2 - f) / p[ARM + J]
    out[2] = dz


@jitable
def quasi_static_deflection(x1, x2, u, p):
    """
    Return z [rad] of an arm that has been at (x1, x2) under command u [N m] a while.

    Sliding (|x2| > eta): the steady deflection sign(x2) g / sigma0; at rest,
    the bristles carry the torque on the arm w, w / sigma0, up to the
    break-away level.
    """
    w = effects.torque(x1, u, p)
    if abs(x2) > p[ARM + ETA]:
        return math.copysign(effects.curve(x1, abs(x2), math.copysign(1.0, x2), p)[0],
                             x2) / p[SIGMA0]
    g = effects.curve(x1, 0.0, 1.0 if w >= 0.0 else -1.0, p)[0]
    return min(max(w, -g), g) / p[SIGMA0]


@kernel
def deflection_along(x1, x2, dt, p, out):
    """
    Write into out (n,) the bristles' deflection z [rad] along a measured motion.

    x1, x2 (n,): angle [rad] and velocity [rad/s] at samples dt [s] apart,
    the velocity held over each sample, for which the z equation is linear
    and solved exactly: z relaxes to sign(x2) g / sigma0 at the rate
    sigma0 |x2| / g. It starts at steady sliding (relaxed at rest). This is
    the internal state as the data show it, the way a filtered velocity is
    the data's x2.
    """
    z = 0.0
    if abs(x2[0]) > p[ARM + ETA]:
        z = quasi_static_deflection(x1[0], x2[0], 0.0, p)
    for i in range(x1.size):
        out[i] = z
        v = x2[i]
        if v != 0.0:
            sign = 1.0 if v > 0.0 else -1.0
            g = effects.curve(x1[i], abs(v), sign, p)[0]
            steady = sign * g / p[SIGMA0]
            z = steady + (z - steady) * math.exp(-p[SIGMA0] * abs(v) * dt / g)


@kernel
def step(s, u, dt, p, k1, k2, k3, k4, tmp):
    """
    Advance state s (3,) in place by dt [s] under command u [N m].

    k1 ... k4, tmp: work arrays (3,).
    """
    sigma1 = bristle_damping(p)
    g = effects.curve(s[0], abs(s[1]), 1.0 if s[1] >= 0.0 else -1.0, p)[0]
    rate = (p[SIGMA0] * abs(s[1]) / g + sigma1 / p[ARM + J]
            + math.sqrt(p[SIGMA0] / p[ARM + J]))
    n = int(math.ceil(max(dt / H, 2.0 * dt * rate)))
    h = dt / n
    for _ in range(n):
        derivative(s, u, p, sigma1, k1)
        for i in range(3):
            tmp[i] = s[i] + 0.5 * h * k1[i]
        derivative(tmp, u, p, sigma1, k2)
        for i in range(3):
            tmp[i] = s[i] + 0.5 * h * k2[i]
        derivative(tmp, u, p, sigma1, k3)
        for i in range(3):
            tmp[i] = s[i] + h * k3[i]
        derivative(tmp, u, p, sigma1, k4)
        for i in range(3):
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
