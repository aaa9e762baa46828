"""
``friction-arm demo``: the project's main results, printed and plotted in one go.

The demo is a list of sections (``SECTIONS``). A section is a function
``section(ctx) -> Section``: it computes, saves its own figures under
``ctx.out`` and returns its table rows, the figure paths and, optionally,
response panels for the combined README figure (``demo.png``). The verb
prints every section's table, draws the combined figure and writes all rows
to ``demo.json``. To extend the demo, write a section function and add it
to ``SECTIONS``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import time

import numpy as np

from .simulate import check_time_and_tol
from ..cli import CommandError
from ..files import write_json
from ..model.params import LARGE_GAINS, ROW1_GAINS
from ..model.spec import ModelSpec

XI0 = (3.1, 0.0, 3.0, 0.0)
T_END = 40.0


@dataclass(frozen=True)
class Context:
    out: Path
    tol: float
    sweep: object                         # the parallel map (friction_arm.parallel.Sweep)
    model: ModelSpec = ModelSpec()        # the study's arm; each section sets its gains


@dataclass
class Section:
    """What a section hands back. rows: dicts with quantity, value, reference (None: none)."""

    title: str
    rows: list[dict]
    figures: list[Path] = field(default_factory=list)
    panels: list[dict] = field(default_factory=list)


def _row(quantity: str, value, reference, unit: str = '') -> dict:
    return {'quantity': quantity, 'unit': unit, 'value': value, 'reference': reference}


def limit_cycle_section(ctx: Context) -> Section:
    """Compute (a), the limit cycle of the row 1 gains from x(0) = [3.1, 0], xhat(0) = [3, 0]."""
    from ..analysis.reference import TABLE3
    from ..analysis.response import limit_cycle
    from ..plots import plot_response
    from ..sim.hybrid import simulate

    title = '(a) row 1 gains N=[-0.26,-0.06], L=[2.3077,1.4793]'
    spec = ctx.model.with_gains(ROW1_GAINS)
    traj = simulate(spec, XI0, T_END, ctx.tol)
    cycle = limit_cycle(traj)
    figure = plot_response(traj, ctx.out / 'a-limit-cycle.png', title=title, spec=spec,
                           cycle=cycle)
    rows = [_row('peak x1', cycle and cycle['amplitude'], TABLE3[0]['amplitude'], 'rad'),
            _row('period', cycle and cycle['period'], TABLE3[0]['period'], 's')]
    return Section(title, rows, [figure], [{'traj': traj, 'title': title, 'cycle': cycle}])


def large_gains_section(ctx: Context) -> Section:
    """(b) N=[-3.016,-0.449], L=[21.2677,101.8901]: no cycle, steady error within the bound."""
    from ..analysis.equilibria import equilibrium_set
    from ..analysis.response import limit_cycle, steady_state_error
    from ..plots import plot_equilibria, plot_response
    from ..sim.hybrid import simulate

    title = '(b) large gains N=[-3.016,-0.449], L=[21.2677,101.8901]'
    spec = ctx.model.with_gains(LARGE_GAINS)
    traj = simulate(spec, XI0, T_END, ctx.tol)
    cycle = limit_cycle(traj)
    error = steady_state_error(traj)
    eqset = equilibrium_set(spec)
    figures = [plot_response(traj, ctx.out / 'b-large-gains.png', title=title, spec=spec,
                             cycle=cycle),
               plot_equilibria(eqset, spec, ctx.out / 'b-equilibria.png',
                               title='equilibrium set for the large gains')]
    rows = [_row('limit cycle', 'none' if cycle is None else 'found', 'none'),
            _row('steady-state error', error, 1.57e-6, 'rad'),
            _row('bound (origin segment)', eqset.bound, 2.6e-6, 'rad'),
            _row('error within bound', 'yes' if error is not None and error <= eqset.bound
                 else 'no', 'yes')]
    panel = {'traj': traj, 'title': title, 'cycle': cycle, 'bound': eqset.bound,
             'steady_state_error': error}
    return Section(title, rows, figures, [panel])


def table3_section(ctx: Context) -> Section:
    """(c) The study's Table 3 by shooting, with Floquet multipliers."""
    from ..analysis.reference import reproduce_table3, TABLE3
    from ..analysis.shooting import find_cycle
    from ..model.gains import gains_from_poles
    from ..plots import plot_cycle

    title = '(c) Table 3 by shooting (monodromy with saltation matrices)'
    rows = []
    for k, row in enumerate(reproduce_table3(ctx.model, tol=ctx.tol), start=1):
        poles = (f"{row['controller_poles'][0]:g}+-{row['controller_poles'][1]:g}i / "
                 f"{row['observer_poles'][0]:g}+-{row['observer_poles'][1]:g}i")
        mu = max(abs(complex(*m)) for m in row['floquet_multipliers'][1:])
        rows += [_row(f'{k}: peak x1 ({poles})', row['amplitude'],
                      row['reference']['amplitude'], 'rad'),
                 _row(f'{k}: period', row['period'], row['reference']['period'], 's'),
                 _row(f'{k}: stable (max |mu| {mu:.3f})', 'yes' if row['stable'] else 'no', 'yes')]
    first = ctx.model.with_gains(gains_from_poles(
        TABLE3[0]['controller_poles'], TABLE3[0]['observer_poles'], ctx.model.controller_model))
    figure = plot_cycle(first, find_cycle(first, tol=ctx.tol), ctx.out / 'c-cycle-row1.png',
                        title='Table 3, row 1: the cycle by shooting')
    return Section(title, rows, [figure])


