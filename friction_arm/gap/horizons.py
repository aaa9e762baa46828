"""
Short horizons over the runs: the replay problem, and the floor a perfect model reaches.

Each run is cut into horizons of ``HORIZON`` seconds. A horizon starts from
the state the data give at its first sample (angle and velocity from a
Savitzky-Golay fit over :func:`window` samples) and predicts the angle of the
next samples by replaying the recorded commands through the model
(:func:`friction_arm.sim.replay.replay`). Horizons alternate between a fit
set and a test set, so that a candidate is scored on data it was not fitted
to. The horizons are short enough that no phase drift builds up (the
prediction is open loop, under the commands the controller actually sent),
and long enough for a torque error to show: a torque error dT moves the
angle by dT tau^2 / (2 J) after tau seconds (0.05 s: 1e-3 rad for 0.02 N m).

The start state carries the encoder's noise too. Its error shows in the
prediction as an offset plus a drift growing linearly in time, which
:func:`residuals` takes out of every horizon (a least-squares line); what a
missing torque causes grows at least quadratically and stays.

A model's error (:func:`rms`) counts what is left beyond its own encoder: a
sample of an encoder with quantum q says the angle lies within q/2 of it,
so a prediction within that half step of the sample is no error
(:func:`beyond_resolution`). A perfect model with the data's encoder then
leaves only the white noise beyond the half step (none without noise) and
its start states' errors, and a model with a finer encoder than the data's
is charged for the coarser steps. :meth:`Horizons.floor` is the encoder's
RMS error (white noise and quantisation); a fit is judged against a few
times it (metrics.NOISE_FACTOR), a margin that also covers the start states'
errors, which the floor does not count.

A model with LuGre friction has a state more, the bristles' deflection; a
horizon starts it where the data's own motion (the Savitzky-Golay velocity
up to the start) has driven it (:func:`bristle_deflection`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from ..analysis.response import sample_noise, smallest_step
from ..model import lugre
from ..model.params import ENCODER_RESOLUTION
from ..sim.replay import replay

HORIZON = 0.1         # s predicted from each start
WINDOW = 41           # samples of the Savitzky-Golay start-state fit (rig's encoder; see window)
POLYORDER = 3
MAX_PER_SET = 80      # horizons per set (fit or test), spread evenly over the runs
SLOW_COUNTS = 0.25    # counts a sample: slower, an encoder's staircase leaves most second
#                       differences 0 (faster, a ramp's staircase reads as white noise)
SPEED_SPAN = 10       # samples either side of the central difference that gives the speed
MIN_SLOW = 200        # slow samples the noise is read from; with fewer, all samples


@dataclass(frozen=True)
class Horizons:
    """
    A set of horizons over a list of runs.

    run, starts, lengths (h,): the run, first sample and number of predicted
    samples of each; states (h, 2): the start state [rad, rad/s];
    measured, tau (m,): the measured angle [rad] of every predicted sample,
    horizon after horizon, and its time since the horizon's start [s];
    white, resolution: the white noise and the quantum [rad] of the encoder
    the samples show (:func:`encoder`; the median over the runs).
    """

    run: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    states: np.ndarray
    measured: np.ndarray
    tau: np.ndarray
    white: float
    resolution: float

    @property
    def size(self) -> int:
        return int(self.starts.size)

    def floor(self, resolution: float) -> float:
        """Return the error [rad] of an encoder of quantum ``resolution`` and the data's noise."""
        return float(np.sqrt(self.white ** 2 + resolution ** 2 / 12.0))

    def sample_index(self) -> list[np.ndarray]:
        """Return per horizon the sample indices (in its run) of its predicted samples."""
        return [s + 1 + np.arange(n) for s, n in zip(self.starts, self.lengths)]


