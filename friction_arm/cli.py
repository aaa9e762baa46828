"""
The ``friction-arm`` command: one verb per module in :mod:`friction_arm.commands`.

Every verb module defines ``register(subparsers)`` (adding its parser and
setting ``func``). Only the module of the verb being run is imported, so that
``simulate`` never loads rclpy; the others appear in ``--help`` by their
summary. Any :class:`CommandError`, model or simulation error ends the
command with one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .model import gains as gainlib
from .model.params import ArmParams, Gains, ModelError

VERBS = {  # verb: (module in friction_arm.commands, summary)
    'simulate': ('simulate', 'simulate the loop exactly, switch by switch'),
    'equilibria': ('equilibria', 'the equilibrium set and the steady-state error bound'),
    'cycle': ('cycle', 'find a limit cycle by shooting and judge its stability'),
    'reproduce': ('reproduce', 'recompute a reference result of the study'),
    'bifurcation': ('bifurcation', 'the bifurcation diagram of the limit cycles over a parameter'),
    'verify': ('verify', 'whether the loop with given gains can limit-cycle'),
    'design': ('design', 'gains without limit cycles: the design chart and a recommendation'),
    'experiment': ('experiment', 'run the ROS 2 nodes on a schedule and record one bag'),
    'analyze-bag': ('analyze_bag',
                    'measured limit cycles of a bag next to the shooting prediction'),
    'explain-gap': ('explain_gap',
                    'find where model and data disagree and name the missing effect'),
    'param': ('param', "get, set or list a running node's parameters"),
    'goto': ('goto', 'move the running controller to an angle'),
    'trajectory': ('trajectory', 'send a trajectory file to the running controller'),
    'demo': ('demo', "the study's main results, printed and plotted"),
}
EXIT_USAGE = 2


class CommandError(RuntimeError):
    """A user-facing failure; its message is printed as one line."""


def add_gain_options(parser: argparse.ArgumentParser) -> None:
    """Add --gains N1 N2 L1 L2, or --controller-poles RE IM --observer-poles RE IM."""
    group = parser.add_argument_group('gains (one form)')
    group.add_argument('--gains', nargs=4, type=float, metavar=('N1', 'N2', 'L1', 'L2'),
                       help='controller gain N and observer gain L')
    group.add_argument('--controller-poles', nargs=2, type=float, metavar=('RE', 'IM'),
                       help='controller pole pair RE +- IM i')
    group.add_argument('--observer-poles', nargs=2, type=float, metavar=('RE', 'IM'),
                       help='observer pole pair RE +- IM i')


def gains_from_args(args, params: ArmParams, default: Gains | None = None) -> Gains:
    """
    Return the gains selected by add_gain_options, checked for a stable linear loop.

    Poles are placed with ``params``, the controller's model. When no gains are
    given, return ``default`` (an error if it is None).
    """
    poles = (args.controller_poles, args.observer_poles)
    if args.gains is not None:
        if any(p is not None for p in poles):
            raise CommandError(
                'give either --gains or --controller-poles/--observer-poles, not both')
        gains = Gains.from_array(args.gains)
    elif all(p is not None for p in poles):
        gains = gainlib.gains_from_poles(*poles, params)
    elif default is not None and not any(p is not None for p in poles):
        gains = default
    else:
        raise CommandError('gains missing: give --gains N1 N2 L1 L2 or both '
                           '--controller-poles RE IM and --observer-poles RE IM')
    gainlib.check_stable(gains, params)
    return gains


def add_setpoint_option(parser: argparse.ArgumentParser) -> None:
    """Add --setpoint Y: the angle the controller holds the arm at."""
    parser.add_argument('--setpoint', type=float, metavar='Y',
                        help="hold the arm at Y [rad] (default: the model file's setpoint:, "
                             'else 0); peaks and errors are measured about it')


def with_setpoint(spec, args):
    """Return ``spec`` held at --setpoint when it was given (ModelError if it is not finite)."""
    return spec if args.setpoint is None else spec.replace(setpoint=args.setpoint)


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """Add --model FILE (the arm and its effects), the gain options and --setpoint."""
    parser.add_argument('--model', metavar='FILE',
                        help='model file (YAML with model: and effects:, optionally gains:); '
                             "default: the study's arm without effects")
    add_gain_options(parser)
    add_setpoint_option(parser)


def spec_from_args(args):
    """
    Return the ModelSpec selected by add_model_options.

    It is the model file's (or the study's arm) with the gains given, or with the
    file's own gains when none are given, held at --setpoint when given.
    """
    from .model.spec import ModelSpec, read_model_file

    spec, doc = read_model_file(args.model) if args.model else (ModelSpec(), {})
    default = spec.gains if doc.get('gains') is not None else None
    return with_setpoint(spec.with_gains(gains_from_args(args, spec.controller_model, default)),
                         args)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line too (subparsers inherit the class)."""

    def error(self, message):
        self.exit(EXIT_USAGE, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """Build the parser, with the full sub-parser of ``verb`` and summaries of the rest."""
    parser = _Parser(
        prog='friction-arm',
        description='Observer-based control of a rotating arm with friction.')
    sub = parser.add_subparsers(dest='verb', metavar='VERB', required=True)
    for name, (module, summary) in VERBS.items():
        if name == verb:
            importlib.import_module(f'{__package__}.commands.{module}').register(sub)
        else:
            sub.add_parser(name, help=summary)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = next((word for word in argv if word in VERBS), None)
    args = build_parser(verb).parse_args(argv)
    try:
        return args.func(args) or 0
    except (ModelError, RuntimeError) as err:   # CommandError, SimulationError, ShootingError
        print(f'friction-arm {args.verb}: error: {err}', file=sys.stderr)
        return EXIT_USAGE


if __name__ == '__main__':
    sys.exit(main())
