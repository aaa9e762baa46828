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

The CDR helpers at the top encode and decode the contract's message types
directly (little-endian XCDR1, the layout rclpy and rosbags produce); they
are what the nodes use on their hot paths too.
"""

from __future__ import annotations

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


# --------------------------------------------------------------------------- CDR

CDR_LE = b"\x00\x01\x00\x00"
_JS_PE = struct.Struct("<iII4sII4sIdIId")            # name ["arm"], position [p], effort [e]
_JS_PVE = struct.Struct("<iII4sII4sIdI4xdI4xd")        # position, velocity and effort, one each
_JS_PV = struct.Struct("<iII4sII4sIdI4xdI")           # position and velocity, no effort
_JS_P = struct.Struct("<iII4sII4sIdII")               # position only
_F64 = struct.Struct("<4sd")
_CLOCK = struct.Struct("<4siI")
_I32 = struct.Struct("<i")


def encode_joint_state(t_ns: int, position: float, effort: float | None = None,
                       velocity: float | None = None) -> bytes:
    """sensor_msgs/JointState with name ["arm"] and one value per given field."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    head = (sec, nsec, 1, b"\0\0\0\0", 1, 4, b"arm\0", 1, position)
    if velocity is None:
        if effort is None:
            return CDR_LE + _JS_P.pack(*head, 0, 0)
        return CDR_LE + _JS_PE.pack(*head, 0, 1, effort)
    if effort is None:
        return CDR_LE + _JS_PV.pack(*head, 1, velocity, 0)
    return CDR_LE + _JS_PVE.pack(*head, 1, velocity, 1, effort)


def encode_float64(value: float) -> bytes:
    """std_msgs/Float64."""
    return _F64.pack(CDR_LE, value)


