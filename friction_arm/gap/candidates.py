"""
The candidates for what the model misses, and how each is fitted to the data.

A candidate is an effect of :mod:`friction_arm.model.effects` (or the
re-identification of the arm's own parameters) with the parameters a fit
may move, their physical bounds and a start grid. :func:`fit` fits one
candidate to the fit horizons (a grid search, then bounded least squares
from the best grid point) and scores it on the test horizons, which it has
not seen.

A delay between command and arm is one candidate, ``transport_latency`` [s]:
whole samples (the model's ``torque_delay``) and fractions alike. An effect
of the angle is fitted with its phase (``gravity_angle``, ``cogging_phase``,
``friction_ripple_phase``): the heavy side, the cogging and the ripple sit at
angles of the encoder nobody chose. ``asymmetric_friction`` moves both
friction levels of negative slip (Coulomb and static) apart from the
positive ones; ``coulomb_negative`` and ``static_negative`` move one each.

Two candidates fitted together (:meth:`Candidate.joined`, from their single
fits) are a pair, named "first + second".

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
from scipy.signal import find_peaks, lombscargle

from ..model.effects import canonical_phase, PHASES
from ..model.params import ModelError
from ..sim.hybrid import SimulationError

MAX_LATENCY = 8e-3    # s: 40 samples at 5 kHz
PHASE_BOUND = np.pi   # rad: a fitted phase moves within +-pi, reported in [-pi/2, pi/2)
QUARTERS = (-np.pi / 2, -np.pi / 4, 0.0, np.pi / 4)   # start phases with a signed amplitude
QUADRATURE = (0.0, np.pi / 2)                        # sine and cosine
PERIODS = np.geomspace(0.02, 1.0, 6)   # rad: a periodic effect's grid (the data give more)
WAVENUMBERS = 4000    # 1/rad: of a periodic effect's periodogram, evenly between the bounds
PEAKS = 3             # its highest peaks, each a start
MIN_SLIPPING = 100    # samples of slip the periodogram needs
MAX_SLIPPING = 4000   # samples it takes at most, every k-th (5 kHz samples are redundant)
# the least-squares refinement: a relative change of 1e-5 in the mean square is 5e-6 of the
# score, far below any ratio the verdict reads; a candidate that fits converges within 30
# evaluations, one that does not would use them all (before: 1e-8 and 60, twice the time)
FTOL, EVALUATIONS = 1e-5, 30


@dataclass(frozen=True)
class Candidate:
    """
    One candidate effect.

    name: the effect's name (``reidentify``: the arm's J, D, Fc, Fs, vs);
    parameters: the ModelSpec parameters it moves; lower, upper: their bounds
    (None: relative to the nominal value, ``relative`` times it); grids: the
    start values searched per parameter;
    measured: the one parameter is read off the data, not fitted;
    periodic: (amplitude, period, phase, "torque" or "friction"): the names
    of an effect periodic in the angle, an added torque or a scale of the
    friction, whose period is also read off the data (:func:`_scan`).
    """

    name: str
    parameters: tuple
    lower: tuple
    upper: tuple
    grids: tuple
    relative: bool = False
    measured: bool = False
    periodic: tuple = ()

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

    def canonical(self, theta) -> np.ndarray:
        """Return ``theta`` (k,) with every phase in [-pi/2, pi/2) (the same model)."""
        theta = np.array(theta, float)
        for i, name in enumerate(self.parameters):
            if name in PHASES and PHASES[name] in self.parameters:
                a = self.parameters.index(PHASES[name])
                theta[a], theta[i] = canonical_phase(theta[a], theta[i])
        return theta

    def joined(self, other: 'Candidate', nominal, start, other_start) -> 'Candidate':
        """
        Return the pair of this candidate and ``other``, from their single fits.

        start, other_start (k,): each one's fitted parameters, the pair's start
        (a periodic ``other`` adds the periods the data show, :func:`_scan`);
        its bounds are both candidates' (made absolute around ``nominal``).
        ValueError if the two share a parameter or one is measured.
        """
        if set(self.parameters) & set(other.parameters) or self.measured or other.measured:
            raise ValueError(f'{self.name} and {other.name} do not make a pair')
        (lo1, hi1), (lo2, hi2) = self.bounds(nominal), other.bounds(nominal)
        return Candidate(f'{self.name} + {other.name}', self.parameters + other.parameters,
                         tuple(np.append(lo1, lo2)), tuple(np.append(hi1, hi2)),
                         tuple((float(v),) for v in (*start, *other_start)),
                         periodic=other.periodic)


def library() -> dict[str, Candidate]:
    """Return every candidate of the library by name (module docstring)."""
    return {c.name: c for c in (
        Candidate('reidentify', ('J', 'D', 'Fc', 'Fs', 'vs'), (0.5,) * 5, (2.0,) * 5,
                  ((1.0,),) * 5, relative=True),
        Candidate('torque_offset', ('torque_offset',), (-0.3,), (0.3,),
                  (np.linspace(-0.2, 0.2, 9),)),
        Candidate('gravity', ('gravity', 'gravity_angle'), (-1.0, -PHASE_BOUND),
                  (1.0, PHASE_BOUND), ((-0.4, -0.15, 0.15, 0.4), QUARTERS)),
        Candidate('cogging', ('cogging_amplitude', 'cogging_period', 'cogging_phase'),
                  (-0.3, 0.01, -PHASE_BOUND), (0.3, 2.0, PHASE_BOUND),
                  ((-0.04, 0.04), PERIODS, QUADRATURE),
                  periodic=('cogging_amplitude', 'cogging_period', 'cogging_phase', 'torque')),
        Candidate('coulomb_negative', ('coulomb_negative',), (-0.3, ), (0.08,),
                  (np.linspace(-0.2, 0.06, 9),)),
        Candidate('static_negative', ('static_negative',), (-0.3,), (0.3,),
                  (np.linspace(-0.08, 0.2, 15),)),
        Candidate('asymmetric_friction', ('coulomb_negative', 'static_negative'),
                  (-0.3, -0.3), (0.08, 0.3), ((-0.12, -0.04, 0.04), (-0.06, 0.0, 0.06, 0.12))),
        Candidate('friction_ripple',
                  ('friction_ripple', 'friction_ripple_period', 'friction_ripple_phase'),
                  (-0.9, 0.01, -PHASE_BOUND), (0.9, 2.0, PHASE_BOUND),
                  ((-0.2, 0.2), PERIODS, QUADRATURE),
                  periodic=('friction_ripple', 'friction_ripple_period',
                            'friction_ripple_phase', 'friction')),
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
    or :class:`friction_arm.gap.cycles.CycleProblem`; gap: whether the Fit
    gets the fitted model's metrics (``gap_after``; a pair's only when named).
    """

    candidate: Candidate
    nominal: object
    problem: object
    gap: bool = True


