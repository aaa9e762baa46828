"""Experiment bags (shared/reference/bag-contract.md): write and read them with rosbags.

Writing: :class:`BagWriter` wraps ``rosbags.rosbag2.Writer`` (rosbag2 version 9,
MCAP by default, SQLite3 on request). It writes serialized messages as they
are (the recorder's ``raw=True`` subscriptions) or builds the contract
messages from numbers (``joint_state``, ``torque``, ``estimate``, ``config``).
:meth:`BagWriter.flush` makes everything written so far durable against the
writing process being killed: for MCAP it closes the pending chunk and
flushes the file, for SQLite3 it commits. The recorder calls it every half
second.

Reading: :func:`read_bag` gives an :class:`ExperimentBag` of numpy arrays and
its :meth:`~ExperimentBag.segments`, one per ``/arm/controller/config``
message. A bag whose writer was killed has no ``metadata.yaml`` and, for
MCAP, no summary or footer: it is *unfinished*, and is read from its
storage file up to the last complete record (``ExperimentBag.complete`` is
False and ``note`` says what was recovered). A finished bag that cannot be
read to its end is *truncated*; that, a missing topic or a folder that is no
bag raise :class:`BagError` with a one-line message.

The helpers at the top serialize and deserialize the contract's message
types with rosbags' typestore; the nodes use them too, for the raw
messages they publish and take.
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import yaml

JOINT_STATES = "/arm/joint_states"
TORQUE = "/arm/torque_command"
ESTIMATE = "/arm/state_estimate"
CONFIG = "/arm/controller/config"
PARAMETER_EVENTS = "/parameter_events"
CONTRACT_TOPICS = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    TORQUE: "std_msgs/msg/Float64",
    ESTIMATE: "sensor_msgs/msg/JointState",
    CONFIG: "std_msgs/msg/String",
    PARAMETER_EVENTS: "rcl_interfaces/msg/ParameterEvent",
}
REQUIRED_TOPICS = (JOINT_STATES, TORQUE, CONFIG)
JOINT_NAME = "arm"


class BagError(RuntimeError):
    """A bag that cannot be read or written; the message is one line."""


# --------------------------------------------------------------------------- messages

@functools.cache
def typestore():
    """rosbags' ROS 2 Jazzy types: the one CDR (de)serializer of the bags and the nodes."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _deserialize(data, msgtype: str):
    """rosbags' deserialization of ``data``; ValueError (one line) if it is not a ``msgtype``."""
    from rosbags.serde import SerdeError

    try:
        return typestore().deserialize_cdr(data, msgtype)
    except SerdeError as err:
        raise ValueError(f"not a {msgtype}: {err}") from None


def _message(msgtype: str, **fields):
    return typestore().types[msgtype](**fields)


