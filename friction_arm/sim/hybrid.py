"""
Exact simulation of the closed loop, switch by switch.

Every function takes the loop as a :class:`~friction_arm.model.spec.ModelSpec`:
the arm with its effects, the gains, the compensation, the controller's
model and the set point. Effects that act only on a sampled loop (a torque
delay, encoder noise) have no continuous-time form and are refused with a
ModelError. :func:`simulate` also follows a reference that moves
(:class:`~friction_arm.model.reference.Reference`): the run is integrated
piece by piece of it, each piece's polynomial in the kernel's parameters,
the mode carried across the pieces' starts.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

import numpy as np

from . import integrator
from ..model import layout, loop
from ..model.params import ModelError
from ..model.reference import Reference
from ..model.spec import ModelSpec

DEFAULT_TOL = 1e-9
MAX_EVENTS = 1_000_000
EVENT_FIELDS = ('t', 'surface', 'before', 'after')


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
        """Return [{t, surface, before, after}] with names, for JSON."""
        return [{'t': float(t), 'surface': loop.GUARD_NAMES[k],
                 'before': loop.mode_name(a), 'after': loop.mode_name(b)}
                for t, k, a, b in zip(self.t, self.surface, self.before, self.after)]


@dataclass(frozen=True)
class Trajectory:
    """
    A simulated response of the loop.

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
    """
    The flow map at one point.

    xi: state (4,); jacobian (4, 4) or None; mode: the final mode; events: the
    switches on the way; extrema_t (m,) [s] and extrema_xi (m, 4): where x2
    crossed zero.
    """

    xi: np.ndarray
    jacobian: np.ndarray | None
    mode: int
    events: Events
    extrema_t: np.ndarray
    extrema_xi: np.ndarray


def _check_state(xi0) -> np.ndarray:
    xi0 = np.asarray(xi0, dtype=float)
    if xi0.shape != (4,):
        raise ModelError('the loop state has 4 entries [x1, x2, xhat1, xhat2], got shape '
                         f'{xi0.shape}')
    if not np.all(np.isfinite(xi0)):
        raise ModelError(f'initial state must be finite, got {xi0.tolist()}')
    return xi0


def loop_parameters(spec: ModelSpec) -> np.ndarray:
    """
    Return the kernel vector of ``spec`` for the closed loop.

    ModelError if it has sampled-loop effects, which the continuous-time loop
    cannot represent.
    """
    if not isinstance(spec, ModelSpec):
        raise ModelError(f'the loop is described by a ModelSpec, got {type(spec).__name__}')
    if spec.sampled_effects:
        raise ModelError(f"effect(s) {', '.join(spec.sampled_effects)} act on the sampled loop "
                         f'only; the continuous-time loop of the switch law (an actuator '
                         f'without delay or limit, an exact encoder, no bristle state) cannot '
                         f'represent them')
    return spec.kernel_parameters      # the spec's own vector: the kernels only read it


def time_limit(tol: float) -> float:
    """
    Return the first time [s] at which adjacent doubles lie more than ``tol`` apart.

    Time is a double: near t the representable times are np.spacing(t) apart
    (2**-52 t, rounded down to a power of two). Steps and switching times
    are located to ``tol``; from this time on the time axis itself is coarser
    than that, so a run at tolerance ``tol`` must end before it (2**23 s,
    97 days, at the default 1e-9).
    """
    return math.ldexp(1.0, math.frexp(tol)[1] + 52)


def time_resolution_problem(t_end: float, tol: float) -> str | None:
    """Return why time near t_end [s] cannot be resolved to ``tol``, or None if it can."""
    if abs(t_end) < time_limit(tol):
        return None
    return (f'adjacent times there are {np.spacing(abs(t_end)):.3g} s apart as doubles, '
            f'coarser than the tolerance {tol:g}, so steps and switching times cannot be '
            f'located to it (at this tolerance a run must end before {time_limit(tol):.6g} s)')


def _check_times(t0: float, t_end: float, tol: float) -> None:
    """Raise ModelError unless t0 <= t_end (finite), 0 < tol < 1e-2 and t_end resolvable to tol."""
    if not (np.isfinite(t_end) and t_end >= t0):
        raise ModelError(f'end time must be a finite number >= the start time {t0:g} s, '
                         f'got {t_end}')
    if not (np.isfinite(tol) and 0 < tol < 1e-2):
        raise ModelError(f'tolerance must be in (0, 1e-2), got {tol}')
    problem = time_resolution_problem(max(abs(t0), abs(t_end)), tol)
    if problem:
        raise ModelError(f'end time {t_end:g} s: {problem}')


def _run(p, xi0, t_end, tol, variational: int, record, mode=None, t0=0.0):
    _check_times(t0, t_end, tol)
    out = integrator.integrate(xi0, -1 if mode is None else mode, t0, t_end, p, tol, tol,
                               variational, record, MAX_EVENTS, 1)
    if not out.ok:
        raise SimulationError(f'simulation stopped at t = {out.t:.6g} s: {out.message}')
    return out


