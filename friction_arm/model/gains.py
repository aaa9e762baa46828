"""
Gains from poles and poles from gains.

Controller poles are the eigenvalues of A + B N, observer poles those of
A - L C, with A = [[0, 1], [0, -D/J]], B = [0, 1/J]^T, C = [1, 0].
A pole pair is given as (re, im), meaning re +- im i.
"""

from __future__ import annotations

import math

import numpy as np

from .params import ArmParams, Gains, ModelError


def _char_poly(pair) -> tuple[float, float]:
    """(a1, a0) of s^2 + a1 s + a0 for the pair re +- im i; rejects unstable pairs."""
    try:
        re, im = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise ModelError(f'a pole pair is two numbers RE IM, got {pair!r}') from None
    if not (math.isfinite(re) and math.isfinite(im)):
        raise ModelError(f'pole pair must be finite, got {re} +- {im}i')
    if re >= 0:
        raise ModelError(f'unstable pole pair {re} +- {abs(im)}i: the real part must be negative')
    return -2.0 * re, re * re + im * im


def controller_gain(pair, params: ArmParams) -> tuple[float, float]:
    """N = [n1, n2] placing the eigenvalues of A + B N at ``pair``."""
    return controller_gain_of_poly(*_char_poly(pair), params)


def observer_gain(pair, params: ArmParams) -> tuple[float, float]:
    """L = [l1, l2] placing the eigenvalues of A - L C at ``pair``."""
    return observer_gain_of_poly(*_char_poly(pair), params)


def controller_gain_of_poly(a1: float, a0: float, params: ArmParams) -> tuple[float, float]:
    """N giving A + B N the characteristic polynomial s^2 + a1 s + a0."""
    return -params.J * a0, params.D - params.J * a1


def observer_gain_of_poly(a1: float, a0: float, params: ArmParams) -> tuple[float, float]:
    """L giving A - L C the characteristic polynomial s^2 + a1 s + a0."""
    l1 = a1 - params.D / params.J
    return l1, a0 - l1 * params.D / params.J


def controller_poly(N, params: ArmParams) -> tuple[float, float]:
    """(a1, a0) of the characteristic polynomial of A + B N."""
    n1, n2 = N
    return (params.D - n2) / params.J, -n1 / params.J


def observer_poly(L, params: ArmParams) -> tuple[float, float]:
    """(a1, a0) of the characteristic polynomial of A - L C."""
    l1, l2 = L
    return l1 + params.D / params.J, l2 + l1 * params.D / params.J


def scaled_gains(gains: Gains, params: ArmParams, controller: float,
                 observer: float) -> Gains:
    """
    Gains whose controller and observer poles are those of ``gains`` times the factors.

    Scaling both poles of a pair by s maps s^2 + a1 s + a0 to s^2 + s a1 s + s^2 a0;
    the pole angles (and real pairs' ratio) stay.
    """
    c1, c0 = controller_poly(gains.N, params)
    o1, o0 = observer_poly(gains.L, params)
    return Gains(N=controller_gain_of_poly(controller * c1, controller ** 2 * c0, params),
                 L=observer_gain_of_poly(observer * o1, observer ** 2 * o0, params))


def pole_radius(gains: Gains, params: ArmParams) -> tuple[float, float]:
    """
    (r, alpha): the controller poles' radius sqrt(a0) [1/s] and the observer's over it.

    For a complex pair r is the poles' modulus; on the study's family
    (:func:`radius_gains`) these are its r and alpha.
    """
    c0, o0 = controller_poly(gains.N, params)[1], observer_poly(gains.L, params)[1]
    if c0 <= 0 or o0 <= 0:
        raise ModelError('pole radius needs stable controller and observer poles')
    r = math.sqrt(c0)
    return r, math.sqrt(o0) / r


def gains_from_poles(controller_pair, observer_pair, params: ArmParams = ArmParams()) -> Gains:
    """Gains for controller and observer pole pairs (re, im)."""
    return Gains(N=controller_gain(controller_pair, params),
                 L=observer_gain(observer_pair, params))


def _pair(a1: float, a0: float) -> tuple[float, float]:
    """
    (re, im) of the roots of s^2 + a1 s + a0, the upper one for complex roots.

    For real roots im is returned as the negative half-distance, so that
    re +- im reproduces both roots; poles_from_gains(gains_from_poles(p)) == p
    holds for complex pairs.
    """
    disc = a1 * a1 / 4.0 - a0
    if disc <= 0:
        return -a1 / 2.0, math.sqrt(-disc)
    return -a1 / 2.0, -math.sqrt(disc)


def controller_poles(N, params: ArmParams = ArmParams()) -> tuple[float, float]:
    """Eigenvalues of A + B N as (re, im)."""
    return _pair(*controller_poly(N, params))


def observer_poles(L, params: ArmParams = ArmParams()) -> tuple[float, float]:
    """Eigenvalues of A - L C as (re, im)."""
    return _pair(*observer_poly(L, params))


def eigenvalues(pair) -> np.ndarray:
    """Return the two poles of a (re, im) pair as a complex array, shape (2,)."""
    re, im = pair
    if im >= 0:
        return np.array([complex(re, im), complex(re, -im)])
    return np.array([complex(re + im, 0.0), complex(re - im, 0.0)])


def check_stable(gains: Gains, params: ArmParams = ArmParams()) -> None:
    """Raise ModelError unless both the controller and the observer are Hurwitz."""
    for name, pair in (('controller', controller_poles(gains.N, params)),
                       ('observer', observer_poles(gains.L, params))):
        worst = max(eigenvalues(pair).real)
        if worst >= 0:
            raise ModelError(f'unstable {name} poles {pair[0]:g} +- {abs(pair[1]):g}i '
                             f'(largest real part {worst:g} >= 0)')


def radius_gains(r: float, alpha: float = 1.2, params: ArmParams = ArmParams()) -> Gains:
    """
    Return the gains of the study's one-parameter family.

    The controller poles are r exp(+-2 pi i/3), the observer poles alpha
    times those:

    N = [-J r^2, D - J r], l1 = alpha r - D/J, l2 = alpha^2 r^2 - l1 D/J.
    """
    if not (r > 0 and alpha > 0):
        raise ModelError(f'need r > 0 and alpha > 0, got r={r}, alpha={alpha}')
    angle = 2.0 * math.pi / 3.0
    pair = (r * math.cos(angle), r * math.sin(angle))
    return gains_from_poles(pair, (alpha * pair[0], alpha * pair[1]), params)
