"""
Limit cycles by single shooting, with Floquet multipliers.

A cycle of the loop ``spec`` (a :class:`~friction_arm.model.spec.ModelSpec`)
is a solution (xi0, T) of phi_T(xi0) = xi0. Newton's method on the bordered
system (:func:`bordered`, :func:`newton_step`)

    [ M - I     f(phi_T(xi0)) ] [dxi]   [ xi0 - phi_T(xi0) ]
    [ f(xi0)^T        0       ] [dT ] = [        0         ]

uses M = d phi_T / d xi0 from the variational equations, with the saltation
jumps at every switch (:func:`friction_arm.sim.hybrid.flow`). The last row is
the phase condition: each correction is orthogonal to the flow, i.e. xi0 moves
on the hyperplane through the current point normal to f. At convergence M is
the monodromy matrix; its eigenvalues are the Floquet multipliers, one of
which is the trivial 1 (eigenvector f(xi0)). Continuation adds a parameter
to the unknowns: :func:`parameter_derivative` gives d phi_T / d lambda for a
named parameter lambda of the spec, and :func:`bordered` builds the larger
system from the same blocks.

States are the loop's own [x1, x2, xhat1, xhat2]; what is measured of a cycle
is measured about the set point y_d of ``spec`` (its ``amplitude`` is the peak
of x1 - y_d, its symmetry xi(t + T/2) - c = -(xi(t) - c) about c = [y_d, 0,
y_d, 0]), and the starts simulations are run from are given about it too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import friction, loop
from ..model.spec import ModelSpec
from ..sim import integrator
from ..sim.hybrid import (
    DEFAULT_TOL, Events, Flow, flow, loop_parameters, simulate_chunks, SimulationError
)

NEWTON_TOL = 1e-8        # on |phi_T(xi0) - xi0| / max(1, |xi0 - c|), c the set point's rest
TRIVIAL_TOL = 1e-3       # |mu_trivial| - 1 beyond this: the monodromy matrix is not trusted
MAX_ITERATIONS = 40
MIN_PERIOD_FRACTION = 0.05  # a period shrinking below this share of the guess is divergence
MAX_PERIOD_FACTOR = 5.0     # ... or growing beyond this multiple of it (and slow to integrate)
SYMMETRY_TOL = 1e-6      # on |phi_{T/2}(xi0) + xi0 - 2c| / max(1, |xi0 - c|), c the set point's
STUDY_START = (3.1, 0.0, 3.0, 0.0)
# starts tried in turn when no guess is given (about the set point): the study's,
# then the arm displaced (or pushed) with the observer at rest, which reaches the
# cycles that coexist with stable equilibria
SEARCH_STARTS = (STUDY_START, (0.05, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0),
                 (0.0, 0.5, 0.0, 0.0), (0.02, 0.0, 0.0, 0.0))
GUESS_TOL = 1e-8         # loose enough to be quick, tight against the band eta = 1e-5
GUESS_TIME = 30.0        # s of simulated time per start, at most
GUESS_CHUNK = 10.0       # s simulated between looks at the response
SETTLED_SPREAD = 0.02    # successive maxima this close (share of the swing): settled
# rad: last swings of x1 smaller than this count as rest (2.6 counts of the rig's encoder;
# above the micro-oscillation of some 5e-6 rad the exact model keeps around its equilibrium
# set past the fold III)
REST_SWING = 1e-4
PARAMETER_STEP = 1e-6    # relative step of the parameter finite differences


class ShootingError(RuntimeError):
    """No cycle was found; the message says why."""


@dataclass(frozen=True)
class Cycle:
    """
    A limit cycle of the loop.

    state: (4,) a point on it (in a smooth mode, away from switches);
    period [s]; amplitude: peak of x1 on the cycle about the set point,
    max x1 - setpoint [rad]; setpoint: y_d [rad];
    floquet_multipliers: (4,) complex, the trivial one first;
    stable: every non-trivial multiplier inside the unit circle;
    symmetric: xi(t + T/2) = -xi(t); stick_phases: arm stick phases per period;
    newton_iterations, residual: how the solver converged.
    """

    state: np.ndarray
    period: float
    amplitude: float
    floquet_multipliers: np.ndarray
    stable: bool
    symmetric: bool
    stick_phases: int
    newton_iterations: int
    residual: float
    events: Events         # the switches along one period from ``state``
    setpoint: float = 0.0

    def as_dict(self) -> dict:
        """
        Return a JSON-ready summary (multipliers as [re, im] pairs, the trivial one first).

        ``amplitude`` is the peak about ``setpoint``.
        """
        return {
            'amplitude': self.amplitude,
            'setpoint': self.setpoint,
            'period': self.period,
            'floquet_multipliers': [[float(m.real), float(m.imag)]
                                    for m in self.floquet_multipliers],
            'stable': self.stable,
            'symmetric': self.symmetric,
            'stick_phases': self.stick_phases,
            'newton_iterations': self.newton_iterations,
            'residual': self.residual,
            'state': [float(v) for v in self.state],
        }


def loop_field(spec: ModelSpec, xi, mode: int | None = None) -> np.ndarray:
    """Return the loop's vector field f(xi), shape (n,), in ``mode`` (default: the mode at xi)."""
    p = loop_parameters(spec)
    xi = np.asarray(xi, dtype=float)
    out = np.empty(xi.size)
    loop.field(loop.mode_at(0.0, xi, p) if mode is None else mode, 0.0, xi, p, out)
    return out


