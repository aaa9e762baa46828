"""
Event-driven Dormand-Prince 5(4) integration of a piecewise-smooth system.

Each smooth mode is integrated with error control (rtol, atol) and a
continuous extension; after every accepted step the switching functions
watched in the current mode are checked, and the first one that left its
required sign is located on the continuous extension by the Illinois
method, the state is recomputed at that time by a Runge-Kutta step of
exactly that length, the new mode is classified, and integration restarts.
With ``variational`` the fundamental solution Phi (n x n, row-major after
the n states) is integrated alongside and jumps by the saltation matrix

    S = I + (F+ - F-) n^T / (n^T F-)

at every switch. The tableau is scipy's: :class:`scipy.integrate.RK45`
(coefficients only).

What a system provides
----------------------
A system is a module of numba functions (``nopython``, ``cache=True``) that
all read the same parameter vector ``p`` (:mod:`friction_arm.model.layout`).
With n states, G switching functions and M modes, it provides:

1. ``N_STATES`` (n) and ``REQUIRED_SIGN``, an int8 array (M, G): the sign
   that switching function k must keep in mode m (+1 or -1), 0 where mode m
   does not watch it. Leaving the required sign is an event.
2. ``rhs(mode, x, p, out)``: the vector field of ``mode`` at x, written into
   out[:n]. It must read x[:n] only and write out[:n] only (the integrator
   passes longer arrays, without slicing, on its hot path), and it must be
   smooth in x within the mode and defined a little beyond its region.
3. ``tangent(mode, y, p, out)``: the variational equation: y = [x, vec(Phi)]
   with Phi (n, n) row-major; writes vec(Df(x) Phi) into out[n:n + n*n]
   (Df the Jacobian of ``rhs`` in that mode) and leaves out[:n] alone.
4. ``guards(mode, x, p, out)``: the G switching functions at x into out[:G].
   They may depend on the mode (through the field's branch).
5. ``guard_grad(mode, x, p, k, out)``: the gradient of switching function k
   with respect to x in ``mode``, into out[:n] (for the saltation matrix).
6. ``classify(x, p, k, sign, prev, near)``: the mode at x just after function
   k (k < 0: none) was crossed to ``sign``; functions within ``near`` of zero
   keep the side mode ``prev`` required (prev < 0: none). It must return a
   mode whose required signs hold at x, or ``prev`` itself when none does
   (the integrator then stops with STUCK_AT_SWITCH).

numba caches only kernels that name their callees statically, so systems
are not passed as functions: each has a number here (``LOOP``, ``PLANT``;
and ``LOOP_WITH_EFFECTS``, the loop's kernel with the effect terms, which
:func:`integrate` picks when an effect slot is on) and the ``_rhs`` ...
``_classify`` dispatchers below are the one place that maps a number to its
module. A new system is a module with the six items above and its lines in
each dispatcher. The hot three (2-4) take a last argument ``with_effects``,
a constant here.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit
import numpy as np
from scipy.integrate import RK45

from ..model import layout, loop, plant

LOOP, PLANT = 0, 1
LOOP_WITH_EFFECTS = 2   # the loop's kernel with the effect terms (integrate picks it)
# what is integrated besides the state: nothing, Phi with saltation jumps, or
# Phi without them (wrong at switches; kept to show why the jumps matter)
STATE_ONLY, WITH_JACOBIAN, WITHOUT_SALTATION = 0, 1, 2
OK, TOO_MANY_EVENTS, STEP_TOO_SMALL, STUCK_AT_SWITCH, NOT_FINITE = range(5)
STATUS_MESSAGES = (
    'ok',
    'too many switching events',
    'step size fell below the floating-point resolution',
    'repeated switching at one instant (no consistent mode)',
    'the state became NaN or infinite',
)

_A = np.ascontiguousarray(RK45.A, dtype=np.float64)
_B = np.ascontiguousarray(RK45.B, dtype=np.float64)
_C = np.ascontiguousarray(RK45.C, dtype=np.float64)
_E = np.ascontiguousarray(RK45.E, dtype=np.float64)
_P = np.ascontiguousarray(RK45.P, dtype=np.float64)
_STAGES = 6
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERR_EXP = -1.0 / (RK45.error_estimator_order + 1)
_MAX_SAME_INSTANT = 16


def system_number(system: int, p) -> int:
    """
    Return the kernel for ``system`` (LOOP or PLANT) with parameters ``p``.

    This is LOOP_WITH_EFFECTS for the loop when an effect slot of ``p`` is on.
    """
    if system == LOOP and p[layout.EFFECTS:layout.EFFECTS + layout.EFFECT_SLOTS].any():
        return LOOP_WITH_EFFECTS
    return system


# The hot dispatchers pass with_effects as a constant, so that the nominal loop's kernel
# carries no effect code at all: a test on a parameter in memory there costs about 20 % of
# a field evaluation, and every variant inlined here makes the compiled step larger and
# slower, so the arm alone (one controller sample per call, where Python's overhead
# dominates) has one variant, with the effects.
@njit(cache=True, inline='always')
def _rhs(system, mode, x, p, out):
    if system == LOOP:
        loop.rhs(mode, x, p, out, False)
    elif system == LOOP_WITH_EFFECTS:
        loop.rhs(mode, x, p, out, True)
    else:
        plant.rhs(mode, x, p, out, True)


@njit(cache=True, inline='always')
def _tangent(system, mode, y, p, out):
    if system == LOOP:
        loop.tangent(mode, y, p, out, False)
    elif system == LOOP_WITH_EFFECTS:
        loop.tangent(mode, y, p, out, True)
    else:
        plant.tangent(mode, y, p, out, True)


@njit(cache=True, inline='always')
def _guards(system, mode, x, p, out):
    if system == LOOP:
        loop.guards(mode, x, p, out, False)
    elif system == LOOP_WITH_EFFECTS:
        loop.guards(mode, x, p, out, True)
    else:
        plant.guards(mode, x, p, out, True)


@njit(cache=True)
def _guard_grad(system, mode, x, p, k, out):
    if system == PLANT:
        plant.guard_grad(mode, x, p, k, out)
    else:
        loop.guard_grad(mode, x, p, k, out)


@njit(cache=True)
def _classify(system, x, p, k, sign, prev, near):
    if system == PLANT:
        return plant.classify(x, p, k, sign, prev, near)
    return loop.classify(x, p, k, sign, prev, near)


@njit(cache=True, inline='always')
def _field(system, mode, y, p, n, variational, out):
    """
    Evaluate the derivative of [x, vec(Phi)] in ``mode``.

    Only the first n entries are computed if not ``variational``. The model
    functions read and write only their own entries, so no slices (each a
    reference-counted view) are made on this hot path.
    """
    _rhs(system, mode, y, p, out)
    if variational:
        _tangent(system, mode, y, p, out)


# reassociation lets LLVM vectorise the stage sums; NaN and inf keep their IEEE meaning
@njit(cache=True, inline='always', fastmath={'reassoc', 'contract'})
def _combine(y, h, coef, K, count, out):
    """Set out = y + h * sum over j < count of coef[j] K[j]; all (m,) but K (stages, m)."""
    m = y.size
    for i in range(m):
        out[i] = 0.0
    for j in range(count):
        c = coef[j]
        for i in range(m):
            out[i] += c * K[j, i]
    for i in range(m):
        out[i] = y[i] + h * out[i]


@njit(cache=True, fastmath={'reassoc', 'contract'})
def _rk_step(system, mode, t, y, f, h, p, n, variational, K, y_new, tmp, stage):
    """
    One Dormand-Prince step of length h from (t, y) with f = field(y); K gets the stages.

    tmp and stage (m,) are scratch space.
    """
    m = y.size
    for i in range(m):
        K[0, i] = f[i]
    for s in range(1, _STAGES):
        _combine(y, h, _A[s], K, s, tmp)
        _field(system, mode, tmp, p, n, variational, stage)
        for i in range(m):
            K[s, i] = stage[i]
    _combine(y, h, _B, K, _STAGES, y_new)
    _field(system, mode, y_new, p, n, variational, stage)
    for i in range(m):
        K[_STAGES, i] = stage[i]


@njit(cache=True)
def _error_norm(K, h, y, y_new, rtol, atol, m):
    """RMS of the scaled error estimate over the first m components."""
    total = 0.0
    for i in range(m):
        err = 0.0
        for j in range(_STAGES + 1):
            err += K[j, i] * _E[j]
        scale = atol + max(abs(y[i]), abs(y_new[i])) * rtol
        total += (h * err / scale) ** 2
    return np.sqrt(total / m)


@njit(cache=True)
def _dense(y, K, h, theta, out, count):
    """
    Evaluate the continuous extension of the first ``count`` components at t_old + theta h.

    Here 0 <= theta <= 1; the result is written into out[:count].
    """
    for i in range(count):
        acc = 0.0
        for j in range(_STAGES + 1):
            q = 0.0
            power = theta
            for r in range(4):
                q += _P[j, r] * power
                power *= theta
            acc += K[j, i] * q
        out[i] = y[i] + h * acc


@njit(cache=True)
def _initial_step(system, mode, t, y, f, p, n, variational, rtol, atol, span):
    """Hairer's starting step, as scipy's select_initial_step."""
    scale = atol + np.abs(y[:n]) * rtol
    d0 = np.sqrt(np.mean((y[:n] / scale) ** 2))
    d1 = np.sqrt(np.mean((f[:n] / scale) ** 2))
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, span)
    y1 = y + h0 * f
    f1 = np.empty(y.size)
    _field(system, mode, y1, p, n, variational, f1)
    d2 = np.sqrt(np.mean(((f1[:n] - f[:n]) / scale) ** 2)) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (-_ERR_EXP)
    return min(100 * h0, h1, span)


@njit(cache=True)
def _guard_at(system, mode, k, y, K, h, theta, p, n, g, x):
    _dense(y, K, h, theta, x, n)
    _guards(system, mode, x, p, g)
    return g[k]


@njit(cache=True)
def _locate(system, mode, k, req, y, K, h, theta_end, p, n, g, x):
    """Fraction theta in (0, theta_end] of the step where guard k leaves sign ``req``."""
    a, b = 0.0, theta_end
    fa = _guard_at(system, mode, k, y, K, h, a, p, n, g, x) * req
    fb = _guard_at(system, mode, k, y, K, h, b, p, n, g, x) * req
    if fa <= 0.0:
        fa = 1e-300
    side = 0
    for _ in range(200):
        if (b - a) * abs(h) <= 1e-15 * max(1.0, abs(h)):
            break
        c = (a * fb - b * fa) / (fb - fa)
        if not (a < c < b):
            c = 0.5 * (a + b)
        fc = _guard_at(system, mode, k, y, K, h, c, p, n, g, x) * req
        if fc > 0.0:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        elif fc < 0.0:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            return c
    return b


@njit(cache=True)
def _refine(system, mode, k, req, t, y, f, h, theta0, fb, p, n, variational, atol, K, y_out, g,
            tmp, stage, K_x):
    """
    Event fraction theta by Illinois on exact Runge-Kutta steps of length theta h.

    The continuous extension is only 4th order, so its root can sit on the
    wrong side of a narrow band; here each trial point is a full step from
    (t, y) of the n states alone, starting from the extension's root theta0;
    fb < 0 is the signed value at the end of the whole step. On return y_out
    holds the state (and Phi) at the event and K the stages of that step;
    K_x (stages, n) is scratch space.
    """
    a, b = 0.0, 1.0
    fa = 1e-300
    c = theta0
    side = 0
    for _ in range(60):
        _rk_step(system, mode, t, y[:n], f[:n], c * h, p, n, STATE_ONLY, K_x, y_out[:n], tmp[:n],
                 stage[:n])
        _guards(system, mode, y_out, p, g)
        fc = g[k] * req
        if abs(fc) <= 1e-3 * atol or (b - a) * abs(h) <= 1e-15 * max(1.0, abs(t)):
            break
        if fc > 0.0:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        c = (a * fb - b * fa) / (fb - fa)
        if not (a < c < b):
            c = 0.5 * (a + b)
    if variational != STATE_ONLY:
        _rk_step(system, mode, t, y, f, c * h, p, n, variational, K, y_out, tmp, stage)
    return c


@njit(cache=True)
def _grow(arr, size):
    new = np.empty((max(2 * arr.shape[0], size),) + arr.shape[1:])
    new[: arr.shape[0]] = arr
    return new


@njit(cache=True)
def _apply_saltation(system, mode_old, mode_new, k, y, p, n):
    """
    Phi <- S Phi across guard k, in place on y = [x, vec(Phi)].

    S = I + (F+ - F-) n^T / (n^T F-) is a rank-one update, so S Phi is
    Phi + (F+ - F-) (n^T Phi) / (n^T F-), formed without building S.
    Where the field is continuous (F+ = F-) nothing changes.
    """
    f_minus = np.empty(n)
    f_plus = np.empty(n)
    grad = np.empty(n)
    _rhs(system, mode_old, y, p, f_minus)
    _rhs(system, mode_new, y, p, f_plus)
    _guard_grad(system, mode_old, y[:n], p, k, grad)
    denom = 0.0
    for i in range(n):
        denom += grad[i] * f_minus[i]
    if denom == 0.0:
        return
    for j in range(n):
        row = 0.0                       # (n^T Phi)_j
        for i in range(n):
            row += grad[i] * y[n + i * n + j]
        for i in range(n):
            y[n + i * n + j] += (f_plus[i] - f_minus[i]) * row / denom


@dataclass(frozen=True)
class Integration:
    """
    What :func:`integrate` returns.

    status: OK or the reason it stopped (STATUS_MESSAGES); t: the time reached
    [s]; y: [x, vec(Phi)] there ((n,) or (n + n*n,)); mode: the mode there;
    ts (k,), xs (k, n): the accepted step points and event points (when
    recorded); event_t (e,) and event_info (e, 3): the switching events,
    their time and (switching function, mode before, mode after);
    marker_t (z,), marker_x (z, n): the zero crossings of the marker
    component; n_steps: accepted steps.
    """

    status: int
    t: float
    y: np.ndarray
    mode: int
    ts: np.ndarray
    xs: np.ndarray
    event_t: np.ndarray
    event_info: np.ndarray
    marker_t: np.ndarray
    marker_x: np.ndarray
    n_steps: int

    @property
    def ok(self) -> bool:
        return self.status == OK

    @property
    def message(self) -> str:
        return STATUS_MESSAGES[self.status]


def integrate(system: int, x0, mode0: int, t0: float, t_end: float, p, required, rtol: float,
              atol: float, variational: int = STATE_ONLY, record: bool = False,
              max_events: int = 1_000_000, marker: int = -1) -> Integration:
    """
    Integrate ``system`` (LOOP or PLANT) from (t0, x0 (n,)) in ``mode0`` to t_end [s].

    ``p`` is the parameter vector, ``required`` the system's REQUIRED_SIGN;
    ``variational`` is STATE_ONLY, WITH_JACOBIAN or WITHOUT_SALTATION; the
    error is controlled on the n states only, Phi follows on the same steps.
    ``record``: keep the step points; ``max_events``: stop after that many
    switches; ``marker``: the component whose zero crossings are located
    (none if < 0).
    """
    return Integration(*_integrate(system_number(system, p), x0, mode0, t0, t_end, p, required,
                                   rtol, atol, variational, record, max_events, marker))


@njit(cache=True)
def _integrate(system, x0, mode0, t0, t_end, p, required, rtol, atol, variational,
               record, max_events, marker):
    """Run the compiled integration behind :func:`integrate`; return its fields as a tuple."""
    n = x0.size
    m = n + n * n if variational else n
    y = np.empty(m)
    y[:n] = x0
    if variational:
        y[n:] = np.eye(n).ravel()
    mode = mode0
    t = t0
    K = np.empty((_STAGES + 1, m))
    K_x = np.empty((_STAGES + 1, n))
    f = np.empty(m)
    y_new = np.empty(m)
    x = np.empty(m)
    tmp = np.empty(m)
    stage = np.empty(m)
    g = np.empty(required.shape[1])
    g_end = np.empty(required.shape[1])
    cap = 1024 if record else 1
    ts = np.empty(cap)
    xs = np.empty((cap, n))
    n_rec = 0
    ev_t = np.empty(64)
    ev_i = np.empty((64, 3), dtype=np.int64)
    n_ev = 0
    mk_t = np.empty(64)
    mk_x = np.empty((64, n))
    n_mk = 0
    if record:
        ts[0] = t
        xs[0] = y[:n]
        n_rec = 1
    status = OK
    n_steps = 0
    same_instant = 0
    _field(system, mode, y, p, n, variational, f)
    h = (_initial_step(system, mode, t, y, f, p, n, variational, rtol, atol, t_end - t)
         if t_end > t else 0.0)
    while t < t_end:
        rejected = False
        while True:
            min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
            if h < min_step:
                status = STEP_TOO_SMALL
                break
            t_new = t + h
            if t_new >= t_end:
                t_new = t_end
            h = t_new - t
            _rk_step(system, mode, t, y, f, h, p, n, variational, K, y_new, tmp, stage)
            err = _error_norm(K, h, y, y_new, rtol, atol, n)
            if not np.isfinite(err):
                err = 1e10
            if err < 1.0:
                factor = _MAX_FACTOR if err == 0.0 else min(_MAX_FACTOR, _SAFETY * err ** _ERR_EXP)
                if rejected:
                    factor = min(1.0, factor)
                h_next = h * factor
                break
            h *= max(_MIN_FACTOR, _SAFETY * err ** _ERR_EXP)
            rejected = True
        if status != OK:
            break
        n_steps += 1
        # the earliest switching function that left its required sign
        _guards(system, mode, y_new, p, g_end)
        k_hit = -1
        theta_hit = 1.0
        for k in range(g.size):
            req = required[mode, k]
            if req != 0 and g_end[k] * req < 0.0:
                theta = _locate(system, mode, k, req, y, K, h, theta_hit, p, n, g, x)
                if k_hit < 0 or theta < theta_hit:
                    k_hit, theta_hit = k, theta
        # zero crossings of the marker component within the part of the step kept
        if marker >= 0:
            if k_hit >= 0:
                _dense(y, K, h, theta_hit, x, n)
                end_value = x[marker]
            else:
                end_value = y_new[marker]
            if (y[marker] > 0.0) != (end_value > 0.0):
                a, b = 0.0, theta_hit
                fa = y[marker]
                for _ in range(100):
                    c = 0.5 * (a + b)
                    _dense(y, K, h, c, x, n)
                    if (x[marker] > 0.0) == (fa > 0.0):
                        a = c
                    else:
                        b = c
                    if (b - a) * h <= 1e-15 * max(1.0, abs(t)):
                        break
                if n_mk == mk_t.size:
                    mk_t = _grow(mk_t, n_mk + 1)
                    mk_x = _grow(mk_x, n_mk + 1)
                _dense(y, K, h, b, x, n)
                mk_t[n_mk] = t + b * h
                mk_x[n_mk] = x[:n]
                n_mk += 1
        if k_hit >= 0:
            if theta_hit > 0.0:
                req = required[mode, k_hit]
                theta_hit = _refine(system, mode, k_hit, req, t, y, f, h, theta_hit,
                                    g_end[k_hit] * req, p, n, variational, atol, K, y_new, g,
                                    tmp, stage, K_x)
                t_new = t + theta_hit * h
                same_instant = 0
            else:
                y_new[:] = y
                t_new = t
                same_instant += 1
            new_mode = _classify(system, y_new[:n], p, k_hit, -required[mode, k_hit], mode, atol)
            if variational == WITH_JACOBIAN:
                _apply_saltation(system, mode, new_mode, k_hit, y_new, p, n)
            if n_ev == ev_t.size:
                ev_t = _grow(ev_t, n_ev + 1)
                new_i = np.empty((2 * ev_i.shape[0], 3), dtype=np.int64)
                new_i[: ev_i.shape[0]] = ev_i
                ev_i = new_i
            ev_t[n_ev] = t_new
            ev_i[n_ev, 0] = k_hit
            ev_i[n_ev, 1] = mode
            ev_i[n_ev, 2] = new_mode
            n_ev += 1
            if new_mode == mode or same_instant > _MAX_SAME_INSTANT:
                status = STUCK_AT_SWITCH
            mode = new_mode
            h_next = max(min(h_next, h), 1e-3 * h)
        t = t_new
        y[:] = y_new
        for i in range(n):
            if not np.isfinite(y[i]):
                status = NOT_FINITE
        if record:
            if n_rec == ts.size:
                ts = _grow(ts, n_rec + 1)
                xs = _grow(xs, n_rec + 1)
            ts[n_rec] = t
            xs[n_rec] = y[:n]
            n_rec += 1
        if status != OK:
            break
        if n_ev > max_events:
            status = TOO_MANY_EVENTS
            break
        if k_hit >= 0:
            _field(system, mode, y, p, n, variational, f)
        else:
            for i in range(m):
                f[i] = K[_STAGES, i]     # first same as last
        h = h_next
    return (status, t, y, mode, ts[:n_rec], xs[:n_rec], ev_t[:n_ev], ev_i[:n_ev],
            mk_t[:n_mk], mk_x[:n_mk], n_steps)