def encoder(y) -> tuple[float, float]:
    """
    Return (resolution, noise) [rad] of the encoder seen in samples ``y``.

    The resolution is the smallest step between sample values (0 if none);
    the noise the standard deviation of its white part
    (:func:`~friction_arm.analysis.response.sample_noise`) over the slow
    samples (:func:`slow_samples`).
    """
    q = smallest_step(y)
    return q, sample_noise(slow_samples(y, q))


def slow_samples(y, q: float) -> np.ndarray:
    """
    Return the samples of ``y`` (n,) where the angle moves less than SLOW_COUNTS counts a sample.

    The stretches joined, in order (a join is one outlier among the second
    differences, which the noise's robust spread ignores); ``y`` itself when
    fewer than MIN_SLOW are slow or the quantum ``q`` [rad] is 0. At the rig's
    5 kHz a ramp of 0.5 rad/s climbs 2.6 counts a sample, and its staircase,
    noise-free, read as 2.3e-5 rad of white noise.
    """
    y = np.asarray(y, dtype=float)
    if q <= 0 or y.size <= 2 * SPEED_SPAN:
        return y
    speed = np.abs(y[2 * SPEED_SPAN:] - y[:-2 * SPEED_SPAN]) / (2 * SPEED_SPAN)
    slow = np.zeros(y.size, dtype=bool)
    slow[SPEED_SPAN:-SPEED_SPAN] = speed < SLOW_COUNTS * q
    return y[slow] if slow.sum() >= MIN_SLOW else y


def window(y) -> int:
    """
    Return the samples (odd) of the Savitzky-Golay fit that gives start states in ``y`` (n,).

    WINDOW at the rig's encoder or a finer one; for a coarser quantum q, WINDOW
    times sqrt(q / ENCODER_RESOLUTION). A coarse encoder's samples are a
    staircase, and over WINDOW samples a slow arm climbs only a step or two of
    it: at q = 5e-4 rad a start velocity of 0.036 rad/s came out as 0.145, and
    the start-state error, not the model, then decided the horizon.
    """
    grow = np.sqrt(max(1.0, smallest_step(np.asarray(y, dtype=float)) / ENCODER_RESOLUTION))
    n = int(round(WINDOW * grow)) // 2 * 2 + 1
    return min(n, y.size - (1 - y.size % 2))


def smoothed(y, dt: float, order: int) -> list[np.ndarray]:
    """
    Return the Savitzky-Golay fit of samples ``y`` (n,) dt [s] apart and its derivatives.

    [angle, velocity, ...] up to derivative ``order``, each (n,) [rad, rad/s, rad/s^2],
    over :func:`window` samples.
    """
    n = window(y)
    return [savgol_filter(y, n, POLYORDER, deriv=d, delta=dt) for d in range(order + 1)]


def start_states(y, dt: float) -> np.ndarray:
    """Return (n, 2): angle [rad] and velocity [rad/s] at samples ``y`` (n,) dt [s] apart."""
    return np.column_stack(smoothed(y, dt, 1))


def split(runs, horizon: float = HORIZON) -> tuple[Horizons, Horizons]:
    """
    Return the (fit, test) horizons of ``runs``: consecutive horizons alternate.

    Horizons lie half a Savitzky-Golay window apart, so that the fit of a
    start state never reaches into the samples of the horizon before it.

    Each set holds at most MAX_PER_SET horizons, taken evenly.
    """
    per_run = []
    for i, run in enumerate(runs):
        length = max(1, int(round(horizon / run.dt)))
        half = window(run.y) // 2
        # a gap of half a window between horizons: no start state is fitted to samples
        # another horizon predicts
        starts = np.arange(half, run.y.size - length, length + half)
        per_run.append((i, starts, length))
    sets = []
    for parity in (0, 1):
        chosen = [(i, s[parity::2], n) for i, s, n in per_run]
        total = sum(s.size for _, s, _ in chosen)
        keep = max(1, int(np.ceil(total / MAX_PER_SET)))
        sets.append(_horizons(runs, [(i, s[::keep], n) for i, s, n in chosen]))
    if sets[0].size == 0 or sets[1].size == 0:
        raise ValueError(f'the runs are too short for horizons of {horizon:g} s')
    return sets[0], sets[1]


