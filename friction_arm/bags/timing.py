"""
How well a realtime loop kept time: what the plant measures, and how a bag carries it.

In ``realtime`` the plant node takes sample k at start + k / sample_rate and
applies each torque command when it arrives. It measures

- the *lateness* of every sample: when it was published minus when it was
  due [s];
- the *latency* of every reply: when the command answering a sample arrived
  minus that sample's time [s] (the command's ``header.stamp`` says which
  sample it answers);
- *command timeouts*: no command for ``command_timeout`` seconds, after
  which the plant applies zero torque, as a drive does, until commands come
  again.

Limits (:class:`Limits`, plant parameters; the defaults here): a sample or a
reply more than ``late_limit`` after its sample's time is *late*. Realtime
is *kept* when at most ``late_fraction`` of the samples are late (the plant
kept the clock) and no command timed out (the arm was always under control).
Late replies are a transport delay of the loop, which a model may lack, not
a broken clock: more than ``late_fraction`` of them is a warning. The plant
publishes its figures (:class:`Figures`) as the status :data:`STATUS` on
``/diagnostics``: every second for the second before (level OK when nothing
was late, WARN when samples were late within the limit or replies beyond it,
ERROR when realtime was not kept), and once at the end for the whole run
(``scope: run``).

The defaults were set on the 2-core machine of the package's CI, at 5 kHz:
replies come 0.4 ms after their sample at the median, 4 ms at p99, and
stalls of the controller's process reach 17-22 ms; a command timeout of
COMMAND_TIMEOUT (100 samples at 5 kHz) catches a controller that died or
hangs without tripping on those stalls. The recorder records ``/diagnostics``, and
:func:`friction_arm.bags.read_bag` gives the whole-run figures as
``ExperimentBag.timing`` (None: the bag has none, e.g. a lockstep run).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

STATUS = 'friction_arm: realtime'      # the status' name on /diagnostics
OK, WARN, ERROR = 0, 1, 2              # diagnostic_msgs/DiagnosticStatus levels
LATE_LIMIT = 1e-3                      # s: a sample or reply later than this is late
LATE_FRACTION = 0.01                   # at most this share of samples and replies late
COMMAND_TIMEOUT = 0.02                 # s without a command before the plant applies zero
PERCENTILES = (50, 99, 99.9)


@dataclass(frozen=True)
class Limits:
    """What realtime allows: late_limit [s], late_fraction [1], command_timeout [s]."""

    late_limit: float = LATE_LIMIT
    late_fraction: float = LATE_FRACTION
    command_timeout: float = COMMAND_TIMEOUT

    def __post_init__(self):
        for name in ('late_limit', 'command_timeout'):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f'{name} must be a positive number of seconds, got '
                                 f'{getattr(self, name)}')
        if not 0 <= self.late_fraction < 1:
            raise ValueError(f'late_fraction must be in [0, 1), got {self.late_fraction}')


@dataclass(frozen=True)
class Figures:
    """
    The timing of a realtime loop over some stretch of it.

    samples, late_samples, max_lateness [s]; replies (commands that answered
    a sample), late_replies, latency_p50 / _p99 / _p999 / _max [s] (NaN without
    replies); command_timeouts (times zero torque was applied for want of a
    command) and timed_out [s] (how long in all); real_time_factor (run time
    over wall time); the limits they are judged by; scope: "window" (one
    second) or "run".
    """

    samples: int
    late_samples: int
    max_lateness: float
    replies: int
    late_replies: int
    latency_p50: float
    latency_p99: float
    latency_p999: float
    latency_max: float
    command_timeouts: int
    timed_out: float
    real_time_factor: float
    late_limit: float
    late_fraction: float
    command_timeout: float
    scope: str = 'run'

    @property
    def kept(self) -> bool:
        """Return whether realtime was kept: few enough samples late, no command timed out."""
        return (self.command_timeouts == 0
                and self.late_samples <= self.late_fraction * max(self.samples, 1))

    @property
    def slow_replies(self) -> bool:
        """Return whether more than late_fraction of the replies came late."""
        return self.late_replies > self.late_fraction * max(self.replies, 1)

    @property
    def level(self) -> int:
        if not self.kept:
            return ERROR
        return WARN if self.late_samples or self.slow_replies else OK

    def message(self) -> str:
        """Return the verdict in one line, with the numbers it rests on."""
        head = 'realtime kept' if self.kept else 'realtime NOT kept'
        ms = 1e3
        text = (f'{head}: {self.late_samples} of {self.samples} samples and {self.late_replies} '
                f'of {self.replies} replies later than {self.late_limit * ms:g} ms (allowed '
                f'{self.late_fraction:.3g}); latest sample {self.max_lateness * ms:.3g} ms; '
                f'reply latency p50 {self.latency_p50 * ms:.3g} ms, p99 '
                f'{self.latency_p99 * ms:.3g} ms, max {self.latency_max * ms:.3g} ms')
        if self.command_timeouts:
            text += (f'; {self.command_timeouts} command timeouts (zero torque for '
                     f'{self.timed_out:.3g} s in all)')
        return text + f'; real-time factor {self.real_time_factor:.3g}'

    def as_values(self) -> dict[str, str]:
        """Return the figures as /diagnostics key-values (repr of floats: exact)."""
        return {k: (v if isinstance(v, str) else repr(float(v)) if isinstance(v, float)
                    else str(v)) for k, v in asdict(self).items()}

    @classmethod
    def from_values(cls, values: dict) -> Figures:
        """Return the figures of /diagnostics key-values (ValueError if one is missing)."""
        out = {}
        for f in fields(cls):
            if f.name not in values:
                raise ValueError(f'the {STATUS} status has no {f.name}')
            text = values[f.name]
            out[f.name] = text if f.type == 'str' else (int(text) if f.type == 'int'
                                                        else float(text))
        return cls(**out)


class TimingLog:
    """
    What a realtime plant measures as it runs (see the module docstring); dt [s]: its period.

    Call :meth:`sample` for every sample published, :meth:`reply` for every
    command that answers one, :meth:`timeout` when zero torque is applied for
    want of commands; :meth:`figures` judges what was logged since a mark
    (:meth:`mark`) or over the whole run.
    """

    def __init__(self, limits: Limits, dt: float):
        self.limits, self.dt = limits, dt
        self.lateness: list[float] = []
        self.latency: list[float] = []
        self.timeouts: list[float] = []       # s of zero torque, one per timeout
        self._mark = (0, 0, 0)

    def sample(self, lateness: float) -> None:
        self.lateness.append(lateness)

    def reply(self, latency: float) -> None:
        self.latency.append(latency)

    def timeout(self, seconds: float) -> None:
        """Log a command timeout that held zero torque for ``seconds`` (so far)."""
        self.timeouts.append(seconds)

    def extend_timeout(self, seconds: float) -> None:
        """Add ``seconds`` of zero torque to the timeout going on."""
        self.timeouts[-1] += seconds

    def mark(self) -> None:
        """Start a new window: :meth:`figures` with ``window=True`` counts from here."""
        self._mark = (len(self.lateness), len(self.latency), len(self.timeouts))

    def figures(self, wall: float, window: bool = False) -> Figures:
        """Return the figures of the run (or of the window since the mark) over ``wall`` [s]."""
        s0, r0, t0 = self._mark if window else (0, 0, 0)
        late = np.asarray(self.lateness[s0:])
        lat = np.asarray(self.latency[r0:])
        timeouts = self.timeouts[t0:]
        limit = self.limits.late_limit
        q = (np.percentile(lat, PERCENTILES).tolist() + [float(lat.max())] if lat.size
             else [float('nan')] * 4)
        return Figures(
            samples=int(late.size), late_samples=int(np.sum(late > limit)),
            max_lateness=float(late.max()) if late.size else 0.0, replies=int(lat.size),
            late_replies=int(np.sum(lat > limit)), latency_p50=q[0], latency_p99=q[1],
            latency_p999=q[2], latency_max=q[3], command_timeouts=len(timeouts),
            timed_out=float(sum(timeouts)),
            real_time_factor=late.size * self.dt / wall if wall > 0 else float('nan'),
            scope='window' if window else 'run', **asdict(self.limits))


def acting_torque(t, stamps, arrivals, torques, timeout: float = np.inf) -> np.ndarray:
    """
    Return the mean command acting over each sample period, as a realtime plant holds them.

    t (n,): sample times [s]; stamps, arrivals, torques (m,): each command's
    sample time, when it arrived [s] and its torque [N m]. A command acts from
    its arrival until the next one arrives, or until ``timeout`` [s] after it
    (the plant's command_timeout), after which zero acts; before the first
    command, zero. A command that arrives after one answering a later sample
    is stale and does not act, as the plant drops it. Sample j's period is
    [t_j, t_j+1) (the last one as long as the one before). When every
    command arrives at its sample's time (lockstep) the result is the command
    answering each sample.
    """
    t = np.asarray(t, dtype=float)
    order = np.argsort(arrivals, kind='stable')
    stamps = np.asarray(stamps, dtype=float)[order]
    fresh = stamps >= np.maximum.accumulate(stamps)
    a = np.asarray(arrivals, dtype=float)[order][fresh]
    u = np.asarray(torques, dtype=float)[order][fresh]
    if a.size == 0:
        return np.zeros(t.size)
    ends = np.minimum(np.append(a[1:], np.inf), a + timeout)
    # the integral of the held torque, piecewise linear between the knots a_0 e_0 a_1 e_1 ...
    gained = np.cumsum(u * (ends - a))
    knots = np.column_stack([a, ends]).ravel()
    values = np.column_stack([np.append(0.0, gained[:-1]), gained]).ravel()
    finite = np.isfinite(knots)
    knots, values = knots[finite], values[finite]
    last = values[-1] if np.isfinite(ends[-1]) else np.nan
    edges = np.append(t, t[-1] + (t[-1] - t[-2] if t.size > 1 else 0.0))
    held = np.interp(edges, knots, values, left=0.0, right=last)
    if not np.isfinite(ends[-1]):                 # the last command holds to the end
        after = edges > a[-1]
        held[after] = values[-1] + u[-1] * (edges[after] - a[-1])
    width = np.diff(edges)
    out = np.divide(np.diff(held), width, out=np.zeros(t.size), where=width > 0)
    # a period under one command throughout gets it exactly, not its integral's rounding
    i = np.searchsorted(a, t, side='right') - 1
    whole = (i >= 0) & (ends[np.clip(i, 0, None)] >= edges[1:])
    out[whole] = u[i[whole]]
    return out
