"""
The arm stepped one controller sample at a time, torque held over the sample.

Three layers, each used by the plant node and by the in-process sampled loop:

- :class:`PlantStepper`: the exact hybrid flow of the arm between samples
  (:class:`LugreStepper` instead for an arm with LuGre friction,
  :mod:`friction_arm.model.lugre`);
- :class:`SampledArm`: that flow behind the sampled-loop effects of
  :mod:`friction_arm.model.effects` (actuator delay and saturation, the
  transport latency, encoder noise) and the encoder's quantisation;
- :func:`sampled_loop`: a SampledArm closed by the discrete controller
  (:class:`friction_arm.model.controller.DiscreteController`), sample for
  sample what a lockstep experiment of plant and controller nodes records.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from . import integrator
from .hybrid import DEFAULT_TOL, SimulationError
from ..model import layout, lugre
from ..model.params import ModelError
from ..model.reference import Reference
from ..model.spec import ModelSpec


def _checked_state(x0) -> np.ndarray:
    x0 = np.array(x0, dtype=float)
    if x0.shape != (2,) or not np.all(np.isfinite(x0)):
        raise ModelError(f'plant state must be two finite numbers [x1, x2], got {x0.tolist()}')
    return x0


def _check_step(u: float, dt: float) -> None:
    if not np.isfinite(u):
        raise ModelError(f'torque must be finite, got {u}')
    if not dt > 0:
        raise ModelError(f'sample time must be positive, got {dt}')


class PlantStepper:
    """
    Exact hybrid integration of the arm of ``spec`` between samples.

    The arm has the parameters and effects of ``spec``.

    ``x`` is [x1 (rad), x2 (rad/s)]; ``step(u, dt)`` advances it by dt seconds
    under the constant command u [N m] and returns the new state. The effects
    that act in the flow (model.effects) act here exactly as in the closed
    loop; those that act per sample (delay, saturation, noise) are
    :class:`SampledArm`'s. The friction branch is carried from sample to
    sample, so a slip phase that meets the band edge exactly at a sample
    boundary is not mistaken for stick.
    """

    def __init__(self, spec: ModelSpec, x0=(0.0, 0.0), tol: float = DEFAULT_TOL):
        self.spec = spec
        self.tol = tol
        self.x = _checked_state(x0)
        self.t = 0.0
        self._p = layout.pack(spec)
        self._mode = -1
        self.n_events = 0

    def step(self, u: float, dt: float) -> np.ndarray:
        """Advance by dt [s] under command u [N m]; returns a copy of [x1, x2]."""
        _check_step(u, dt)
        status, self._mode, events = integrator.step_plant(self.x, self._mode, float(u),
                                                           float(dt), self._p, self.tol)
        if status != integrator.OK:
            raise SimulationError(f'plant step at t = {self.t:.6g} s failed: '
                                  f'{integrator.STATUS_MESSAGES[status]}')
        self.n_events += events
        self.t += dt
        return self.x.copy()


class LugreStepper:
    """
    The arm of ``spec`` with LuGre friction between samples (:mod:`friction_arm.model.lugre`).

    The interface of :class:`PlantStepper`; ``z`` is the bristles' deflection
    [rad], zero at the start (the contact relaxed).
    """

    def __init__(self, spec: ModelSpec, x0=(0.0, 0.0), tol: float = DEFAULT_TOL):
        self.spec = spec
        self._s = np.zeros(3)
        self._s[:2] = _checked_state(x0)
        self._p = layout.pack(spec)
        self._work = np.empty((5, 3))
        self.t = 0.0
        self.n_events = 0

    @property
    def x(self) -> np.ndarray:
        return self._s[:2]

    @property
    def z(self) -> float:
        return float(self._s[2])

    def step(self, u: float, dt: float) -> np.ndarray:
        """Advance by dt [s] under command u [N m]; returns a copy of [x1, x2]."""
        _check_step(u, dt)
        lugre.step(self._s, float(u), float(dt), self._p, *self._work)
        if not np.all(np.isfinite(self._s)):
            raise SimulationError(f'LuGre arm step at t = {self.t:.6g} s diverged')
        self.t += dt
        return self._s[:2].copy()


class SampledArm:
    """
    The arm of ``spec`` as a sampled-data loop meets it: actuator, flow and encoder.

    ``actuate(u)`` turns a command [N m] into what the actuator delivers now
    (the command of ``torque_delay`` samples ago, clipped to
    ``torque_saturation``); ``step(u, dt)`` actuates u and advances the arm by
    dt [s], the delivered command acting ``transport_latency`` (drawn with
    ``latency_jitter``) after the step's start and the one before until then,
    and returns the mean torque on the arm over the step (the effort the
    plant node publishes: delivered command plus ``torque_offset``);
    ``measure()`` is the encoder angle [rad] (noise drawn from a generator
    seeded with the effects' ``seed``, then rounded to a multiple of their
    ``encoder_resolution`` [rad], unless that is 0).
    """

    def __init__(self, spec: ModelSpec, x0=(0.0, 0.0), tol: float = DEFAULT_TOL):
        self.effects = spec.effects
        stepper = LugreStepper if spec.effects.bristle_stiffness > 0 else PlantStepper
        self.stepper = stepper(spec, x0, tol)
        self._delay = deque([0.0] * self.effects.torque_delay)
        self._rng = np.random.default_rng(self.effects.seed)
        self._late = self.effects.transport_latency > 0 or self.effects.latency_jitter > 0
        self._latency_rng = np.random.default_rng([self.effects.seed, 1])
        self._in_flight = deque()      # (run time it acts [s], delivered torque [N m])
        self._acting = 0.0             # the delivered torque acting now [N m]

    @property
    def x(self) -> np.ndarray:
        """Return the arm's state [x1 (rad), x2 (rad/s)]."""
        return self.stepper.x

    def measure(self) -> float:
        x1 = float(self.stepper.x[0])
        if self.effects.encoder_noise > 0:
            x1 += self.effects.encoder_noise * float(self._rng.standard_normal())
        q = self.effects.encoder_resolution
        return round(x1 / q) * q if q > 0 else x1

    def actuate(self, u: float) -> float:
        if self._delay:
            self._delay.append(u)
            u = self._delay.popleft()
        limit = self.effects.torque_saturation
        return min(max(u, -limit), limit)

    def on_arm(self, delivered: float) -> float:
        """Return the torque on the arm [N m] while the actuator delivers ``delivered``."""
        return delivered + self.effects.torque_offset

    def hold(self, delivered: float, dt: float) -> float:
        """Advance dt [s] under the delivered torque; return the torque on the arm [N m]."""
        self.stepper.step(delivered, dt)
        return self.on_arm(delivered)

    def step(self, u: float, dt: float) -> float:
        """Actuate command u [N m] and advance dt [s]; return the mean torque on the arm [N m]."""
        delivered = self.actuate(u)
        return self._step_late(delivered, dt) if self._late else self.hold(delivered, dt)

    def _step_late(self, delivered: float, dt: float) -> float:
        """:meth:`step` with the transport latency: ``delivered`` acts when it arrives."""
        start = self.stepper.t
        latency = self.effects.transport_latency + (
            self.effects.latency_jitter * float(self._latency_rng.standard_normal()))
        arrives = start + max(0.0, latency)
        while self._in_flight and self._in_flight[-1][0] >= arrives:
            self._in_flight.pop()                  # overtaken: it would arrive stale
        self._in_flight.append((arrives, delivered))
        end, t, impulse = start + dt, start, 0.0
        while self._in_flight and self._in_flight[0][0] < end:
            at, torque = self._in_flight.popleft()
            if at > t:
                impulse += self.hold(self._acting, at - t) * (at - t)
                t = at
            self._acting = torque
        return (impulse + self.hold(self._acting, end - t) * (end - t)) / dt


