"""
Pieces the nodes share: topics, QoS, parameters, signals and the spin loop.

Every node runs the same way (:func:`run`): rclpy without its own signal
handlers, SIGINT and SIGTERM setting a flag that the node's loop checks, so
that each node can finish what it is doing (the recorder closes its bag,
publishers wait until subscribers have what was sent) before it exits. The
loops call ``spin_once`` with a short timeout rather than ``spin()``.

An override (``-p name:=value`` or ``--params-file``) of a parameter the
node does not declare is an error (:func:`refuse_unknown_parameters`): rclpy
would keep it silently, and the node would run with the default of the
parameter that was meant.
"""

from __future__ import annotations

import difflib
import math
import os
from pathlib import Path
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..model.params import ArmParams

CLOCK = '/clock'
# Samples and torques: reliable, and deep enough that a subscriber lagging by a
# couple of seconds at 5 kHz (the recorder under load) loses nothing.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
# What the lockstep loop itself subscribes with: best effort (with the reliable protocol
# the loop ran a third slower here); the plant sends a sample again when its
# torque does not come (plant.PlantNode.reply), so nothing is lost for good.
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
# The controller config: the latest one reaches late subscribers too.
CONFIG_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock as rclpy's time source subscribes to it (best effort, depth 1).
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
SPIN_TIMEOUT = 0.05      # s: how long a loop may sleep before it looks at its stop flag
SERVICE_PERIOD = 0.002   # s: a polling loop gives its executor a turn this often
IDLE_AFTER = 0.1         # s without messages after which a polling loop polls gently,
IDLE_POLL = 0.001        # every this many s
REALTIME_NAP = 5e-5      # s: a realtime polling loop sleeps this long between empty takes
# s at most a stopping node waits for its subscribers to acknowledge what it sent (a
# writer gone before a lost datagram is repaired loses the tail of its stream)
LINGER = 5.0
# the nodes' Fast DDS profile: a reliable writer's heartbeat every 50 ms, not every 3 s,
# so that lost datagrams are repaired and acknowledgements come at once (the file says why)
FAST_DDS_PROFILE = Path(__file__).with_name('fastdds.xml')


class Stop:
    """Set by SIGINT or SIGTERM (or by the node itself)."""

    def __init__(self):
        self._event = threading.Event()
        self.signal = None

    def __bool__(self) -> bool:
        return self._event.is_set()

    def trigger(self, signum=None) -> None:
        self.signal = signum
        self._event.set()

    def wait(self, timeout: float) -> bool:
        return self._event.wait(timeout)


