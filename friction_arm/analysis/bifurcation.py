"""
The bifurcation diagram of the loop in one parameter.

It holds every branch of limit cycles met in a parameter range, the
equilibrium sets, the bifurcations between them found, located and
classified, and a census of where simulations settle.

:func:`diagram` works in six steps:

1. Seeds. At a few parameter values the loop is simulated from several
   starts (SEED_STARTS) and the oscillations it settles on are shot to cycles.
2. Tracing. Each seed that no traced curve passes through is continued in
   both directions (:class:`~friction_arm.analysis.continuation.Tracer`, on
   the half map for a symmetric cycle) until the curve leaves the range,
   returns onto itself or Newton fails; folds are passed by arclength.
3. Branch switching, on every curve once, the new ones too. At a
   symmetry-breaking point of a symmetric curve the asymmetric cycles are
   sought along the critical eigenvector of the half map on both sides of
   the point; at a discontinuous point new cycles along the eigenvectors of
   the monodromy matrix on either side of it; at a period doubling the cycle
   of twice the period leaves along the monodromy matrix's critical
   eigenvector (:func:`~friction_arm.analysis.continuation.leave_period_doubling`)
   and is traced on the twice-period map like any other curve, its own
   changes switched in turn, while its period stays within ``max_multiple``
   periods of the cycle the doubling began from; a doubled curve ends where
   it meets the cycles it doubled from. Where the family is odd-symmetric
   about its set point (below), each asymmetric curve has a mirror image
   (2 c - xi about c = [y_d, 0, y_d, 0]), added as a curve of its own.
   Folds need no switching: arclength continuation passes them onto the
   other branch.
4. Census (``census`` > 0). At ``census`` values spread evenly over the range
   and at the middle of every interval between two bifurcations, the loop is
   simulated from CENSUS_STARTS and from near every traced cycle there until
   it settles (:mod:`~friction_arm.analysis.census`). Each attractor is
   matched to a stable branch (peak and period within MATCH of the branch,
   interpolated at the value) or to the stable equilibrium set (SE); a
   periodic attractor that nothing explains seeds a curve, which is traced
   and switched (step 3), and the census is matched again (its values stay
   those chosen before: the intervals of bifurcations found on the seeded
   curves are not visited).
5. Branches. Curves are cut into branches wherever the cycle's stability or
   (in a symmetric family) its symmetry changes (the number of stick phases
   may change along a branch, at a "switching" point). A branch and its
   mirror image share a number, the image's primed (3 and 3'); numbers go
   in the order of the parameter where the branches start (symmetric before
   asymmetric, then by peak). Each branch is named by what it is
   (:func:`branch_name`), and those that are the study's A ... F carry its
   letter, decided by those properties (:func:`study_labels`), never by the
   order of discovery.
6. Bifurcations. Each located change becomes a bifurcation naming the
   branches that meet there; the study's I, II and III are named too.

Peaks and troughs are those of x1 - y_d, about the set point y_d (the one
held, or the parameter's value when it is ``setpoint``). The family is
odd-symmetric about its set point (:func:`stays_symmetric`) with no effect
that depends on the angle, or with one that keeps the symmetry at the set
point held (an unbalance hanging straight down). Varying the set point, a
phase or a period of an angle-dependent effect that is on moves the angle the
symmetry needs, and an effect parameter that breaks the symmetry (an offset)
does so at all but some values: the family is then asymmetric: every
curve is traced on the full map, has no mirror image and is cut only where
its stability changes, no curve stops on meeting a symmetric cycle, and the
study's letters (which name symmetric branches and mirror pairs) are not
given. Differences in a parameter that is an angle (ANGLES) are measured in
radians near zero, not relative to its value.

The equilibrium sets come from :func:`friction_arm.analysis.equilibria.equilibrium_set`
on a grid of the parameter: the extent in x1 - y_d of the stable segment at
the set point and of the unstable outer ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import census as attractor_census
from .continuation import (
    Branch, BranchPoint, Change, critical_vector, least_size, leave_period_doubling,
    LOCATE_TOL, monodromy_directions, PARENT_AT, Tracer
)
from .equilibria import equilibrium_set
from .shooting import (
    find_cycle, guess_from_simulation, SEARCH_STARTS, ShootingError
)
from ..model.params import ModelError
from ..model.spec import ModelSpec, SETPOINT
from ..sim.hybrid import DEFAULT_TOL

SEED_COUNT = 6             # parameter values where simulations look for cycles
SEED_STARTS = SEARCH_STARTS + ((0.1, 0.0, 0.0, 0.0), (0.01, 0.0, 0.0, 0.0),
                               (-0.2, 0.0, 0.0, 0.3))
SAME_CYCLE = 0.02          # relative: a seed this close to a traced curve lies on it
# |peak + trough| this share of the swing (peak and trough about the set point): an
# asymmetric cycle meets the symmetric ones (in a symmetric family)
SYMMETRIC_AT = 1e-2
SYMMETRY_CHECKS = 25      # values over the range where the family's symmetry is checked
SWITCH_OFFSETS = (3e-3, 1e-2)   # relative parameter offsets tried beside a change
SWITCH_STEPS = (1e-2, -1e-2, 3e-2, -3e-2)   # displacements, share of the cycle's swing
MEETS = 2e-2              # a branch ending this close (relative) to a bifurcation meets there
EQUILIBRIUM_POINTS = 60
BIFURCATION_KINDS = ('fold', 'symmetry-breaking', 'period-doubling', 'discontinuous', 'torus')
MAX_MULTIPLE = 4          # doubled cycles are traced up to this many periods of their origin
MATCH = 1e-2              # relative: an attractor this close in peak and period is on a branch
EQUILIBRIA = 'SE'         # what a census attractor at rest in the stable equilibrium set matches
OUTER_EQUILIBRIA = 'UE'   # ... at rest in another segment of it (interior points are equilibria)
CONTINUES = 'continues as another branch'   # how a branch ends where another begins


@dataclass(frozen=True)
class Segment:
    """
    A labelled branch: consecutive points of one curve with one stability and symmetry.

    label: its number, primed for the mirror image of another branch; name:
    what it is (:func:`branch_name`); study_label: the study's letter A ... F
    or None; mirror: the label of its mirror image (asymmetric branches, else
    None); multiple: its period in periods of the cycle the doublings began
    from; ends: how it ends (at its last point).
    """

    label: str
    points: tuple
    ends: str
    multiple: int = 1
    name: str = ''
    study_label: str | None = None
    mirror: str | None = None

    @property
    def start(self) -> float:
        return min(p.value for p in self.points)

    @property
    def stop(self) -> float:
        return max(p.value for p in self.points)

    @property
    def stable(self) -> bool:
        return self.points[0].stable

    @property
    def own(self) -> tuple:
        """Return its points without the last when that one begins the next branch."""
        return self.points[:-1] if self.ends == CONTINUES and len(self.points) > 1 \
            else self.points

    @property
    def sticks(self) -> set:
        """Return the numbers of stick phases per period along the branch."""
        return {p.stick_phases for p in self.own}

    def at(self, value: float) -> list[tuple[float, float, float]]:
        """
        Return (peak [rad], trough [rad], period [s]) of every cycle of the branch at ``value``.

        Each is interpolated linearly between the two consecutive points that
        bracket the parameter's value (more than one where the branch folds).
        """
        out = []
        for a, b in zip(self.points[:-1], self.points[1:]):
            if a.value != b.value and min(a.value, b.value) <= value <= max(a.value, b.value):
                s = (value - a.value) / (b.value - a.value)
                out.append(tuple(x + s * (y - x) for x, y in ((a.peak, b.peak),
                                                              (a.trough, b.trough),
                                                              (a.period, b.period))))
        return out

    def as_dict(self) -> dict:
        return {'label': self.label, 'name': self.name, 'study_label': self.study_label,
                'mirror': self.mirror, 'multiple': self.multiple,
                'points': [p.as_dict() for p in self.points], 'ends': self.ends}


@dataclass(frozen=True)
class Bifurcation:
    """A located bifurcation: its kind, parameter value, peak [rad], branches and study name."""

    kind: str
    value: float
    peak: float
    branches: tuple
    study_label: str | None = None

    def as_dict(self) -> dict:
        return {'type': self.kind, 'r': self.value, 'peak': self.peak,
                'branches': list(self.branches), 'study_label': self.study_label}


@dataclass(frozen=True)
class CensusEntry:
    """The attractors found at one parameter value, each with the branch it matched."""

    value: float
    attractors: tuple

    def as_dict(self) -> dict:
        return {'r': self.value, 'attractors': [a.as_dict() for a in self.attractors]}


@dataclass
class Diagram:
    """
    The result of :func:`diagram` (see the module docstring); ``as_dict`` is the JSON.

    setpoint [rad]: the set point held, which peaks are measured about (None
    when it is the parameter: each value is its own); symmetric: whether the
    family is odd-symmetric about its set point over the range (mirror
    images drawn).
    """

    parameter: str
    lo: float
    hi: float
    branches: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)
    equilibria: list = field(default_factory=list)
    curves: list = field(default_factory=list)
    census: list = field(default_factory=list)
    census_starts: int = 0
    setpoint: float | None = 0.0
    symmetric: bool = True

    def as_dict(self) -> dict:
        return {'parameter': self.parameter, 'range': [self.lo, self.hi],
                'setpoint': self.setpoint, 'symmetric': self.symmetric,
                'branches': [b.as_dict() for b in self.branches],
                'bifurcations': [b.as_dict() for b in self.bifurcations],
                'equilibria': self.equilibria,
                'census': [c.as_dict() for c in self.census]}


def stays_symmetric(spec: ModelSpec, name: str, lo: float, hi: float) -> bool:
    """
    Whether the loop stays odd-symmetric about its set point with ``name`` over [lo, hi].

    Not where ``name`` moves the angle of an effect that is on
    (:meth:`ModelSpec.keeps_symmetry`: symmetric at isolated values at most);
    else :attr:`ModelSpec.symmetric` at SYMMETRY_CHECKS values spread evenly
    over the range, both ends included
    (values the model refuses are left out), which is exact for a parameter
    that only scales an effect or the loop (symmetric everywhere or nowhere
    but where it turns the effect off).
    """
    if not spec.keeps_symmetry(name):
        return False
    specs = []
    for value in np.linspace(lo, hi, SYMMETRY_CHECKS):
        try:
            specs.append(spec.replace(**{name: float(value)}))
        except ModelError:
            continue
    return all(s.symmetric for s in specs)


def _attributes(p: BranchPoint, symmetric: bool) -> tuple:
    """
    Return what separates branches: stability, and symmetry in a ``symmetric`` family.

    Stick phases may change along a branch; in a family that is not
    symmetric a cycle that happens to be its own mirror image (the set point
    where an unbalance hangs straight down) is no branch of its own.
    """
    return (p.stable, p.symmetric) if symmetric else (p.stable,)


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
    def __init__(self, spec, name, lo, hi, tol, progress, max_multiple):
        self.spec, self.name, self.lo, self.hi, self.tol = spec, name, lo, hi, tol
        self.progress, self.max_multiple = progress, max_multiple
        self.curves: list[Branch] = []
        self.originals: dict[int, int] = {}     # curve index of a mirror image: its original's
        self.switched = 0                        # curves before this index are switched
        self.symmetric = stays_symmetric(spec, name, lo, hi)
        self.least = least_size(name)

    def _tracer(self, value: float) -> Tracer:
        return Tracer(self.spec.replace(**{self.name: value}), self.name, self.tol)

    def center(self, value: float) -> np.ndarray:
        """Return the rest state at the set point (4,) with the parameter at ``value``."""
        return self._tracer(value).spec.center

    def size(self, value: float) -> float:
        """Return the size differences in the parameter near ``value`` are measured against."""
        return max(abs(value), self.least)

    def first_point(self, tracer: Tracer, cycle) -> tuple[BranchPoint, bool]:
        """
        Return (point, half map?) of a shot cycle at ``tracer``'s value.

        A symmetric cycle is traced on the half map only in a symmetric family.
        """
        return tracer.first_point(cycle, half=cycle.symmetric and self.symmetric)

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
                    point, half = self.first_point(tracer, cycle)
                except (ShootingError, ModelError):
                    continue
                if not any(_same(point, other) for _, other, _, _ in found):
                    found.append((value, point, half, tracer))
        return found

    def add(self, tracer: Tracer, point: BranchPoint, half: bool, multiple: int = 1,
            origin: BranchPoint | None = None) -> list:
        """
        Trace the curve through ``point`` (and its mirror image) unless it is known.

        A cycle of a shorter one traversed two, three or four times is not new
        either. ``origin``: the period-doubling point the curve is born at.
        An asymmetric curve has a mirror image only in a symmetric family.
        """
        if self.known(point) or any(self._repeat(point, k) < PARENT_AT for k in (2, 3, 4)):
            return []
        curve = self.trace_both_ways(tracer, point, half, multiple)
        curve.origin = origin
        if half or point.symmetric or not self.symmetric:
            return [curve]
        return [curve, self.mirror(curve)]

    def _stop(self, first: BranchPoint, half: bool):
        """
        Return the ``stop`` test of a curve traced from ``first``.

        The curve stops when it meets a symmetric cycle (if it is an asymmetric
        curve of a symmetric family: peak and trough about the set point
        balance), a traced curve, or itself.
        """
        state = {'away': False}

        def stop(point: BranchPoint):
            swing = point.peak - point.trough
            if (self.symmetric and not half
                    and abs(point.peak + point.trough) <= SYMMETRIC_AT * swing):
                return f'meets the symmetric cycles at {self.name} = {point.value:.6g}'
            if any(_on_curve(point, curve) for curve in self.curves):
                return f'joins a traced branch at {self.name} = {point.value:.6g}'
            close = _close(point, first, least=self.least)
            if state['away'] and close:
                return 'closes on itself'
            state['away'] = state['away'] or not close
            return None
        return stop

    def _through_parent(self, previous: BranchPoint, point: BranchPoint) -> str | None:
        """
        Return why a doubled curve ends between two points, or None.

        It ends where it passes through the cycles of half its period (the
        branch point it was born at, or another): their repeat offsets over
        half the period, joined by a line, pass within PARENT_AT of zero.
        """
        a, b = self._offset(previous), self._offset(point)
        step = b - a
        t = float(np.clip(-(a @ step) / (step @ step), 0.0, 1.0)) if step @ step > 0 else 0.0
        if np.linalg.norm(a + t * step) < PARENT_AT:
            return (f'meets the cycles of half its period at {self.name} = '
                    f'{previous.value:.6g}')
        return None

    def _offset(self, point: BranchPoint, times: int = 2) -> np.ndarray:
        return point.repeat_offset(self._tracer(point.value).spec, self.tol, times)

    def _repeat(self, point: BranchPoint, times: int = 2) -> float:
        return float(np.linalg.norm(self._offset(point, times)))

    def trace_both_ways(self, tracer: Tracer, point: BranchPoint, half: bool,
                        multiple: int = 1) -> Branch:
        """One curve through ``point``: the decreasing part reversed, then the increasing."""
        ends_before = self._through_parent if multiple > 1 else None
        down = tracer.trace(point, half, self.lo, self.hi, direction=-1.0,
                            progress=self.progress, stop=self._stop(point, half),
                            ends_before=ends_before)
        up = tracer.trace(point, half, self.lo, self.hi, direction=1.0, progress=self.progress,
                          stop=self._stop(point, half), ends_before=ends_before)
        n = len(down.points)
        curve = Branch(self.name, half, down.points[::-1] + up.points[1:], multiple=multiple)
        curve.changes = ([_reindex(c, n - c.index) for c in down.changes]
                         + [_reindex(c, n - 1 + c.index) for c in up.changes])
        curve.changes.sort(key=lambda c: c.index)
        curve.ends = f'{down.ends} | {up.ends}'
        self.curves.append(curve)
        return curve

    def switch(self, change: Change, directions, asymmetric_only: bool,
               multiple: int) -> list[Branch]:
        """
        Find the new curves near a located change.

        Cycles are shot from its point displaced along each of ``directions``
        ((4,) unit vectors), just below and just above it in the parameter (by
        SWITCH_OFFSETS of its :meth:`size`), and traced (and mirrored when
        asymmetric). ``asymmetric_only``: symmetric ones are not new (at a
        symmetry-breaking point).
        """
        at = change.at
        out = []
        for offset in SWITCH_OFFSETS:
            for side in (-1.0, 1.0):
                tracer = self._tracer(at.value + side * offset * self.size(at.value))
                for v in directions:
                    for eps in SWITCH_STEPS:
                        guess = (at.state + eps * (at.peak - at.trough) * v, at.period)
                        try:
                            cycle = find_cycle(tracer.spec, guess, tol=self.tol)
                            point, half = self.first_point(tracer, cycle)
                        except (ShootingError, ModelError):
                            continue
                        if not (asymmetric_only and point.symmetric):
                            out += self.add(tracer, point, half, multiple)
            if out:
                return out
        return out

    def double(self, change: Change, multiple: int) -> list[Branch]:
        """Trace the curve of twice the period born at a period doubling (and its mirror)."""
        tracer = self._tracer(change.at.value)
        point = leave_period_doubling(tracer, change.at)
        return [] if point is None else self.add(tracer, point, False, 2 * multiple, change.at)

    def switch_all(self) -> None:
        """Switch branches at the changes of every curve not switched yet, new ones included."""
        while self.switched < len(self.curves):
            k = self.switched
            self.switched += 1
            curve = self.curves[k]
            if k in self.originals:
                continue                  # its original's switching finds the mirror images
            for change in curve.changes:
                spec_at = self._tracer(change.at.value).spec
                if change.kind == 'symmetry-breaking' and curve.half_map:
                    self.switch(change, [critical_vector(change.at, spec_at, self.tol)],
                                asymmetric_only=True, multiple=curve.multiple)
                elif change.kind == 'discontinuous':
                    self.switch(change, monodromy_directions(change.after, spec_at, self.tol)
                                + monodromy_directions(change.before, spec_at, self.tol),
                                asymmetric_only=False, multiple=curve.multiple)
                elif (change.kind == 'period-doubling' and not curve.half_map
                      and 2 * curve.multiple <= self.max_multiple):
                    self.double(change, curve.multiple)

    def mirror(self, curve: Branch) -> Branch:
        def image_of(point: BranchPoint) -> BranchPoint:
            return point.mirrored(self._tracer(point.value).spec)

        image = Branch(self.name, False, [image_of(p) for p in curve.points],
                       multiple=curve.multiple,
                       origin=curve.origin and image_of(curve.origin))
        # a change's points are the curve's own, so that its branches can be told by them
        own = {id(p): q for p, q in zip(curve.points, image.points)}
        image.changes = [Change(c.kind, c.index, *(own.get(id(p)) or image_of(p)
                                                   for p in (c.at, c.before, c.after)))
                         for c in curve.changes]
        image.ends = curve.ends
        self.originals[len(self.curves)] = self.curves.index(curve)
        self.curves.append(image)
        return image


def _close(a: BranchPoint, b: BranchPoint, rel: float = 1e-2, least: float = 0.0) -> bool:
    """
    Whether two points are near one another: parameter, peak, trough, period within rel.

    The parameter's difference is measured against max(|a's value|, least).
    """
    swing = max(a.peak - a.trough, 1e-9)
    return (abs(a.value - b.value) <= rel * max(abs(a.value), least)
            and abs(a.peak - b.peak) <= rel * swing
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


def _segments(curves: list[Branch], symmetric: bool) -> list[tuple[int, int, int]]:
    """
    Cut every curve into pieces between the points where the attributes change.

    Return (curve index, first, last point index) of each piece; neighbouring
    pieces share their boundary point. ``symmetric``: the family is
    (:func:`_attributes`).
    """
    pieces = []
    for k, curve in enumerate(curves):
        start = 0
        for i in range(1, len(curve.points)):
            if (_attributes(curve.points[i], symmetric)
                    != _attributes(curve.points[i - 1], symmetric)):
                pieces.append((k, start, i))
                start = i
        pieces.append((k, start, len(curve.points) - 1))
    return pieces


def _label(curves, pieces, originals) -> dict:
    """
    Return the labels of the pieces: numbers, a mirror image's primed.

    Numbers go in the order of the parameter where the pieces start; pieces
    that start together are ordered symmetric first, then by peak. Of a mirror
    pair the piece leaning to positive x1 has the plain number.
    """
    index = {piece: j for j, piece in enumerate(pieces)}
    partner = {}
    for j, (k, i0, i1) in enumerate(pieces):
        if k in originals:
            o = index[(originals[k], i0, i1)]
            partner[j], partner[o] = o, j

    def points(j):
        k, i0, i1 = pieces[j]
        return curves[k].points[i0:i1 + 1]

    def lean(j):
        return sum(p.peak + p.trough for p in points(j))

    def key(j):
        return (round(min(p.value for p in points(j)), 3), not points(j)[0].symmetric,
                -max(p.peak for p in points(j)))
    heads = [j for j in range(len(pieces)) if j not in partner
             or (lean(j), -j) > (lean(partner[j]), -partner[j])]
    labels = {}
    for n, j in enumerate(sorted(heads, key=key), start=1):
        labels[j] = str(n)
        if j in partner:
            labels[partner[j]] = f"{n}'"
    return labels


def branch_name(points, multiple: int = 1) -> str:
    """
    Name a branch by what it is.

    Stability, symmetry (symmetric when every cycle of it is its own mirror
    image), its period multiple (after period doublings) and its stick
    phases per period, e.g. "stable asymmetric, period x2, 1 or 2 stick
    phases".
    """
    sticks = sorted({p.stick_phases for p in points})
    stick = ('no stick phase' if sticks == [0] else
             f"{' or '.join(map(str, sticks))} stick phase{'' if sticks == [1] else 's'}")
    period = f', period x{multiple}' if multiple > 1 else ''
    return (f"{'stable' if points[0].stable else 'unstable'} "
            f"{'symmetric' if all(p.symmetric for p in points) else 'asymmetric'}{period}, "
            f'{stick}')


def study_labels(branches: list[Segment], bifurcations: list[Bifurcation]) -> tuple[dict, dict]:
    """
    Return the study's letters of branches and numerals of bifurcations, by their properties.

    Among the branches of the first period multiple: A is the stable symmetric
    one with two stick phases per period, E the stable symmetric one without
    sticking (the widest in the parameter of each); F is an unstable
    symmetric one that can be without sticking and meets E at a fold (III,
    the one at the largest parameter); C and D are a stable asymmetric mirror
    pair with one stick phase (and none in places) that meets E (II), C
    leaning to positive x1 - y_d; B is an unstable symmetric one that can be
    without sticking and meets A (I). A branch's stick phases are those of
    its own points (:attr:`Segment.own`). Return ({branch label: letter},
    {bifurcation index: numeral}).
    """
    first = [b for b in branches if b.multiple == 1]

    def symmetric(b, stable):
        return b.points[0].symmetric and b.stable == stable

    def meeting(b, kinds=BIFURCATION_KINDS):
        return [(k, c) for k, f in enumerate(bifurcations) if b.label in f.branches
                and f.kind in kinds for c in first if c.label in f.branches and c is not b]

    def widest(candidates):
        return max(candidates, key=lambda b: b.stop - b.start, default=None)
    letters, numerals = {}, {}
    A = widest([b for b in first if symmetric(b, True) and b.sticks == {2}])
    E = widest([b for b in first if symmetric(b, True) and b.sticks == {0}])
    if E is not None:
        letters[E.label] = 'E'
        folds = [(k, c) for k, c in meeting(E, ('fold',)) if symmetric(c, False) and 0 in c.sticks]
        if folds:
            k, F = max(folds, key=lambda kc: bifurcations[kc[0]].value)
            letters[F.label], numerals[k] = 'F', 'III'
        pairs = [(k, c) for k, c in meeting(E) if not c.points[0].symmetric and c.stable
                 and c.mirror is not None and 1 in c.sticks and max(c.sticks) <= 1]
        if pairs:
            k, C = pairs[0]
            C = C if "'" not in C.label else next(b for b in first if b.label == C.mirror)
            letters[C.label], letters[C.mirror], numerals[k] = 'C', 'D', 'II'
    if A is not None:
        letters[A.label] = 'A'
        births = [(k, c) for k, c in meeting(A) if symmetric(c, False) and 0 in c.sticks
                  and c.label not in letters]
        if births:
            k, B = min(births, key=lambda kc: bifurcations[kc[0]].value)
            letters[B.label], numerals[k] = 'B', 'I'
    return letters, numerals


def _equilibria(spec: ModelSpec, name: str, lo: float, hi: float) -> list[dict]:
    """
    Return each equilibrium segment's extent along the parameter: [{"r", "extent", ...}].

    "extent": [lo, hi] of x1 - y_d [rad] over the segment, y_d the set point
    at that value; "stable"; "around_origin": the segment at the set point
    (:attr:`~.equilibria.EquilibriumSet.origin`). Empty when the set cannot
    be computed at some value.
    """
    out = []
    for value in np.linspace(lo, hi, EQUILIBRIUM_POINTS):
        at = spec.replace(**{name: value})
        try:
            eqset = equilibrium_set(at)
        except ModelError:
            return []
        for seg in eqset.segments:
            out.append({'r': float(value),
                        'extent': [seg.x1_lo - at.setpoint, seg.x1_hi - at.setpoint],
                        'stable': seg.stability == 'stable',
                        'around_origin': seg is eqset.origin})
    return out


def census_values(lo: float, hi: float, count: int, bifurcations) -> list[float]:
    """
    Return where the census looks: ``count`` values over [lo, hi] and every interval's middle.

    The intervals are those between consecutive bifurcations (more than
    2 LOCATE_TOL apart), so that every stretch the diagram tells apart is
    visited.
    """
    marks = sorted({round(b.value, 6) for b in bifurcations if lo < b.value < hi})
    middles = [(a + b) / 2 for a, b in zip(marks[:-1], marks[1:]) if b - a > 2 * LOCATE_TOL]
    return sorted({float(v) for v in np.linspace(lo, hi, count)} | set(middles))


def _near_cycles(curves, value: float, center_at) -> list[np.ndarray]:
    """
    Return a start near every traced cycle at ``value``, (4,) each about the set point.

    It is the nearest point's state scaled by 1 + NEAR about its set point,
    ``center_at(v)`` (4,) at parameter value v (:attr:`ModelSpec.center`).
    """
    starts = []
    for curve in curves:
        for a, b in zip(curve.points[:-1], curve.points[1:]):
            if min(a.value, b.value) <= value <= max(a.value, b.value):
                near = a if abs(a.value - value) <= abs(b.value - value) else b
                starts.append((near.state - center_at(near.value))
                              * (1.0 + attractor_census.NEAR))
    return starts


def _match(attractor, value: float, branches: list[Segment], spec: ModelSpec) -> str | None:
    """
    Return the label of what explains an attractor at ``value``, or None.

    A cycle is on a stable branch when its peak and period are within MATCH
    of the branch's at ``value`` (the peak as a share of the branch's swing);
    rest is in the stable equilibrium set (EQUILIBRIA) when the segment at the
    set point holds its x1 (:func:`~.census.segment_of`; the census tells rests
    in different segments apart), in another segment of it (OUTER_EQUILIBRIA:
    every interior point of a segment is an equilibrium, whatever its ends
    do) when one holds it, and nothing explains it where the set cannot be
    computed.
    """
    if attractor.kind == 'rest':
        try:
            eqset = equilibrium_set(spec)
        except ModelError:
            return None
        k = attractor_census.segment_of(eqset.segments, attractor.state[0])
        if k is None:
            return None
        return EQUILIBRIA if eqset.segments[k] is eqset.origin else OUTER_EQUILIBRIA
    if attractor.kind != 'periodic':
        return None
    for b in branches:
        if b.stable and any(abs(attractor.peak - peak) <= MATCH * (peak - trough)
                            and abs(attractor.period - period) <= MATCH * period
                            for peak, trough, period in b.at(value)):
            return b.label
    return None


def _multiple_of(point: BranchPoint, value: float, branches: list[Segment]) -> int:
    """
    Return a new cycle's period in periods of the cycles of the first multiple at ``value``.

    It is 2 or 4 when a branch of the first multiple there has a cycle of
    that fraction of its period (to MATCH) and a peak within a fifth of its
    swing, else 1.
    """
    for m in (4, 2):
        if any(abs(m * period - point.period) <= MATCH * point.period
               and abs(peak - point.peak) <= 0.2 * (peak - trough)
               for b in branches if b.multiple == 1 for peak, trough, period in b.at(value)):
            return m
    return 1


def _census(builder: _Builder, values, sweep) -> list[list]:
    """Return the attractors at each of ``values`` (:func:`~.census.census`), unmatched."""
    specs = [builder._tracer(v).spec for v in values]
    starts = [list(attractor_census.CENSUS_STARTS) + _near_cycles(builder.curves, v,
                                                                  builder.center)
              for v in values]
    return attractor_census.census(specs, starts, builder.tol, sweep)


def _seed_from_census(builder: _Builder, values, found, branches) -> int:
    """
    Trace a curve through every periodic attractor no branch explains; return how many.

    One that doubles a known cycle's period beyond max_multiple is left out.
    """
    traced = 0
    for value, attractors in zip(values, found):
        tracer = builder._tracer(value)
        for a in attractors:
            if a.kind != 'periodic' or _match(a, value, branches, tracer.spec) is not None:
                continue
            try:
                cycle = find_cycle(tracer.spec, (a.state, a.period), tol=builder.tol)
                point, half = builder.first_point(tracer, cycle)
            except (ShootingError, ModelError):
                continue
            multiple = _multiple_of(point, value, branches)
            if multiple <= builder.max_multiple:
                traced += len(builder.add(tracer, point, half, multiple))
    return traced


def diagram(spec: ModelSpec, name: str, lo: float, hi: float, *, tol: float = DEFAULT_TOL,
            progress=None, max_multiple: int = MAX_MULTIPLE, census: int = 0,
            sweep=None) -> Diagram:
    """
    Compute the bifurcation diagram of ``spec`` in parameter ``name`` over [lo, hi].

    See the module docstring. ``progress(point)`` is called for every
    continuation point; max_multiple: doubled cycles are traced while their
    period is at most this many periods of the cycle they doubled from (1:
    no period doubling is followed); census: values of the parameter for the
    attractor census (0: none); sweep: a :class:`friction_arm.parallel.Sweep`
    the census runs on (None: in this process).
    """
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ModelError(f'need a finite range lo < hi for the parameter, got [{lo}, {hi}]')
    if max_multiple < 1 or census < 0:
        raise ModelError(f'need max_multiple >= 1 and census >= 0, got {max_multiple} and '
                         f'{census}')
    spec.value(name)
    builder = _Builder(spec, name, lo, hi, tol, progress, max_multiple)
    for value, point, half, tracer in builder.seeds():
        builder.add(tracer, point, half)
    builder.switch_all()
    result = _result(builder, spec)
    if census:
        values = census_values(lo, hi, census, result.bifurcations)
        found = _census(builder, values, sweep)
        if _seed_from_census(builder, values, found, result.branches):
            builder.switch_all()
            result = _result(builder, spec)
        result.census = [
            CensusEntry(v, tuple(replace(a, branch=_match(a, v, result.branches,
                                                          builder._tracer(v).spec))
                                 for a in attractors))
            for v, attractors in zip(values, found)]
        result.census_starts = len(attractor_census.CENSUS_STARTS)
    return result


def _result(builder: _Builder, spec: ModelSpec) -> Diagram:
    """Return the Diagram of the curves traced so far: branches, bifurcations, names."""
    curves, name = builder.curves, builder.name
    result = Diagram(name, builder.lo, builder.hi, curves=curves,
                     setpoint=None if name == SETPOINT else spec.setpoint,
                     symmetric=builder.symmetric)
    pieces = _segments(curves, builder.symmetric)
    labels = _label(curves, pieces, builder.originals)
    index = {piece: j for j, piece in enumerate(pieces)}
    images = {o: i for i, o in builder.originals.items()}
    for j, (k, i0, i1) in enumerate(pieces):
        curve = curves[k]
        ends = curve.ends.split(' | ')[-1] if i1 == len(curve.points) - 1 else CONTINUES
        other = builder.originals.get(k, images.get(k))
        branch = Segment(labels[j], tuple(curve.points[i0:i1 + 1]), ends, curve.multiple,
                         mirror=None if other is None else labels[index[(other, i0, i1)]])
        result.branches.append(replace(branch, name=branch_name(branch.own, curve.multiple)))
    result.branches.sort(key=lambda b: _label_order(b.label))
    result.bifurcations = _bifurcations(curves, pieces, labels, builder.least)
    letters, numerals = study_labels(result.branches, result.bifurcations) \
        if builder.symmetric else ({}, {})
    result.branches = [replace(b, study_label=letters.get(b.label)) for b in result.branches]
    result.bifurcations = [replace(f, study_label=numerals.get(k))
                           for k, f in enumerate(result.bifurcations)]
    result.equilibria = _equilibria(spec, name, builder.lo, builder.hi)
    return result


def _bifurcations(curves, pieces, labels, least: float = 0.0) -> list[Bifurcation]:
    """
    Return the located changes that are bifurcations, with the labels of their branches.

    Each comes with the labels of the branches that meet there: the pieces
    holding its located point, and those that end or begin at it (``least``:
    of :func:`_close`).
    """
    found = []
    for curve in curves:
        for change in curve.changes:
            at = change.at
            if change.kind not in BIFURCATION_KINDS or any(
                    b.kind == change.kind and _close(at, b.point, 1e-3, least) for b in found):
                continue
            meet = {labels[j] for j, (k, i0, i1) in enumerate(pieces)
                    if any(p is at for p in curves[k].points[i0:i1 + 1])
                    or _close(curves[k].points[i0], at, MEETS, least)
                    or _close(curves[k].points[i1], at, MEETS, least)}
            meet |= {labels[_born_at(curves, pieces, k)] for k, c in enumerate(curves)
                     if c.origin is not None and _close(c.origin, at, 1e-9)}
            found.append(_Found(change.kind, at, tuple(sorted(meet, key=_label_order))))
    return [Bifurcation(f.kind, f.point.value, f.point.peak, f.branches)
            for f in sorted(found, key=lambda f: f.point.value)]


def _born_at(curves, pieces, k: int) -> int:
    """Return the piece of curve k born at its period doubling: the end nearest its origin."""
    origin = curves[k].origin
    ends = [(abs(curves[k].points[i].value - origin.value), j)
            for j, (kk, i0, i1) in enumerate(pieces) if kk == k for i in (i0, i1)]
    return min(ends)[1]


def _label_order(label: str) -> tuple:
    return int(label.rstrip("'")), label


@dataclass(frozen=True)
class _Found:
    kind: str
    point: BranchPoint
    branches: tuple
