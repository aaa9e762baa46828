"""
Another simulator of the arm, written apart from the package's: the gap workflow's test oracle.

The gap workflow must not be tuned to the quirks of the package's own plant node
and discrete controller, so ``test_gap`` also explains bags of this simulator.
It shares no code with ``friction_arm.sim`` or the model kernels: the arm
(switch law with stick band, Stribeck curve) closed by a CONTINUOUS-TIME
observer-based controller with switch-law compensation on the estimated
velocity. State z = [x1, x2, xh1, xh2]; arm and observer are integrated
together by scipy's solve_ivp (DOP853) with a terminal event at every switch of
the arm's friction mode and of the compensation's. The controller sees the
continuous angle plus noise n_k held over each sample interval [t_k, t_k+1)
(the n_k that enters the logged sample before quantisation). The hidden
effects, each in its own form: a torque offset; an unbalance whose heavy side
hangs at an angle (its rest angle ``heavy``); both friction levels per
direction; the Stribeck curve's shape exponent; cogging and a friction that
binds over the angle (each a wave number and an angle where it peaks); an
amplifier that saturates; and one the package has no model for, a base that
shakes (a torque sinusoidal in time). The controller regulates to a reference
of its own making (:func:`steps_and_ramps`: holds, steps and ramps;
:func:`splines`: cubic pieces), ubar = N
(xhat - x_d(t)); integration restarts where the reference jumps or kinks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np
from scipy.integrate import solve_ivp


@dataclass
class Arm:
    J: float = 0.026
    D: float = 0.071
    Fc: float = 0.4195
    Fs: float = 0.5005
    vs: float = 0.15
    eta: float = 1e-5
    offset: float = 0.0          # N m added to the command
    gravity: float = 0.0         # unbalance torque -gravity*sin(x1 - heavy)
    heavy: float = 0.0           # rad: where the unbalance hangs at rest (gravity > 0)
    dFc_neg: float = 0.0         # Coulomb level for v < 0 is Fc + dFc_neg
    dFs_neg: float = 0.0         # static level for v < 0 is Fs + dFs_neg
    delta: float = 2.0           # shape of the Stribeck curve: exp(-|v/vs|^delta)
    cog: tuple = (0.0, 1.0, 0.0)     # (N m, 1/rad, rad): a cos(k (x1 - peak))
    bind: tuple = (0.0, 1.0, 0.0)    # (-, 1/rad, rad): levels times 1 + b cos(k (x1 - peak))
    saturation: float = math.inf     # N m: the amplifier delivers at most this torque
    shake: tuple = (0.0, 1.0)        # (N m, Hz): a torque a sin(2 pi f t) from the base

    def binding(self, x1):
        b, k, peak = self.bind
        return 1.0 + b * math.cos(k * (x1 - peak))

    def levels(self, x1, positive):
        """(Coulomb, static) level [N m] at angle x1 for slip of that sign."""
        m = self.binding(x1)
        if positive:
            return m * self.Fc, m * self.Fs
        return m * (self.Fc + self.dFc_neg), m * (self.Fs + self.dFs_neg)

    def g(self, x1, v, positive):
        fc, fs = self.levels(x1, positive)
        return fc + (fs - fc) * math.exp(-abs(v / self.vs) ** self.delta)

    def g_pos(self, v):
        """Return the design model's curve (no effects) at velocity v."""
        return self.g(0.0, v, True)

    def load(self, t, x1):
        """Return the torque [N m] of offset, unbalance, cogging and the shaking base."""
        a, k, peak = self.cog
        return (self.offset - self.gravity * math.sin(x1 - self.heavy)
                + a * math.cos(k * (x1 - peak))
                + self.shake[0] * math.sin(2 * math.pi * self.shake[1] * t))