def bordered(matrix, columns=(), rows=(), corner=None) -> np.ndarray:
    """
    Return the bordered matrix [[matrix, columns], [rows, corner]].

    matrix (n, n); columns: k arrays (n,) appended as columns; rows: k arrays
    (n + k,) or (n,) (then padded with zeros, or with ``corner`` (k, k))
    appended as rows. Shooting borders M - I with f(phi_T) and the phase
    condition; continuation adds d phi / d lambda and the arclength row.
    """
    n, k = len(matrix), len(columns)
    out = np.zeros((n + k, n + k))
    out[:n, :n] = matrix
    for j, column in enumerate(columns):
        out[:n, n + j] = column
    for i, row in enumerate(rows):
        out[n + i, :len(row)] = row
    if corner is not None:
        out[n:, n:] = corner
    return out


def newton_step(monodromy, f_end, f_start, residual) -> tuple[np.ndarray, float]:
    """
    (dxi (n,), dT) of one shooting Newton step.

    Solves [[M - I, f_end], [f_start^T, 0]] [dxi, dT] = [-residual, 0] with
    M the Jacobian of the flow map (n, n), f_end = f(phi_T(xi)),
    f_start = f(xi) and residual = phi_T(xi) - xi; ShootingError if singular.
    """
    n = len(residual)
    system = bordered(monodromy - np.eye(n), [f_end], [f_start])
    rhs = np.zeros(n + 1)
    rhs[:n] = residual
    try:
        step = np.linalg.solve(system, -rhs)
    except np.linalg.LinAlgError:
        raise ShootingError('singular shooting matrix (the guess is not near an isolated '
                            'cycle)') from None
    return step[:n], float(step[n])


def parameter_derivative(spec: ModelSpec, name: str, xi, T: float, tol: float = DEFAULT_TOL,
                         mode: int | None = None, rel_step: float = PARAMETER_STEP,
                         at=None):
    """
    Return d phi_T(xi) / d lambda, shape (n,), for the named parameter lambda of ``spec``.

    Central differences with the step rel_step times the parameter's scale
    (:meth:`ModelSpec.parameter_scale`); valid while both perturbed flows cross
    the same switching surfaces in the same order. ``at(value)`` gives the
    model at another value of lambda (default ``spec.replace(name=value)``;
    e.g. with a second parameter held at its value).
    """
    h = rel_step * spec.parameter_scale(name)
    value = spec.value(name)
    at = at or (lambda v: spec.replace(**{name: v}))
    ends = []
    for sign in (1.0, -1.0):
        varied = at(value + sign * h)
        ends.append(flow(varied, xi, T, tol, mode, variational=integrator.STATE_ONLY).xi)
    return (ends[0] - ends[1]) / (2.0 * h)


def _scaled(vector, xi) -> float:
    return float(np.linalg.norm(vector) / max(1.0, np.linalg.norm(xi)))


