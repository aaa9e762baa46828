"""
A recorded experiment, gain segment by gain segment, next to the shooting method.

Per segment of a bag (one per ``/arm/controller/config`` message, see
:mod:`friction_arm.bags`), and within it per *part* where the recorded
reference keeps one shape (:func:`reference_parts`; the reference each
command regulated to, :meth:`~friction_arm.bags.reader.Recording.sample_reference`):

- a **hold** (y_d constant, dy_d/dt 0): the limit cycle measured from the
  encoder samples (peak of x1 about the set point y_d and period,
  :func:`friction_arm.analysis.response.limit_cycle` on the part's settled
  tail), the shooting method's prediction for the segment's gains and model
  at that set point, their relative differences, and the steady-state error
  |x1 - y_d| when the arm came to rest;
- a **ramp** (dy_d/dt constant, not 0): the tracking error x1 - y_d measured
  while the arm slides (its mean over the ramp's tail: the first part of the
  ramp, 1 - tail of it, half by default, is left to the transient) next to
  the loop's steady state along that ramp
  (:func:`friction_arm.analysis.tracking.sliding`);
- **moving** (any other reference: a spline, a ramp of changing speed):
  reported with its times, not measured.

A bag recorded before the commands carried the reference reads as the
origin: every segment is one hold at 0, analysed as it always was.
:func:`analyze` gives a :class:`BagAnalysis`; its ``as_dict()`` is what
``friction-arm analyze-bag --json`` writes.

Segment times count from the bag's first sample (``BagAnalysis.t0``, its
absolute stamp): a realtime bag is stamped in seconds since 1970.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from typing import Literal, TYPE_CHECKING

import numpy as np

from .response import (
    ENCODER_RESOLUTION, limit_cycle, robust_spread, smallest_step, steady_state_error
)
from ..bags import ExperimentBag, read_bag
from ..bags.timing import Figures
from ..model.params import ModelError

if TYPE_CHECKING:
    from .shooting import Cycle
    from .tracking import Sliding
    from ..bags import Segment
    from ..model.controller import ControllerSettings

_JSON_CYCLE = {'cycle': True, 'no-cycle': False, 'not-modelled': None}   # predicted.cycle
STEP_TOL = 1e-6       # rad: a reference moving by more than its velocity says between two
#                       samples steps (a fortieth of the rig's count: no real step, and far
#                       above a realtime stamp's rounding of a ramp, 1e-7 rad at 0.5 rad/s)
VELOCITY_TOL = 1e-6   # rad/s: a reference velocity changing by more is no longer one ramp
DEFAULT_TAIL = 0.5    # share of a part measured as settled, at the end


@dataclass(frozen=True)
class MeasuredCycle:
    """
    A limit cycle measured in a record: ``amplitude`` peak of x1 [rad], ``period`` [s].

    amplitude_spread [rad], period_spread [s]: the standard deviations of
    the maxima at the peak and of their spacings; periods: how many spacings
    (:func:`friction_arm.analysis.response.cycle_from_turning_points`).
    """

    amplitude: float
    period: float
    amplitude_spread: float = 0.0
    period_spread: float = 0.0
    periods: int = 0

    def relative_error(self, cycle: Cycle) -> dict:
        """|measured - predicted| / |predicted| of the amplitude and the period of ``cycle``."""
        return {key: abs(getattr(self, key) - getattr(cycle, key)) / abs(getattr(cycle, key))
                for key in ('amplitude', 'period')}

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class MeasuredTracking:
    """
    The tracking error measured along a ramp's tail.

    error: the mean of x1 - y_d [rad]; error_spread: its robust standard
    deviation [rad] (1.4826 x the median absolute deviation); velocity: the
    arm's mean velocity [rad/s] (the least-squares slope of x1); since: where
    the measured tail starts [s from the bag's first sample].
    """

    error: float
    error_spread: float
    velocity: float
    since: float

    def relative_error(self, sliding: Sliding) -> dict:
        """
        |measured - predicted| / |predicted| of the tracking error (None: predicted 0).

        A controller model without viscous friction (D = 0) predicts no lag.
        """
        miss = abs(self.error - sliding.error)
        return {'error': miss / abs(sliding.error) if sliding.error else None}

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Prediction:
    """
    The model's answer for a part: shooting's at a hold, the steady sliding along a ramp.

    ``status``: "cycle" (``cycle`` is the shooting Cycle), "no-cycle"
    (shooting found none; ``reason`` says why), "not-modelled" (the settings
    are outside what shooting models; ``reason`` says what), "sliding"
    (``sliding`` is :class:`~friction_arm.analysis.tracking.Sliding`) or
    "not-sliding" (the loop has no steady sliding the model covers there;
    ``reason`` says why).
    """

    status: Literal['cycle', 'no-cycle', 'not-modelled', 'sliding', 'not-sliding']
    reason: str | None = None
    cycle: Cycle | None = None
    sliding: Sliding | None = None

    def as_dict(self) -> dict:
        """
        Return the prediction as a JSON-ready dict.

        At a hold: {"cycle": True, **cycle.as_dict()} for a cycle (its
        amplitude the peak about the set point, which it names), else
        {"cycle": False (no cycle) or None (not modelled), "reason": ...};
        along a ramp: {"sliding": True, "velocity", "error", "observer_error",
        "estimate", "torque"}, or {"sliding": None, "reason": ...}.
        """
        if self.cycle is not None:
            return {'cycle': True, **self.cycle.as_dict()}
        if self.sliding is not None:
            return {'sliding': True, **asdict(self.sliding)}
        if self.status == 'not-sliding':
            return {'sliding': None, 'reason': self.reason}
        return {'cycle': _JSON_CYCLE[self.status], 'reason': self.reason}


@dataclass(frozen=True)
class PartAnalysis:
    """
    One part of a segment where the reference keeps one shape (module docstring).

    ``index``: its place in the segment; ``kind``: "hold", "ramp" or
    "moving"; [t_start, t_end) [s] from the bag's first sample; ``samples``;
    ``reference``: y_d [rad] at its first and last sample; ``setpoint``
    [rad]: a hold's y_d, which its measurements are about (None otherwise);
    ``velocity`` [rad/s]: a ramp's dy_d/dt (None otherwise); ``tail``: the
    share of the part measured as settled (None: moving); at a hold,
    ``measured`` (the cycle in the tail, its amplitude about the set point),
    ``steady_state_error`` (|x1 - y_d| at the end if x1 settled in the tail)
    and ``peak_abs_error_tail`` (max |x1 - y_d| in the tail) [rad]; along a
    ramp ``tracking`` (:class:`MeasuredTracking`); ``prediction``: the
    model's (None: not asked for, no settings, or moving);
    ``relative_error``: measured against predicted, by quantity (None unless
    both exist).
    """

    index: int
    kind: Literal['hold', 'ramp', 'moving']
    t_start: float
    t_end: float
    samples: int
    reference: tuple[float, float]
    setpoint: float | None = None
    velocity: float | None = None
    tail: float | None = None
    measured: MeasuredCycle | None = None
    steady_state_error: float | None = None
    peak_abs_error_tail: float | None = None
    tracking: MeasuredTracking | None = None
    prediction: Prediction | None = None
    relative_error: dict | None = None

    def as_dict(self) -> dict:
        """Return the part as a JSON-ready dict: a hold's, a ramp's or a moving part's keys."""
        out = {'part': self.index, 'kind': self.kind, 't_start': self.t_start,
               't_end': self.t_end, 'samples': self.samples, 'reference': list(self.reference)}
        if self.kind == 'hold':
            out.update(setpoint=self.setpoint, tail=self.tail,
                       measured=None if self.measured is None else self.measured.as_dict(),
                       steady_state_error=self.steady_state_error,
                       peak_abs_error_tail=self.peak_abs_error_tail)
        elif self.kind == 'ramp':
            out.update(velocity=self.velocity, tail=self.tail,
                       tracking=None if self.tracking is None else self.tracking.as_dict())
        if self.prediction is not None:
            out['predicted'] = self.prediction.as_dict()
        if self.relative_error is not None:
            out['relative_error'] = self.relative_error
        return out


@dataclass(frozen=True)
class SegmentAnalysis:
    """
    One gain segment of a bag: what was measured and what shooting predicts.

    ``index``: the segment's place in the bag; [t_start, t_end) [s] from the
    bag's first sample, to the microsecond;
    ``samples``: encoder samples in it; ``gains``, ``compensation``: as its
    config message says; controller_poles, observer_poles (re, im) [1/s] of
    its settings, or ``config_error`` when the config is no valid settings;
    ``parts``: its :class:`PartAnalysis`, one per shape of the reference.
    A segment that is one hold (every segment of a regulation bag) is
    measured as a whole, as its part is: ``setpoint`` [rad] the y_d held;
    ``tail``: the fraction of the segment taken as settled; ``measured``: the
    limit cycle in the tail (None: none; its amplitude about the set point);
    ``steady_state_error`` [rad]: |x1 - y_d| at the end if x1 settled in the
    tail (else None); ``peak_abs_x1_tail`` [rad]: max |x1| there;
    ``prediction``: shooting's at the set point (None: not asked for, or no
    settings); ``relative_error``: of the measured cycle against the
    predicted one, by quantity (None unless both exist). A segment of several
    parts has these None: its parts hold the measurements.
    """

    index: int
    t_start: float
    t_end: float
    samples: int
    gains: dict | None
    compensation: str | None
    controller_poles: tuple[float, float] | None
    observer_poles: tuple[float, float] | None
    config_error: str | None
    tail: float | None
    measured: MeasuredCycle | None
    steady_state_error: float | None
    peak_abs_x1_tail: float | None
    prediction: Prediction | None
    relative_error: dict | None
    setpoint: float | None = None
    parts: tuple[PartAnalysis, ...] = ()

    def as_dict(self) -> dict:
        """
        Return the analysis as a JSON-ready dict.

        Keys without a value are left out (poles, config_error, predicted,
        relative_error); ``parts`` lists every part's :meth:`PartAnalysis.as_dict`.
        """
        out = {'segment': self.index, 't_start': self.t_start, 't_end': self.t_end,
               'samples': self.samples, 'gains': self.gains, 'compensation': self.compensation}
        if self.config_error is None:
            out['controller_poles'] = list(self.controller_poles)
            out['observer_poles'] = list(self.observer_poles)
        else:
            out['config_error'] = self.config_error
        out.update(setpoint=self.setpoint, tail=self.tail,
                   measured=None if self.measured is None else self.measured.as_dict(),
                   steady_state_error=self.steady_state_error,
                   peak_abs_x1_tail=self.peak_abs_x1_tail)
        if self.prediction is not None:
            out['predicted'] = self.prediction.as_dict()
        if self.relative_error is not None:
            out['relative_error'] = self.relative_error
        out['parts'] = [part.as_dict() for part in self.parts]
        return out


@dataclass(frozen=True)
class BagAnalysis:
    """
    A bag's analysis: what the bag is, and its segments (:class:`SegmentAnalysis`).

    ``bag``: the path as given; ``storage``: "mcap" or "sqlite3";
    ``complete``: False for an unfinished bag, which ``note`` describes;
    ``counts``: messages per topic; ``duplicates``: samples dropped for a
    repeated stamp; ``encoder_resolution`` [rad]: the quantum the samples show;
    ``t0`` [s]: the stamp of the first sample (simulated time, or seconds since
    1970 on a wall clock), from which the segments' times count; ``clock``:
    "lockstep" or "realtime" (:attr:`~friction_arm.bags.ExperimentBag.clock`);
    ``timing``: the realtime plant's figures (:class:`~friction_arm.bags.timing.Figures`,
    None if the bag has none); ``timing_note``: what the bag cannot tell
    about timing (commands of the layout before), else None;
    ``reference_note``: which commands carried no reference (read as the
    origin, :attr:`~friction_arm.bags.ExperimentBag.reference_note`), else
    None; ``events``: the
    analyzer's events on /arm/events, each {"t" [s from t0], "segment" (the
    one it falls in, which a gain change it reports starts), "event", and the
    event's details}.
    """

    bag: str
    storage: str
    complete: bool
    note: str | None
    counts: dict
    duplicates: int
    encoder_resolution: float
    t0: float
    segments: tuple[SegmentAnalysis, ...]
    clock: str = 'lockstep'
    timing: Figures | None = None
    timing_note: str | None = None
    events: tuple = ()
    reference_note: str | None = None

    def as_dict(self) -> dict:
        """JSON-ready: what ``friction-arm analyze-bag --json`` writes."""
        timing = None if self.timing is None else {
            'kept': self.timing.kept, 'message': self.timing.message(),
            **asdict(self.timing)}
        return {'bag': self.bag, 'storage': self.storage, 'complete': self.complete,
                'note': self.note, 'counts': self.counts, 'duplicates': self.duplicates,
                'encoder_resolution': self.encoder_resolution, 't0': self.t0,
                'clock': self.clock, 'realtime': timing, 'timing_note': self.timing_note,
                'reference_note': self.reference_note,
                'segments': [segment.as_dict() for segment in self.segments],
                'events': list(self.events)}


def analyze(bag, tail: float | None = None, predict: bool = True) -> BagAnalysis:
    """
    Analyze ``bag``: a bag folder (BagError if it cannot be read), or one read already.

    A bag read is a :class:`~friction_arm.bags.ExperimentBag`. ``tail``:
    fraction of each part taken as settled; None: half of it, or at a hold
    2.5 predicted periods if that is more. ``predict``: run the shooting
    method for each hold (at its set point) and the steady sliding for each
    ramp, under its segment's settings.
    """
    data = bag if isinstance(bag, ExperimentBag) else read_bag(bag)
    resolution = _resolution(data.x1)
    shot = {}                                   # a loop at a set point (ModelSpec) -> Prediction
    return BagAnalysis(
        bag=str(data.path), storage=data.storage, complete=data.complete, note=data.note,
        counts=data.counts, duplicates=data.duplicates, encoder_resolution=resolution,
        t0=data.t0,
        segments=tuple(_segment(seg, resolution, tail, predict, data.t0, shot)
                       for seg in data.segments()),
        clock=data.clock, timing=data.timing, timing_note=data.timing_note,
        events=tuple({'t': _since(e.t, data.t0), 'segment': data.segment_of_event(e),
                      **{k: v for k, v in e.doc.items() if k != 'stamp'}}
                     for e in data.events),
        reference_note=data.reference_note)


def _since(t: float, t0: float) -> float:
    """
    Return t - t0 [s], rounded to the microsecond.

    A float of seconds since 1970 is not finer.
    """
    return round(t - t0, 6)


def reference_parts(t, reference) -> list[tuple[int, int]]:
    """
    Return the [start, end) sample ranges of t (n,) [s] where ``reference`` (n, 2) keeps one shape.

    A part ends where y_d moves by more than STEP_TOL beyond what its velocity
    says (a step) or dy_d/dt changes by more than VELOCITY_TOL (a ramp starts,
    ends or changes speed). Samples whose reference changes at every sample (a
    spline) make one part together. No samples: one empty part.
    """
    n = t.size
    if n < 2:
        return [(0, n)]
    y, v = reference[:, 0], reference[:, 1]
    stepped = np.abs(np.diff(y) - 0.5 * (v[1:] + v[:-1]) * np.diff(t)) > STEP_TOL
    turned = np.abs(np.diff(v)) > VELOCITY_TOL
    edges = [0, *(np.flatnonzero(stepped | turned) + 1), n]
    parts = []                                   # (start, end, a run of single samples)
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a == 1 and parts and parts[-1][2]:
            parts[-1] = (parts[-1][0], b, True)
        else:
            parts.append((a, b, b - a == 1))
    return [(a, b) for a, b, _ in parts]


def part_kind(reference) -> str:
    """Return "hold", "ramp" or "moving": the shape of a part's reference (m, 2)."""
    if reference.size == 0:
        return 'hold'
    y, v = reference[:, 0], reference[:, 1]
    if np.all(np.abs(v) <= VELOCITY_TOL) and np.ptp(y) <= STEP_TOL:
        return 'hold'
    if np.ptp(v) <= VELOCITY_TOL:
        return 'ramp'
    return 'moving'


def _segment(seg: Segment, resolution: float, tail: float | None, predict: bool,
             t0: float, shot: dict) -> SegmentAnalysis:
    """Analyze one segment, part by part; its times count from ``t0`` [s]."""
    try:
        settings = seg.settings
        poles, config_error = (settings.controller_poles, settings.observer_poles), None
    except ModelError as err:
        settings, poles, config_error = None, (None, None), str(err)
    model = settings if predict else None
    reference = seg.sample_reference()
    bounds = reference_parts(seg.t, reference)
    times = [seg.t_start, *(seg.t[a] for a, _ in bounds[1:]), seg.t_end]
    parts = tuple(_part(i, seg, a, b, (times[i], times[i + 1]), reference[a:b], model,
                        resolution, tail, t0, shot) for i, (a, b) in enumerate(bounds))
    return SegmentAnalysis(
        index=seg.index, t_start=_since(seg.t_start, t0), t_end=_since(seg.t_end, t0),
        samples=int(seg.t.size),
        gains=seg.config.get('gains'), compensation=seg.config.get('compensation'),
        controller_poles=poles[0], observer_poles=poles[1], config_error=config_error,
        parts=parts, **_as_a_whole(seg, parts))


WHOLE = ('setpoint', 'tail', 'measured', 'steady_state_error', 'prediction', 'relative_error')


def _as_a_whole(seg: Segment, parts) -> dict:
    """
    Return the segment-level measurements (SegmentAnalysis): its one hold's, else None.

    With them peak_abs_x1_tail, max |x1| over the segment's settled tail [rad].
    """
    if len(parts) != 1 or parts[0].kind != 'hold':
        return dict.fromkeys((*WHOLE, 'peak_abs_x1_tail'))
    hold, = parts
    settled = seg.x1[seg.t >= seg.t_end - hold.tail * seg.duration]
    return {**{name: getattr(hold, name) for name in WHOLE},
            'peak_abs_x1_tail': float(abs(settled).max()) if settled.size else None}


def _part(index: int, seg: Segment, a: int, b: int, span: tuple[float, float], reference,
          settings, resolution: float, tail: float | None, t0: float,
          shot: dict) -> PartAnalysis:
    """
    Analyze the samples [a, b) of ``seg``, over ``span`` [s] (as stamped), under ``reference``.

    ``settings``: the segment's ControllerSettings to predict with (None: no prediction).
    """
    kind = part_kind(reference)
    y_d = (float(reference[0, 0]), float(reference[-1, 0])) if reference.size else (0.0, 0.0)
    head = {'index': index, 'kind': kind, 't_start': _since(span[0], t0),
            't_end': _since(span[1], t0), 'samples': int(b - a), 'reference': y_d}
    t, x1 = seg.t[a:b], seg.x1[a:b]
    if kind == 'hold':
        return _hold(head, t, x1, span, settings, resolution, tail, shot)
    if kind == 'ramp':
        return _ramp(head, t, x1, reference, span, settings, tail, t0)
    return PartAnalysis(**head)


def _hold(head: dict, t, x1, span, settings, resolution: float, tail: float | None,
          shot: dict) -> PartAnalysis:
    """Measure a hold about its set point and shoot the model there."""
    y_d = head['reference'][0]
    prediction = _predict(settings, y_d, shot) if settings is not None else None
    duration = span[1] - span[0]
    if tail is None:            # auto: half the part, but at least 2.5 predicted periods
        tail = DEFAULT_TAIL
        if prediction is not None and prediction.cycle is not None and duration > 0:
            tail = min(1.0, max(DEFAULT_TAIL, 2.5 * prediction.cycle.period / duration))
    measured = sse = None
    if t.size >= 3:
        found = limit_cycle((t, x1), tail=tail, tol=resolution, setpoint=y_d)
        measured = MeasuredCycle(**{k.name: found[k.name] for k in fields(MeasuredCycle)}) \
            if found else None
        sse = steady_state_error((t, x1), tail=tail, tol=resolution, setpoint=y_d)
    settled = x1[t >= span[1] - tail * duration] - y_d
    relative_error = None
    if measured is not None and prediction is not None and prediction.cycle is not None:
        relative_error = measured.relative_error(prediction.cycle)
    return PartAnalysis(**head, setpoint=y_d, tail=tail, measured=measured,
                        steady_state_error=sse,
                        peak_abs_error_tail=float(abs(settled).max()) if settled.size else None,
                        prediction=prediction, relative_error=relative_error)


def _ramp(head: dict, t, x1, reference, span, settings, tail: float | None,
          t0: float) -> PartAnalysis:
    """Measure the tracking error over a ramp's tail; the steady sliding the model predicts."""
    v = float(np.mean(reference[:, 1]))
    tail = DEFAULT_TAIL if tail is None else tail
    since = span[1] - tail * (span[1] - span[0])
    mine = t >= since
    tracking = None
    if mine.sum() >= 3:
        error = x1[mine] - reference[mine, 0]
        tracking = MeasuredTracking(
            error=float(error.mean()), error_spread=robust_spread(error),
            velocity=float(np.polyfit(t[mine] - t[mine][0], x1[mine], 1)[0]),
            since=_since(since, t0))
    prediction = _sliding(settings, v) if settings is not None else None
    relative_error = None
    if tracking is not None and prediction is not None and prediction.sliding is not None:
        relative_error = tracking.relative_error(prediction.sliding)
    return PartAnalysis(**head, velocity=v, tail=tail, tracking=tracking,
                        prediction=prediction, relative_error=relative_error)


def _predict(settings: ControllerSettings, setpoint: float, shot: dict) -> Prediction:
    """
    Return the shooting method's prediction for a hold at ``setpoint`` [rad] under ``settings``.

    The arm is taken to be the controller's model. ``shot`` caches the
    answers per loop, for holds at the same set point.
    """
    if math.isfinite(settings.torque_limit):
        return Prediction('not-modelled', 'the shooting method does not model a torque limit')
    from .shooting import find_cycle, ShootingError

    spec = settings.spec.replace(setpoint=setpoint)
    if spec not in shot:
        try:
            shot[spec] = Prediction('cycle', cycle=find_cycle(spec))
        except ShootingError as err:
            shot[spec] = Prediction('no-cycle', str(err))
    return shot[spec]


def _sliding(settings: ControllerSettings, velocity: float) -> Prediction:
    """
    Return the loop's steady state along a ramp at ``velocity`` [rad/s] under ``settings``.

    The arm is taken to be the controller's model; "not-sliding" when it has
    none (analysis.tracking says why) or its command exceeds the torque limit.
    """
    from .tracking import sliding

    try:
        steady = sliding(settings.spec, velocity)
    except ModelError as err:
        return Prediction('not-sliding', str(err))
    if abs(steady.torque) > settings.torque_limit:
        return Prediction('not-sliding', f'sliding at {velocity:g} rad/s needs '
                                         f'{steady.torque:.4g} N m, beyond the torque limit '
                                         f'{settings.torque_limit:g} N m')
    return Prediction('sliding', sliding=steady)


def _resolution(x1) -> float:
    """
    Return the encoder quantum [rad] that the samples show.

    ENCODER_RESOLUTION is returned when it cannot be told from them.
    """
    q = smallest_step(x1)
    return q if q > 1e-9 else ENCODER_RESOLUTION