def _horizons(runs, chosen) -> Horizons:
    run_of, starts, lengths, states, measured, tau = [], [], [], [], [], []
    quanta, noise = [], []
    for i, s, n in chosen:
        run = runs[i]
        x = start_states(run.y, run.dt)
        q, white = encoder(run.y)
        quanta.append(q)
        noise.append(white)
        for k in s:
            run_of.append(i)
            starts.append(k)
            lengths.append(n)
            states.append(x[k])
            measured.append(run.y[k + 1:k + 1 + n])
            tau.append(run.dt * np.arange(1, n + 1))
    if not starts:
        return Horizons(*(np.empty(0),) * 6, white=0.0, resolution=0.0)
    tau = np.concatenate(tau)
    return Horizons(run=np.array(run_of), starts=np.array(starts), lengths=np.array(lengths),
                    states=np.array(states), measured=np.concatenate(measured), tau=tau,
                    white=float(np.median(noise)), resolution=float(np.median(quanta)))


def bristle_deflection(spec, run) -> np.ndarray:
    """
    Return (n,): the bristles' deflection [rad] of LuGre arm ``spec`` at every sample of ``run``.

    As the data's motion (the velocity of :func:`start_states`) drives it
    (model.lugre.deflection_along).
    """
    x = start_states(run.y, run.dt)
    z = np.empty(run.y.size)
    lugre.deflection_along(x[:, 0], x[:, 1], run.dt, spec.kernel_parameters, z)
    return z


def predict(spec, runs, horizons: Horizons) -> np.ndarray:
    """Return the angles [rad] model ``spec`` predicts for every sample of ``horizons``, (m,)."""
    out = []
    for i in np.unique(horizons.run):
        mine = horizons.run == i
        run, starts, states = runs[i], horizons.starts[mine], horizons.states[mine]
        if spec.effects.bristle_stiffness > 0:
            states = np.column_stack([states, bristle_deflection(spec, run)[starts]])
        out.append((np.flatnonzero(mine), replay(spec, run.commands, run.dt, starts, states,
                                                 horizons.lengths[mine])))
    # back to the horizons' order
    pieces = [None] * horizons.size
    for index, values in out:
        cuts = np.cumsum(horizons.lengths[index])[:-1]
        for j, piece in zip(index, np.split(values, cuts)):
            pieces[j] = piece
    return np.concatenate(pieces)


def residuals(spec, runs, horizons: Horizons) -> np.ndarray:
    """
    Return prediction minus measurement [rad] on every sample of ``horizons``, (m,).

    Per horizon, the part an error of the start state explains (an offset
    plus a drift linear in time, fitted by least squares) is taken out.
    """
    raw = predict(spec, runs, horizons) - horizons.measured
    out = np.empty_like(raw)
    cuts = np.concatenate([[0], np.cumsum(horizons.lengths)])
    for a, b in zip(cuts[:-1], cuts[1:]):
        basis = np.column_stack([np.ones(b - a), horizons.tau[a:b]])
        coef = np.linalg.lstsq(basis, raw[a:b], rcond=None)[0]
        out[a:b] = raw[a:b] - basis @ coef
    return out


def beyond_resolution(r, resolution: float) -> np.ndarray:
    """Return errors ``r`` [rad] less half an encoder step ``resolution`` [rad] (0 within it)."""
    return np.sign(r) * np.maximum(np.abs(r) - 0.5 * resolution, 0.0)


def rms(spec, runs, horizons: Horizons) -> float:
    """
    Return the RMS short-horizon error [rad] of model ``spec`` on ``horizons``.

    Counted beyond half a step of the model's encoder (its effect
    ``encoder_resolution``; module docstring).
    """
    r = beyond_resolution(residuals(spec, runs, horizons), spec.effects.encoder_resolution)
    return float(np.sqrt(np.mean(r ** 2)))