def guess_from_simulation(spec: ModelSpec, xi0=STUDY_START,
                          t_end: float = GUESS_TIME, tol: float = GUESS_TOL,
                          rest_swing: float = REST_SWING):
    """
    Return (xi0, T) on an oscillation that a simulation settles on, or None if it comes to rest.

    The start ``xi0`` is given about the set point (``spec.center`` is added);
    the guess is a state of the loop. The loop is simulated in stretches of
    GUESS_CHUNK seconds, only the latest kept, until three successive maxima
    of x1 agree to SETTLED_SPREAD; the guess only has to be good enough for
    Newton, which does the rest.
    A response whose last four turning points of x1 lie within
    ``rest_swing`` [rad] (or that turns fewer than four times in a stretch)
    is at rest.
    """
    for part in simulate_chunks(spec, spec.center + np.asarray(xi0, dtype=float), t_end, tol,
                                GUESS_CHUNK):
        x1 = part.extrema_xi[:, 0]
        if x1.size < 4 or np.ptp(x1[-4:]) < rest_swing:
            return None                      # at rest, or nearly
        maxima = np.flatnonzero(x1 > np.mean(x1[-4:]))
        if maxima.size >= 3 and np.ptp(x1[maxima[-3:]]) <= SETTLED_SPREAD * np.ptp(x1[-4:]):
            t_a, t_b = part.extrema_t[maxima[-2]], part.extrema_t[maxima[-1]]
            return _smooth_point(part, t_a, t_b), float(t_b - t_a)
    return None


def search_guess(spec: ModelSpec, starts=SEARCH_STARTS):
    """Return the first oscillation simulations from ``starts`` (about the set point) settle on."""
    for xi0 in starts:
        guess = guess_from_simulation(spec, xi0)
        if guess is not None:
            return guess
    raise ShootingError(f'every simulation from {len(starts)} starts settles at rest: '
                        'no cycle to start from (give a guess)')


def _smooth_point(traj, t_a: float, t_b: float) -> np.ndarray:
    """Return the recorded state nearest the middle of [t_a, t_b]'s longest switch-free part."""
    ev = traj.events.t[(traj.events.t > t_a) & (traj.events.t < t_b)]
    edges = np.concatenate(([t_a], ev, [t_b]))
    k = int(np.argmax(np.diff(edges)))
    middle = 0.5 * (edges[k] + edges[k + 1])
    return traj.xi[int(np.argmin(np.abs(traj.t - middle)))].copy()


def _newton(spec, xi, T, tol, variational):
    """Iterate Newton on (xi, T); return (xi, T, flow at the solution, iterations, residual)."""
    p = loop_parameters(spec)
    residual = np.inf
    T_guess = T
    for iteration in range(1, MAX_ITERATIONS + 1):
        mode = loop.mode_at(0.0, xi, p)
        f0 = loop_field(spec, xi, mode)
        if _scaled(f0, xi - spec.center) < 1e3 * tol:
            raise ShootingError('Newton converged to a point of rest, not a cycle')
        fl = _jacobian_flow(spec, xi, T, tol, mode, variational)
        r = fl.xi - xi
        residual = _scaled(r, xi - spec.center)
        if residual < NEWTON_TOL:
            return xi, T, fl, iteration - 1, residual
        dxi, dT = newton_step(fl.jacobian, loop_field(spec, fl.xi, fl.mode), f0, r)
        xi, T = xi + dxi, T + dT
        if (not (np.all(np.isfinite(xi)) and np.isfinite(T))
                or not MIN_PERIOD_FRACTION * T_guess < T < MAX_PERIOD_FACTOR * T_guess):
            raise ShootingError(f'Newton diverged (period {T:.4g} s from a guess of '
                                f'{T_guess:.4g} s) after {iteration} iterations')
    raise ShootingError(f'no convergence in {MAX_ITERATIONS} Newton iterations '
                        f'(residual {residual:.2e} > {NEWTON_TOL:.0e})')


def _jacobian_flow(spec, xi, T, tol, mode, variational):
    """flow() with the variational Jacobian, or ``variational(spec, xi, T, tol, mode)``."""
    try:
        if variational is None:
            return flow(spec, xi, T, tol, mode)
        return variational(spec, xi, T, tol, mode)
    except SimulationError as err:
        raise ShootingError(f'the flow map failed: {err}') from None


def finite_difference_flow(spec: ModelSpec, xi, T: float,
                           tol: float = DEFAULT_TOL, mode: int | None = None,
                           step: float = 1e-5) -> Flow:
    """
    :func:`flow` with the Jacobian from central differences of the flow map.

    Eight extra integrations, each perturbing one component by ``step``
    (relative, at least absolute); the check on the variational equations and
    the baseline they are measured against. Valid while the perturbed
    trajectories cross the same switching surfaces in the same order.
    """
    base = flow(spec, xi, T, tol, mode, variational=integrator.STATE_ONLY)
    columns = []
    for j in range(xi.size):
        e = np.zeros(xi.size)
        e[j] = step * max(1.0, abs(xi[j]))
        plus = flow(spec, xi + e, T, tol, variational=integrator.STATE_ONLY).xi
        minus = flow(spec, xi - e, T, tol, variational=integrator.STATE_ONLY).xi
        columns.append((plus - minus) / (2 * e[j]))
    return Flow(base.xi, np.column_stack(columns), base.mode, base.events, base.extrema_t,
                base.extrema_xi)