def _time(t_ns: int):
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _message("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)


def _values(value: float | None) -> np.ndarray:
    return np.array(() if value is None else (value,), dtype=np.float64)


def encode_joint_state(t_ns: int, position: float, effort: float | None = None,
                       velocity: float | None = None) -> bytes:
    """Serialized sensor_msgs/JointState stamped t_ns [ns], name ["arm"], one value per field given."""
    header = _message("std_msgs/msg/Header", stamp=_time(t_ns), frame_id="")
    msg = _message("sensor_msgs/msg/JointState", header=header, name=[JOINT_NAME],
                   position=_values(position), velocity=_values(velocity),
                   effort=_values(effort))
    return bytes(typestore().serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def encode_float64(value: float) -> bytes:
    """Serialized std_msgs/Float64."""
    msg = _message("std_msgs/msg/Float64", data=float(value))
    return bytes(typestore().serialize_cdr(msg, "std_msgs/msg/Float64"))


def encode_string(text: str) -> bytes:
    """Serialized std_msgs/String."""
    msg = _message("std_msgs/msg/String", data=text)
    return bytes(typestore().serialize_cdr(msg, "std_msgs/msg/String"))


def decode_joint_state(data):
    """(stamp_ns, names, position, velocity, effort) of a serialized JointState."""
    msg = _deserialize(data, "sensor_msgs/msg/JointState")
    stamp = msg.header.stamp
    return (stamp.sec * 1_000_000_000 + stamp.nanosec, tuple(msg.name),
            tuple(msg.position.tolist()), tuple(msg.velocity.tolist()), tuple(msg.effort.tolist()))


def decode_float64(data) -> float:
    """The value of a serialized std_msgs/Float64."""
    return float(_deserialize(data, "std_msgs/msg/Float64").data)


def decode_string(data) -> str:
    """The text of a serialized std_msgs/String."""
    return _deserialize(data, "std_msgs/msg/String").data


def stamp_ns(data) -> int:
    """header.stamp [ns] of a serialized message whose first field is a std_msgs/Header.

    Only the header is deserialized (rosbags' deserializer of std_msgs/Header
    run on the start of the payload, after the 4-byte CDR encapsulation).
    """
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a CDR payload")
    header = typestore().get_msgdef("std_msgs/msg/Header")
    read = header.deserialize_cdr_le if data[1] else header.deserialize_cdr_be
    try:
        stamp = read(memoryview(data)[4:], 0, header.cls, typestore())[0].stamp
    except (struct.error, UnicodeDecodeError) as err:
        raise ValueError(f"no std_msgs/msg/Header at the start: {err}") from None
    return stamp.sec * 1_000_000_000 + stamp.nanosec


# --------------------------------------------------------------------------- writing

class BagWriter:
    """A rosbag2 bag being written (a context manager; see the module docstring).

    ``storage`` is "mcap" or "sqlite3". ``write_raw(topic, t_ns, data)`` writes
    one serialized message; topics are added on first use (the contract
    topics know their types, others need ``add_topic``).
    """

    def __init__(self, path, storage: str = "mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise BagError(f"storage must be mcap or sqlite3, got {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; a bag is always written to a new folder")
        if not self.path.absolute().parent.is_dir():
            raise BagError(f"cannot create bag {self.path}: folder "
                           f"{self.path.absolute().parent} does not exist")
        self.storage_name = storage
        self._writer = Writer(self.path, version=9, storage_plugin=plugins[storage])
        self._writer.open()
        self._typestore = typestore()
        self._connections = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str | None = None):
        """Register ``topic`` (type from the contract unless given); returns its connection."""
        if topic in self._connections:
            return self._connections[topic]
        msgtype = msgtype or CONTRACT_TOPICS.get(topic)
        if msgtype is None:
            raise BagError(f"type of topic {topic} unknown: give it")
        try:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
        except Exception as err:  # noqa: BLE001 - rosbags raises several kinds
            raise BagError(f"cannot add topic {topic} ({msgtype}): {err}") from None
        self._connections[topic] = conn
        self.counts[topic] = 0
        return conn

    def write_raw(self, topic: str, t_ns: int, data) -> None:
        conn = self._connections.get(topic) or self.add_topic(topic)
        self._writer.write(conn, int(t_ns), data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make every message written so far survive a kill of this process."""
        storage = self._writer.storage
        if storage is None:
            return
        if self.storage_name == "mcap":
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()

    def abort(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.abort()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    # contract messages from numbers
    def joint_state(self, t: float, position: float, effort: float | None = None) -> None:
        t_ns = round(t * 1e9)
        self.write_raw(JOINT_STATES, t_ns, encode_joint_state(t_ns, position, effort))

    def torque(self, t: float, u: float) -> None:
        self.write_raw(TORQUE, round(t * 1e9), encode_float64(u))

    def estimate(self, t: float, xhat1: float, xhat2: float | None = None) -> None:
        t_ns = round(t * 1e9)
        self.write_raw(ESTIMATE, t_ns, encode_joint_state(t_ns, xhat1, velocity=xhat2))

    def config(self, t: float, doc: dict) -> None:
        self.write_raw(CONFIG, round(t * 1e9), encode_string(yaml.safe_dump(doc, sort_keys=False)))


# --------------------------------------------------------------------------- reading

@dataclass
class ConfigMessage:
    """One /arm/controller/config message: from ``t`` [s] on, the document ``doc`` holds."""

    t: float
    doc: dict


@dataclass
class Recording:
    """The contract's time series; times in seconds (header stamps, else log time).

    t, x1, effort: one entry per /arm/joint_states sample (effort NaN where
    absent); torque_t, torque: /arm/torque_command; estimate_t, estimate
    (n, 2): /arm/state_estimate [xhat1, xhat2] (xhat2 NaN where absent).
    """

    t: np.ndarray
    x1: np.ndarray
    effort: np.ndarray
    torque_t: np.ndarray
    torque: np.ndarray
    estimate_t: np.ndarray
    estimate: np.ndarray

    def between(self, start: float, end: float) -> dict:
        """The arrays cut to start <= time < end, by name (keyword arguments of a Recording)."""
        m = (self.t >= start) & (self.t < end)
        mu = (self.torque_t >= start) & (self.torque_t < end)
        me = (self.estimate_t >= start) & (self.estimate_t < end)
        return {"t": self.t[m], "x1": self.x1[m], "effort": self.effort[m],
                "torque_t": self.torque_t[mu], "torque": self.torque[mu],
                "estimate_t": self.estimate_t[me], "estimate": self.estimate[me]}


@dataclass
class Segment(Recording):
    """The part of a bag under one controller configuration, [t_start, t_end) [s].

    The recording cut to the segment; ``config`` is its controller
    configuration document.
    """

    index: int
    t_start: float
    t_end: float
    config: dict

    @property
    def settings(self):
        """The config as ControllerSettings (ModelError if it is not a valid one)."""
        from .model.controller import ControllerSettings
        return ControllerSettings.from_config(self.config)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass
class ExperimentBag(Recording):
    """The contract topics of a bag: the recording, and what the bag says about it.

    configs: the /arm/controller/config messages in time order; counts:
    messages per topic as stored; parameter_events: their number.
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

    def segments(self) -> list[Segment]:
        """One segment per config message (the first also covers samples before it)."""
        if not self.configs:
            return []
        starts = [c.t for c in self.configs]
        ends = starts[1:] + [math.inf]
        out = []
        for i, (cfg, end) in enumerate(zip(self.configs, ends)):
            arrays = self.between(-math.inf if i == 0 else cfg.t, end)
            t = arrays["t"]
            t_start = min(cfg.t, float(t[0])) if i == 0 and t.size else cfg.t
            t_end = end if math.isfinite(end) else (float(t[-1]) if t.size else t_start)
            out.append(Segment(index=i, t_start=t_start, t_end=t_end, config=cfg.doc, **arrays))
        return out


def _storage_files(path: Path) -> list[Path]:
    return sorted([*path.glob("*.mcap"), *path.glob("*.db3")])


def _iter_rosbags(path: Path) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, log time ns, data) via rosbags: a bag folder, or a bare .db3 file."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        for conn, t_ns, data in reader.messages():
            yield conn.topic, conn.msgtype, t_ns, data


def _iter_unfinished_mcap(path: Path):
    """Messages of an MCAP file without summary or footer, up to its last complete record.

    Read with the ``mcap`` package's stream reader, which goes record by
    record (chunks included) and stops where the data ends.
    """
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels = {}, {}
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                elif isinstance(record, Message) and record.channel_id in channels:
                    topic, msgtype = channels[record.channel_id]
                    yield topic, msgtype, record.log_time, record.data
        except InvalidMagic:
            raise BagError(f"{path} is not an MCAP file") from None
        except (McapError, EOFError, struct.error, ValueError):
            return                            # the writer stopped inside this record


def _messages(path: Path, state: dict):
    """(topic, msgtype, log time ns, data) of every message; sets storage/complete/note in state."""
    if not path.exists():
        raise BagError(f"no bag at {path}: no such file or folder")
    if not path.is_dir():
        raise BagError(f"{path} is not a bag: a bag is a folder with metadata.yaml")
    files = _storage_files(path)
    if (path / "metadata.yaml").exists():
        state["complete"] = True
        try:
            meta = yaml.safe_load((path / "metadata.yaml").read_text())
            state["storage"] = meta["rosbag2_bagfile_information"]["storage_identifier"]
        except Exception:  # noqa: BLE001
            raise BagError(f"{path}/metadata.yaml is not rosbag2 metadata") from None
        return _iter_rosbags(path)
    if not files:
        raise BagError(f"{path} is not a bag: no metadata.yaml and no .mcap or .db3 file")
    if len(files) > 1:
        raise BagError(f"{path} has no metadata.yaml and several storage files; cannot tell "
                       f"their order")
    state["complete"] = False
    if files[0].suffix == ".db3":
        state["storage"] = "sqlite3"
        return _iter_rosbags(files[0])
    state["storage"] = "mcap"
    return _iter_unfinished_mcap(files[0])


def _reading_error(path: Path, err: Exception) -> BagError:
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    lowered = text.lower()
    if any(word in lowered for word in ("truncated", "magic", "footer", "summary", "unexpected",
                                        "size mismatch", "checksum", "short", "exceeds")):
        return BagError(f"bag {path} is truncated or damaged: {text}")
    return BagError(f"cannot read bag {path}: {text}")


def read_bag(path, require: Iterable[str] = REQUIRED_TOPICS) -> ExperimentBag:
    """Read an experiment bag (see the module docstring); ``require``: topics that must have messages."""
    path = Path(path)
    state: dict = {}
    js_t, js_x, js_e = [], [], []
    u_t, u = [], []
    est_t, est = [], []
    configs = []
    counts: dict[str, int] = {}
    n_events = 0
    extra: dict = {}
    try:
        for topic, msgtype, log_ns, data in _messages(path, state):
            counts[topic] = counts.get(topic, 0) + 1
            if topic == JOINT_STATES:
                stamp, names, pos, _, eff = decode_joint_state(data)
                i = names.index(JOINT_NAME) if JOINT_NAME in names else 0
                if len(pos) <= i:
                    continue
                js_t.append(stamp)
                js_x.append(pos[i])
                js_e.append(eff[i] if len(eff) > i else math.nan)
            elif topic == TORQUE:
                u_t.append(log_ns)
                u.append(decode_float64(data))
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
                    raise BagError(f"bag {path}: a {CONFIG} message is not YAML: "
                                   f"{str(err).splitlines()[0]}") from None
                if not isinstance(doc, dict):
                    raise BagError(f"bag {path}: a {CONFIG} message is not a YAML mapping")
                t_cfg = doc.get("stamp")
                configs.append(ConfigMessage(float(t_cfg) if isinstance(t_cfg, (int, float))
                                             else log_ns * 1e-9, doc))
            elif topic == PARAMETER_EVENTS:
                n_events += 1
            else:
                extra.setdefault(topic, msgtype)
    except BagError:
        raise
    except FileNotFoundError as err:
        raise BagError(f"cannot read bag {path}: {err}") from None
    except (ValueError, struct.error, UnicodeDecodeError) as err:
        raise BagError(f"bag {path} holds a message that is not what the contract says: "
                       f"{err}") from None
    except Exception as err:  # noqa: BLE001 - rosbags' ReaderError and friends
        raise _reading_error(path, err) from None
    missing = [topic for topic in require if not counts.get(topic)]
    if missing:
        raise BagError(f"bag {path} has no messages on {', '.join(missing)}")

    t = np.array(js_t, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.concatenate(([True], np.diff(t) != 0)) if t.size else np.zeros(0, bool)
    duplicates = int(t.size - keep.sum())
    ut = np.array(u_t, dtype=np.int64)
    uorder = np.argsort(ut, kind="stable")
    et = np.array(est_t, dtype=np.int64)
    eorder = np.argsort(et, kind="stable")
    est_arr = np.array(est, dtype=float).reshape(-1, 2)[eorder]
    configs.sort(key=lambda c: c.t)
    note = None
    if not state.get("complete", True):
        end = f"{t[-1] * 1e-9:.6g} s" if t.size else "its start"
        note = (f"unfinished bag (its writer did not close it): read {sum(counts.values())} "
                f"messages, samples up to t = {end}")
    return ExperimentBag(
        path=path, storage=state.get("storage", "?"), complete=state.get("complete", True),
        note=note, t=t[keep] * 1e-9, x1=np.array(js_x, dtype=float)[order][keep],
        effort=np.array(js_e, dtype=float)[order][keep], torque_t=ut[uorder] * 1e-9,
        torque=np.array(u, dtype=float)[uorder], estimate_t=et[eorder] * 1e-9,
        estimate=est_arr, configs=configs, counts=counts, parameter_events=n_events,
        duplicates=duplicates, extra=extra)


def write_experiment(path, t, x1, torque=None, configs=(), storage: str = "mcap",
                     effort=None, estimate=None) -> Path:
    """Write arrays as an experiment bag: a helper for tests and for tools that simulate.

    t, x1: samples [s], [rad]; torque: u per sample; configs: (t, doc) pairs;
    effort: torque applied per sample; estimate: (n, 2) [xhat1, xhat2].
    """
    with BagWriter(path, storage) as bag:
        for t_cfg, doc in configs:
            bag.config(t_cfg, doc)
        for k, tk in enumerate(np.asarray(t, dtype=float)):
            bag.joint_state(tk, float(x1[k]), None if effort is None else float(effort[k]))
            if torque is not None:
                bag.torque(tk, float(torque[k]))
            if estimate is not None:
                bag.estimate(tk, float(estimate[k][0]), float(estimate[k][1]))
    return Path(path)