def hidden_cycle_section(ctx: Context) -> Section:
    """(d) The large gains from another start: a stable cycle coexists with the equilibria."""
    from ..analysis.shooting import find_cycle
    from ..plots import plot_cycle

    title = '(d) large gains from x(0) = [0.05, 0], xhat(0) = [0, 0]: a coexisting cycle'
    spec = ctx.model.with_gains(LARGE_GAINS)
    cycle = find_cycle(spec, tol=ctx.tol)
    mu = max(abs(m) for m in cycle.floquet_multipliers[1:])
    figure = plot_cycle(spec, cycle, ctx.out / 'd-hidden-cycle.png',
                        title="large gains: a stable cycle the study's start does not reach")
    rows = [_row('peak x1', cycle.amplitude, None, 'rad'),
            _row('period', cycle.period, None, 's'),
            _row(f'stable (max |mu| {mu:.3f})', 'yes' if cycle.stable else 'no', None)]
    return Section(title, rows, [figure])


def _pole_pair(pair) -> str:
    """Return a pole pair [re, im] as "re +- im i" to 4 digits."""
    return f'{pair[0]:.4g} +- {abs(pair[1]):.4g}i'


def cure_section(ctx: Context) -> Section:
    """
    (e) The loop as ROS 2 nodes, watched: row 1 from the study's start detected and cured.

    config/cure.yaml: plant, controller, recorder and the analyzer (auto_cure)
    in lockstep; the rows come from the bag's /arm/events.
    """
    import shutil

    from ..bags import read_bag
    from ..experiment.config import load_config, shipped_config
    from ..experiment.runner import run_experiment
    from ..model.params import ENCODER_RESOLUTION
    from ..plots import plot_watch

    title = ('(e) ROS 2 nodes in lockstep, the analyzer watching (config cure.yaml): row 1 from '
             "the study's start, detected, cured with auto_cure")
    bag = ctx.out / 'e-cure-bag'
    if bag.exists():
        shutil.rmtree(bag)          # the demo's own bag from an earlier run
    run_experiment(load_config(shipped_config('cure.yaml')), bag, quiet=True)
    data = read_bag(bag)
    figure = plot_watch(data, ctx.out / 'e-cure.png',
                        title='(e) the analyzer on the running loop (config cure.yaml): row 1 '
                              'detected and cured')
    events = {e.name: e for e in data.events}
    missing = [n for n in ('detected', 'gains-set', 'cured') if n not in events]
    if missing:
        raise CommandError(f"(e): the analyzer's events lack {', '.join(missing)}: "
                           f'{[e.doc for e in data.events]}')
    found, changed = events['detected'].doc, events['gains-set']
    model = (events.get('predicted') or events.get('not-predicted')).doc
    after = data.x1[data.t >= events['cured'].t]
    rows = [_row('detected at', found['stamp'] - data.t0, None, 's'),
            _row('measured peak (shooting)', found['peak'], model['model_cycle']['amplitude'],
                 'rad'),
            _row('measured period (shooting)', found['period'], model['model_cycle']['period'],
                 's'),
            _row('predicted by the model', model['predicted'], True),
            _row('controller poles set', _pole_pair(changed.doc['controller_poles']), None),
            _row('observer poles set', _pole_pair(changed.doc['observer_poles']), None),
            _row('gains set at', changed.t - data.t0, None, 's'),
            _row('at rest after the change', events['cured'].t - changed.t, None, 's'),
            _row('swing after the cure [counts]', float(np.ptp(after)) / ENCODER_RESOLUTION,
                 None)]
    return Section(title, rows, [figure, bag])