def install_stop_handlers() -> Stop:
    stop = Stop()

    def handler(signum, _frame):
        if stop:                       # a second signal: leave at once
            raise KeyboardInterrupt
        stop.trigger(signum)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def linger(node: Node, publishers) -> None:
    """
    Wait until every subscriber has acknowledged what ``publishers`` sent (LINGER s at most).

    A publisher still waiting after that is named on the node's log (warning):
    a reliable subscriber may miss its last messages.
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + LINGER
    for pub in publishers:
        left = max(0.0, deadline - time.monotonic())
        try:
            acked = pub.wait_for_all_acked(Duration(seconds=left))
        except Exception:  # noqa: BLE001 - not every RMW implements it
            continue
        if not acked:
            node.get_logger().warning(
                f'{pub.topic_name}: not every subscriber acknowledged the last messages '
                f'within {LINGER:g} s; a recorder may miss them')


def run(node_class, args=None) -> int:
    """
    Create ``node_class(stop)``, run it and clean up; return the exit code.

    The node is run by calling its ``run()`` method. A ValueError (ModelError,
    bad parameters, an unknown parameter: see :func:`refuse_unknown_parameters`)
    raised while the node starts ends it with one line on stderr and exit code 2.
    Fast DDS reads FAST_DDS_PROFILE unless FASTRTPS_DEFAULT_PROFILES_FILE names
    another profile already.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.signals import SignalHandlerOptions

    stop = install_stop_handlers()
    os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(FAST_DDS_PROFILE))
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = node_class(stop)
        refuse_unknown_parameters(node)   # the node checked already; this catches one that did not
        code = node.run() or 0
    except (ValueError, InvalidParameterTypeException, InvalidParameterValueException) as err:
        name = node_class.__name__
        print(f'{name}: error: {err}', file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        code = 130
    finally:
        if node is not None:
            try:
                node.close()
            except Exception as err:  # noqa: BLE001 - report, but still shut down
                print(f'{node_class.__name__}: error while closing: {err}', file=sys.stderr)
                code = code or 1
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def events_executor(node: Node):
    """Return rclpy's EventsExecutor (the fast one) with ``node`` added."""
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor()
    executor.add_node(node)
    return executor


def tap_node(node: Node, role: str = 'tap') -> Node:
    """
    Create a hidden helper node ``_<name>_<role>`` whose subscriptions no executor spins.

    Their messages are taken with rclpy's non-blocking take (:func:`take`), the
    way ``rclpy.wait_for_message`` does it, by a loop that knows when to look.
    """
    return rclpy.create_node(f'_{node.get_name()}_{role}', context=node.context,
                             start_parameter_services=False, enable_rosout=False)


def take(sub):
    """Take the (serialized message, message info) waiting on raw subscription ``sub``, or None."""
    with sub.handle:
        return sub.handle.take_message(sub.msg_type, True)


class Inbox:
    """
    The one subscription a node's loop waits on, handed to ``callback`` by :meth:`serve`.

    In realtime mode it is reliable (DATA_QOS); in ``lockstep`` it is best
    effort (LOCKSTEP_QOS). Either is polled if ``busy_poll``: in lockstep
    busily, in realtime with naps of REALTIME_NAP between empty takes (a
    message waits at most about that long, and the core stays mostly free:
    the executor's wake-up, which it replaces, cost the realtime plant up to
    a sample period per message at 5 kHz, so that it applied commands late).

    Not polled: an ordinary raw subscription of ``node``: :meth:`serve`
    sleeps in the node's executor until it (or anything else) has something.

    Polled: the subscription sits on a :func:`tap_node`
    and :meth:`serve` takes from it directly. A message is handled microseconds
    after it arrives, without the executor's wake-up (an idle
    ``spin_once(0)`` of the EventsExecutor costs about 70 us here). Between
    empty takes the thread yields its core, so that the DDS threads that
    deliver the messages run even on a 2-core machine with both loops busy;
    every SERVICE_PERIOD the executor gets one turn (``spin_once(0)``) for the
    node's services, parameters and ``/clock``, so these must not bring more
    than one event per turn (``/clock`` at most at 1/SERVICE_PERIOD). After
    IDLE_AFTER s without a message it polls every IDLE_POLL s instead.
    """

    def __init__(self, node: Node, msg_class, topic: str, callback, lockstep: bool,
                 busy_poll: bool):
        self.callback = callback
        self.poll = busy_poll
        self.nap = 0.0 if lockstep else REALTIME_NAP
        self.tap = tap_node(node, 'inbox') if self.poll else None
        owner = self.tap if self.poll else node
        self.sub = owner.create_subscription(msg_class, topic,
                                             never if self.poll else callback,
                                             LOCKSTEP_QOS if lockstep else DATA_QOS, raw=True)
        self._next_turn = 0.0
        self._last_message = -math.inf

    def get_publisher_count(self) -> int:
        return self.sub.get_publisher_count()

    def serve(self, executor, timeout: float) -> None:
        """
        Handle the next message, or return after ``timeout`` s or a turn of ``executor``.

        Returns whether a message was handled (polled only; False otherwise).
        Polled, the callback gets the message and when DDS received it, on the
        perf_counter clock [s] (its ``received_timestamp``): a node that was
        busy meanwhile acts on it as of then.
        """
        if not self.poll:
            executor.spin_once(timeout_sec=timeout)
            return False
        deadline = time.perf_counter() + timeout
        while True:
            got = take(self.sub)
            if got is not None:
                now = time.perf_counter()
                self._last_message = now
                received = got[1].get('received_timestamp')
                late = 0.0 if received is None else max(0.0, (time.time_ns() - received) * 1e-9)
                self.callback(got[0], now - late)
                return True
            now = time.perf_counter()
            if now >= self._next_turn:
                self._next_turn = now + SERVICE_PERIOD
                executor.spin_once(timeout_sec=0.0)
                return False
            if now >= deadline:
                return False
            if self.nap:
                time.sleep(min(self.nap, max(deadline - now, 0.0)))
            elif now - self._last_message > IDLE_AFTER:
                time.sleep(IDLE_POLL)         # nothing for a while: poll gently
            else:
                os.sched_yield()

    def destroy(self) -> None:
        if self.tap is not None:
            self.tap.destroy_node()


def never(_data) -> None:
    """Do nothing: the callback of tapped subscriptions, whose messages are taken, never spun."""


def refuse_unknown_parameters(node: Node) -> None:
    """
    Raise ValueError (one line) if ``node`` was given overrides of parameters it does not declare.

    Overrides come from ``-p name:=value`` and ``--params-file``; rclpy keeps
    those it has no declaration for without a word (in
    ``node._parameter_overrides``; rclpy 7.1 has no public accessor). A node
    calls this once it has declared all its parameters and before it acts on
    any; those rclpy declares itself (``use_sim_time``, ...) count as
    declared. The message names each unknown parameter with the closest
    declared one (difflib), e.g. ``unknown parameter 'clock' (did you mean
    clock_mode?)``, and lists the declared ones when one has none close to it.
    """
    declared = node.list_parameters([], 0).names        # depth 0: every declared name
    unknown = sorted(set(node._parameter_overrides) - set(declared))
    if not unknown:
        return
    close = {name: difflib.get_close_matches(name, declared, n=1, cutoff=0.5) for name in unknown}
    names = ', '.join(f'{name!r}' + (f' (did you mean {match[0]}?)' if match else '')
                      for name, match in close.items())
    known = '' if all(close.values()) else f"; known: {', '.join(sorted(declared))}"
    raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {names}{known}")


def descriptor(text: str, read_only: bool = False, **kw) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=read_only, **kw)


