"""
``friction-arm analyze-bag DIR [--json FILE] [--plot FILE.png]``: a recorded experiment.

The analysis (:func:`friction_arm.analysis.bag_analysis.analyze`), per gain
segment: the limit cycle measured from the encoder samples next to the
shooting method's prediction for the segment's gains and model, their
relative differences, and the steady-state error when the arm came to rest;
printed as a table, ``--json`` writes it. ``--plot`` draws the recorded
response (angle, estimate, torque) with the segments and predicted peaks
marked. Times in all three count from the bag's first sample; the JSON's
``t0`` is its absolute time [s].
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..cli import CommandError
from ..files import write_json


def _fmt(value, spec='.5g') -> str:
    return '-' if value is None else format(value, spec)


def format_report(report: dict) -> str:
    """
    Format the report as a table, one row per segment, times from the first sample.

    ``report`` is the dict of
    :meth:`~friction_arm.analysis.bag_analysis.BagAnalysis.as_dict`.
    """
    lines = [f"bag {report['bag']} ({report['storage']}"
             f"{'' if report['complete'] else ', unfinished'}): " +
             ', '.join(f'{t} {n}' for t, n in report['counts'].items())]
    if report['note']:
        lines.append(f"  note: {report['note']}")
    realtime = report['realtime']
    lines.append(f"  clock: {report['clock']}" + (
        ' (no timing figures in the bag)' if realtime is None and report['clock'] == 'realtime'
        else ''))
    if realtime is not None:
        lines.append(f"  {'' if realtime['kept'] else 'WARNING: '}{realtime['message']}")
    if report['timing_note']:
        lines.append(f"  timing: {report['timing_note']}")
    lines.append(f"  t [s] from the first sample, at t0 = {report['t0']:.3f} s")
    head = (f"{'seg':>3} {'t [s]':>15} {'controller poles':>18} {'observer poles':>18} "
            f"{'peak':>9} {'(shoot)':>9} {'period':>8} {'(shoot)':>8} {'d peak':>7} "
            f"{'d per.':>7} {'ss error':>9}")
    lines += [head, '-' * len(head)]
    for row in report['segments']:
        cp, op = row.get('controller_poles'), row.get('observer_poles')
        m, p = row['measured'] or {}, row.get('predicted') or {}
        err = row.get('relative_error') or {}
        pair = (lambda q: f"{q[0]:.4g}{'+-' if q[1] >= 0 else ' r'}{abs(q[1]):.4g}i"
                if q else '-')
        lines.append(
            f"{row['segment']:>3} {row['t_start']:>7.3f}-{row['t_end']:<7.3f} {pair(cp):>18} "
            f"{pair(op):>18} {_fmt(m.get('amplitude')):>9} "
            f"{_fmt(p.get('amplitude')) if p.get('cycle') else 'none':>9} "
            f"{_fmt(m.get('period')):>8} {_fmt(p.get('period')) if p.get('cycle') else '-':>8} "
            f"{_fmt(err.get('amplitude'), '.2%') if err else '-':>7} "
            f"{_fmt(err.get('period'), '.2%') if err else '-':>7} "
            f"{_fmt(row['steady_state_error'], '.3g'):>9}")
    lines += [f"  seg {row['segment']}: peak spread {m['amplitude_spread']:.3g} rad, period "
              f"spread {m['period_spread']:.3g} s over {m['periods']} periods"
              for row in report['segments'] if (m := row['measured'])]
    for e in report['events']:
        details = {k: v for k, v in e.items() if k not in ('t', 'segment', 'event')}
        lines.append(f"  event at {e['t']:.3f} s (segment {e['segment']}): {e['event']} "
                     f'{_event_details(details)}')
    return '\n'.join(lines)


def _event_details(details: dict) -> str:
    """Return an event's details on one line: numbers to 5 digits, the rest as JSON."""
    def short(value):
        if isinstance(value, float):
            return float(f'{value:.5g}')
        if isinstance(value, list):
            return [short(v) for v in value]
        if isinstance(value, dict):
            return {k: short(v) for k, v in value.items()}
        return value
    return json.dumps(short(details))


def plot_bag(data, report: dict, out) -> Path:
    """Plot a bag read (ExperimentBag) with its report's segments (plots.plot_recorded)."""
    from ..plots import plot_recorded

    return plot_recorded(data, report, out, title=f'recorded response: {data.path.name}')


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'analyze-bag', help='limit cycle per gain segment of a recorded bag vs shooting',
        description='Per gain segment of an experiment bag: measured peak and period of the '
                    'limit cycle next to the shooting prediction, the steady-state error, and '
                    'optionally JSON and a plot.')
    parser.add_argument('bag', metavar='DIR', help='bag folder (MCAP or SQLite3)')
    parser.add_argument('--json', metavar='FILE', help='write the analysis as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='plot the recorded response')
    parser.add_argument('--tail', type=float, default=None,
                        help='fraction of each segment taken as settled (default: half, or '
                             '2.5 predicted periods if more)')
    parser.add_argument('--no-shooting', action='store_true',
                        help='measure only, skip the shooting predictions')
    parser.set_defaults(func=run)


def run(args) -> int:
    from ..analysis.bag_analysis import analyze
    from ..bags import BagError, read_bag

    if args.tail is not None and not (math.isfinite(args.tail) and 0 < args.tail <= 1):
        raise CommandError(f'--tail must be in (0, 1], got {args.tail}')
    for option in ('json', 'plot'):
        target = getattr(args, option)
        if target and not Path(target).absolute().parent.is_dir():
            raise CommandError(f'--{option} {target}: folder does not exist')
    try:
        data = read_bag(args.bag)
        report = analyze(data, tail=args.tail, predict=not args.no_shooting).as_dict()
        print(format_report(report))
        if args.json:
            write_json(args.json, report)
            print(f'wrote {args.json}')
        if args.plot:
            print(f'wrote {plot_bag(data, report, args.plot)}')
    except BagError as err:
        raise CommandError(str(err)) from None
    return 0
