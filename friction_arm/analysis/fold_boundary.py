"""
The design tool's fold boundary: the last fold of limit cycles, continued in (r, alpha).

:func:`fold_boundary` is the design tool's boundary of the region without
limit cycles in the study's r family: the last fold in r (III) continued in
alpha (:func:`~friction_arm.analysis.two_parameter.continue_bifurcation`)
and, where its curve ends because the switching sequence of the fold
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

from dataclasses import dataclass
import logging

import numpy as np

from .bifurcation import diagram
from .continuation import BranchPoint, Change, Tracer
from .shooting import find_cycle, ShootingError
from .two_parameter import (
    _continue, _sequence_change, BifurcationCurve, CurvePoint, REACHED, SEQUENCE_CHANGE, SHARP_TURN
)
from ..model.params import ModelError
from ..model.spec import ModelSpec
from ..sim.hybrid import DEFAULT_TOL, SimulationError

RESTART_STEP = 1e-3       # alpha: the fold past a curve's end is sought this far past it
RESTART_BACK = 0.01       # relative: ... from a cycle shot at r this much below the end's
TURN_STEP, TURN_GROWTH = 0.02, 4.0    # scaled arclength: a restart's first step, largest step
TURN_REFINEMENT = 10      # a turn at a switching change is traced again this much finer ...
TURN_RETRACES = 4         # ... up to this many times in all
TURNED = 'turned'          # a restart's Tracer stop: its branch comes back in r
SPACING = 0.02            # alpha: the fold boundary's points are at most this far apart

log = logging.getLogger(__name__)


class NoFold(ShootingError):
    """The one-parameter diagram in r has no fold of limit cycles."""


def last_fold(spec: ModelSpec, r_lo: float, r_hi: float, tol: float = DEFAULT_TOL) -> Change:
    """
    Return the fold of cycles at the largest r in [r_lo, r_hi] of the one-parameter diagram.

    In the study's r family this is III, beyond which the diagram has no
    limit cycle. Raise NoFold if the diagram has no fold. Period doublings
    are not followed: the boundary is the fold of the cycles they begin from.
    """
    folds = [change for curve in diagram(spec, 'r', r_lo, r_hi, tol=tol, max_multiple=1).curves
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
