"""
The named metrics of the gap between data and a model, and where the gap sits.

The main metric is ``trajectory_error``: the short-horizon error of
:mod:`friction_arm.gap.horizons` [rad] on the test horizons, the one the
candidates are scored by. The others compare what the loop does over the
settled half of each run (the last half of its samples), measured alike on
the data and on the model's sampled loop run from the same start under the
same controller following the same recorded reference
(:func:`friction_arm.sim.sampled.sampled_loop`, with the model's encoder and
the white noise the data show). The angles are measured about the
reference, as the error e = x1 - y_d, so that a run of steps and ramps
compares like with like (a regulation run's y_d is its set point, 0 for
the study's):

    peak_positive, peak_negative  |difference| of the largest error and of the
                                  largest negative error [rad]
    period                        |difference| of the cycle period [s] (0 for
                                  no cycle)
    stick_duration                |difference| of the mean time at rest [s]
                                  (the angle standing still)
    steady_state_error            |difference| of |e| at the end [rad] when
                                  e settled (0 when not)
    friction_map                  RMS difference [N m] of the friction-velocity
                                  maps over the whole run: commanded torque
                                  minus J times the acceleration, averaged in
                                  velocity bins

Each is the mean over the runs. :func:`where` locates the gap in the data:
the phase of the motion, the direction and the range of angle that carry the
short-horizon error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import horizons as hz
from ..analysis.response import limit_cycle, steady_state_error
from ..model import effects, layout
from ..sim.sampled import sampled_loop

MAIN = 'trajectory_error'
METRICS = (MAIN, 'peak_positive', 'peak_negative', 'period', 'stick_duration',
           'steady_state_error', 'friction_map')
REST = 0.005          # s: a rest lasts at least this long
BREAK_AWAY = 0.02     # s after a rest: breaking away
REVERSAL = 0.02       # s around a sign change of the velocity (not at rest): a reversal
VELOCITY_BINS = np.concatenate([-np.geomspace(2.0, 0.01, 12), np.geomspace(0.01, 2.0, 12)])
MIN_PER_BIN = 20      # samples in a velocity bin for its mean to count
SLIP = 0.02           # rad/s: slower samples are left out of the missing torque
PHASES = ('stick', 'break-away', 'slip', 'reversal')
NOISE_FACTOR = 2.5    # a model within this many times its encoder's error fits the data


def _rests(y, dt: float, band: float) -> list[tuple[int, int]]:
    """Return [start, end) sample ranges where y stays within ``band`` for REST s or more."""
    n_min = max(2, int(round(REST / dt)))
    out, start = [], 0
    lo = hi = y[0]
    for k in range(1, y.size + 1):
        if k < y.size:
            lo, hi = min(lo, y[k]), max(hi, y[k])
        if k == y.size or hi - lo > band:
            if k - start >= n_min:
                out.append((start, k))
            start = k
            if k < y.size:
                lo = hi = y[k]
    return out


def _band(y) -> float:
    q, white = hz.encoder(y)
    return max(q, 1e-12) + 6.0 * white


def features(t, y, commands, dt: float, J: float, y_d) -> dict:
    """
    Return what the loop did over the settled half of one run (t, y, commands, y_d (n,)).

    Peaks, cycle and steady-state error are measured on the error y - y_d
    about the recorded set point y_d [rad] (a hold, a step, a ramp: the same
    measure on data and model); the rests on y itself, since the arm is at rest
    when its angle stands still, whatever the reference does. The friction
    map covers the whole run (the settled half may barely move).

    Keys: peak_positive, peak_negative [rad], period [s] (0: no cycle),
    stick_duration [s], steady_state_error [rad] (0: not settled) and
    friction_map (bins,) [N m] (NaN where a bin has too few samples).
    """
    half = t.size // 2
    error = y - y_d
    ty, ey = t[half:], error[half:]
    q, _ = hz.encoder(y)
    cycle = limit_cycle((t, error), start=float(ty[0]), tol=max(q, 1e-9))
    sse = steady_state_error((t, error), start=float(ty[0]), tol=max(q, 1e-9) * 3)
    rests = _rests(y[half:], dt, _band(y))
    return {'peak_positive': float(ey.max()), 'peak_negative': float(-ey.min()),
            'period': cycle['period'] if cycle else 0.0,
            'stick_duration': float(np.mean([b - a for a, b in rests]) * dt) if rests else 0.0,
            'steady_state_error': float(sse) if sse is not None else 0.0,
            'friction_map': friction_map(y, commands, dt, J)}


def friction_map(y, commands, dt: float, J: float) -> np.ndarray:
    """
    Return the friction-velocity map of one run, (len(VELOCITY_BINS) - 1,) [N m].

    The torque friction takes is the command minus J times the acceleration
    (velocity and acceleration from a Savitzky-Golay fit), averaged over the
    samples whose velocity falls in each bin; NaN where fewer than
    MIN_PER_BIN samples do.
    """
    _, v, a = hz.smoothed(y, dt, 2)
    f = commands - J * a
    which = np.digitize(v, VELOCITY_BINS) - 1
    out = np.full(VELOCITY_BINS.size - 1, np.nan)
    for b in range(out.size):
        mine = which == b
        if mine.sum() >= MIN_PER_BIN:
            out[b] = float(f[mine].mean())
    return out


def missing_torque(spec, runs, horizons: hz.Horizons,
                   at_most: int | None = None) -> tuple[np.ndarray, ...]:
    """
    Return (x1 [rad], missing [N m], f [N m]) at the slipping samples of ``horizons``, (m,) each.

    missing = J a + D v + f - w: the torque model ``spec`` misses, with the
    angle x1, velocity v and acceleration a of a Savitzky-Golay fit of the
    samples, w the commanded torque (saturated) with the model's effect
    torques at x1, and f = sign(v) g its friction (effects.curve). Samples
    slower than SLIP [rad/s] (stick, reversals) are left out; of more than
    ``at_most``, every k-th is taken (before the torques are computed).
    """
    smooth = {r: hz.smoothed(runs[r].y, runs[r].dt, 2) for r in np.unique(horizons.run)}
    horizon = list(zip(horizons.run, horizons.sample_index()))
    slipping = [(r, j) for r in smooth for run, index in horizon if run == r
                for j in index[np.abs(smooth[r][1][index]) > SLIP]]
    if at_most is not None:
        slipping = slipping[::-(-len(slipping) // at_most)]
    p = layout.pack(spec)
    limit = spec.effects.torque_saturation
    out = []
    for r, j in slipping:
        x1, v, a = (derivative[j] for derivative in smooth[r])
        s = 1.0 if v > 0 else -1.0
        f = s * effects.curve(x1, abs(v), s, p)[0]
        w = effects.torque(x1, min(max(runs[r].commands[j], -limit), limit), p)
        out.append((x1, spec.arm.J * a + spec.arm.D * v + f - w, f))
    return tuple(np.array(column) for column in zip(*out)) if out else (np.zeros(0),) * 3


def data_features(runs, J: float) -> list[dict]:
    """Return :func:`features` of every run's data, about its recorded reference."""
    return [features(r.t, r.y, r.commands, r.dt, J, r.reference[:, 0]) for r in runs]


