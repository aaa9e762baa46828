"""
The bifurcation diagram of the loop in one parameter.

It holds every branch of limit cycles met in a parameter range, and the
equilibrium sets, with the bifurcations between them found, located and
classified.

:func:`diagram` works in four steps:

1. Seeds. At a few parameter values the loop is simulated from several
   starts (SEED_STARTS) and the oscillations it settles on are shot to cycles.
2. Tracing. Each seed that no traced curve passes through is continued in
   both directions (:class:`~friction_arm.analysis.continuation.Tracer`, on
   the half map for a symmetric cycle) until the curve leaves the range,
   returns onto itself or Newton fails; folds are passed by arclength.
3. Branch switching. At every symmetry-breaking point of a symmetric curve
   the asymmetric cycles are sought along the critical eigenvector of the
   half map on both sides of the point, and at every discontinuous point new
   cycles along the eigenvectors of the monodromy matrix on either side of
   it; what is found is traced. Each asymmetric curve has a mirror image
   (-xi), added as a curve of its own. Folds need no switching: arclength
   continuation passes them onto the other branch.
4. Branches and bifurcations. Curves are cut into branches wherever the
   cycle's stability or symmetry changes (the number of stick phases may
   change along a branch, at a "switching" point); branches
   are labelled A, B, ... in the order of the parameter where they start
   (symmetric before asymmetric, then by peak), and each located change
   becomes a bifurcation naming the branches that meet there.

The equilibrium sets come from :func:`friction_arm.analysis.equilibria.equilibrium_set`
on a grid of the parameter: the extent in x1 of the stable segment around the
origin and of the unstable outer ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import string

import numpy as np

from .continuation import (
    Branch, BranchPoint, Change, critical_vector, monodromy_directions, Tracer
)
from .equilibria import equilibrium_set
from .shooting import find_cycle, guess_from_simulation, SEARCH_STARTS, ShootingError
from ..model.params import ModelError
from ..model.spec import ModelSpec
from ..sim.hybrid import DEFAULT_TOL

SEED_COUNT = 6             # parameter values where simulations look for cycles
SEED_STARTS = SEARCH_STARTS + ((0.1, 0.0, 0.0, 0.0), (0.01, 0.0, 0.0, 0.0),
                               (-0.2, 0.0, 0.0, 0.3))
SAME_CYCLE = 0.02          # relative: a seed this close to a traced curve lies on it
# |peak + trough| this share of the swing: an asymmetric cycle meets the symmetric ones
SYMMETRIC_AT = 1e-2
SWITCH_OFFSETS = (3e-3, 1e-2)   # relative parameter offsets tried beside a change
SWITCH_STEPS = (1e-2, -1e-2, 3e-2, -3e-2)   # displacements, share of the cycle's swing
MEETS = 2e-2              # a branch ending this close (relative) to a bifurcation meets there
EQUILIBRIUM_POINTS = 60
BIFURCATION_KINDS = ('fold', 'symmetry-breaking', 'period-doubling', 'discontinuous', 'torus')


@dataclass(frozen=True)
class Segment:
    """
    A labelled branch: consecutive points of one curve with one stability and symmetry.

    ``ends``: how it ends (at its last point).
    """

    label: str
    points: tuple
    ends: str

    @property
    def start(self) -> float:
        return min(p.value for p in self.points)

    def as_dict(self) -> dict:
        return {'label': self.label, 'points': [p.as_dict() for p in self.points],
                'ends': self.ends}


@dataclass(frozen=True)
class Bifurcation:
    kind: str
    value: float
    peak: float
    branches: tuple

    def as_dict(self) -> dict:
        return {'type': self.kind, 'r': self.value, 'peak': self.peak,
                'branches': list(self.branches)}


@dataclass
class Diagram:
    """The result of :func:`diagram` (see the module docstring); ``as_dict`` is the JSON."""

    parameter: str
    lo: float
    hi: float
    branches: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)
    equilibria: list = field(default_factory=list)
    curves: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {'parameter': self.parameter, 'range': [self.lo, self.hi],
                'branches': [b.as_dict() for b in self.branches],
                'bifurcations': [b.as_dict() for b in self.bifurcations],
                'equilibria': self.equilibria}


def _attributes(p: BranchPoint) -> tuple:
    """
    Return what separates branches: stability and symmetry.

    Stick phases may change along a branch.
    """
    return (p.stable, p.symmetric)


def _on_curve(cycle_point: BranchPoint, curve: Branch) -> bool:
    """
    Check whether a cycle lies on a traced curve.

    It does when a pair of consecutive points brackets its parameter value
    and interpolates its peak, trough and period to SAME_CYCLE.
    """
    pts = curve.points
    for a, b in zip(pts[:-1], pts[1:]):
        lo, hi = sorted((a.value, b.value))
        if not lo <= cycle_point.value <= hi or hi == lo:
            continue
        s = (cycle_point.value - a.value) / (b.value - a.value)
        swing = max(cycle_point.peak - cycle_point.trough, 1e-9)
        if (abs(a.peak + s * (b.peak - a.peak) - cycle_point.peak) <= SAME_CYCLE * swing
                and abs(a.trough + s * (b.trough - a.trough) - cycle_point.trough)
                <= SAME_CYCLE * swing
                and abs(a.period + s * (b.period - a.period) - cycle_point.period)
                <= SAME_CYCLE * cycle_point.period):
            return True
    return False


class _Builder:
    def __init__(self, spec, name, lo, hi, tol, progress):
        self.spec, self.name, self.lo, self.hi, self.tol = spec, name, lo, hi, tol
        self.progress = progress
        self.curves: list[Branch] = []

    def _tracer(self, value: float) -> Tracer:
        return Tracer(self.spec.replace(**{self.name: value}), self.name, self.tol)

    def known(self, point: BranchPoint) -> bool:
        return any(_on_curve(point, curve) for curve in self.curves)

    def seeds(self) -> list[tuple[float, BranchPoint, bool, Tracer]]:
        """(value, first point, half map?, tracer) of every distinct cycle the simulations find."""
        found = []
        spaced = np.geomspace if self.lo > 0 else np.linspace
        for value in spaced(self.lo, self.hi, SEED_COUNT + 2)[1:-1]:
            tracer = self._tracer(value)
            spec = tracer.spec
            for start in SEED_STARTS:
                guess = guess_from_simulation(spec, start)
                if guess is None:
                    continue
                try:
                    cycle = find_cycle(spec, guess, tol=self.tol)
                    point, half = tracer.first_point(cycle)
                except (ShootingError, ModelError):
                    continue
                if not any(_same(point, other) for _, other, _, _ in found):
                    found.append((value, point, half, tracer))
        return found

    def _stop(self, first: BranchPoint, half: bool):
        """
        Return the ``stop`` test of a curve traced from ``first``.

        The curve stops when it meets a symmetric cycle (if it is an asymmetric
        curve), a traced curve, or itself.
        """
        state = {'away': False}

        def stop(point: BranchPoint):
            swing = point.peak - point.trough
            if not half and abs(point.peak + point.trough) <= SYMMETRIC_AT * swing:
                return f'meets the symmetric cycles at {self.name} = {point.value:.6g}'
            if any(_on_curve(point, curve) for curve in self.curves):
                return f'joins a traced branch at {self.name} = {point.value:.6g}'
            close = _close(point, first)
            if state['away'] and close:
                return 'closes on itself'
            state['away'] = state['away'] or not close
            return None
        return stop

    def trace_both_ways(self, tracer: Tracer, point: BranchPoint, half: bool) -> Branch:
        """One curve through ``point``: the decreasing part reversed, then the increasing."""
        down = tracer.trace(point, half, self.lo, self.hi, direction=-1.0,
                            progress=self.progress, stop=self._stop(point, half))
        up = tracer.trace(point, half, self.lo, self.hi, direction=1.0, progress=self.progress,
                          stop=self._stop(point, half))
        n = len(down.points)
        curve = Branch(self.name, half, down.points[::-1] + up.points[1:])
        curve.changes = ([_reindex(c, n - c.index) for c in down.changes]
                         + [_reindex(c, n - 1 + c.index) for c in up.changes])
        curve.changes.sort(key=lambda c: c.index)
        curve.ends = f'{down.ends} | {up.ends}'
        self.curves.append(curve)
        return curve

    def switch(self, change: Change, directions, asymmetric_only: bool) -> list[Branch]:
        """
        Find the new curves near a located change.

        Cycles are shot from its point displaced along each of ``directions``
        ((4,) unit vectors), just below and just above it in the parameter, and
        traced (and mirrored when asymmetric). ``asymmetric_only``: symmetric
        ones are not new (at a symmetry-breaking point).
        """
        at = change.at
        out = []
        for offset in SWITCH_OFFSETS:
            for side in (-1.0, 1.0):
                tracer = self._tracer(at.value * (1.0 + side * offset))
                for v in directions:
                    for eps in SWITCH_STEPS:
                        guess = (at.state + eps * (at.peak - at.trough) * v, at.period)
                        try:
                            cycle = find_cycle(tracer.spec, guess, tol=self.tol)
                            point, half = tracer.first_point(cycle)
                        except (ShootingError, ModelError):
                            continue
                        if (asymmetric_only and point.symmetric) or self.known(point):
                            continue
                        new = self.trace_both_ways(tracer, point, half)
                        out += [new] if half else [new, self.mirror(new)]
            if out:
                return out
        return out

    def mirror(self, curve: Branch) -> Branch:
        image = Branch(self.name, False, [p.mirrored() for p in curve.points])
        image.changes = [Change(c.kind, c.index, c.at.mirrored(), c.before.mirrored(),
                                c.after.mirrored()) for c in curve.changes]
        image.ends = curve.ends
        self.curves.append(image)
        return image


def _close(a: BranchPoint, b: BranchPoint, rel: float = 1e-2) -> bool:
    """Whether two points are near one another: parameter, peak, trough, period within rel."""
    swing = max(a.peak - a.trough, 1e-9)
    return (abs(a.value - b.value) <= rel * abs(a.value) and abs(a.peak - b.peak) <= rel * swing
            and abs(a.trough - b.trough) <= rel * swing
            and abs(a.period - b.period) <= rel * a.period)


def _same(a: BranchPoint, b: BranchPoint) -> bool:
    swing = max(a.peak - a.trough, 1e-9)
    return (abs(a.value - b.value) <= 1e-12 * max(1.0, abs(a.value))
            and abs(a.peak - b.peak) <= SAME_CYCLE * swing
            and abs(a.trough - b.trough) <= SAME_CYCLE * swing
            and abs(a.period - b.period) <= SAME_CYCLE * a.period)


def _reindex(change: Change, index: int) -> Change:
    return Change(change.kind, index, change.at, change.before, change.after)


def _segments(curves: list[Branch]) -> list[tuple[int, int, int]]:
    """
    Cut every curve into pieces between the points where the attributes change.

    Return (curve index, first, last point index) of each piece; neighbouring
    pieces share their boundary point.
    """
    pieces = []
    for k, curve in enumerate(curves):
        start = 0
        for i in range(1, len(curve.points)):
            if _attributes(curve.points[i]) != _attributes(curve.points[i - 1]):
                pieces.append((k, start, i))
                start = i
        pieces.append((k, start, len(curve.points) - 1))
    return pieces


def _label(curves, pieces) -> dict:
    """
    Return letters for the pieces, in the order of the parameter where they start.

    Pieces that start together are ordered symmetric first, then by peak.
    """
    def key(j):
        k, i0, i1 = pieces[j]
        points = curves[k].points[i0:i1 + 1]
        return (round(min(p.value for p in points), 3), not points[0].symmetric,
                -max(p.peak for p in points))
    letters = list(string.ascii_uppercase) + [f'Z{i}' for i in range(1, 1000)]
    return {j: letters[n] for n, j in enumerate(sorted(range(len(pieces)), key=key))}


def _equilibria(spec: ModelSpec, name: str, lo: float, hi: float) -> list[dict]:
    """[{"r", "extent", "stable"}]: each equilibrium segment's x1 extent along the parameter."""
    out = []
    for value in np.linspace(lo, hi, EQUILIBRIUM_POINTS):
        try:
            eqset = equilibrium_set(spec.replace(**{name: value}))
        except ModelError:
            return []
        for seg in eqset.segments:
            out.append({'r': float(value), 'extent': [seg.x1_lo, seg.x1_hi],
                        'stable': seg.stability == 'stable',
                        'around_origin': seg.around_origin})
    return out


