"""
The equilibrium set of the observer-based loop.

Derivation from :func:`friction_arm.model.loop.rhs` with every derivative
zero. dx1/dt = x2 = 0 puts the arm in its stick band, where J dx2/dt = -D x2
vanishes as long as the arm sticks, i.e. |u| <= Fs (the arm's static level).
The observer and the compensation use the controller's model (J, D and the
friction law written with a hat below; the arm's own when the controller was
designed with it). With e = x1 - xhat1:

    dxhat1/dt = xhat2 + l1 e = 0                  ->  e = -xhat2 / l1
    dxhat2/dt = (ubar - D xhat2)/J + l2 e = 0     ->  ubar = k xhat2,  k = J l2/l1 + D

(J, D here the controller's)

and ubar = n1 xhat1 + n2 xhat2, so the set is a line parametrised by xhat2:

    xhat1 = (J l2 + D l1 - n2 l1) / (n1 l1) * xhat2
    x1    = (J l2 + D l1 - n2 l1 - n1) / (n1 l1) * xhat2 = xhat1 - xhat2/l1

cut down to the pieces where the arm sticks: with the compensation
fhat = switch_friction(xhat2, ubar) (the controller's law) and u = ubar + fhat,

    c(xhat2) = k xhat2 + fhat(xhat2, k xhat2),   -Fs <= c(xhat2) <= Fs.

c is odd, so the set is mirror-symmetric. Inside the estimate's band
|xhat2| <= eta^ the compensation is ubar clipped to +-Fs^, so c = 2 k xhat2
there, and the segment around the origin starts there: with matched
compensation it is that band. (A controller compensating more static
friction than the arm has, Fs^ > Fs, ends it inside the band, where 2 k xhat2
reaches Fs; one compensating less extends it into slip, see below.) Outside
it c = k xhat2 + g^(xhat2) sign(xhat2) with g^ the controller's Stribeck
curve, and further segments appear where the Stribeck dip pulls c back
under Fs. Since
|g^| <= Fs^, |c| >= |k| |xhat2| - Fs^ > Fs once |xhat2| > (Fs + Fs^) / |k|:
that search range of xhat2 therefore contains the whole set (k = 0 would
make it unbounded, but k = 0 is an observer pole at the origin, which
ModelSpec refuses). A controller that compensates less friction than the
arm has (Fs^ < Fs) widens the origin's segment: the arm sticks wherever
|c| <= Fs, and c there is the controller's own torque.

Stability. Every point of the set is an equilibrium; with the arm stuck the
observer is linear (u - fhat = ubar), dxhat/dt = (A - L C + B N) xhat + L x1,
whatever the compensation does, so a small disturbance only moves the state
to a nearby point of the same segment: the interior of every segment is
stable, never asymptotically. The segments differ at their ends. Just past
an end |u| > Fs, so the arm breaks away in the direction of u and x1
moves; the observer then heads for the equilibrium xhat2 = x1 / (dx1/dxhat2).
An end *attracts* when that motion leads back into the segment and *repels*
when it leads away from it. A segment is labelled stable when both ends
attract (the origin segment: past its end |c| > Fs, with matched
compensation because c jumps past Fs at |xhat2| = eta, and the arm is
pushed back), unstable when an end repels (the outer segments: the inner
end, where the Stribeck dip starts, sends the state away, in practice to the
origin segment). This is a first-order argument; test_equilibria checks it
by simulation.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import brentq

from ..model import friction
from ..model.params import ArmParams, Gains, ModelError
from ..model.spec import ModelSpec

GRID_POINTS = 4000          # sample points per smooth piece when bracketing roots
ROOT_XTOL = 1e-15           # absolute xhat2 tolerance of brentq [rad/s]


@dataclass(frozen=True)
class Line:
    """The line of rest states: x1 = x1_slope xhat2, xhat1 = xhat1_slope xhat2, u = c(xhat2)."""

    x1_slope: float
    xhat1_slope: float
    k: float                # ubar = k xhat2 on the line [N m s/rad]

    def state(self, xhat2: float) -> np.ndarray:
        """[x1, x2, xhat1, xhat2] of the rest state with estimated velocity xhat2."""
        return np.array([self.x1_slope * xhat2, 0.0, self.xhat1_slope * xhat2, xhat2])


@dataclass(frozen=True)
class Segment:
    """One interval [lo, hi] of xhat2 [rad/s] on which the arm sticks, with its x1 range [rad]."""

    xhat2_lo: float
    xhat2_hi: float
    x1_lo: float
    x1_hi: float
    around_origin: bool
    ends: tuple[str, str]   # 'attracting' or 'repelling', for the lo and hi end
    stability: str          # 'stable' (both ends attract) or 'unstable'

    def as_dict(self) -> dict:
        return {'xhat2': [self.xhat2_lo, self.xhat2_hi], 'x1': [self.x1_lo, self.x1_hi],
                'around_origin': self.around_origin, 'ends': list(self.ends),
                'stability': self.stability}


@dataclass(frozen=True)
class EquilibriumSet:
    """The segments of the equilibrium set, ordered by xhat2, and the range searched."""

    line: Line
    segments: tuple[Segment, ...]
    search_limit: float     # the set lies within |xhat2| <= search_limit [rad/s]

    @property
    def origin(self) -> Segment:
        return next(s for s in self.segments if s.around_origin)

    @property
    def others(self) -> tuple[Segment, ...]:
        return tuple(s for s in self.segments if not s.around_origin)

    @property
    def bound(self) -> float:
        """Maximum |x1| over the segment around the origin [rad], the steady-state error bound."""
        return max(abs(self.origin.x1_lo), abs(self.origin.x1_hi))

    def as_dict(self) -> dict:
        return {'x1_per_xhat2': self.line.x1_slope, 'xhat1_per_xhat2': self.line.xhat1_slope,
                'search_limit_xhat2': self.search_limit, 'steady_state_bound': self.bound,
                'segments': [s.as_dict() for s in self.segments]}


def rest_line(params: ArmParams, gains: Gains) -> Line:
    """Slopes of the line of rest states (see the module docstring for the derivation)."""
    (n1, n2), (l1, l2) = gains.N, gains.L
    if n1 == 0 or l1 == 0:
        raise ModelError(f'the equilibrium line needs n1 != 0 and l1 != 0, got n1={n1}, l1={l1}')
    xhat1_slope = (params.J * l2 + params.D * l1 - n2 * l1) / (n1 * l1)
    return Line(xhat1_slope - 1.0 / l1, xhat1_slope, params.J * l2 / l1 + params.D)


def stick_condition(xhat2: float, line: Line, params: ArmParams) -> float:
    """c(xhat2) = u on the rest line [N m], params the controller's; sticks where |c| <= Fs."""
    ubar = line.k * xhat2
    return ubar + friction.switch_friction(xhat2, ubar, params.as_array(), 0)


