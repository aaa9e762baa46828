"""Experiment bags: writing, reading (MCAP and SQLite3), segments, unfinished and broken bags."""

from __future__ import annotations

import math
import shutil

from friction_arm.bags import BagError, BagWriter, contract, read_bag, write_experiment
import numpy as np
import pytest

CONFIG_SMALL = {'gains': {'N': [-0.26, -0.06], 'L': [2.3077, 1.4793]}, 'compensation': 'switch',
                'model': {'J': 0.026, 'D': 0.071, 'Fc': 0.4195, 'Fs': 0.5005, 'vs': 0.15,
                          'eta': 1e-5}, 'sample_rate': 1000.0}
CONFIG_LARGE = {**CONFIG_SMALL, 'gains': {'N': [-3.016, -0.449], 'L': [21.2677, 101.8901]},
                'stamp': 0.5005}


def _series(n=1000, rate=1000.0):
    t = np.arange(n) / rate
    return t, 0.2 * np.sin(2 * np.pi * t), 0.4 * np.cos(2 * np.pi * t)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_roundtrip_and_segments(tmp_path, storage):
    t, x1, u = _series()
    est = np.c_[x1 * 0.9, np.gradient(x1, t)]
    path = write_experiment(tmp_path / 'bag', t, x1, torque=u, storage=storage,
                            configs=[(0.0, CONFIG_SMALL), (0.7, CONFIG_LARGE)], effort=u,
                            estimate=est)
    data = read_bag(path)
    assert data.complete and data.storage == storage and data.note is None
    assert data.counts == {contract.JOINT_STATES: 1000, contract.COMMAND: 1000,
                           contract.ESTIMATE: 1000, contract.CONFIG: 2}
    np.testing.assert_allclose(data.t, t, atol=1e-12)
    np.testing.assert_array_equal(data.x1, x1)
    np.testing.assert_array_equal(data.effort, u)
    np.testing.assert_array_equal(data.torque, u)
    np.testing.assert_array_equal(data.estimate, est)
    first, second = data.segments()
    # the config's own "stamp" (0.5005 s) wins over its log time (0.7 s)
    assert first.t_start == 0.0 and first.t_end == pytest.approx(0.5005)
    assert second.t_start == pytest.approx(0.5005) and second.t_end == pytest.approx(0.999)
    assert first.t.size + second.t.size == 1000 and second.t[0] == pytest.approx(0.501)
    assert second.settings.gains.N == (-3.016, -0.449)
    assert first.torque.size + second.torque.size == 1000


def test_messages_read_in_rclpy():
    """What the nodes publish raw (rosbags' CDR) reads in rclpy as it was meant."""
    from conftest import rclpy_available

    if not rclpy_available():
        pytest.skip('rclpy (ros-jazzy wheels) missing')
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Header, String

    stamp = Time(sec=1234, nanosec=567_890_123)
    for kw in ({}, {'effort': -0.5}, {'velocity': 1.5}, {'effort': -0.5, 'velocity': 1.5}):
        ours = contract.encode_joint_state(1_234_567_890_123, 0.25, **kw)
        theirs = JointState(header=Header(stamp=stamp), name=['arm'], position=[0.25],
                            velocity=[kw['velocity']] if 'velocity' in kw else [],
                            effort=[kw['effort']] if 'effort' in kw else [])
        assert deserialize_message(ours, JointState) == theirs, kw
        assert contract.stamp_ns(ours) == 1_234_567_890_123
    assert deserialize_message(contract.encode_float64(0.75), Float64) == Float64(data=0.75)
    assert deserialize_message(contract.encode_string('a: 1'), String) == String(data='a: 1')


