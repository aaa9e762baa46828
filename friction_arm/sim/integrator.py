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
A system is a module of functions that kernels compile into themselves
(:mod:`friction_arm.model.jit`), all reading the same parameter vector
``p`` (:mod:`friction_arm.model.layout`). With n states, G switching
functions and M modes, it provides:

1. ``N_STATES`` (n) and ``REQUIRED_SIGN``, an int8 array (M, G): the sign
   that switching function k must keep in mode m (+1 or -1), 0 where mode m
   does not watch it. Leaving the required sign is an event.
2. ``rhs(mode, t, x, p, out, with_effects)``: the vector field of ``mode`` at
   time t [s] and state x, written into out[:n]. It must read x[:n] only and
   write out[:n] only (the integrator passes longer arrays, without slicing,
   on its hot path), and it must be smooth in x within the mode and defined a
   little beyond its region.
3. ``tangent(mode, y, p, out, with_effects)``: the variational equation:
   y = [x, vec(Phi)] with Phi (n, n) row-major; writes vec(Df(x) Phi) into
   out[n:n + n*n] (Df the Jacobian of ``rhs`` in that mode) and leaves
   out[:n] alone.
4. ``guards(mode, t, x, p, out, with_effects)``: the G switching functions at
   (t, x) into out[:G]. They may depend on the mode (through the field's branch).
5. ``guard_grad(mode, x, p, k, out)``: the gradient of switching function k
   with respect to x in ``mode``, into out[:n] (for the saltation matrix).
6. ``classify(t, x, p, k, sign, prev, near)``: the mode at (t, x) just after function
   k (k < 0: none) was crossed to ``sign``; functions within ``near`` of zero
   keep the side mode ``prev`` required (prev < 0: none). It must return a
   mode whose required signs hold at x, or ``prev`` itself when none does
   (the integrator then stops with STUCK_AT_SWITCH).

``with_effects`` is False when every effect slot of ``p`` is zero: the
system may then skip the effect terms (they are zero). The integrator sets
it once per run.

The field and the switching functions may depend on time; the Jacobian and
the gradients are taken at a fixed time. The saltation matrix below assumes
switching functions that do not move in time (dh/dt = 0), which holds for
the arm alone and for the loop at a held set point, the only runs the
package integrates the Jacobian for (:mod:`friction_arm.model.loop`).

How systems are compiled
------------------------
Each system has a number (``LOOP``, ``PLANT``) and a kernel of its own:
:func:`integrate` runs ``_integrate_loop``, the arm's sample
:func:`step_plant`. Each passes its number to :func:`_integrate` as a
constant, and the number stays a constant (a literal) through every helper
that needs it (:func:`_per_system`, or compiled in place: :func:`_inlined`),
so that the calls ``_rhs`` ... ``_classify`` resolve to that system's
functions while the code is typed (:func:`_module`). A kernel therefore
holds the code of its own system only: ``simulate`` compiles no arm-alone
stepper, and the plant node no closed loop. A new system is a module with
the six items above, its entry in ``_SYSTEMS`` and a kernel that calls
:func:`_integrate` with its number.

``benchmarks/cold_start.py`` measures what each kernel costs to compile, to
load from the cache and to run.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from numba import njit, types
from numba.core.errors import TypingError
from numba.extending import overload, register_jitable
import numpy as np
from scipy.integrate import RK45

from ..model import effects, layout, loop, plant
from ..model.jit import allocating, jitable, kernel, NO_REFCOUNTS, OPTIONS

LOOP, PLANT = 0, 1
_SYSTEMS = (loop, plant)          # the module of each system number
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
MAX_PLANT_EVENTS = 10_000         # switches within one sample of the arm alone

_A = np.ascontiguousarray(RK45.A, dtype=np.float64)
_C = np.ascontiguousarray(RK45.C, dtype=np.float64)
_B = np.ascontiguousarray(RK45.B, dtype=np.float64)
_E = np.ascontiguousarray(RK45.E, dtype=np.float64)
_P = np.ascontiguousarray(RK45.P, dtype=np.float64)
_STAGES = 6
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERR_EXP = -1.0 / (RK45.error_estimator_order + 1)
_MAX_SAME_INSTANT = 16


def _per_system(function):
    """
    Compile ``function`` into its callers once per system, without reference counting.

    A :func:`~friction_arm.model.jit.jitable` that keeps literal arguments, so
    that the system number reaches the calls inside.
    """
    overload(function, prefer_literal=True, strict=False,
             jit_options=NO_REFCOUNTS)(lambda *args: function)
    return function


def _inlined(function):
    """
    Compile ``function`` inside its callers (numba's ``inline='always'``), typed in place.

    For the parts each kernel runs from one place (its body, the initial step,
    the event location, the saltation jump) and the two calls of ``_field``:
    typed once more for each caller, they need no library of their own.
    """
    return njit(inline='always', **OPTIONS)(function)


def _module(system):
    """
    Return the module of system number ``system``, a literal of the code being compiled.

    The calls below (``_rhs`` ... ``_classify``) compile to a direct call of
    that system's function, and the other systems' functions are not
    compiled. Only ``classify`` creates arrays and counts references.
    """
    if not isinstance(system, types.IntegerLiteral):
        raise TypingError('the system number must be a compile-time constant')
    return _SYSTEMS[system.literal_value]


_RESOLVE = {'prefer_literal': True, 'jit_options': NO_REFCOUNTS}


def _rhs(system, mode, t, x, p, out, with_effects):
    """``rhs`` of ``system`` (compiled code only, see :func:`_module`)."""


@overload(_rhs, **_RESOLVE)
def _rhs_of(system, mode, t, x, p, out, with_effects):
    rhs = _module(system).rhs
    return lambda system, mode, t, x, p, out, with_effects: rhs(mode, t, x, p, out, with_effects)


def _tangent(system, mode, y, p, out, with_effects):
    """``tangent`` of ``system`` (compiled code only, see :func:`_module`)."""


@overload(_tangent, **_RESOLVE)
def _tangent_of(system, mode, y, p, out, with_effects):
    tangent = _module(system).tangent
    return lambda system, mode, y, p, out, with_effects: tangent(mode, y, p, out, with_effects)


def _guards(system, mode, t, x, p, out, with_effects):
    """``guards`` of ``system`` (compiled code only, see :func:`_module`)."""


@overload(_guards, **_RESOLVE)
def _guards_of(system, mode, t, x, p, out, with_effects):
    guards = _module(system).guards
    return lambda system, mode, t, x, p, out, with_effects: guards(mode, t, x, p, out,
                                                                   with_effects)


def _guard_grad(system, mode, x, p, k, out):
    """``guard_grad`` of ``system`` (compiled code only, see :func:`_module`)."""


@overload(_guard_grad, **_RESOLVE)
def _guard_grad_of(system, mode, x, p, k, out):
    guard_grad = _module(system).guard_grad
    return lambda system, mode, x, p, k, out: guard_grad(mode, x, p, k, out)


def _classify(system, t, x, p, k, sign, prev, near):
    """``classify`` of ``system`` (compiled code only, see :func:`_module`)."""


@overload(_classify, **{**_RESOLVE, 'jit_options': OPTIONS})
def _classify_of(system, t, x, p, k, sign, prev, near):
    classify = _module(system).classify
    return lambda system, t, x, p, k, sign, prev, near: classify(t, x, p, k, sign, prev, near)


@_inlined
def _field(system, mode, t, y, p, n, variational, with_effects, out):
    """
    Evaluate the derivative of [x, vec(Phi)] in ``mode`` at time t.

    Only the first n entries are computed if not ``variational``. The model
    functions read and write only their own entries, so no slices (each a
    reference-counted view) are made on this hot path.
    """
    _rhs(system, mode, t, y, p, out, with_effects)
    if variational:
        _tangent(system, mode, y, p, out, with_effects)


# reassociation lets LLVM vectorise the stage sums; NaN and inf keep their IEEE meaning
@register_jitable(**NO_REFCOUNTS, fastmath={'reassoc', 'contract'})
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


@_per_system
def _rk_step(system, mode, t, y, f, h, p, n, variational, with_effects, K, y_new, tmp, stage):
    """
    One Dormand-Prince step of length h from (t, y) with f = field(t, y); K gets the stages.

    tmp and stage (m,) are scratch space.
    """
    m = y.size
    for i in range(m):
        K[0, i] = f[i]
    for s in range(1, _STAGES):
        _combine(y, h, _A[s], K, s, tmp)
        _field(system, mode, t + _C[s] * h, tmp, p, n, variational, with_effects, stage)
        for i in range(m):
            K[s, i] = stage[i]
    _combine(y, h, _B, K, _STAGES, y_new)
    _field(system, mode, t + h, y_new, p, n, variational, with_effects, stage)
    for i in range(m):
        K[_STAGES, i] = stage[i]


@jitable
def _error_norm(K, h, y, y_new, rtol, atol, m):
    """RMS of the scaled error estimate over the first m components."""
    total = 0.0
    for i in range(m):
        err = 0.0
        for j in range(_STAGES + 1):
            err += K[j, i] * _E[j]
        scale = atol + max(abs(y[i]), abs(y_new[i])) * rtol
        total += (h * err / scale) ** 2
    return math.sqrt(total / m)


@jitable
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


@jitable
def _rms_scaled(a, y, n, rtol, atol):
    """RMS over the first n components of a / (atol + |y| rtol)."""
    total = 0.0
    for i in range(n):
        total += (a[i] / (atol + abs(y[i]) * rtol)) ** 2
    return math.sqrt(total / n)


@_inlined
def _initial_step(system, mode, t, y, f, p, n, variational, with_effects, rtol, atol, span):
    """Hairer's starting step, as scipy's select_initial_step."""
    d0 = _rms_scaled(y, y, n, rtol, atol)
    d1 = _rms_scaled(f, y, n, rtol, atol)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, span)
    y1 = np.empty(y.size)
    for i in range(y.size):
        y1[i] = y[i] + h0 * f[i]
    f1 = np.empty(y.size)
    _field(system, mode, t + h0, y1, p, n, variational, with_effects, f1)
    for i in range(n):
        f1[i] -= f[i]
    d2 = _rms_scaled(f1, y, n, rtol, atol) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (-_ERR_EXP)
    return min(100 * h0, h1, span)