def bifurcation_section(ctx: Context) -> Section:
    """(f) The bifurcation diagram of the r family (alpha 1.2, 2.5 <= r <= 19)."""
    from ..analysis.bifurcation import diagram
    from ..model.gains import radius_gains
    from ..plots import plot_bifurcation

    title = ('(f) bifurcation diagram over the pole radius r (alpha = 1.2, 2.5 <= r <= 19), '
             'with the attractor census')
    result = diagram(ctx.model.with_gains(radius_gains(6.9)), 'r', 2.5, 19.0, tol=ctx.tol,
                     census=40, sweep=ctx.sweep)
    figure = plot_bifurcation(result, ctx.out / 'f-bifurcation.png',
                              title='limit cycles over the pole radius r (alpha = 1.2)')
    fold = max((b for b in result.bifurcations if b.kind == 'fold'), key=lambda b: b.value)
    attractors = [a for c in result.census for a in c.attractors]
    rows = [_row('branches traced', len(result.branches), None),
            _row('stable branches', sum(b.stable for b in result.branches), None),
            _row('branches born at a period doubling',
                 sum(b.multiple > 1 for b in result.branches), None)]
    rows += [_row(f"{b.study_label}: {b.kind} ({', '.join(b.branches)})", b.value, None)
             for b in result.bifurcations if b.study_label]
    rows += [_row('largest r with a cycle (the last fold)', fold.value, None),
             _row(f'census attractors ({len(result.census)} values of r)', len(attractors),
                  None),
             _row('... on a branch or at rest in SE',
                  sum(a.branch is not None for a in attractors), None),
             _row('... quasi-periodic or chaotic',
                  sum(a.kind in ('quasi-periodic', 'chaotic') for a in attractors), None)]
    return Section(title, rows, [figure])