def test_decoding_messages_from_elsewhere():
    """Two joints, a frame id, no velocity: the arm's values are found by name."""
    store = contract.typestore()
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    JointState = store.types['sensor_msgs/msg/JointState']
    two = JointState(header=Header(stamp=Time(sec=3, nanosec=4), frame_id='base'),
                     name=['other', 'arm'], position=np.array([1.0, 2.0]),
                     velocity=np.array([], dtype=float), effort=np.array([3.0, 4.0]))
    raw = store.serialize_cdr(two, 'sensor_msgs/msg/JointState')
    assert contract.decode_joint_state(raw) == (3_000_000_004, ('other', 'arm'), (1.0, 2.0), (),
                                                (3.0, 4.0))
    assert contract.stamp_ns(raw) == 3_000_000_004
    Float64 = store.types['std_msgs/msg/Float64']
    raw = store.serialize_cdr(Float64(data=-2.5), 'std_msgs/msg/Float64')
    assert contract.decode_float64(raw) == -2.5
    with pytest.raises(ValueError):
        contract.decode_float64(b'\x00\x01\x00\x00\x01')


def _unfinished(tmp_path, storage='mcap', flush_every=200, n=1000):
    """
    Write a bag whose writer stopped without closing (as after SIGKILL).

    The writer flushed every so often.
    """
    t, x1, u = _series(n)
    writer = BagWriter(tmp_path / 'bag', storage)
    writer.config(0.0, CONFIG_SMALL)
    for k in range(n):
        writer.joint_state(t[k], x1[k])
        writer.command(t[k], u[k])
        if (k + 1) % flush_every == 0:
            writer.flush()
    # no close(): the process is gone; the pending chunk was never written
    writer._writer.storage.bio.flush() if storage == 'mcap' else None
    return tmp_path / 'bag'


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_unfinished_bag_reads_to_last_flush(tmp_path, storage):
    path = _unfinished(tmp_path, storage, flush_every=300, n=1000)
    assert not (path / 'metadata.yaml').exists()
    data = read_bag(path)
    assert not data.complete and 'unfinished' in data.note
    assert data.counts[contract.JOINT_STATES] == 900      # up to the last flush
    np.testing.assert_allclose(data.t, np.arange(900) / 1000.0, atol=1e-12)
    assert len(data.segments()) == 1


def test_unfinished_mcap_cut_mid_record(tmp_path):
    path = _unfinished(tmp_path, 'mcap', flush_every=250, n=1000)
    mcap = next(path.glob('*.mcap'))
    size = mcap.stat().st_size
    with open(mcap, 'r+b') as fh:                          # the last chunk half written
        fh.truncate(size - 20000)
    data = read_bag(path)
    assert data.counts[contract.JOINT_STATES] == 750


def test_truncated_finished_bag_is_an_error(tmp_path):
    t, x1, u = _series()
    path = write_experiment(tmp_path / 'bag', t, x1, torque=u, configs=[(0.0, CONFIG_SMALL)])
    mcap = next(path.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match='truncated or damaged') as err:
        read_bag(path)
    assert '\n' not in str(err.value)


def test_missing_topic_and_non_bag(tmp_path):
    t, x1, _ = _series(50)
    path = write_experiment(tmp_path / 'bag', t, x1, configs=[(0.0, CONFIG_SMALL)])
    with pytest.raises(BagError, match='has no commands: no messages on /arm/joint_command or '
                                       '/arm/torque_command'):
        read_bag(path)
    assert read_bag(path, require=[contract.JOINT_STATES]).t.size == 50
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='is not a bag'):
        read_bag(tmp_path / 'empty')
    with pytest.raises(BagError, match='no such file'):
        read_bag(tmp_path / 'nothing')
    (tmp_path / 'file.txt').write_text('x')
    with pytest.raises(BagError, match='is not a bag'):
        read_bag(tmp_path / 'file.txt')
    junk = tmp_path / 'junk'
    junk.mkdir()
    (junk / 'junk.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        read_bag(junk)


def test_writer_refuses_existing_folder(tmp_path):
    (tmp_path / 'bag').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'bag')
    with pytest.raises(BagError, match='does not exist'):
        BagWriter(tmp_path / 'no' / 'bag')


