"""``friction-arm verify``: whether the loop with given gains can limit-cycle."""

import sys

from .simulate import check_output_path, check_tolerance
from ..cli import add_model_options, spec_from_args
from ..files import write_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'verify', help='whether the loop with these gains can limit-cycle',
        description='Look for limit cycles of the loop with the given gains by simulation from '
                    'many starts, shooting from every settled oscillation, and continuation in '
                    'the pole radius from the cycles of nearby gains; report the cycles found '
                    '(cycle-free only when none of the three finds one), the steady-state error '
                    'bound and the margin past the last fold, all at the set point held '
                    '(--setpoint; starts, peaks and the bound about it).')
    add_model_options(parser)
    parser.add_argument('--tol', type=float, default=1e-9, help='integration tolerance (1e-9)')
    parser.add_argument('--json', metavar='FILE', help='write the verification as JSON')
    parser.add_argument('--no-progress', action='store_true', help='no progress messages')
    parser.set_defaults(func=run)


def margin_text(margin: float | None) -> str:
    """Return a verification's margin as text."""
    return 'none found' if margin is None else f'{margin:+.4g} in the pole radius'


def report(result: dict) -> str:
    """Return the text summary of a verification's JSON ``result``."""
    lines = [f"{result['verdict']}: {len(result['limit_cycles'])} limit cycle(s) at pole radius "
             f"r = {result['radius']:.6g} (alpha {result['alpha']:.4g}), set point "
             f"{result['setpoint']:.6g} rad; "
             f"{result['starts_tried']} simulation starts, continuation in r over "
             f"[{result['continuation']['range'][0]:.4g}, "
             f"{result['continuation']['range'][1]:.4g}]"]
    for c in result['limit_cycles']:
        start = 'continued' if c['start'] is None else f"from {c['start']} about the set point"
        lines.append(f"  peak {c['peak']:.6g} rad about the set point, period "
                     f"{c['period']:.6g} s, {'stable' if c['stable'] else 'unstable'}, {start} "
                     f"({c['found_by']})")
    lines.append(f"margin past the last fold: {margin_text(result['margin'])}")
    lines.append(f"steady-state error bound: {result['steady_state_error_bound']:.4g} rad "
                 '(|x1 - y_d| at rest)')
    return '\n'.join(lines)


def run(args) -> int:
    from ..analysis.verify import verify

    spec = spec_from_args(args)
    check_output_path(args.json)
    check_tolerance(args.tol)
    say = None if args.no_progress else (lambda text: print(text + ' ...', file=sys.stderr))
    result = verify(spec, args.tol, say).as_dict()
    result['model'] = spec.as_mapping()
    if args.json:
        write_json(args.json, result)
    print(report(result))
    return 0