def simulate_run(spec, run):
    """
    Return the SampledRun of model ``spec`` under the run's controller, from its start.

    Its controller follows the run's recorded reference (Run.followed); its
    encoder is the model's, with the white noise the data show.
    """
    _, white = hz.encoder(run.y)
    noisy = spec.replace(encoder_noise=white) if white > 0 else spec
    return sampled_loop(noisy, run.settings, run.x0, run.xhat0, float(run.t[-1]),
                        reference=run.followed())


def model_features(spec, runs, J: float) -> list[dict]:
    """Return :func:`features` of model ``spec``'s simulated run for every run."""
    out = []
    for run in runs:
        sim = simulate_run(spec, run)
        out.append(features(sim.t, sim.y, sim.torque, run.dt, J, sim.reference[:, 0]))
    return out


def compare(data: list[dict], model: list[dict]) -> dict:
    """Return {metric: mean over runs of its difference} for every metric but MAIN."""
    out = {}
    for name in METRICS[1:]:
        values = []
        for d, m in zip(data, model):
            if name == 'friction_map':
                both = np.isfinite(d[name]) & np.isfinite(m[name])
                diff = d[name][both] - m[name][both]
                values.append(float(np.sqrt(np.mean(diff ** 2))) if both.any() else 0.0)
            else:
                values.append(abs(d[name] - m[name]))
        out[name] = float(np.mean(values))
    return out


def gap(spec, runs, test: hz.Horizons, data: list[dict], J: float) -> dict:
    """
    Return {metric: value} of model ``spec`` against the runs.

    ``data``: the runs' :func:`data_features`; J [kg m^2]: the inertia the
    friction maps are estimated with (the same for data and model).
    """
    return {MAIN: hz.rms(spec, runs, test), **compare(data, model_features(spec, runs, J))}