def _branch_condition(mode: int, xhat2, line: Line, p: np.ndarray):
    """c(xhat2) with the compensation held in one smooth branch (xhat2: a number or an array)."""
    ubar = line.k * xhat2
    return ubar + friction.branch(mode, xhat2, ubar, p, 0)


def _smooth_pieces(line: Line, params: ArmParams, limit: float):
    """(lo, hi, branch) pieces of [0, limit] where c is smooth, xhat2 >= 0 (controller's model)."""
    eta, fs, k = params.eta, params.Fs, abs(line.k)
    cuts = [0.0]
    if k * eta > fs:    # inside the band, ubar reaches Fs before xhat2 reaches eta
        cuts.append(fs / k)
    cuts.append(eta)
    p = params.as_array()
    pieces = []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        mid = 0.5 * (lo + hi)
        pieces.append((lo, hi, friction.mode_of(mid, line.k * mid, p, 0)))
    if limit > eta:
        pieces.append((eta, limit, friction.SLIP_POS))
    return pieces


def _inside_intervals(lo: float, hi: float, mode: int, line: Line, params: ArmParams,
                      fs: float):
    """Sub-intervals of [lo, hi] where |c| <= fs (the arm's Fs) in one branch, by brentq."""
    p = params.as_array()
    grid = np.unique(np.concatenate((np.linspace(lo, hi, GRID_POINTS),
                                     np.geomspace(max(lo, 1e-12), hi, GRID_POINTS))))
    grid = grid[(grid >= lo) & (grid <= hi)]
    inside = fs - np.abs(_branch_condition(mode, grid, line, p)) >= 0
    intervals, start = [], (grid[0] if inside[0] else None)
    for i in np.flatnonzero(inside[:-1] != inside[1:]):        # where the margin changes sign
        root = brentq(lambda v: fs - abs(_branch_condition(mode, v, line, p)), grid[i],
                      grid[i + 1], xtol=ROOT_XTOL, rtol=4 * np.finfo(float).eps)
        if inside[i]:
            intervals.append((start, root))
            start = None
        else:
            start = root
    if start is not None:
        intervals.append((start, grid[-1]))
    return intervals


