"""
``friction-arm bifurcation``: every branch of limit cycles over a parameter range.

The loop is the study's r family (controller poles r exp(+-2 pi i/3), observer
poles alpha times them) unless gains are given; ``--parameter`` names what
varies (r by default; also alpha, n1 ... l2, J, D, Fc, Fs, vs, ``setpoint``
or any other name of :mod:`friction_arm.model.spec`), the others held, the
set point at ``--setpoint`` (0). The range is ``--r-min`` .. ``--r-max``
whatever the parameter (the JSON calls its value "r" too; 2.5 .. 19, and
-pi .. pi for the set point). Peaks are those of x1 about the set point,
x1 - y_d. See :mod:`friction_arm.analysis.bifurcation` for how branches are
found, traced, switched, named and labelled, and when curves have mirror
images (a family odd-symmetric about its set point; never with the set
point varied and an effect that depends on the angle).

Period doublings are followed while the period stays within ``--max-period``
periods of the cycle they began from (4); the attractor census (``--census
N``, 40 values and the middle of every interval between bifurcations; 0
skips it) runs on the Dask layer (``--scheduler``, ``--workers``) and is
summarised after the tables: how many attractors, how many a branch or the
stable equilibrium set explains, and every one that none does.

``--continue SECOND LO HI`` then continues every fold, symmetry-breaking and
period-doubling point of the diagram (``--kinds`` picks some) in the plane of
the parameter and SECOND, over SECOND in [LO, HI]
(:func:`friction_arm.analysis.two_parameter.continue_bifurcation`); the JSON
gains "curves", one per bifurcation point, and the plot a second panel.
"""

from __future__ import annotations

import math
import sys

from .simulate import check_distinct, check_output_path
from .. import parallel
from ..cli import add_model_options, CommandError, spec_from_args, with_setpoint
from ..files import write_json

