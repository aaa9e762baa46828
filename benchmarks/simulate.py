"""
Benchmark: the compiled event-driven simulator against scipy's solve_ivp restarted at events.

Case: the study's first gains, xi(0) = [3.1, 0, 3, 0], 40 s, tolerance 1e-9.
The baseline integrates a pure-Python right-hand side with
``scipy.integrate.solve_ivp`` (RK45, rtol = atol = 1e-9), stops at the first
switching function that leaves its required sign, classifies the new mode
with the model's compiled ``loop.classify`` and restarts; a non-terminal
x2 = 0 event gives the turning points of x1. Both results are measured the
same way (peak and period of the settled cycle) and must agree to 1e-6
relative; the exit code is 1 if they do not.

    /work/venv/bin/python benchmarks/simulate.py [--repeat N]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
import sys
import time

from friction_arm.analysis.response import (
    cycle_from_turning_points, limit_cycle, tail_start, TurningPoints
)
from friction_arm.model import ArmParams, Gains, loop
from friction_arm.model.friction import BREAK_POS, SLIP_NEG, SLIP_POS, STICK
from friction_arm.model.params import ROW1_GAINS
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
import numpy as np
from scipy.integrate import solve_ivp

GAINS = ROW1_GAINS
XI0 = (3.1, 0.0, 3.0, 0.0)
T_END = 40.0
TOL = 1e-9
AGREEMENT = 1e-6
TARGET_RATIO = 30.0


# ---- the baseline: everything in Python except mode classification ----------

class PythonLoop:
    """The loop's vector field and switching functions in plain Python."""

    def __init__(self, params: ArmParams, gains: Gains):
        self.J, self.D, self.Fc, self.Fs, self.vs, self.eta = params.as_array().tolist()
        (self.n1, self.n2), (self.l1, self.l2) = gains.N, gains.L

    def friction(self, mode, v, w):
        if mode == SLIP_POS or mode == SLIP_NEG:
            g = self.Fc + (self.Fs - self.Fc) * math.exp(-(v / self.vs) ** 2)
            return g if mode == SLIP_POS else -g
        if mode == STICK:
            return w
        return self.Fs if mode == BREAK_POS else -self.Fs

    def torques(self, comp, y):
        ubar = self.n1 * y[2] + self.n2 * y[3]
        return ubar, ubar + self.friction(comp, y[3], ubar)

    def rhs(self, t, y, mode):
        arm, comp = divmod(mode, loop.N_BRANCHES)
        ubar, u = self.torques(comp, y)
        err = y[0] - y[2]
        return [y[1],
                (u - self.D * y[1] - self.friction(arm, y[1], u)) / self.J,
                y[3] + self.l1 * err,
                (ubar - self.D * y[3]) / self.J + self.l2 * err]

    def guard(self, k, y, mode):
        """Switching function k (order of loop.GUARD_NAMES)."""
        if k < 2:
            return y[1] - self.eta if k == 0 else y[1] + self.eta
        if k < 4:
            u = self.torques(mode % loop.N_BRANCHES, y)[1]
            return u - self.Fs if k == 2 else u + self.Fs
        if k < 6:
            return y[3] - self.eta if k == 4 else y[3] + self.eta
        ubar = self.n1 * y[2] + self.n2 * y[3]
        return ubar - self.Fs if k == 6 else ubar + self.Fs


def _leaving(model, mode, k, req):
    def event(t, y, mode_arg):
        return req * model.guard(k, y, mode)
    event.terminal, event.direction = True, -1
    return event


def _x2_zero(t, y, mode_arg):
    return y[1]


@dataclass(frozen=True)
class Baseline:
    """What the restarted solve_ivp run found: turning points, switches (time, surface), state."""

    turning_points: TurningPoints
    event_t: np.ndarray
    event_surface: np.ndarray
    final_state: np.ndarray


