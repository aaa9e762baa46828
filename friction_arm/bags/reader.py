"""
Reading experiment bags: :func:`read_bag` and the :class:`ExperimentBag` it gives.

:func:`read_bag` gives an :class:`ExperimentBag` of numpy arrays and its
:meth:`~ExperimentBag.segments`, one per ``/arm/controller/config``
message. A bag whose writer was killed has no ``metadata.yaml`` and, for
MCAP, no summary or footer: it is *unfinished*, and is read from its
storage file up to the last complete record (``ExperimentBag.complete`` is
False and ``note`` says what was recovered). A finished bag that cannot be
read to its end is *truncated*; that, a missing topic or a folder that is no
bag raise :class:`~friction_arm.bags.contract.BagError` with a one-line
message.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import struct
from typing import Iterable, Iterator

import numpy as np
import yaml

from .contract import (
    arm_value, BagError, COMMAND, COMMAND_TOPICS, CONFIG, decode_diagnostics, decode_float64,
    decode_joint_state, decode_string, DIAGNOSTICS, ESTIMATE, EVENTS, JOINT_STATES,
    PARAMETER_EVENTS, REQUIRED_TOPICS, TORQUE
)
from .timing import Figures, STATUS


@dataclass
class ConfigMessage:
    """One /arm/controller/config message: from ``t`` [s] on, the document ``doc`` holds."""

    t: float
    doc: dict


@dataclass
class LoopEvent:
    """
    One /arm/events message: what the analyzer's watch or cure did (``doc``).

    ``t`` [s] is its log time, the stamp of the last sample published before
    it (docs/bag-contract.md); :meth:`ExperimentBag.segment_of_event` gives the
    segment a gain change it reports starts; ``doc["event"]`` names it.
    """

    t: float
    doc: dict

    @property
    def name(self) -> str:
        return str(self.doc.get('event', '?'))


@dataclass
class Recording:
    """
    The contract's time series; times in seconds (header stamps, else log time).

    t, x1, effort: one entry per /arm/joint_states sample (effort NaN where
    absent); torque_t, torque, arrival: the commands, the time of the sample
    each answers, its torque [N m] and when it arrived (/arm/joint_command: its
    stamp and log time; /arm/torque_command, the layout before: its log time
    for both); reference (m, 2): the reference [y_d rad, dy_d/dt rad/s] each
    command regulated to (its position and velocity; a command without them,
    of the layouts before, reads as the origin [0, 0], which its controller
    regulated to: :attr:`ExperimentBag.reference_missing` counts them; a
    missing velocity alone reads as 0); estimate_t, estimate (n, 2):
    /arm/state_estimate [xhat1, xhat2] (xhat2 NaN where absent).
    """

    t: np.ndarray
    x1: np.ndarray
    effort: np.ndarray
    torque_t: np.ndarray
    torque: np.ndarray
    arrival: np.ndarray
    estimate_t: np.ndarray
    estimate: np.ndarray
    reference: np.ndarray

    def sample_reference(self) -> np.ndarray:
        """
        Return the reference (n, 2) [rad, rad/s] the command answering each sample regulated to.

        The command stamped with the sample's time, else the last one stamped
        before it, moved on by its velocity (a sample whose command was lost
        keeps a ramp a ramp; the first command for samples before any; the
        origin without commands). A bag whose commands carry no reference reads
        as the origin, which its controller regulated to.
        """
        if self.reference.size == 0:
            return np.zeros((self.t.size, 2))
        answering = np.clip(np.searchsorted(self.torque_t, self.t, side='right') - 1, 0, None)
        reference = self.reference[answering].copy()
        reference[:, 0] += reference[:, 1] * np.maximum(self.t - self.torque_t[answering], 0.0)
        return reference

    def between(self, start: float, end: float) -> dict:
        """Return the arrays cut to start <= time < end as keyword arguments of a Recording."""
        m = (self.t >= start) & (self.t < end)
        mu = (self.torque_t >= start) & (self.torque_t < end)
        me = (self.estimate_t >= start) & (self.estimate_t < end)
        return {'t': self.t[m], 'x1': self.x1[m], 'effort': self.effort[m],
                'torque_t': self.torque_t[mu], 'torque': self.torque[mu],
                'arrival': self.arrival[mu], 'reference': self.reference[mu],
                'estimate_t': self.estimate_t[me], 'estimate': self.estimate[me]}


@dataclass
class Segment(Recording):
    """
    The part of a bag under one controller configuration, [t_start, t_end) [s].

    The recording cut to the segment; ``config`` is its controller
    configuration document.
    """

    index: int
    t_start: float
    t_end: float
    config: dict

    @property
    def settings(self):
        """Return the config as ControllerSettings (ModelError if it is not a valid one)."""
        from ..model.controller import ControllerSettings
        return ControllerSettings.from_config(self.config)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass
class ExperimentBag(Recording):
    """
    The contract topics of a bag: the recording, and what the bag says about it.

    configs: the /arm/controller/config messages in time order; counts:
    messages per topic as stored; parameter_events: their number;
    command_topic: the topic the commands came on (COMMAND, or TORQUE in a
    bag of the layout before: then which sample a command answers is only
    known from when it was logged, see :attr:`timing_note`); reports: the
    realtime plant's timing figures on /diagnostics
    (:class:`~friction_arm.bags.timing.Figures`, in time order); events: the
    /arm/events messages (:class:`LoopEvent`, in time order);
    reference_missing: how many commands carried no reference (read as the
    origin, see :attr:`reference_note`). Times are as stamped; :attr:`t0` is
    the first sample's.
    """

    path: Path
    storage: str
    complete: bool
    note: str | None
    configs: list
    counts: dict
    parameter_events: int
    duplicates: int = 0
    extra: dict = field(default_factory=dict)
    command_topic: str = COMMAND
    reports: list = field(default_factory=list)
    events: list = field(default_factory=list)
    reference_missing: int = 0

    @property
    def clock(self) -> str:
        """
        Return "lockstep" or "realtime": the clock the samples were stamped by.

        Realtime stamps are wall-clock seconds since 1970 (docs/bag-contract.md),
        lockstep stamps simulated time, which starts at 0 by default; a bag
        whose first sample is stamped after 2001 is taken as realtime.
        """
        return 'realtime' if self.t0 > 1e9 else 'lockstep'

    @property
    def timing(self):
        """Return the realtime figures of the whole run (Figures), else the last window's."""
        runs = [f for f in self.reports if f.scope == 'run']
        return runs[-1] if runs else (self.reports[-1] if self.reports else None)

    @property
    def timing_note(self) -> str | None:
        """Say what the bag cannot tell about timing (None: nothing)."""
        if self.command_topic == TORQUE:
            return (f'commands on {TORQUE} (std_msgs/Float64, the layout before) carry no '
                    f'stamp: each is taken to answer the last sample logged before it, so '
                    f'their timing is approximate')
        return None

    @property
    def reference_note(self) -> str | None:
        """Say which commands' reference the bag does not hold (None: every command's)."""
        if not self.reference_missing:
            return None
        return (f'{self.reference_missing} of {self.torque.size} commands carry no reference '
                f'(the layout before): read as the origin [0, 0], which their controller '
                f'regulated to')

    @property
    def t0(self) -> float:
        """
        Time [s] of the first sample as stamped.

        The time is simulated time, or seconds since 1970 on a wall clock. Without
        samples it is the first config message's time, else 0.
        """
        if self.t.size:
            return float(self.t[0])
        return self.configs[0].t if self.configs else 0.0

    def segments(self) -> list[Segment]:
        """Return one segment per config message (the first also covers samples before it)."""
        if not self.configs:
            return []
        starts = [c.t for c in self.configs]
        ends = starts[1:] + [math.inf]
        out = []
        for i, (cfg, end) in enumerate(zip(self.configs, ends)):
            arrays = self.between(-math.inf if i == 0 else cfg.t, end)
            t = arrays['t']
            t_start = min(cfg.t, float(t[0])) if i == 0 and t.size else cfg.t
            t_end = end if math.isfinite(end) else (float(t[-1]) if t.size else t_start)
            out.append(Segment(index=i, t_start=t_start, t_end=t_end, config=cfg.doc, **arrays))
        return out

    def segment_of(self, t: float) -> int | None:
        """Return the index of the segment holding time ``t`` [s] (None: no config message)."""
        if not self.configs:
            return None
        return max(0, int(np.searchsorted([c.t for c in self.configs], t, side='right')) - 1)

    def segment_of_event(self, event: LoopEvent) -> int | None:
        """
        Return the index of the segment an event starts or falls in (None: no config message).

        An event is logged at the last sample before it, and a gain change it
        reports holds from half a sample after that sample (the controller's
        config ``stamp``): the event counts one sample (the median spacing of
        the samples) later, which takes in that config message and no later
        one (the next could only be stamped a sample and a half after), with
        no rounding of the half to decide it.
        """
        dt = float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.0
        return self.segment_of(event.t + dt)