def repeat_offset(spec: ModelSpec, xi, period: float, swing: float, tol: float = DEFAULT_TOL,
                  times: int = 2) -> np.ndarray:
    """
    Return (phi_{T/times}(xi) - xi) / swing, shape (n,), on a cycle of period T through xi.

    It is zero when the cycle is one of 1/times its period traversed
    ``times`` times; ``swing`` [rad] scales it (the cycle's peak minus
    trough). Infinite where the flow cannot be integrated.
    """
    try:
        part = flow(spec, xi, period / times, tol, variational=integrator.STATE_ONLY)
    except SimulationError:
        return np.full(np.size(xi), np.inf)
    return (part.xi - np.asarray(xi, dtype=float)) / max(swing, 1e-9)


def floquet_multipliers(monodromy: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Eigenvalues of the monodromy matrix, the trivial one (eigenvector ~ direction) first."""
    values, vectors = np.linalg.eig(monodromy)
    unit = direction / np.linalg.norm(direction)
    alignment = np.abs(unit @ vectors) / np.linalg.norm(vectors, axis=0)
    k = int(np.argmax(alignment))
    rest = np.delete(values, k)
    return np.concatenate(([values[k]], rest[np.argsort(-np.abs(rest))]))


def _is_symmetric(spec: ModelSpec, orbit, T: float) -> bool:
    """
    Whether the cycle is its own mirror image about the set point, read off its turning points.

    That is xi(t + T/2) = spec.mirrored(xi(t)). Turning points (x2 = 0) are
    located to the integration tolerance; on a symmetric cycle each has its
    mirror image half a period later.
    """
    t, xi = orbit.extrema_t, orbit.extrema_xi - spec.center
    for a in range(t.size):
        for b in range(a + 1, t.size):
            if (abs(t[b] - t[a] - T / 2) < SYMMETRY_TOL * T
                    and _scaled(xi[a] + xi[b], xi[a]) < SYMMETRY_TOL):
                return True
    return False


def _stick_phases(events: Events) -> int:
    arm_after = events.after // loop.N_BRANCHES
    arm_before = events.before // loop.N_BRANCHES
    return int(np.sum((arm_after == friction.STICK) & (arm_before != friction.STICK)))


def find_cycle(spec: ModelSpec, guess=None, tol: float = DEFAULT_TOL,
               variational=None) -> Cycle:
    """
    Find the limit cycle near ``guess`` = (xi0 (4,), T [s]), else near a simulated one.

    Without a guess, the loop is simulated from SEARCH_STARTS in turn and the
    first settled oscillation seeds the shooting. ``variational`` replaces the
    Jacobian of the flow map (a function like :func:`flow`, e.g.
    :func:`finite_difference_flow`). Raises ShootingError when no cycle is found.
    """
    if guess is None:
        guess = search_guess(spec)
    xi, T = np.asarray(guess[0], dtype=float), float(guess[1])
    if xi.shape != (4,) or not np.all(np.isfinite(xi)) or not (np.isfinite(T) and T > 0):
        raise ShootingError('a guess is four finite numbers X1 X2 XH1 XH2 and a positive period')
    xi, T, fl, iterations, residual = _newton(spec, xi, T, tol, variational)
    multipliers = floquet_multipliers(fl.jacobian, loop_field(spec, xi))
    if abs(abs(multipliers[0]) - 1.0) > TRIVIAL_TOL:
        # the fundamental matrix follows the state's steps without error control of its own
        raise ShootingError(f'the monodromy matrix is not accurate at tolerance {tol:g}: its '
                            f'trivial multiplier is {abs(multipliers[0]):.6f}, not 1 (give a '
                            f'smaller tolerance)')
    # x1 peaks where x2 crosses zero (inside the band too), or at the start
    amplitude = float(max(xi[0], fl.extrema_xi[:, 0].max(initial=-np.inf))) - spec.setpoint
    return Cycle(
        state=xi, period=float(T), amplitude=amplitude,
        floquet_multipliers=multipliers,
        stable=bool(np.all(np.abs(multipliers[1:]) < 1.0)),
        symmetric=_is_symmetric(spec, fl, T),
        stick_phases=_stick_phases(fl.events),
        newton_iterations=iterations, residual=residual, events=fl.events,
        setpoint=spec.setpoint)
