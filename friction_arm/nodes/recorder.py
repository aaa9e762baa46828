"""``recorder``: the contract topics (and ``/parameter_events``) into one bag.

Subscribes to ``topics`` with ``raw=True`` and writes the serialized bytes
untouched with :class:`friction_arm.bags.BagWriter` (rosbags; ``storage`` mcap,
the default, or sqlite3). Messages are taken in batches every ``batch_period``
seconds straight from the subscriptions (a sink needs no callbacks, and at
5 kHz the per-callback cost of an executor is what limits the loop), held
back for ``hold_time`` seconds (so that a message from a slower writer
published before them can still go first), ordered by their source
timestamps, and written in that order. The log time of a
message with a header is its ``header.stamp`` (the sample time); a message
without one (the torque, the config, parameter events) gets the stamp of the
last ``/arm/joint_states`` sample published before it, the sample it belongs
to (before the first sample: the node's clock). Gaps in a writer's sequence
numbers are counted and reported as lost messages.

Kill safety: every ``flush_period`` seconds (0.5 by default) the writer makes
all it has durable (MCAP: the pending chunk is closed and written and the file
flushed; SQLite3: a commit), so a recorder killed with SIGKILL loses at most
the last ``flush_period`` plus ``hold_time`` plus one batch (0.71 s by
default). Such a bag has no ``metadata.yaml`` and its MCAP no summary;
:func:`friction_arm.bags.read_bag` reads it up to its last complete chunk.
On SIGINT or SIGTERM the recorder keeps taking until nothing has arrived for
``drain_time`` seconds, then closes the bag, which makes it a complete
rosbag2 bag.
"""

from __future__ import annotations

import bisect
from datetime import datetime
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameter_events

from . import common
from ..bags import contract
from ..bags.writer import BagWriter


def _msg_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    import importlib

    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


STAMPED = {'sensor_msgs/msg/JointState', 'diagnostic_msgs/msg/DiagnosticArray',
           'std_msgs/msg/Header'}
DEFAULT_TOPICS = list(contract.CONTRACT_TOPICS)
GAP_CHECKED = {contract.JOINT_STATES, contract.TORQUE, contract.ESTIMATE}  # topics with one writer