def _storage_files(path: Path) -> list[Path]:
    return sorted([*path.glob('*.mcap'), *path.glob('*.db3')])


def _iter_rosbags(path: Path) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield (topic, msgtype, log time ns, data) via rosbags: a bag folder, or a bare .db3 file."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        for conn, t_ns, data in reader.messages():
            yield conn.topic, conn.msgtype, t_ns, data


def _iter_unfinished_mcap(path: Path):
    """
    Yield messages of an MCAP file without summary or footer, up to its last complete record.

    Read with the ``mcap`` package's stream reader, which goes record by
    record (chunks included) and stops where the data ends.
    """
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels = {}, {}
    with path.open('rb') as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ''))
                elif isinstance(record, Message) and record.channel_id in channels:
                    topic, msgtype = channels[record.channel_id]
                    yield topic, msgtype, record.log_time, record.data
        except InvalidMagic:
            raise BagError(f'{path} is not an MCAP file') from None
        except (McapError, EOFError, struct.error, ValueError):
            return                            # the writer stopped inside this record


def _messages(path: Path, state: dict):
    """(topic, msgtype, log time [ns], data) of every message; sets storage, complete in state."""
    if not path.exists():
        raise BagError(f'no bag at {path}: no such file or folder')
    if not path.is_dir():
        raise BagError(f'{path} is not a bag: a bag is a folder with metadata.yaml')
    files = _storage_files(path)
    if (path / 'metadata.yaml').exists():
        state['complete'] = True
        try:
            meta = yaml.safe_load((path / 'metadata.yaml').read_text())
            state['storage'] = meta['rosbag2_bagfile_information']['storage_identifier']
        except Exception:  # noqa: BLE001
            raise BagError(f'{path}/metadata.yaml is not rosbag2 metadata') from None
        return _iter_rosbags(path)
    if not files:
        raise BagError(f'{path} is not a bag: no metadata.yaml and no .mcap or .db3 file')
    if len(files) > 1:
        raise BagError(f'{path} has no metadata.yaml and several storage files; cannot tell '
                       f'their order')
    state['complete'] = False
    if files[0].suffix == '.db3':
        state['storage'] = 'sqlite3'
        return _iter_rosbags(files[0])
    state['storage'] = 'mcap'
    return _iter_unfinished_mcap(files[0])


