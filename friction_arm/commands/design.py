"""``friction-arm design``: the design chart and gains that avoid limit cycling."""

from .simulate import check_output_path, check_tolerance
from .verify import margin_text
from .. import parallel
from ..cli import add_setpoint_option, CommandError, with_setpoint
from ..files import write_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'design', help='gains without limit cycles: the design chart and a recommendation',
        description="Continue the fold III of the study's pole family in (r, alpha), under "
                    'friction uncertainty too, and recommend the gains of least control effort '
                    '(smallest controller pole radius) that are past the fold by the margin '
                    'and keep the steady-state error bound within the allowed value; the '
                    'recommendation is checked by verify.')
    parser.add_argument('--alpha-min', type=float, required=True, metavar='A',
                        help='smallest observer/controller pole radius ratio')
    parser.add_argument('--alpha-max', type=float, required=True, metavar='B',
                        help='largest ratio')
    parser.add_argument('--max-steady-state-error', type=float, required=True, metavar='E',
                        help='allowed steady-state error bound [rad]')
    parser.add_argument('--uncertainty', type=float, default=0.0, metavar='U',
                        help='relative uncertainty of Fs, Fc, vs and D (e.g. 0.1: +-10 %%)')
    parser.add_argument('--samples', type=int, default=8, metavar='N',
                        help='arms sampled under uncertainty (8)')
    parser.add_argument('--compensation', choices=('nominal', 'lower'), default='nominal',
                        help='friction levels the controller compensates: those of the model '
                             "(nominal), or Fs, Fc, vs at (1 - U) x the model's (lower: no "
                             'sampled arm is over-compensated, at the cost of a wider '
                             'steady-state error bound)')
    parser.add_argument('--margin', type=float, default=1.0, metavar='M',
                        help='distance past the fold, in the pole radius [1/s] (1)')
    parser.add_argument('--model', metavar='FILE',
                        help="model file (the arm; default: the study's arm)")
    add_setpoint_option(parser)
    parser.add_argument('--tol', type=float, default=1e-9, help='integration tolerance (1e-9)')
    parser.add_argument('--json', metavar='FILE', help='write the design as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='draw the design chart')
    parallel.add_options(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from ..analysis.design import CAP, check_settings, design
    from ..model.spec import ModelSpec, read_model_file
    from ..sim.warmup import warm_up_loop

    check_output_path(args.json)
    check_output_path(args.plot, figure=True)
    check_tolerance(args.tol)
    if args.samples < 1:
        raise CommandError(f'--samples must be at least 1, got {args.samples}')
    spec = with_setpoint(read_model_file(args.model)[0] if args.model else ModelSpec(), args)
    check_settings(args.alpha_min, args.alpha_max, args.max_steady_state_error, args.margin,
                   args.uncertainty, args.compensation)
    try:
        sweep = parallel.Sweep(args.scheduler, args.workers, kernels=warm_up_loop)
    except ValueError as err:
        raise CommandError(str(err)) from None
    with sweep:
        chart, result = design(spec, args.alpha_min, args.alpha_max,
                               args.max_steady_state_error, sweep,
                               uncertainty=args.uncertainty, margin=args.margin,
                               samples=args.samples, compensation=args.compensation,
                               tol=args.tol)
    if args.plot:
        from ..plots import plot_design
        plot_design(chart, result['recommended'], args.margin, args.plot)
    if args.json:
        write_json(args.json, result)
    for arm in result['cycling_arms']:
        values = ', '.join(f'{k} {v:.4g}' for k, v in arm['parameters'].items())
        print(f'arm with {values}: limit cycles past {CAP:g} x the nominal fold at alpha '
              f"{', '.join(f'{a:.3g}' for a in arm['alphas'])}")
    if result['no_fold']:
        print(f"no fold boundary: {result['no_fold']} (only the error bound limits r)")
    rec, checked = result['recommended'], result['verified']
    if rec is None and result['rejected'] is not None:
        gains = result['rejected']
        print(f"no recommendation: verify finds a limit cycle at r = {gains['r']:.6g}, alpha = "
              f"{gains['alpha']:.4g} (the nominal arm: {checked['verdict']}); see verified, "
              'verified_samples')
        return 0
    if rec is None:
        print(f'no recommendation: at every alpha in [{args.alpha_min:g}, {args.alpha_max:g}] '
              f'a sampled arm keeps limit cycles past {CAP:g} x the nominal fold radius')
        return 0
    print(f"recommended at the set point {result['setpoint']:.6g} rad: r = {rec['r']:.6g}, "
          f"alpha = {rec['alpha']:.4g}: N = "
          f"[{rec['N'][0]:.6g}, {rec['N'][1]:.6g}], L = [{rec['L'][0]:.6g}, "
          f"{rec['L'][1]:.6g}]; steady-state error bound {rec['steady_state_error_bound']:.3g} "
          f'rad')
    if args.compensation == 'lower':
        model = rec['controller_model']
        print("with the compensation (the controller's model) at "
              + ', '.join(f'{k} {model[k]:.4g}' for k in ('Fs', 'Fc', 'vs')))
    print(f"verified: {checked['verdict']} ({checked['starts_tried']} starts, continuation; "
          f"margin past the last fold: {margin_text(checked['margin'])})")
    if result['verified_samples']:
        free = sum(c['verdict'] == 'cycle-free' for c in result['verified_samples'])
        print(f"sampled arms at these gains: {free} of {len(result['verified_samples'])} "
              f"cycle-free by verify; robust: {'yes' if result['robust'] else 'NO'}")
    return 0
