"""``friction-arm equilibria``: the equilibrium set of the loop and the steady-state bound."""

from __future__ import annotations

from .simulate import check_distinct, check_output_path
from ..cli import add_model_options, spec_from_args
from ..files import write_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'equilibria', help='the equilibrium set and the steady-state error bound',
        description='Rest states of the loop at its set point y_d (x2 = 0, arm stuck): a line '
                    'through x1 = xhat1 = y_d parametrised by the estimated velocity xhat2, cut '
                    'to the segments where the torque on the arm (the command and the effects '
                    'of the flow) lies in its stick band; the segment at the set point bounds '
                    'the steady-state error |x1 - y_d|.')
    add_model_options(parser)
    parser.add_argument('--json', metavar='FILE', help='write the segments and the bound as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='plot the stick condition and segments')
    parser.set_defaults(func=run)


def describe(eqset) -> str:
    """Describe the segments as a small table (x1 about the set point y_d), and the bound."""
    line, y_d = eqset.line, eqset.setpoint
    lines = [f'set point y_d = {y_d:.6g} rad; rest line: x1 = y_d {line.x1_slope:+.6g} xhat2, '
             f'xhat1 = y_d {line.xhat1_slope:+.6g} xhat2 '
             f'(searched |xhat2| <= {eqset.search_limit:.4g} rad/s)',
             f"{'segment':<9} {'xhat2 [rad/s]':<28} {'x1 - y_d [rad]':<28} stability"]
    for seg in eqset.segments:
        lines.append(f"{'set point' if seg.around_origin else 'outer':<9} "
                     f'[{seg.xhat2_lo:+.5g}, {seg.xhat2_hi:+.5g}]'.ljust(37)
                     + f' [{seg.x1_lo - y_d:+.5g}, {seg.x1_hi - y_d:+.5g}]'.ljust(29)
                     + f" {seg.stability} (ends: {', '.join(seg.ends)})")
    if not eqset.rests_at_setpoint:
        lines.append('the arm cannot rest at y_d (a load there exceeds its static friction): '
                     'the nearest stable segment holds it off')
    lines.append(f'steady-state bound: |x1 - y_d| <= {eqset.bound:.4g} rad')
    return '\n'.join(lines)


def run(args) -> int:
    from ..analysis.equilibria import equilibrium_set

    spec = spec_from_args(args)
    gains = spec.gains
    json_path = check_output_path(args.json)
    plot_path = check_output_path(args.plot, figure=True)
    check_distinct(json_path, plot_path)

    eqset = equilibrium_set(spec)
    print(describe(eqset))
    if plot_path is not None:
        from ..plots import plot_equilibria
        plot_equilibria(eqset, spec, plot_path,
                        title=f'equilibrium set at y_d = {spec.setpoint:.6g} rad, '
                              f'N = {list(gains.N)}, L = {list(gains.L)}')
        print(f'wrote {plot_path}')
    if json_path is not None:
        write_json(json_path, {'gains': {'N': list(gains.N), 'L': list(gains.L)},
                               'controller_poles': list(spec.controller_poles),
                               'observer_poles': list(spec.observer_poles),
                               'setpoint': spec.setpoint,
                               'rests_at_setpoint': eqset.rests_at_setpoint,
                               'effects': spec.effects.active(),
                               **eqset.as_dict()})
        print(f'wrote {json_path}')
    return 0
