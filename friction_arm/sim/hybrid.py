"""Exact simulation of the closed loop, switch by switch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import loop
from ..model.params import ArmParams, Gains, ModelError
from . import integrator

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
        return [{"t": float(t), "surface": loop.GUARD_NAMES[k],
                 "before": loop.mode_name(a), "after": loop.mode_name(b)}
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


def _check_state(xi0) -> np.ndarray:
    xi0 = np.asarray(xi0, dtype=float)
    if xi0.shape != (4,):
        raise ModelError(f"the loop state has 4 entries [x1, x2, xhat1, xhat2], got shape {xi0.shape}")
    if not np.all(np.isfinite(xi0)):
        raise ModelError(f"initial state must be finite, got {xi0.tolist()}")
    return xi0


def _run(p, xi0, t_end, tol, variational, record, mode=None):
    if not (np.isfinite(t_end) and t_end >= 0):
        raise ModelError(f"end time must be a non-negative finite number, got {t_end}")
    if not (np.isfinite(tol) and 0 < tol < 1e-2):
        raise ModelError(f"tolerance must be in (0, 1e-2), got {tol}")
    if mode is None:
        mode = loop.classify(xi0, p, -1, 0.0)
    out = integrator.integrate(integrator.LOOP, xi0, mode, 0.0, float(t_end), p,
                               loop.REQUIRED_SIGN, tol, tol, variational, record,
                               MAX_EVENTS, 1)
    status = out[0]
    if status != integrator.OK:
        raise SimulationError(f"simulation stopped at t = {out[1]:.6g} s: "
                              f"{integrator.STATUS_MESSAGES[status]}")
    return out


def simulate(params: ArmParams, gains: Gains, xi0, t_end: float,
             tol: float = DEFAULT_TOL) -> Trajectory:
    """Simulate the loop from xi0 = [x1, x2, xhat1, xhat2] over [0, t_end] s.

    tol is both the relative and the absolute tolerance of each smooth
    segment; switching events are located to the same tolerance.
    """
    xi0 = _check_state(xi0)
    p = loop.loop_parameters(params, gains)
    _, _, _, mode, ts, xs, ev_t, ev_i, mk_t, mk_x, n_steps = _run(p, xi0, t_end, tol, False, True)
    events = Events(ev_t, ev_i[:, 0], ev_i[:, 1], ev_i[:, 2])
    return Trajectory(ts, xs, events, mk_t, mk_x, int(mode), int(n_steps))


def flow(params: ArmParams, gains: Gains, xi0, T: float, tol: float = DEFAULT_TOL,
         mode: int | None = None):
    """The flow map and its Jacobian: (xi(T), Phi(T) of shape (4, 4), Events).

    Phi includes the saltation jumps at every switch, so Phi(T) is the
    monodromy matrix when xi0 lies on a cycle of period T.
    """
    xi0 = _check_state(xi0)
    p = loop.loop_parameters(params, gains)
    _, _, y, _, _, _, ev_t, ev_i, _, _, _ = _run(p, xi0, T, tol, True, False, mode)
    return y[:4].copy(), y[4:].reshape(4, 4).copy(), Events(ev_t, ev_i[:, 0], ev_i[:, 1], ev_i[:, 2])
