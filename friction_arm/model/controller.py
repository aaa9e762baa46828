"""
The observer-based controller in discrete time: the numerical core of the controller node.

Continuous law (docs/model.md), regulating to the reference x_d = (y_d, dy_d/dt):

    ubar = N (xhat - x_d),   u = ubar + fhat(xhat2, ubar)   (fhat = 0 without compensation)
    dxhat/dt = (A - L C) xhat + B (u - fhat) + L y

Between two samples y and u - fhat are held (zero-order hold), so the observer is
discretised exactly:

    xhat[k+1] = Phi xhat[k] + Gamma_u (u[k] - fhat[k]) + Gamma_y y[k]

with [[Phi, Gamma], [0, I]] = expm([[A - L C, [B, L]], [0, 0]] dt). Without a
torque limit u - fhat = ubar; with one, the observer sees the torque actually
commanded (u clipped, minus the compensation), which keeps it consistent with
the arm it models. u[k] uses the estimate xhat[k] predicted from the samples
up to y[k-1], and the reference at that sample's time (the caller evaluates
it: :meth:`friction_arm.model.reference.Reference.at`); the measurement y[k]
updates the prediction for the next sample.

The discretisation is right only for samples that come at ``sample_rate``:
:class:`RateCheck` judges the spacing of the sample stamps against it (the
median of every RATE_WINDOW spacings, within RATE_TOL), and
``DiscreteController.update(y, hold=True)`` commands zero torque while they
disagree.

:class:`ControllerSettings` is the validated set of everything a user may
change at runtime (model, gains in either form, compensation, torque limit);
:meth:`ControllerSettings.updated` is the one place where a runtime change is
checked and where "setting the poles updates the gains and vice versa" is
resolved. The controller node and the experiment command both use it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import statistics
from typing import Mapping

import numpy as np
from scipy.linalg import expm

from . import friction
from .gains import check_stable, controller_gain, controller_poles, observer_gain, observer_poles
from .params import ArmParams, Gains, ModelError, ROW1_GAINS
from .spec import COMPENSATION_LAWS, ModelSpec

DEFAULT_SAMPLE_RATE = 5000.0
# Keys accepted by ControllerSettings.updated (the controller node's runtime parameters).
GAIN_KEYS = ('controller_poles', 'observer_poles', 'N', 'L')
MODEL_KEYS = tuple(f'model.{name}' for name in ArmParams.__dataclass_fields__)
RUNTIME_KEYS = GAIN_KEYS + ('compensation', 'torque_limit') + MODEL_KEYS
AGREE_TOL = 1e-6      # relative: poles and gains given together must describe the same gains
RATE_TOL = 0.01       # relative: a measured sample rate this close to sample_rate agrees with it
RATE_WINDOW = 10      # sample spacings per judgement of the rate (their median)


def _pair(name: str, value) -> tuple[float, float]:
    """Two finite numbers, or ModelError naming ``name``."""
    try:
        items = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ModelError(f'{name} must be two numbers, got {value!r}') from None
    if len(items) != 2:
        raise ModelError(f'{name} must have 2 entries, got {len(items)}')
    if not all(math.isfinite(v) for v in items):
        raise ModelError(f'{name} must be finite, got {items}')
    return items[0], items[1]


def _agree(a, b) -> bool:
    scale = max(1.0, *(abs(v) for v in a), *(abs(v) for v in b))
    return all(abs(x - y) <= AGREE_TOL * scale for x, y in zip(a, b))


@dataclass(frozen=True)
class ControllerSettings:
    """
    Model the controller was designed with, its gains and limits (all validated).

    torque_limit [N m]: |u| is clipped to it (inf: no limit); sample_rate [Hz].
    """

    params: ArmParams = field(default_factory=ArmParams)
    gains: Gains = ROW1_GAINS          # the study's first reference row
    compensation: str = 'switch'
    torque_limit: float = math.inf
    sample_rate: float = DEFAULT_SAMPLE_RATE

    def __post_init__(self):
        if self.compensation not in COMPENSATION_LAWS:
            raise ModelError(f"compensation must be one of {', '.join(COMPENSATION_LAWS)}, "
                             f'got {self.compensation!r}')
        limit = float(self.torque_limit)
        if math.isnan(limit) or limit <= 0:
            raise ModelError(f'torque_limit must be positive (inf: none), got {limit}')
        object.__setattr__(self, 'torque_limit', limit)
        rate = float(self.sample_rate)
        if not (math.isfinite(rate) and rate > 0):
            raise ModelError(f'sample_rate must be a positive number of Hz, got {rate}')
        object.__setattr__(self, 'sample_rate', rate)
        check_stable(self.gains, self.params)

    @property
    def controller_poles(self) -> tuple[float, float]:
        return controller_poles(self.gains.N, self.params)

    @classmethod
    def of(cls, spec: ModelSpec, sample_rate: float = DEFAULT_SAMPLE_RATE) -> 'ControllerSettings':
        """Return the controller of loop ``spec``: its design model, gains and compensation."""
        return cls(params=spec.controller_model, gains=spec.gains,
                   compensation=spec.compensation, sample_rate=sample_rate)

    @property
    def spec(self) -> ModelSpec:
        """
        Return the continuous-time loop of these settings as a ModelSpec.

        The arm is taken to be the controller's own model; the torque limit and
        the sampling are not part of it.
        """
        return ModelSpec(arm=self.params, gains=self.gains, compensation=self.compensation)

    @property
    def observer_poles(self) -> tuple[float, float]:
        return observer_poles(self.gains.L, self.params)

    def updated(self, changes: Mapping) -> 'ControllerSettings':
        """
        Return these settings with ``changes`` applied, or raise ModelError with the reason.

        Keys: ``controller_poles`` / ``observer_poles`` ([re, im] of the pole
        pair) or ``N`` / ``L``; given together, a pole pair and its gain must
        agree. ``compensation`` ("switch" or "none"), ``torque_limit``, and
        ``model.J`` ... ``model.eta``. A model change keeps N and L unless
        poles are given with it (their gains are then placed with the new model).
        """
        unknown = sorted(set(changes) - set(RUNTIME_KEYS))
        if unknown:
            raise ModelError(f"unknown controller setting(s): {', '.join(unknown)}")
        model = self.params.as_dict()
        for key in MODEL_KEYS:
            if key in changes:
                model[key.split('.', 1)[1]] = changes[key]
        params = ArmParams.from_mapping(model)
        gains = {}
        for poles_key, gain_key, place, current in (
                ('controller_poles', 'N', controller_gain, self.gains.N),
                ('observer_poles', 'L', observer_gain, self.gains.L)):
            placed = None
            if poles_key in changes:
                pair = _pair(poles_key, changes[poles_key])
                placed = place(pair, params)
            if gain_key in changes:
                given = _pair(gain_key, changes[gain_key])
                if placed is not None and not _agree(placed, given):
                    raise ModelError(f'{poles_key} {list(changes[poles_key])} give {gain_key} = '
                                     f'{list(placed)}, which disagrees with the {gain_key} = '
                                     f'{list(given)} set with them')
                placed = given
            gains[gain_key] = placed if placed is not None else current
        return ControllerSettings(
            params=params, gains=Gains(N=gains['N'], L=gains['L']),
            compensation=changes.get('compensation', self.compensation),
            torque_limit=changes.get('torque_limit', self.torque_limit),
            sample_rate=self.sample_rate)

    def as_config(self) -> dict:
        """Return the ``/arm/controller/config`` document of the bag contract (plain types)."""
        return {
            'gains': {'N': list(self.gains.N), 'L': list(self.gains.L)},
            'compensation': self.compensation,
            'model': self.params.as_dict(),
            'sample_rate': self.sample_rate,
            'controller_poles': list(self.controller_poles),
            'observer_poles': list(self.observer_poles),
            'torque_limit': self.torque_limit,
        }

    @classmethod
    def from_config(cls, doc: Mapping) -> 'ControllerSettings':
        """Build settings from a config document (keys beyond the contract's are ignored)."""
        try:
            gains = Gains(N=doc['gains']['N'], L=doc['gains']['L'])
        except (KeyError, TypeError):
            raise ModelError(
                'controller config has no gains: {N: [n1, n2], L: [l1, l2]}') from None
        model = doc.get('model') or {}
        known = {k: v for k, v in model.items() if k in ArmParams.__dataclass_fields__}
        return cls(params=ArmParams.from_mapping(known), gains=gains,
                   compensation=doc.get('compensation', 'switch'),
                   torque_limit=float(doc.get('torque_limit', math.inf)),
                   sample_rate=float(doc.get('sample_rate', DEFAULT_SAMPLE_RATE)))


def discretise(params: ArmParams, gains: Gains, dt: float):
    """(Phi (2, 2), Gamma_u (2,), Gamma_y (2,)) of the observer held over dt [s]."""
    J, D = params.J, params.D
    l1, l2 = gains.L
    F = np.array([[-l1, 1.0], [-l2, -D / J]])           # A - L C
    G = np.array([[0.0, l1], [1.0 / J, l2]])             # [B, L]
    M = np.zeros((4, 4))
    M[:2, :2] = F
    M[:2, 2:] = G
    E = expm(M * dt)
    return E[:2, :2].copy(), E[:2, 2].copy(), E[:2, 3].copy()


class DiscreteController:
    """
    One controller sample per call of :meth:`update`.

    ``update(y, reference=(y_d, v_d))`` returns (u, xhat1, xhat2): the torque
    for this sample [N m], regulating to the reference [rad, rad/s] at the
    sample's time (default: the origin), and the estimate it was computed from;
    it then advances the estimate with the measurement y [rad]. Settings may be
    replaced between samples; the estimate carries over.
    """

    def __init__(self, settings: ControllerSettings = ControllerSettings(), xhat0=(0.0, 0.0)):
        self.xhat1, self.xhat2 = _pair('initial estimate', xhat0)
        self.samples = 0
        self.settings = settings

    @property
    def settings(self) -> ControllerSettings:
        return self._settings

    @settings.setter
    def settings(self, settings: ControllerSettings) -> None:
        phi, gu, gy = discretise(settings.params, settings.gains, 1.0 / settings.sample_rate)
        # plain floats: a 2-state update in Python is faster than numpy at this size
        self._phi = tuple(float(v) for v in phi.ravel())
        self._gu = tuple(float(v) for v in gu)
        self._gy = tuple(float(v) for v in gy)
        self._n1, self._n2 = settings.gains.N
        self._p = settings.params.as_array()
        self._compensate = settings.compensation == 'switch'
        self._limit = settings.torque_limit
        self._settings = settings

    def torque(self, reference=(0.0, 0.0)) -> tuple[float, float]:
        """(u, fhat) for the estimate and ``reference`` (y_d, v_d), u clipped to the limit."""
        ubar = self._n1 * (self.xhat1 - reference[0]) + self._n2 * (self.xhat2 - reference[1])
        fhat = (float(friction.switch_friction(self.xhat2, ubar, self._p, 0))
                if self._compensate else 0.0)
        u = ubar + fhat
        if u > self._limit:
            u = self._limit
        elif u < -self._limit:
            u = -self._limit
        return u, fhat

    def update(self, y: float, hold: bool = False,
               reference=(0.0, 0.0)) -> tuple[float, float, float]:
        """
        (u [N m], xhat1 [rad], xhat2 [rad/s]) of this sample; then the estimate takes y [rad].

        ``reference``: (y_d [rad], dy_d/dt [rad/s]) at this sample. ``hold``:
        command 0 N m instead of the law's torque; the observer sees that zero
        torque (minus the compensation), as it sees a clipped one.
        """
        x1, x2 = self.xhat1, self.xhat2
        u, fhat = self.torque(reference)
        if hold:
            u = 0.0
        w = u - fhat
        p = self._phi
        self.xhat1 = p[0] * x1 + p[1] * x2 + self._gu[0] * w + self._gy[0] * y
        self.xhat2 = p[2] * x1 + p[3] * x2 + self._gu[1] * w + self._gy[1] * y
        self.samples += 1
        return u, x1, x2

    def reset(self, xhat=(0.0, 0.0)) -> None:
        self.xhat1, self.xhat2 = _pair('estimate', xhat)


class RateCheck:
    """
    Whether the samples come at ``sample_rate`` [Hz], the rate the observer is discretised for.

    :meth:`spacing` takes the spacing of each two successive sample stamps
    [ns]. Every ``window`` spacings, the rate their median gives
    (``measured`` [Hz]) is judged: it agrees when it is within ``tol``
    (relative) of ``sample_rate``. The median ignores a few odd spacings (a
    lost sample, a late stamp); a window costs one list append per sample
    and one median of ``window`` numbers. ``agrees`` is None before the
    first verdict, then the last one. It survives :meth:`restart` (a new
    run: the spacings so far are dropped), so that rates once found to
    disagree count as disagreeing until a window at the right rate is seen.
    """

    def __init__(self, sample_rate: float, window: int = RATE_WINDOW, tol: float = RATE_TOL):
        self.sample_rate, self.window, self.tol = float(sample_rate), int(window), float(tol)
        self.measured = None
        self.agrees = None
        self._spacings = []

    def spacing(self, ns: int) -> bool:
        """Take one spacing [ns] (> 0); True when it ends a window whose verdict is a new one."""
        spacings = self._spacings
        spacings.append(ns)
        if len(spacings) < self.window:
            return False
        self.measured = 1e9 / statistics.median(spacings)
        spacings.clear()
        agrees = abs(self.measured - self.sample_rate) <= self.tol * self.sample_rate
        changed = agrees is not self.agrees
        self.agrees = agrees
        return changed

    def restart(self) -> None:
        """Drop the spacings of the window begun (the sample stamps start again)."""
        self._spacings.clear()


__all__ = ['COMPENSATION_LAWS', 'ControllerSettings', 'DiscreteController', 'RateCheck',
           'discretise']