@_per_system
def _guard_at(system, mode, k, t, y, K, h, theta, p, n, with_effects, g, x):
    """
    Return switching function k at fraction theta of the step from (t, y).

    g, x (m,): scratch space.
    """
    _dense(y, K, h, theta, x, n)
    _guards(system, mode, t + theta * h, x, p, g, with_effects)
    return g[k]


@_inlined
def _locate(system, mode, k, req, t, y, K, h, theta_end, p, n, with_effects, g, x):
    """Fraction theta in (0, theta_end] of the step where guard k leaves sign ``req``."""
    a, b = 0.0, theta_end
    fa = _guard_at(system, mode, k, t, y, K, h, a, p, n, with_effects, g, x) * req
    fb = _guard_at(system, mode, k, t, y, K, h, b, p, n, with_effects, g, x) * req
    if fa <= 0.0:
        fa = 1e-300
    side = 0
    for _ in range(200):
        if (b - a) * abs(h) <= 1e-15 * max(1.0, abs(h)):
            break
        c = (a * fb - b * fa) / (fb - fa)
        if not (a < c < b):
            c = 0.5 * (a + b)
        fc = _guard_at(system, mode, k, t, y, K, h, c, p, n, with_effects, g, x) * req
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


@_inlined
def _refine(system, mode, k, req, t, y, f, h, theta0, fb, p, n, variational, with_effects, atol,
            K, y_out, g, tmp, stage, K_x):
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
    state_only = np.int64(STATE_ONLY)     # no literal: the one _rk_step serves both calls
    for _ in range(60):
        _rk_step(system, mode, t, y[:n], f[:n], c * h, p, n, state_only, with_effects, K_x,
                 y_out[:n], tmp[:n], stage[:n])
        _guards(system, mode, t + c * h, y_out, p, g, with_effects)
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
        _rk_step(system, mode, t, y, f, c * h, p, n, variational, with_effects, K, y_out, tmp,
                 stage)
    return c


