"""
Writing experiment bags: :class:`BagWriter` and :func:`write_experiment`.

:class:`BagWriter` wraps ``rosbags.rosbag2.Writer`` (rosbag2 version 9,
MCAP by default, SQLite3 on request). It writes serialized messages as they
are (the recorder's ``raw=True`` subscriptions) or builds the contract
messages from numbers (``joint_state``, ``torque``, ``estimate``, ``config``).
:meth:`BagWriter.flush` makes everything written so far durable against the
writing process being killed: for MCAP it closes the pending chunk and
flushes the file, for SQLite3 it commits. The recorder calls it every half
second.

:meth:`BagWriter.write_many` writes a batch of serialized messages; for
MCAP it appends their records to rosbags' pending chunk itself, the same
bytes rosbags writes, in a third of the time (about 1 us a message against
3 us; the recorder writes 15 000 messages a second). That path uses rosbags' ``McapWriter``
internals (its pending chunk and counters, as :meth:`BagWriter.flush` does);
``test/test_recorder.py`` checks that its bags are byte for byte the ones
rosbags writes.
"""

from __future__ import annotations

from collections import Counter
import json
from pathlib import Path
import struct

import numpy as np
import yaml

from .contract import (
    BagError, COMMAND, CONFIG, CONTRACT_TOPICS, DIAGNOSTICS, encode_diagnostics, encode_float64,
    encode_joint_state, encode_string, ESTIMATE, EVENTS, JOINT_STATES, LEGACY_TOPICS, TORQUE,
    typestore
)

# MCAP message record as rosbags writes it: opcode 0x05, record length, channel id,
# sequence 0, log time, publish time (= log time) [ns]; the serialized message follows
_MCAP_MESSAGE = struct.Struct('<BQHIQQ')
_MCAP_FIELDS = _MCAP_MESSAGE.size - 9        # bytes of the record before the data: 22
_MCAP_CHUNK_SIZE = 2**20                     # rosbags closes a chunk once it exceeds this


class BagWriter:
    """
    A rosbag2 bag being written (a context manager; see the module docstring).

    ``storage`` is "mcap" or "sqlite3". ``write_raw(topic, t_ns, data)`` writes
    one serialized message; topics are added on first use (the contract
    topics know their types, others need ``add_topic``); ``write_many`` writes
    a batch of them.
    """

    def __init__(self, path, storage: str = 'mcap'):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugins = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise BagError(f'storage must be mcap or sqlite3, got {storage!r}')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; a bag is always written to a new folder')
        if not self.path.absolute().parent.is_dir():
            raise BagError(f'cannot create bag {self.path}: folder '
                           f'{self.path.absolute().parent} does not exist')
        self.storage_name = storage
        self._writer = Writer(self.path, version=9, storage_plugin=plugins[storage])
        self._writer.open()
        self._typestore = typestore()
        self._connections = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str | None = None):
        """Register ``topic`` (type from the contract unless given); return its connection."""
        if topic in self._connections:
            return self._connections[topic]
        msgtype = msgtype or CONTRACT_TOPICS.get(topic) or LEGACY_TOPICS.get(topic)
        if msgtype is None:
            raise BagError(f'type of topic {topic} unknown: give it')
        try:
            conn = self._writer.add_connection(topic, msgtype, typestore=self._typestore)
        except Exception as err:  # noqa: BLE001 - rosbags raises several kinds
            raise BagError(f'cannot add topic {topic} ({msgtype}): {err}') from None
        self._connections[topic] = conn
        self.counts[topic] = 0
        return conn

    def write_raw(self, topic: str, t_ns: int, data) -> None:
        conn = self._connections.get(topic) or self.add_topic(topic)
        self._writer.write(conn, int(t_ns), data)
        self.counts[topic] += 1

    def write_many(self, messages) -> None:
        """
        Write (topic, t_ns [ns], serialized data) messages in their order.

        The bag is the same as after ``write_raw`` of each message in turn;
        for MCAP the records are appended to the pending chunk directly
        (see the module docstring).
        """
        if self.storage_name != 'mcap' or self._writer.storage is None:
            for topic, t_ns, data in messages:
                self.write_raw(topic, t_ns, data)
            return
        batch = []
        for topic, t_ns, data in messages:
            conn = self._connections.get(topic)
            if conn is None:            # a new topic: its schema and channel go before it
                self._append(batch)
                batch = []
                self.write_raw(topic, t_ns, data)
            else:
                batch.append((conn.id, int(t_ns), data))
        self._append(batch)

    def _append(self, batch) -> None:
        """Write (connection id, t_ns, data) messages of known topics to the MCAP storage."""
        if batch:
            self._append_records(batch)
            self._count(batch)

    def _append_records(self, batch) -> None:
        """Append (connection id, t_ns, data) messages to the MCAP chunks as rosbags would."""
        storage = self._writer.storage
        chunk, parts = storage.chunk, []
        pos, lo, hi = chunk.bio.tell(), chunk.message_start_time, chunk.message_end_time
        for cid, t_ns, data in batch:
            if t_ns < lo:
                lo = t_ns
            if t_ns > hi:
                hi = t_ns
            chunk.msgs[cid].append((t_ns, pos))
            parts.append(_MCAP_MESSAGE.pack(0x05, _MCAP_FIELDS + len(data), cid, 0, t_ns, t_ns))
            parts.append(data)
            pos += _MCAP_MESSAGE.size + len(data)
            if pos > _MCAP_CHUNK_SIZE:
                chunk.bio.write(b''.join(parts))
                chunk.message_start_time, chunk.message_end_time = lo, hi
                parts = []
                storage.close_chunk()
                chunk, pos = storage.chunk, 0
                lo, hi = chunk.message_start_time, chunk.message_end_time
        chunk.bio.write(b''.join(parts))
        chunk.message_start_time, chunk.message_end_time = lo, hi

    def _count(self, batch) -> None:
        """Update rosbags' message counts and time range (metadata, summary) for ``batch``."""
        writer, storage = self._writer, self._writer.storage
        first, last = min(m[1] for m in batch), max(m[1] for m in batch)
        writer.min_timestamp = min(writer.min_timestamp, first)
        writer.max_timestamp = max(writer.max_timestamp, last)
        storage.message_start_time = min(storage.message_start_time, first)
        storage.message_end_time = max(storage.message_end_time, last)
        topics = {conn.id: topic for topic, conn in self._connections.items()}
        for cid, n in Counter(m[0] for m in batch).items():
            writer.counts[cid] += n
            storage.channel_stats[cid] += n
            self.counts[topics[cid]] += n

    def flush(self) -> None:
        """Make every message written so far survive a kill of this process."""
        storage = self._writer.storage
        if storage is None:
            return
        if self.storage_name == 'mcap':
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

    def command(self, t: float, u: float, arrival: float | None = None,
                reference=None) -> None:
        """
        Write the command u [N m] answering the sample at t [s], logged at ``arrival`` [s].

        ``reference``: (y_d [rad], dy_d/dt [rad/s]) it regulated to, as position and
        velocity; None: the layout before, both empty.
        """
        t_ns = round(t * 1e9)
        y_d, v_d = (None, None) if reference is None else reference
        self.write_raw(COMMAND, t_ns if arrival is None else round(arrival * 1e9),
                       encode_joint_state(t_ns, y_d, effort=u, velocity=v_d))

    def legacy_torque(self, t: float, u: float) -> None:
        """Write u [N m] as the layout before did: std_msgs/Float64 on TORQUE, logged at t [s]."""
        self.write_raw(TORQUE, round(t * 1e9), encode_float64(u))

    def diagnostics(self, t: float, statuses) -> None:
        """Write a /diagnostics array at t [s] of (name, level, message, {key: value})."""
        t_ns = round(t * 1e9)
        self.write_raw(DIAGNOSTICS, t_ns, encode_diagnostics(t_ns, statuses))

    def estimate(self, t: float, xhat1: float, xhat2: float | None = None) -> None:
        t_ns = round(t * 1e9)
        self.write_raw(ESTIMATE, t_ns, encode_joint_state(t_ns, xhat1, velocity=xhat2))

    def config(self, t: float, doc: dict) -> None:
        self.write_raw(CONFIG, round(t * 1e9), encode_string(yaml.safe_dump(doc, sort_keys=False)))

    def event(self, t: float, doc: dict) -> None:
        """Write an /arm/events message logged at t [s]: ``doc`` as JSON."""
        self.write_raw(EVENTS, round(t * 1e9), encode_string(json.dumps(doc)))


