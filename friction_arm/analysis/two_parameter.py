"""
Two-parameter continuation of codimension-one bifurcations of limit cycles.

A fold, symmetry-breaking or period-doubling point located on a branch of
cycles in one parameter (:mod:`friction_arm.analysis.continuation`) moves
when a second parameter changes, along a curve in the plane of the two.
:func:`continue_bifurcation` traces that curve by pseudo-arclength
continuation of a minimally extended system in the unknowns
z = (xi (4,), T [s], first, second), the model at (first, second) being
``spec.replace(first=..., second=...)``:

    phi_S(xi) -+ xi = 0                  the cycle (4 equations): full map, S = T,
                                         or half map, S = T/2, of a symmetric cycle
    f(xi_prev) . (xi - xi_prev) = 0      phase condition
    g(z) = 0                             the test function of the bifurcation
    tau . (z - z_pred) / w = 0           arclength (tau: the previous point's unit
                                         tangent, w: the scales of the unknowns)

The test function g is the last component of the solution of

    [ K    b ] [v]   [0]
    [ c^T  0 ] [g] = [1]

with a matrix K that is singular exactly at the bifurcation:

    fold               [[A, d phi_S / dT], [f(xi_prev)^T, 0]] (5, 5), the shooting
                       matrix, A = M - I (full map) or M_half + I (half map)
    symmetry-breaking  M_half - I (4, 4): the half map P = -phi_{T/2} has a multiplier -1
    period-doubling    M + I (4, 4): the full map has a multiplier -1

where M, M_half are the Jacobians of phi_T, phi_{T/2} with the saltation jumps.
b and c are K's left and right singular vectors of its smallest singular value
at the previous point of the curve, which keeps the bordered matrix regular
and g a smooth function of z (about that singular value, with a sign) near the
curve. The Jacobian of the cycle equations comes from the variational
equations and :func:`~friction_arm.analysis.shooting.parameter_derivative`,
the gradient of g from central differences of those Jacobians (a flow with its
Jacobian costs about 0.1 ms).

As in :class:`~friction_arm.analysis.continuation.Tracer`, a corrected point is
accepted only within one step of its prediction, with its tangent turned by
less than MAX_TURN and its peak and period close to the previous point's. The
curve also has to keep its switching sequence: where it changes (a stick
phase appears, a grazing), the cycles no longer form one smooth family and
the curve ends there, as it ends where Newton fails or where the second
parameter reaches the end of its range.

:func:`fold_boundary` is the design tool's boundary of the region without
limit cycles in the study's r family: the last fold in r (III) continued in
alpha and, where its curve ends because the switching sequence of the fold
cycle changes, the fold past that point, found again by one-parameter
continuation in r and continued in turn. In the study's family over alpha in
[0.8, 3] that gives three pieces: III of cycles without stick phases up to
alpha 2.13899, where a stick phase appears at the fold; the fold of cycles
with two stick phases per period from 2.13914 to 2.18433, where two switches
swap order; and the fold of the cycles with the swapped order from 2.18434
on. In the gaps between the pieces the branch of cycles turns exactly where
the switching sequence changes (a non-smooth fold: the largest r of the
branch is that of the grazing cycle), so r(alpha) is continuous there, with
a kink; the boundary interpolates linearly across them. The one-parameter
diagrams (:func:`~friction_arm.analysis.bifurcation.diagram`) do not find
III for alpha >= 1.8 (their simulations never land on its branch): the
boundary there comes from the continuation alone.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import logging

import numpy as np

from .bifurcation import diagram
from .continuation import (
    _signature, BranchPoint, Change, FAST_CONVERGENCE, MAX_CORRECTIONS, MAX_RELATIVE_JUMP,
    MAX_TURN, STEP_GROWTH, STEP_SHRINK, Tracer
)
from .shooting import (
    _stick_phases, bordered, find_cycle, loop_field, NEWTON_TOL, parameter_derivative,
    ShootingError
)
from ..model import loop
from ..model.params import ModelError
from ..model.spec import ModelSpec
from ..sim.hybrid import DEFAULT_TOL, flow, SimulationError

KINDS = ('fold', 'symmetry-breaking', 'period-doubling')
FD_STEP = 1e-6            # relative step of the test function's central differences
TEST_TOL = 1e-9           # |g| / |K| below this (and the shooting residual): converged
START_DISTANCE = 0.05     # scaled distance the start may move onto the curve
START_CORRECTIONS = 12    # Newton iterations allowed for that
DIVERGED = 3.0            # a Newton iterate this many allowed distances away has diverged
SYMMETRIC_TOL = 1e-6      # |phi_{T/2}(xi) + xi| / max(1, |xi|) below this: a symmetric start
REACHED = 'reached'                                   # how a curve's reason begins ...
SEQUENCE_CHANGE = 'the switching sequence changes'    # ... or begins ...
SHARP_TURN = 'the curve turns too sharply'            # ... or says
RESTART_STEP = 1e-3       # alpha: the fold past a curve's end is sought this far past it
RESTART_BACK = 0.01       # relative: ... from a cycle shot at r this much below the end's
TURN_STEP, TURN_GROWTH = 0.02, 4.0    # scaled arclength: a restart's first step, largest step
TURN_REFINEMENT = 10      # a turn at a switching change is traced again this much finer ...
TURN_RETRACES = 4         # ... up to this many times in all
TURNED = 'turned'          # a restart's Tracer stop: its branch comes back in r
SPACING = 0.02            # alpha: the fold boundary's points are at most this far apart

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CurvePoint:
    """
    One point of a bifurcation curve.

    cycle: the cycle at the bifurcation, as a point of the branch in the first
    parameter at the second one's value (value: the first parameter; state (4,),
    period [s], peak [rad], multipliers, signature, ...); second: the second
    parameter's value; tangent (7,): unit tangent of the curve in scaled
    unknowns; scale (7,): the scales w of the unknowns there; border: (b, c),
    the test function's bordering vectors there.
    """

    cycle: BranchPoint
    second: float
    tangent: np.ndarray
    scale: np.ndarray
    border: tuple

    @property
    def z(self) -> np.ndarray:
        return np.append(self.cycle.z, self.second)


@dataclass(frozen=True)
class BifurcationCurve:
    """
    A traced curve of bifurcation points in the plane (first, second).

    kind: "fold", "symmetry-breaking" or "period-doubling"; half_map: whether
    the cycles are symmetric and solved on the half map; first_values,
    second_values, periods [s], peaks [rad] (n,), states (n, 4): the cycle at
    each point, in the order of the curve (from the end towards decreasing
    second to the end towards increasing second, as traced); reason: why the
    curve ended, "towards lower second | towards higher second" when traced
    both ways from its start.
    """

    kind: str
    first: str
    second: str
    half_map: bool
    first_values: np.ndarray
    second_values: np.ndarray
    periods: np.ndarray
    peaks: np.ndarray
    states: np.ndarray
    reason: str

    def as_dict(self) -> dict:
        """Return the curve for JSON: the points under the two parameters' names."""
        return {'kind': self.kind, 'parameters': [self.first, self.second],
                'half_map': self.half_map, 'reason': self.reason,
                'points': [{self.first: float(a), self.second: float(b), 'period': float(T),
                            'peak': float(peak), 'state': [float(v) for v in xi]}
                           for a, b, T, peak, xi in zip(self.first_values, self.second_values,
                                                        self.periods, self.peaks, self.states)]}


