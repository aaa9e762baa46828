"""
The equilibrium set of the observer-based loop at a held set point, with the effects of the flow.

Derivation from :func:`friction_arm.model.loop.rhs` with every derivative
zero, the loop holding the set point y_d (x_d = (y_d, 0), so ubar = n1 (xhat1
- y_d) + n2 xhat2). dx1/dt = x2 = 0 puts the arm in its stick band, where J
dx2/dt = -D x2 vanishes as long as the arm sticks, i.e. while the torque on
it, w = u + tau(x1), lies in its stick band -Fs-(x1) <= w <= Fs+(x1). tau is
the effect torque at the angle (offset, unbalance, cogging:
:func:`friction_arm.model.effects.torque`), Fs+- are the break-away levels
per direction with the friction ripple
(:func:`~friction_arm.model.effects.static_levels`); without effects tau = 0
and Fs+- = Fs, the arm's static level. (The Coulomb levels and the Stribeck
exponent act in slip only, not at rest.) The observer and the compensation
use the controller's model (J, D and the friction law written with a hat
below; the arm's own when the controller was designed with it), which no
effect enters. With e = x1 - xhat1:

    dxhat1/dt = xhat2 + l1 e = 0                  ->  e = -xhat2 / l1
    dxhat2/dt = (ubar - D xhat2)/J + l2 e = 0     ->  ubar = k xhat2,  k = J l2/l1 + D

(J, D here the controller's), and n1 (xhat1 - y_d) = ubar - n2 xhat2, so the
set is a line parametrised by xhat2 that passes through x1 = xhat1 = y_d at
xhat2 = 0:

    xhat1 = y_d + (J l2 + D l1 - n2 l1) / (n1 l1) * xhat2
    x1    = y_d + (J l2 + D l1 - n2 l1 - n1) / (n1 l1) * xhat2 = xhat1 - xhat2/l1

cut down to the pieces where the arm sticks: with the compensation
fhat = switch_friction(xhat2, ubar) (the controller's law) and u = ubar + fhat,

    c(xhat2) = k xhat2 + fhat(xhat2, k xhat2),
    -Fs-(x1) <= c(xhat2) + tau(x1) <= Fs+(x1),   x1 on the line.

The command c depends on neither y_d nor the effects. Where no effect
depends on the angle, tau and Fs+- are constants, so the set at y_d is the
set at 0 moved by y_d in x1 and xhat1, at the same xhat2; where one does
(unbalance, cogging, ripple), y_d changes the set, which is computed anew.

Without effects the condition is |c| <= Fs; c is odd, so the set is
mirror-symmetric. Inside the estimate's band |xhat2| <= eta^ the
compensation is ubar clipped to +-Fs^, so c = 2 k xhat2 there, and the
segment at the set point starts there: with matched compensation it is that
band. (A controller compensating more static friction than the arm has,
Fs^ > Fs, ends it inside the band, where 2 k xhat2 reaches Fs; one
compensating less extends it into slip, see below.) Outside it c = k xhat2 +
g^(xhat2) sign(xhat2) with g^ the controller's Stribeck curve, and further
segments appear where the Stribeck dip pulls c back under Fs. A controller
that compensates less friction than the arm has (Fs^ < Fs) widens the
segment at the set point: the arm sticks wherever |c| <= Fs, and c there is
the controller's own torque. With effects the set is no longer odd, and both
signs of xhat2 are searched: a load tau moves the band that c must lie in to
[-Fs- - tau, Fs+ - tau], so that on one side the arm also sticks where the
compensation has jumped to +-Fs^ and the set reaches into slip of the
estimate, and a load larger than the break-away level at y_d keeps the arm
from resting at its set point at all.

The search range. Since |fhat| <= Fs^, |c| >= |k| |xhat2| - Fs^, while
sticking needs |c| <= max |tau| + max Fs+-, so the range |xhat2| <= (max
Fs+- + Fs^ + max |tau|) / |k| contains the whole set, with max |tau| <=
|offset| + |gravity| + |cogging amplitude| and max Fs+- <= (1 + |ripple|)
max(Fs, Fs + static_negative) (k = 0 would make it unbounded, but k = 0 is
an observer pole at the origin, which ModelSpec refuses).

The segment at the set point (``around_origin``: about the origin of the
error x1 - y_d) is the one containing xhat2 = 0, where x1 = y_d, when the
arm can rest there; otherwise the stable one nearest to it (a load larger
than the static friction holds the arm off its set point). Its largest
|x1 - y_d| is the steady-state error bound about the set point.

Stability. Every point of the set is an equilibrium; with the arm stuck the
observer is linear (u - fhat = ubar), dxhat/dt = (A - L C + B N) xhat + L x1
- B N x_d, whatever the compensation and the effects do, so a small
disturbance only moves the state to a nearby point of the same segment: the
interior of every segment is stable, never asymptotically. The segments
differ at their ends. Just past an end the torque on the arm w leaves the
stick band, so the arm breaks away in the direction of w and x1 moves; the
observer then heads for the equilibrium xhat2 = (x1 - y_d) / (dx1/dxhat2).
An end *attracts* when that motion leads back into the segment and *repels*
when it leads away from it. A segment is labelled stable when both ends
attract (the segment at the set point without effects: past its end |c| >
Fs, with matched compensation because c jumps past Fs at |xhat2| = eta, and
the arm is pushed back), unstable when an end repels (the outer segments:
the inner end, where the Stribeck dip starts, sends the state away, in
practice to the segment at the set point). This is a first-order argument;
test_equilibria checks it by simulation.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import brentq

from ..model import effects, friction
from ..model.params import ArmParams, Gains, ModelError
from ..model.spec import ModelSpec
from ..sim.hybrid import loop_parameters

GRID_POINTS = 4000          # sample points per smooth piece when bracketing roots
PER_PERIOD = 64             # at least as many per period of cogging or ripple in x1
ROOT_XTOL = 1e-15           # absolute xhat2 tolerance of brentq [rad/s]


@dataclass(frozen=True)
class Line:
    """
    The line of rest states at the set point y_d, u = c(xhat2) on it.

    x1 = y_d + x1_slope xhat2, xhat1 = y_d + xhat1_slope xhat2 [rad], xhat2
    [rad/s] (module docstring).
    """

    x1_slope: float         # [s]
    xhat1_slope: float      # [s]
    k: float                # ubar = k xhat2 on the line [N m s/rad]
    setpoint: float = 0.0   # y_d [rad], where the line crosses xhat2 = 0

    def x1(self, xhat2):
        """Return the angle x1 [rad] of the rest state(s) at xhat2 [rad/s] (a number or (n,))."""
        return self.setpoint + self.x1_slope * xhat2

    def state(self, xhat2: float) -> np.ndarray:
        """[x1, x2, xhat1, xhat2] of the rest state with estimated velocity xhat2."""
        return np.array([self.x1(xhat2), 0.0, self.setpoint + self.xhat1_slope * xhat2, xhat2])


@dataclass(frozen=True)
class Segment:
    """
    One interval [lo, hi] of xhat2 [rad/s] on which the arm sticks, with its x1 range [rad].

    An end at +-eta^ that the compensation jumps across belongs to the
    segment only if the band's branch sticks there too (the band includes
    its edge): the set may be open at such an end.
    """

    xhat2_lo: float
    xhat2_hi: float
    x1_lo: float
    x1_hi: float
    around_origin: bool     # the segment at the set point (module docstring)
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
    def setpoint(self) -> float:
        """Return the held set point y_d [rad]."""
        return self.line.setpoint

    @property
    def origin(self) -> Segment:
        """Return the segment at the set point (module docstring)."""
        return next(s for s in self.segments if s.around_origin)

    @property
    def others(self) -> tuple[Segment, ...]:
        return tuple(s for s in self.segments if not s.around_origin)

    @property
    def rests_at_setpoint(self) -> bool:
        """Whether the arm can rest at x1 = y_d (else a load holds it off its set point)."""
        return self.origin.xhat2_lo <= 0.0 <= self.origin.xhat2_hi

    @property
    def bound(self) -> float:
        """
        Maximum |x1 - y_d| [rad] over the segment at the set point: the steady-state error bound.

        Computed as |x1_slope| max |xhat2| (x1 - y_d = x1_slope xhat2), free
        of the rounding of y_d.
        """
        origin = self.origin
        return abs(self.line.x1_slope) * max(abs(origin.xhat2_lo), abs(origin.xhat2_hi))

    def as_dict(self) -> dict:
        return {'x1_per_xhat2': self.line.x1_slope, 'xhat1_per_xhat2': self.line.xhat1_slope,
                'search_limit_xhat2': self.search_limit, 'steady_state_bound': self.bound,
                'segments': [s.as_dict() for s in self.segments]}


def rest_line(params: ArmParams, gains: Gains, setpoint: float = 0.0) -> Line:
    """Return the line of rest states at set point y_d [rad] (module docstring: the derivation)."""
    (n1, n2), (l1, l2) = gains.N, gains.L
    if n1 == 0 or l1 == 0:
        raise ModelError(f'the equilibrium line needs n1 != 0 and l1 != 0, got n1={n1}, l1={l1}')
    xhat1_slope = (params.J * l2 + params.D * l1 - n2 * l1) / (n1 * l1)
    return Line(xhat1_slope - 1.0 / l1, xhat1_slope, params.J * l2 / l1 + params.D, setpoint)


def stick_condition(xhat2: float, line: Line, params: ArmParams) -> float:
    """c(xhat2) = u on the rest line [N m], params the controller's (no effect enters it)."""
    ubar = line.k * xhat2
    return ubar + friction.switch_friction(xhat2, ubar, params.as_array(), 0)


def stick_band(xhat2, line: Line, spec: ModelSpec) -> tuple[np.ndarray, ...]:
    """
    Return (w, Fs+, Fs-) [N m], each (n,), along the rest line at xhat2 (n,) [rad/s].

    w = c + tau(x1) is the torque on the arm (the command with the effect
    torques at the angle), Fs+- its break-away levels there: the arm sticks
    where -Fs- <= w <= Fs+.
    """
    xhat2 = np.asarray(xhat2, dtype=float)
    c = np.array([stick_condition(v, line, spec.controller_model) for v in xhat2])
    tau, fs_pos, fs_neg = _loads(line.x1(xhat2), spec)
    return c + tau, fs_pos, fs_neg


def _loads(x1: np.ndarray, spec: ModelSpec) -> tuple[np.ndarray, ...]:
    """
    Return (tau, Fs+, Fs-) [N m], each (n,), at the angles x1 (n,) [rad].

    tau: the torque of the effects at rest (model.effects.torque with no
    command); Fs+-: the arm's break-away levels (model.effects.static_levels).
    Where no effect depends on the angle they are evaluated once.
    """
    p = spec.kernel_parameters
    angles = x1 if spec.effects.depends_on_angle() else x1[:1]
    rows = np.array([(effects.torque(a, 0.0, p),) + effects.static_levels(a, p)[:2]
                     for a in angles])
    return tuple(np.broadcast_to(rows, (x1.size, 3)).T)


def _branch_condition(mode: int, xhat2, line: Line, p: np.ndarray):
    """c(xhat2) with the compensation held in one smooth branch (xhat2: a number or an array)."""
    ubar = line.k * xhat2
    return ubar + friction.branch(mode, xhat2, ubar, p, 0)


def _margin(mode: int, xhat2: np.ndarray, line: Line, spec: ModelSpec) -> np.ndarray:
    """
    Return the stick margin min(Fs+ - w, w + Fs-) [N m] at xhat2 (n,) [rad/s], (n,).

    The compensation is held in branch ``mode``; the arm sticks where the
    margin is >= 0 (w = c + tau, see :func:`stick_band`).
    """
    tau, fs_pos, fs_neg = _loads(line.x1(xhat2), spec)
    w = _branch_condition(mode, xhat2, line, spec.controller_model.as_array()) + tau
    return np.minimum(fs_pos - w, w + fs_neg)


def search_limit(line: Line, spec: ModelSpec) -> float:
    """
    Return the bound on |xhat2| [rad/s] of every rest state (module docstring).

    (max Fs+- + Fs^ + max |tau|) / |k|, from the effects' amplitudes.
    """
    fx = spec.effects
    arm_fs = (1.0 + abs(fx.friction_ripple)) * max(spec.arm.Fs, spec.arm.Fs + fx.static_negative)
    load = abs(fx.torque_offset) + abs(fx.gravity) + abs(fx.cogging_amplitude)
    return (arm_fs + spec.controller_model.Fs + load) / abs(line.k)


def _smooth_pieces(line: Line, params: ArmParams, limit: float):
    """
    Return the (lo, hi, branch) pieces of [-limit, limit] where c is smooth, ordered by xhat2.

    ``params``: the controller's model. The pieces of xhat2 < 0 mirror
    those of xhat2 > 0.
    """
    eta, fs, k = params.eta, params.Fs, abs(line.k)
    cuts = [0.0]
    if k * eta > fs:    # inside the band, ubar reaches Fs before xhat2 reaches eta
        cuts.append(fs / k)
    cuts.append(eta)
    if limit > eta:
        cuts.append(limit)
    positive = list(zip(cuts[:-1], cuts[1:]))
    p = params.as_array()
    pieces = []
    for lo, hi in [(-hi, -lo) for lo, hi in reversed(positive)] + positive:
        mid = 0.5 * (lo + hi)
        pieces.append((lo, hi, friction.mode_of(mid, line.k * mid, p, 0)))
    return pieces


def _grid_points(lo: float, hi: float, line: Line, spec: ModelSpec) -> int:
    """
    Return how many points sample [lo, hi] of xhat2 [rad/s] evenly.

    GRID_POINTS, or more where cogging or a ripple makes the margin vary
    faster: PER_PERIOD points per period of the angle x1 over the piece.
    """
    fx = spec.effects
    periods = [period for period, on in ((fx.cogging_period, fx.cogging_amplitude),
                                         (fx.friction_ripple_period, fx.friction_ripple)) if on]
    if not periods:
        return GRID_POINTS
    turns = abs(line.x1_slope) * (hi - lo) / min(periods)
    return max(GRID_POINTS, math.ceil(PER_PERIOD * turns))


