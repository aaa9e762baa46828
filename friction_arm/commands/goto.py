"""
``friction-arm goto Y [--duration S]``: move the running controller's reference to Y.

One ``trajectory_msgs/JointTrajectory`` point for joint ``arm`` at Y [rad],
stamped 0 ("start now"): with S = 0 (the default) time_from_start 0, a step
to Y at the next sample the controller computes; with S > 0 time_from_start
S, a straight line from the reference in force then to Y, reached S s later
and held. It waits for the controller's verdict and prints it; exit 2 when
the controller refused (a Y outside its ``position_limits``, say) or did not
answer. The options are those of ``friction-arm trajectory``
(:mod:`friction_arm.commands.trajectory`).
"""

from __future__ import annotations

from .trajectory import add_sender_options, send_points
from ..cli import CommandError
from ..model.reference import Point


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'goto', help='move the running controller to an angle',
        description='Send the running controller one JointTrajectory point: Y [rad], reached '
                    'at once (a step at the next sample) or along a straight line over '
                    "--duration S seconds; print the controller's verdict.")
    parser.add_argument('position', type=float, metavar='Y', help='the angle to go to [rad]')
    parser.add_argument('--duration', type=float, default=0.0, metavar='S',
                        help='s to get there along a straight line (0: a step)')
    add_sender_options(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    if not args.duration >= 0:
        raise CommandError(f'--duration must be >= 0 s, got {args.duration}')
    return send_points(args, (Point(args.duration, args.position),))