def write_experiment(path, t, x1, torque=None, configs=(), storage: str = 'mcap',
                     effort=None, estimate=None, arrival=None, legacy: bool = False,
                     reference=None) -> Path:
    """
    Write arrays as an experiment bag: a helper for tests and for tools that simulate.

    t, x1: samples [s], [rad]; torque: u per sample [N m] (on /arm/joint_command,
    stamped with its sample; ``legacy``: as std_msgs/Float64 on
    /arm/torque_command, the layout before); arrival: when each command
    arrived [s] (default: at its sample); reference: (n, 2) [y_d rad, dy_d/dt
    rad/s] each command regulated to (None: commands without one, the layout
    before); configs: (t [s], doc) pairs; effort: torque applied per sample
    [N m]; estimate: (n, 2) [xhat1 rad, xhat2 rad/s].
    """
    with BagWriter(path, storage) as bag:
        for t_cfg, doc in configs:
            bag.config(t_cfg, doc)
        for k, tk in enumerate(np.asarray(t, dtype=float)):
            bag.joint_state(tk, float(x1[k]), None if effort is None else float(effort[k]))
            if torque is not None and legacy:
                bag.legacy_torque(tk, float(torque[k]))
            elif torque is not None:
                bag.command(tk, float(torque[k]), None if arrival is None else float(arrival[k]),
                            None if reference is None else (float(reference[k][0]),
                                                            float(reference[k][1])))
            if estimate is not None:
                bag.estimate(tk, float(estimate[k][0]), float(estimate[k][1]))
    return Path(path)


def write_sampled_run(path, run, settings) -> Path:
    """
    Write a sampled loop's run as the nodes would record it (sim.sampled.SampledRun).

    ``settings``: the ControllerSettings that ran it (the config message); the
    commands carry the reference of each sample (``run.reference``).
    """
    return write_experiment(path, run.t, run.y, torque=run.torque,
                            configs=[(0.0, settings.as_config())], effort=run.effort,
                            estimate=run.estimate, reference=run.reference)
