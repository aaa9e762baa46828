"""
Sending trajectories to a running controller node, and hearing its verdicts.

The controller (:mod:`friction_arm.nodes.controller`) takes
``trajectory_msgs/JointTrajectory`` on ``/arm/joint_trajectory`` and answers
each on ``/diagnostics`` (the status "friction_arm: reference": OK with the
start, the end and the points, or the reason it refused).
:func:`trajectory_message` builds the message, :class:`TrajectorySender`
sends one and waits for its verdict. The experiment runner and the
``goto`` and ``trajectory`` commands use them.
"""

from __future__ import annotations

import time

from ..bags.contract import DIAGNOSTICS, JOINT_NAME, REFERENCE_STATUS, TRAJECTORY
from ..cli import CommandError

SETTLE = 0.5          # s given to the controller's side to match us, once we see it matched


def trajectory_message(points, stamp: float = 0.0):
    """
    Return the JointTrajectory of ``points`` (:class:`Point`) for joint "arm".

    ``stamp`` [s] on the samples' clock is its header stamp (0: "start now").
    """
    from builtin_interfaces.msg import Duration, Time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def seconds(t, kind):
        sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
        return kind(sec=int(sec), nanosec=int(nanosec))

    msg = JointTrajectory(joint_names=[JOINT_NAME])
    msg.header.stamp = seconds(stamp, Time)
    msg.points = [JointTrajectoryPoint(
        positions=[float(p.position)],
        velocities=[] if p.velocity is None else [float(p.velocity)],
        time_from_start=seconds(p.time, Duration)) for p in points]
    return msg


class TrajectorySender:
    """
    Trajectories to the controller node ``controller`` and its verdicts on them.

    ``node`` publishes on /arm/joint_trajectory and subscribes to /diagnostics;
    ``executor`` spins it. :meth:`connect` waits until the controller is
    matched both ways; :meth:`send` sends one trajectory and returns the
    controller's status message (CommandError, one line: refused, or no
    answer), :meth:`publish` any JointTrajectory and returns the status.
    """

    def __init__(self, node, executor, controller: str = 'controller'):
        from diagnostic_msgs.msg import DiagnosticArray
        from trajectory_msgs.msg import JointTrajectory

        self.node, self.executor = node, executor
        self.controller = controller.strip('/')
        self.status_name = REFERENCE_STATUS
        self.pub = node.create_publisher(JointTrajectory, TRAJECTORY, 10)
        self.sub = node.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_status, 10)
        self.verdicts = []

    def _on_status(self, msg) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name == self.status_name and values.get('source') == 'trajectory':
                self.verdicts.append(status)

    def _spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def _matched(self) -> bool:
        def by_controller(infos):
            return any(info.node_name == self.controller for info in infos)
        return (self.pub.get_subscription_count() > 0 and self.sub.get_publisher_count() > 0
                and by_controller(self.node.get_subscriptions_info_by_topic(TRAJECTORY))
                and by_controller(self.node.get_publishers_info_by_topic(DIAGNOSTICS)))

    def connect(self, timeout: float) -> None:
        """Wait until the controller takes our trajectories and we its statuses (timeout [s])."""
        end = time.monotonic() + timeout
        while not self._matched():
            if time.monotonic() > end:
                raise CommandError(f'no controller {self.controller} subscribing to {TRAJECTORY} '
                                   f'and publishing on {DIAGNOSTICS} within {timeout:g} s')
            self._spin(0.05)
        self._spin(SETTLE)

    def publish(self, msg, timeout: float):
        """Publish JointTrajectory ``msg``; return the controller's verdict (DiagnosticStatus)."""
        self.verdicts.clear()
        self.pub.publish(msg)
        end = time.monotonic() + timeout
        while not self.verdicts:
            if time.monotonic() > end:
                raise CommandError(f'no answer from the controller {self.controller} within '
                                   f'{timeout:g} s')
            self._spin(0.05)
        return self.verdicts[0]

    def send(self, points, stamp: float = 0.0, timeout: float = 10.0) -> str:
        """Send ``points`` stamped ``stamp`` [s]; return the verdict's message once accepted."""
        from diagnostic_msgs.msg import DiagnosticStatus

        status = self.publish(trajectory_message(points, stamp), timeout)
        if status.level != DiagnosticStatus.OK:
            raise CommandError(f'/{self.controller}: {status.message}')
        return status.message
