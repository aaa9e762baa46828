"""
The reference the loop regulates to: set points, trajectories and what a run recorded.

The control law regulates to x_d(t) = (y_d(t), dy_d/dt(t)) [rad, rad/s]
(docs/model.md): ubar = N (xhat - x_d). A :class:`Reference` is that x_d as
pieces of cubic polynomials in time, each holding from its start up to the
next one's:

    y_d(t) = c0 + c1 s + c2 s^2 + c3 s^3,   s = t - t_k   on [t_k, t_{k+1})

(before the first piece's start the reference holds its value there). The
exact simulator writes one piece at a time into the kernels' parameter vector
(:func:`friction_arm.model.layout.with_piece`); the discrete controller reads
:meth:`Reference.at` once a sample.

Trajectories are taken the way ros2_controllers' joint_trajectory_controller
takes a ``trajectory_msgs/JointTrajectory``: points (time_from_start [s],
position [rad], velocity [rad/s] or none) with time_from_start strictly
increasing; position-only points are joined by straight lines, points with
velocities by cubic splines (Hermite: position and velocity at both ends);
after the last point the reference holds its position (a trajectory with
velocities must end at rest). :meth:`Reference.replaced` starts one at a
time from the reference in force then, without a jump: the first point is
reached from there, unless it lies at the start itself (a time_from_start of
0: a step). Points already past at the start (a stamp in the past) are
dropped and the first one ahead is reached from the reference in force,
which keeps the reference from jumping; joint_trajectory_controller instead
jumps onto the segment between the points on either side of now. Empty trajectories, times
that do not increase, NaN or infinite values and (with ``limits``) positions
outside them are refused with a one-line :class:`ModelError`, as is one that
ends before it starts.

A trajectory *file* (:func:`load_rows`: YAML or CSV, rows ``[t, position]``
or ``[t, position, velocity]``, t counted from the start of the run) is read
by :meth:`Reference.from_rows`: its first rows form a trajectory started at
t = 0 from the held set point, and a time given twice is a step: the rows
from the second on form a trajectory started at that time, its first point
reached at once (:func:`trajectory_parts`; each part, a trajectory a
controller takes, ends at rest). So ``[[0, 0], [2, 0], [2, 1]]`` holds 0 rad until 2 s and
1 rad from then on (a step), and ``[[2, 0], [4, 1]]`` moves from the set
point held at 0 s to 0 rad at 2 s, then ramps to 1 rad at 4 s and holds it.
"""

from __future__ import annotations

from bisect import bisect_right
import csv
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from .params import finite, ModelError, read_yaml

ROW_FORMS = ('[t, position]', '[t, position, velocity]')


@dataclass(frozen=True)
class Point:
    """A trajectory point: time [s] from the trajectory's start, position [rad], velocity."""

    time: float
    position: float
    velocity: float | None = None


def check_points(points, limits: tuple[float, float] | None = None) -> tuple[Point, ...]:
    """
    Return ``points`` (a sequence of :class:`Point`) checked, or raise a one-line ModelError.

    Refused: no points; a time_from_start below 0 or not above the one before;
    a position or velocity that is NaN or infinite; velocities on some points
    and not on others; a last velocity other than 0; with
    ``limits`` (lo, hi) [rad], a position outside them.
    """
    points = tuple(points)
    if not points:
        raise ModelError('empty trajectory: no points')
    checked = []
    for i, point in enumerate(points):
        time = finite(f'point {i}: time_from_start', point.time)
        position = finite(f'point {i}: position', point.position)
        velocity = (None if point.velocity is None
                    else finite(f'point {i}: velocity', point.velocity))
        if time < 0:
            raise ModelError(f'point {i}: time_from_start must be >= 0 s, got {time:g}')
        if checked and time <= checked[-1].time:
            raise ModelError(f'time_from_start must increase: point {i} at {time:g} s follows '
                             f'point {i - 1} at {checked[-1].time:g} s')
        if limits is not None and not limits[0] <= position <= limits[1]:
            raise ModelError(f'point {i}: position {position:g} rad is outside the position '
                             f'limits [{limits[0]:g}, {limits[1]:g}] rad')
        checked.append(Point(time, position, velocity))
    with_velocity = [p.velocity is not None for p in checked]
    if any(with_velocity) and not all(with_velocity):
        raise ModelError('points must all give a velocity or none: point '
                         f'{with_velocity.index(not with_velocity[0])} differs from point 0')
    if checked[-1].velocity not in (None, 0.0):
        raise ModelError(f'the last point must be at rest (velocity 0), got '
                         f'{checked[-1].velocity:g} rad/s: the reference would end moving')
    return tuple(checked)


