"""
Recorded runs of the loop, as the gap workflow reads them: one per bag segment.

A run is what one controller configuration saw: the encoder samples, the
torque the controller commanded in answer to each sample (held until the
next), the controller's settings and where the loop started. The commanded
torque, not the recorded effort, drives the model: what the actuator makes
of a command (an offset, a delay, a limit) is part of what may be missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bags import read_bag
from ..bags.contract import BagError
from ..model.controller import ControllerSettings

MIN_SAMPLES = 200       # a segment shorter than this says too little to be a run
SPACING_TOL = 0.01      # relative: samples this close to 1 / sample_rate apart are evenly spaced


@dataclass(frozen=True)
class Run:
    """
    One recorded run.

    t (n,) [s] from the run's first sample; y (n,): encoder angle [rad];
    commands (n,): the torque [N m] answering each sample; settings: the
    controller's (its ``sample_rate`` gives dt); x0, xhat0: arm state and
    estimate at the first sample [rad, rad/s]; source: where it came from.
    """

    t: np.ndarray
    y: np.ndarray
    commands: np.ndarray
    settings: ControllerSettings
    x0: tuple
    xhat0: tuple
    source: str

    @property
    def dt(self) -> float:
        return 1.0 / self.settings.sample_rate


def _commands(seg) -> np.ndarray:
    """Return the torque answering each sample: the last one logged at or before its time."""
    if seg.torque.size == 0:
        raise BagError(f'segment {seg.index} has no torque commands')
    i = np.searchsorted(seg.torque_t, seg.t + 1e-9, side='right') - 1
    return np.where(i >= 0, seg.torque[np.clip(i, 0, None)], 0.0)


def runs_from_bag(path) -> list[Run]:
    """
    Return the runs of the bag at ``path`` (BagError, with one line, if it has none).

    The arm is taken to rest at the first sample of the bag (x2 = 0, as an
    experiment starts) and to move at the estimated velocity at the start of
    a later segment.
    """
    bag = read_bag(path)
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
        runs.append(Run(t=seg.t - seg.t[0], y=seg.x1.copy(), commands=_commands(seg),
                        settings=seg.settings, x0=(float(seg.x1[0]), v0),
                        xhat0=(float(xhat[0]), float(np.nan_to_num(xhat[1]))),
                        source=f'{Path(path).name}#{seg.index}'))
    if not runs:
        raise BagError(f'{path}: no segment of at least {MIN_SAMPLES} samples')
    return runs


def runs_from_bags(paths) -> list[Run]:
    """Return the runs of every bag in ``paths``, in order."""
    return [run for path in paths for run in runs_from_bag(path)]
