"""``friction-arm explain-gap``: where model and data disagree, and the missing effect."""

from pathlib import Path

import yaml

from .simulate import check_distinct, check_output_path
from .. import parallel
from ..cli import CommandError
from ..files import atomic_output, write_json
from ..gap.cycles import COLUMNS
from ..gap.report import EXPERIMENT

AUGMENTED = 'augmented_model.yaml'


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'explain-gap', help='find where model and data disagree and name the missing effect',
        description='Replay the recorded commands through the model over short horizons, fit '
                    'every candidate effect of the library to half of them and score it on the '
                    'other half (and pairs of them when no single one fits); name the missing '
                    "effect only when one closes the gap to within the model's encoder error "
                    'and clearly beats the others (effect-found); when the data cannot rank '
                    'two, say ambiguous and write the experiment that would separate them; '
                    'else say no-gap or unexplained. Writes the augmented model (YAML), the '
                    'JSON and a Markdown report with figures.')
    parser.add_argument('bags', nargs='*', metavar='BAG_DIR', help='recorded experiment bags')
    parser.add_argument('--cycles', metavar='FILE.csv',
                        help='a table of measured cycles instead of bags: a row per '
                             'experiment with the columns ' + ', '.join(COLUMNS)
                             + ' (peak and period empty where no cycle was seen, the start '
                               'empty where unknown)')
    parser.add_argument('--model', metavar='FILE',
                        help="the model to explain the data with (default: the controller's "
                             "own model, from the bag; with --cycles the study's arm)")
    parser.add_argument('--candidates', nargs='+', metavar='NAME',
                        help='candidates to try (default: the whole library)')
    parser.add_argument('--exclude', nargs='+', metavar='NAME', default=[],
                        help='candidates not to try')
    parser.add_argument('--json', metavar='FILE', help='write the result as JSON')
    parser.add_argument('--report', metavar='DIR',
                        help='write a Markdown report with figures into DIR (new, empty or an '
                             'earlier report, which it replaces)')
    parser.add_argument('--augmented', metavar='FILE.yaml',
                        help=f'where to write the augmented model (default: {AUGMENTED} in '
                             'the report folder, else beside the JSON, else in the current '
                             'folder); written only when an effect is found')
    parser.add_argument('--experiment', metavar='FILE.yaml',
                        help=f'where to write the separating experiment config when the '
                             f'verdict is ambiguous (default: {EXPERIMENT} where the augmented '
                             'model would go)')
    parallel.add_options(parser)
    parser.set_defaults(func=run)


def _output_path(given, args, name: str) -> Path:
    """Return where a file goes: ``given``, else the report folder, else beside the JSON."""
    if given:
        return Path(given)
    if args.report:
        return Path(args.report) / name
    if args.json:
        return Path(args.json).parent / name
    return Path(name)


def summary(result: dict) -> str:
    """Return the text summary of an explain-gap JSON ``result``."""
    main = result['main_metric']
    lines = [f"{result['verdict']}: {result['reason']}"]
    if result['missing_effect']:
        params = ', '.join(f'{k} = {v:.5g}' for k, v in result['effect_parameters'].items())
        lines.append(f"missing effect: {result['missing_effect']} ({params})")
    separation = result['separation']
    if separation:
        if separation['separates']:
            lines.append(f"to separate {' and '.join(result['tied'])}: run "
                         f"{separation['experiment']} ({separation['run']}; predicted "
                         f"difference {separation['contrast']:.3g} noise floors) and give its "
                         'bag to explain-gap with these')
        else:
            best = separation['contrast']
            lines.append(f"no run of the library separates {' and '.join(result['tied'])} "
                         + ('(none could be simulated)' if best is None else
                            f'(the best: {best:.3g} noise floors)'))
    where = result['where']
    if 'rows' in where:
        lines.append(f"the gap sits mostly in row {where['rows'][0]['row']} of the table")
    else:
        lines.append(f"the gap sits mostly in {where['phase']}, direction {where['direction']}, "
                     f"angles [{where['angle_range'][0]:.4g}, {where['angle_range'][1]:.4g}] "
                     'rad')
    lines.append(f"{main}: {result['gap_before'][main]:.3g} -> {result['gap_after'][main]:.3g} "
                 f"(a model fits within {result['fit_limit']:.3g})")
    if result['augmented_model']:
        lines.append(f"augmented model: {result['augmented_model']}")
    for run in result.get('timing', []):
        if run['clock'] == 'lockstep' and not run['note']:
            continue                      # commands act at their samples: nothing to say
        lat = run['latency_ms']
        text = f"{run['source']}: {run['clock']}"
        if run['clock'] == 'realtime' and lat:
            text += (f", commands {lat['mean']:.3g} +- {lat['std']:.2g} ms after their samples "
                     f"(p99 {lat['p99']:.3g} ms, max {lat['max']:.3g} ms)")
        if run['realtime'] is not None and not run['realtime']['kept']:
            text += f"; WARNING: {run['realtime']['message']}"
        if run['note']:
            text += f"; {run['note']}"
        lines.append(text)
    delay = result.get('transport_delay')
    if delay:
        measured = delay['measured_ms']
        lines.append(
            f"transport delay{'' if delay['named'] else ' (it hardly matters)'}: the commands "
            f"acted {measured['p50']:.3g} ms (median, spread {measured['spread']:.2g} ms) after "
            f"their samples (logged); fitted to the positions: {delay['fitted_ms']:.3g} ms, "
            f"{main} {delay['error_at_samples']:.3g} with the commands at their samples, "
            f"{delay['error_as_arrived']:.3g} as they arrived, {delay['error_fitted']:.3g} "
            'at their samples with the fitted latency')
    return '\n'.join(lines)


