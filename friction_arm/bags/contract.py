"""
The bag contract (docs/bag-contract.md): topics, types and their messages.

The topic names and message types of an experiment, and the serialization
and deserialization of the contract's message types with rosbags'
typestore. The bag writer and reader use them, and so do the nodes, for
the raw messages they publish and take.
"""

from __future__ import annotations

import functools
import struct

import numpy as np

JOINT_STATES = '/arm/joint_states'
COMMAND = '/arm/joint_command'         # the torque and reference, stamped with the sample
TORQUE = '/arm/torque_command'         # the torque as std_msgs/Float64: the layout before
ESTIMATE = '/arm/state_estimate'
CONFIG = '/arm/controller/config'
PARAMETER_EVENTS = '/parameter_events'
DIAGNOSTICS = '/diagnostics'
EVENTS = '/arm/events'                 # the analyzer's watch and cure, one JSON document each
# trajectory_msgs/msg/JointTrajectory to the controller: not recorded (the commands carry the
# reference the controller made of it)
TRAJECTORY = '/arm/joint_trajectory'
REFERENCE_STATUS = 'friction_arm: reference'   # the controller's verdicts on /diagnostics
CONTRACT_TOPICS = {
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    COMMAND: 'sensor_msgs/msg/JointState',
    ESTIMATE: 'sensor_msgs/msg/JointState',
    CONFIG: 'std_msgs/msg/String',
    PARAMETER_EVENTS: 'rcl_interfaces/msg/ParameterEvent',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    EVENTS: 'std_msgs/msg/String',
}
LEGACY_TOPICS = {TORQUE: 'std_msgs/msg/Float64'}
COMMAND_TOPICS = (COMMAND, TORQUE)     # a bag needs one of them
# what a bag must hold; COMMAND here means: commands on COMMAND or TORQUE
REQUIRED_TOPICS = (JOINT_STATES, COMMAND, CONFIG)
JOINT_NAME = 'arm'


class BagError(RuntimeError):
    """A bag that cannot be read or written; the message is one line."""


@functools.cache
def typestore():
    """Return rosbags' ROS 2 Jazzy types: the one CDR (de)serializer of the bags and the nodes."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _deserialize(data, msgtype: str):
    """Deserialize ``data`` with rosbags; ValueError (one line) if it is not a ``msgtype``."""
    from rosbags.serde import SerdeError

    try:
        return typestore().deserialize_cdr(data, msgtype)
    except SerdeError as err:
        raise ValueError(f'not a {msgtype}: {err}') from None


def _message(msgtype: str, **fields):
    return typestore().types[msgtype](**fields)


def _time(t_ns: int):
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _message('builtin_interfaces/msg/Time', sec=sec, nanosec=nsec)


def _values(value: float | None) -> np.ndarray:
    return np.array(() if value is None else (value,), dtype=np.float64)


def encode_joint_state(t_ns: int, position: float, effort: float | None = None,
                       velocity: float | None = None) -> bytes:
    """
    Serialize a sensor_msgs/JointState stamped t_ns [ns], name ["arm"].

    One value per field given: position [rad], effort [N m], velocity [rad/s].
    """
    header = _message('std_msgs/msg/Header', stamp=_time(t_ns), frame_id='')
    msg = _message('sensor_msgs/msg/JointState', header=header, name=[JOINT_NAME],
                   position=_values(position), velocity=_values(velocity),
                   effort=_values(effort))
    return bytes(typestore().serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def encode_float64(value: float) -> bytes:
    """Serialize a std_msgs/Float64."""
    msg = _message('std_msgs/msg/Float64', data=float(value))
    return bytes(typestore().serialize_cdr(msg, 'std_msgs/msg/Float64'))


def encode_string(text: str) -> bytes:
    """Serialize a std_msgs/String."""
    msg = _message('std_msgs/msg/String', data=text)
    return bytes(typestore().serialize_cdr(msg, 'std_msgs/msg/String'))


def decode_joint_state(data):
    """Return (stamp_ns, names, position, velocity, effort) of a serialized JointState."""
    msg = _deserialize(data, 'sensor_msgs/msg/JointState')
    stamp = msg.header.stamp
    return (stamp.sec * 1_000_000_000 + stamp.nanosec, tuple(msg.name),
            tuple(msg.position.tolist()), tuple(msg.velocity.tolist()), tuple(msg.effort.tolist()))


def arm_value(names, values) -> float | None:
    """
    Return the entry of joint "arm" in a JointState field ``values``, or None if it has none.

    ``names``: the message's joint names; without "arm" among them, the
    first joint is taken (a one-joint message that names its joint otherwise).
    """
    i = names.index(JOINT_NAME) if JOINT_NAME in names else 0
    return values[i] if len(values) > i else None


def decode_diagnostics(data) -> list[tuple[str, int, str, dict]]:
    """Return (name, level, message, {key: value}) of each status of a DiagnosticArray."""
    msg = _deserialize(data, 'diagnostic_msgs/msg/DiagnosticArray')
    return [(s.name, int(s.level), s.message, {kv.key: kv.value for kv in s.values})
            for s in msg.status]


def encode_diagnostics(t_ns: int, statuses) -> bytes:
    """Serialize a DiagnosticArray stamped t_ns of (name, level, message, {key: value})."""
    header = _message('std_msgs/msg/Header', stamp=_time(t_ns), frame_id='')
    status = [_message('diagnostic_msgs/msg/DiagnosticStatus', level=level, name=name,
                       message=message, hardware_id=JOINT_NAME,
                       values=[_message('diagnostic_msgs/msg/KeyValue', key=k, value=str(v))
                               for k, v in values.items()])
              for name, level, message, values in statuses]
    msg = _message('diagnostic_msgs/msg/DiagnosticArray', header=header, status=status)
    return bytes(typestore().serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))


def decode_float64(data) -> float:
    """Return the value of a serialized std_msgs/Float64."""
    return float(_deserialize(data, 'std_msgs/msg/Float64').data)


def decode_string(data) -> str:
    """Return the text of a serialized std_msgs/String."""
    return _deserialize(data, 'std_msgs/msg/String').data


def stamp_ns(data) -> int:
    """
    Return header.stamp [ns] of a serialized message whose first field is a std_msgs/Header.

    Only the header is deserialized (rosbags' deserializer of std_msgs/Header
    run on the start of the payload, after the 4-byte CDR encapsulation).
    """
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError('not a CDR payload')
    header = typestore().get_msgdef('std_msgs/msg/Header')
    read = header.deserialize_cdr_le if data[1] else header.deserialize_cdr_be
    try:
        stamp = read(memoryview(data)[4:], 0, header.cls, typestore())[0].stamp
    except (struct.error, UnicodeDecodeError) as err:
        raise ValueError(f'no std_msgs/msg/Header at the start: {err}') from None
    return stamp.sec * 1_000_000_000 + stamp.nanosec
