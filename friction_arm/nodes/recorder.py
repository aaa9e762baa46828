"""
``recorder``: the contract topics (and ``/parameter_events``) into one bag.

Subscribes to ``topics`` with ``raw=True`` and writes the serialized bytes
untouched with :class:`friction_arm.bags.BagWriter` (rosbags; ``storage`` mcap,
the default, or sqlite3). Messages are taken in batches every ``batch_period``
seconds straight from the subscriptions (a sink needs no callbacks, and at
5 kHz the per-callback cost of an executor is what limits the loop), held
back for ``hold_time`` seconds (so that a message from a slower writer
published before them can still go first), and written in the order of
their log times (messages of one sample in the order of their source
timestamps: sample, command, estimate). The log time of a
message with a header is its ``header.stamp`` (the sample time), but for
the command (``/arm/joint_command``, stamped with the sample it answers),
whose log time is when it arrived: on a wall clock (realtime: the stamps
are within ARRIVAL_WINDOW of the recorder's clock) the time the recorder
received it, which is when the plant did, to the spread of DDS's delivery;
on simulated time (lockstep) its stamp, the instant the plant applies it. A
message without a header (the config, parameter events, the Float64 torque
of the layout before) gets the stamp of the
last ``/arm/joint_states`` sample published before it, the sample it belongs
to, found by its source timestamp among the samples taken (see
:class:`SampleTimes`), so that a message which comes later than
``hold_time`` (the reliable protocol repairing a loss) is still logged
right; before the first sample: that sample's stamp; if no sample ever came:
the node's clock. Gaps in a writer's sequence numbers are counted and
reported as lost messages.

Cost: in a lockstep experiment the recorder takes 15 000 messages a second,
and on a 2-core machine whatever it spends is taken from the plant or the
controller. So each topic's messages wait in a queue of their own (one
writer: already in publication order), a batch is the ready part of each
queue merged by source time (one sort of a few sorted runs), stamps are read
from the bytes (:func:`friction_arm.nodes.wire.stamp_ns`) and a batch is
written in one call (:meth:`friction_arm.bags.BagWriter.write_many`); no
message is deserialized. That is about 3.5 us a message in this thread, 2
of them rclpy's take (before: 11 us; both measured on the same 10 s of
lockstep traffic fed from fake subscriptions). What is left is DDS's: the
recorder's receive thread (about 9 us a message) and, in the plant and the
controller, the reliable protocol's timers, restarted for every message to a
reliable reader (``benchmarks/loop_rate.py`` measures the loop with and
without the recorder).

Kill safety: every ``flush_period`` seconds (0.5 by default) the writer makes
all it has durable (MCAP: the pending chunk is closed and written and the file
flushed; SQLite3: a commit), so a recorder killed with SIGKILL loses at most
the last ``flush_period`` plus ``hold_time`` plus one batch (0.71 s by
default; a message without a header that waits for a late sample, up to
SAMPLE_WAIT hold times longer). Such a bag has no ``metadata.yaml`` and its
MCAP no summary; :func:`friction_arm.bags.read_bag` reads it up to its last
complete chunk.
On SIGINT or SIGTERM the recorder keeps taking until nothing has arrived for
``drain_time`` seconds, then closes the bag, which makes it a complete
rosbag2 bag.
"""

from __future__ import annotations

import bisect
from datetime import datetime
import importlib
from itertools import repeat
import math
from operator import itemgetter
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_parameter_events

from . import common, wire
from ..bags import contract
from ..bags.writer import BagWriter


