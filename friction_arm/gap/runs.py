"""
Recorded runs of the loop, as the gap workflow reads them: one per bag segment.

A run is what one controller configuration saw: the encoder samples, the
torque the controller commanded as it acted over each sample period, the
reference each command regulated to (set points held, steps, ramps), the
controller's settings and where the loop started. The commanded torque, not
the recorded effort, drives the model: what the actuator makes of a command
(an offset, a delay, a limit) is part of what may be missing.

A command acts from when it arrived (:func:`friction_arm.bags.timing.acting_torque`):
in lockstep that is its sample's time, so each sample's period is under the
command that answered it; in realtime it is later by the loop's latency,
which the bag's arrival times give, and past the plant's command timeout
(in the bag's timing figures) zero acts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bags import read_bag
from ..bags.contract import BagError
from ..bags.timing import acting_torque
from ..model.controller import ControllerSettings
from ..model.reference import Reference

MIN_SAMPLES = 200       # a segment shorter than this says too little to be a run
SPACING_TOL = 0.01      # relative: samples this close to 1 / sample_rate apart are evenly spaced


@dataclass(frozen=True)
class Run:
    """
    One recorded run.

    t (n,) [s] from the run's first sample; y (n,): encoder angle [rad];
    commands (n,): the mean commanded torque [N m] acting over each sample's
    period; reference (n, 2): the reference [y_d rad, dy_d/dt rad/s] the
    command answering each sample regulated to
    (:meth:`~friction_arm.bags.reader.Recording.sample_reference`);
    settings: the controller's (its ``sample_rate`` gives dt); x0,
    xhat0: arm state and estimate at the first sample [rad, rad/s]; source:
    where it came from; latency (m,): each command's arrival after its
    sample [s], of the commands that came within the run (not the
    controller's zero at its shutdown; zeros in lockstep); answers (n,): the
    command answering each sample, as if it acted at the sample's time (the
    loop the model assumes; ``commands`` again in lockstep); clock, timing,
    timing_note: the bag's (:class:`~friction_arm.bags.ExperimentBag`).
    """

    t: np.ndarray
    y: np.ndarray
    commands: np.ndarray
    reference: np.ndarray
    settings: ControllerSettings
    x0: tuple
    xhat0: tuple
    source: str
    latency: np.ndarray = field(default_factory=lambda: np.zeros(0))
    answers: np.ndarray | None = None
    clock: str = 'lockstep'
    timing: object = None
    timing_note: str | None = None

    @property
    def dt(self) -> float:
        return 1.0 / self.settings.sample_rate

    def followed(self) -> Reference:
        """
        Return the recorded reference as a Reference, exact at the samples k dt [s].

        At the sampled loop's own sample times (sim.sampled.sampled_loop), so that
        a step lands on the sample that recorded it and not one sample off by rounding.
        """
        return Reference.from_samples(np.arange(self.y.size) * self.dt, self.reference[:, 0],
                                      self.reference[:, 1])


def _commands(seg, timeout: float, arrival) -> np.ndarray:
    """Return the mean command acting over each sample's period, arriving at ``arrival`` (m,)."""
    if seg.torque.size == 0:
        raise BagError(f'segment {seg.index} has no torque commands')
    return acting_torque(seg.t, seg.torque_t, arrival, seg.torque, timeout)


def runs_from_bag(path) -> list[Run]:
    """
    Return the runs of the bag at ``path`` (BagError, with one line, if it has none).

    The arm is taken to rest at the first sample of the bag (x2 = 0, as an
    experiment starts) and to move at the estimated velocity at the start of
    a later segment.
    """
    bag = read_bag(path)
    timing = bag.timing
    timeout = timing.command_timeout if timing is not None else np.inf
    runs = []
    for seg in bag.segments():
        if seg.t.size < MIN_SAMPLES:
            continue
        if not (np.all(np.isfinite(seg.x1)) and np.all(np.isfinite(seg.torque))):
            raise BagError(f'{path}: segment {seg.index} holds a non-finite sample or torque')
        dt = 1.0 / seg.settings.sample_rate
        spacing = np.diff(seg.t)
        if np.any(np.abs(spacing - dt) > SPACING_TOL * dt):
            worst = float(spacing[np.argmax(np.abs(spacing - dt))])
            raise BagError(f'{path}: segment {seg.index}: samples {worst:.6g} s apart where the '
                           f'sample rate says {dt:.6g} s (a sample lost, or a rate that '
                           f'disagrees); the replay needs every sample')
        xhat = seg.estimate[0] if seg.estimate.size else np.array([seg.x1[0], 0.0])
        v0 = 0.0 if seg.index == 0 else float(np.nan_to_num(xhat[1]))
        commands = _commands(seg, timeout, seg.arrival)
        answers = (commands if bag.clock == 'lockstep' else
                   _commands(seg, timeout, seg.torque_t))
        within = seg.arrival <= seg.t[-1] + dt
        runs.append(Run(t=seg.t - seg.t[0], y=seg.x1.copy(), commands=commands,
                        reference=seg.sample_reference(), settings=seg.settings,
                        x0=(float(seg.x1[0]), v0),
                        xhat0=(float(xhat[0]), float(np.nan_to_num(xhat[1]))),
                        source=f'{Path(path).name}#{seg.index}',
                        latency=(seg.arrival - seg.torque_t)[within], answers=answers,
                        clock=bag.clock, timing=timing, timing_note=bag.timing_note))
    if not runs:
        raise BagError(f'{path}: no segment of at least {MIN_SAMPLES} samples')
    return runs


def latency_ms(runs) -> dict | None:
    """
    Return the distribution of the commands' arrival after their samples in ``runs`` [ms].

    mean, std, spread (half the range of the middle 68 %: a standard
    deviation that a stall does not inflate), the percentiles p50, p90, p99,
    p99.9 and max, over the commands of all runs pooled; None without any.
    """
    lat = np.concatenate([np.zeros(0), *(run.latency for run in runs)]) * 1e3
    if lat.size == 0:
        return None
    low, high = np.percentile(lat, [15.87, 84.13])
    return {'mean': float(lat.mean()), 'std': float(lat.std()),
            'spread': float(high - low) / 2,
            **{f'p{q:g}': float(np.percentile(lat, q)) for q in (50, 90, 99, 99.9)},
            'max': float(lat.max())}


def timing_of(run: Run) -> dict:
    """
    Return what a run says of its timing: its clock, the plant's verdict, the latency.

    latency_ms: :func:`latency_ms` of the run; realtime: the plant's verdict
    (None without figures); note: what the bag cannot tell (None: nothing).
    """
    latency = latency_ms([run])
    realtime = None if run.timing is None else {'kept': run.timing.kept,
                                                'message': run.timing.message()}
    return {'source': run.source, 'clock': run.clock, 'latency_ms': latency,
            'realtime': realtime, 'note': run.timing_note}


def runs_from_bags(paths) -> list[Run]:
    """Return the runs of every bag in ``paths``, in order."""
    return [run for path in paths for run in runs_from_bag(path)]
