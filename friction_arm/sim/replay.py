"""
Recorded commands replayed through the arm: short-horizon predictions.

A horizon starts at a sample from a state taken from the data (the angle and
velocity there) and runs the arm alone, open loop, under the torques the
controller actually commanded, for a given number of samples.
The prediction therefore does not drift in phase the way a closed-loop
simulation does: every horizon is anchored to the data. The arm's flow is
the exact hybrid integration of :class:`~friction_arm.sim.sampled.PlantStepper`
(effects acting in the flow included), or for an arm with LuGre friction the
stepper of :mod:`friction_arm.model.lugre`, whose bristles start each horizon
at the deflection the states give (a third column), or else at their
quasi-static deflection (:func:`~friction_arm.model.lugre.quasi_static_deflection`
under the first command); the actuator's delay and saturation and the
transport latency act on the commands as in
:class:`~friction_arm.sim.sampled.SampledArm`: a latency of n + f samples
(0 <= f < 1) puts each period under the command n + 1 samples back for its
first f and the one n back for the rest. The latency's jitter is not
replayed (its draws are not the rig's): the replay is the mean latency's.
"""

from __future__ import annotations

import numpy as np

from . import integrator
from .hybrid import DEFAULT_TOL, SimulationError
from ..model import layout, lugre
from ..model.effects import SIGMA0
from ..model.jit import allocating, jitable, kernel
from ..model.spec import ModelSpec


def replay(spec: ModelSpec, commands, dt: float, starts, states, lengths,
           tol: float = DEFAULT_TOL) -> np.ndarray:
    """
    Return the angle [rad] predicted for the samples after each horizon's start.

    ``commands`` (n,): the torque [N m] answering sample i, held over
    [t_i, t_i + dt]; ``starts``, ``lengths`` (h,) and ``states`` (h, 2):
    horizon j starts at sample starts[j] in state states[j] [rad, rad/s] and
    predicts samples starts[j] + 1 ... starts[j] + lengths[j]. The result is
    those predictions, horizon after horizon, (sum(lengths),). For an arm
    with LuGre friction ``states`` may be (h, 3), the third column the
    bristles' deflection [rad] (default: quasi-static).
    """
    starts = np.asarray(starts, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    out = np.empty(int(lengths.sum()))
    p = layout.pack(spec)
    states = np.ascontiguousarray(states, dtype=float).reshape(starts.size, -1)
    width = states.shape[1]
    if width not in (2, 3) or width == 3 and not spec.effects.bristle_stiffness > 0:
        raise ValueError(f'replay states must be (h, 2) [x1, x2] (or (h, 3) with the '
                         f'bristles of a LuGre arm), got {states.shape}')
    late = round(spec.effects.transport_latency / dt, 9)      # [samples]
    status = _replay(p, np.ascontiguousarray(commands, dtype=float), float(dt), starts, states,
                     lengths, spec.effects.torque_delay + int(np.floor(late)),
                     float(late - np.floor(late)), float(spec.effects.torque_saturation),
                     float(tol), out)
    if status != integrator.OK:
        raise SimulationError(f'replay failed: {integrator.STATUS_MESSAGES[status]}')
    if not np.all(np.isfinite(out)):
        raise SimulationError('replay diverged: the predicted angle is not finite')
    return out


@kernel
def _replay(p, commands, dt, starts, states, lengths, delay, fraction, limit, tol, out):
    """
    Run the horizons of :func:`replay` into ``out``; return the integrator's status.

    ``delay`` [samples] and ``fraction`` [-]: the latency, whole samples and
    the rest. Each step is the plant's own (:func:`integrator.step_plant`,
    the kernel PlantStepper runs, linked in, not compiled again).
    """
    if p[SIGMA0] > 0.0:
        return _replay_lugre(p, commands, dt, starts, states, lengths, delay, fraction, limit,
                             out)
    x = np.empty(2)
    pos = 0
    for j in range(starts.size):
        x[0] = states[j, 0]
        x[1] = states[j, 1]
        mode = np.int64(-1)          # not a literal -1, for which step_plant would compile again
        for k in range(lengths[j]):
            i = starts[j] + k - delay
            if fraction > 0.0:
                status, mode, _ = integrator.step_plant(
                    x, mode, _delivered(commands, i - 1, limit), fraction * dt, p, tol)
                if status != integrator.OK:
                    return status
            status, mode, _ = integrator.step_plant(
                x, mode, _delivered(commands, i, limit), (1.0 - fraction) * dt, p, tol)
            if status != integrator.OK:
                return status
            out[pos] = x[0]
            pos += 1
    return integrator.OK


@jitable
def _delivered(commands, i, limit):
    """Return the torque the actuator delivers for command i (0 before the first), clipped."""
    u = commands[i] if i >= 0 else 0.0
    return min(max(u, -limit), limit)


@allocating
def _replay_lugre(p, commands, dt, starts, states, lengths, delay, fraction, limit, out):
    """:func:`_replay` for an arm with LuGre friction."""
    s = np.empty(3)
    work = np.empty((5, 3))
    pos = 0
    for j in range(starts.size):
        s[0] = states[j, 0]
        s[1] = states[j, 1]
        if states.shape[1] == 3:
            s[2] = states[j, 2]
        else:
            s[2] = lugre.quasi_static_deflection(
                s[0], s[1], _delivered(commands, starts[j] - delay, limit), p)
        for k in range(lengths[j]):
            i = starts[j] + k - delay
            if fraction > 0.0:
                lugre.step(s, _delivered(commands, i - 1, limit), fraction * dt, p,
                           work[0], work[1], work[2], work[3], work[4])
            lugre.step(s, _delivered(commands, i, limit), (1.0 - fraction) * dt, p,
                       work[0], work[1], work[2], work[3], work[4])
            out[pos] = s[0]
            pos += 1
    return integrator.OK