def _msg_class(msgtype: str):
    """Return the rclpy message class of 'pkg/msg/Name'."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


STAMPED = {'sensor_msgs/msg/JointState', 'diagnostic_msgs/msg/DiagnosticArray',
           'std_msgs/msg/Header'}
DEFAULT_TOPICS = list(contract.CONTRACT_TOPICS)
GAP_CHECKED = {contract.JOINT_STATES, contract.COMMAND, contract.TORQUE,
               contract.ESTIMATE}                                       # topics with one writer
ARRIVAL_WINDOW = 10 * 10**9      # ns: a stamp this close to the recorder's clock is wall time
SAMPLE_WAIT = 10                 # hold times a message without a header waits for a sample
_SOURCE_TIME = itemgetter(0)     # of (source time, topic, data, stamp)
_LOG_TIME = itemgetter(1)        # of (topic, log time, data)


class Stream:
    """
    One recorded topic: its raw subscription and the messages taken, not yet written.

    ``times`` (source timestamps [ns]), ``data`` (serialized) and ``stamps``
    (header.stamp [ns], None for a message without one) run in parallel. A
    topic with one writer (``single``) is taken in publication order, and
    gaps in the writer's sequence numbers are counted in ``lost``; the
    messages of a topic with several writers are sorted by source time as
    they are taken. An ``arrival`` topic is logged when it arrived (see the
    module docstring): its ``stamps`` are then the arrival times.
    """

    def __init__(self, topic: str, sub, stamped: bool, single: bool, arrival: bool = False):
        self.topic, self.sub, self.stamped, self.single = topic, sub, stamped, single
        self.arrival = arrival
        self.times: list[int] = []
        self.data: list[bytes] = []
        self.stamps: list[int | None] = []
        self.last_sequence = None
        self.lost = 0
        self.unreadable = 0            # of a stamped type, yet without a readable stamp

    def take(self) -> int:
        """Take every message waiting on the subscription; return how many."""
        handle, msg_type = self.sub.handle, self.sub.msg_type
        times, data, sequences, received = self.times, self.data, [], []
        with handle:
            while (item := handle.take_message(msg_type, True)) is not None:
                data.append(item[0])
                times.append(item[1]['source_timestamp'])
                sequences.append(item[1].get('publication_sequence_number'))
                received.append(item[1].get('received_timestamp'))
        n = len(sequences)
        if not self.stamped:
            self.stamps += repeat(None, n)
        elif self.arrival:
            self.stamps += map(self.arrived, data[len(data) - n:], received)
        else:
            self.stamps += map(self.stamp, data[len(data) - n:])
        if self.single:
            self.count_gaps(sequences)
        elif n:
            order = sorted(range(len(times)), key=times.__getitem__)
            self.times, self.data, self.stamps = ([column[i] for i in order] for column in
                                                  (times, data, self.stamps))
        return n

    def stamp(self, data) -> int | None:
        """Return the header.stamp [ns] of a message of this topic, None if none can be read."""
        try:
            return wire.stamp_ns(data)
        except ValueError:
            self.unreadable += 1
            return None

    def arrived(self, data, received_ns: int | None) -> int | None:
        """Return the log time [ns] of a message logged at its arrival (module docstring)."""
        stamp = self.stamp(data)
        if stamp is None or not received_ns or abs(received_ns - stamp) > ARRIVAL_WINDOW:
            return stamp
        return received_ns

    def count_gaps(self, sequences: list) -> None:
        """Add the publication sequence numbers skipped before and within ``sequences`` to lost."""
        last = self.last_sequence
        for seq in sequences:
            if seq is None:
                continue
            if last is not None and seq > last + 1:
                self.lost += seq - last - 1
            last = seq
        self.last_sequence = last

    def pop(self, cut_ns: int | None) -> list:  # cut_ns None: all
        """Remove and return (source time, topic, data, stamp) of those sent before cut_ns."""
        n = len(self.times) if cut_ns is None else bisect.bisect_left(self.times, cut_ns)
        ready = list(zip(self.times[:n], repeat(self.topic), self.data[:n], self.stamps[:n]))
        del self.times[:n], self.data[:n], self.stamps[:n]
        return ready


class SampleTimes:
    """
    Source times and stamps [ns] of the samples taken, to log messages without a header.

    Such a message is logged at the stamp of the last sample published
    before it, looked up here by its source time. So its log time does not
    depend on when it arrives: a torque that the reliable protocol repairs
    half a second late is still logged at the sample it answers. The last
    ``keep`` samples are kept (a message later than that is lost anyway:
    its writer's history is no deeper).
    """

    def __init__(self, keep: int):
        self.keep = keep
        self.times: list[int] = []
        self.stamps: list[int] = []

    def __bool__(self) -> bool:
        return bool(self.times)

    def add(self, times: list, stamps: list) -> None:
        """Add samples taken (source times and stamps [ns], in order; stamp None: skipped)."""
        for t_ns, stamp in zip(times, stamps):
            if stamp is not None:
                self.times.append(t_ns)
                self.stamps.append(stamp)
        if len(self.times) > 2 * self.keep:
            del self.times[:-self.keep], self.stamps[:-self.keep]

    def before(self, t_ns: int, default: int) -> int:
        """Return the stamp of the last sample sent at or before t_ns (the first one's if none)."""
        if not self.times:
            return default
        return self.stamps[max(bisect.bisect_right(self.times, t_ns) - 1, 0)]


class Backlog:
    """
    What the recorder has taken and not yet written, and the bag it goes to.

    ``streams`` are the topics recorded (:class:`Stream`), ``writer`` the
    :class:`~friction_arm.bags.BagWriter`; a message is written once it was
    published more than ``hold_ns`` [ns] ago. Times are wall-clock ns
    (``time.time_ns()``, the clock of DDS's source timestamps).
    """

    def __init__(self, writer: BagWriter, hold_ns: int):
        self.writer, self.hold_ns = writer, hold_ns
        self.streams: list[Stream] = []
        self.samples = SampleTimes(keep=2 * common.DATA_QOS.depth)
        self.taken_ns = -math.inf         # when a take last got messages [ns]

    def take(self, now_ns: int) -> int:
        """Take everything the subscriptions hold into their streams; return how many."""
        n = 0
        for stream in self.streams:
            k = stream.take()
            if k and stream.topic == contract.JOINT_STATES:
                self.samples.add(stream.times[-k:], stream.stamps[-k:])
            n += k
        if n:
            self.taken_ns = now_ns
        return n

    def write_held(self, now_ns: int | None) -> None:
        """
        Write the messages published more than ``hold_ns`` before now_ns.

        Holding them back that long lets a message from a slower writer (the
        torque answering a sample reaches the recorder after the sample)
        take its place in the order before the messages after it are written.
        A message without a header also waits for the samples published
        after it (see :meth:`unstamped_cut`). now_ns None: write everything
        (but messages without a header when no sample came at all).
        """
        cut_ns = None if now_ns is None else now_ns - self.hold_ns
        unstamped_cut_ns = self.unstamped_cut(cut_ns, now_ns)
        self.write([m for stream in self.streams
                    for m in stream.pop(cut_ns if stream.stamped else unstamped_cut_ns)])

    def unstamped_cut(self, cut_ns: int | None, now_ns: int | None) -> int | None:
        """
        Return the cut [ns] for messages without a header: ``cut_ns``, not past the samples.

        Nothing before the first sample (they are logged at its stamp); while
        messages arrive, nothing sent after the last sample taken, so that
        the sample before each message is known when it is written (a sample
        the reliable protocol repairs comes late, and the torques after it
        wait for it), yet none longer than SAMPLE_WAIT hold times. When
        nothing has come for ``hold_ns`` (paused, stopped): ``cut_ns``.
        """
        if not self.samples:
            return -1
        if now_ns is None or now_ns - self.taken_ns > self.hold_ns:
            return cut_ns
        return max(min(cut_ns, self.samples.times[-1] + 1), now_ns - SAMPLE_WAIT * self.hold_ns)

    def write(self, ready: list, fallback_ns: int | None = None) -> None:
        """
        Write (source time, topic, data, stamp) messages in log time order.

        Each is logged at its stamp, or without one at the sample's before it
        (:class:`SampleTimes`); with no sample at all, at ``fallback_ns``
        (None: its source time). Messages logged at the same time (a sample,
        its torque and its estimate) go in the order they were published.
        """
        ready.sort(key=_SOURCE_TIME)      # stable sorts of a few sorted runs: merges
        before = self.samples.before
        out = [(topic, stamp if stamp is not None
                else before(t_ns, t_ns if fallback_ns is None else fallback_ns), data)
               for t_ns, topic, data, stamp in ready]
        out.sort(key=_LOG_TIME)
        self.writer.write_many(out)

    def finish(self, clock_ns: int) -> None:
        """Write all that is left (without a sample to log it at: at clock_ns [ns]) and close."""
        self.write_held(None)
        self.write([m for stream in self.streams for m in stream.pop(None)], clock_ns)
        self.writer.close()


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
                               d('subscribe to /arm/joint_states only once command and estimate '
                                 'publishers are matched (see sync())', True))
        self.declare_parameter('sync_timeout', 10.0, d('s to wait for them at most', True))
        self.declare_parameter('max_drain', 30.0, d('on stop: s at most spent draining', True))
        common.refuse_unknown_parameters(self)           # before the bag folder is created

        path = self.get_parameter('bag').value or datetime.now().strftime('arm_%Y%m%d_%H%M%S')
        self.flush_period = common.finite_positive('flush_period',
                                                   self.get_parameter('flush_period').value)
        self.drain_time = float(self.get_parameter('drain_time').value)
        self.max_drain = float(self.get_parameter('max_drain').value)
        types = {**contract.CONTRACT_TOPICS, **contract.LEGACY_TOPICS}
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
            writer = BagWriter(path, self.get_parameter('storage').value)
        except contract.BagError as err:
            raise ValueError(str(err)) from None
        self.path = writer.path
        self.backlog = Backlog(writer,
                               round(float(self.get_parameter('hold_time').value) * 1e9))
        # the data subscriptions live on a hidden node that no executor spins: they are taken
        self.tap = common.tap_node(self)
        self.types = types
        self.deferred = []
        self.sync_until = time.monotonic() + float(self.get_parameter('sync_timeout').value)
        for topic in topics:
            writer.add_topic(topic, types[topic])
            if topic == contract.JOINT_STATES and self.get_parameter('sync_start').value:
                self.deferred.append(topic)
            else:
                self.subscribe(topic)
        self.batch_period = float(self.get_parameter('batch_period').value)
        writer.flush()                      # schemas and channels on disk from the start
        self.executor_ = common.events_executor(self)
        self.last_message = time.monotonic()
        self.get_logger().info(f"recording {', '.join(topics)} to {self.path} "
                               f'({writer.storage_name})')

    def subscribe(self, topic: str) -> None:
        msgtype = self.types[topic]
        qos = (qos_profile_parameter_events if topic == contract.PARAMETER_EVENTS
               else common.CONFIG_QOS if topic == contract.CONFIG else common.DATA_QOS)
        sub = self.tap.create_subscription(_msg_class(msgtype), topic, common.never, qos,
                                           raw=True)
        stream = Stream(topic, sub, msgtype in STAMPED, topic in GAP_CHECKED,
                        arrival=topic == contract.COMMAND)
        self.backlog.streams.append(stream)

    def sync(self) -> None:
        """
        Subscribe to the samples once the torque and estimate streams are matched.

        A lockstep plant starts when its samples have their subscribers, so
        subscribing to them last makes sure that no torque or estimate of the
        first samples goes by before the recorder hears it.
        """
        waiting = [s for s in self.backlog.streams
                   if s.topic in (contract.COMMAND, contract.ESTIMATE)
                   and s.sub.get_publisher_count() < 1]
        timed_out = time.monotonic() > self.sync_until
        if not waiting or timed_out:
            if timed_out and waiting:
                self.get_logger().warning('no controller seen: recording the samples anyway')
            for topic in self.deferred:
                self.subscribe(topic)
            self.deferred = []

    def take(self) -> int:
        """Take what the subscriptions hold and write what is due; return how many were taken."""
        n = self.backlog.take(time.time_ns())
        if n:
            self.last_message = time.monotonic()
        self.backlog.write_held(time.time_ns())
        return n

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
                next_take = now + self.batch_period
            if now >= next_flush:
                self.backlog.writer.flush()
                next_flush = now + self.flush_period
            ex.spin_once(timeout_sec=max(0.0, min(next_take, next_flush) - time.monotonic()))
        # stopped: write what is still arriving, then close (close())
        t_stop = time.monotonic()
        self.last_message = t_stop
        while (time.monotonic() - self.last_message < self.drain_time
               and time.monotonic() - t_stop < self.max_drain):
            if not self.take():
                time.sleep(self.batch_period)
            if time.monotonic() >= next_flush:
                self.backlog.writer.flush()
                next_flush = time.monotonic() + self.flush_period
        return 0

    def close(self) -> None:
        backlog = self.backlog
        backlog.finish(self.get_clock().now().nanoseconds)
        counts = ', '.join(f'{t} {n}' for t, n in backlog.writer.counts.items())
        self.get_logger().info(f'closed {self.path}: {counts}')
        for what, counts in (('lost before they reached the recorder',
                              {s.topic: s.lost for s in backlog.streams}),
                             ('without a readable header stamp (logged at the sample before)',
                              {s.topic: s.unreadable for s in backlog.streams})):
            if any(counts.values()):
                self.get_logger().warning(f'messages {what}: ' + ', '.join(
                    f'{t} {n}' for t, n in counts.items() if n))
        self.tap.destroy_node()


def main(args=None) -> int:
    return common.run(RecorderNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