def steps_and_ramps(rows):
    """
    Return (x_d, knots) of a reference through rows (t [s], y [rad]) joined by straight lines.

    x_d(t) = (y_d, dy_d/dt); before the first row it holds the first y, after
    the last the last y; a time given twice is a step to the second y.
    knots: the rows' times, where x_d jumps or kinks.
    """
    rows = [(float(t), float(y)) for t, y in rows]

    def x_d(t):
        if t < rows[0][0]:
            return rows[0][1], 0.0
        for (ta, ya), (tb, yb) in zip(rows, rows[1:]):
            if ta <= t < tb:
                return ya + (yb - ya) * (t - ta) / (tb - ta), (yb - ya) / (tb - ta)
        return rows[-1][1], 0.0
    return x_d, tuple(sorted({t for t, _ in rows}))


def splines(rows):
    """
    Return (x_d, knots) of a reference through rows (t [s], y [rad], v [rad/s]): cubic splines.

    Between two rows the Hermite cubic with their positions and velocities, in its
    basis form; before the first row its y held, after the last its y held.
    """
    rows = [tuple(float(c) for c in row) for row in rows]

    def x_d(t):
        if t < rows[0][0]:
            return rows[0][1], 0.0
        for (ta, ya, va), (tb, yb, vb) in zip(rows, rows[1:]):
            if ta <= t < tb:
                h = tb - ta
                u = (t - ta) / h
                y = ((2 * u ** 3 - 3 * u ** 2 + 1) * ya + (u ** 3 - 2 * u ** 2 + u) * h * va
                     + (-2 * u ** 3 + 3 * u ** 2) * yb + (u ** 3 - u ** 2) * h * vb)
                v = ((6 * u ** 2 - 6 * u) * ya / h + (3 * u ** 2 - 4 * u + 1) * va
                     + (-6 * u ** 2 + 6 * u) * yb / h + (3 * u ** 2 - 2 * u) * vb)
                return y, v
        return rows[-1][1], 0.0
    return x_d, tuple(row[0] for row in rows)


def _origin(t):
    return 0.0, 0.0


@dataclass
class Ctrl:
    N: tuple
    L: tuple
    model: Arm = field(default_factory=Arm)     # design model (no effects)
    reference: object = _origin                 # t -> (y_d [rad], dy_d/dt [rad/s])
    knots: tuple = ()                           # s: where the reference jumps or kinks


# arm modes: 'p' slip+, 'm' slip-, 's' stick, 'B' break+, 'b' break-
# comp modes: 'p' slip+, 'm' slip-, 's' band (fhat = ubar), 'B' band, fhat=+Fs, 'b' band, fhat=-Fs