def _line(y_a: float, y_b: float, h: float) -> tuple[float, float, float, float]:
    """Coefficients of the straight line from y_a to y_b over h [s]."""
    return (y_a, (y_b - y_a) / h, 0.0, 0.0)


def _hermite(y_a: float, v_a: float, y_b: float, v_b: float, h: float):
    """Coefficients of the cubic from (y_a, v_a) to (y_b, v_b) over h [s]."""
    slope = (y_b - y_a) / h
    return (y_a, v_a, (3.0 * slope - 2.0 * v_a - v_b) / h, (v_a + v_b - 2.0 * slope) / h ** 2)


def _hold(y: float) -> tuple[float, float, float, float]:
    return (y, 0.0, 0.0, 0.0)


def _within(piece, h: float, limits: tuple[float, float], i: int) -> None:
    """
    Raise a ModelError (one line) if the piece reaching point ``i`` leaves ``limits`` [rad].

    ``piece``: c0 ... c3 over [0, h] [s]. Its extremes lie at its ends or where
    its velocity c1 + 2 c2 s + 3 c3 s^2 vanishes inside.
    """
    c0, c1, c2, c3 = piece
    stationary = [s.real for s in np.roots([3.0 * c3, 2.0 * c2, c1]) if abs(s.imag) < 1e-12
                  and 0.0 < s.real < h] if (c2 or c3) else []
    for s in stationary:
        y = c0 + s * (c1 + s * (c2 + s * c3))
        if not limits[0] <= y <= limits[1]:
            raise ModelError(f'the piece to point {i} reaches {y:.6g} rad, outside the position '
                             f'limits [{limits[0]:g}, {limits[1]:g}] rad (a cubic overshoots '
                             f'between points)')


