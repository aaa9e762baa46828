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

g is the bordered test function of the kind: a matrix K that is singular
exactly at the bifurcation, bordered with K's singular vectors at the
previous point of the curve (:mod:`~friction_arm.analysis.defining_systems`,
which also gives g's gradient). The Jacobian of the cycle equations comes
from the variational equations and
:func:`~friction_arm.analysis.shooting.parameter_derivative`.

As in :class:`~friction_arm.analysis.continuation.Tracer`, a corrected point is
accepted only within one step of its prediction, with its tangent turned by
less than MAX_TURN and its peak and period close to the previous point's. The
curve also has to keep its switching sequence: where it changes (a stick
phase appears, a grazing), the cycles no longer form one smooth family and
the curve ends there, as it ends where Newton fails or where the second
parameter reaches the end of its range.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .continuation import (
    _signature, BranchPoint, Change, FAST_CONVERGENCE, least_size, MAX_CORRECTIONS,
    MAX_RELATIVE_JUMP, MAX_TURN, STEP_GROWTH, STEP_SHRINK, Tracer
)
from .defining_systems import (
    bifurcation_matrix, border_vectors, bordered_gradient, bordered_value
)
from .shooting import _stick_phases, loop_field, NEWTON_TOL, parameter_derivative, ShootingError
from ..model import loop
from ..model.params import ModelError
from ..model.spec import ModelSpec
from ..sim.hybrid import DEFAULT_TOL, flow, SimulationError

KINDS = ('fold', 'symmetry-breaking', 'period-doubling')
TEST_TOL = 1e-9           # |g| / |K| below this (and the shooting residual): converged
START_DISTANCE = 0.05     # scaled distance the start may move onto the curve
START_CORRECTIONS = 12    # Newton iterations allowed for that
DIVERGED = 3.0            # a Newton iterate this many allowed distances away has diverged
SYMMETRIC_TOL = 1e-6      # |phi_{T/2}(xi) + xi - 2c| / max(1, |xi|) below this: symmetric
REACHED = 'reached'                                   # how a curve's reason begins ...
SEQUENCE_CHANGE = 'the switching sequence changes'    # ... or begins ...
SHARP_TURN = 'the curve turns too sharply'            # ... or says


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

    def scale(self, cycle: BranchPoint, second: float) -> np.ndarray:
        """Return the scales (7,) of the unknowns at a cycle: a Tracer's, and |second|."""
        return np.append(Tracer._scale(cycle.peak, cycle.trough, cycle.period, cycle.value,
                                       least_size(self.first)),
                         max(abs(second), least_size(self.second)))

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

    def jacobians(self, z):
        """Return (Jacobian (4, 6), flow) of the cycle equations at z: what g is made of."""
        _, jac, fl, _ = self.system(z, second_derivative=False)
        return jac, fl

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
                          bordered_gradient(self.kind, self.jacobians, z, phase_row, scale,
                                            border)))
        null = np.linalg.svd(rows * scale)[2][-1]
        null = null if null @ previous_tangent >= 0 else -null
        new_scale = self.scale(cycle, z[6])
        new_border = border_vectors(
            bifurcation_matrix(self.kind, jac, fl, loop_field(spec, z[:4]), new_scale))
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
            matrix = bifurcation_matrix(self.kind, jac, fl, f_prev, w)
            g = bordered_value(matrix, border)
            phase = f_prev @ (z[:4] - prev.cycle.state)
            arclength = tau @ ((z - z_pred) / w)
            if (np.linalg.norm(residual) / max(1.0, np.linalg.norm(z[:4])) < NEWTON_TOL
                    and abs(g) < TEST_TOL * np.linalg.norm(matrix) and abs(arclength) < 1e-9):
                break
            system = np.vstack((jac, np.concatenate((f_prev, [0.0, 0.0, 0.0])),
                                bordered_gradient(self.kind, self.jacobians, z, f_prev, w,
                                                  border), tau / w))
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
        w = self.scale(cycle, z0[6])
        tau = np.zeros(7)
        tau[6] = 1.0
        guess = CurvePoint(cycle, float(z0[6]), tau, w,
                           border_vectors(bifurcation_matrix(self.kind, jac, fl,
                                                             loop_field(spec, xi), w)))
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
    start is a symmetric cycle (its own mirror image about the set point half
    a period on).
    """
    if kind != 'fold':
        return kind == 'symmetry-breaking'
    if half is not None:
        return half
    try:
        end = flow(spec, xi, period / 2, tol).xi
    except SimulationError as err:
        raise ShootingError(f'the start is not a cycle: {err}') from None
    return bool(np.linalg.norm(end - spec.mirrored(xi)) / max(1.0, np.linalg.norm(xi))
                < SYMMETRIC_TOL)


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
    symmetric = spec.keeps_symmetry(first) and spec.keeps_symmetry(second)
    if kind == 'symmetry-breaking' and not symmetric:
        raise ModelError(f'a symmetry-breaking is continued on the half map, but varying {first} '
                         f'or {second} moves the angle of an effect the symmetry needs')
    half = symmetric and _half_map(kind, spec.replace(**{first: value}), xi, period,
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