def diagram(spec: ModelSpec, name: str, lo: float, hi: float, *, tol: float = DEFAULT_TOL,
            progress=None) -> Diagram:
    """
    Compute the bifurcation diagram of ``spec`` in parameter ``name`` over [lo, hi].

    See the module docstring. ``progress(point)`` is called for every
    continuation point.
    """
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ModelError(f'need a finite range lo < hi for the parameter, got [{lo}, {hi}]')
    spec.value(name)
    builder = _Builder(spec, name, lo, hi, tol, progress)
    for value, point, half, tracer in builder.seeds():
        if not builder.known(point):
            curve = builder.trace_both_ways(tracer, point, half)
            if not half:
                builder.mirror(curve)
    for curve in list(builder.curves):
        for change in curve.changes:
            if change.kind == 'symmetry-breaking' and curve.half_map:
                vector = critical_vector(change.at, builder._tracer(change.at.value).spec, tol)
                builder.switch(change, [vector], asymmetric_only=True)
            elif change.kind == 'discontinuous':
                spec_at = builder._tracer(change.at.value).spec
                builder.switch(change, monodromy_directions(change.after, spec_at, tol)
                               + monodromy_directions(change.before, spec_at, tol),
                               asymmetric_only=False)
    result = Diagram(name, lo, hi, curves=builder.curves)
    pieces = _segments(builder.curves)
    labels = _label(builder.curves, pieces)
    for j, (k, i0, i1) in enumerate(pieces):
        curve = builder.curves[k]
        ends = curve.ends.split(' | ')[-1] if i1 == len(curve.points) - 1 \
            else 'continues as another branch'
        result.branches.append(Segment(labels[j], tuple(curve.points[i0:i1 + 1]), ends))
    result.branches.sort(key=lambda b: (len(b.label), b.label))
    result.bifurcations = _bifurcations(builder.curves, pieces, labels)
    result.equilibria = _equilibria(spec, name, lo, hi)
    return result


def _bifurcations(curves, pieces, labels) -> list[Bifurcation]:
    """
    Return the located changes that are bifurcations, with the labels of their branches.

    Each comes with the labels of the branches that meet there: the pieces
    holding its located point, and those that end or begin at it.
    """
    found = []
    for curve in curves:
        for change in curve.changes:
            at = change.at
            if change.kind not in BIFURCATION_KINDS or any(
                    b.kind == change.kind and _close(at, b.point, 1e-3) for b in found):
                continue
            meet = {labels[j] for j, (k, i0, i1) in enumerate(pieces)
                    if any(p is at for p in curves[k].points[i0:i1 + 1])
                    or _close(curves[k].points[i0], at, MEETS)
                    or _close(curves[k].points[i1], at, MEETS)}
            found.append(_Found(change.kind, at, tuple(sorted(meet, key=lambda x: (len(x), x)))))
    return [Bifurcation(f.kind, f.point.value, f.point.peak, f.branches)
            for f in sorted(found, key=lambda f: f.point.value)]


@dataclass(frozen=True)
class _Found:
    kind: str
    point: BranchPoint
    branches: tuple
