"""
The recorder: its fast paths, its order and log times, and a full-rate lockstep run.

The first tests feed :class:`friction_arm.nodes.recorder.Backlog` from fake
subscriptions, so that arrival order and timing are what the test says (a
torque that comes late, a sample that comes late); the last one runs the
plant, the controller and the recorder as separate processes at full speed
and checks that the bag holds every message, once, at its time.
"""

from __future__ import annotations

import json
import shutil

from conftest import rclpy_available
from friction_arm.bags import BagWriter, contract, read_bag
from friction_arm.nodes import wire
import numpy as np
import pytest

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')]

RATE = 5000.0
PERIOD_NS = 200_000                 # ns between samples at RATE
HOLD_NS = 200_000_000               # the recorder's default hold_time, 0.2 s
STORE = contract.typestore()


# --------------------------------------------------------------------------- fast paths

def _joint_state(t_ns, little_endian=True, frame_id=''):
    sec, nanosec = divmod(t_ns, 1_000_000_000)
    msg = STORE.types['sensor_msgs/msg/JointState'](
        header=STORE.types['std_msgs/msg/Header'](
            stamp=STORE.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
            frame_id=frame_id),
        name=['other', 'arm'], position=np.array([1.0, 2.0]), velocity=np.array([], float),
        effort=np.array([3.0]))
    return bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState',
                                     little_endian=little_endian))


@pytest.mark.parametrize('t_ns', [0, 7, 1_234_567_890_123, -1_500_000_000, 2**31 * 10**9 - 1])
@pytest.mark.parametrize('little_endian', [True, False])
def test_stamp_read_from_the_bytes_is_rosbags_stamp(t_ns, little_endian):
    data = _joint_state(t_ns, little_endian, frame_id='base')
    assert wire.stamp_ns(data) == contract.stamp_ns(data) == t_ns
    assert wire.stamp_ns(wire.sample(abs(t_ns), 0.5, 1.0)) == abs(t_ns)


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00\x01\x00\x00', b'\x01\x00\x00\x00' * 4,
                                  b'\x00\x07\x00\x00' + bytes(12)])
def test_stamp_of_no_cdr_header_is_an_error(data):
    with pytest.raises(ValueError):
        wire.stamp_ns(data)


def _messages(n):
    """(topic, t_ns, data) of n samples with their torques and estimates, the loop's layout."""
    out = []
    for k in range(n):
        t_ns = k * PERIOD_NS
        out += [(contract.JOINT_STATES, t_ns, wire.sample(t_ns, 1e-3 * k, 0.1)),
                (contract.COMMAND, t_ns, wire.command(t_ns, -0.2)),
                (contract.ESTIMATE, t_ns, wire.estimate(t_ns, 1e-3 * k, 0.3))]
    return out


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_batched_writes_give_the_bag_rosbags_writes(tmp_path, storage):
    """write_many == write_raw one by one: byte for byte (MCAP, over several chunks), or read."""
    messages = [(contract.CONFIG, 0, contract.encode_string('gains: {N: [1, 2], L: [3, 4]}'))]
    messages += _messages(12_000)                  # 3.5 MB: rosbags closes chunks at 1 MiB
    bags = {}
    for how in ('one_by_one', 'batched'):
        (tmp_path / how).mkdir()
        with BagWriter(tmp_path / how / 'bag', storage) as writer:
            for i in range(0, len(messages), 997):
                batch = messages[i:i + 997]
                if how == 'batched':
                    writer.write_many(batch)
                else:
                    for message in batch:
                        writer.write_raw(*message)
                if i % (997 * 7) == 0:
                    writer.flush()
            writer.write_many([])
        bags[how] = tmp_path / how / 'bag'
    one, batched = bags['one_by_one'], bags['batched']
    assert (one / 'metadata.yaml').read_text() == (batched / 'metadata.yaml').read_text()
    if storage == 'mcap':
        assert (one / 'bag.mcap').read_bytes() == (batched / 'bag.mcap').read_bytes()
    a, b = read_bag(one), read_bag(batched)
    assert a.counts == b.counts == {contract.JOINT_STATES: 12_000, contract.COMMAND: 12_000,
                                    contract.ESTIMATE: 12_000, contract.CONFIG: 1}
    for field in ('t', 'x1', 'torque_t', 'torque', 'estimate_t', 'estimate'):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_a_batched_bag_killed_reads_to_its_last_flush(tmp_path):
    writer = BagWriter(tmp_path / 'bag')
    messages = _messages(4000)
    writer.write_many(messages[:9000])
    writer.flush()
    writer.write_many(messages[9000:])                 # never flushed: the process is killed
    writer._writer.storage.bio.flush()
    shutil.copytree(tmp_path / 'bag', tmp_path / 'copy')
    data = read_bag(tmp_path / 'copy', require=())
    assert not data.complete
    assert data.counts == {contract.JOINT_STATES: 3000, contract.COMMAND: 3000,
                           contract.ESTIMATE: 3000}
    writer.close()


