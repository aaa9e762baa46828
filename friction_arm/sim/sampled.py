"""The arm stepped one controller sample at a time, torque held over the sample."""

from __future__ import annotations

import numpy as np

from . import integrator
from .hybrid import DEFAULT_TOL, SimulationError
from ..model import layout, plant
from ..model.params import ModelError
from ..model.spec import ModelSpec


class PlantStepper:
    """
    Exact hybrid integration of the arm of ``spec`` between samples.

    The arm has the parameters and effects of ``spec``.

    ``x`` is [x1 (rad), x2 (rad/s)]; ``step(u, dt)`` advances it by dt seconds
    under the constant command u [N m] and returns the new state. The effects
    that act in the flow (model.effects) act here exactly as in the closed
    loop; those that act per sample (delay, noise) are the caller's (the plant
    node's). The friction branch is carried from sample to sample, so a slip
    phase that meets the band edge exactly at a sample boundary is not
    mistaken for stick.
    """

    def __init__(self, spec: ModelSpec, x0=(0.0, 0.0), tol: float = DEFAULT_TOL):
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (2,) or not np.all(np.isfinite(x0)):
            raise ModelError(f'plant state must be two finite numbers [x1, x2], got {x0.tolist()}')
        self.spec = spec
        self.tol = tol
        self.x = x0.copy()
        self.t = 0.0
        self._p = layout.pack(spec)
        self._mode = -1
        self.n_events = 0

    def _start_mode(self) -> int:
        """
        Return the branch at the sample start.

        At a band edge the branch before stays; inside the band the new torque
        decides.
        """
        if self._mode < 0:
            return plant.mode_at(self.x, self._p)
        return plant.classify(self.x, self._p, -1, 0.0, self._mode, self.tol)

    def step(self, u: float, dt: float) -> np.ndarray:
        """Advance by dt [s] under command u [N m]; returns a copy of [x1, x2]."""
        if not np.isfinite(u):
            raise ModelError(f'torque must be finite, got {u}')
        if not dt > 0:
            raise ModelError(f'sample time must be positive, got {dt}')
        self._p[layout.U] = u
        out = integrator.integrate(integrator.PLANT, self.x, self._start_mode(), 0.0, dt,
                                   self._p, plant.REQUIRED_SIGN, self.tol, self.tol,
                                   integrator.STATE_ONLY, False, 10_000, -1)
        if not out.ok:
            raise SimulationError(f'plant step at t = {self.t:.6g} s failed: {out.message}')
        self.x = out.y[:2].copy()
        self._mode = int(out.mode)
        self.n_events += out.event_t.size
        self.t += dt
        return self.x.copy()