def phases(run, v) -> np.ndarray:
    """Return the phase of each sample of ``run`` (indices into PHASES), (n,); v: its velocity."""
    n = run.y.size
    out = np.full(n, PHASES.index('slip'))
    flips = np.flatnonzero(np.sign(v[1:]) * np.sign(v[:-1]) < 0)
    width = int(round(REVERSAL / run.dt))
    for k in flips:
        out[max(0, k - width):k + width] = PHASES.index('reversal')
    after = int(round(BREAK_AWAY / run.dt))
    for a, b in _rests(run.y, run.dt, _band(run.y)):
        out[a:b] = PHASES.index('stick')
        out[b:b + after] = PHASES.index('break-away')
    return out


def where(spec, runs, sets) -> dict:
    """
    Return where model ``spec`` misses the data most, on the horizons ``sets``.

    {"phase": the phase whose samples carry the largest mean squared
    short-horizon error, "phases": {phase: {"share_of_error", "share_of_time"}},
    "direction": "positive", "negative" (twice the mean squared error of the
    other direction or more) or "both", "angle_range": [lo, hi] [rad], the
    angles holding the central 80 % of the squared error}.
    """
    err, phase, vel, ang = [], [], [], []
    velocity = [hz.start_states(run.y, run.dt)[:, 1] for run in runs]
    labels = [phases(run, v) for run, v in zip(runs, velocity)]
    for h in sets:
        err.append(hz.residuals(spec, runs, h) ** 2)
        for i, index in zip(h.run, h.sample_index()):
            phase.append(labels[i][index])
            vel.append(velocity[i][index])
            ang.append(runs[i].y[index])
    err, phase = np.concatenate(err), np.concatenate(phase)
    vel, ang = np.concatenate(vel), np.concatenate(ang)
    total = float(err.sum()) or 1.0
    shares = {name: {'share_of_error': float(err[phase == i].sum() / total),
                     'share_of_time': float(np.mean(phase == i))}
              for i, name in enumerate(PHASES)}
    density = {name: s['share_of_error'] / s['share_of_time']
               for name, s in shares.items() if s['share_of_time'] > 0}
    pos = float(err[vel > 0].mean()) if np.any(vel > 0) else 0.0
    neg = float(err[vel < 0].mean()) if np.any(vel < 0) else 0.0
    direction = ('positive' if pos >= 2.0 * neg else 'negative' if neg >= 2.0 * pos
                 else 'both')
    order = np.argsort(ang)
    cumulative = np.cumsum(err[order]) / total
    lo = float(ang[order][min(np.searchsorted(cumulative, 0.1), ang.size - 1)])
    hi = float(ang[order][min(np.searchsorted(cumulative, 0.9), ang.size - 1)])
    return {'phase': max(density, key=density.get), 'phases': shares,
            'direction': direction, 'angle_range': [lo, hi]}


@dataclass(frozen=True)
class HorizonProblem:
    """
    The candidates' problem on recorded runs (see candidates.Task).

    Fitted on the ``fit`` horizons, scored on the ``test`` ones; ``data``: the
    runs' features (:func:`data_features`); J: the inertia the friction maps
    are estimated with; resolution: the nominal model's encoder quantum [rad],
    which sets the floor (a coarser encoder in the data is a gap, not noise).
    """

    runs: list
    fit: hz.Horizons
    test: hz.Horizons
    data: list
    J: float
    resolution: float

    @property
    def floor(self) -> float:
        """Return the error [rad] of the nominal model's encoder, with the data's white noise."""
        return self.test.floor(self.resolution)

    @property
    def limit(self) -> float:
        """Return the score [rad] within which a model fits: NOISE_FACTOR x the floor."""
        return NOISE_FACTOR * self.floor

    def measured(self, name: str) -> float | None:
        """Return the value the samples show of parameter ``name`` (None: they show none)."""
        return self.test.resolution if name == 'encoder_resolution' else None

    def residuals(self, spec) -> np.ndarray:
        return hz.residuals(spec, self.runs, self.fit)

    def missing_torque(self, spec, at_most: int | None = None) -> tuple[np.ndarray, ...]:
        """Return :func:`missing_torque` of ``spec`` on the fit horizons."""
        return missing_torque(spec, self.runs, self.fit, at_most)

    def score(self, spec, parameters: int = 0) -> float:
        """Return the RMS short-horizon error [rad] on the test horizons."""
        return hz.rms(spec, self.runs, self.test)

    def gap(self, spec) -> dict:
        return gap(spec, self.runs, self.test, self.data, self.J)

    def where(self, spec) -> dict:
        return where(spec, self.runs, (self.fit, self.test))