# --------------------------------------------------------------------------- order, log times

class FakeSubscription:
    """A raw subscription fed by the test: ``publish`` queues, ``take_message`` takes."""

    msg_type = None

    def __init__(self):
        self.handle = self
        self.queue = []
        self.sequence = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def publish(self, data, source_ns, skip=0, received_ns=None):
        self.sequence += 1 + skip
        self.queue.append((data, {'source_timestamp': source_ns,
                                  'received_timestamp': received_ns or source_ns + 30_000,
                                  'publication_sequence_number': self.sequence}))

    def take_message(self, msg_type, raw):
        return self.queue.pop(0) if self.queue else None


class Loop:
    """
    A lockstep run as the recorder sees it, with a clock the test moves.

    The torques are std_msgs/Float64 without a stamp (the layout before, still
    recorded when asked for), the case where the recorder must find the
    sample a message belongs to. Sample k is published at source time
    T0 + k * 50 us, its torque 10 us
    and its estimate 20 us later; the messages are handed to the recorder at
    once or held back by the test (``late``: a topic held back from some
    sample on until :meth:`arrive`, as a reliable reader delivers a writer's
    messages in order).
    """

    T0 = 1_700_000_000_000_000_000              # wall clock [ns] of the first sample

    def __init__(self, tmp_path, storage='mcap'):
        from friction_arm.nodes.recorder import Backlog, Stream

        self.backlog = Backlog(BagWriter(tmp_path / 'bag', storage), HOLD_NS)
        self.path = tmp_path / 'bag'
        self.subs = {}
        for topic, stamped in ((contract.TORQUE, False), (contract.ESTIMATE, True),
                               (contract.CONFIG, False), (contract.JOINT_STATES, True)):
            self.subs[topic] = FakeSubscription()
            self.backlog.writer.add_topic(topic)
            stream = Stream(topic, self.subs[topic], stamped, topic != contract.CONFIG)
            self.backlog.streams.append(stream)
        self.late = []                         # (topic, data, source time) not handed in yet

    def publish(self, k, hold=()):
        """Publish sample k, its torque and estimate; topics in ``hold`` arrive late."""
        source = self.T0 + k * 50_000
        t_ns = k * PERIOD_NS
        for topic, data, dt in ((contract.JOINT_STATES, wire.sample(t_ns, 1e-3 * k, 0.1), 0),
                                (contract.TORQUE, contract.encode_float64(-1e-3 * k), 10_000),
                                (contract.ESTIMATE, wire.estimate(t_ns, 1e-3 * k, 0.3), 20_000)):
            if topic in hold:
                self.late.append((topic, data, source + dt))
            else:
                self.subs[topic].publish(data, source + dt)

    def arrive(self):
        """Hand in what was held back."""
        for topic, data, source in self.late:
            self.subs[topic].publish(data, source)
        self.late = []

    def batch(self, now_ns):
        self.backlog.take(now_ns)
        self.backlog.write_held(now_ns)

    def close(self):
        self.backlog.finish(clock_ns=123)
        return read_bag(self.path, require=())