def _reading_error(path: Path, err: Exception) -> BagError:
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    lowered = text.lower()
    if any(word in lowered for word in ('truncated', 'magic', 'footer', 'summary', 'unexpected',
                                        'size mismatch', 'checksum', 'short', 'exceeds')):
        return BagError(f'bag {path} is truncated or damaged: {text}')
    return BagError(f'cannot read bag {path}: {text}')


def read_bag(path, require: Iterable[str] = REQUIRED_TOPICS) -> ExperimentBag:
    """
    Read an experiment bag (see the module docstring).

    ``require``: topics that must have messages (BagError if one has none).
    """
    path = Path(path)
    state: dict = {}
    js_t, js_x, js_e = [], [], []
    u_t, u_arr, u, ref = [], [], [], []
    legacy_t, legacy = [], []
    reports = []
    est_t, est = [], []
    configs = []
    events = []
    counts: dict[str, int] = {}
    n_events = 0
    extra: dict = {}
    try:
        for topic, msgtype, log_ns, data in _messages(path, state):
            counts[topic] = counts.get(topic, 0) + 1
            if topic == JOINT_STATES:
                stamp, names, pos, _, eff = decode_joint_state(data)
                x1 = arm_value(names, pos)
                if x1 is None:
                    continue
                effort = arm_value(names, eff)
                js_t.append(stamp)
                js_x.append(x1)
                js_e.append(math.nan if effort is None else effort)
            elif topic == COMMAND:
                stamp, names, pos, vel, eff = decode_joint_state(data)
                torque = arm_value(names, eff)
                if torque is None:
                    continue
                u_t.append(stamp)
                u_arr.append(log_ns)
                u.append(torque)
                ref.append((arm_value(names, pos), arm_value(names, vel)))
            elif topic == TORQUE:
                legacy_t.append(log_ns)
                legacy.append(decode_float64(data))
            elif topic == DIAGNOSTICS:
                for name, _, _, values in decode_diagnostics(data):
                    if name == STATUS:
                        reports.append((log_ns, Figures.from_values(values)))
            elif topic == ESTIMATE:
                stamp, names, pos, vel, _ = decode_joint_state(data)
                if len(pos):
                    est_t.append(stamp)
                    est.append((pos[0], vel[0] if len(vel) else math.nan))
            elif topic == CONFIG:
                text = decode_string(data)
                try:
                    doc = yaml.safe_load(text)
                except yaml.YAMLError as err:
                    raise BagError(f'bag {path}: a {CONFIG} message is not YAML: '
                                   f'{str(err).splitlines()[0]}') from None
                if not isinstance(doc, dict):
                    raise BagError(f'bag {path}: a {CONFIG} message is not a YAML mapping')
                t_cfg = doc.get('stamp')
                configs.append(ConfigMessage(float(t_cfg) if isinstance(t_cfg, (int, float))
                                             else log_ns * 1e-9, doc))
            elif topic == EVENTS:
                try:
                    doc = json.loads(decode_string(data))
                except json.JSONDecodeError as err:
                    raise BagError(f'bag {path}: an {EVENTS} message is not JSON: {err}') from None
                if not isinstance(doc, dict):
                    raise BagError(f'bag {path}: an {EVENTS} message is not a JSON object')
                events.append(LoopEvent(log_ns * 1e-9, doc))
            elif topic == PARAMETER_EVENTS:
                n_events += 1
            else:
                extra.setdefault(topic, msgtype)
    except BagError:
        raise
    except FileNotFoundError as err:
        raise BagError(f'cannot read bag {path}: {err}') from None
    except (ValueError, struct.error, UnicodeDecodeError) as err:
        raise BagError(f'bag {path} holds a message that is not what the contract says: '
                       f'{err}') from None
    except Exception as err:  # noqa: BLE001 - rosbags' ReaderError and friends
        raise _reading_error(path, err) from None
    missing = [topic for topic in require if topic != COMMAND and not counts.get(topic)]
    if missing:
        raise BagError(f"bag {path} has no messages on {', '.join(missing)}")
    command_topic = COMMAND
    if not u and legacy:
        command_topic, u_t, u_arr, u = TORQUE, legacy_t, legacy_t, legacy
        ref = [(None, None)] * len(legacy)
    elif not u and COMMAND_TOPICS[0] in require:
        raise BagError(f"bag {path} has no commands: no messages on {' or '.join(COMMAND_TOPICS)}")

    t = np.array(js_t, dtype=np.int64)
    order = np.argsort(t, kind='stable')
    t = t[order]
    keep = np.concatenate(([True], np.diff(t) != 0)) if t.size else np.zeros(0, bool)
    duplicates = int(t.size - keep.sum())
    ut = np.array(u_t, dtype=np.int64)
    uorder = np.argsort(ut, kind='stable')
    et = np.array(est_t, dtype=np.int64)
    eorder = np.argsort(et, kind='stable')
    est_arr = np.array(est, dtype=float).reshape(-1, 2)[eorder]
    no_reference = sum(y_d is None for y_d, _ in ref)
    ref_arr = np.array([(0.0 if y_d is None else y_d, 0.0 if v_d is None else v_d)
                        for y_d, v_d in ref], dtype=float).reshape(-1, 2)[uorder]
    configs.sort(key=lambda c: c.t)
    note = None
    if not state.get('complete', True):
        samples = (f'samples up to {(t[-1] - t[0]) * 1e-9:.6g} s after the first' if t.size
                   else 'no samples')
        note = (f'unfinished bag (its writer did not close it): read {sum(counts.values())} '
                f'messages, {samples}')
    return ExperimentBag(
        path=path, storage=state.get('storage', '?'), complete=state.get('complete', True),
        note=note, t=t[keep] * 1e-9, x1=np.array(js_x, dtype=float)[order][keep],
        effort=np.array(js_e, dtype=float)[order][keep], torque_t=ut[uorder] * 1e-9,
        torque=np.array(u, dtype=float)[uorder],
        arrival=np.array(u_arr, dtype=np.int64)[uorder] * 1e-9, reference=ref_arr,
        estimate_t=et[eorder] * 1e-9, estimate=est_arr, configs=configs, counts=counts,
        parameter_events=n_events,
        duplicates=duplicates, extra=extra, command_topic=command_topic,
        reports=[f for _, f in sorted(reports, key=lambda r: r[0])],
        events=sorted(events, key=lambda e: e.t), reference_missing=no_reference)
