"""Writing experiment bags: :class:`BagWriter` and :func:`write_experiment`.

:class:`BagWriter` wraps ``rosbags.rosbag2.Writer`` (rosbag2 version 9,
MCAP by default, SQLite3 on request). It writes serialized messages as they
are (the recorder's ``raw=True`` subscriptions) or builds the contract
messages from numbers (``joint_state``, ``torque``, ``estimate``, ``config``).
:meth:`BagWriter.flush` makes everything written so far durable against the
writing process being killed: for MCAP it closes the pending chunk and
flushes the file, for SQLite3 it commits. The recorder calls it every half
second.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from .contract import (
    BagError, CONFIG, CONTRACT_TOPICS, encode_float64, encode_joint_state, encode_string, ESTIMATE,
    JOINT_STATES, TORQUE, typestore
)


class BagWriter:
    """A rosbag2 bag being written (a context manager; see the module docstring).

    ``storage`` is "mcap" or "sqlite3". ``write_raw(topic, t_ns, data)`` writes
    one serialized message; topics are added on first use (the contract
    topics know their types, others need ``add_topic``).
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
        """Register ``topic`` (type from the contract unless given); returns its connection."""
        if topic in self._connections:
            return self._connections[topic]
        msgtype = msgtype or CONTRACT_TOPICS.get(topic)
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

    def torque(self, t: float, u: float) -> None:
        self.write_raw(TORQUE, round(t * 1e9), encode_float64(u))

    def estimate(self, t: float, xhat1: float, xhat2: float | None = None) -> None:
        t_ns = round(t * 1e9)
        self.write_raw(ESTIMATE, t_ns, encode_joint_state(t_ns, xhat1, velocity=xhat2))

    def config(self, t: float, doc: dict) -> None:
        self.write_raw(CONFIG, round(t * 1e9), encode_string(yaml.safe_dump(doc, sort_keys=False)))


def write_experiment(path, t, x1, torque=None, configs=(), storage: str = 'mcap',
                     effort=None, estimate=None) -> Path:
    """Write arrays as an experiment bag: a helper for tests and for tools that simulate.

    t, x1: samples [s], [rad]; torque: u per sample [N m]; configs: (t [s], doc)
    pairs; effort: torque applied per sample [N m]; estimate: (n, 2) [xhat1
    rad, xhat2 rad/s].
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