def _residuals(task: Task, theta, size: int) -> np.ndarray:
    try:
        return task.problem.residuals(task.candidate.apply(task.nominal, theta))
    except (ModelError, SimulationError, ValueError):
        return np.full(size, 1.0)      # far worse than any fit (radians or relative)


def _scan(task: Task, lo, hi) -> list[np.ndarray]:
    """
    Return starts (k,) of a periodic candidate at the periods the data show.

    A grid of periods finds a period only if one of its points lies within
    about period^2 / (4 x the angle the data cover) of it; the data show it
    directly instead. The torque the model without the effect misses while
    the arm slips (the problem's ``missing_torque``: J a + D v + f - w), over
    the angle, holds an additive periodic effect as it is (``torque``) and a
    periodic scale of the friction times -f (``friction``). The highest
    PEAKS of its Lomb-Scargle periodogram over the angle
    (scipy.signal.lombscargle, floating mean) give the periods, a
    least-squares sine at each the amplitude and phase. No starts for a
    table of cycles (no samples) or fewer than MIN_SLIPPING slipping samples;
    of more than MAX_SLIPPING, every k-th is taken.
    """
    c = task.candidate
    if not c.periodic:
        return []
    amplitude, period, phase = (c.parameters.index(n) for n in c.periodic[:3])
    off = np.array([g[0] for g in c.grids], float)       # a pair's first: its fitted values
    off[amplitude] = off[phase] = 0.0
    try:
        seen = task.problem.missing_torque(c.apply(task.nominal, off), MAX_SLIPPING)
    except (ModelError, SimulationError, ValueError):
        return []
    if seen is None or seen[0].size < MIN_SLIPPING:
        return []
    x1, missing, f = seen
    signal = missing if c.periodic[3] == 'torque' else -missing / f
    k = np.linspace(2 * np.pi / hi[period], 2 * np.pi / lo[period], WAVENUMBERS)
    power = lombscargle(x1, signal, k, floating_mean=True)
    peaks, _ = find_peaks(power)
    starts = []
    for i in peaks[np.argsort(power[peaks])[::-1][:PEAKS]]:
        basis = np.column_stack([np.sin(k[i] * x1), np.cos(k[i] * x1), np.ones_like(x1)])
        (sine, cosine, _), *_ = np.linalg.lstsq(basis, signal, rcond=None)
        start = off.copy()
        start[amplitude], start[period], start[phase] = (np.hypot(sine, cosine), 2 * np.pi / k[i],
                                                         np.arctan2(cosine, sine))
        starts.append(np.clip(c.canonical(start), lo, hi))
    return starts


def _search(task: Task, size: int) -> tuple[np.ndarray, float]:
    """Return the best parameters (k,) on the fit residuals and their mean square."""
    c = task.candidate
    lo, hi = c.bounds(task.nominal)
    starts = [np.clip(s, lo, hi) for s in c.starts(task.nominal)] + _scan(task, lo, hi)
    costs = [float(np.mean(_residuals(task, s, size) ** 2)) for s in starts]
    best, cost = starts[int(np.argmin(costs))], min(costs)
    scale = np.maximum(np.abs(best), 1e-3 * (hi - lo))
    result = least_squares(lambda th: _residuals(task, th, size), best, bounds=(lo, hi),
                           x_scale=scale, diff_step=1e-4, xtol=1e-6, ftol=FTOL,
                           max_nfev=EVALUATIONS)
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
        best = c.canonical(best)
    parameters = {n: float(v) for n, v in zip(c.parameters, best)}
    try:
        spec = c.apply(task.nominal, best)
        return Fit(c.name, parameters, float(np.sqrt(cost)),
                   task.problem.score(spec, len(c.parameters)),
                   task.problem.gap(spec) if task.gap else None)
    except (ModelError, SimulationError, ValueError) as err:
        return Fit(c.name, parameters, np.inf, np.inf, error=str(err))
