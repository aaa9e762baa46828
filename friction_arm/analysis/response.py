"""
Measuring a response: the settled limit cycle, or the steady-state error.

Every measurement accepts either a simulated
:class:`~friction_arm.sim.hybrid.Trajectory` or plain arrays:

- ``(t, x1)``: time [s] and angle [rad] samples, e.g. encoder positions
  recorded at 5 kHz (quantised, no velocity). Turning points of x1 are found
  with a hysteresis of ``tol`` (one encoder count by default), so that
  quantisation steps and noise smaller than ``tol`` do not count as turns; a
  turning point on a plateau (a stick phase) is placed at its middle.
- ``(t, x1, x2)``: with velocity samples, turning points are the sign
  changes of x2, interpolated linearly.
- a Trajectory: its exact turning points, the zero crossings of x2 that the
  integrator located to its tolerance.

Only the settled tail is measured: the last ``tail`` fraction of the record,
or the record from a given ``start`` time on. A cycle's peak and a
steady-state error are measured about the set point held meanwhile
(``setpoint`` [rad], 0 by default); the results say which (``setpoint``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.params import ENCODER_RESOLUTION

SETTLE_COUNTS = 3               # "constant" means within this many tol
DEFAULT_TAIL = 0.5              # fraction of the record taken as settled
DEFAULT_REL_TOL = 1e-3          # maxima this close to the peak (share of the swing): "at the peak"
JITTER_COUNTS = 4               # or within this many standard deviations of the maxima's jitter
MAX_JITTER = 0.05               # share of the swing: maxima that jitter more are no settled cycle
MAX_LAG = 4                     # a cycle may have up to this many maxima per period
NOISE_COUNTS = 8                # sampled x1: turns within this many noise deviations are noise
REACH = 2.5                     # periods from the ends the maxima at the peak reach (one swing
#                                 may miss the peak, thrown out by a stall)


@dataclass(frozen=True)
class TurningPoints:
    """Turning points of x1, in time order: times [s], values [rad], True for maxima."""

    t: np.ndarray
    x1: np.ndarray
    is_max: np.ndarray


def _samples(data):
    """Return (t, x1, x2 or None) arrays from a Trajectory or a (t, x1[, x2]) sequence."""
    if hasattr(data, 'xi'):
        return np.asarray(data.t), np.asarray(data.xi[:, 0]), np.asarray(data.xi[:, 1])
    if len(data) not in (2, 3):
        raise ValueError(f'expected (t, x1) or (t, x1, x2), got {len(data)} arrays')
    arrays = [np.asarray(a, dtype=float) for a in data]
    if any(a.shape != arrays[0].shape or a.ndim != 1 for a in arrays):
        raise ValueError('t, x1 (and x2) must be 1-d arrays of one length')
    if arrays[0].size < 2 or np.any(np.diff(arrays[0]) < 0):
        raise ValueError('t must hold at least two samples in increasing order')
    return arrays[0], arrays[1], (arrays[2] if len(arrays) == 3 else None)


def smallest_step(x1) -> float:
    """Return the smallest step [rad] between the values samples ``x1`` take (0 if none)."""
    steps = np.abs(np.diff(np.unique(np.round(np.asarray(x1, dtype=float), 12))))
    steps = steps[steps > 1e-12]
    return float(steps.min()) if steps.size else 0.0


def turning_points_of_samples(t, x1, tol: float = ENCODER_RESOLUTION) -> TurningPoints:
    """
    Find the turning points of sampled x1 with hysteresis ``tol`` [rad].

    A maximum is confirmed once x1 has fallen more than tol below it (and a
    minimum once x1 has risen more than tol above it); a run of equal
    extreme samples counts as one turning point at the run's middle.
    """
    first = np.flatnonzero(np.concatenate(([True], np.diff(x1) != 0)))   # runs of equal samples
    last = np.concatenate((first[1:] - 1, [x1.size - 1]))
    values = x1[first]
    times, found, kinds = [], [], []
    direction = 0       # +1 rising (tracking a maximum), -1 falling, 0 not yet known
    best = 0            # the run holding the running extreme (the start while direction is 0)
    for i in range(1, values.size):
        step = values[i] - values[best]
        if direction == 0:
            if abs(step) > tol:
                direction, best = (1 if step > 0 else -1), i
        elif step * direction > 0:
            best = i
        elif -step * direction > tol:
            times.append(0.5 * (t[first[best]] + t[last[best]]))
            found.append(values[best])
            kinds.append(direction > 0)
            direction, best = -direction, i
    return TurningPoints(np.array(times), np.array(found), np.array(kinds, dtype=bool))


def turning_points_of_velocity(t, x1, x2) -> TurningPoints:
    """Find the turning points where sampled x2 changes sign, x1 and t interpolated linearly."""
    i = np.flatnonzero((x2[:-1] > 0) != (x2[1:] > 0))
    w = x2[i] / (x2[i] - x2[i + 1])                           # fraction of the sample interval
    return TurningPoints(t[i] + w * (t[i + 1] - t[i]), x1[i] + w * (x1[i + 1] - x1[i]),
                         x2[i] > 0)


def turning_points_of_trajectory(traj) -> TurningPoints:
    """Return the exact turning points of a Trajectory: maxima where x2 crosses zero downwards."""
    before = np.clip(np.searchsorted(traj.t, traj.extrema_t, side='left') - 1, 0, None)
    return TurningPoints(np.asarray(traj.extrema_t), np.asarray(traj.extrema_xi[:, 0]),
                         traj.xi[before, 1] > 0)


def sample_noise(x1) -> float:
    """
    Return the standard deviation [rad] of the white noise in samples ``x1`` (n,).

    From the second differences, which the motion leaves nearly untouched
    at the sample rate: their robust spread over sqrt 6. 0 for quantised
    samples without noise (their second differences are mostly 0).
    """
    x1 = np.asarray(x1, dtype=float)
    return robust_spread(x1[2:] - 2.0 * x1[1:-1] + x1[:-2]) / np.sqrt(6.0)


def _turning_points(data, samples, tol: float) -> TurningPoints:
    if hasattr(data, 'extrema_t'):
        return turning_points_of_trajectory(data)
    t, x1, x2 = samples
    if x2 is not None:
        return turning_points_of_velocity(t, x1, x2)
    return turning_points_of_samples(t, x1, tol)


def _resolution(data, samples, tol: float) -> float:
    """Return the resolution of x1 [rad]: ``tol``, or NOISE_COUNTS times the samples' noise."""
    if hasattr(data, 'extrema_t') or samples[2] is not None:
        return tol
    return max(tol, NOISE_COUNTS * sample_noise(samples[1]))


