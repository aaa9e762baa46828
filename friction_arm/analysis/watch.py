"""
Watching an encoder for a limit cycle while the loop runs: :class:`Watch`.

A :class:`Watch` keeps the last ``window`` seconds of encoder samples
(thinned to ``rate`` per second of sample time) and, on :meth:`Watch.check`,
says whether they end in a *sustained oscillation*: a part of the window,
reaching to its end, over which :func:`~.response.cycle_from_turning_points`
finds a settled cycle of at least MIN_PERIODS periods whose maxima at the
peak and spacings spread by at most ``tolerance`` (a share of the peak and
of the period). The part is the longest such one (from the earliest maximum
that still gives one), so ``since`` is when the cycle began to hold. Not an
oscillation:

- a transient that dies out: its maxima fall by more than the peak band
  (:func:`~.response.at_peak`) from one swing to the next;
- a cycle that has ended: its last maximum at the peak lies more than
  LAST_PEAK periods before the window's end (so the watch says it is over
  within LAST_PEAK periods);
- an arm at rest inside the equilibrium set: its swing is within
  SETTLE_COUNTS encoder counts (:meth:`Watch.resting`);
- an arm that follows a commanded ramp or step: the watch takes the
  reference (y_d, dy_d/dt) with the samples, measures about the set point
  held (x1 - y_d), starts its window anew where the reference changes and
  watches only while it holds (a ramp, or any moving reference, is not
  watched at all).

:func:`predicted` asks the model whether it has the cycle: the limit cycle
shooting finds for the loop at the set point held from the measured state
(the peak at rest: x = xhat = (y_d + peak, 0)), matched in peak and period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import response
from .bag_analysis import STEP_TOL, VELOCITY_TOL
from ..model.params import ENCODER_RESOLUTION
from ..model.spec import ModelSpec

MIN_PERIODS = 2          # spacings of the maxima at the peak a sustained oscillation has
LAST_PEAK = 1.25         # periods from its last maximum at the peak to the window's end, at most
WINDOW = 30.0            # s of samples kept
RATE = 500.0             # samples kept per second
TOLERANCE = 0.02         # share of the peak / the period the maxima and spacings may spread


@dataclass(frozen=True)
class Oscillation:
    """
    A sustained oscillation on the encoder.

    peak [rad] the highest maximum at the peak, about the set point
    ``setpoint`` [rad] held meanwhile; period [s] the median spacing of those
    maxima; since [s] the first of them (sample time); t [s] the last sample
    looked at; periods: their spacings.
    """

    peak: float
    period: float
    since: float
    t: float
    periods: int
    setpoint: float = 0.0

    @property
    def lasted(self) -> float:
        """Return how long [s] the oscillation has lasted up to the last sample."""
        return self.t - self.since

    def as_dict(self) -> dict:
        return {'peak': self.peak, 'period': self.period, 'since': self.since,
                'lasted': self.lasted, 'periods': self.periods, 'setpoint': self.setpoint}


class Watch:
    """
    The recent encoder samples of a running loop and the oscillation they show.

    window [s] of sample time kept; rate [1/s]: at most one sample is kept
    per 1/rate s; resolution [rad]: the encoder's count (hysteresis of the
    turning points and the "at rest" threshold); tolerance: see the module
    docstring. Samples whose time goes back (a new run) start the window
    anew, and so does a change of the reference; ``setpoint`` [rad] is the
    set point held since (None while the reference moves: nothing is kept).
    """

    def __init__(self, window: float = WINDOW, rate: float = RATE,
                 resolution: float = ENCODER_RESOLUTION, tolerance: float = TOLERANCE):
        for name, value in (('window', window), ('rate', rate), ('resolution', resolution),
                            ('tolerance', tolerance)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'watch {name} must be a positive number, got {value}')
        self.window, self.rate = float(window), float(rate)
        self.resolution, self.tolerance = float(resolution), float(tolerance)
        self.size = int(np.ceil(self.window * self.rate)) + 1
        self.t = np.zeros(0)
        self.x1 = np.zeros(0)
        self.last: Oscillation | None = None
        self.setpoint: float | None = 0.0

    def add(self, t, x1, reference=None) -> bool:
        """
        Add samples: times t [s] (n,) in increasing order, angles x1 [rad] (n,).

        ``reference`` (n, 2): the reference [y_d rad, dy_d/dt rad/s] in force at
        each sample (None: the origin). Return whether the window started anew
        (their time went back, or the reference changed).
        """
        t, x1 = np.asarray(t, dtype=float), np.asarray(x1, dtype=float)
        if t.size == 0:
            return False
        anew = bool(self.t.size and t[0] < self.t[-1])
        if anew:
            self._restart(self.setpoint)
        held = _held(np.zeros((t.size, 2)) if reference is None else np.asarray(reference))
        changed = np.flatnonzero(~_same(held, np.concatenate(([self._key()], held[:-1]))))
        if changed.size:
            first = int(changed[-1])                # the last change: the window starts there
            self._restart(None if np.isnan(held[first]) else float(held[first]))
            t, x1, anew = t[first:], x1[first:], True
        if self.setpoint is None:
            return anew                             # the reference moves: nothing kept
        slot = np.floor(t * self.rate)
        keep = np.concatenate(([True], slot[1:] != slot[:-1]))
        if self.t.size:
            keep &= slot > np.floor(self.t[-1] * self.rate)
        self.t = np.concatenate((self.t, t[keep]))[-self.size:]
        self.x1 = np.concatenate((self.x1, x1[keep]))[-self.size:]
        return anew

    def _key(self) -> float:
        """Return the set point held (NaN while the reference moves)."""
        return np.nan if self.setpoint is None else self.setpoint

    def _restart(self, setpoint: float | None) -> None:
        """Empty the window; ``setpoint`` [rad] is held from now on (None: the reference moves)."""
        self.t, self.x1, self.last, self.setpoint = np.zeros(0), np.zeros(0), None, setpoint

    def measure(self) -> Oscillation | None:
        """
        Return the sustained oscillation the window ends in, or None (module docstring).

        Its peak is about the set point held; None while the reference moves.
        """
        if self.t.size < 2 or self.setpoint is None:
            return None
        tp = response.turning_points_of_samples(self.t, self.x1 - self.setpoint,
                                                self.resolution)
        t_end = float(self.t[-1])
        for start in tp.t[tp.is_max]:
            cycle = response.cycle_from_turning_points(tp, float(start), t_end, self.resolution)
            if cycle is None or cycle['periods'] < MIN_PERIODS:
                continue
            last_peak = cycle['since'] + cycle['periods'] * cycle['period']
            if (cycle['amplitude_spread'] <= self.tolerance * abs(cycle['amplitude'])
                    and cycle['period_spread'] <= self.tolerance * cycle['period']
                    and t_end - last_peak <= LAST_PEAK * cycle['period']):
                return Oscillation(cycle['amplitude'], cycle['period'], cycle['since'], t_end,
                                   cycle['periods'], self.setpoint)
        return None

    def check(self) -> tuple[Oscillation | None, bool]:
        """Measure; return (the oscillation or None, whether it is new since the last check)."""
        now = self.measure()
        new = now is not None and self.last is None
        self.last = now
        return now, new

    def resting(self, duration: float) -> bool:
        """Return whether the last ``duration`` s of samples swing within SETTLE_COUNTS counts."""
        return bool(self.t.size and self.t[-1] - self.t[0] >= duration
                    and response.is_settled(self.t, self.x1, self.t[-1] - duration,
                                            self.resolution))


def _held(reference) -> np.ndarray:
    """Return the set point held (n,) [rad] at each sample of ``reference`` (n, 2), NaN: moving."""
    y_d, v_d = reference[:, 0], reference[:, 1]
    return np.where(np.abs(v_d) <= VELOCITY_TOL, y_d, np.nan)


def _same(a, b) -> np.ndarray:
    """Return where the set points ``a`` and ``b`` (n,) are one (within STEP_TOL, or both NaN)."""
    both = np.isnan(a) & np.isnan(b)
    return both | (np.abs(a - b) <= STEP_TOL)


def matches(peak: float, period: float, osc: Oscillation, tolerance: float) -> bool:
    """Return whether a cycle's peak [rad] and period [s] are within ``tolerance`` of osc's."""
    return (abs(peak - osc.peak) <= tolerance * abs(osc.peak)
            and abs(period - osc.period) <= tolerance * osc.period)


def predicted(spec: ModelSpec, osc: Oscillation, tolerance: float = TOLERANCE,
              tol: float = 1e-9) -> dict:
    """
    Return whether the model ``spec`` has the measured cycle ``osc``, JSON-ready.

    The model's cycle is the one shooting converges to for the loop at the
    set point held (``spec`` with ``osc.setpoint``) from a simulation started
    at the measured peak (x = xhat = (peak, 0) about the set point), else
    from shooting's own starts; its amplitude is about the set point. Keys:
    ``predicted`` (its peak and period within ``tolerance`` of the measured
    ones), ``model_cycle`` (amplitude, setpoint, period, stable, ... of the
    model's cycle; None when the model has none from those
    starts) and ``reason`` (why there is none).
    """
    from .shooting import find_cycle, guess_from_simulation, ShootingError

    spec = spec.replace(setpoint=osc.setpoint)
    start = (osc.peak, 0.0, osc.peak, 0.0)              # about the set point
    try:
        guess = guess_from_simulation(spec, start)
        cycle = find_cycle(spec, guess, tol=tol)
    except ShootingError as err:
        return {'predicted': False, 'model_cycle': None, 'reason': str(err)}
    out = cycle.as_dict()
    return {'predicted': bool(cycle.stable and matches(cycle.amplitude, cycle.period, osc,
                                                       tolerance)),
            'model_cycle': {k: out[k] for k in ('amplitude', 'setpoint', 'period', 'stable',
                                                'symmetric', 'stick_phases')},
            'reason': None}