class Reference:
    """
    x_d(t) as pieces of cubic polynomials (see the module docstring).

    ``starts`` (k,): the pieces' start times [s], increasing; ``coefficients``
    (k, 4): c0 ... c3 of each about its start. Build one with :meth:`hold`,
    :meth:`replaced`, :meth:`from_rows` or :meth:`from_samples`.
    """

    def __init__(self, starts, coefficients):
        starts = [float(t) for t in starts]
        coefficients = [tuple(float(c) for c in row) for row in coefficients]
        if not starts or len(starts) != len(coefficients) or any(len(c) != 4
                                                                 for c in coefficients):
            raise ValueError('a reference needs one row of 4 coefficients per piece')
        if any(b <= a for a, b in zip(starts, starts[1:])):
            raise ValueError('the pieces of a reference must start at increasing times')
        values = starts[:1] + [c for row in coefficients for c in row]
        if not all(math.isfinite(v) for v in values):
            raise ValueError('a reference must be finite')
        self._starts = starts
        self._coefficients = coefficients

    @classmethod
    def hold(cls, position: float = 0.0, at: float = 0.0) -> 'Reference':
        """Return the set point ``position`` [rad], held from ``at`` [s] (and before)."""
        return cls([at], [_hold(finite('set point', position))])

    # ------------------------------------------------------------------ reading
    @property
    def starts(self) -> np.ndarray:
        """Return the pieces' start times (k,) [s]."""
        return np.array(self._starts)

    @property
    def coefficients(self) -> np.ndarray:
        """Return c0 ... c3 of each piece, (k, 4)."""
        return np.array(self._coefficients)

    def _piece(self, t: float) -> int:
        return max(0, bisect_right(self._starts, t) - 1)

    def at(self, t: float) -> tuple[float, float]:
        """Return (y_d [rad], dy_d/dt [rad/s]) at time t [s]."""
        k = self._piece(t)
        c0, c1, c2, c3 = self._coefficients[k]
        s = t - self._starts[k]
        if s < 0.0:
            return c0, 0.0
        return c0 + s * (c1 + s * (c2 + s * c3)), c1 + s * (2.0 * c2 + 3.0 * s * c3)

    def values(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Return y_d (n,) [rad] and dy_d/dt (n,) [rad/s] at times t (n,) [s]."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.starts, t, side='right') - 1, 0, None)
        c = self.coefficients[k]
        s = t - self.starts[k]
        before = s < 0
        s = np.where(before, 0.0, s)
        y = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * c[:, 3]))
        v = np.where(before, 0.0, c[:, 1] + s * (2.0 * c[:, 2] + 3.0 * s * c[:, 3]))
        return y, v

    def pieces(self, t0: float, t1: float):
        """
        Yield (a, b, start, coefficients (4,)) of the pieces over [t0, t1] [s], in order.

        [a, b] is the part of [t0, t1] the piece holds on, ``start`` the time its
        polynomial is written about (before the first piece's start: its value
        there, held).
        """
        bounds = [t0, *(t for t in self._starts if t0 < t < t1), t1]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a < self._starts[0]:
                yield a, b, a, np.array(_hold(self._coefficients[0][0]))
            else:
                k = self._piece(a)
                yield a, b, self._starts[k], np.array(self._coefficients[k])

    def since(self, t: float) -> 'Reference':
        """Return this reference without the pieces that ended before t [s] (the same after t)."""
        k = self._piece(t)
        return Reference(self._starts[k:], self._coefficients[k:]) if k > 0 else self

    def changes(self) -> np.ndarray:
        """Return the times [s] where a piece starts after the first (k - 1,)."""
        return self.starts[1:]

    # ------------------------------------------------------------------ building
    def replaced(self, points, start: float, stamp: float | None = None,
                 limits: tuple[float, float] | None = None) -> 'Reference':
        """
        Return this reference up to ``start`` [s], then the trajectory ``points``.

        ``points`` (:class:`Point`) count their times from ``stamp`` [s] (default:
        ``start``, "start now"); those at or before ``start`` are dropped but for
        one exactly at it, which the reference jumps to (a step). The first point
        ahead is reached from this reference's value at ``start``: by a straight
        line (positions only) or a cubic with that velocity. ModelError (one line)
        if the points are refused (:func:`check_points`), all lie before ``start``,
        or a piece leaves ``limits`` between its ends (a cubic's overshoot: the
        positions at the points are within them).
        """
        points = check_points(points, limits)
        origin = start if stamp is None else float(stamp)
        times = [origin + p.time for p in points]
        ahead = [i for i, t in enumerate(times) if t >= start]
        if not ahead:
            raise ModelError(f'the trajectory ends at {times[-1]:.6g} s, before it starts at '
                             f'{start:.6g} s')
        keep = [k for k, t in enumerate(self._starts) if t < start]
        starts = [self._starts[k] for k in keep]
        coefficients = [self._coefficients[k] for k in keep]
        y, v = self.at(start)
        t_a, first = start, ahead[0]
        if times[first] == start:           # a step to the first point
            y, v = points[first].position, points[first].velocity or 0.0
            first += 1
        for i in range(first, len(points)):
            h = times[i] - t_a
            p = points[i]
            piece = (_line(y, p.position, h) if p.velocity is None
                     else _hermite(y, v, p.position, p.velocity, h))
            if limits is not None:
                _within(piece, h, limits, i)
            starts.append(t_a)
            coefficients.append(piece)
            t_a, y, v = times[i], p.position, p.velocity or 0.0
        starts.append(t_a)
        coefficients.append(_hold(y))
        return Reference(starts, coefficients)

    @classmethod
    def from_rows(cls, rows, setpoint: float = 0.0, limits=None) -> 'Reference':
        """
        Return the reference of trajectory rows [t, position(, velocity)] (the module docstring).

        t [s] counts from the run's start, rows in time order; a time given
        twice is a step (:func:`trajectory_parts`). Before the first row's time
        the reference moves from ``setpoint`` [rad], held at t = 0. ModelError
        (one line) names a bad row or part.
        """
        reference = cls.hold(setpoint)
        for at, points in trajectory_parts(rows, limits):
            try:
                reference = reference.replaced(points, start=at, limits=limits)
            except ModelError as err:
                raise ModelError(f'trajectory from {at:g} s: {err}') from None
        return reference

    @classmethod
    def from_samples(cls, t, y, v=None) -> 'Reference':
        """
        Return the reference a run recorded at its samples: times t (n,) [s], y_d, dy_d/dt.

        Each sample starts a piece y_d + dy_d/dt (t - t_k): exact at the samples
        (all a discrete controller reads), and for holds and ramps between them.
        """
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        v = np.zeros_like(y) if v is None else np.nan_to_num(np.asarray(v, dtype=float))
        if not (t.ndim == 1 and t.shape == y.shape == v.shape and t.size):
            raise ValueError('from_samples needs t, y (and v) of one length, at least one')
        change = np.concatenate(([True], (np.diff(y) != 0) | (np.diff(v) != 0)
                                 | (v[1:] != 0)))
        k = np.flatnonzero(change)
        return cls(t[k], np.column_stack([y[k], v[k], np.zeros(k.size), np.zeros(k.size)]))

    def __eq__(self, other) -> bool:
        return (isinstance(other, Reference) and self._starts == other._starts
                and self._coefficients == other._coefficients)

    def __repr__(self) -> str:
        return f'Reference({len(self._starts)} piece(s) from {self._starts[0]:g} s)'


