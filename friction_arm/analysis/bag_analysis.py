"""
A recorded experiment, gain segment by gain segment, next to the shooting method.

Per segment of a bag (one per ``/arm/controller/config`` message, see
:mod:`friction_arm.bags`): the limit cycle measured from the encoder samples
(peak of x1 and period, :func:`friction_arm.analysis.response.limit_cycle` on
the segment's settled tail), the shooting method's prediction for the
segment's gains and model, their relative differences, and the steady-state
error when the arm came to rest. :func:`analyze` gives a :class:`BagAnalysis`;
its ``as_dict()`` is what ``friction-arm analyze-bag --json`` writes.

Segment times count from the bag's first sample (``BagAnalysis.t0``, its
absolute stamp): a realtime bag is stamped in seconds since 1970.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from typing import Literal, TYPE_CHECKING

from .response import ENCODER_RESOLUTION, limit_cycle, smallest_step, steady_state_error
from ..bags import ExperimentBag, read_bag
from ..bags.timing import Figures
from ..model.params import ModelError

if TYPE_CHECKING:
    from .shooting import Cycle
    from ..bags import Segment
    from ..model.controller import ControllerSettings

_JSON_CYCLE = {'cycle': True, 'no-cycle': False, 'not-modelled': None}   # predicted.cycle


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
class Prediction:
    """
    The shooting method's answer for a segment's settings.

    ``status``: "cycle" (``cycle`` is the shooting Cycle), "no-cycle"
    (shooting found none; ``reason`` says why) or "not-modelled" (the
    settings are outside what shooting models; ``reason`` says what).
    """

    status: Literal['cycle', 'no-cycle', 'not-modelled']
    reason: str | None = None
    cycle: Cycle | None = None

    def as_dict(self) -> dict:
        """
        Return the prediction as a JSON-ready dict.

        This is {"cycle": True, **cycle.as_dict()} for a cycle, else
        {"cycle": False (no cycle) or None (not modelled), "reason": ...}.
        """
        if self.cycle is not None:
            return {'cycle': True, **self.cycle.as_dict()}
        return {'cycle': _JSON_CYCLE[self.status], 'reason': self.reason}


@dataclass(frozen=True)
class SegmentAnalysis:
    """
    One gain segment of a bag: what was measured and what shooting predicts.

    ``index``: the segment's place in the bag; [t_start, t_end) [s] from the
    bag's first sample, to the microsecond;
    ``samples``: encoder samples in it; ``gains``, ``compensation``: as its
    config message says; controller_poles, observer_poles (re, im) [1/s] of
    its settings, or ``config_error`` when the config is no valid settings;
    ``tail``: the fraction of the segment taken as settled; ``measured``: the
    limit cycle in the tail (None: none); ``steady_state_error`` [rad]: |x1|
    at the end if x1 settled in the tail (else None); ``peak_abs_x1_tail``
    [rad]; ``prediction``: shooting's (None: not asked for, or no settings);
    ``relative_error``: of the measured cycle against the predicted one, by
    quantity (None unless both exist).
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
    tail: float
    measured: MeasuredCycle | None
    steady_state_error: float | None
    peak_abs_x1_tail: float | None
    prediction: Prediction | None
    relative_error: dict | None

    def as_dict(self) -> dict:
        """
        Return the analysis as a JSON-ready dict.

        Keys without a value are left out (poles, config_error, predicted,
        relative_error).
        """
        out = {'segment': self.index, 't_start': self.t_start, 't_end': self.t_end,
               'samples': self.samples, 'gains': self.gains, 'compensation': self.compensation}
        if self.config_error is None:
            out['controller_poles'] = list(self.controller_poles)
            out['observer_poles'] = list(self.observer_poles)
        else:
            out['config_error'] = self.config_error
        out.update(tail=self.tail,
                   measured=None if self.measured is None else self.measured.as_dict(),
                   steady_state_error=self.steady_state_error,
                   peak_abs_x1_tail=self.peak_abs_x1_tail)
        if self.prediction is not None:
            out['predicted'] = self.prediction.as_dict()
        if self.relative_error is not None:
            out['relative_error'] = self.relative_error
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
    about timing (commands of the layout before), else None; ``events``: the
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

    def as_dict(self) -> dict:
        """JSON-ready: what ``friction-arm analyze-bag --json`` writes."""
        timing = None if self.timing is None else {
            'kept': self.timing.kept, 'message': self.timing.message(),
            **asdict(self.timing)}
        return {'bag': self.bag, 'storage': self.storage, 'complete': self.complete,
                'note': self.note, 'counts': self.counts, 'duplicates': self.duplicates,
                'encoder_resolution': self.encoder_resolution, 't0': self.t0,
                'clock': self.clock, 'realtime': timing, 'timing_note': self.timing_note,
                'segments': [segment.as_dict() for segment in self.segments],
                'events': list(self.events)}