def encode_clock(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _CLOCK.pack(CDR_LE, sec, nsec)


def encode_string(text: str) -> bytes:
    """std_msgs/String."""
    data = text.encode() + b"\0"
    return CDR_LE + struct.pack("<I", len(data)) + data


class _Cdr:
    """Sequential CDR reader (alignment relative to the payload after the 4-byte header)."""

    __slots__ = ("data", "pos", "e")

    def __init__(self, data):
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError("not a plain CDR payload")
        self.data = data
        self.pos = 4
        self.e = "<" if data[1] == 1 else ">"

    def _align(self, n):
        r = (self.pos - 4) % n
        if r:
            self.pos += n - r

    def u32(self) -> int:
        self._align(4)
        (v,) = struct.unpack_from(self.e + "I", self.data, self.pos)
        self.pos += 4
        return v

    def i32(self) -> int:
        self._align(4)
        (v,) = struct.unpack_from(self.e + "i", self.data, self.pos)
        self.pos += 4
        return v

    def f64(self) -> float:
        self._align(8)
        (v,) = struct.unpack_from(self.e + "d", self.data, self.pos)
        self.pos += 8
        return v

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.pos + n > len(self.data):
            raise ValueError("bad CDR string")
        text = bytes(self.data[self.pos:self.pos + n - 1]).decode()
        self.pos += n
        return text

    def doubles(self) -> tuple:
        n = self.u32()
        if n == 0:
            return ()
        self._align(8)
        if self.pos + 8 * n > len(self.data):
            raise ValueError("bad CDR sequence")
        v = struct.unpack_from(f"{self.e}{n}d", self.data, self.pos)
        self.pos += 8 * n
        return v


def stamp_ns(data) -> int:
    """header.stamp [ns] of a serialized message whose first field is a std_msgs/Header."""
    e = "<" if data[1] == 1 else ">"
    sec, nsec = struct.unpack_from(e + "iI", data, 4)
    return sec * 1_000_000_000 + nsec


_ARM_NAMES = b"\x01\x00\x00\x00\x04\x00\x00\x00arm\x00"
_U32 = struct.Struct("<I")
_D = struct.Struct("<d")


def _fast_joint_state(data):
    """The common layout (little-endian, empty frame_id, name ["arm"], <= 1 value per field)."""
    if (data[1] != 1 or data[12:17] != b"\x01\x00\x00\x00\x00" or data[20:32] != _ARM_NAMES
            or len(data) < 40):
        return None
    sec, nsec = struct.unpack_from("<iI", data, 4)
    out = []
    pos = 32
    for _ in range(3):
        (n,) = _U32.unpack_from(data, pos)
        pos += 4
        if n == 0:
            out.append(())
        elif n == 1:
            pos += -(pos - 4) % 8
            out.append(_D.unpack_from(data, pos))
            pos += 8
        else:
            return None
    return (sec * 1_000_000_000 + nsec, (JOINT_NAME,), out[0], out[1], out[2])


def decode_joint_state(data):
    """(stamp_ns, names, position, velocity, effort) of a serialized JointState."""
    try:
        fast = _fast_joint_state(data)
    except struct.error:
        fast = None
    if fast is not None:
        return fast
    r = _Cdr(data)
    sec = r.i32()
    nsec = r.u32()
    r.string()                                            # frame_id
    names = tuple(r.string() for _ in range(r.u32()))
    return (sec * 1_000_000_000 + nsec, names, r.doubles(), r.doubles(), r.doubles())


def decode_float64(data) -> float:
    if data[1] == 1 and len(data) >= 12:
        return _D.unpack_from(data, 4)[0]
    return _Cdr(data).f64()


def decode_string(data) -> str:
    return _Cdr(data).string()


# --------------------------------------------------------------------------- writing

def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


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
        self._typestore = _typestore()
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
class Segment:
    """The part of a bag under one controller configuration, [t_start, t_end) [s].

    Arrays as in :class:`ExperimentBag`, cut to the segment. ``gains`` etc.
    are parsed from the config (None when the document lacks them).
    """

    index: int
    t_start: float
    t_end: float
    config: dict
    t: np.ndarray
    x1: np.ndarray
    effort: np.ndarray
    torque_t: np.ndarray
    torque: np.ndarray
    estimate_t: np.ndarray
    estimate: np.ndarray

    @property
    def settings(self):
        """The config as ControllerSettings (ModelError if it is not a valid one)."""
        from .model.controller import ControllerSettings
        return ControllerSettings.from_config(self.config)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass
class ExperimentBag:
    """The contract topics of a bag as arrays; times in seconds (header stamps, else log time).

    t, x1, effort: one entry per /arm/joint_states sample (effort NaN where
    absent); torque_t, torque: /arm/torque_command; estimate_t, estimate
    (n, 2): /arm/state_estimate [xhat1, xhat2] (xhat2 NaN where absent);
    configs: the /arm/controller/config messages in time order; counts:
    messages per topic as stored; parameter_events: their number.
    """

    path: Path
    storage: str
    complete: bool
    note: str | None
    t: np.ndarray
    x1: np.ndarray
    effort: np.ndarray
    torque_t: np.ndarray
    torque: np.ndarray
    estimate_t: np.ndarray
    estimate: np.ndarray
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
            start = -math.inf if i == 0 else cfg.t
            m = (self.t >= start) & (self.t < end)
            mu = (self.torque_t >= start) & (self.torque_t < end)
            me = (self.estimate_t >= start) & (self.estimate_t < end)
            t_start = min(cfg.t, float(self.t[m][0])) if i == 0 and m.any() else cfg.t
            t_end = end if math.isfinite(end) else (float(self.t[m][-1]) if m.any() else t_start)
            out.append(Segment(i, t_start, t_end, cfg.doc, self.t[m], self.x1[m], self.effort[m],
                               self.torque_t[mu], self.torque[mu], self.estimate_t[me],
                               self.estimate[me]))
        return out


def _storage_files(path: Path) -> list[Path]:
    return sorted([*path.glob("*.mcap"), *path.glob("*.db3")])


def _iter_finished(path: Path) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, log time ns, data) of a bag with metadata.yaml, via rosbags."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        for conn, t_ns, data in reader.messages():
            yield conn.topic, conn.msgtype, t_ns, data


