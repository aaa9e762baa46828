"""
The candidates for what the model misses, and how each is fitted to the data.

A candidate is an effect of :mod:`friction_arm.model.effects` (or the
re-identification of the arm's own parameters) with the parameters a fit
may move, their physical bounds and a start grid. :func:`fit` fits one
candidate to the fit horizons (a grid search, then bounded least squares
from the best grid point) and scores it on the test horizons, which it has
not seen.

A delay between command and arm is one candidate, ``transport_latency`` [s]:
whole samples (the model's ``torque_delay``) and fractions alike.

The encoder's quantum is not fitted but read off the samples (their
smallest step, the problem's ``measured``): the data show it directly. A fit
could not find it: the fit residuals do not depend on it (the replay is not
quantised), and the score, counted beyond half a step, only falls as the
step grows.
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools

import numpy as np
from scipy.optimize import least_squares

from ..model.params import ModelError
from ..sim.hybrid import SimulationError

MAX_LATENCY = 8e-3    # s: 40 samples at 5 kHz


@dataclass(frozen=True)
class Candidate:
    """
    One candidate effect.

    name: the effect's name (``reidentify``: the arm's J, D, Fc, Fs, vs);
    parameters: the ModelSpec parameters it moves; lower, upper: their bounds
    (None: relative to the nominal value, ``relative`` times it); grids: the
    start values searched per parameter;
    measured: the one parameter is read off the data, not fitted.
    """

    name: str
    parameters: tuple
    lower: tuple
    upper: tuple
    grids: tuple
    relative: bool = False
    measured: bool = False

    def bounds(self, nominal) -> tuple[np.ndarray, np.ndarray]:
        """Return (lower, upper) of the parameters, (k,) each, around ModelSpec ``nominal``."""
        lo, hi = np.array(self.lower, float), np.array(self.upper, float)
        if self.relative:
            base = np.array([nominal.value(n) for n in self.parameters])
            lo, hi = lo * base, hi * base
        return lo, hi

    def starts(self, nominal) -> list[np.ndarray]:
        """Return the grid of start points, each (k,)."""
        if self.relative:
            base = np.array([nominal.value(n) for n in self.parameters])
            return [base * np.array(g) for g in itertools.product(*self.grids)]
        return [np.array(g, float) for g in itertools.product(*self.grids)]

    def apply(self, nominal, theta):
        """Return ModelSpec ``nominal`` with the parameters set to ``theta`` (k,)."""
        return nominal.replace(**dict(zip(self.parameters, map(float, theta))))


def library() -> dict[str, Candidate]:
    """Return every candidate of the library by name (module docstring)."""
    return {c.name: c for c in (
        Candidate('reidentify', ('J', 'D', 'Fc', 'Fs', 'vs'), (0.5,) * 5, (2.0,) * 5,
                  ((1.0,),) * 5, relative=True),
        Candidate('torque_offset', ('torque_offset',), (-0.3,), (0.3,),
                  (np.linspace(-0.2, 0.2, 9),)),
        Candidate('gravity', ('gravity',), (-1.0,), (1.0,), (np.linspace(-0.6, 0.6, 9),)),
        Candidate('cogging', ('cogging_amplitude', 'cogging_period'), (0.0, 0.01), (0.3, 2.0),
                  ((0.02, 0.06), np.geomspace(0.02, 1.0, 18))),
        Candidate('coulomb_negative', ('coulomb_negative',), (-0.3, ), (0.08,),
                  (np.linspace(-0.2, 0.06, 9),)),
        Candidate('static_negative', ('static_negative',), (-0.3,), (0.3,),
                  (np.linspace(-0.08, 0.2, 15),)),
        Candidate('friction_ripple', ('friction_ripple', 'friction_ripple_period'),
                  (-0.9, 0.01), (0.9, 2.0), ((-0.2, 0.2), np.geomspace(0.02, 1.0, 18))),
        Candidate('frictional_memory', ('bristle_stiffness',), (50.0,), (1e5,),
                  (np.geomspace(100.0, 3e4, 8),)),
        Candidate('stribeck_exponent', ('stribeck_exponent',), (0.5,), (6.0,),
                  ((0.75, 1.0, 1.5, 2.5, 3.5, 5.0),)),
        Candidate('transport_latency', ('transport_latency',), (0.0,), (MAX_LATENCY,),
                  (np.append(0.0, np.geomspace(1e-4, MAX_LATENCY, 16)),)),
        Candidate('torque_saturation', ('torque_saturation',), (0.01,), (20.0,),
                  (np.geomspace(0.05, 5.0, 12),)),
        Candidate('encoder_quantisation', ('encoder_resolution',), (0.0,), (0.1,), ((),),
                  measured=True),
    )}


@dataclass(frozen=True)
class Fit:
    """
    A candidate fitted: name, parameters {name: value}, fit RMS and score.

    The score is the problem's fair score (for bags the RMS short-horizon
    error on horizons the fit has not seen); gap_after: the metrics of the
    fitted model. ``error`` says why a fit failed (score inf then).
    """

    name: str
    parameters: dict
    fit_rms: float
    score: float
    gap_after: dict | None = None
    error: str | None = None

    def as_dict(self) -> dict:
        """Return the JSON form (a score that could not be had, inf, is null)."""
        return {'name': self.name, 'score': _finite(self.score), 'parameters': self.parameters,
                'gap_after': self.gap_after, 'fit_error': _finite(self.fit_rms),
                'error': self.error}


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


@dataclass(frozen=True)
class Task:
    """
    Everything one fit needs (picklable: it travels to a worker).

    problem: what the fit is measured on, with ``residuals(spec)`` (the
    vector the fit minimises, (m,)), ``score(spec, k)`` (a candidate with k
    fitted parameters scored fairly: on held-out data, or paying for them)
    and ``gap(spec)`` (the metrics); :class:`friction_arm.gap.metrics.HorizonProblem`
    or :class:`friction_arm.gap.cycles.CycleProblem`.
    """

    candidate: Candidate
    nominal: object
    problem: object


def _residuals(task: Task, theta, size: int) -> np.ndarray:
    try:
        return task.problem.residuals(task.candidate.apply(task.nominal, theta))
    except (ModelError, SimulationError, ValueError):
        return np.full(size, 1.0)      # far worse than any fit (radians or relative)


def _search(task: Task, size: int) -> tuple[np.ndarray, float]:
    """Return the best parameters (k,) on the fit residuals and their mean square."""
    c = task.candidate
    lo, hi = c.bounds(task.nominal)
    starts = [np.clip(s, lo, hi) for s in c.starts(task.nominal)]
    costs = [float(np.mean(_residuals(task, s, size) ** 2)) for s in starts]
    best, cost = starts[int(np.argmin(costs))], min(costs)
    scale = np.maximum(np.abs(best), 1e-3 * (hi - lo))
    result = least_squares(lambda th: _residuals(task, th, size), best, bounds=(lo, hi),
                           x_scale=scale, diff_step=1e-4, xtol=1e-6, ftol=1e-8, max_nfev=60)
    refined = float(np.mean(_residuals(task, result.x, size) ** 2))
    if refined <= cost:
        best, cost = result.x, refined
    return best, cost


def fit(task: Task) -> Fit:
    """Fit ``task.candidate`` to ``task.problem`` and score it (see Task)."""
    c = task.candidate
    try:
        size = task.problem.residuals(task.nominal).size
    except (ModelError, SimulationError, ValueError) as err:
        return Fit(c.name, {}, np.inf, np.inf, error=str(err))
    if c.measured:
        value = task.problem.measured(c.parameters[0])
        if value is None:
            return Fit(c.name, {}, np.inf, np.inf, error=f'the data do not show {c.parameters[0]}')
        best = np.clip([value], *c.bounds(task.nominal))
        cost = float(np.mean(_residuals(task, best, size) ** 2))
    else:
        best, cost = _search(task, size)
    parameters = {n: float(v) for n, v in zip(c.parameters, best)}
    try:
        spec = c.apply(task.nominal, best)
        return Fit(c.name, parameters, float(np.sqrt(cost)),
                   task.problem.score(spec, len(c.parameters)), task.problem.gap(spec))
    except (ModelError, SimulationError, ValueError) as err:
        return Fit(c.name, parameters, np.inf, np.inf, error=str(err))