def test_duplicate_samples_are_dropped(tmp_path):
    """A plant that re-sent sample 0 at start-up: the reader keeps one."""
    with BagWriter(tmp_path / 'bag') as writer:
        writer.config(0.0, CONFIG_SMALL)
        for t in (0.0, 0.0, 0.001, 0.002):
            writer.joint_state(t, 0.1)
            writer.command(t, 0.2)
    data = read_bag(tmp_path / 'bag')
    assert data.duplicates == 1 and data.t.tolist() == [0.0, 0.001, 0.002]


def test_segments_of_a_bag_with_nan_effort_and_no_estimate(tmp_path):
    t, x1, u = _series(10)
    path = write_experiment(tmp_path / 'bag', t, x1, torque=u, configs=[(0.0, CONFIG_SMALL)])
    data = read_bag(path)
    assert np.all(np.isnan(data.effort)) and data.estimate.shape == (0, 2)
    seg, = data.segments()
    assert seg.t_end == pytest.approx(0.009) and math.isclose(seg.duration, 0.009)
    shutil.rmtree(path)


def test_old_layout_reads_with_its_timing_approximate(tmp_path):
    """Commands as std_msgs/Float64 (the layout before): read, their timing said approximate."""
    t, x1, u = _series(200)
    old = read_bag(write_experiment(tmp_path / 'old', t, x1, torque=u, legacy=True,
                                    configs=[(0.0, CONFIG_SMALL)]))
    new = read_bag(write_experiment(tmp_path / 'new', t, x1, torque=u,
                                    configs=[(0.0, CONFIG_SMALL)]))
    assert old.command_topic == contract.TORQUE and new.command_topic == contract.COMMAND
    assert 'approximate' in old.timing_note and new.timing_note is None
    for data in (old, new):
        np.testing.assert_array_equal(data.torque, u)
        np.testing.assert_allclose(data.torque_t, t, atol=1e-9)
        np.testing.assert_allclose(data.arrival, t, atol=1e-9)
        assert data.clock == 'lockstep' and data.timing is None


def test_realtime_bag_keeps_which_sample_a_command_answers_and_the_timing(tmp_path):
    """Commands logged at arrival, stamped with their sample; the plant's figures read back."""
    from friction_arm.bags.timing import Figures, Limits, STATUS, TimingLog

    t0 = 1.7e9
    t, x1, u = _series(300)
    arrival = t + 0.25e-3 + 1e-4 * np.sin(np.arange(t.size))   # 0.15 ... 0.35 ms late
    log = TimingLog(Limits(late_limit=3e-4), 1e-3)
    for k in range(t.size):
        log.sample(1e-5)
        log.reply(arrival[k] - t[k])
    figures = log.figures(wall=0.3)
    with BagWriter(tmp_path / 'bag') as writer:
        writer.config(t0, CONFIG_SMALL)
        for k in range(t.size):
            writer.joint_state(t0 + t[k], x1[k])
            writer.command(t0 + t[k], u[k], t0 + arrival[k])
        writer.diagnostics(t0 + 0.3, [(STATUS, figures.level, figures.message(),
                                       figures.as_values())])
    data = read_bag(tmp_path / 'bag')
    assert data.clock == 'realtime'
    np.testing.assert_allclose(data.torque_t - t0, t, atol=1e-6)
    np.testing.assert_allclose(data.arrival - data.torque_t, arrival - t, atol=2e-6)
    assert data.timing == figures and isinstance(data.timing, Figures)
    late = int(np.sum(arrival - t > 3e-4))
    assert 0 < late == figures.late_replies and figures.kept
    assert figures.slow_replies == (late > 0.01 * t.size) and figures.level == 1    # WARN
    assert figures.latency_p50 == pytest.approx(np.median(arrival - t), rel=1e-12)


