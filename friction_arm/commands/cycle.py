"""``friction-arm cycle``: one limit cycle by shooting, with its Floquet multipliers."""

from ..cli import add_model_options, CommandError, spec_from_args
from ..files import write_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'cycle', help='find a limit cycle by shooting and judge its stability',
        description='Solve phi_T(xi) = xi by Newton shooting with the saltation-aware monodromy '
                    'matrix; report period, peak of x1 about the set point (x1 - y_d), Floquet '
                    'multipliers and stability.')
    add_model_options(parser)
    parser.add_argument('--guess', nargs=5, type=float, metavar=('X1', 'X2', 'XH1', 'XH2', 'T'),
                        help='a state of the loop near the cycle (absolute angles, not about '
                             'the set point) and its period (default: from simulations started '
                             'about the set point)')
    parser.add_argument('--tol', type=float, default=1e-9, help='integration tolerance (1e-9)')
    parser.add_argument('--json', metavar='FILE', help='write the cycle as JSON')
    parser.add_argument('--plot', metavar='FILE.png',
                        help='phase plane of the cycle and the multipliers against the unit '
                             'circle')
    parser.set_defaults(func=run)


def run(args) -> int:
    from ..analysis.shooting import find_cycle, ShootingError

    spec = spec_from_args(args)
    guess = None if args.guess is None else (args.guess[:4], args.guess[4])
    try:
        cycle = find_cycle(spec, guess, tol=args.tol)
    except ShootingError as err:
        raise CommandError(f'no limit cycle found: {err}') from None
    result = cycle.as_dict()
    result['gains'] = {'N': list(spec.gains.N), 'L': list(spec.gains.L)}
    result['controller_poles'] = list(spec.controller_poles)
    result['observer_poles'] = list(spec.observer_poles)
    result['model'] = spec.as_mapping()
    if args.plot:
        from ..plots import plot_cycle
        plot_cycle(spec, cycle, args.plot)
    if args.json:
        write_json(args.json, result)
    mus = ', '.join(f'{abs(m):.4g}' for m in cycle.floquet_multipliers[1:])
    about = f' about the set point {spec.setpoint:g} rad' if spec.setpoint else ''
    print(f'limit cycle: peak x1 {cycle.amplitude:.6g} rad{about}, period {cycle.period:.6g} s, '
          f"{'stable' if cycle.stable else 'UNSTABLE'}, "
          f"{'symmetric' if cycle.symmetric else 'asymmetric'}, "
          f'{cycle.stick_phases} stick phase(s) per period')
    print(f'non-trivial Floquet multipliers |mu|: {mus} '
          f'(trivial: {abs(cycle.floquet_multipliers[0]):.6f}); '
          f'Newton: {cycle.newton_iterations} iteration(s), residual {cycle.residual:.1e}')
    return 0