def trajectory_parts(rows, limits=None) -> list[tuple[float, tuple[Point, ...]]]:
    """
    Return the trajectories that rows [t, position(, velocity)] hold: (at [s], points).

    t [s] counts from the run's start. The first part starts at 0, and one
    starts at every time given twice (a step), each point's time counted
    from its part's ``at``. Each part is a trajectory a controller takes
    (:func:`check_points`: it ends at rest, within ``limits``); ModelError
    (one line) names the row or part that is not.
    """
    groups = [[]]
    for row in _checked_rows(rows):
        if groups[-1] and row.time == groups[-1][-1].time:
            groups.append([])
        groups[-1].append(row)
    parts = []
    for i, group in enumerate(groups):
        at = 0.0 if i == 0 else group[0].time
        try:
            parts.append((at, check_points([Point(p.time - at, p.position, p.velocity)
                                            for p in group], limits)))
        except ModelError as err:
            raise ModelError(f'trajectory from {at:g} s: {err}') from None
    return parts


def check_setpoint(value, limits=None) -> float:
    """Return the set point ``value`` [rad], finite and within ``limits``; ModelError if not."""
    value = finite('setpoint', value)
    if limits is not None and not limits[0] <= value <= limits[1]:
        raise ModelError(f'setpoint {value:g} rad is outside the position limits '
                         f'[{limits[0]:g}, {limits[1]:g}] rad')
    return value


def position_limits(value) -> tuple[float, float]:
    """Return [lo, hi] [rad] as (lo, hi), lo <= hi (infinite: none); ModelError if not."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ModelError(f'position_limits must be [lo, hi] rad, got {value!r}') from None
    if not lo <= hi:
        raise ModelError(f'position_limits must be [lo, hi] rad with lo <= hi, got [{lo}, {hi}]')
    return lo, hi


def _checked_rows(rows) -> list[Point]:
    """Return trajectory rows as Points (absolute times), ModelError naming a bad one."""
    if not isinstance(rows, (list, tuple)) or not rows:
        raise ModelError(f'a trajectory is a list of rows {ROW_FORMS[0]} or {ROW_FORMS[1]}, '
                         f'got {rows!r}')
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) not in (2, 3):
            raise ModelError(f'trajectory row {i} must be {ROW_FORMS[0]} or {ROW_FORMS[1]}, '
                             f'got {row!r}')
        values = [finite(f'trajectory row {i}', value) for value in row]
        point = Point(*values)
        if out and point.time < out[-1].time:
            raise ModelError(f'trajectory row {i}: t = {point.time:g} s comes before '
                             f'{out[-1].time:g} s (rows in time order)')
        if len(out) >= 2 and point.time == out[-1].time == out[-2].time:
            raise ModelError(f'trajectory row {i}: t = {point.time:g} s given three times '
                             f'(twice is a step)')
        out.append(point)
    return out


def load_rows(path) -> list:
    """
    Read the trajectory rows of a YAML or CSV file (a ``.csv`` suffix: CSV).

    YAML: a list of rows, or a mapping whose ``trajectory`` is one. CSV: one
    row per line, comma separated, a first line of column names allowed.
    ModelError (one line) if it cannot be read.
    """
    path = Path(path)
    if path.suffix.lower() != '.csv':
        doc = read_yaml(path, 'trajectory file')
        if isinstance(doc, dict):
            if set(doc) != {'trajectory'}:
                raise ModelError(f'trajectory file {path}: a mapping must hold trajectory: '
                                 f'only, got {sorted(map(str, doc))}')
            doc = doc['trajectory']
        return doc
    try:
        lines = [row for row in csv.reader(path.read_text().splitlines()) if row]
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise ModelError(f'cannot read trajectory file {path}: {err}') from None
    if lines and not _numeric(lines[0]):
        lines = lines[1:]                     # the column names
    rows = []
    for number, row in enumerate(lines, start=1):
        if not _numeric(row):
            raise ModelError(f'trajectory file {path}: row {number} is not numbers: {row}')
        rows.append([float(v) for v in row])
    return rows


def _numeric(row) -> bool:
    try:
        [float(v) for v in row]
    except ValueError:
        return False
    return True


def load_trajectory(path, setpoint: float = 0.0, limits=None) -> Reference:
    """Return the :class:`Reference` of a trajectory file (:func:`load_rows`, from_rows)."""
    try:
        return Reference.from_rows(load_rows(path), setpoint, limits)
    except ModelError as err:
        text = str(err)
        raise ModelError(text if str(path) in text else f'trajectory file {path}: {text}') \
            from None