@allocating
def _row(table, count):
    """
    Return ``table`` (rows, columns) with room for row ``count``: itself, or a copy twice as long.

    The rows before ``count`` are kept.
    """
    if count < table.shape[0]:
        return table
    grown = np.empty((2 * table.shape[0], table.shape[1]))
    for i in range(count):
        for j in range(table.shape[1]):
            grown[i, j] = table[i, j]
    return grown


@_inlined
def _apply_saltation(system, mode_old, mode_new, k, t, y, p, n, with_effects):
    """
    Phi <- S Phi across guard k at time t, in place on y = [x, vec(Phi)].

    S = I + (F+ - F-) n^T / (n^T F-) is a rank-one update, so S Phi is
    Phi + (F+ - F-) (n^T Phi) / (n^T F-), formed without building S.
    Where the field is continuous (F+ = F-) nothing changes.
    """
    f_minus = np.empty(n)
    f_plus = np.empty(n)
    grad = np.empty(n)
    _rhs(system, mode_old, t, y, p, f_minus, with_effects)
    _rhs(system, mode_new, t, y, p, f_plus, with_effects)
    _guard_grad(system, mode_old, y, p, k, grad)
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


def integrate(x0, mode0: int, t0: float, t_end: float, p, rtol: float, atol: float,
              variational: int = STATE_ONLY, record: bool = False,
              max_events: int = 1_000_000, marker: int = -1) -> Integration:
    """
    Integrate the closed loop (:mod:`friction_arm.model.loop`) from (t0, x0 (4,)) to t_end [s].

    ``mode0`` is the mode at x0 (< 0: classified there), ``p`` the parameter
    vector; ``variational`` is STATE_ONLY, WITH_JACOBIAN or
    WITHOUT_SALTATION; the error is controlled on the n states only, Phi
    follows on the same steps. ``record``: keep the step points;
    ``max_events``: stop after that many switches; ``marker``: the
    component whose zero crossings are located (none if < 0).
    """
    status, t, y, mode, records, events, markers, n_steps = _integrate_loop(
        np.asarray(x0, dtype=np.float64), int(mode0), float(t0), float(t_end), p, float(rtol),
        float(atol), int(variational), bool(record), int(max_events), int(marker))
    column = np.ascontiguousarray
    return Integration(status, t, y, mode, column(records[:, 0]), column(records[:, 1:]),
                       column(events[:, 0]), events[:, 1:].astype(np.int64),
                       column(markers[:, 0]), column(markers[:, 1:]), n_steps)


