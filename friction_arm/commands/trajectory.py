"""
``friction-arm trajectory FILE``: send a trajectory file to the running controller.

The rows of FILE (YAML or CSV, ``[t, position]`` or ``[t, position,
velocity]``: :func:`friction_arm.model.reference.load_rows`) go out as one
``trajectory_msgs/JointTrajectory`` on ``/arm/joint_trajectory`` for joint
``arm``, stamped 0: t counts from the next sample the controller computes,
and the first point is reached from the reference in force then. The
command waits for the controller's verdict (the status "friction_arm:
reference" on ``/diagnostics``), prints it, and exits 0 when the trajectory
was accepted, 2 when it was refused or no controller answered (one line).

A file with a step (a time given twice) is not one JointTrajectory: each
part from a repeated time on is a trajectory of its own, which must start
exactly then. A command cannot send it on the samples' clock of a running
loop (simulated time in lockstep), so it refuses such a file, saying where
the step is: send the parts one by one when each is due, or give the rows
as ``trajectory:`` in an experiment config, whose run sends each part at
its time (:mod:`friction_arm.experiment.runner`).

:func:`friction_arm.model.reference.trajectory_parts` splits rows into those
parts; :class:`friction_arm.experiment.sender.TrajectorySender` sends
trajectories and waits for the verdicts (``goto``, the experiment runner and
this command use it).
"""

from __future__ import annotations

import math

from ..cli import CommandError
from ..experiment.sender import TrajectorySender
from ..model.reference import check_points, load_rows, trajectory_parts


def add_sender_options(parser) -> None:
    """Add --node, --domain-id and --timeout (the options of a command that sends)."""
    parser.add_argument('--node', default='controller',
                        help='the controller node (default: controller)')
    parser.add_argument('--domain-id', type=int, help='ROS domain (default: ROS_DOMAIN_ID)')
    parser.add_argument('--timeout', type=float, default=10.0,
                        help='s to wait for the controller and for its answer (10)')


def send_points(args, points) -> int:
    """Send ``points`` to the controller of ``args`` (add_sender_options), print the verdict."""
    from .param import Session

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CommandError(f'--timeout must be positive, got {args.timeout}')
    check_points(points)
    session = Session(args.node, args.domain_id, args.timeout)
    try:
        sender = TrajectorySender(session.node, session.executor, args.node)
        sender.connect(args.timeout)
        print(sender.send(points, 0.0, args.timeout))
    finally:
        session.close()
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'trajectory', help='send a trajectory file to the running controller',
        description='Send the rows of FILE ([t, position] or [t, position, velocity], YAML or '
                    'CSV, t from now) to the running controller as one JointTrajectory and '
                    'print its verdict. A file with a step (a time given twice) is refused: '
                    'send its parts when each is due, or put it in an experiment config.')
    parser.add_argument('file', metavar='FILE', help='trajectory file (YAML or CSV)')
    add_sender_options(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    parts = trajectory_parts(load_rows(args.file))
    if len(parts) > 1:
        steps = ', '.join(f'{at:g} s' for at, _ in parts[1:])
        raise CommandError(f'{args.file} has a step at {steps} (a time given twice), which '
                           f'is a trajectory of its own from that time: send the rows before '
                           f'and from each step as separate files when each is due, or give '
                           f'the rows as trajectory: in an experiment config')
    return send_points(args, parts[0][1])