def _check_every_message_at_its_time(data, n):
    assert data.counts[contract.JOINT_STATES] == data.counts[contract.TORQUE] == n
    np.testing.assert_array_equal(data.t, np.arange(n) * PERIOD_NS * 1e-9)
    np.testing.assert_array_equal(data.torque_t, data.t)          # each at the sample it answers
    np.testing.assert_array_equal(data.torque, -1e-3 * np.arange(n))
    np.testing.assert_array_equal(data.estimate_t, data.t)


def _run(loop, n, late_topic, first_late, arrival):
    """Publish n samples, ``late_topic`` held back from sample first_late until sample arrival."""
    for k in range(n):
        if k == arrival:
            loop.arrive()
        loop.publish(k, hold=(late_topic,) if first_late <= k < arrival else ())
        if k % 100 == 99:                   # a batch every 5 ms, each hold time after
            loop.batch(Loop.T0 + k * 50_000 + HOLD_NS)   # the messages it writes
    return loop.close()


def test_torques_that_come_late_are_logged_at_their_samples(tmp_path):
    """Torques from sample 100 on come after sample 800 was written: still at their samples."""
    _check_every_message_at_its_time(_run(Loop(tmp_path), 1000, contract.TORQUE, 100, 850), 1000)


def test_torques_wait_for_samples_that_come_late(tmp_path):
    """Samples from 100 on come after torque 300 was due: the torques wait for them."""
    _check_every_message_at_its_time(_run(Loop(tmp_path), 1000, contract.JOINT_STATES, 100, 350),
                                     1000)


def test_messages_without_a_sample_before_them(tmp_path):
    """
    A config before the first sample takes its stamp; one in a pause, the last sample's.

    The one in the pause is written once the samples have stopped for the
    hold time, so that a kill during a pause keeps it.
    """
    loop = Loop(tmp_path)
    config = loop.subs[contract.CONFIG]
    config.publish(contract.encode_string('gains: {N: [1, 2], L: [3, 4]}'), Loop.T0 - 10**9)
    loop.batch(Loop.T0)                            # nothing before the first sample
    assert loop.backlog.writer.counts[contract.CONFIG] == 0
    for k in range(10):
        loop.publish(k)
    paused = Loop.T0 + 10**9
    config.publish(contract.encode_string('gains: {N: [5, 6], L: [7, 8]}'), paused)
    loop.batch(paused + HOLD_NS + 1)
    assert loop.backlog.writer.counts[contract.CONFIG] == 1       # samples still expected
    loop.batch(paused + 3 * HOLD_NS)                                # none came: paused
    assert loop.backlog.writer.counts[contract.CONFIG] == 2
    data = loop.close()
    np.testing.assert_array_equal(data.torque_t, data.t)
    assert [c.t for c in data.configs] == [0.0, 9 * PERIOD_NS * 1e-9]


def test_no_sample_ever_logs_at_the_clock(tmp_path):
    loop = Loop(tmp_path)
    loop.subs[contract.CONFIG].publish(contract.encode_string('gains: {}'), Loop.T0)
    loop.subs[contract.TORQUE].publish(contract.encode_float64(1.0), Loop.T0)
    loop.batch(Loop.T0 + 10 * HOLD_NS)
    loop.backlog.finish(clock_ns=4_000_000_000)
    from rosbags.rosbag2 import Reader

    with Reader(loop.path) as reader:
        assert [t for _, t, _ in reader.messages()] == [4_000_000_000, 4_000_000_000]


def test_commands_are_logged_at_their_arrival_on_a_wall_clock(tmp_path):
    """Realtime stamps: a command at the time it was received; simulated stamps: at its stamp."""
    from friction_arm.nodes.recorder import Backlog, Stream

    backlog = Backlog(BagWriter(tmp_path / 'bag'), HOLD_NS)
    sub = FakeSubscription()
    backlog.writer.add_topic(contract.COMMAND)
    backlog.streams.append(Stream(contract.COMMAND, sub, True, True, arrival=True))
    wall = Loop.T0 + 5 * PERIOD_NS
    sub.publish(wire.command(Loop.T0, 0.5), wall - 40_000, received_ns=wall)
    sub.publish(wire.command(3 * PERIOD_NS, 0.25), wall + 1000, received_ns=wall + 2000)
    backlog.take(wall + 10 * HOLD_NS)
    backlog.finish(clock_ns=0)
    data = read_bag(tmp_path / 'bag', require=())
    assert data.torque.tolist() == [0.25, 0.5]           # in log time order
    np.testing.assert_array_equal(np.round(data.torque_t * 1e9), [3 * PERIOD_NS, Loop.T0])
    np.testing.assert_array_equal(np.round(data.arrival * 1e9), [3 * PERIOD_NS, wall])