def _events(out: integrator.Integration) -> Events:
    info = out.event_info
    return Events(out.event_t, info[:, 0], info[:, 1], info[:, 2])


def simulate(spec: ModelSpec, xi0, t_end: float,
             tol: float = DEFAULT_TOL, *, t0: float = 0.0,
             mode: int | None = None, reference: Reference | None = None) -> Trajectory:
    """
    Simulate the loop from xi0 = [x1, x2, xhat1, xhat2] over [t0, t_end] s.

    tol is both the relative and the absolute tolerance of each smooth
    segment; switching events are located to the same tolerance.
    To continue a run, pass its ``final_state``, its end time as ``t0`` and
    its ``mode`` (xi0 may lie on a switching surface, where classifying it
    anew could pick the wrong side); :func:`concatenate` joins the pieces.
    ``reference``: the reference x_d(t) the loop follows (default: the spec's
    set point, held). Where a piece of it starts, the state carries over and
    the mode is classified anew, switching functions within tol of zero kept
    on the side they were on.
    """
    xi0 = _check_state(xi0)
    p = loop_parameters(spec)
    if reference is None:
        return _trajectory(_run(p, xi0, t_end, tol, integrator.STATE_ONLY, True, mode, t0))
    if not isinstance(reference, Reference):
        raise ModelError(f'a reference is a Reference, got {type(reference).__name__}')
    _check_times(t0, t_end, tol)
    parts = []
    for a, b, start, coefficients in reference.pieces(t0, t_end):
        piece = layout.with_piece(p, start, coefficients)
        if parts:
            xi0 = parts[-1].final_state
            mode = int(loop.mode_after(a, xi0, piece, parts[-1].mode, tol))
        parts.append(_trajectory(_run(piece, xi0, b, tol, integrator.STATE_ONLY, True, mode, a)))
    return concatenate(parts) if len(parts) > 1 else parts[0]


def _trajectory(out: integrator.Integration) -> Trajectory:
    return Trajectory(out.ts, out.xs, _events(out), out.marker_t, out.marker_x, int(out.mode),
                      int(out.n_steps))


def simulate_chunks(spec: ModelSpec, xi0, t_end: float, tol: float = DEFAULT_TOL,
                    chunk: float = 1.0, reference: Reference | None = None):
    """
    Yield :func:`simulate` over [0, t_end] s in consecutive pieces of ``chunk`` s.

    Each piece (the last one may be shorter) continues from the previous
    one's final state, end time and mode; only the caller decides what to
    keep of them. The end time and tolerance are checked before the first
    piece is simulated. ``reference``: as for :func:`simulate`.
    """
    _check_times(0.0, t_end, tol)
    if not chunk > np.spacing(t_end):
        raise ValueError(f'chunk must be longer than {np.spacing(t_end):.3g} s, the spacing of '
                         f'times at t_end, got {chunk:g}')
    state, mode, t = xi0, None, 0.0
    while t < t_end:
        t_next = min(t + chunk, t_end)
        part = simulate(spec, state, t_next, tol, t0=t, mode=mode, reference=reference)
        yield part
        state, mode, t = part.final_state, part.mode, t_next


def concatenate(parts) -> Trajectory:
    """Return one Trajectory from consecutive runs, each starting where the previous one ended."""
    parts = list(parts)
    if not parts:
        raise ValueError('nothing to concatenate')
    first = parts[0]
    t = [first.t] + [part.t[1:] for part in parts[1:]]
    xi = [first.xi] + [part.xi[1:] for part in parts[1:]]
    events = Events(*(np.concatenate([getattr(part.events, name) for part in parts])
                      for name in EVENT_FIELDS))
    return Trajectory(np.concatenate(t), np.concatenate(xi), events,
                      np.concatenate([part.extrema_t for part in parts]),
                      np.concatenate([part.extrema_xi for part in parts]),
                      parts[-1].mode, sum(part.n_steps for part in parts))


def _compact(traj: Trajectory) -> Trajectory:
    """Return ``traj`` with arrays of its own (the integrator's are views of larger buffers)."""
    events = Events(*(np.array(getattr(traj.events, name)) for name in EVENT_FIELDS))
    return Trajectory(np.array(traj.t), np.array(traj.xi), events, np.array(traj.extrema_t),
                      np.array(traj.extrema_xi), traj.mode, traj.n_steps)


def _extremes(xi: np.ndarray) -> np.ndarray:
    """Return the sorted row indices of xi (k, n) that are first, last or a column's min or max."""
    return np.unique(np.concatenate(([0, len(xi) - 1], xi.argmin(axis=0), xi.argmax(axis=0))))