def declare_model(node: Node, read_only: bool, prefix: str = 'model') -> None:
    """Declare model.J ... model.eta, defaults from ArmParams (the study's arm)."""
    docs = {'J': 'inertia [kg m^2]', 'D': 'viscous coefficient [N m s/rad]',
            'Fc': 'Coulomb friction level [N m]', 'Fs': 'static friction level [N m]',
            'vs': 'Stribeck velocity [rad/s]', 'eta': 'half width of the stick band [rad/s]'}
    for name, value in ArmParams().as_dict().items():
        node.declare_parameter(f'{prefix}.{name}', float(value),
                               descriptor(docs[name], read_only=read_only))


def model_from(node: Node, prefix: str = 'model') -> ArmParams:
    return ArmParams.from_mapping({name: node.get_parameter(f'{prefix}.{name}').value
                                   for name in ArmParams().as_dict()})


def optional_array(node: Node, name: str):
    """Return the value of a parameter declared by type only, None when it was never set."""
    param = node.get_parameter_or(name, None)
    if param is None or param.type_ == Parameter.Type.NOT_SET:
        return None
    try:
        return list(param.value)
    except Exception:  # noqa: BLE001 - uninitialized
        return None


def reject(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    return SetParametersResult(successful=True)


def finite_positive(name: str, value, allow_inf: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {value!r}') from None
    if math.isnan(value) or value <= 0 or (math.isinf(value) and not allow_inf):
        raise ValueError(f'{name} must be a positive number, got {value}')
    return value


def diagnostic(node: Node, name: str, level: bytes, message: str, values: dict) -> DiagnosticArray:
    """
    Return a DiagnosticArray of one status of the arm, stamped now by ``node``'s clock.

    The status has ``hardware_id`` "arm"; ``level`` is a DiagnosticStatus level and
    ``values`` is a {key: value} mapping, its values converted to str.
    """
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id='arm',
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg


def ns_to_stamp(t_ns: int):
    from builtin_interfaces.msg import Time

    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)