@kernel
def _integrate_loop(x0, mode0, t0, t_end, p, rtol, atol, variational, record, max_events, marker):
    """Run :func:`_integrate` compiled for the loop (the kernel of :func:`integrate`)."""
    return _integrate(LOOP, loop.REQUIRED_SIGN, x0, mode0, t0, t_end, p, rtol, atol, variational,
                      record, max_events, marker)


@kernel
def step_plant(x, mode, u, dt, p, tol):
    """
    Advance the arm alone (:mod:`friction_arm.model.plant`) by one sample, in place.

    x (2,): [x1 (rad), x2 (rad/s)], integrated over dt [s] under the torque u
    [N m] held (written into p[layout.U]) at tolerance ``tol``. ``mode`` is
    the friction branch at the end of the sample before (< 0: none): at a
    band edge it stays, inside the band the new torque decides. Return
    (status, the branch at the end, the switches within the sample).
    """
    p[layout.U] = u
    start = _classify(PLANT, 0.0, x, p, np.int64(-1), 0.0, mode, tol if mode >= 0 else 0.0)
    status, _, y, end, _, events, _, _ = _integrate(
        PLANT, plant.REQUIRED_SIGN, x, start, 0.0, dt, p, tol, tol, STATE_ONLY, False,
        MAX_PLANT_EVENTS, -1)
    for i in range(x.size):
        x[i] = y[i]
    return status, end, events.shape[0]