def turning_points(data, tol: float = ENCODER_RESOLUTION) -> TurningPoints:
    """Find the turning points of x1 by the best method the data allow (module docstring)."""
    return _turning_points(data, _samples(data), tol)


def tail_start(t, tail: float = DEFAULT_TAIL) -> float:
    """Return the start [s] of the last ``tail`` fraction of the record."""
    if not 0 < tail <= 1:
        raise ValueError(f'tail must be a fraction in (0, 1], got {tail}')
    return float(t[-1] - tail * (t[-1] - t[0]))


def peak_jitter(*extrema) -> float:
    """
    Return the standard deviation [rad] of the extrema of a settled cycle about their pattern.

    ``extrema``: sequences of turning values in time order (the maxima, the
    minima), each (m,). A cycle with k maxima per period repeats them at lag
    k, so the second differences at that lag, e[i] = m[i + 2k] - 2 m[i + k]
    + m[i], are the jitter alone (sqrt 6 times one extremum's), and a steady
    drift of the levels (a decay, a growth) leaves them about 0. The jitter
    is the smallest robust spread of the second differences of all sequences
    pooled (1.4826 times their median absolute value, over sqrt 6) over the
    lags 1 ... MAX_LAG that give at least three; 0 when none does. Noise-free
    data give about 0; a realtime loop's varying latency and the encoder's
    noise give their spread.
    """
    seqs = [np.asarray(e, dtype=float) for e in extrema]
    spreads = []
    for k in range(1, MAX_LAG + 1):
        e = [m[2 * k:] - 2.0 * m[k:-k] + m[:-2 * k] for m in seqs if m.size > 2 * k]
        e = np.concatenate(e) if e else np.zeros(0)
        if e.size >= 3:
            spreads.append(1.4826 * float(np.median(np.abs(e))) / np.sqrt(6.0))
    return min(spreads) if spreads else 0.0


def at_peak(maxima, band: float) -> np.ndarray | None:
    """
    Return which of a cycle's maxima (m,) are at its peak, a mask (m,), or None.

    Each maximum counts the maxima within ``band`` [rad] of it (itself
    too). The peak's level is found from the highest maximum whose count is
    within one of the largest, and at least two: a maximum above the others
    by more than the band (a transient, or one swing thrown out by a stall)
    is not the peak, nor is a lower level of a cycle with several maxima per
    period. The maxima at the peak are those within the band of the median
    of that maximum's company; None if fewer than two are.
    """
    m = np.asarray(maxima, dtype=float)
    counts = (np.abs(m[:, None] - m[None, :]) <= band).sum(axis=1)
    often = counts >= max(2, counts.max() - 1)
    if not often.any():
        return None
    top = m[often].max()
    near = np.abs(m - np.median(m[np.abs(m - top) <= band])) <= band
    return near if near.sum() >= 2 else None


def robust_spread(values) -> float:
    """Return 1.4826 times the median absolute deviation of ``values``: a robust std."""
    v = np.asarray(values, dtype=float)
    return 1.4826 * float(np.median(np.abs(v - np.median(v))))