def test_acting_torque_is_the_held_command_integrated():
    """The mean torque over each period against the held command summed on a fine grid."""
    from friction_arm.bags.timing import acting_torque

    rng = np.random.default_rng(3)
    dt, n = 1e-3, 60
    t = np.arange(n) * dt
    arrival = t + rng.uniform(0.1, 2.5, n) * dt            # some overtake the next sample
    arrival[20:26] = arrival[19] + 1e-4                     # and a burst after a stall
    u = rng.normal(0.0, 0.5, n)
    timeout = 1.5e-3
    fine = np.arange(n * 1000) * dt / 1000 + dt / 2000     # midpoints of 1 us steps
    fresh, newest = [], -1.0
    for k in np.argsort(arrival, kind='stable'):            # a command older than one
        if t[k] >= newest:                                  # applied already is dropped
            fresh.append(k)
            newest = t[k]
    assert len(fresh) < n                                   # some were
    held = np.zeros(fine.size)
    for i, k in enumerate(fresh):
        a = arrival[k]
        nxt = arrival[fresh[i + 1]] if i + 1 < len(fresh) else np.inf
        held[(fine >= a) & (fine < min(nxt, a + timeout))] = u[k]
    expected = held.reshape(n, 1000).mean(axis=1)
    np.testing.assert_allclose(acting_torque(t, t, arrival, u, timeout), expected, atol=2e-3)
    np.testing.assert_array_equal(acting_torque(t, t, t, u), u)    # lockstep: the answer itself


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_the_commands_reference_reads_back_cut_by_segment(tmp_path, storage):
    """Each command's reference [y_d, dy_d/dt] reads back with it, and segments cut it alike."""
    t, x1, u = _series()
    reference = np.c_[np.where(t < 0.4, 0.0, 1.0), np.where(t < 0.6, 0.0, -0.25)]
    data = read_bag(write_experiment(tmp_path / 'bag', t, x1, torque=u, reference=reference,
                                     storage=storage,
                                     configs=[(0.0, CONFIG_SMALL), (0.7, CONFIG_LARGE)]))
    np.testing.assert_array_equal(data.reference, reference)
    assert data.reference_missing == 0 and data.reference_note is None
    first, second = data.segments()
    for segment in (first, second):
        assert segment.reference.shape == (segment.torque.size, 2)
        k = np.round(segment.torque_t * 1000).astype(int)
        np.testing.assert_array_equal(segment.reference, reference[k])


def test_commands_of_the_layouts_before_read_the_origin_as_their_reference(tmp_path):
    """No position and velocity in the commands (or Float64 commands): [0, 0], and said so."""
    t, x1, u = _series(200)
    for legacy in (False, True):
        data = read_bag(write_experiment(tmp_path / f'old-{legacy}', t, x1, torque=u,
                                         legacy=legacy, configs=[(0.0, CONFIG_SMALL)]))
        np.testing.assert_array_equal(data.torque, u)
        assert data.reference.shape == (200, 2) and not np.any(data.reference)
        assert data.reference_missing == 200
        assert data.reference_note.startswith('200 of 200 commands carry no reference')
        seg, = data.segments()
        assert seg.reference.shape == (200, 2)


def test_a_sampled_run_is_written_with_its_reference(tmp_path):
    """write_sampled_run: the reference of every sample (a step at 0.2 s) is in its command."""
    from friction_arm.bags import write_sampled_run
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.model.reference import Reference
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.sampled import sampled_loop

    settings = ControllerSettings(sample_rate=1000.0)
    reference = Reference.from_rows([[0.0, 0.0], [0.2, 0.0], [0.2, 1.0]])
    run = sampled_loop(ModelSpec(), settings, (0.0, 0.0), (0.0, 0.0), 0.4, reference)
    data = read_bag(write_sampled_run(tmp_path / 'bag', run, settings))
    np.testing.assert_array_equal(data.reference, run.reference)
    assert data.reference[199, 0] == 0.0 and data.reference[200, 0] == 1.0
    np.testing.assert_array_equal(data.torque, run.torque)