RANGES = {'setpoint': (-math.pi, math.pi)}   # a parameter's default range [rad] ...
DEFAULT_RANGE = (2.5, 19.0)                  # ... and any other's (r [1/s])


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'bifurcation', help='the bifurcation diagram of the limit cycles over a parameter',
        description='Seed cycles by simulation, trace every branch by pseudo-arclength '
                    'continuation with shooting, locate and classify folds, symmetry-breaking, '
                    'period-doubling and discontinuous bifurcations, and the equilibrium sets.')
    add_model_options(parser)
    parser.add_argument('--parameter', default='r',
                        help='the parameter that varies (r; setpoint: the held angle y_d, '
                             '--setpoint then not given)')
    parser.add_argument('--alpha', type=float, default=1.2,
                        help='observer poles over controller poles in the r family (1.2)')
    parser.add_argument('--r', type=float, default=None,
                        help="the r family's radius when another parameter varies (default "
                             "6.9; for r itself the range's middle)")
    parser.add_argument('--r-min', type=float, default=None,
                        help='start of the range (2.5; -pi for setpoint)')
    parser.add_argument('--r-max', type=float, default=None,
                        help='end of the range (19; pi for setpoint)')
    parser.add_argument('--continue', dest='second', nargs=3, metavar=('SECOND', 'LO', 'HI'),
                        help='continue the bifurcations found in the plane (parameter, '
                             'SECOND) over SECOND in [LO, HI]')
    parser.add_argument('--kinds', nargs='+', metavar='KIND',
                        choices=('fold', 'symmetry-breaking', 'period-doubling'),
                        help='with --continue: only these kinds (default: all three)')
    parser.add_argument('--max-period', type=int, default=4, metavar='M',
                        help='follow period doublings while the period stays within M periods '
                             'of the cycle they began from (4; 1: none)')
    parser.add_argument('--census', type=int, default=40, metavar='N',
                        help='attractor census at N values over the range and the middle of '
                             'every interval between bifurcations (40; 0: none)')
    parser.add_argument('--tol', type=float, default=1e-9, help='integration tolerance (1e-9)')
    parser.add_argument('--json', metavar='FILE', help='write the diagram as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='draw the diagram')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    parallel.add_options(parser)
    parser.set_defaults(func=run)


def base_model(args):
    """
    Return the loop the parameter varies on.

    It is the model file's (or the study's) arm with the given gains, or else the
    r family at --r and --alpha, held at --setpoint when given.
    """
    from ..model.gains import radius_gains
    from ..model.spec import ModelSpec, read_model_file

    if args.setpoint is not None and args.parameter == 'setpoint':
        raise CommandError('--setpoint holds the set point; with --parameter setpoint give its '
                           'range by --r-min and --r-max')
    if any(g is not None for g in (args.gains, args.controller_poles, args.observer_poles)):
        return spec_from_args(args)
    if not (math.isfinite(args.alpha) and args.alpha > 0):
        raise CommandError(f'--alpha must be positive, got {args.alpha:g}')
    spec = read_model_file(args.model)[0] if args.model else ModelSpec()
    lo, hi = parameter_range(args)
    r = args.r if args.r is not None else (
        math.sqrt(lo * hi) if args.parameter == 'r' else 6.9)
    return with_setpoint(spec.with_gains(radius_gains(r, args.alpha, spec.controller_model)),
                         args)


def parameter_range(args) -> tuple[float, float]:
    """
    Return (--r-min, --r-max), each defaulting to the parameter's (RANGES, else DEFAULT_RANGE).

    CommandError unless both are finite and --r-min < --r-max.
    """
    default = RANGES.get(args.parameter, DEFAULT_RANGE)
    lo, hi = (default[k] if given is None else given
              for k, given in enumerate((args.r_min, args.r_max)))
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise CommandError(f'need --r-min < --r-max, both finite, got {lo:g} and {hi:g}')
    return lo, hi


def describe(result) -> str:
    """Describe the branches, the bifurcations and the census as small tables."""
    name = result.parameter
    held = ('the set point y_d varies' if result.setpoint is None
            else f'held at the set point y_d = {result.setpoint:.6g} rad')
    mirrored = ('odd-symmetric about its set point: mirror images primed' if result.symmetric
                else 'not odd-symmetric about its set point: no mirror images')
    lines = [f'peaks of x1 - y_d, {held}; the family is {mirrored}',
             f"{'branch':<7} {'study':<5} {name + ' range':>17} {'peak [rad]':>19}  "
             'what it is; how it ends']
    for b in result.branches:
        peaks = [p.peak for p in b.points]
        lines.append(f"{b.label:<7} {b.study_label or '':<5} {b.start:>8.4f}-{b.stop:<8.4f} "
                     f'{min(peaks):>9.4g}-{max(peaks):<9.4g}  {b.name}; {b.ends}')
    lines.append('')
    lines.append(f"{'bifurcation':<18} {'study':<5} {name:>9} {'peak [rad]':>11}  branches")
    for f in result.bifurcations:
        lines.append(f"{f.kind:<18} {f.study_label or '':<5} {f.value:>9.4f} {f.peak:>11.5g}  "
                     f"{', '.join(f.branches)}")
    if result.census:
        lines += ['', describe_census(result)]
    return '\n'.join(lines)


def describe_census(result) -> str:
    """Say what the census found, on which values and starts, and what explains it."""
    from ..analysis.bifurcation import EQUILIBRIA, OUTER_EQUILIBRIA
    from ..analysis.census import CENSUS_TIME, KINDS

    attractors = [(c.value, a) for c in result.census for a in c.attractors]
    kinds = {kind: [(v, a) for v, a in attractors if a.kind == kind] for kind in KINDS}
    on_branch = sum(a.branch is not None for _, a in kinds['periodic'])
    at_rest = sum(a.branch == EQUILIBRIA for _, a in kinds['rest'])
    outer = sum(a.branch == OUTER_EQUILIBRIA for _, a in kinds['rest'])
    lines = [f'census: {len(result.census)} values of {result.parameter} over '
             f'[{result.lo:g}, {result.hi:g}] (evenly spread and the middle of every interval '
             f'between two bifurcations), {result.census_starts} starts each plus one near '
             'every traced cycle there, each simulated until it settled',
             f"  {len(attractors)} attractors: {on_branch} of {len(kinds['periodic'])} cycles "
             f"on a stable branch, {at_rest} of {len(kinds['rest'])} rests in the stable "
             f'equilibrium set{f" and {outer} in an outer segment of it" if outer else ""}, '
             f"{len(kinds['quasi-periodic'])} quasi-periodic, "
             f"{len(kinds['chaotic'])} chaotic, {len(kinds['unsettled'])} not settled after "
             f'{CENSUS_TIME:g} s']
    for value, a in kinds['periodic'] + kinds['rest']:
        if a.branch is None:
            period = f', period {a.period:.4g} s' if a.period else ''
            lines.append(f'  unexplained {a.kind} at {result.parameter} = {value:.4g}: peak '
                         f'{a.peak:.4g} rad{period} ({_starts(a.starts)})')
    for value, a in kinds['quasi-periodic'] + kinds['chaotic'] + kinds['unsettled']:
        lines.append(f'  {a.kind} at {result.parameter} = {value:.4g}: peaks '
                     f'{a.peak_range[0]:.4g}-{a.peak_range[1]:.4g} rad, largest Lyapunov '
                     f'exponent {a.lyapunov:.2g} 1/s, {len(a.section)} Poincare section points '
                     f'in the JSON ({_starts(a.starts)})')
    return '\n'.join(lines)


def _starts(n: int) -> str:
    return f"{n} start{'' if n == 1 else 's'}"


def plane(args) -> tuple[str, float, float] | None:
    """Return --continue as (second parameter, lo, hi), checked; None without it."""
    if args.second is None:
        return None
    name, lo, hi = args.second
    try:
        lo, hi = float(lo), float(hi)
    except ValueError:
        raise CommandError(f'--continue needs SECOND LO HI with numbers, got {lo} {hi}') \
            from None
    if name == args.parameter:
        raise CommandError(f'--continue needs a second parameter other than {name}')
    return name, lo, hi


def bifurcation_points(result, kinds) -> list:
    """Return the located changes of ``kinds`` on the diagram's curves, one per value."""
    points = {}
    for curve in result.curves:
        for change in curve.changes:
            if change.kind in kinds:
                points.setdefault((change.kind, round(change.at.value, 6)), change)
    return [points[key] for key in sorted(points, key=lambda key: key[1])]


def continue_points(spec, result, second: str, lo: float, hi: float, kinds, tol: float):
    """Return one JSON-ready curve per bifurcation point, or its reason when it cannot go."""
    from ..analysis.shooting import ShootingError
    from ..analysis.two_parameter import continue_bifurcation
    from ..sim.hybrid import SimulationError

    curves = []
    for change in bifurcation_points(result, kinds):
        start = {'kind': change.kind, result.parameter: change.at.value}
        try:
            curve = continue_bifurcation(spec, change.kind, result.parameter, second, change,
                                         lo, hi, tol=tol)
        except (ShootingError, SimulationError) as err:
            curves.append({**start, 'error': str(err)})
            continue
        curves.append({**start, **curve.as_dict()})
    return curves


def describe_curves(curves, first: str, second: str) -> str:
    """Describe the continued curves as one line each."""
    lines = []
    for c in curves:
        head = f"{c['kind']} at {first} = {c[first]:.6g}"
        if 'error' in c:
            lines.append(f"{head}: not continued ({c['error']})")
            continue
        seconds = [p[second] for p in c['points']]
        lines.append(f'{head}: {len(seconds)} points over {second} in [{min(seconds):.6g}, '
                     f"{max(seconds):.6g}], {first} from {c['points'][0][first]:.6g} to "
                     f"{c['points'][-1][first]:.6g}")
    return '\n'.join(lines)


def run(args) -> int:
    from tqdm import tqdm

    from ..analysis.bifurcation import diagram

    lo, hi = parameter_range(args)
    json_path = check_output_path(args.json)
    plot_path = check_output_path(args.plot, figure=True)
    check_distinct(json_path, plot_path)
    spec = base_model(args)
    spec.value(args.parameter)                  # an unknown name fails before any work
    second = plane(args)
    if second is not None:
        from ..analysis.two_parameter import check_plane

        check_plane(spec, 'fold', args.parameter, *second)    # names and range, at once
    if args.max_period < 1 or args.census < 0:
        raise CommandError(f'need --max-period >= 1 and --census >= 0, got {args.max_period} '
                           f'and {args.census}')
    sweep = None
    if args.census:
        try:
            sweep = parallel.Sweep(args.scheduler, args.workers)
        except ValueError as err:
            raise CommandError(str(err)) from None
    try:
        with tqdm(desc='continuation', unit=' points', file=sys.stderr,
                  disable=True if args.no_progress else None) as bar:
            result = diagram(spec, args.parameter, lo, hi, tol=args.tol,
                             progress=lambda point: bar.update(1),
                             max_multiple=args.max_period, census=args.census, sweep=sweep)
    finally:
        if sweep is not None:
            sweep.close()
    print(describe(result))
    doc = result.as_dict()
    if second is not None:
        from ..analysis.two_parameter import KINDS

        doc['curves'] = continue_points(spec, result, *second, args.kinds or KINDS, args.tol)
        print(describe_curves(doc['curves'], args.parameter, second[0]))
    if plot_path is not None:
        from ..plots import plot_bifurcation
        print(f"wrote {plot_bifurcation(result, plot_path, curves=doc.get('curves'))}")
    if json_path is not None:
        write_json(json_path, doc)
        print(f'wrote {json_path}')
    return 0