class _Slice(Tracer):
    """The plane's cycles at one value ``held`` of the second parameter, in the first."""

    def __init__(self, plane: '_Plane', held: float):
        super().__init__(plane.spec, plane.first, plane.tol)
        self.plane, self.held = plane, float(held)

    def _at(self, value: float) -> ModelSpec:
        return self.plane.spec_at(value, self.held)


class _Plane:
    """The extended system of one kind of bifurcation in the plane (first, second)."""

    def __init__(self, spec: ModelSpec, kind: str, first: str, second: str, half: bool,
                 tol: float):
        self.spec, self.kind, self.first, self.second = spec, kind, first, second
        self.half, self.tol = half, tol

    def spec_at(self, first: float, second: float) -> ModelSpec:
        """Return the model at the parameter values (first, second)."""
        return self.spec.replace(**{self.first: float(first), self.second: float(second)})

    # ------------------------------------------------------------------ the equations
    def system(self, z, second_derivative: bool = True):
        """
        Return (residual (4,), Jacobian (4, 7), flow, model) of the cycle equations at z.

        Without ``second_derivative`` the Jacobian is (4, 6), without the
        column of the second parameter.
        """
        residual, jac, fl, spec = _Slice(self, z[6])._system(z[:6], self.half)
        if not second_derivative:
            return residual, jac, fl, spec
        span = z[4] / 2 if self.half else z[4]
        try:
            d_second = parameter_derivative(spec, self.second, z[:4], span, self.tol,
                                            at=lambda value: self.spec_at(z[5], value))
        except (SimulationError, ModelError) as err:
            raise ShootingError(f'no flow map there: {err}') from None
        return residual, np.column_stack((jac, d_second)), fl, spec

    def matrix(self, jac, fl, phase_row, scale) -> np.ndarray:
        """Return the matrix K (5, 5) or (4, 4), columns scaled, that is singular on the curve."""
        if self.kind == 'fold':
            return np.vstack((jac[:, :5], np.append(phase_row, 0.0))) * scale[:5]
        sign = 1.0 if self.kind == 'period-doubling' else -1.0
        return (fl.jacobian + sign * np.eye(4)) * scale[:4]

    def test(self, z, phase_row, scale, border) -> float:
        """Return the test function g at z."""
        _, jac, fl, _ = self.system(z, second_derivative=False)
        return _bordered_value(self.matrix(jac, fl, phase_row, scale), border)

    def gradient(self, z, phase_row, scale, border) -> np.ndarray:
        """Return dg/dz (7,) by central differences, steps FD_STEP times the scales."""
        out = np.empty(7)
        for j in range(7):
            h = np.zeros(7)
            h[j] = FD_STEP * scale[j]
            out[j] = (self.test(z + h, phase_row, scale, border)
                      - self.test(z - h, phase_row, scale, border)) / (2.0 * h[j])
        return out

    def check_sequence(self, cycle: BranchPoint, fl) -> None:
        """Raise _SequenceChange if the flow's switching sequence is not the cycle's."""
        repeat = 2 if self.half else 1
        signature = _signature(fl.events, repeat)
        if signature != cycle.signature:
            raise _SequenceChange(_sequence_change(cycle.signature, cycle.stick_phases, signature,
                                                   repeat * _stick_phases(fl.events)))

    # ------------------------------------------------------------------ points
    def point(self, z, jac, fl, spec, phase_row, scale, border, previous_tangent) -> CurvePoint:
        """
        Build the CurvePoint at a solution z from the converged Jacobian and flow.

        ``phase_row``, ``scale`` and ``border`` define the test function that z
        solves; its gradient enters the tangent.
        """
        cycle = _Slice(self, z[6])._point(z[:6], jac[:, :6], fl, spec, self.half)
        rows = np.vstack((jac, np.concatenate((loop_field(spec, z[:4]), [0.0, 0.0, 0.0])),
                          self.gradient(z, phase_row, scale, border)))
        null = np.linalg.svd(rows * scale)[2][-1]
        null = null if null @ previous_tangent >= 0 else -null
        new_scale = _scale(cycle, z[6])
        new_border = _border(self.matrix(jac, fl, loop_field(spec, z[:4]), new_scale))
        return CurvePoint(cycle, float(z[6]), null / np.linalg.norm(null), new_scale,
                          new_border)

    def correct(self, prev: CurvePoint, z_pred, tau, radius: float,
                iterations: int = MAX_CORRECTIONS) -> tuple[CurvePoint, int]:
        """
        Find the curve's point on the plane tau . (z - z_pred) / w = 0 by Newton.

        tau (7,) is unit in scaled unknowns, w = prev.scale; the phase
        condition and the test function are those of ``prev``. Return (the
        point, Newton iterations); raise ShootingError if Newton fails or the
        point is more than ``radius`` (scaled) from z_pred.
        """
        w, border = prev.scale, prev.border
        f_prev = loop_field(self.spec_at(prev.cycle.value, prev.second), prev.cycle.state)
        z = np.array(z_pred, dtype=float)
        for iteration in range(1, iterations + 1):
            residual, jac, fl, spec = self.system(z)
            self.check_sequence(prev.cycle, fl)
            matrix = self.matrix(jac, fl, f_prev, w)
            g = _bordered_value(matrix, border)
            phase = f_prev @ (z[:4] - prev.cycle.state)
            arclength = tau @ ((z - z_pred) / w)
            if (np.linalg.norm(residual) / max(1.0, np.linalg.norm(z[:4])) < NEWTON_TOL
                    and abs(g) < TEST_TOL * np.linalg.norm(matrix) and abs(arclength) < 1e-9):
                break
            system = np.vstack((jac, np.concatenate((f_prev, [0.0, 0.0, 0.0])),
                                self.gradient(z, f_prev, w, border), tau / w))
            try:
                step = np.linalg.solve(system, -np.concatenate((residual, [phase, g, arclength])))
            except np.linalg.LinAlgError:
                raise ShootingError('singular extended system') from None
            z = z + step
            if not (np.all(np.isfinite(z)) and z[4] > 0
                    and np.linalg.norm((z - z_pred) / w) <= DIVERGED * radius):
                raise ShootingError('the correction diverged')
        else:
            raise ShootingError(f'no convergence in {iterations} corrections')
        if np.linalg.norm((z - z_pred) / w) > radius:
            raise ShootingError('the corrected point is farther from its prediction than a step')
        return self.point(z, jac, fl, spec, f_prev, w, border, tau), iteration - 1

    def step(self, prev: CurvePoint, ds: float) -> tuple[CurvePoint, int]:
        """
        Return (the next point at scaled arclength ds along prev's tangent, iterations).

        Raise ShootingError if Newton fails or the point jumps: it turns too
        sharply or its peak or period jumps.
        """
        tau = prev.tangent
        point, iterations = self.correct(prev, prev.z + ds * tau * prev.scale, tau, ds)
        a, b = prev.cycle, point.cycle
        if point.tangent @ tau < MAX_TURN:
            raise ShootingError(f'{SHARP_TURN} for this step')
        if (abs(b.period - a.period) > MAX_RELATIVE_JUMP * a.period
                or abs(b.peak - a.peak) > MAX_RELATIVE_JUMP * (a.peak - a.trough)):
            raise ShootingError('peak or period jumped')
        return point, iterations

    def at_second(self, prev: CurvePoint, point: CurvePoint, value: float) -> CurvePoint:
        """Return the curve's point at second = value, between consecutive points prev, point."""
        s = (value - prev.second) / (point.second - prev.second)
        z_pred = prev.z + s * (point.z - prev.z)
        z_pred[6] = value
        tau = np.zeros(7)
        tau[6] = 1.0
        radius = max(np.linalg.norm((point.z - prev.z) / prev.scale), 1e-9)
        return replace(self.correct(prev, z_pred, tau, radius)[0], tangent=point.tangent)

    # ------------------------------------------------------------------ the curve
    def start(self, xi, period: float, first: float) -> CurvePoint:
        """
        Return the curve's point at the model's second value, near (xi, period, first).

        Raise ShootingError when Newton finds none within START_DISTANCE.
        """
        z0 = np.concatenate((xi, [period, first, self.spec.value(self.second)]))
        try:
            _, jac, fl, spec = self.system(z0)
        except ShootingError as err:
            raise ShootingError(f'the start is not a cycle: {err}') from None
        cycle = _Slice(self, z0[6])._point(z0[:6], jac[:, :6], fl, spec, self.half)
        w = _scale(cycle, z0[6])
        tau = np.zeros(7)
        tau[6] = 1.0
        guess = CurvePoint(cycle, float(z0[6]), tau, w,
                           _border(self.matrix(jac, fl, loop_field(spec, xi), w)))
        try:
            return self.correct(guess, z0, tau, START_DISTANCE, START_CORRECTIONS)[0]
        except ShootingError as err:
            raise ShootingError(f'the start is not near a {self.kind} point of the '
                                f"{'half' if self.half else 'full'} map at {self.first} = "
                                f'{first:.6g}, {self.second} = {z0[6]:.6g} ({err})') from None

    def trace(self, first: CurvePoint, lo: float, hi: float, direction: float, through=(),
              ds: float = 0.02, ds_min: float = 1e-5, ds_max: float = 0.08,
              max_points: int = 1000, progress=None) -> tuple[list, str]:
        """
        Continue from ``first`` towards increasing (direction > 0) or decreasing second.

        The curve gets a point exactly at each value of ``through`` it crosses,
        and ends at lo or hi, where Newton fails with a step below ds_min, where
        the switching sequence changes (within a step ds_min), or after
        max_points. Return (the points in the order traced, the reason it ended).
        """
        if np.sign(first.tangent[6] or 1.0) != np.sign(direction):
            first = replace(first, tangent=-first.tangent)
        points = [first]
        marks = sorted(set(through) | {lo, hi})
        sequence_change = None       # since the last accepted point
        while len(points) < max_points:
            prev = points[-1]
            try:
                point, iterations = self.step(prev, ds)
            except ShootingError as err:
                sequence_change = err if isinstance(err, _SequenceChange) else sequence_change
                ds *= STEP_SHRINK
                if ds < ds_min:
                    where = f'{self.first} = {prev.cycle.value:.6g}, {self.second} = ' \
                            f'{prev.second:.6g}'
                    if sequence_change is not None:
                        return points, f'{SEQUENCE_CHANGE} at {where} ({sequence_change})'
                    return points, f'Newton failed at {where} ({err})'
                continue
            sequence_change = None
            crossed = [v for v in marks
                       if min(prev.second, point.second) < v < max(prev.second, point.second)]
            for value in sorted(crossed, reverse=point.second < prev.second):
                try:
                    exact = self.at_second(prev, point, value)
                except ShootingError:
                    continue
                points.append(exact)
                if value in (lo, hi):
                    return points, f'{REACHED} {self.second} = {value:.6g}'
            points.append(point)
            if progress is not None:
                progress(point)
            if not lo <= point.second <= hi:
                return points, 'left the range'
            if iterations <= FAST_CONVERGENCE:
                ds = min(ds * STEP_GROWTH, ds_max)
        return points, f'stopped after {max_points} points'


class _SequenceChange(ShootingError):
    """The corrected point's switching sequence differs from the previous point's."""


def _scale(cycle: BranchPoint, second: float) -> np.ndarray:
    """Return the scales (7,) of the unknowns at a cycle: Tracer's, and |second|."""
    return np.append(Tracer._scale(cycle.peak, cycle.trough, cycle.period, cycle.value),
                     max(abs(second), 1e-9))


def _at_end(value: float, end: float) -> bool:
    """Return whether a value is an end of the range, up to rounding."""
    return abs(value - end) <= 1e-12 * max(1.0, abs(end))


def _sequence_change(old: tuple, old_sticks: int, new: tuple, new_sticks: int) -> str:
    """Return how two switching signatures and stick phases per period differ, in words."""
    change = _difference(old, new)
    if new_sticks != old_sticks:
        change = f'stick phases per period {old_sticks} -> {new_sticks}; {change}'
    return change


def _difference(old: tuple, new: tuple) -> str:
    """Return how two switching signatures differ, in words: crossings per period."""
    old, new = dict(old), dict(new)
    changes = []
    for surface, arm, compensation in sorted(set(old) | set(new)):
        before, after = (d.get((surface, arm, compensation), 0) for d in (old, new))
        if before != after:
            mode = loop.mode_name(arm * loop.N_BRANCHES + compensation)
            changes.append(f'{loop.GUARD_NAMES[surface]} into {mode} {before} -> {after}')
    return 'crossings per period: ' + ', '.join(changes)


def _border(matrix) -> tuple[np.ndarray, np.ndarray]:
    """Return (b, c): the left and right singular vectors of the smallest singular value."""
    u, _, vt = np.linalg.svd(matrix)
    return u[:, -1], vt[-1]


def _bordered_value(matrix, border) -> float:
    """Return g of [[K, b], [c^T, 0]] [v, g] = [0, 1] (ShootingError if singular)."""
    b, c = border
    rhs = np.zeros(len(matrix) + 1)
    rhs[-1] = 1.0
    try:
        return float(np.linalg.solve(bordered(matrix, [b], [c]), rhs)[-1])
    except np.linalg.LinAlgError:
        raise ShootingError('singular bordered test matrix') from None


def _start_values(start) -> tuple[np.ndarray, float, float, bool | None]:
    """Return (state (4,), period, first's value, half map?) of a start (continue_bifurcation)."""
    if isinstance(start, Change):
        start = start.at
    if isinstance(start, BranchPoint):
        return start.state, start.period, start.value, start.half_multipliers is not None
    message = 'a start is a BranchPoint, a Change or (state (4,), period, value of first)'
    try:
        xi, period, value = start
        xi, period, value = np.asarray(xi, dtype=float), float(period), float(value)
    except (TypeError, ValueError):
        raise ModelError(message) from None
    if xi.shape != (4,) or not np.all(np.isfinite(xi)) or not period > 0:
        raise ModelError(message)
    return xi, period, value, None


def _half_map(kind: str, spec: ModelSpec, xi, period: float, half, tol: float) -> bool:
    """
    Return whether the curve is solved on the half map.

    Symmetry-breaking is a property of the half map, period-doubling of the
    full one; a fold is the start branch's, or that of the half map if the
    start is a symmetric cycle.
    """
    if kind != 'fold':
        return kind == 'symmetry-breaking'
    if half is not None:
        return half
    try:
        end = flow(spec, xi, period / 2, tol).xi
    except SimulationError as err:
        raise ShootingError(f'the start is not a cycle: {err}') from None
    return bool(np.linalg.norm(end + xi) / max(1.0, np.linalg.norm(xi)) < SYMMETRIC_TOL)


def check_plane(spec: ModelSpec, kind: str, first: str, second: str, lo: float,
                hi: float) -> None:
    """Raise a ModelError (one line) unless the kind, the two names and [lo, hi] make sense."""
    if kind not in KINDS:
        raise ModelError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    values = spec.value(first), spec.value(second)      # an unknown name fails here
    if first == second:
        raise ModelError(f'the two parameters must differ, got {first} twice')
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ModelError(f'need a finite range lo < hi for {second}, got [{lo}, {hi}]')
    if not (lo <= values[1] <= hi or _at_end(values[1], lo) or _at_end(values[1], hi)):
        raise ModelError(f'the start has {second} = {values[1]:.6g}, outside [{lo}, {hi}]')
    wanted = [v + 1e-2 * spec.parameter_scale(n) for v, n in zip(values, (first, second))]
    moved = spec.replace(**dict(zip((first, second), wanted)))
    if not np.allclose((moved.value(first), moved.value(second)), wanted, rtol=1e-9):
        raise ModelError(f'{first} and {second} cannot be set independently (setting one '
                         'changes the other)')


def continue_bifurcation(spec: ModelSpec, kind: str, first: str, second: str, start,
                         lo: float, hi: float, *, tol: float = DEFAULT_TOL, through=(),
                         half: bool | None = None, max_points: int = 1000,
                         progress=None) -> BifurcationCurve:
    """
    Trace a curve of bifurcation points of ``kind`` in the plane (first, second).

    kind: "fold", "symmetry-breaking" (a half-map multiplier -1) or
    "period-doubling" (a full-map multiplier -1). first, second: names of
    :meth:`ModelSpec.replace`. start: a located bifurcation of ``spec`` in
    ``first`` (the Change from a Tracer or a Diagram's curves, its BranchPoint,
    or (state (4,), period [s], value of first)), at the spec's value of
    ``second``; it is corrected onto the curve first. half (folds only): solve
    on the half map (symmetric cycles); by default the map of the start's
    branch, or for a start given as numbers the half map if it is symmetric
    (symmetry-breaking is always on the half map, period-doubling on the full
    one). The curve is traced while lo <= second <= hi, both ways when the
    start is inside, with points exactly at lo, hi and each value in
    ``through``; max_points bounds each way. ``progress(point)`` is called
    with the CurvePoint of every continuation step.

    Raise ModelError for a bad kind, name or range, ShootingError when the
    start is not near a bifurcation of that kind.
    """
    return _continue(spec, kind, first, second, start, lo, hi, tol, through, half, max_points,
                     progress)[0]


def _continue(spec: ModelSpec, kind: str, first: str, second: str, start, lo: float, hi: float,
              tol: float, through, half: bool | None, max_points: int,
              progress) -> tuple[BifurcationCurve, dict]:
    """
    Trace the curve of :func:`continue_bifurcation` (same arguments); return it and its ends.

    The ends are {-1.0: (the last CurvePoint towards lower second, why the
    curve ended there), 1.0: (the same towards higher second)}; the reason
    is None at an end of the range where the start lies.
    """
    check_plane(spec, kind, first, second, lo, hi)
    xi, period, value, start_half = _start_values(start)
    half = _half_map(kind, spec.replace(**{first: value}), xi, period,
                     start_half if half is None else half, tol)
    plane = _Plane(spec, kind, first, second, half, tol)
    origin = plane.start(xi, period, value)
    traced = {}
    for direction, end in ((-1.0, lo), (1.0, hi)):
        traced[direction] = ([origin], None) if _at_end(origin.second, end) else plane.trace(
            origin, lo, hi, direction, through, max_points=max_points, progress=progress)
    points = traced[-1.0][0][::-1] + traced[1.0][0][1:]
    curve = BifurcationCurve(
        kind=kind, first=first, second=second, half_map=half,
        first_values=np.array([p.cycle.value for p in points]),
        second_values=np.array([p.second for p in points]),
        periods=np.array([p.cycle.period for p in points]),
        peaks=np.array([p.cycle.peak for p in points]),
        states=np.array([p.cycle.state for p in points]),
        reason=' | '.join(reason for _, reason in traced.values() if reason))
    return curve, {direction: (line[-1], reason) for direction, (line, reason) in traced.items()}


class NoFold(ShootingError):
    """The one-parameter diagram in r has no fold of limit cycles."""


def last_fold(spec: ModelSpec, r_lo: float, r_hi: float, tol: float = DEFAULT_TOL) -> Change:
    """
    Return the fold of cycles at the largest r in [r_lo, r_hi] of the one-parameter diagram.

    In the study's r family this is III, beyond which the diagram has no
    limit cycle. Raise NoFold if the diagram has no fold.
    """
    folds = [change for curve in diagram(spec, 'r', r_lo, r_hi, tol=tol).curves
             for change in curve.changes if change.kind == 'fold']
    if not folds:
        raise NoFold(f'no fold of limit cycles in r over [{r_lo:g}, {r_hi:g}] at '
                     f"alpha = {spec.value('alpha'):.6g}")
    return max(folds, key=lambda change: change.at.value)