def baseline(params: ArmParams, gains: Gains, xi0, t_end: float, tol: float) -> Baseline:
    """Simulate the loop by solve_ivp (RK45), restarted in the new mode at every switch."""
    model = PythonLoop(params, gains)
    p = ModelSpec(arm=params, gains=gains).kernel_parameters
    t, y = 0.0, np.array(xi0, dtype=float)
    mode = loop.mode_at(0.0, y, p)
    tp_t, tp_x, tp_max, ev_t, ev_k = [], [], [], [], []
    while t < t_end:
        watched = [(k, int(r)) for k, r in enumerate(loop.REQUIRED_SIGN[mode]) if r != 0]
        events = [_leaving(model, mode, k, r) for k, r in watched] + [_x2_zero]
        sol = solve_ivp(model.rhs, (t, t_end), y, method='RK45', rtol=tol, atol=tol,
                        events=events, args=(mode,))
        if sol.status < 0:
            raise RuntimeError(f'solve_ivp failed at t = {t}: {sol.message}')
        for te, ye in zip(sol.t_events[-1], sol.y_events[-1]):
            tp_t.append(te)
            tp_x.append(ye[0])
            tp_max.append(model.rhs(te, ye, mode)[1] < 0)
        if sol.status == 1:
            _, i = min((sol.t_events[i][0], i) for i in range(len(watched))
                       if sol.t_events[i].size)
            k, req = watched[i]
            t, y = float(sol.t_events[i][0]), sol.y_events[i][0].copy()
            mode = loop.classify(0.0, y, p, k, float(-req), mode, tol)
            ev_t.append(t)
            ev_k.append(k)
        else:
            t, y = t_end, sol.y[:, -1]
    points = TurningPoints(np.array(tp_t), np.array(tp_x), np.array(tp_max, dtype=bool))
    return Baseline(points, np.array(ev_t), np.array(ev_k, dtype=int), y)


def _best_time(function, repeat: int):
    best, result = math.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5,
                        help='timed runs of the compiled simulator (5); the baseline runs 3 times')
    args = parser.parse_args(argv)
    params = ArmParams()
    spec = ModelSpec(arm=params, gains=GAINS)

    simulate(spec, XI0, 1.0, TOL)                                # compile / load the cache
    fast_time, traj = _best_time(lambda: simulate(spec, XI0, T_END, TOL), args.repeat)
    fast = limit_cycle(traj)
    slow_time, base = _best_time(lambda: baseline(params, GAINS, XI0, T_END, TOL), 3)
    slow = cycle_from_turning_points(base.turning_points, tail_start(traj.t), T_END)
    if fast is None or slow is None:
        print(f'no limit cycle measured (compiled: {fast}, baseline: {slow})')
        return 1

    rel = {key: abs(fast[key] - slow[key]) / abs(slow[key]) for key in ('amplitude', 'period')}
    ratio = slow_time / fast_time
    print(f'40 s of the first reference row at tol {TOL:g}, from {list(XI0)}')
    print(f"{'':<28} {'wall time [s]':>14} {'events':>7} {'peak x1 [rad]':>15} {'period [s]':>12}")
    print(f"{'compiled (friction_arm)':<28} {fast_time:>14.4f} {len(traj.events):>7} "
          f"{fast['amplitude']:>15.9f} {fast['period']:>12.9f}")
    print(f"{'solve_ivp RK45, restarted':<28} {slow_time:>14.4f} {base.event_t.size:>7} "
          f"{slow['amplitude']:>15.9f} {slow['period']:>12.9f}")
    print(f'speed-up {ratio:.0f}x (target >= {TARGET_RATIO:.0f}x'
          f"{'' if ratio >= TARGET_RATIO else ', NOT MET'}); relative difference: peak "
          f"{rel['amplitude']:.1e}, period {rel['period']:.1e} (must be <= {AGREEMENT:g})")
    agree = all(value <= AGREEMENT for value in rel.values())
    print('agreement: ok' if agree else 'agreement: FAILED')
    return 0 if agree else 1


if __name__ == '__main__':
    sys.exit(main())