def _grid(lo: float, hi: float, points: int) -> np.ndarray:
    """
    Return sample points of [lo, hi] [rad/s], a piece on one side of 0, ascending.

    ``points`` evenly spaced and GRID_POINTS log-spaced towards 0; the grid
    of [-hi, -lo] is the mirror image of that of [lo, hi].
    """
    if hi <= 0.0:
        return -_grid(-hi, -lo, points)[::-1]
    grid = np.unique(np.concatenate((np.linspace(lo, hi, points),
                                     np.geomspace(max(lo, 1e-12), hi, GRID_POINTS))))
    return grid[(grid >= lo) & (grid <= hi)]


def _inside_intervals(lo: float, hi: float, mode: int, line: Line, spec: ModelSpec):
    """Sub-intervals of [lo, hi] where the arm sticks, the compensation in one branch (brentq)."""
    grid = _grid(lo, hi, _grid_points(lo, hi, line, spec))
    inside = _margin(mode, grid, line, spec) >= 0
    intervals, start = [], (grid[0] if inside[0] else None)
    for i in np.flatnonzero(inside[:-1] != inside[1:]):        # where the margin changes sign
        root = brentq(lambda v: _margin(mode, np.array([v]), line, spec)[0], grid[i],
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


def _end_behaviour(xhat2_end: float, outward: float, line: Line, spec: ModelSpec) -> str:
    """'attracting' if breaking away just past this end moves the rest point back inside."""
    params = spec.controller_model
    past = xhat2_end + outward * max(abs(xhat2_end), params.eta) * 1e-6
    w_past = effects.torque(line.x1(past), stick_condition(past, line, params),
                            spec.kernel_parameters)
    # the arm moves along sign(w); x1 = y_d + x1_slope xhat2 carries the rest point with it
    drift = math.copysign(1.0, w_past) / line.x1_slope
    return 'attracting' if drift * outward < 0 else 'repelling'


def _segment(lo: float, hi: float, line: Line, spec: ModelSpec) -> Segment:
    """Return the segment [lo, hi] of xhat2 [rad/s], its ends labelled; not yet the set point's."""
    ends = (_end_behaviour(lo, -1.0, line, spec), _end_behaviour(hi, 1.0, line, spec))
    lo, hi = float(lo), float(hi)
    x1 = sorted((line.x1(lo), line.x1(hi)))
    return Segment(lo, hi, x1[0], x1[1], False, ends,
                   'stable' if ends == ('attracting', 'attracting') else 'unstable')


def _at_setpoint(segments: list[Segment], setpoint: float) -> int:
    """
    Return the index of the segment at the set point (module docstring).

    That is the one holding xhat2 = 0, else the nearest stable one; a
    ModelError if neither exists.
    """
    for i, seg in enumerate(segments):
        if seg.xhat2_lo <= 0.0 <= seg.xhat2_hi:
            return i
    stable = [i for i, seg in enumerate(segments) if seg.stability == 'stable']
    if not stable:
        raise ModelError(f'the arm cannot rest at its set point {setpoint:g} rad and no rest '
                         f'state near it is stable')
    return min(stable, key=lambda i: max(segments[i].xhat2_lo, -segments[i].xhat2_hi))


def _covered(spec: ModelSpec) -> None:
    """
    Raise a ModelError naming what the derivation above does not cover in ``spec``.

    Effects of the sampled loop only (LuGre friction among them) as the
    continuous-time loop refuses them (:func:`~friction_arm.sim.hybrid.loop_parameters`),
    and a loop without compensation.
    """
    loop_parameters(spec)
    if spec.compensation != 'switch':
        raise ModelError('the equilibrium set is derived for the switch-law compensation')


def equilibrium_set(spec: ModelSpec) -> EquilibriumSet:
    """Compute the equilibrium set of the loop ``spec`` at its set point, split into segments."""
    _covered(spec)
    params = spec.controller_model
    line = rest_line(params, spec.gains, spec.setpoint)
    limit = search_limit(line, spec)
    intervals = []
    for lo, hi, mode in _smooth_pieces(line, params, limit):
        intervals += _inside_intervals(lo, hi, mode, line, spec)
    segments = [_segment(lo, hi, line, spec)
                for lo, hi in _merge(intervals, gap=params.eta * 1e-9)]
    k = _at_setpoint(segments, spec.setpoint)
    segments[k] = dataclasses.replace(segments[k], around_origin=True)
    return EquilibriumSet(line, tuple(segments), limit)


def steady_state_bound(spec: ModelSpec) -> float:
    """Return the maximum of |x1 - y_d| [rad] over the equilibrium segment at the set point."""
    return equilibrium_set(spec).bound