class RecorderNode(Node):
    def __init__(self, stop):
        super().__init__('recorder')
        self.stop = stop
        d = common.descriptor
        self.declare_parameter('bag', '', d('bag folder to create (default: '
                                            'arm_YYYYmmdd_HHMMSS)', True))
        self.declare_parameter('storage', 'mcap', d('mcap or sqlite3', True))
        self.declare_parameter('topics', DEFAULT_TOPICS, d('topics to record', True))
        self.declare_parameter('types', Parameter.Type.STRING_ARRAY,
                               d("types of topics outside the contract, 'topic=pkg/msg/Type'",
                                 True))
        self.declare_parameter('flush_period', 0.5, d('s between flushes (kill safety)', True))
        self.declare_parameter('drain_time', 0.3, d('on stop: s of silence before closing',
                                                    True))
        self.declare_parameter('batch_period', 0.01, d('s between takes', True))
        self.declare_parameter('hold_time', 0.2, d('s a message is held back so that later '
                                                   'arrivals published before it go first',
                                                   True))
        self.declare_parameter('sync_start', True,
                               d('subscribe to /arm/joint_states only once torque and estimate '
                                 'publishers are matched (see sync())', True))
        self.declare_parameter('sync_timeout', 10.0, d('s to wait for them at most', True))
        self.declare_parameter('max_drain', 30.0, d('on stop: s at most spent draining', True))
        common.refuse_unknown_parameters(self)           # before the bag folder is created

        path = self.get_parameter('bag').value or datetime.now().strftime('arm_%Y%m%d_%H%M%S')
        self.flush_period = common.finite_positive('flush_period',
                                                   self.get_parameter('flush_period').value)
        self.drain_time = float(self.get_parameter('drain_time').value)
        self.max_drain = float(self.get_parameter('max_drain').value)
        types = dict(contract.CONTRACT_TOPICS)
        for item in common.optional_array(self, 'types') or []:
            topic, _, msgtype = str(item).partition('=')
            if not msgtype:
                raise ValueError(f"types entries are 'topic=pkg/msg/Type', got {item!r}")
            types[topic] = msgtype
        topics = list(self.get_parameter('topics').value)
        unknown = [t for t in topics if t not in types]
        if unknown:
            raise ValueError(f"type of {', '.join(unknown)} unknown: give it in 'types'")
        try:
            self.writer = BagWriter(path, self.get_parameter('storage').value)
        except contract.BagError as err:
            raise ValueError(str(err)) from None
        self.path = self.writer.path
        # the data subscriptions live on a hidden node that no executor spins: they are taken
        self.tap = common.tap_node(self)
        self.subs = []
        self.types = types
        self.deferred = []
        self.sync_until = time.monotonic() + float(self.get_parameter('sync_timeout').value)
        for topic in topics:
            self.writer.add_topic(topic, types[topic])
            if topic == contract.JOINT_STATES and self.get_parameter('sync_start').value:
                self.deferred.append(topic)
            else:
                self.subscribe(topic)
        self.batch_period = float(self.get_parameter('batch_period').value)
        self.hold_ns = round(float(self.get_parameter('hold_time').value) * 1e9)
        self.held = []                      # (source stamp, topic, stamped, data, sequence)
        self.writer.flush()                 # schemas and channels on disk from the start
        self.executor_ = common.events_executor(self)
        self.sample_ns = None               # stamp of the last /arm/joint_states sample
        self.last_message = time.monotonic()
        self.sequence = {}                  # topic -> last publication number (one writer each)
        self.lost = {}
        self.early = []                     # unstamped messages that came before any sample
        self.get_logger().info(f"recording {', '.join(topics)} to {self.path} "
                               f'({self.writer.storage_name})')

    def subscribe(self, topic: str) -> None:
        msgtype = self.types[topic]
        qos = (qos_profile_parameter_events if topic == contract.PARAMETER_EVENTS
               else common.CONFIG_QOS if topic == contract.CONFIG else common.DATA_QOS)
        sub = self.tap.create_subscription(_msg_class(msgtype), topic, common.never, qos,
                                           raw=True)
        self.subs.append((topic, msgtype in STAMPED, sub))

    def sync(self) -> None:
        """Subscribe to the samples once the torque and estimate streams are matched.

        A lockstep plant starts when its samples have their subscribers, so
        subscribing to them last makes sure that no torque or estimate of the
        first samples goes by before the recorder hears it.
        """
        waiting = [sub for topic, _, sub in self.subs
                   if topic in (contract.TORQUE, contract.ESTIMATE)
                   and sub.get_publisher_count() < 1]
        timed_out = time.monotonic() > self.sync_until
        if not waiting or timed_out:
            if timed_out and waiting:
                self.get_logger().warning('no controller seen: recording the samples anyway')
            for topic in self.deferred:
                self.subscribe(topic)
            self.deferred = []

    def take(self) -> int:
        """Move everything the subscriptions hold into ``held``; returns the number of messages."""
        n = len(self.held)
        for topic, stamped, sub in self.subs:
            while (item := common.take(sub)) is not None:
                self.held.append((item[1].get('source_timestamp') or 0, topic, stamped,
                                  item[0], item[1].get('publication_sequence_number')))
        if len(self.held) > n:
            self.last_message = time.monotonic()
        return len(self.held) - n

    def write_held(self, everything: bool = False) -> None:
        """Write the held messages published more than ``hold_time`` ago, in publication order.

        Holding them back that long lets a message from a slower writer (the
        torque answering a sample reaches the recorder after the sample)
        take its place in the order before the messages after it are written.
        """
        if not self.held:
            return
        self.held.sort(key=lambda m: m[0])
        if everything:
            ready, self.held = self.held, []
        else:
            cut = bisect.bisect_left(self.held, time.time_ns() - self.hold_ns, key=lambda m: m[0])
            ready, self.held = self.held[:cut], self.held[cut:]
        write = self.writer.write_raw
        for _, topic, stamped, data, seq in ready:
            if stamped:
                t_ns = contract.stamp_ns(data)
                if topic == contract.JOINT_STATES:
                    self.sample_ns = t_ns
            elif self.sample_ns is None:           # before the first sample: wait for its time
                self.early.append((topic, data))
                continue
            else:
                t_ns = self.sample_ns
            if self.early and self.sample_ns is not None:
                for early_topic, early_data in self.early:
                    write(early_topic, self.sample_ns, early_data)
                self.early = []
            write(topic, t_ns, data)
            if seq is not None and topic in GAP_CHECKED:
                last = self.sequence.get(topic)
                if last is not None and seq > last + 1:
                    self.lost[topic] = self.lost.get(topic, 0) + seq - last - 1
                self.sequence[topic] = seq

    def run(self) -> int:
        ex = self.executor_
        next_flush = time.monotonic() + self.flush_period
        next_take = time.monotonic()
        while not self.stop:
            now = time.monotonic()
            if now >= next_take:
                if self.deferred:
                    self.sync()
                self.take()
                self.write_held()
                next_take = now + self.batch_period
            if now >= next_flush:
                self.writer.flush()
                next_flush = now + self.flush_period
            ex.spin_once(timeout_sec=max(0.0, min(next_take, next_flush) - time.monotonic()))
        # stopped: write what is still arriving, then close
        t_stop = time.monotonic()
        self.last_message = t_stop
        while (time.monotonic() - self.last_message < self.drain_time
               and time.monotonic() - t_stop < self.max_drain):
            if not self.take():
                time.sleep(self.batch_period)
            self.write_held()
            if time.monotonic() >= next_flush:
                self.writer.flush()
                next_flush = time.monotonic() + self.flush_period
        self.write_held(everything=True)
        return 0

    def close(self) -> None:
        now = self.get_clock().now().nanoseconds
        for topic, data in self.early:      # no sample ever came: the clock's time
            self.writer.write_raw(topic, now, data)
        self.writer.close()
        counts = ', '.join(f'{t} {n}' for t, n in self.writer.counts.items())
        self.get_logger().info(f'closed {self.path}: {counts}')
        if self.lost:
            self.get_logger().warning('messages lost before they reached the recorder: ' +
                                      ', '.join(f'{t} {n}' for t, n in self.lost.items()))
        self.tap.destroy_node()



def main(args=None) -> int:
    return common.run(RecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