class Loop:
    def __init__(self, arm: Arm, ctrl: Ctrl, rtol=1e-10, atol=1e-12, max_step=np.inf):
        self.a, self.c = arm, ctrl
        self.rtol, self.atol, self.max_step = rtol, atol, max_step

    # ---- pieces of the law -------------------------------------------------
    def ubar(self, z, t):
        n1, n2 = self.c.N
        y_d, v_d = self.c.reference(t)
        return n1 * (z[2] - y_d) + n2 * (z[3] - v_d)

    def fhat(self, z, cm, t):
        m = self.c.model
        if cm == 'p':
            return m.g_pos(z[3])
        if cm == 'm':
            return -m.g_pos(-z[3])
        if cm == 's':
            return self.ubar(z, t)
        return m.Fs if cm == 'B' else -m.Fs

    def u(self, z, cm, t):
        return self.ubar(z, t) + self.fhat(z, cm, t)

    def w(self, z, cm, t):
        a = self.a
        return min(max(self.u(z, cm, t), -a.saturation), a.saturation) + a.load(t, z[0])

    def friction(self, z, w, am):
        a = self.a
        if am == 'p':
            return a.g(z[0], z[1], True)
        if am == 'm':
            return -a.g(z[0], z[1], False)
        if am == 's':
            return w
        return a.levels(z[0], True)[1] if am == 'B' else -a.levels(z[0], False)[1]

    def rhs(self, t, z, am, cm, noise):
        a, m = self.a, self.c.model
        l1, l2 = self.c.L
        w = self.w(z, cm, t)
        f = self.friction(z, w, am)
        e = z[0] + noise - z[2]
        return [z[1], (w - a.D * z[1] - f) / a.J,
                z[3] + l1 * e, (self.ubar(z, t) - m.D * z[3]) / m.J + l2 * e]

    # ---- classification ----------------------------------------------------
    def arm_band_mode(self, w, x1):
        up, down = self.a.levels(x1, True)[1], self.a.levels(x1, False)[1]
        return 'B' if w > up else ('b' if w < -down else 's')

    def comp_band_mode(self, ub):
        Fs = self.c.model.Fs
        return 'B' if ub > Fs else ('b' if ub < -Fs else 's')

    def classify(self, z, t=0.0):
        eta_c = self.c.model.eta
        if z[3] > eta_c:
            cm = 'p'
        elif z[3] < -eta_c:
            cm = 'm'
        else:
            cm = self.comp_band_mode(self.ubar(z, t))
        eta = self.a.eta
        if z[1] > eta:
            am = 'p'
        elif z[1] < -eta:
            am = 'm'
        else:
            am = self.arm_band_mode(self.w(z, cm, t), z[0])
        return am, cm

    # ---- events: (function, direction, transition) --------------------------
    def events(self, am, cm):
        a, m = self.a, self.c.model

        def up(z):
            return a.levels(z[0], True)[1]

        def down(z):
            return a.levels(z[0], False)[1]
        ev = []
        if am == 'p':
            ev.append((lambda z: z[1] - a.eta, -1, ('arm', 'band')))
        elif am == 'm':
            ev.append((lambda z: z[1] + a.eta, +1, ('arm', 'band')))
        else:
            ev.append((lambda z: z[1] - a.eta, +1, ('arm', 'p')))
            ev.append((lambda z: z[1] + a.eta, -1, ('arm', 'm')))
            if am == 's':
                ev.append((lambda z, t: self.w(z, cm, t) - up(z), +1, ('arm', 'B')))
                ev.append((lambda z, t: self.w(z, cm, t) + down(z), -1, ('arm', 'b')))
            elif am == 'B':
                ev.append((lambda z, t: self.w(z, cm, t) - up(z), -1, ('arm', 's')))
            else:
                ev.append((lambda z, t: self.w(z, cm, t) + down(z), +1, ('arm', 's')))
        if cm == 'p':
            ev.append((lambda z: z[3] - m.eta, -1, ('comp', 'band')))
        elif cm == 'm':
            ev.append((lambda z: z[3] + m.eta, +1, ('comp', 'band')))
        else:
            ev.append((lambda z: z[3] - m.eta, +1, ('comp', 'p')))
            ev.append((lambda z: z[3] + m.eta, -1, ('comp', 'm')))
            if cm == 's':
                ev.append((lambda z, t: self.ubar(z, t) - m.Fs, +1, ('comp', 'B')))
                ev.append((lambda z, t: self.ubar(z, t) + m.Fs, -1, ('comp', 'b')))
            elif cm == 'B':
                ev.append((lambda z, t: self.ubar(z, t) - m.Fs, -1, ('comp', 's')))
            else:
                ev.append((lambda z, t: self.ubar(z, t) + m.Fs, +1, ('comp', 's')))
        return ev

    def transition(self, t, z, am, cm, target):
        who, to = target
        if who == 'arm':
            am = self.arm_band_mode(self.w(z, cm, t), z[0]) if to == 'band' else to
        else:
            cm = self.comp_band_mode(self.ubar(z, t)) if to == 'band' else to
            if to in ('band', 'p', 'm') and am in ('s', 'B', 'b'):
                # the compensation jumps: the torque on a stuck arm jumps with it
                am = self.arm_band_mode(self.w(z, cm, t), z[0])
        return am, cm

    # ---- integrate one interval with constant noise --------------------------
    def advance(self, t0, t1, z, am, cm, noise, peaks=None):
        """
        Integrate from (t0, z) in modes (am, cm) to t1; return (z, am, cm) there.

        ``peaks``: a list that gets [t, x1] of every maximum of x1 on the way
        (x2 crossing zero downwards). At a knot of the reference on the way the
        modes are classified anew.
        """
        z = np.asarray(z, dtype=float)
        if t0 in self.c.knots:
            am, cm = self.classify(z, t0)
        for knot in [k for k in self.c.knots if t0 < k < t1] + [t1]:
            z, am, cm = self._advance(t0, knot, z, am, cm, noise, peaks)
            if knot < t1:
                am, cm = self.classify(z, knot)
            t0 = knot
        return z, am, cm

    def _advance(self, t0, t1, z, am, cm, noise, peaks):
        """Integrate over [t0, t1], within which the reference is smooth."""
        t = t0
        guard = 0
        while t < t1:
            evs = self.events(am, cm)
            funcs = []
            for fn, d, _ in evs:
                def e(tt, zz, *_, fn=fn):
                    return fn(zz, tt) if fn.__code__.co_argcount == 2 else fn(zz)
                e.terminal = True
                e.direction = d
                funcs.append(e)

            def top(tt, zz, *_):
                return zz[1]
            top.direction = -1
            sol = solve_ivp(self.rhs, (t, t1), z, method='DOP853', rtol=self.rtol,
                            atol=self.atol, max_step=self.max_step, events=funcs + [top],
                            args=(am, cm, noise))
            if peaks is not None:
                peaks += [[tt, zz[0]] for tt, zz in zip(sol.t_events[-1], sol.y_events[-1])]
            if sol.status == 1:
                k = next(i for i, te in enumerate(sol.t_events[:-1]) if len(te))
                te, ze = sol.t_events[k][0], sol.y_events[k][0]
                new = self.transition(te, ze, am, cm, evs[k][2])
                if te - t < 1e-13 and new == (am, cm):
                    raise RuntimeError(f'event loop at t={te} in modes {am}/{cm}')
                guard = guard + 1 if te - t < 1e-13 else 0
                if guard > 10:
                    raise RuntimeError(f'zeno at t={te}')
                am, cm = new
                t, z = te, np.array(ze)
            elif sol.status == 0:
                t, z = t1, sol.y[:, -1]
            else:
                raise RuntimeError(sol.message)
        return z, am, cm


