"""
Verify given gains: whether the loop can limit-cycle.

One simulation from one start shows one basin of attraction; the study's
large gains settle from its start and cycle from another. :func:`verify`
therefore combines three methods, each of which finds cycles the others
can miss:

1. simulation from many starts (:func:`starts`): the arm displaced over the
   amplitudes where cycles live, with the observer at rest (xhat = 0, what
   an observer started at rest sees) and with the observer matched
   (xhat = x), starts in motion, and the study's start;
2. shooting from every oscillation a simulation settles on: the cycle, its
   Floquet multipliers, its stability;
3. continuation from the cycles of nearby gains, in the pole radius r (r0:
   the gains' own radius; the pole angles and alpha kept): the cycles that
   simulations reach at smaller radii (NEARBY), where they are large and
   easy to reach, traced towards r0; the bifurcation diagram over
   [LOW r0, HIGH r0]; and the branches that leave the last fold of the
   gains' pole family at their alpha, which is located at alpha =
   FOLD_ALPHA and continued in (r, alpha) to theirs (simulation reaches no
   cycle of that branch at large alpha, even where it is stable). Every
   branch that crosses r0 is corrected at r0 by shooting, unstable cycles
   included.

The verdict is ``limit-cycling`` when any method found a cycle at the gains,
else ``cycle-free``: no cycle from any start, and no continued branch
reaching r0. Simulations count a swing of x1 below REST_SWING (1e-4 rad) as
rest; what the study's start settles on below it is sought separately
(:func:`settled_cycle`): past the fold III the exact loop keeps a stable
micro-cycle around its equilibrium set, a few micro-rad, under a tenth of
an encoder count, whose peak can exceed the set's steady-state error bound.
It is reported (``micro_cycles``), not counted in the verdict.

``margin`` is r0 minus the largest fold radius found (positive: the gains
lie past every fold found, by that much in the pole radius; negative: a fold
above r0 ends the cycles found); None when no fold was found, or when a
cycle found keeps going up to UP r0.

Everything is about the set point y_d of the spec (``spec.setpoint``): the
starts are given about it (``spec.center`` is added to each), the peaks of
the cycles and the steady-state error bound are those of x1 - y_d, and the
continuation in r keeps it; a cycle's ``state`` is the loop's own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bifurcation import diagram
from .continuation import Tracer
from .equilibria import steady_state_bound
from .fold_boundary import fold_boundary
from .shooting import (Cycle, find_cycle, guess_from_simulation, REST_SWING, ShootingError,
                       STUDY_START)
from ..model.spec import ModelSpec
from ..sim.hybrid import DEFAULT_TOL, simulate, SimulationError

AMPLITUDES = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 3.1)    # rad, displaced starts
SPEEDS = (0.05, 0.2, 1.0)     # rad/s, starts in motion from x1 = 0
NEARBY = (0.25, 0.5, 0.75, 0.9)   # radii, relative to the gains', whose cycles are continued
LOW, HIGH = 0.25, 1.05        # the continued range of r, relative to the gains' radius
UP = 20.0                     # a cycle at the gains is continued up to this radius over theirs
FOLD_ALPHA = 1.2              # alpha where the last fold is located before it is continued
FOLD_RANGE = (0.25, 4.0)      # r range searched there, relative to r0 alpha0 / FOLD_ALPHA
SAME = 1e-4                   # relative: two cycles this close in period and peak are one


@dataclass(frozen=True)
class FoundCycle:
    """
    A limit cycle at the gains and how it was found.

    ``start``: the simulation's start about the set point (None: by continuation).
    """

    cycle: Cycle
    found_by: str
    start: tuple | None

    def as_dict(self) -> dict:
        c = self.cycle.as_dict()
        return {'peak': c['amplitude'], 'period': c['period'], 'stable': c['stable'],
                'floquet_multipliers': c['floquet_multipliers'], 'symmetric': c['symmetric'],
                'state': c['state'], 'start': None if self.start is None else list(self.start),
                'found_by': self.found_by}


@dataclass(frozen=True)
class Verification:
    """The result of :func:`verify` (see the module docstring); ``as_dict`` is the JSON."""

    spec: ModelSpec
    limit_cycles: list
    starts_tried: int
    steady_state_error_bound: float
    radius: float
    continued: tuple
    folds: tuple = field(default=())
    micro_cycles: tuple = field(default=())

    @property
    def verdict(self) -> str:
        """Return 'limit-cycling' when a cycle was found at the gains, else 'cycle-free'."""
        return 'limit-cycling' if self.limit_cycles else 'cycle-free'

    @property
    def margin(self) -> float | None:
        """Return the radius past the largest fold found (None: no fold in the range)."""
        return self.radius - max(self.folds) if self.folds else None

    def as_dict(self) -> dict:
        gains = self.spec.gains
        return {
            'verdict': self.verdict,
            'setpoint': self.spec.setpoint,
            'limit_cycles': [c.as_dict() for c in self.limit_cycles],
            'starts_tried': self.starts_tried,
            'steady_state_error_bound': self.steady_state_error_bound,
            'margin': self.margin,
            'gains': {'N': list(gains.N), 'L': list(gains.L),
                      'controller_poles': list(self.spec.controller_poles),
                      'observer_poles': list(self.spec.observer_poles)},
            'radius': self.radius,
            'alpha': self.spec.value('alpha'),
            'continuation': {'parameter': 'r', 'range': list(self.continued),
                             'folds': list(self.folds)},
            'swing_resolution': REST_SWING,
            'micro_cycles': [{'peak': c.amplitude, 'period': c.period, 'stable': c.stable}
                             for c in self.micro_cycles],
        }


def starts() -> list[tuple]:
    """Return the starts [x1, x2, xhat1, xhat2] of :func:`verify` (about the set point)."""
    out = [STUDY_START]
    for a in AMPLITUDES:
        out += [(a, 0.0, 0.0, 0.0), (a, 0.0, a, 0.0)]
    out += [(0.0, v, 0.0, 0.0) for v in SPEEDS]
    return out


def _known(cycle: Cycle, found: list) -> bool:
    """Return whether ``cycle`` is one of ``found`` (same period and peak to SAME)."""
    return any(abs(cycle.period - f.cycle.period) <= SAME * cycle.period
               and abs(cycle.amplitude - f.cycle.amplitude)
               <= SAME * max(abs(cycle.amplitude), 1e-3) for f in found)


def shoot(spec: ModelSpec, guess, tol: float = DEFAULT_TOL) -> Cycle | None:
    """Return the cycle shooting finds from ``guess``, or None when it fails."""
    try:
        return find_cycle(spec, guess, tol)
    except (ShootingError, SimulationError):
        return None


def _crossings(curve, radius: float) -> list:
    """Return (xi, T) guesses where ``curve`` crosses ``radius``, interpolated linearly."""
    guesses = []
    for a, b in zip(curve.points, curve.points[1:]):
        if (a.value - radius) * (b.value - radius) <= 0 and a.value != b.value:
            w = (radius - a.value) / (b.value - a.value)
            guesses.append(((1 - w) * a.state + w * b.state, (1 - w) * a.period + w * b.period))
    return guesses


def simulated_cycles(spec: ModelSpec, tol: float = DEFAULT_TOL) -> list[FoundCycle]:
    """Return the distinct cycles shooting finds from where simulations from starts() settle."""
    found: list[FoundCycle] = []
    for xi0 in starts():
        guess = guess_from_simulation(spec, xi0)
        cycle = guess and shoot(spec, guess, tol)
        if cycle is not None and not _known(cycle, found):
            found.append(FoundCycle(cycle, 'simulation and shooting', tuple(xi0)))
    return found


def settled_cycle(spec: ModelSpec, tol: float = DEFAULT_TOL) -> Cycle | None:
    """
    Return the cycle the study's start settles on, however small its swing (None: rest).

    The simulation is read with no rest threshold (``rest_swing=0``) and an
    oscillation it settles on is shot.
    """
    guess = guess_from_simulation(spec, STUDY_START, rest_swing=0.0)
    return guess and shoot(spec, guess, tol)


def is_micro(spec: ModelSpec, cycle: Cycle, tol: float = DEFAULT_TOL) -> bool:
    """Return whether the swing of x1 over one period of ``cycle`` is below REST_SWING."""
    period = simulate(spec, cycle.state, cycle.period, tol)
    x1 = np.concatenate((period.xi[:, 0], period.extrema_xi[:, 0]))
    return bool(np.ptp(x1) < REST_SWING)


def trace_up(spec: ModelSpec, cycle: Cycle, hi: float, back_to: float,
             tol: float = DEFAULT_TOL):
    """
    Continue the branch of ``cycle`` (a cycle of ``spec``) towards larger pole radius r.

    Past a fold the branch comes back towards smaller r; it ends once it
    is back below ``back_to`` (so that it crossed that radius twice, once on
    each side of the fold), when it leaves [LOW r, hi], or when Newton
    fails. Returns the :class:`~friction_arm.analysis.continuation.Branch`,
    its folds located in ``changes``; ``ends`` is 'folded' when it came back.
    """
    tracer = Tracer(spec, 'r', tol)
    first, half = tracer.first_point(cycle)

    def came_back(point) -> str | None:
        return 'folded' if point.tangent[5] < 0 and point.value < back_to else None
    return tracer.trace(first, half, LOW * spec.value('r'), hi, direction=1.0, stop=came_back)


def folds_on(curves) -> list[float]:
    """Return the radii of the folds located on ``curves``."""
    return [change.at.value for curve in curves for change in curve.changes
            if change.kind == 'fold']


def fold_at_gains(spec: ModelSpec, tol: float = DEFAULT_TOL):
    """
    Return the last fold of the gains' pole family at their alpha: (state, period, r).

    The fold is located in r at alpha = FOLD_ALPHA, where simulation seeds
    reach its branch, and continued in (r, alpha) to the gains' alpha
    (:func:`~.fold_boundary.fold_boundary`), the pole angles kept. None when
    it cannot be located or continued there.
    """
    alpha = spec.value('alpha')
    scale = spec.value('r') * alpha / FOLD_ALPHA
    try:
        boundary = fold_boundary(spec.replace(alpha=FOLD_ALPHA), min(alpha, FOLD_ALPHA),
                                 max(alpha, FOLD_ALPHA), FOLD_RANGE[0] * scale,
                                 FOLD_RANGE[1] * scale, alphas=(alpha,), tol=tol)
        return boundary.fold_cycle(alpha)
    except (ShootingError, SimulationError, ValueError):
        return None


def _branches_from_fold(spec: ModelSpec, fold, tol: float) -> list:
    """Return the two branches that leave the fold ``fold`` = (state, period, r) towards r0."""
    state, period, r_fold = fold
    radius = spec.value('r')
    near = spec.replace(r=r_fold * (1 - 1e-3))
    cycle = shoot(near, (state, period), tol)
    if cycle is None:
        return []
    tracer = Tracer(near, 'r', tol)
    first, half = tracer.first_point(cycle)
    return [trace_up(near, cycle, r_fold * HIGH, radius, tol),
            tracer.trace(first, half, 0.99 * radius, r_fold * HIGH, direction=-1.0)]


def verify(spec: ModelSpec, tol: float = DEFAULT_TOL, progress=None, fold=None) -> Verification:
    """
    Find the limit cycles of the loop ``spec`` by simulation, shooting and continuation.

    ``progress(text)`` is called as each stage starts. ``fold``: the last
    fold of the gains' pole family at their alpha, (state, period, r), when
    it is known already (the design chart continues it over alpha); None:
    located here (:func:`fold_at_gains`). Returns a :class:`Verification`;
    its verdict is ``cycle-free`` only when none of the three methods found
    a cycle at these gains.
    """
    say = progress or (lambda text: None)
    say(f'simulating from {len(starts())} starts')
    found = simulated_cycles(spec, tol)
    say("looking for what the study's start settles on, however small")
    micro = settled_cycle(spec, tol)
    if micro is not None and not is_micro(spec, micro, tol):
        if not _known(micro, found):
            found.append(FoundCycle(micro, 'simulation without a rest threshold and shooting',
                                    STUDY_START))
        micro = None
    radius = spec.value('r')
    curves = []                       # (origin, branch) of every continued curve
    for share in NEARBY:
        nearby = spec.replace(r=share * radius)
        say(f'continuing the cycles of r = {share * radius:.4g} towards r = {radius:.4g}')
        curves += [(f'continuation in r from a cycle at r = {share * radius:.4g}',
                    trace_up(nearby, c.cycle, HIGH * radius, radius, tol))
                   for c in simulated_cycles(nearby, tol)]
    if fold is None:
        say('continuing the last fold of the pole family to these gains')
        fold = fold_at_gains(spec, tol)
    if fold is not None and fold[2] > radius:
        curves += [(f'continuation in r from the fold at r = {fold[2]:.6g}', branch)
                   for branch in _branches_from_fold(spec, fold, tol)]
    lo, hi = LOW * radius, HIGH * radius
    say(f'bifurcation diagram in r over [{lo:.4g}, {hi:.4g}]')
    curves += [(f'bifurcation diagram in r over [{lo:.4g}, {hi:.4g}]', curve)
               for curve in diagram(spec, 'r', lo, hi, tol=tol).curves]
    for origin, curve in curves:
        for guess in _crossings(curve, radius):
            cycle = shoot(spec, guess, tol)
            if cycle is not None and not _known(cycle, found):
                found.append(FoundCycle(cycle, origin, None))
    folds = folds_on(curve for _, curve in curves) + ([fold[2]] if fold is not None else [])
    if found:
        say(f'continuing {len(found)} cycle(s) towards larger r, past their folds')
        above = [trace_up(spec, f.cycle, UP * radius, radius, tol) for f in found]
        for branch in above:
            for guess in _crossings(branch, radius):
                cycle = shoot(spec, guess, tol)
                if cycle is not None and not _known(cycle, found):
                    found.append(FoundCycle(cycle, 'continuation in r past the fold of a '
                                            'cycle found', None))
        folds = folds_on(above) + ([fold[2]] if fold is not None else []) \
            if all(b.ends == 'folded' for b in above) else []
    return Verification(spec, found, len(starts()), steady_state_bound(spec), radius, (lo, hi),
                        tuple(sorted(folds)), () if micro is None else (micro,))