@dataclass(frozen=True)
class SampledRun:
    """
    What a sampled loop recorded, one entry per sample, all (n,).

    t [s]; y: the encoder angle [rad]; torque: the command answering the
    sample [N m]; effort: the torque on the arm over the step before [N m];
    estimate (n, 2): the observer's estimate the command was computed from;
    x (n, 2): the arm's true state at the sample; reference (n, 2): the
    reference (y_d [rad], dy_d/dt [rad/s]) the command regulated to.
    """

    t: np.ndarray
    y: np.ndarray
    torque: np.ndarray
    effort: np.ndarray
    estimate: np.ndarray
    x: np.ndarray
    reference: np.ndarray


def sampled_loop(spec: ModelSpec, settings, x0, xhat0, duration: float,
                 reference: Reference | None = None) -> SampledRun:
    """
    Run arm ``spec`` under the discrete controller ``settings`` for ``duration`` [s].

    The arm starts at x0 [rad, rad/s], the observer at xhat0; the controller
    runs at ``settings.sample_rate``, regulating to ``reference`` (default: the
    spec's set point, held). Sample k is measured, answered and then held for
    one sample, as in a lockstep experiment (docs/bag-contract.md).
    """
    from ..model.controller import DiscreteController

    arm = SampledArm(spec, x0)
    controller = DiscreteController(settings, xhat0)
    dt = 1.0 / settings.sample_rate
    n = int(round(duration * settings.sample_rate)) + 1
    t = np.arange(n) * dt
    y, torque, effort = np.empty(n), np.empty(n), np.zeros(n)
    estimate, x = np.empty((n, 2)), np.empty((n, 2))
    desired = np.zeros((n, 2))
    if reference is None:
        desired[:, 0] = spec.setpoint
    else:
        desired[:, 0], desired[:, 1] = reference.values(t)
    targets = desired.tolist()           # plain floats: the controller's arithmetic is Python's
    for k in range(n):
        x[k] = arm.x
        y[k] = arm.measure()
        torque[k], *estimate[k] = controller.update(y[k], reference=targets[k])
        if k + 1 < n:
            effort[k + 1] = arm.step(torque[k], dt)
    return SampledRun(t, y, torque, effort, estimate, x, desired)
