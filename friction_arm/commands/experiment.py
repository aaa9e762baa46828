"""
``friction-arm experiment CONFIG.yaml --bag DIR``: one run of the nodes, one bag.

The config format is in :mod:`friction_arm.experiment.config`, the run in
:mod:`friction_arm.experiment.runner`.
"""

from __future__ import annotations

from ..experiment.config import load_config, shipped_config
from ..experiment.runner import run_experiment


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'experiment', help="run the nodes on a config's schedule and record one bag",
        description='Start recorder, controller and plant as separate processes on an '
                    "isolated ROS domain, run the config's schedule (gain changes through the "
                    "controller's parameter service), stop them cleanly, leave one bag. "
                    "Configs: the package's config/ folder.")
    parser.add_argument('config', help='experiment config (YAML), a path or the name of a '
                                       'shipped one, e.g. small_to_large.yaml')
    parser.add_argument('--bag', required=True, metavar='DIR', help='bag folder to create')
    parser.add_argument('--domain-id', type=int, help='ROS domain (default: from the pid)')
    parser.add_argument('--log-dir', metavar='DIR', help="keep the nodes' logs here")
    parser.add_argument('--timeout', type=float, help='wall seconds for the whole run')
    parser.add_argument('--quiet', action='store_true', help='print nothing on success')
    parser.add_argument('--accept-late', action='store_true',
                        help='realtime: exit 0 even when the plant says realtime was not kept '
                             '(samples or commands late, commands timed out)')
    parser.set_defaults(func=run)


def run(args) -> int:
    cfg = load_config(shipped_config(args.config))
    run_experiment(cfg, args.bag, domain_id=args.domain_id, log_dir=args.log_dir,
                   timeout=args.timeout, quiet=args.quiet, accept_late=args.accept_late)
    return 0