def design_section(ctx: Context) -> Section:
    """(g) The design chart over alpha in [0.8, 3] and one verified recommendation."""
    from ..analysis.design import design, verify_task
    from ..plots import plot_design

    title = ('(g) gains without limit cycles: fold III continued in (r, alpha) over '
             '[0.8, 3]; error bound <= 1e-5 rad, margin 1 in r')
    # the large gains are verified on one worker while the chart's fold boundary, one
    # task, is continued on the other
    large = ctx.sweep.submit(verify_task, (ctx.model.with_gains(LARGE_GAINS), ctx.tol, None))
    chart, result = design(ctx.model, 0.8, 3.0, 1e-5, ctx.sweep, margin=1.0, tol=ctx.tol)
    large = large.result()
    rec, checked = result['recommended'], result['verified']
    figure = plot_design(chart, rec, 1.0, ctx.out / 'g-design.png')
    rows = [_row(f"fold r at alpha {p['alpha']:.3g}", p['r'], None)
            for p in result['fold_curve'][::max(1, len(result['fold_curve']) // 4)]]
    rows += [_row('recommended r', rec['r'], None, '1/s'),
             _row('recommended alpha', rec['alpha'], None),
             _row('its steady-state error bound', rec['steady_state_error_bound'], None, 'rad'),
             _row('verify on the recommendation', checked['verdict'], 'cycle-free'),
             _row("verify on the study's large gains", large['verdict'], None),
             _row('  their stable cycle: peak x1',
                  next(c['peak'] for c in large['limit_cycles'] if c['stable']), None, 'rad')]
    return Section(title, rows, [figure])


def gap_section(ctx: Context) -> Section:
    """(h) The model-gap workflow: a node bag with a hidden effect explained, with its report."""
    import shutil

    from ..experiment.config import load_config, shipped_config
    from ..experiment.runner import run_experiment
    from ..gap.report import write_report
    from ..gap.runs import runs_from_bags
    from ..gap.selection import explain

    title = ('(h) the model-gap workflow: plant and controller nodes with a hidden torque '
             'offset (config hidden_offset.yaml), the bag explained by explain-gap')
    bag, folder = ctx.out / 'gap-bag', ctx.out / 'h-gap-report'
    if bag.exists():
        shutil.rmtree(bag)          # the demo's own bag from an earlier run
    run_experiment(load_config(shipped_config('hidden_offset.yaml')), bag, quiet=True)
    runs = runs_from_bags([bag])
    result = explain(runs, sweep=ctx.sweep)
    report = write_report(result, runs, folder, [str(bag)])
    result.write_augmented(folder / 'augmented_model.yaml', runs[0].settings.gains)
    parameters = result.effect_parameters or {}
    rows = [_row('verdict', result.verdict, 'effect-found'),
            _row('missing effect', result.missing_effect, 'torque_offset'),
            _row('  its torque_offset', parameters.get('torque_offset'), 0.03, 'N m'),
            _row(f'{result.main} before', result.gap_before[result.main], None, 'rad'),
            _row(f'{result.main} after', result.gap_after[result.main], None, 'rad'),
            _row("the model's encoder error (floor)", result.floor, None, 'rad')]
    return Section(title, rows, [report, bag])


# (i): large gains from rest at 0, a step to 1 rad at 2 s, held to 8 s, a ramp at 0.5 rad/s to
# 2 rad at 10 s, held to the end
SETPOINT_ROWS = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [8.0, 1.0], [10.0, 2.0]]
SETPOINT_END = 14.0


def setpoint_section(ctx: Context) -> Section:
    """
    (i) Set points and trajectories: a step, a hold, a ramp; row 1 held at 1 rad.

    Exact simulations with the reference (the loop at a set point is the
    loop at the origin moved by it, so the bound and the cycle are the
    study's); the ramp's tracking error against the model's steady state
    (analysis.tracking).
    """
    from ..analysis.equilibria import equilibrium_set
    from ..analysis.reference import TABLE3
    from ..analysis.response import limit_cycle, steady_state_error
    from ..analysis.tracking import sliding
    from ..model.reference import Reference
    from ..plots import plot_response
    from ..sim.hybrid import simulate

    title = ('(i) set points: large gains stepped 0 -> 1 rad at 2 s, held, ramped at 0.5 '
             'rad/s to 2 rad; row 1 held at 1 rad')
    large = ctx.model.with_gains(LARGE_GAINS)
    reference = Reference.from_rows(SETPOINT_ROWS)
    traj = simulate(large, (0.0, 0.0, 0.0, 0.0), SETPOINT_END, ctx.tol, reference=reference)
    hold = traj.t <= 8.0        # at rest within 3 um over its last 3 s (it creeps in its band)
    error = steady_state_error((traj.t[hold], traj.xi[hold, 0]), start=5.0, tol=1e-6,
                               setpoint=1.0)
    bound = equilibrium_set(large.replace(setpoint=1.0)).bound
    k = int(np.searchsorted(traj.t, 9.99))
    lag = traj.xi[k, 0] - reference.at(traj.t[k])[0]
    final = steady_state_error(traj, start=12.0, tol=1e-6, setpoint=2.0)
    held = ctx.model.with_gains(ROW1_GAINS).replace(setpoint=1.0)
    cycle = limit_cycle(simulate(held, held.center + XI0, T_END, ctx.tol), setpoint=1.0)
    figure = plot_response(traj, ctx.out / 'i-setpoint.png', spec=large, reference=reference,
                           title='(i) large gains: a step to 1 rad, a hold, a ramp to 2 rad')
    rows = [_row('error about 1 rad after the step', error, None, 'rad'),
            _row('bound (segment at the set point)', bound, 2.6e-6, 'rad'),
            _row('error within bound', 'yes' if error is not None and error <= bound else 'no',
                 'yes'),
            _row('tracking error on the ramp (model)', lag, sliding(large, 0.5).error, 'rad'),
            _row('error about 2 rad at the end', final, None, 'rad'),
            _row('row 1 held at 1 rad: peak about it', cycle and cycle['amplitude'],
                 TABLE3[0]['amplitude'], 'rad'),
            _row('row 1 held at 1 rad: period', cycle and cycle['period'],
                 TABLE3[0]['period'], 's')]
    return Section(title, rows, [figure])


# Sections in print order.
SECTIONS = [limit_cycle_section, large_gains_section, table3_section, hidden_cycle_section,
            cure_section, bifurcation_section, design_section, gap_section, setpoint_section]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'demo', help='reproduce the main results: the limit cycle and its removal',
        description="(a) the limit cycle for the study's first gains against its peak and "
                    'period; (b) large gains: no cycle, steady-state error within the bound '
                    'of the equilibrium set. Tables on stdout, figures in --out.')
    parser.add_argument('--out', default='demo-output', metavar='DIR',
                        help='folder for figures and demo.json (demo-output/)')
    parser.add_argument('--tol', type=float, default=1e-9, help='integration tolerance (1e-9)')
    parser.set_defaults(func=run)


def _cell(value) -> str:
    if value is None:
        return 'none'
    if isinstance(value, float):
        return f'{value:.5g}'
    return str(value)


def _deviation(value, reference) -> str:
    if isinstance(value, float) and isinstance(reference, float):
        return f'{(value - reference) / reference:+.2%}'
    return ''


def format_section(section: Section) -> str:
    """Format the section's rows as a small table under its title."""
    names = [f"{row['quantity']} [{row['unit']}]" if row['unit'] else row['quantity']
             for row in section.rows]
    width = max(26, *(len(name) for name in names))
    lines = [section.title,
             f"  {'quantity':<{width}} {'computed':>12} {'reference':>12} {'deviation':>10}"]
    for name, row in zip(names, section.rows):
        lines.append(f"  {name:<{width}} {_cell(row['value']):>12} {_cell(row['reference']):>12} "
                     f"{_deviation(row['value'], row['reference']):>10}")
    return '\n'.join(lines)


def _output_folder(out) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CommandError(f'--out {out} exists and is not a folder')
    if not out.absolute().parent.is_dir():
        raise CommandError(f'cannot create {out}: folder {out.absolute().parent} does not exist')
    out.mkdir(exist_ok=True)
    return out


def run(args) -> int:
    from ..parallel import Sweep
    from ..plots import plot_side_by_side

    check_time_and_tol(T_END, args.tol, ModelSpec().arm)
    out = _output_folder(args.out)
    start = time.perf_counter()
    sections = []
    with Sweep(workers=2) as sweep:             # one cluster for the sections that map
        ctx = Context(out, args.tol, sweep)
        for section_function in SECTIONS:
            section = section_function(ctx)
            print(format_section(section))
            print()
            sections.append(section)
    panels = [panel for section in sections for panel in section.panels]
    figures = [figure for section in sections for figure in section.figures]
    if panels:
        figures.insert(0, plot_side_by_side(panels, ctx.out / 'demo.png',
                                            title='observer-based friction compensation: '
                                                  'limit cycle (a) and its removal by large '
                                                  'gains (b)'))
    write_json(ctx.out / 'demo.json', {'tol': ctx.tol, 'sections': [
        {'title': s.title, 'rows': s.rows, 'figures': [str(f) for f in s.figures]}
        for s in sections]})
    print(f"wrote {', '.join(str(f) for f in figures)}, {ctx.out / 'demo.json'} "
          f'in {time.perf_counter() - start:.1f} s')
    return 0
