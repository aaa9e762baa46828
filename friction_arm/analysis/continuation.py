"""
Pseudo-arclength continuation of limit cycles in one named parameter, shooting as corrector.

A branch is a curve of solutions z = (xi (4,), T [s], lambda) of

    full map:  phi_T(xi; lambda) - xi = 0             (any cycle)
    half map:  phi_{T/2}(xi; lambda) + xi - 2 c = 0    (a symmetric cycle, its own mirror
                                                       image half a period on)

where c = [y_d, 0, y_d, 0] is the set point the loop is odd-symmetric about
(:meth:`ModelSpec.mirrored`; the origin by default). Peaks and troughs are
those of x1 - y_d.

with the phase condition f(xi_prev) . (xi - xi_prev) = 0 (the new point lies on
the plane through the previous one normal to the flow) and the arclength
condition tau . (z - z_pred) / w = 0, where tau is the unit tangent at the
previous point in scaled unknowns, z_pred = z_prev + ds w tau its prediction
and w scales the unknowns (the state by the cycle's amplitude, T by the
period, lambda by its own size) so that ds is a relative step. Newton's method
solves the bordered system (:func:`friction_arm.analysis.shooting.bordered`)

    [ A            dphi/dT   dphi/dlambda ] [dxi    ]     [ residual ]
    [ f(xi_prev)^T    0           0       ] [dT     ] = - [ phase    ]
    [               tau^T / w             ] [dlambda]     [ arclength]

with A = M - I (full map) or M_half + I (half map); M includes the saltation
jumps at every switching event, and d phi / d lambda comes from
:func:`~friction_arm.analysis.shooting.parameter_derivative`.

Every point records its Floquet multipliers and, on a symmetric branch, the
multipliers of the half map P = -phi_{T/2}, whose fixed points are the
symmetric cycles (the full multipliers are their squares). A corrected point
is accepted only when it lies within one step of its prediction, its tangent
turns by less than MAX_TURN and its peak and period stay close to the
previous point's: no silent jump to another branch.

Changes along a branch are found between consecutive points and located by
bisection in arclength to LOCATE_TOL in the parameter:

- fold: the parameter's component of the tangent changes sign;
- a multiplier crosses the unit circle (the count outside changes): through
  +1 a fold, through -1 symmetry-breaking (half map of a symmetric branch)
  or period doubling (full map), a complex pair a torus;
- the switching sequence changes (a stick phase appears or vanishes, a
  grazing): together with a multiplier jumping across the unit circle this
  is a discontinuous bifurcation; when bisection finds the two apart, they
  are two changes, a "switching" one and the crossing.

The bisection follows the kind of change it was asked to locate, so that two
changes between the same two points are not mixed up. At a period doubling
the cycle of twice the period leaves the branch along the critical
eigenvector of the monodromy matrix (:func:`leave_period_doubling`), to be
traced as a curve of its own on the twice-period map;
:meth:`BranchPoint.repeat_offset` tells a cycle from a shorter one traversed
several times.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .shooting import (
    _is_symmetric, _stick_phases, bordered, Cycle, floquet_multipliers, loop_field, NEWTON_TOL,
    parameter_derivative, repeat_offset, ShootingError
)
from ..model.loop import N_BRANCHES
from ..model.params import ModelError
from ..model.spec import ANGLE_NAMES, ANGLE_SIZE, ModelSpec, SETPOINT
from ..sim.hybrid import DEFAULT_TOL, flow, SimulationError

MAX_CORRECTIONS = 7
STEP_GROWTH, STEP_SHRINK = 1.3, 0.5
FAST_CONVERGENCE = 3       # Newton iterations at most for the step to grow
DIVERGED = 3.0            # a Newton iterate this many steps from its prediction has diverged
MAX_TURN = 0.8             # cosine: tangents of consecutive points at least this aligned
MAX_RELATIVE_JUMP = 0.2    # peak or period changing more than this share: a jump
LOCATE_TOL = 1e-3          # bifurcations are located to this in the parameter
DOUBLING_STEPS = (0.03, 0.01, 0.1)   # scaled steps off a period doubling, tried in turn
PARENT_AT = 5e-3           # share of the swing: a cycle this close to its image 1/k of a period
#                            later is one of 1/k the period traversed k times
UNIT_CIRCLE_TOL = 1e-6     # |mu| within this of 1 counts as on the circle (the trivial one)
_CENTER_SLOPE = np.array([1.0, 0.0, 1.0, 0.0])   # d center / d setpoint


@dataclass(frozen=True)
class BranchPoint:
    """
    One cycle on a branch.

    value: the parameter; state (4,), period [s], peak and trough: max and min
    of x1 - y_d over the cycle [rad] (y_d the set point);
    floquet_multipliers (4,) complex (trivial
    first); half_multipliers (3,): the half map's nontrivial ones (symmetric
    branches, else None); stable; symmetric; stick_phases per period;
    signature: ((switching surface, arm mode after, compensation mode after),
    crossings per period) pairs, which change at a discontinuous bifurcation;
    tangent (6,): unit, scaled; arclength: s along the traced curve (scaled
    units).
    """

    value: float
    state: np.ndarray
    period: float
    peak: float
    trough: float
    floquet_multipliers: np.ndarray
    half_multipliers: np.ndarray | None
    stable: bool
    symmetric: bool
    stick_phases: int
    signature: tuple
    tangent: np.ndarray
    arclength: float = 0.0

    @property
    def z(self) -> np.ndarray:
        return np.concatenate((self.state, [self.period, self.value]))

    @property
    def critical(self) -> np.ndarray:
        """
        Return the multipliers whose crossings the branch watches.

        These are the half map's on a symmetric branch, else the nontrivial
        full ones.
        """
        return self.half_multipliers if self.half_multipliers is not None \
            else self.floquet_multipliers[1:]

    @property
    def unstable_count(self) -> int:
        return int(np.sum(np.abs(self.critical) > 1.0))

    def repeat_offset(self, spec: ModelSpec, tol: float = DEFAULT_TOL,
                      times: int = 2) -> np.ndarray:
        """Return :func:`~.shooting.repeat_offset` (4,) of this cycle, ``spec`` at its value."""
        return repeat_offset(spec, self.state, self.period, self.peak - self.trough, tol, times)

    def mirrored(self, spec: ModelSpec) -> 'BranchPoint':
        """Return the mirror image of this cycle about the set point of ``spec`` (at its value)."""
        return replace(self, state=spec.mirrored(self.state), peak=-self.trough, trough=-self.peak)

    def as_dict(self) -> dict:
        """
        JSON-ready; the parameter's value under "r", whatever the parameter.

        ``state``: a point of the cycle (a guess to shoot it from, with its period).
        """
        return {'r': self.value, 'peak': self.peak, 'period': self.period,
                'stable': self.stable, 'symmetric': self.symmetric,
                'stick_phases': self.stick_phases,
                'floquet_multipliers': [[float(m.real), float(m.imag)]
                                        for m in self.floquet_multipliers],
                'state': [float(v) for v in self.state]}


@dataclass(frozen=True)
class Change:
    """
    A change located between points ``index - 1`` and ``index`` of a branch.

    The two points within LOCATE_TOL on either side of it, ``before`` and
    ``after`` in the direction it was traced, are on the branch.

    kind: "fold", "symmetry-breaking", "period-doubling", "torus",
    "discontinuous" or "switching" (the switching sequence changed with no
    multiplier crossing); at: the located point; before, after: points
    on either side within LOCATE_TOL.
    """

    kind: str
    index: int
    at: BranchPoint
    before: BranchPoint
    after: BranchPoint


@dataclass
class Branch:
    """
    Points in arclength order, the changes located along them, and how the curve ended.

    multiple: the cycles' period in periods of the cycles the doublings began
    from (1 on a branch not born at a period doubling, 2 after one, 4 after
    two); origin: the period-doubling point the curve is born at (or None).
    """

    parameter: str
    half_map: bool
    points: list = field(default_factory=list)
    changes: list = field(default_factory=list)
    ends: str = ''
    multiple: int = 1
    origin: BranchPoint | None = None


def least_size(name: str) -> float:
    """Return the least size steps in parameter ``name`` are scaled by (ANGLE_SIZE: an angle)."""
    return ANGLE_SIZE if name in ANGLE_NAMES else 1e-9


class Tracer:
    """
    Continuation of cycles of ``spec`` in the parameter ``name`` at tolerance ``tol``.

    ``least``: the least size the parameter's steps are scaled by (ANGLE_SIZE for
    an angle, which may be 0: a set point of 0 rad is no small set point).
    """

    def __init__(self, spec: ModelSpec, name: str, tol: float = DEFAULT_TOL):
        self.spec, self.name, self.tol = spec, name, tol
        spec.value(name)                       # an unknown name fails here
        self.least = least_size(name)

    # ------------------------------------------------------------------ the equations
    def _at(self, value: float) -> ModelSpec:
        return self.spec.replace(**{self.name: float(value)})

    def _system(self, z, half: bool):
        """(residual (4,), Jacobian (4, 6), flow, spec) of the full or half map at z."""
        span = z[4] / 2 if half else z[4]
        try:
            spec = self._at(z[5])
            fl = flow(spec, z[:4], span, self.tol)
            dlam = parameter_derivative(spec, self.name, z[:4], span, self.tol, at=self._at)
        except (SimulationError, ModelError) as err:
            raise ShootingError(f'no flow map there: {err}') from None
        jac = np.empty((4, 6))
        jac[:, 4] = loop_field(spec, fl.xi, fl.mode) * (span / z[4])
        if half:
            jac[:, :4] = fl.jacobian + np.eye(4)
            # the mirror image moves with a set point varied
            jac[:, 5] = dlam - (2.0 * _CENTER_SLOPE if self.name == SETPOINT else 0.0)
            return fl.xi - spec.mirrored(z[:4]), jac, fl, spec
        jac[:, :4] = fl.jacobian - np.eye(4)
        jac[:, 5] = dlam
        return fl.xi - z[:4], jac, fl, spec

    @staticmethod
    def _scale(peak: float, trough: float, period: float, value: float,
               least: float = 1e-9) -> np.ndarray:
        """Return the scales (6,) of the unknowns: the swing, the period, |value| (>= least)."""
        amplitude = max(peak - trough, 1e-6)
        return np.concatenate((np.full(4, amplitude), [period, max(abs(value), least)]))

    def _point(self, z, jac, fl, spec, half: bool, previous_tangent=None,
               arclength: float = 0.0) -> BranchPoint:
        """Build the BranchPoint at a solution z from the converged Jacobian and flow."""
        xi, T = z[:4], z[4]
        f0 = loop_field(spec, xi)
        x1 = np.concatenate(([xi[0]], fl.extrema_xi[:, 0])) - spec.setpoint
        if half:
            values = floquet_multipliers(-fl.jacobian, f0)
            half_multipliers = values[1:]
            multipliers = values ** 2
            peak, trough = float(max(x1.max(), -x1.min())), float(min(x1.min(), -x1.max()))
            signature = _signature(fl.events, 2)
            sticks, symmetric = 2 * _stick_phases(fl.events), True
        else:
            multipliers = floquet_multipliers(fl.jacobian, f0)
            half_multipliers = None
            peak, trough = float(x1.max()), float(x1.min())
            signature = _signature(fl.events, 1)
            sticks, symmetric = _stick_phases(fl.events), _is_symmetric(spec, fl, T)
        w = self._scale(peak, trough, T, z[5], self.least)
        rows = np.vstack((jac, np.concatenate((f0, [0.0, 0.0]))))
        null = np.linalg.svd(rows * w)[2][-1]
        if previous_tangent is not None:
            null = null if null @ previous_tangent >= 0 else -null
        return BranchPoint(
            value=float(z[5]), state=np.array(xi, dtype=float), period=float(T), peak=peak,
            trough=trough, floquet_multipliers=multipliers, half_multipliers=half_multipliers,
            stable=bool(np.all(np.abs(multipliers[1:]) < 1.0)), symmetric=symmetric,
            stick_phases=int(sticks), signature=signature,
            tangent=null / np.linalg.norm(null), arclength=arclength)

    # ------------------------------------------------------------------ one point
    def first_point(self, cycle: Cycle, half: bool | None = None) -> tuple[BranchPoint, bool]:
        """(BranchPoint, half map?) of a cycle of ``spec`` found by shooting."""
        half = cycle.symmetric if half is None else half
        z = np.concatenate((cycle.state, [cycle.period, self.spec.value(self.name)]))
        _, jac, fl, spec = self._system(z, half)
        return self._point(z, jac, fl, spec, half), half

    def correct(self, prev: BranchPoint, ds: float, half: bool, *,
                leaving: bool = False) -> tuple[BranchPoint, int]:
        """
        Find the point at scaled arclength ds from ``prev`` along its tangent by Newton.

        Return (the point, Newton iterations); raise ShootingError if Newton
        fails or the point is not the branch's next. ``leaving``: ``prev``'s
        tangent is the direction of another curve through a branch point
        (:func:`leave_period_doubling`), so the corrected point need not lie
        within a step of the prediction nor turn little from it.
        """
        w = self._scale(prev.peak, prev.trough, prev.period, prev.value, self.least)
        tau = prev.tangent
        z_pred = prev.z + ds * tau * w
        z = z_pred.copy()
        f_prev = loop_field(self._at(prev.value), prev.state)
        for iteration in range(1, MAX_CORRECTIONS + 1):
            residual, jac, fl, spec = self._system(z, half)
            phase = f_prev @ (z[:4] - prev.state)
            arclength = tau @ ((z - z_pred) / w)
            if (np.linalg.norm(residual) / max(1.0, np.linalg.norm(z[:4])) < NEWTON_TOL
                    and abs(arclength) < 1e-9):
                break
            system = bordered(jac[:, :4], [jac[:, 4], jac[:, 5]],
                              [np.concatenate((f_prev, [0.0, 0.0])), tau / w])
            try:
                step = np.linalg.solve(system, -np.concatenate((residual, [phase, arclength])))
            except np.linalg.LinAlgError:
                raise ShootingError('singular continuation system') from None
            z = z + step
            if not (np.all(np.isfinite(z)) and z[4] > 0
                    and np.linalg.norm((z - z_pred) / w) <= DIVERGED * abs(ds)):
                raise ShootingError('the correction diverged')
        else:
            raise ShootingError(f'no convergence in {MAX_CORRECTIONS} corrections')
        if not leaving and np.linalg.norm((z - z_pred) / w) > abs(ds):
            raise ShootingError('the corrected point is farther from its prediction than a step')
        point = self._point(z, jac, fl, spec, half, tau, prev.arclength + ds)
        if not leaving and point.tangent @ tau < MAX_TURN:
            raise ShootingError('the branch turns too sharply for this step')
        if (abs(point.period - prev.period) > MAX_RELATIVE_JUMP * prev.period
                or abs(point.peak - prev.peak) > MAX_RELATIVE_JUMP * (prev.peak - prev.trough)):
            raise ShootingError('peak or period jumped')
        return point, iteration - 1

    # ------------------------------------------------------------------ changes
    @staticmethod
    def _crossing(a: BranchPoint, b: BranchPoint, half: bool) -> str | None:
        """Return the kind of multiplier crossing between a and b, or None."""
        if a.unstable_count == b.unstable_count:
            return None
        outside = b if b.unstable_count > a.unstable_count else a
        inside = a if outside is b else b
        # the multiplier that crossed: outside the circle in one, nearest to the circle
        candidates = [m for m in outside.critical if abs(m) > 1.0]
        crossed = min(candidates, key=lambda m: min(abs(abs(m) - abs(n)) for n in inside.critical))
        if abs(crossed.imag) > 1e-9 * abs(crossed):
            return 'torus'
        if crossed.real > 0:
            return 'fold'
        return 'symmetry-breaking' if half else 'period-doubling'

    def _kind(self, a: BranchPoint, b: BranchPoint, half: bool) -> str | None:
        """Return what changes between consecutive points a and b (None: nothing)."""
        crossing = self._crossing(a, b, half)
        if a.signature != b.signature:
            return 'discontinuous' if crossing is not None else 'switching'
        if np.sign(a.tangent[5]) != np.sign(b.tangent[5]):
            return 'fold'
        return crossing

    def _passed(self, a: BranchPoint, b: BranchPoint, kind: str, half: bool) -> bool:
        """
        Return whether a change of ``kind`` lies between a and b.

        The switching sequence differs ("switching", "discontinuous"), the
        tangent's parameter component changes sign (a fold), or a multiplier
        crosses the unit circle as ``kind`` says.
        """
        if kind in ('switching', 'discontinuous'):
            return a.signature != b.signature
        if kind == 'fold' and np.sign(a.tangent[5]) != np.sign(b.tangent[5]):
            return True
        return self._crossing(a, b, half) == kind

    def locate(self, a: BranchPoint, b: BranchPoint, kind: str, half: bool) -> Change:
        """
        Bisect in arclength between consecutive points a and b, where ``kind`` changes.

        Each half keeps the side where the change of ``kind`` lies
        (:meth:`_passed`), so that another change between a and b does not
        draw the bisection away; it goes on until the points are LOCATE_TOL
        apart in the parameter. Return the Change at the midpoint.
        """
        lo, hi = a, b
        while abs(hi.value - lo.value) > LOCATE_TOL:
            try:
                mid = self.correct(lo, 0.5 * (hi.arclength - lo.arclength), half)[0]
            except ShootingError:
                break
            if self._passed(lo, mid, kind, half):
                hi = mid
            else:
                lo = mid
            if abs(hi.arclength - lo.arclength) < 1e-12:
                break
        at = lo if kind == 'fold' and abs(lo.tangent[5]) < abs(hi.tangent[5]) else hi
        return Change(kind, 0, at, lo, hi)

    def _located(self, a: BranchPoint, b: BranchPoint, kind: str, half: bool) -> list[Change]:
        """
        Locate the change of ``kind`` between consecutive points a and b.

        A "discontinuous" one (a switching change with a multiplier crossing)
        is located by its switching change; when the multiplier does not cross
        there (within LOCATE_TOL), it is two changes: the "switching" one, and
        the crossing, located on the side where it is.
        """
        change = self.locate(a, b, kind, half)
        if kind != 'discontinuous' or self._crossing(change.before, change.after, half):
            return [change]
        out = [replace(change, kind='switching')]
        for lo, hi in ((a, change.before), (change.after, b)):
            crossing = None if lo is hi else self._crossing(lo, hi, half)
            if crossing is not None:
                out.append(self.locate(lo, hi, crossing, half))
        return sorted(out, key=lambda c: c.after.arclength)

    # ------------------------------------------------------------------ a branch
    def trace(self, first: BranchPoint, half: bool, lo: float, hi: float, *, direction=1.0,
              ds: float = 0.02, ds_min: float = 1e-5, ds_max: float = 0.08,
              max_points: int = 3000, progress=None, stop=None, ends_before=None) -> Branch:
        """
        Continue from ``first`` towards increasing (direction > 0) or decreasing parameter.

        The continuation goes on while lo <= value <= hi; changes are located
        as they are passed.

        The branch ends when it leaves [lo, hi] ("left the range"), when Newton
        fails with a step below ds_min ("Newton failed ..."), when ``stop(point)``
        returns a reason, when ``ends_before(previous, point)`` returns one (the
        branch ends at the previous point, nothing between them located), or
        after max_points. ``progress(point)`` is called after every accepted
        point.
        """
        if np.sign(first.tangent[5] or 1.0) != np.sign(direction):
            first = replace(first, tangent=-first.tangent)
        branch = Branch(self.name, half, [first])
        while len(branch.points) < max_points:
            prev = branch.points[-1]
            try:
                point, iterations = self.correct(prev, ds, half)
            except ShootingError as err:
                ds *= STEP_SHRINK
                if ds < ds_min:
                    branch.ends = (f'Newton failed at {self.name} = {prev.value:.6g} '
                                   f'({err})')
                    return branch
                continue
            reason = ends_before(prev, point) if ends_before is not None else None
            if reason:
                branch.ends = reason
                return branch
            kind = self._kind(prev, point, half)
            if kind is not None:
                # the points on either side of each change join the branch, so that what
                # changes there changes within LOCATE_TOL
                changes = self._located(prev, point, kind, half)
                between = sorted({id(p): p for c in changes for p in (c.before, c.after)
                                  if p is not prev and p is not point}.values(),
                                 key=lambda p: p.arclength)
                start = len(branch.points)
                branch.points += between
                for change in changes:
                    after = next((start + k for k, p in enumerate(between) if p is change.after),
                                 len(branch.points))
                    branch.changes.append(replace(change, index=after))
            branch.points.append(point)
            if progress is not None:
                progress(point)
            if not lo <= point.value <= hi:
                branch.ends = 'left the range'
                return branch
            reason = stop(point) if stop is not None else None
            if reason:
                branch.ends = reason
                return branch
            if iterations <= FAST_CONVERGENCE:
                ds = min(ds * STEP_GROWTH, ds_max)
        branch.ends = f'stopped after {max_points} points'
        return branch


def _signature(events, repeat: int) -> tuple:
    """
    Return the switching signature of a stretch that ``repeat`` times makes one period.

    This is ((surface, arm mode, compensation mode after), count per period)
    of the switches on the stretch.
    """
    keys = zip(events.surface.tolist(), (events.after // N_BRANCHES).tolist(),
               (events.after % N_BRANCHES).tolist())
    counts = {}
    for key in keys:
        counts[key] = counts.get(key, 0) + repeat
    return tuple(sorted(counts.items()))


def critical_vector(point: BranchPoint, spec: ModelSpec, tol: float = DEFAULT_TOL,
                    half: bool = True):
    """
    Return the direction in which a cycle breaks its symmetry or doubles its period.

    This is the unit eigenvector (4,) whose multiplier is nearest to -1: of the
    half map P = -phi_{T/2} at ``point`` (``half``: where a symmetric cycle
    breaks its symmetry), else of the monodromy matrix (where it doubles).
    """
    fl = flow(spec, point.state, point.period / 2 if half else point.period, tol)
    values, vectors = np.linalg.eig(-fl.jacobian if half else fl.jacobian)
    k = int(np.argmin(np.abs(values + 1.0)))
    v = np.real(vectors[:, k])
    return v / np.linalg.norm(v)


def monodromy_directions(point: BranchPoint, spec: ModelSpec, tol: float = DEFAULT_TOL):
    """
    Return the directions in which cycles near a non-smooth change may be found.

    These are the real parts of the monodromy matrix's nontrivial
    eigenvectors at ``point``, unit (4,) each.
    """
    fl = flow(spec, point.state, point.period, tol)
    values, vectors = np.linalg.eig(fl.jacobian)
    f = loop_field(spec, point.state)
    trivial = int(np.argmax(np.abs(f @ vectors) / np.linalg.norm(vectors, axis=0)))
    out = []
    for k in range(values.size):
        v = np.real(vectors[:, k])
        if k != trivial and np.linalg.norm(v) > 0:
            out.append(v / np.linalg.norm(v))
    return out


def leave_period_doubling(tracer: Tracer, at: BranchPoint) -> BranchPoint | None:
    """
    Return a first cycle of twice the period on the curve born where ``at`` doubles.

    ``at`` (a period-doubling point on a full-map curve, ``tracer`` at its
    parameter) traversed twice is a cycle of the twice-period map at a branch
    point, where the doubled curve leaves along the critical eigenvector v of
    the monodromy matrix with the parameter still (a pitchfork of that map).
    One corrector step from it along (v, 0, 0), its arclength condition
    holding the component along v, keeps Newton away from the parent cycle
    (plain shooting from displaced guesses falls back on it in most tries);
    the steps DOUBLING_STEPS are tried in turn until the point is no parent
    (its repeat offset over half its period beyond PARENT_AT). None when none
    is.
    """
    v = critical_vector(at, tracer.spec, tracer.tol, half=False)
    start = replace(at, period=2.0 * at.period, tangent=np.concatenate((v, [0.0, 0.0])))
    for ds in DOUBLING_STEPS:
        try:
            point = tracer.correct(start, ds, False, leaving=True)[0]
        except ShootingError:
            continue
        if np.linalg.norm(point.repeat_offset(tracer._at(point.value), tracer.tol)) > PARENT_AT:
            return point
    return None