def test_gaps_in_sequence_numbers_are_counted(tmp_path):
    loop = Loop(tmp_path)
    samples = loop.subs[contract.JOINT_STATES]
    for k, skip in enumerate((0, 0, 3, 0, 1)):
        samples.publish(wire.sample(k * PERIOD_NS, 0.0, 0.0), Loop.T0 + k, skip=skip)
    loop.batch(Loop.T0 + HOLD_NS)
    stream = next(s for s in loop.backlog.streams if s.topic == contract.JOINT_STATES)
    assert stream.lost == 4
    loop.close()


def test_a_topic_with_several_writers_is_ordered_by_source_time(tmp_path):
    loop = Loop(tmp_path)
    for k in range(3):
        loop.publish(k)
    config = loop.subs[contract.CONFIG]
    for source, text in ((Loop.T0 + 90_000, 'b: 2'), (Loop.T0 + 40_000, 'a: 1')):
        config.publish(contract.encode_string(text), source)
    loop.batch(Loop.T0 + 10 * HOLD_NS)
    data = loop.close()
    assert [c.doc for c in data.configs] == [{'a': 1}, {'b': 2}]
    assert [c.t for c in data.configs] == [0.0, PERIOD_NS * 1e-9]   # after sample 1: its time


# --------------------------------------------------------------------------- at full rate

def _file_order(bag):
    """(topic, log time [ns]) of the messages of ``bag`` as they lie in its MCAP file."""
    from mcap.reader import make_reader

    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        reader = make_reader(fh)
        return [(channel.topic, message.log_time)
                for _, channel, message in reader.iter_messages(log_time_order=False)]


@pytest.mark.alone
def test_full_rate_lockstep_run_loses_and_reorders_nothing(nodes, tmp_path):
    """
    Plant, controller and recorder as processes, lockstep at full speed: every message, in order.

    Every sample, torque and estimate of 4 s (20 001 each) is in the bag once,
    logged at its sample's time, each topic in time order in the file, and
    the recorder saw no gap in any writer's sequence numbers. The rate is
    printed (benchmarks/loop_rate.py measures it).
    """
    bag, stats = tmp_path / 'full', tmp_path / 'stats.json'
    nodes.start('recorder', f'bag:={bag}')
    nodes.start('controller', 'use_sim_time:=true')
    plant = nodes.start('plant', 'duration:=4.0', 'wait_subscribers:=2', f'stats_file:={stats}')
    plant.wait(300)
    assert plant.returncode == 0
    assert nodes.stop('controller') == 0
    assert nodes.stop('recorder') == 0
    n = 20_001
    data = read_bag(bag)
    assert data.complete and data.duplicates == 0
    for topic in (contract.JOINT_STATES, contract.COMMAND, contract.ESTIMATE):
        assert data.counts[topic] == n, topic
    np.testing.assert_allclose(data.t, np.arange(n) / RATE, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(data.torque_t, data.t)
    np.testing.assert_array_equal(data.arrival, data.t)            # lockstep: at its sample
    np.testing.assert_array_equal(data.estimate_t, data.t)
    np.testing.assert_allclose(data.effort[1:], data.torque[:-1], rtol=0, atol=1e-12)
    order = _file_order(bag)
    for topic in (contract.JOINT_STATES, contract.COMMAND, contract.ESTIMATE):
        times = np.array([t for name, t in order if name == topic])
        assert np.all(np.diff(times) > 0), f'{topic} out of order in the file'
    log = nodes.log('recorder')
    assert 'lost' not in log and 'WARN' not in log, log
    rate = json.loads(stats.read_text())['samples_per_second']
    print(f'\nlockstep with the recorder: {rate:.0f} samples/s')