@dataclass(frozen=True)
class FoldBoundary:
    """
    The boundary r(alpha) of the gains without limit cycles in the study's r family.

    pieces: the fold curves (BifurcationCurve, first "r", second "alpha")
    that make it up, in the order found, each with the reason it ended;
    events: where consecutive pieces meet, sorted by alpha, each {"alpha",
    "r": where the piece that ended stopped, "next_alpha", "next_r": the
    adjoining end of the next piece, "change": how the switching sequence of
    the fold cycle differs between the two}; alpha_range: the range traced
    (the one asked for, widened to the start's alpha); stops: why the
    boundary does not reach its ends (empty when it does).
    """

    pieces: tuple
    events: tuple
    alpha_range: tuple
    stops: tuple

    def points(self) -> list[dict]:
        """Return the points of all pieces, [{"alpha", "r"}] sorted by alpha."""
        return sorted(({'alpha': float(a), 'r': float(r)} for piece in self.pieces
                       for a, r in zip(piece.second_values, piece.first_values)),
                      key=lambda point: point['alpha'])

    @property
    def covered(self) -> tuple[float, float]:
        """Return (alpha_min, alpha_max) of the points."""
        alphas = [a for piece in self.pieces for a in piece.second_values]
        return float(min(alphas)), float(max(alphas))

    def r_at(self, alpha: float) -> float:
        """
        Return the boundary's r at ``alpha``, linear between the sorted points.

        Raise ValueError outside the covered range.
        """
        lo, hi = self.covered
        if not lo <= alpha <= hi:
            raise ValueError(f'alpha = {alpha:.6g} is outside the range the fold boundary '
                             f'covers, [{lo:.6g}, {hi:.6g}]')
        points = self.points()
        return float(np.interp(alpha, [p['alpha'] for p in points], [p['r'] for p in points]))

    def fold_cycle(self, alpha: float) -> tuple[np.ndarray, float, float]:
        """
        Return (state (4,), period [s], r) of the fold cycle at a point of the boundary.

        ``alpha`` must be one of the boundary's points (give it in ``alphas``);
        raise ValueError otherwise.
        """
        for piece in self.pieces:
            k = np.flatnonzero(np.abs(piece.second_values - alpha) <= 1e-12)
            if k.size:
                return piece.states[k[0]].copy(), float(piece.periods[k[0]]), \
                    float(piece.first_values[k[0]])
        raise ValueError(f'alpha = {alpha:.6g} is not a point of the fold boundary')

    def as_dict(self) -> dict:
        """Return the boundary for JSON: its points, events and pieces."""
        return {'alpha_range': list(self.alpha_range), 'covered': list(self.covered),
                'stops': list(self.stops), 'points': self.points(), 'events': list(self.events),
                'pieces': [piece.as_dict() for piece in self.pieces]}


def fold_boundary(spec: ModelSpec, alpha_lo: float, alpha_hi: float, r_lo: float, r_hi: float, *,
                  alphas=(), spacing: float = SPACING, tol: float = DEFAULT_TOL,
                  progress=None) -> FoldBoundary:
    """
    Return the boundary of the gains without limit cycles over alpha in [alpha_lo, alpha_hi].

    The last fold in r (:func:`last_fold`, III) is found on the diagram over
    [r_lo, r_hi] at the spec's alpha, which must be one where the diagram
    finds III: in the study's family below 1.8 (the study's 1.2, say);
    above, the diagram's last fold is another, lower one (r = 7.28 at alpha
    1.8, 4.27 at 2.5, where III is at 10.28, 6.62) and the boundary would be
    wrong. III is continued in (r, alpha) over [alpha_lo, alpha_hi], widened
    to the spec's alpha if that lies outside, with points at each value in
    ``alphas``, at most ``spacing`` apart in alpha (a grid from the range's
    lower end) and at the ends of the range.
    Where a piece of the curve ends inside the range because the switching
    sequence of its cycles changes (or it turns sharply there), the fold
    past that end is found again: the end's cycle, shot RESTART_STEP further
    in alpha and RESTART_BACK lower in r, is traced in r until its branch
    turns, and that fold is continued in turn. This repeats towards each end
    of the range until it is reached or a restart fails (the reason is in
    ``stops`` and logged as a warning). ``progress(point)`` is called with
    the CurvePoint of every continuation step.

    Where pieces meet, r(alpha) is continuous, with a kink: the branch of
    cycles turns exactly where the fold cycle's switching sequence changes.
    With points SPACING = 0.02 apart, r_at's linear interpolation is within
    about 1e-4 of r (relative) over alpha in [0.8, 3].
    """
    if not (np.isfinite(alpha_lo) and np.isfinite(alpha_hi) and alpha_lo < alpha_hi):
        raise ModelError(f'need a finite range alpha_lo < alpha_hi, got [{alpha_lo}, {alpha_hi}]')
    if not spacing > 0:
        raise ModelError(f'the spacing of the points must be positive, got {spacing}')
    lo, hi = min(alpha_lo, spec.value('alpha')), max(alpha_hi, spec.value('alpha'))
    trace = _fold_tracer(lo, hi, set(alphas) | _grid(lo, hi, spacing), tol, progress)
    first, ends = trace(spec, last_fold(spec, r_lo, r_hi, tol))
    pieces, events, stops = [first], [], []
    for direction in (-1.0, 1.0):
        more, met, stop = _extend(trace, spec, ends[direction], direction, (lo, hi),
                                  (r_lo, r_hi), tol)
        pieces += more
        events += met
        stops += [stop] if stop else []
    boundary = FoldBoundary(tuple(pieces), tuple(sorted(events, key=lambda e: e['alpha'])),
                            (lo, hi), tuple(stops))
    if stops:
        log.warning('the fold boundary covers alpha in [%.6g, %.6g] only: %s',
                    *boundary.covered, '; '.join(stops))
    return boundary


def _grid(lo: float, hi: float, spacing: float) -> set[float]:
    """Return the inner values of the evenly spaced grid over [lo, hi], at most spacing apart."""
    count = int(np.ceil((hi - lo) / spacing))
    return set(np.round(np.linspace(lo, hi, count + 1), 10)[1:-1].tolist())