@_inlined
def _integrate(system, required, x0, mode0, t0, t_end, p, rtol, atol, variational, record,
               max_events, marker):
    """
    Integrate ``system`` (a literal, see the module docstring).

    ``required`` is the system's REQUIRED_SIGN. Return (status, t, y, mode,
    records, events, markers, n_steps), the tables as :func:`integrate` splits
    them into the fields of :class:`Integration`.
    """
    n = x0.size
    m = n + n * n if variational else n
    with_effects = effects.any_on(p)
    y = np.empty(m)
    for i in range(m):
        y[i] = x0[i] if i < n else (1.0 if (i - n) % (n + 1) == 0 else 0.0)   # [x0, vec(I)]
    t = t0
    mode = mode0 if mode0 >= 0 else _classify(system, t, y, p, np.int64(-1), 0.0, np.int64(-1),
                                              0.0)
    K = np.empty((_STAGES + 1, m))
    K_x = np.empty((_STAGES + 1, n))
    f = np.empty(m)
    y_new = np.empty(m)
    x = np.empty(m)
    tmp = np.empty(m)
    stage = np.empty(m)
    g = np.empty(required.shape[1])
    g_end = np.empty(required.shape[1])
    # rows [t, x] of the recorded points and of the marker's zero crossings, and
    # [t, switching function, mode before, mode after] of the events
    records = np.empty((1024 if record else 1, 1 + n))
    markers = np.empty((64, 1 + n))
    events = np.empty((64, 4))
    n_rec = n_mk = n_ev = 0
    if record:
        records[0, 0] = t
        for i in range(n):
            records[0, 1 + i] = y[i]
        n_rec = 1
    status = OK
    n_steps = 0
    same_instant = 0
    _field(system, mode, t, y, p, n, variational, with_effects, f)
    h = (_initial_step(system, mode, t, y, f, p, n, variational, with_effects, rtol, atol,
                       t_end - t) if t_end > t else 0.0)
    h_next = h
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
            _rk_step(system, mode, t, y, f, h, p, n, variational, with_effects, K, y_new, tmp,
                     stage)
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
        # the earliest switching function that left its required sign (np.int64: no literal
        # -1, for which numba would compile the helpers it is passed to once more)
        _guards(system, mode, t_new, y_new, p, g_end, with_effects)
        k_hit = np.int64(-1)
        theta_hit = 1.0
        for k in range(g.size):
            req = required[mode, k]
            if req != 0 and g_end[k] * req < 0.0:
                theta = _locate(system, mode, k, req, t, y, K, h, theta_hit, p, n, with_effects,
                                g, x)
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
                markers = _row(markers, n_mk)
                _dense(y, K, h, b, x, n)
                markers[n_mk, 0] = t + b * h
                for i in range(n):
                    markers[n_mk, 1 + i] = x[i]
                n_mk += 1
        if k_hit >= 0:
            if theta_hit > 0.0:
                req = required[mode, k_hit]
                theta_hit = _refine(system, mode, k_hit, req, t, y, f, h, theta_hit,
                                    g_end[k_hit] * req, p, n, variational, with_effects, atol,
                                    K, y_new, g, tmp, stage, K_x)
                t_new = t + theta_hit * h
                same_instant = 0
            else:
                for i in range(m):
                    y_new[i] = y[i]
                t_new = t
                same_instant += 1
            new_mode = _classify(system, t_new, y_new, p, k_hit, -float(required[mode, k_hit]),
                                 mode, atol)
            if variational == WITH_JACOBIAN:
                _apply_saltation(system, mode, new_mode, k_hit, t_new, y_new, p, n, with_effects)
            events = _row(events, n_ev)
            events[n_ev, 0] = t_new
            events[n_ev, 1] = k_hit
            events[n_ev, 2] = mode
            events[n_ev, 3] = new_mode
            n_ev += 1
            if new_mode == mode or same_instant > _MAX_SAME_INSTANT:
                status = STUCK_AT_SWITCH
            mode = new_mode
            h_next = max(min(h_next, h), 1e-3 * h)
        t = t_new
        for i in range(m):
            y[i] = y_new[i]
        for i in range(n):
            if not np.isfinite(y[i]):
                status = NOT_FINITE
        if record:
            records = _row(records, n_rec)
            records[n_rec, 0] = t
            for i in range(n):
                records[n_rec, 1 + i] = y[i]
            n_rec += 1
        if status != OK:
            break
        if n_ev > max_events:
            status = TOO_MANY_EVENTS
            break
        if k_hit >= 0:
            _field(system, mode, t, y, p, n, variational, with_effects, f)
        else:
            for i in range(m):
                f[i] = K[_STAGES, i]     # first same as last
        h = h_next
    return status, t, y, mode, records[:n_rec], events[:n_ev], markers[:n_mk], n_steps