def analyze(bag, tail: float | None = None, predict: bool = True) -> BagAnalysis:
    """
    Analyze ``bag``: a bag folder (BagError if it cannot be read), or one read already.

    A bag read is a :class:`~friction_arm.bags.ExperimentBag`. ``tail``:
    fraction of each segment taken as settled; None: half of it, or 2.5
    predicted periods if that is more. ``predict``: run the shooting method
    for each segment's settings.
    """
    data = bag if isinstance(bag, ExperimentBag) else read_bag(bag)
    resolution = _resolution(data.x1)
    return BagAnalysis(
        bag=str(data.path), storage=data.storage, complete=data.complete, note=data.note,
        counts=data.counts, duplicates=data.duplicates, encoder_resolution=resolution,
        t0=data.t0,
        segments=tuple(_segment(seg, resolution, tail, predict, data.t0)
                       for seg in data.segments()),
        clock=data.clock, timing=data.timing, timing_note=data.timing_note,
        events=tuple({'t': _since(e.t, data.t0), 'segment': data.segment_of_event(e),
                      **{k: v for k, v in e.doc.items() if k != 'stamp'}}
                     for e in data.events))


def _since(t: float, t0: float) -> float:
    """
    Return t - t0 [s], rounded to the microsecond.

    A float of seconds since 1970 is not finer.
    """
    return round(t - t0, 6)


def _segment(seg: Segment, resolution: float, tail: float | None, predict: bool,
             t0: float) -> SegmentAnalysis:
    """Analyze one segment; its times count from ``t0`` [s]."""
    try:
        settings = seg.settings
        poles, config_error = (settings.controller_poles, settings.observer_poles), None
    except ModelError as err:
        settings, poles, config_error = None, (None, None), str(err)
    prediction = _predict(settings) if predict and settings is not None else None
    if tail is None:            # auto: half the segment, but at least 2.5 predicted periods
        tail = 0.5
        if prediction is not None and prediction.cycle is not None and seg.duration > 0:
            tail = min(1.0, max(0.5, 2.5 * prediction.cycle.period / seg.duration))
    measured = sse = None
    if seg.t.size >= 3:
        found = limit_cycle((seg.t, seg.x1), tail=tail, tol=resolution)
        measured = MeasuredCycle(**{k.name: found[k.name] for k in fields(MeasuredCycle)}) \
            if found else None
        sse = steady_state_error((seg.t, seg.x1), tail=tail, tol=resolution)
    settled = seg.x1[seg.t >= seg.t_end - tail * seg.duration]
    relative_error = None
    if measured is not None and prediction is not None and prediction.cycle is not None:
        relative_error = measured.relative_error(prediction.cycle)
    return SegmentAnalysis(
        index=seg.index, t_start=_since(seg.t_start, t0), t_end=_since(seg.t_end, t0),
        samples=int(seg.t.size),
        gains=seg.config.get('gains'), compensation=seg.config.get('compensation'),
        controller_poles=poles[0], observer_poles=poles[1], config_error=config_error,
        tail=tail, measured=measured, steady_state_error=sse,
        peak_abs_x1_tail=float(abs(settled).max()) if settled.size else None,
        prediction=prediction, relative_error=relative_error)


def _predict(settings: ControllerSettings) -> Prediction:
    """
    Return the shooting method's prediction for a segment's settings.

    The arm is taken to be the controller's model.
    """
    if math.isfinite(settings.torque_limit):
        return Prediction('not-modelled', 'the shooting method does not model a torque limit')
    from .shooting import find_cycle, ShootingError

    try:
        cycle = find_cycle(settings.spec)
    except ShootingError as err:
        return Prediction('no-cycle', str(err))
    return Prediction('cycle', cycle=cycle)


def _resolution(x1) -> float:
    """
    Return the encoder quantum [rad] that the samples show.

    ENCODER_RESOLUTION is returned when it cannot be told from them.
    """
    q = smallest_step(x1)
    return q if q > 1e-9 else ENCODER_RESOLUTION