def _extend(trace, spec: ModelSpec, end: tuple, direction: float, alpha_range: tuple,
            r_range: tuple, tol: float) -> tuple[list, list, str | None]:
    """
    Continue the boundary past a fold curve's end towards ``direction``, piece by piece.

    end: (the curve's last CurvePoint that way, why it ended there, None at
    the range's end). Return (the new pieces, the events where they meet,
    why it stopped short of the range's end or None).
    """
    pieces, events = [], []
    point, reason = end
    while reason is not None and not reason.startswith(REACHED):
        if not (reason.startswith(SEQUENCE_CHANGE) or SHARP_TURN in reason):
            return pieces, events, f'the fold curve ends: {reason}'
        try:
            curve, ends = trace(*_restart(spec, point, direction, alpha_range, r_range, tol))
        except (ShootingError, SimulationError) as err:
            return pieces, events, f'no fold found past alpha = {point.second:.6g}: {err}'
        start = ends[-direction][0]
        if direction * (start.second - point.second) <= 0:
            return pieces, events, (f'the fold found past alpha = {point.second:.6g} reaches '
                                    f'back to alpha = {start.second:.6g}')
        pieces.append(curve)
        events.append(_event(point, start, reason))
        point, reason = ends[direction]
    return pieces, events, None


def _fold_tracer(alpha_lo: float, alpha_hi: float, alphas, tol: float, progress):
    """Return trace(spec, start) -> (curve, ends): :func:`_continue` of a fold in (r, alpha)."""
    def trace(spec: ModelSpec, start) -> tuple[BifurcationCurve, dict]:
        return _continue(spec, 'fold', 'r', 'alpha', start, alpha_lo, alpha_hi, tol, alphas,
                         None, 1000, progress)
    return trace


def _restart(spec: ModelSpec, end: CurvePoint, direction: float, alpha_range: tuple,
             r_range: tuple, tol: float) -> tuple[ModelSpec, Change]:
    """
    Locate the fold in r just past a fold curve's end: (the model there, the fold).

    The end's cycle, shot at alpha RESTART_STEP past the end (towards
    ``direction``, within alpha_range) and RESTART_BACK below its r, is
    traced towards larger r until the branch turns (:func:`_turn`). Raise
    ShootingError if shooting fails there or the branch does not turn
    within r_range.
    """
    alpha = float(np.clip(end.second + direction * RESTART_STEP, *alpha_range))
    at = spec.replace(alpha=alpha, r=(1.0 - RESTART_BACK) * end.cycle.value)
    cycle = find_cycle(at, (end.cycle.state, end.cycle.period), tol)
    return at, _turn(at, cycle, r_range, tol)


def _turn(spec: ModelSpec, cycle, r_range: tuple, tol: float) -> Change:
    """
    Return the fold where the branch of ``cycle`` (a cycle of ``spec``) first turns in r.

    The branch is traced towards larger r until it turns. Where it turns
    within one step of a change of its switching sequence, that step is
    traced again, TURN_REFINEMENT times finer, up to TURN_RETRACES times,
    until the fold lies on one switching sequence (located to LOCATE_TOL in
    r). Raise ShootingError when the branch leaves r_range or Newton fails
    before it turns.
    """
    tracer = Tracer(spec, 'r', tol)
    point, half = tracer.first_point(cycle)
    ds = TURN_STEP
    for _ in range(TURN_RETRACES):
        branch = tracer.trace(point, half, *r_range, ds=ds, ds_max=TURN_GROWTH * ds,
                              stop=_turned)
        if branch.ends != TURNED:
            raise ShootingError(f"the branch in r at alpha = {spec.value('alpha'):.6g} does "
                                f'not turn ({branch.ends})')
        change = branch.changes[-1]
        if change.kind == 'fold':
            return change
        point = change.before
        ds = (change.after.arclength - change.before.arclength) / TURN_REFINEMENT
    raise ShootingError(f"the branch in r at alpha = {spec.value('alpha'):.6g} turns where "
                        f'its switching sequence changes, at r = {change.at.value:.6g}')


def _turned(point: BranchPoint) -> str | None:
    """Return TURNED once a branch traced towards larger r comes back (a Tracer stop)."""
    return TURNED if point.tangent[5] < 0 else None


def _event(end: CurvePoint, next_end: CurvePoint, reason: str) -> dict:
    """Return where a fold curve ended and the next one begins, and what changed between."""
    old, new = end.cycle, next_end.cycle
    change = reason if old.signature == new.signature else _sequence_change(
        old.signature, old.stick_phases, new.signature, new.stick_phases)
    return {'alpha': end.second, 'r': old.value, 'next_alpha': next_end.second,
            'next_r': new.value, 'change': change}