def cycle_from_turning_points(tp: TurningPoints, t_start: float, t_end: float,
                              tol: float = ENCODER_RESOLUTION,
                              rel_tol: float = DEFAULT_REL_TOL):
    """
    Return the settled oscillation in [t_start, t_end] as a dict, or None.

    The maxima "at the peak" (:func:`at_peak`) are found with the band
    max(rel_tol * swing, 2 tol, JITTER_COUNTS * jitter), the jitter taken
    from the data (:func:`peak_jitter`): a noise-free cycle is held to the
    first two, a jittery one (a realtime loop) to its own spread.
    ``amplitude`` [rad] is the highest of them and ``period`` [s] the median spacing of
    the maxima at it (so a cycle with several maxima per period still gives
    its true period); ``amplitude_spread`` [rad] and ``period_spread`` [s] are
    the robust standard deviations (1.4826 times the median absolute
    deviation) of those maxima and spacings, ``periods`` the number of
    spacings, ``since`` [s] the time of the first of those maxima. It is no
    cycle when the swing is within SETTLE_COUNTS tol (converged), when the
    jitter exceeds MAX_JITTER of the swing, when no two maxima are at the
    peak, or when those maxima do not span the window to within REACH
    periods at both ends (a decaying or growing oscillation).
    """
    inside = tp.t >= t_start
    maxima_t, maxima = tp.t[inside & tp.is_max], tp.x1[inside & tp.is_max]
    minima = tp.x1[inside & ~tp.is_max]
    if maxima.size < 2 or minima.size < 1:
        return None
    swing = float(maxima.max()) - float(minima.min())
    if swing <= SETTLE_COUNTS * tol:
        return None
    jitter = peak_jitter(maxima, minima)
    if jitter > MAX_JITTER * swing:
        return None
    band = max(rel_tol * swing, 2.0 * tol, JITTER_COUNTS * jitter)
    near = at_peak(maxima, band)
    if near is None:
        return None
    times = maxima_t[near]
    spacing = np.diff(times)
    reach = REACH * float(np.median(spacing))
    if times[0] - t_start > reach or t_end - times[-1] > reach:
        return None
    return {'amplitude': float(maxima[near].max()), 'period': float(np.median(spacing)),
            'amplitude_spread': robust_spread(maxima[near]),
            'period_spread': robust_spread(spacing), 'periods': int(spacing.size),
            'since': float(times[0])}


def _measured_start(t, tail: float, start: float | None) -> float:
    """Return ``start`` [s] if given (within the record), else tail_start(t, tail)."""
    if start is None:
        return tail_start(t, tail)
    if not t[0] <= start <= t[-1]:
        raise ValueError(f'start {start:g} s lies outside the record [{t[0]:g}, {t[-1]:g}] s')
    return float(start)


def limit_cycle(data, *, tail: float = DEFAULT_TAIL, tol: float = ENCODER_RESOLUTION,
                rel_tol: float = DEFAULT_REL_TOL, start: float | None = None,
                setpoint: float = 0.0):
    """
    Return the settled limit cycle (:func:`cycle_from_turning_points`) or None.

    Its ``amplitude`` is the peak about ``setpoint`` [rad], which the result
    holds too.

    ``data`` is a Trajectory or (t, x1[, x2]) arrays; ``tail`` the fraction
    of the record measured, or ``start`` [s] the time the measured part
    begins; ``tol`` [rad] the resolution of x1 (hysteresis for sampled
    turning points and the "constant" threshold), for samples of x1 alone at
    least NOISE_COUNTS times their white noise (:func:`sample_noise`).
    """
    samples = _samples(data)
    t = samples[0]
    tol = _resolution(data, samples, tol)
    cycle = cycle_from_turning_points(_turning_points(data, samples, tol),
                                      _measured_start(t, tail, start), float(t[-1]), tol, rel_tol)
    if cycle is not None:
        cycle.update(amplitude=cycle['amplitude'] - setpoint, setpoint=setpoint)
    return cycle


def is_settled(t, x1, t_start: float, tol: float = ENCODER_RESOLUTION) -> bool:
    """Return whether x1 stays within SETTLE_COUNTS tol [rad] from t_start [s] on."""
    tail = x1[t >= t_start]
    return bool(tail.size > 0 and np.ptp(tail) <= SETTLE_COUNTS * tol)


def steady_state_error(data, *, tail: float = DEFAULT_TAIL,
                       tol: float = ENCODER_RESOLUTION, start: float | None = None,
                       setpoint: float = 0.0):
    """
    Return |x1 - setpoint| [rad] at the end of the record if x1 has settled over the tail.

    None if it has not. The tail is the last ``tail`` fraction of the record,
    or from ``start`` [s] on.
    """
    t, x1, _ = _samples(data)
    if not is_settled(t, x1, _measured_start(t, tail, start), tol):
        return None
    return float(abs(x1[-1] - setpoint))
