"""
An attractor census: where simulations from many starts settle, at one model.

A branch diagram (:mod:`friction_arm.analysis.bifurcation`) holds the cycles
that continuation met; the census looks from the other side. The loop is
simulated from each of several starts (CENSUS_STARTS, spread over the phase
space: large and small angles either way, pushes, observer errors; the
caller adds starts near the cycles it knows) and each response is classified
by :func:`settle`. Starts are given about the set point y_d (``spec.center``
is added to each), and what is measured of x1 (peaks, troughs, the rest
value) is x1 - y_d; states (``Attractor.state``, the Poincare section) are
the loop's own:

- ``rest``: the last four turning points of x1 lie within REST_SWING (or x1
  turns fewer than four times in a stretch of CHUNK s); :func:`attractors_task`
  tells rests apart by the equilibrium segment that holds them (an arm held
  off its set point by an unbalance can also come to rest in an outer one);
- ``periodic``: the states at the turning points of x1 (x2 = 0) repeat, after
  some lag, to REPEAT_TOL of the swing; the cycle is then shot
  (:func:`~friction_arm.analysis.shooting.find_cycle`) for its exact peak and
  period. A response that repeats only to LOOSE_REPEAT (a cycle that attracts
  slowly, its multiplier near 1) counts as periodic when shooting from it
  finds a stable cycle it lies near;
- ``unsettled``: the response never repeats within CENSUS_TIME but the range
  of its maxima still shrinks (by SHRINKING over the last stretch): it has
  not settled yet, and the census says so rather than guess;
- otherwise ``quasi-periodic`` or ``chaotic``, told apart by the largest
  Lyapunov exponent from the variational equations with their saltation jumps
  (positive beyond CHAOTIC: chaotic; near zero for a quasi-periodic response,
  as for a periodic one), and reported with the range of the peaks and the
  Poincare section (x1, xhat1 at the maxima of x1, x2 = 0 crossing
  downwards).

:func:`census` maps :func:`attractors_task` over the parameter values on a
:class:`friction_arm.parallel.Sweep` (or here, without one).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .equilibria import equilibrium_set
from .shooting import find_cycle, repeat_offset, REST_SWING, ShootingError, STUDY_START
from ..model.params import ModelError
from ..model.spec import ModelSpec
from ..parallel import run_on
from ..sim.hybrid import DEFAULT_TOL, flow, simulate_chunks, SimulationError

CENSUS_STARTS = (
    STUDY_START, (-3.1, 0.0, -3.0, 0.0), (1.0, 0.0, 0.0, 0.0), (-1.0, 0.0, 0.0, 0.0),
    (0.3, 0.0, 0.0, 0.0), (-0.3, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0, 0.0), (0.05, 0.0, 0.0, 0.0),
    (0.02, 0.0, 0.0, 0.0), (0.01, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, -2.0, 0.0, 0.0),
    (-0.2, 0.0, 0.0, 0.3), (0.1, 0.0, 0.15, 0.0), (0.2, 0.0, -0.1, 0.5), (0.0, 1.0, 0.3, -0.5),
)
NEAR = 0.02               # starts near a known cycle: its state scaled by 1 + NEAR about
#                           the set point
CENSUS_TIME = 2000.0      # s simulated at most per start
CHUNK = 100.0             # s between looks at the response
REPEAT_TOL = 1e-5         # share of the swing: turning states repeating this closely, settled
LOOSE_REPEAT = 2e-2       # ... this closely: a guess for shooting
TRAVERSED = 1e-3          # share of the swing: a cycle this close to itself 1/k of a period
#                           later is a shorter one traversed k times
MAX_LAG = 16              # turning points per period at most (8 maxima)
LYAPUNOV_TIME = 500.0     # s over which the largest Lyapunov exponent is estimated
LYAPUNOV_STEP = 1.0       # s between renormalisations
CHAOTIC = 0.05            # 1/s: a largest Lyapunov exponent above this is chaos
SECTION_POINTS = 200      # Poincare section points kept
SHRINKING = 0.02          # the maxima's range shrinking by this share in the last stretch
#                           of a response that never repeats: it is still settling
SAME = 1e-2               # relative: attractors with peak and period this close are one
KINDS = ('periodic', 'rest', 'quasi-periodic', 'chaotic', 'unsettled')


@dataclass(frozen=True)
class Attractor:
    """
    Where the responses from ``starts`` starts settled.

    kind: one of KINDS; peak [rad]: the peak of x1 - y_d on the cycle
    (periodic), the largest |x1 - y_d| at rest (rest), the largest maximum of
    x1 - y_d (the others), y_d the set point; period [s] (periodic, else
    None); trough [rad]: the least minimum of x1 - y_d; peak_range [rad]:
    (least, largest) maximum of x1 - y_d over the last stretch; section
    (k, 2): the loop's (x1, xhat1) at the last maxima of x1 (quasi-periodic
    and chaotic, else None); lyapunov [1/s] (those two, else None); state
    (4,): a state of the loop on it (on the shot cycle, else the end of one
    response); starts: how many starts reached it; branch: what explains it,
    set by the caller (None: nothing, or not asked); segment: of a rest, the
    index of the equilibrium segment that holds it
    (:attr:`~.equilibria.EquilibriumSet.segments`, set by
    :func:`attractors_task`; None: none does, or not asked).
    """

    kind: str
    peak: float
    period: float | None
    trough: float
    peak_range: tuple
    section: np.ndarray | None
    lyapunov: float | None
    state: np.ndarray
    starts: int = 1
    branch: str | None = None
    segment: int | None = None

    def same(self, other: 'Attractor') -> bool:
        """
        Whether two attractors are one: same kind, and peak, trough and period within SAME.

        Two rests are one when the same equilibrium segment holds them.
        """
        if self.kind != other.kind:
            return False
        if self.kind == 'rest':
            return self.segment == other.segment
        swing = max(self.peak - self.trough, 1e-9)
        if abs(self.peak - other.peak) > SAME * swing or abs(self.trough - other.trough) \
                > SAME * swing:
            return False
        return self.period is None or abs(self.period - other.period) <= SAME * self.period

    def as_dict(self) -> dict:
        """JSON-ready (without the state; the section as [x1, xhat1] pairs)."""
        out = {'kind': self.kind, 'peak': self.peak, 'period': self.period,
               'branch': self.branch, 'starts': self.starts}
        if self.section is not None:
            out.update(peak_range=list(self.peak_range), lyapunov=self.lyapunov,
                       section=self.section.tolist())
        return out


def _lag(states: np.ndarray, swing: float, tol: float) -> int | None:
    """
    Return the smallest lag after which the last turning states repeat to tol x swing.

    The last max(2 lag, 4) states must each repeat the one ``lag`` before it;
    None when no lag up to MAX_LAG does.
    """
    for lag in range(1, MAX_LAG + 1):
        n = max(2 * lag, 4)
        if states.shape[0] < n + lag:
            return None
        d = np.abs(states[-n:] - states[-n - lag:-lag]).max()
        if d <= tol * swing:
            return lag
    return None


def _maxima(x1: np.ndarray) -> np.ndarray:
    """Return the indices of the turning points of x1 that are maxima (above both neighbours)."""
    return np.flatnonzero((x1[1:-1] > x1[:-2]) & (x1[1:-1] > x1[2:])) + 1


def _shoot(spec, part, lag, tol):
    """
    Return the stable cycle the response repeats after ``lag`` turning points, or None.

    It is shot from the middle of those turning points. A response that
    alternates while it settles (a multiplier near -1) repeats only after two
    or three periods, so shooting over a third and a half of the time comes
    first (where ``lag`` leaves at least two turning points, a maximum and a
    minimum, to each), then over all of it; a cycle counts when its period
    and peak match the response's to SAME (the peak as a share of the
    swing) and it is no shorter cycle traversed two or three times (peaks
    about the set point).
    """
    t, x1 = part.extrema_t, part.extrema_xi[-lag - 1:, 0] - spec.setpoint
    span, peak, swing = float(t[-1] - t[-1 - lag]), float(x1.max()), float(np.ptp(x1))
    start = part.xi[int(np.argmin(np.abs(part.t - 0.5 * (t[-1] + t[-1 - lag]))))]
    for k in (3, 2, 1):
        if lag % k or lag // k < 2:
            continue
        try:
            cycle = find_cycle(spec, (start, span / k), tol=tol)
        except (ShootingError, ModelError):
            continue
        repeated = any(np.linalg.norm(repeat_offset(spec, cycle.state, cycle.period, swing, tol,
                                                    times)) < TRAVERSED
                       for times in (2, 3))
        if (cycle.stable and not repeated and abs(cycle.period - span / k) <= SAME * cycle.period
                and abs(cycle.amplitude - peak) <= SAME * swing):
            return cycle
    return None


def lyapunov(spec: ModelSpec, xi, mode: int, duration: float = LYAPUNOV_TIME,
             tol: float = DEFAULT_TOL) -> float:
    """
    Return the largest Lyapunov exponent [1/s] along the response from ``xi`` (in ``mode``).

    A tangent vector is carried by the Jacobian of the flow map (with the
    saltation jumps at every switch) over ``duration`` s, renormalised every
    LYAPUNOV_STEP s; the exponent is the mean growth rate of its length.
    """
    v = np.ones(4) / 2.0
    growth = 0.0
    steps = int(round(duration / LYAPUNOV_STEP))
    for _ in range(steps):
        fl = flow(spec, xi, LYAPUNOV_STEP, tol, mode)
        v = fl.jacobian @ v
        norm = float(np.linalg.norm(v))
        if not norm > 0:            # contracted to nothing (a stick phase): start afresh
            v, norm = np.ones(4) / 2.0, 1.0
        growth += np.log(norm)
        v, xi, mode = v / norm, fl.xi, fl.mode
    return growth / (steps * LYAPUNOV_STEP)


def settle(spec: ModelSpec, xi0, tol: float = DEFAULT_TOL,
           duration: float = CENSUS_TIME) -> Attractor:
    """
    Simulate the loop from ``xi0`` until it settles and classify where (module docstring).

    ``xi0`` (4,) is given about the set point: the loop starts at ``spec.center + xi0``.
    """
    part, ranges = None, []
    for part in simulate_chunks(spec, spec.center + np.asarray(xi0, dtype=float), duration,
                                tol, CHUNK):
        states = part.extrema_xi
        x1 = states[:, 0] - spec.setpoint
        tops = _maxima(x1)
        ranges.append(float(np.ptp(x1[tops])) if tops.size else 0.0)
        if x1.size < 4 or np.ptp(x1[-4:]) < REST_SWING:
            x = part.final_state
            error = float(x[0] - spec.setpoint)
            return Attractor('rest', abs(error), None, -abs(error), (error, error), None, None,
                             x)
        swing = float(np.ptp(x1))
        lag = _lag(states, swing, REPEAT_TOL)
        if lag is not None:
            return _periodic(spec, part, lag, tol, shot_only=False)
    lag = _lag(states, swing, LOOSE_REPEAT)
    if lag is not None:
        found = _periodic(spec, part, lag, tol, shot_only=True)
        if found is not None:
            return found
    maxima = x1[tops] if tops.size else x1
    section = states[tops][-SECTION_POINTS:][:, [0, 2]]
    exponent = lyapunov(spec, part.final_state, part.mode, tol=tol)
    shrinking = len(ranges) > 1 and ranges[-1] < (1.0 - SHRINKING) * ranges[-2]
    kind = 'unsettled' if shrinking else 'chaotic' if exponent > CHAOTIC else 'quasi-periodic'
    return Attractor(kind,
                     float(maxima.max()), None, float(x1.min()),
                     (float(maxima.min()), float(maxima.max())), section, float(exponent),
                     part.final_state)


def _periodic(spec, part, lag, tol, shot_only: bool) -> Attractor | None:
    """
    Return the periodic attractor the last ``lag`` turning points of ``part`` repeat.

    Its peak (about the set point), period and state are the cycle's that shooting finds
    (:func:`_shoot`), or the response's own when it finds none (then None,
    with ``shot_only``).
    """
    t, x1 = part.extrema_t, part.extrema_xi[-lag - 1:, 0] - spec.setpoint
    cycle = _shoot(spec, part, lag, tol)
    if cycle is None:
        if shot_only:
            return None
        return Attractor('periodic', float(x1.max()), float(t[-1] - t[-1 - lag]),
                         float(x1.min()), (float(x1.max()),) * 2, None, None, part.final_state)
    return Attractor('periodic', cycle.amplitude, cycle.period, float(x1.min()),
                     (cycle.amplitude,) * 2, None, None, cycle.state)


def merge(found: list[Attractor]) -> list[Attractor]:
    """Return the distinct attractors among ``found``, each counting the starts that reached it."""
    out = []
    for a in found:
        for k, b in enumerate(out):
            if b.same(a):
                out[k] = replace(b, starts=b.starts + a.starts, peak=max(b.peak, a.peak)
                                 if b.kind == 'rest' else b.peak)
                break
        else:
            out.append(a)
    return out


def attractors_task(item) -> list[Attractor]:
    """
    Return the distinct attractors of one model: item = (spec, starts, tol).

    A start whose simulation fails (too many switches, say) is left out; a
    rest is given the equilibrium segment that holds it (:func:`segment_of`).
    """
    spec, starts, tol = item
    try:
        segments = equilibrium_set(spec).segments
    except ModelError:                  # a set not derived for this model: no segment
        segments = ()
    found = []
    for xi0 in starts:
        try:
            a = settle(spec, xi0, tol)
        except (SimulationError, ModelError):
            continue
        found.append(replace(a, segment=segment_of(segments, a.state[0])) if a.kind == 'rest'
                     else a)
    return merge(found)


def segment_of(segments, x1: float) -> int | None:
    """
    Return the index of the segment among ``segments`` holding the angle x1 [rad], or None.

    A rest may still creep by REST_SWING, so a segment holds x1 that close to it.
    """
    return next((k for k, s in enumerate(segments)
                 if s.x1_lo - REST_SWING <= x1 <= s.x1_hi + REST_SWING), None)


def census(specs, starts, tol: float = DEFAULT_TOL, sweep=None) -> list[list[Attractor]]:
    """
    Return the attractors of each model in ``specs`` (a list per model).

    starts: one sequence of (4,) starts per model, about its set point; sweep: a
    :class:`friction_arm.parallel.Sweep` to map on (None: here, in turn).
    """
    items = [(spec, tuple(map(tuple, s)), tol) for spec, s in zip(specs, starts)]
    return run_on(sweep, attractors_task, items, progress='attractor census')