def _merge(intervals, gap: float):
    """Join intervals whose ends meet within ``gap``."""
    merged = []
    for lo, hi in sorted(intervals):
        if merged and lo - merged[-1][1] <= gap:
            merged[-1] = (merged[-1][0], max(hi, merged[-1][1]))
        else:
            merged.append((lo, hi))
    return merged


def _end_behaviour(xhat2_end: float, outward: float, line: Line, params: ArmParams) -> str:
    """'attracting' if breaking away just past this end moves the rest point back inside."""
    step = max(abs(xhat2_end), params.eta) * 1e-6
    u_past = stick_condition(xhat2_end + outward * step, line, params)
    # the arm moves along sign(u); x1 = x1_slope xhat2 carries the rest point with it
    drift = math.copysign(1.0, u_past) / line.x1_slope
    return 'attracting' if drift * outward < 0 else 'repelling'


def _segment(lo: float, hi: float, line: Line, params: ArmParams) -> Segment:
    ends = (_end_behaviour(lo, -1.0, line, params), _end_behaviour(hi, 1.0, line, params))
    lo, hi = float(lo), float(hi)
    x1 = sorted((line.x1_slope * lo, line.x1_slope * hi))
    return Segment(lo, hi, x1[0], x1[1], bool(lo <= 0.0 <= hi), ends,
                   'stable' if ends == ('attracting', 'attracting') else 'unstable')


def _covered(spec: ModelSpec) -> None:
    """Raise a ModelError naming what the derivation above does not cover in ``spec``."""
    unsupported = spec.effects.active()
    if unsupported:
        raise ModelError(f'the equilibrium set is derived for the loop without effects; '
                         f"{', '.join(unsupported)} on")
    if spec.compensation != 'switch':
        raise ModelError('the equilibrium set is derived for the switch-law compensation')


def equilibrium_set(spec: ModelSpec) -> EquilibriumSet:
    """Compute the equilibrium set of the loop ``spec``, split into segments."""
    _covered(spec)
    params, fs = spec.controller_model, spec.arm.Fs
    line = rest_line(params, spec.gains)
    limit = (fs + params.Fs) / abs(line.k)
    positive = []
    for lo, hi, mode in _smooth_pieces(line, params, limit):
        positive += _inside_intervals(lo, hi, mode, line, params, fs)
    positive = _merge(positive, gap=params.eta * 1e-9)
    if not positive or positive[0][0] > 0.0:
        raise ModelError('the origin is not an equilibrium for these gains')
    origin_hi = positive[0][1]
    intervals = ([(-hi, -lo) for lo, hi in reversed(positive[1:])] + [(-origin_hi, origin_hi)]
                 + positive[1:])
    return EquilibriumSet(line, tuple(_segment(lo, hi, line, params) for lo, hi in intervals),
                          limit)


def steady_state_bound(spec: ModelSpec) -> float:
    """Return the maximum of |x1| [rad] over the equilibrium segment around the origin."""
    return equilibrium_set(spec).bound
