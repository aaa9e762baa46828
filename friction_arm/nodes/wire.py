"""
The loop's own messages on the wire, packed and unpacked fast.

The plant and the controller exchange three messages per sample, 5000 times
a second. rosbags' typestore (:mod:`friction_arm.bags.contract`, the serializer
of everything else) takes 4-22 us per message here, about 70 us per sample in
all, and with it the lockstep loop ran 2000-6600 samples/s instead of
7000-8300 (``benchmarks/loop_rate.py``). So the few fixed layouts that the
nodes themselves send are packed with :mod:`struct` (little-endian XCDR1, as
rosbags and rclpy lay them out; ``test/test_wire.py`` checks every one byte
for byte against rosbags' serializer), and a message the fast path does not
recognise (another publisher's frame id or joints, big-endian) is left to
rosbags.

- ``/arm/joint_states`` sample: name ["arm"], position [x1], effort [u]
- ``/arm/state_estimate``: name ["arm"], position [xhat1], velocity [xhat2]
- ``/arm/joint_command``: stamped with the sample it answers, name ["arm"], position
  [y_d], velocity [dy_d/dt] (the reference the command regulated to), effort [u]

:func:`read_command` also reads the command's layout before (position and
velocity empty) fast, and any other JointState through rosbags.

The recorder reads the ``header.stamp`` of every stamped message it writes,
10 000 a second, with :func:`stamp_ns` (0.2 us against 1.8 us with rosbags'
deserializer of the header).
"""

from __future__ import annotations

import struct

from ..bags import contract

_CDR_LE = b'\x00\x01\x00\x00'
# header (stamp, frame_id ""), name ["arm"], then the three float64 sequences
_HEAD = '<4siII4sII4s'
_SAMPLE = struct.Struct(_HEAD + 'Id' + 'I' + 'Id')          # position [p], velocity [], effort [e]
_ESTIMATE = struct.Struct(_HEAD + 'Id' + 'I4xd' + 'I')      # position [p], velocity [v], effort []
_COMMAND = struct.Struct(_HEAD + 'Id' + 'I4xd' + 'I4xd')   # position [y_d], velocity [v_d], [u]
_OLD_COMMAND = struct.Struct(_HEAD + 'I' + 'I' + 'Id')      # position [], velocity [], effort [u]
_NAMES = (b'\x00\x00\x00\x00', 1, 4, b'arm\x00')           # frame_id "", name ["arm"]
# builtin_interfaces/Time (int32 sec, uint32 nanosec) by the CDR byte-order flag (data[1])
_STAMP = {0: struct.Struct('>iI'), 1: struct.Struct('<iI')}


def _head(t_ns: int) -> tuple:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return (_CDR_LE, sec, nsec, 1) + _NAMES


def sample(t_ns: int, position: float, effort: float) -> bytes:
    """Serialize an /arm/joint_states sample stamped t_ns [ns]: angle [rad], torque [N m]."""
    return _SAMPLE.pack(*_head(t_ns), 1, position, 0, 1, effort)


def estimate(t_ns: int, xhat1: float, xhat2: float) -> bytes:
    """Serialize an /arm/state_estimate: position [xhat1 rad], velocity [xhat2 rad/s]."""
    return _ESTIMATE.pack(*_head(t_ns), 1, xhat1, 1, xhat2, 0)


def command(t_ns: int, u: float, y_d: float = 0.0, v_d: float = 0.0) -> bytes:
    """
    Serialize an /arm/joint_command answering the sample stamped t_ns [ns].

    u: the torque [N m]; y_d [rad], v_d [rad/s]: the reference it regulated to.
    """
    return _COMMAND.pack(*_head(t_ns), 1, y_d, 1, v_d, 1, u)


def read_sample(data) -> tuple[int, float]:
    """
    Return (stamp [ns], angle of joint "arm" [rad]) of a serialized JointState.

    ValueError if it is no JointState or has no position for "arm" (or for
    its only joint, when it names none "arm").
    """
    if len(data) == _SAMPLE.size and data[:4] == _CDR_LE:
        fields = _SAMPLE.unpack(data)
        if fields[3] == 1 and fields[4:8] == _NAMES and fields[8:12:2] == (1, 0):
            return fields[1] * 1_000_000_000 + fields[2], fields[9]
    stamp, names, position, _, _ = contract.decode_joint_state(data)
    x1 = contract.arm_value(names, position)
    if x1 is None:
        raise ValueError('sample without a position')
    return stamp, x1


def read_command(data) -> tuple[int, float]:
    """
    Return (stamp [ns], torque of joint "arm" [N m]) of a serialized JointState command.

    ValueError if it is no JointState or has no effort for "arm" (or for its
    only joint, when it names none "arm").
    """
    if len(data) == _COMMAND.size and data[:4] == _CDR_LE:
        fields = _COMMAND.unpack(data)
        if fields[3] == 1 and fields[4:8] == _NAMES and fields[8:14:2] == (1, 1, 1):
            return fields[1] * 1_000_000_000 + fields[2], fields[13]
    elif len(data) == _OLD_COMMAND.size and data[:4] == _CDR_LE:
        fields = _OLD_COMMAND.unpack(data)
        if fields[3] == 1 and fields[4:8] == _NAMES and fields[8:11] == (0, 0, 1):
            return fields[1] * 1_000_000_000 + fields[2], fields[11]
    stamp, names, _, _, effort = contract.decode_joint_state(data)
    u = contract.arm_value(names, effort)
    if u is None:
        raise ValueError('command without an effort')
    return stamp, u


def read_reference(data) -> tuple[int, float, float]:
    """
    Return (stamp [ns], y_d [rad], dy_d/dt [rad/s]) of a serialized /arm/joint_command.

    The reference the command regulated to. A command of the layout before,
    without one, reads as the origin (its controller regulated to it).
    ValueError if it is no JointState.
    """
    if len(data) == _COMMAND.size and data[:4] == _CDR_LE:
        fields = _COMMAND.unpack(data)
        if fields[3] == 1 and fields[4:8] == _NAMES and fields[8:14:2] == (1, 1, 1):
            return fields[1] * 1_000_000_000 + fields[2], fields[9], fields[11]
    stamp, names, position, velocity, _ = contract.decode_joint_state(data)
    y_d, v_d = contract.arm_value(names, position), contract.arm_value(names, velocity)
    return stamp, 0.0 if y_d is None else y_d, 0.0 if v_d is None else v_d


def stamp_ns(data) -> int:
    """
    Return header.stamp [ns] of a serialized message whose first field is a std_msgs/Header.

    The stamp is the first thing after the 4-byte CDR encapsulation header,
    in the byte order that header gives, so it is read there directly; the
    rest of the message is not looked at. ValueError if ``data`` is no plain
    CDR payload (XCDR1, either byte order) long enough to hold a stamp.
    """
    if len(data) < 12 or data[0] != 0 or data[1] not in _STAMP:
        raise ValueError('not a CDR payload that starts with a header')
    sec, nanosec = _STAMP[data[1]].unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec
