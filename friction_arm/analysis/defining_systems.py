"""
Bordered test functions of codimension-one bifurcations of limit cycles.

A cycle of period T [s] is a solution xi (4,) of phi_S(xi) -+ xi = 0: the
full map, S = T, or the half map, S = T/2, of a symmetric cycle, with the
phase condition f(xi_prev) . (xi - xi_prev) = 0. A fold, symmetry-breaking
or period-doubling of such cycles is where a matrix K is singular:

    fold               [[A, d phi_S / dT], [f(xi_prev)^T, 0]] (5, 5), the shooting
                       matrix, A = M - I (full map) or M_half + I (half map)
    symmetry-breaking  M_half - I (4, 4): the half map P = -phi_{T/2} has a multiplier -1
    period-doubling    M + I (4, 4): the full map has a multiplier -1

where M, M_half are the Jacobians of phi_T, phi_{T/2} with the saltation jumps.
The test function g of the bifurcation is the last component of the solution of

    [ K    b ] [v]   [0]
    [ c^T  0 ] [g] = [1]

b and c are K's left and right singular vectors of its smallest singular value
at a nearby point (:func:`border_vectors`; on a curve of bifurcations, its
previous point), which keeps the bordered matrix regular and g a smooth
function (about that singular value, with a sign) near the bifurcation. The
gradient of g in the unknowns z = (xi (4,), T [s], first, second) of a cycle
in a plane of two parameters (:mod:`~friction_arm.analysis.two_parameter`)
comes from central differences of the Jacobians of the cycle equations (a
flow with its Jacobian costs about 0.1 ms).
"""

from __future__ import annotations

import numpy as np

from .shooting import bordered, ShootingError

FD_STEP = 1e-6            # relative step of the test function's central differences


def bifurcation_matrix(kind: str, jac, fl, phase_row, scale) -> np.ndarray:
    """
    Return the matrix K (5, 5) or (4, 4), columns scaled, that is singular at a ``kind``.

    kind: "fold", "symmetry-breaking" or "period-doubling"; jac (4, 6) or
    (4, 7): the Jacobian of the cycle equations in z, columns xi and T first;
    fl: the cycle's flow, its jacobian (4, 4) M or, on the half map, M_half;
    phase_row (4,): f(xi_prev); scale: the scales w of z.
    """
    if kind == 'fold':
        return np.vstack((jac[:, :5], np.append(phase_row, 0.0))) * scale[:5]
    sign = 1.0 if kind == 'period-doubling' else -1.0
    return (fl.jacobian + sign * np.eye(4)) * scale[:4]


def border_vectors(matrix) -> tuple[np.ndarray, np.ndarray]:
    """Return (b, c): the left and right singular vectors of the smallest singular value."""
    u, _, vt = np.linalg.svd(matrix)
    return u[:, -1], vt[-1]


def bordered_value(matrix, border) -> float:
    """Return g of [[K, b], [c^T, 0]] [v, g] = [0, 1] (ShootingError if singular)."""
    b, c = border
    rhs = np.zeros(len(matrix) + 1)
    rhs[-1] = 1.0
    try:
        return float(np.linalg.solve(bordered(matrix, [b], [c]), rhs)[-1])
    except np.linalg.LinAlgError:
        raise ShootingError('singular bordered test matrix') from None


def bordered_gradient(kind: str, jacobians, z, phase_row, scale, border) -> np.ndarray:
    """
    Return dg/dz (7,) by central differences, steps FD_STEP times the scales.

    jacobians(z) -> (jac, fl): the Jacobian of the cycle equations and the
    flow at z (7,), as :func:`bifurcation_matrix` takes them; kind,
    phase_row, scale (7,) and border (b, c) define g.
    """
    out = np.empty(7)
    for j in range(7):
        h = np.zeros(7)
        h[j] = FD_STEP * scale[j]
        out[j] = (_value_at(kind, jacobians, z + h, phase_row, scale, border)
                  - _value_at(kind, jacobians, z - h, phase_row, scale, border)) / (2.0 * h[j])
    return out


def _value_at(kind: str, jacobians, z, phase_row, scale, border) -> float:
    """Return the test function g at z (the arguments of :func:`bordered_gradient`)."""
    jac, fl = jacobians(z)
    return bordered_value(bifurcation_matrix(kind, jac, fl, phase_row, scale), border)