def _load(args, nominal):
    """
    Read and check the data before anything is computed.

    Returns (rows of the table or None, runs of the bags or None, the model
    to explain them with, the gains for the augmented model).
    """
    from ..bags.contract import BagError
    from ..gap.cycles import read_cycles, row_spec
    from ..gap.runs import runs_from_bags
    from ..gap.selection import nominal_from_runs
    from ..model.spec import ModelSpec

    if args.cycles:
        rows = read_cycles(args.cycles)
        nominal = nominal or ModelSpec()
        for row in rows:
            row_spec(nominal, row)                    # every row's poles give a stable loop
        return rows, None, nominal, row_spec(nominal, rows[0]).gains
    try:
        runs = runs_from_bags(args.bags)
    except BagError as err:
        raise CommandError(str(err)) from None
    return None, runs, nominal or nominal_from_runs(runs), runs[0].settings.gains


def run(args) -> int:
    from ..gap.report import check_folder, write_report
    from ..gap.selection import candidate_names, explain, explain_cycles, transport_delay
    from ..model.spec import load_model

    if bool(args.bags) == bool(args.cycles):
        raise CommandError('give bag folders or --cycles FILE.csv (one of the two)')
    check_output_path(args.json)
    augmented_path = _output_path(args.augmented, args, AUGMENTED)
    experiment_path = _output_path(args.experiment, args, EXPERIMENT)
    for path, given in ((augmented_path, args.augmented), (experiment_path, args.experiment)):
        if not args.report or given:
            check_output_path(path)
    check_distinct(args.json, augmented_path, experiment_path)
    try:
        if args.report:
            check_folder(args.report)
        names = candidate_names(args.candidates, args.exclude)
        rows, runs, nominal, gains = _load(args, load_model(args.model) if args.model else None)
        sweep = parallel.Sweep(args.scheduler, args.workers)
    except ValueError as err:
        raise CommandError(str(err)) from None
    with sweep:
        try:
            if rows is not None:
                explanation = explain_cycles(rows, nominal, names, sweep)
            else:
                explanation = explain(runs, nominal, names, sweep)
                delay = transport_delay(runs, explanation.augmented or explanation.nominal,
                                        sweep)
        except ValueError as err:
            raise CommandError(str(err)) from None
    sources = [str(args.cycles)] if rows is not None else [str(b) for b in args.bags]
    result = explanation.as_dict()
    if runs is not None:
        from ..gap.runs import timing_of

        result['timing'] = [timing_of(run) for run in runs]
        result['transport_delay'] = delay
    if args.report:
        result['report'] = str(write_report(explanation, runs, args.report, sources))
    written = explanation.write_augmented(augmented_path, gains)
    if written is not None:
        result['augmented_model'] = str(written)
    config = explanation.separation and explanation.separation.config(
        f"separates {' and '.join(explanation.tied)} (explain-gap of {', '.join(sources)})")
    if config:
        with atomic_output(experiment_path) as tmp:
            Path(tmp).write_text(yaml.safe_dump(config, sort_keys=False))
        result['separation']['experiment'] = str(experiment_path)
    if args.json:
        write_json(args.json, result)
    print(summary(result))
    return 0