class _Envelope:
    """
    Samples of a run for a line plot: at most 2 n + 2 per interval of ``spacing`` s.

    In each interval it keeps the first and the last sample and, for each of
    the n components, the one where it is smallest and the one where it is
    largest, so that each component drawn from them covers the same pixels
    as drawn from every sample when an interval is one pixel column wide
    (the M4 reduction of line charts).
    """

    def __init__(self, t0: float, spacing: float):
        self.t0, self.spacing = t0, spacing
        self._closed_t, self._closed_xi = [], []     # the intervals done, (<= 2 n + 2) each
        self._slot, self._t, self._xi = None, None, None     # the open one, reduced so far

    def add(self, t: np.ndarray, xi: np.ndarray) -> None:
        """Take the next samples: times t (k,) [s] after those before, states xi (k, n)."""
        if t.size == 0:
            return
        slot = np.floor((t - self.t0) / self.spacing)
        cuts = np.flatnonzero(np.diff(slot)) + 1
        for part_slot, part_t, part_xi in zip(slot[np.concatenate(([0], cuts))],
                                              np.split(t, cuts), np.split(xi, cuts)):
            if part_slot == self._slot:
                part_t = np.concatenate((self._t, part_t))
                part_xi = np.concatenate((self._xi, part_xi))
            elif self._t is not None:
                self._closed_t.append(self._t)
                self._closed_xi.append(self._xi)
            keep = _extremes(part_xi)
            self._slot, self._t, self._xi = part_slot, part_t[keep], part_xi[keep]

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the samples kept: times (m,) [s] and states (m, n)."""
        return (np.concatenate(self._closed_t + [self._t]),
                np.concatenate(self._closed_xi + [self._xi]))


class Recording:
    """
    A run received piece by piece, kept in memory that does not grow with its length.

    Of a run over [t0, t_end] s it keeps: the last ``window`` s at full
    resolution (every step, switch and turning point; the pieces that cover
    it, so up to one piece more); for a plot, the envelope of the whole run
    over ``intervals`` intervals of (t_end - t0) / intervals s (at most 10
    samples each, see :class:`_Envelope`); and the counts of steps, switches
    and turning points. Memory is bounded by ``intervals`` and by what the
    loop does in ``window`` s, whatever t_end.
    """

    def __init__(self, t0: float, t_end: float, window: float, intervals: int):
        if not (t_end > t0 and window > 0 and intervals > 0):
            raise ValueError('a recording needs t_end > t0, window > 0 and intervals > 0')
        self.window = window
        self._envelope = _Envelope(t0, (t_end - t0) / intervals)
        self._pieces = deque()
        self.n_steps = self.n_events = self.n_extrema = 0

    def add(self, piece: Trajectory) -> None:
        """Take the next piece of the run (it starts where the previous one ended)."""
        piece = _compact(piece)
        repeated = 1 if self._pieces else 0          # its first point ended the previous piece
        self._envelope.add(piece.t[repeated:], piece.xi[repeated:])
        self.n_steps += piece.n_steps
        self.n_events += len(piece.events)
        self.n_extrema += piece.extrema_t.size
        self._pieces.append(piece)
        start = piece.t[-1] - self.window
        while len(self._pieces) > 1 and self._pieces[1].t[0] <= start:
            self._pieces.popleft()

    @property
    def final_state(self) -> np.ndarray:
        """Return the state (4,) at the end of the run so far."""
        return self._pieces[-1].final_state

    @property
    def mode(self) -> int:
        """Return the mode at the end of the run so far."""
        return self._pieces[-1].mode

    def last_stretch(self) -> Trajectory:
        """
        Return the last ``window`` s (or the whole run if shorter) at full resolution.

        Its n_steps counts the steps of the stretch; the run's are ``n_steps``.
        """
        return concatenate(self._pieces)

    def overview(self, full: float = 0.0) -> Trajectory:
        """
        Return the whole run as a picture: its envelope, and the last ``full`` s in full.

        ``full`` is at most ``window``. The picture has no events or turning
        points, so that nothing is measured on it; n_steps and mode are the run's.
        """
        if not 0 <= full <= self.window:
            raise ValueError(f'full must be in [0, window = {self.window:g}] s, got {full:g}')
        stretch = self.last_stretch()
        t_full = stretch.t[-1] - full
        t, xi = self._envelope.samples()
        before, last = t < t_full, stretch.t >= t_full
        no_events = Events(np.empty(0), *(np.empty(0, dtype=np.int64) for _ in range(3)))
        return Trajectory(np.concatenate((t[before], stretch.t[last])),
                          np.concatenate((xi[before], stretch.xi[last])), no_events,
                          np.empty(0), np.empty((0, loop.N_STATES)), self.mode, self.n_steps)


def flow(spec: ModelSpec, xi0, T: float, tol: float = DEFAULT_TOL,
         mode: int | None = None, variational: int = integrator.WITH_JACOBIAN) -> Flow:
    """
    Return the flow map xi0 -> xi(T) and its Jacobian.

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
