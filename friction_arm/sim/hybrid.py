"""Exact simulation of the closed loop, switch by switch.

Every function takes the loop as a :class:`~friction_arm.model.spec.ModelSpec`:
the arm with its effects, the gains, the compensation and the controller's
model. Effects that act only on a sampled loop (a torque delay, encoder
noise) have no continuous-time form and are refused with a ModelError.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import integrator
from ..model import loop
from ..model.params import ModelError
from ..model.spec import ModelSpec

DEFAULT_TOL = 1e-9
MAX_EVENTS = 1_000_000


class SimulationError(RuntimeError):
    """The integrator could not continue (the message says why)."""


@dataclass(frozen=True)
class Events:
    """Switching events, in time order; arrays of equal length."""

    t: np.ndarray          # (k,) s
    surface: np.ndarray    # (k,) index into loop.GUARD_NAMES
    before: np.ndarray     # (k,) mode before the switch
    after: np.ndarray      # (k,) mode after the switch

    def __len__(self) -> int:
        return self.t.size

    def as_records(self) -> list[dict]:
        """[{t, surface, before, after}] with names, for JSON."""
        return [{'t': float(t), 'surface': loop.GUARD_NAMES[k],
                 'before': loop.mode_name(a), 'after': loop.mode_name(b)}
                for t, k, a, b in zip(self.t, self.surface, self.before, self.after)]


@dataclass(frozen=True)
class Trajectory:
    """A simulated response of the loop.

    t: (n,) step and event times [s]; xi: (n, 4) states there;
    events: the switches; extrema: times (m,) and states (m, 4) where x2
    crosses zero (the turning points of x1); mode: the mode at the end;
    n_steps: accepted integration steps.
    """

    t: np.ndarray
    xi: np.ndarray
    events: Events
    extrema_t: np.ndarray
    extrema_xi: np.ndarray
    mode: int
    n_steps: int

    @property
    def final_state(self) -> np.ndarray:
        return self.xi[-1]


@dataclass(frozen=True)
class Flow:
    """The flow map at one point: state (4,), Jacobian (4, 4) or None, final mode,
    the switches on the way, and the times (m,) and states (m, 4) where x2
    crossed zero."""

    xi: np.ndarray
    jacobian: np.ndarray | None
    mode: int
    events: Events
    extrema_t: np.ndarray
    extrema_xi: np.ndarray


def _check_state(xi0) -> np.ndarray:
    xi0 = np.asarray(xi0, dtype=float)
    if xi0.shape != (4,):
        raise ModelError(f'the loop state has 4 entries [x1, x2, xhat1, xhat2], got shape {xi0.shape}')
    if not np.all(np.isfinite(xi0)):
        raise ModelError(f'initial state must be finite, got {xi0.tolist()}')
    return xi0


def loop_parameters(spec: ModelSpec) -> np.ndarray:
    """The kernel vector of ``spec`` for the closed loop; ModelError if it has sampled-loop
    effects, which the continuous-time loop cannot represent."""
    if not isinstance(spec, ModelSpec):
        raise ModelError(f'the loop is described by a ModelSpec, got {type(spec).__name__}')
    if spec.sampled_effects:
        raise ModelError(f"effect(s) {', '.join(spec.sampled_effects)} act on the sampled loop "
                         f'only; the continuous-time loop cannot represent them')
    return spec.kernel_parameters      # the spec's own vector: the kernels only read it


def _run(p, xi0, t_end, tol, variational: int, record, mode=None, t0=0.0):
    if not (np.isfinite(t_end) and t_end >= t0):
        raise ModelError(f'end time must be a finite number >= the start time {t0:g} s, got {t_end}')
    if not (np.isfinite(tol) and 0 < tol < 1e-2):
        raise ModelError(f'tolerance must be in (0, 1e-2), got {tol}')
    if mode is None:
        mode = loop.mode_at(xi0, p)
    out = integrator.integrate(integrator.LOOP, xi0, mode, float(t0), float(t_end), p,
                               loop.REQUIRED_SIGN, tol, tol, variational, record,
                               MAX_EVENTS, 1)
    if not out.ok:
        raise SimulationError(f'simulation stopped at t = {out.t:.6g} s: {out.message}')
    return out


def _events(out: integrator.Integration) -> Events:
    info = out.event_info
    return Events(out.event_t, info[:, 0], info[:, 1], info[:, 2])


def simulate(spec: ModelSpec, xi0, t_end: float,
             tol: float = DEFAULT_TOL, *, t0: float = 0.0,
             mode: int | None = None) -> Trajectory:
    """Simulate the loop from xi0 = [x1, x2, xhat1, xhat2] over [t0, t_end] s.

    tol is both the relative and the absolute tolerance of each smooth
    segment; switching events are located to the same tolerance.
    To continue a run, pass its ``final_state``, its end time as ``t0`` and
    its ``mode`` (xi0 may lie on a switching surface, where classifying it
    anew could pick the wrong side); :func:`concatenate` joins the pieces.
    """
    xi0 = _check_state(xi0)
    out = _run(loop_parameters(spec), xi0, t_end, tol, integrator.STATE_ONLY, True, mode, t0)
    return Trajectory(out.ts, out.xs, _events(out), out.marker_t, out.marker_x, int(out.mode),
                      int(out.n_steps))


def concatenate(parts) -> Trajectory:
    """One Trajectory from consecutive runs, each starting where the previous one ended."""
    parts = list(parts)
    if not parts:
        raise ValueError('nothing to concatenate')
    first = parts[0]
    t = [first.t] + [part.t[1:] for part in parts[1:]]
    xi = [first.xi] + [part.xi[1:] for part in parts[1:]]
    events = Events(*(np.concatenate([getattr(part.events, name) for part in parts])
                      for name in ('t', 'surface', 'before', 'after')))
    return Trajectory(np.concatenate(t), np.concatenate(xi), events,
                      np.concatenate([part.extrema_t for part in parts]),
                      np.concatenate([part.extrema_xi for part in parts]),
                      parts[-1].mode, sum(part.n_steps for part in parts))


def flow(spec: ModelSpec, xi0, T: float, tol: float = DEFAULT_TOL,
         mode: int | None = None, variational: int = integrator.WITH_JACOBIAN) -> Flow:
    """The flow map xi0 -> xi(T) and its Jacobian.

    With ``variational=WITH_JACOBIAN`` (the default) the Jacobian includes the
    saltation jumps at every switch, so it is the monodromy matrix when xi0
    lies on a cycle of period T; STATE_ONLY skips it (jacobian None).
    ``mode`` is the starting mode when xi0 lies on a switching surface (else
    it is classified).
    """
    xi0 = _check_state(xi0)
    out = _run(loop_parameters(spec), xi0, T, tol, variational, False, mode)
    n = loop.N_STATES
    jacobian = out.y[n:].reshape(n, n).copy() if variational != integrator.STATE_ONLY else None
    return Flow(out.y[:n].copy(), jacobian, int(out.mode), _events(out), out.marker_t,
                out.marker_x)