def flow(arm: Arm, ctrl: Ctrl, z0, duration, rtol=1e-11, atol=1e-13):
    """
    Return the continuous loop's state [x1, x2, xh1, xh2] after ``duration`` [s] from z0.

    The controller sees the angle exactly (no noise, no sampling): the
    study's loop. Also returns the maxima of x1 on the way, (k, 2): [t, x1].
    """
    loop = Loop(arm, ctrl, rtol=rtol, atol=atol)
    z = np.asarray(z0, dtype=float)
    am, cm = loop.classify(z)
    peaks = []
    z, _, _ = loop.advance(0.0, duration, z, am, cm, 0.0, peaks)
    return z, np.array(peaks).reshape(-1, 2)


def run(arm: Arm, ctrl: Ctrl, x0, xhat0, duration, rate=5000.0, noise_std=0.0, q=3.84e-5,
        seed=1, rtol=1e-10, atol=1e-12, max_step=np.inf):
    """
    Return {t, y, u, w, xhat, x}: times [s], samples [rad], per sample (n,) or (n, 2).

    u: the command at t_k [N m]; w: the torque on the arm at t_k (a continuous
    controller holds no torque over a sample, as the bag contract's effort
    assumes); xhat, x: the observer's and the arm's state at t_k.
    """
    n = int(round(duration * rate)) + 1
    dt = 1.0 / rate
    t = np.arange(n) * dt
    rng = np.random.default_rng(seed)
    noise = noise_std * rng.standard_normal(n)
    loop = Loop(arm, ctrl, rtol=rtol, atol=atol, max_step=max_step)
    z = np.array([x0[0], x0[1], xhat0[0], xhat0[1]], dtype=float)
    am, cm = loop.classify(z)
    X = np.empty((n, 4))
    U = np.empty(n)
    W = np.empty(n)
    for k in range(n):
        X[k] = z
        U[k] = loop.u(z, cm, t[k])
        W[k] = loop.w(z, cm, t[k])
        if k + 1 < n:
            z, am, cm = loop.advance(t[k], t[k] + dt, z, am, cm, noise[k])
    ymeas = X[:, 0] + noise
    y = np.round(ymeas / q) * q if q > 0 else ymeas
    return {'t': t, 'y': y, 'u': U, 'w': W, 'xhat': X[:, 2:].copy(), 'x': X[:, :2].copy()}
