"""The nodes' fast wire format: the same bytes as rosbags' serializer, and rosbags as fallback."""

from __future__ import annotations

from friction_arm.bags import contract
from friction_arm.nodes import wire
import numpy as np
import pytest

STORE = contract.typestore()
Header = STORE.types['std_msgs/msg/Header']
Time = STORE.types['builtin_interfaces/msg/Time']
JointState = STORE.types['sensor_msgs/msg/JointState']
JS = 'sensor_msgs/msg/JointState'


def _joint_state(t_ns, names, position=(), velocity=(), effort=(), frame_id='',
                 little_endian=True):
    sec, nsec = divmod(t_ns, 1_000_000_000)
    msg = JointState(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id),
                     name=list(names), position=np.array(position, dtype=float),
                     velocity=np.array(velocity, dtype=float),
                     effort=np.array(effort, dtype=float))
    return bytes(STORE.serialize_cdr(msg, JS, little_endian=little_endian))


@pytest.mark.parametrize('t_ns', [0, 200_000, 1_234_567_890_123, 2**31 * 10**9 - 1])
def test_packed_bytes_are_rosbags_bytes(t_ns):
    assert wire.sample(t_ns, 0.25, -0.5) == _joint_state(t_ns, ['arm'], [0.25], effort=[-0.5])
    assert wire.estimate(t_ns, 0.25, 1.5) == _joint_state(t_ns, ['arm'], [0.25], [1.5])
    assert wire.command(t_ns, -0.75, 1.25, -0.5) == _joint_state(t_ns, ['arm'], [1.25], [-0.5],
                                                                 [-0.75])
    assert wire.command(t_ns, -0.75) == _joint_state(t_ns, ['arm'], [0.0], [0.0], [-0.75])


def test_reading_own_and_foreign_layouts():
    assert wire.read_sample(wire.sample(1_000_000_007, 0.125, 2.0)) == (1_000_000_007, 0.125)
    assert wire.read_command(wire.command(1_000_000_007, 3.5, 1.0, 0.5)) == (1_000_000_007, 3.5)
    # the command's layout before: no reference (position and velocity empty)
    old = _joint_state(1_000_000_007, ['arm'], effort=[3.5])
    assert wire.read_command(old) == (1_000_000_007, 3.5)
    assert contract.decode_joint_state(wire.command(9, 3.5, 1.0, 0.5)) == (
        9, ('arm',), (1.0,), (0.5,), (3.5,))
    # other publishers: no effort, a frame id, several joints, big-endian: rosbags reads them
    cases = [(_joint_state(5, ['arm'], [0.5]), 0.5),
             (_joint_state(5, ['arm'], [0.5], frame_id='base', effort=[1.0]), 0.5),
             (_joint_state(5, ['other', 'arm'], [9.0, 0.5], effort=[1.0, 2.0]), 0.5),
             (_joint_state(5, ['joint1'], [0.5]), 0.5),
             (_joint_state(5, ['arm'], [0.5], effort=[1.0], little_endian=False), 0.5)]
    for data, x1 in cases:
        assert wire.read_sample(data) == (5, x1)
    commands = [_joint_state(5, ['arm'], effort=[-2.5], little_endian=False),
                _joint_state(5, ['other', 'arm'], [1.0, 2.0], effort=[1.0, -2.5]),
                _joint_state(5, ['arm'], [0.5], effort=[-2.5], frame_id='base')]
    for data in commands:
        assert wire.read_command(data) == (5, -2.5)


def test_unreadable_messages_raise_value_error():
    with pytest.raises(ValueError, match='position'):
        wire.read_sample(_joint_state(5, ['arm']))
    with pytest.raises(ValueError):
        wire.read_sample(wire.sample(5, 0.1, 0.2)[:-3])
    with pytest.raises(ValueError, match='effort'):
        wire.read_command(_joint_state(5, ['arm'], [0.5]))
    with pytest.raises(ValueError):
        wire.read_command(b'\x00\x01\x00\x00\x01')


def test_own_layouts_are_read_without_rosbags(monkeypatch):
    """The loop's messages, the command in both its layouts, take the struct path."""
    def refuse(_data):
        raise AssertionError('read with rosbags')

    monkeypatch.setattr(wire.contract, 'decode_joint_state', refuse)
    assert wire.read_sample(wire.sample(7, 0.125, 2.0)) == (7, 0.125)
    assert wire.read_command(wire.command(7, -2.5, 1.0, 0.5)) == (7, -2.5)
    assert wire.read_command(_joint_state(7, ['arm'], effort=[-2.5])) == (7, -2.5)