def _iter_db3(path: Path):
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        for conn, t_ns, data in reader.messages():
            yield conn.topic, conn.msgtype, t_ns, data


def _iter_unfinished_mcap(path: Path, state: dict):
    """Records of an MCAP file without summary or footer, up to its last complete record.

    ``state["end"]`` is set to the byte offset where reading stopped and
    ``state["truncated"]`` to whether an incomplete record followed.
    """
    from rosbags.rosbag2.storage_mcap import decompress

    data = path.read_bytes()
    if data[:8] != b"\x89MCAP0\r\n":
        raise BagError(f"{path} is not an MCAP file")
    schemas, channels = {}, {}
    pos = 8
    state["truncated"] = False

    def records(buf, start, end):
        p = start
        while p < end:
            if p + 9 > end:
                state["truncated"] = True
                return
            op = buf[p]
            (n,) = struct.unpack_from("<Q", buf, p + 1)
            if p + 9 + n > end:
                state["truncated"] = True
                return
            yield op, p + 9, p + 9 + n
            p += 9 + n
            state["pos"] = p

    def handle(buf, op, a, b):
        if op == 0x03:                                 # schema
            (sid,) = struct.unpack_from("<H", buf, a)
            (ln,) = struct.unpack_from("<I", buf, a + 2)
            schemas[sid] = bytes(buf[a + 6:a + 6 + ln]).decode()
        elif op == 0x04:                               # channel
            cid, sid = struct.unpack_from("<HH", buf, a)
            (ln,) = struct.unpack_from("<I", buf, a + 4)
            topic = bytes(buf[a + 8:a + 8 + ln]).decode()
            channels[cid] = (topic, schemas.get(sid, ""))
        elif op == 0x05:                               # message
            cid, _, log_time, _ = struct.unpack_from("<HIQQ", buf, a)
            if cid in channels:
                return channels[cid][0], channels[cid][1], log_time, bytes(buf[a + 22:b])
        return None

    for op, a, b in records(data, pos, len(data)):
        if op == 0x06:                                 # chunk
            _, _, usize, crc = struct.unpack_from("<QQQI", data, a)
            (clen,) = struct.unpack_from("<I", data, a + 28)
            comp = bytes(data[a + 32:a + 32 + clen]).decode()
            (csize,) = struct.unpack_from("<Q", data, a + 32 + clen)
            c0 = a + 40 + clen
            try:
                inner = decompress(data[c0:c0 + csize], comp, usize, crc)
            except Exception as err:  # noqa: BLE001
                raise BagError(f"{path}: damaged chunk at byte {a - 9}: {err}") from None
            for iop, ia, ib in records(inner, 0, len(inner)):
                msg = handle(inner, iop, ia, ib)
                if msg:
                    yield msg
        elif op in (0x02, 0x0F):                       # footer / data end: summary follows
            state["end"] = a - 9
            return
        else:
            msg = handle(data, op, a, b)
            if msg:
                yield msg
    state["end"] = state.get("pos", pos)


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
        return _iter_finished(path)
    if not files:
        raise BagError(f"{path} is not a bag: no metadata.yaml and no .mcap or .db3 file")
    if len(files) > 1:
        raise BagError(f"{path} has no metadata.yaml and several storage files; cannot tell "
                       f"their order")
    state["complete"] = False
    if files[0].suffix == ".db3":
        state["storage"] = "sqlite3"
        return _iter_db3(files[0])
    state["storage"] = "mcap"
    return _iter_unfinished_mcap(files[0], state)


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
                if pos:
                    est_t.append(stamp)
                    est.append((pos[0], vel[0] if vel else math.nan))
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
