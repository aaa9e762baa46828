"""
``friction-arm analyze-bag DIR [--json FILE] [--plot FILE.png]``: a recorded experiment.

The analysis (:func:`friction_arm.analysis.bag_analysis.analyze`), per gain
segment and within it per part where the recorded reference keeps one shape:
at each hold the limit cycle measured from the encoder samples about its set
point next to the shooting method's prediction for the segment's gains and
model at that set point, their relative differences, and the steady-state
error when the arm came to rest; along each ramp the tracking error measured
while sliding next to the model's steady state; printed as a table,
``--json`` writes it. ``--plot`` draws the recorded response (angle,
estimate, reference, torque) with the segments and predicted peaks marked.
Times in all three count from the bag's first sample; the JSON's ``t0`` is
its absolute time [s].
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
    Format the report as a table, one row per part of a segment, times from the first sample.

    ``report`` is the dict of
    :meth:`~friction_arm.analysis.bag_analysis.BagAnalysis.as_dict`. A row is
    labelled by its segment, and by segment.part where a segment has several;
    peaks are about the set point held, the lines below the table give the
    ramps' tracking errors and the cycles' spreads.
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
    if report.get('reference_note'):
        lines.append(f"  reference: {report['reference_note']}")
    lines.append(f"  t [s] from the first sample, at t0 = {report['t0']:.3f} s; peaks about "
                 'the set point held')
    head = (f"{'seg':>5} {'t [s]':>15} {'reference':>13} {'controller poles':>18} "
            f"{'observer poles':>18} {'peak':>9} {'(shoot)':>9} {'period':>8} {'(shoot)':>8} "
            f"{'d peak':>7} {'d per.':>7} {'ss error':>9}")
    lines += [head, '-' * len(head)]
    parts = [(_label(row, part), row, part) for row in report['segments'] for part in row['parts']]
    lines += [_row(label, row, part) for label, row, part in parts]
    lines += [_ramp_line(label, part) for label, _, part in parts if part['kind'] == 'ramp']
    lines += [f"  seg {label}: peak spread {m['amplitude_spread']:.3g} rad, period "
              f"spread {m['period_spread']:.3g} s over {m['periods']} periods"
              for label, _, part in parts if (m := part.get('measured'))]
    for e in report['events']:
        details = {k: v for k, v in e.items() if k not in ('t', 'segment', 'event')}
        lines.append(f"  event at {e['t']:.3f} s (segment {e['segment']}): {e['event']} "
                     f'{_event_details(details)}')
    return '\n'.join(lines)


def _label(row: dict, part: dict) -> str:
    """Return a part's label: its segment, and segment.part when the segment has several."""
    return str(row['segment']) if len(row['parts']) == 1 else f"{row['segment']}.{part['part']}"


def _pair(q) -> str:
    """Return a pole pair (re, im) [1/s] as re+-imi ('-': none)."""
    return f"{q[0]:.4g}{'+-' if q[1] >= 0 else ' r'}{abs(q[1]):.4g}i" if q else '-'


def _shape(part: dict) -> str:
    """Return a part's reference in a few characters: its set point, its speed, or moving."""
    if part['kind'] == 'hold':
        return f"hold {part['setpoint']:.4g}"
    if part['kind'] == 'ramp':
        return f"ramp {part['velocity']:+.3g}/s"
    return 'moving'


def _row(label: str, row: dict, part: dict) -> str:
    """Return the table row of one part: a hold's cycle and error, '-' for the others."""
    hold = part['kind'] == 'hold'
    m, p = part.get('measured') or {}, part.get('predicted') or {}
    err = part.get('relative_error') if hold else None
    shot = hold and p.get('cycle')
    return (f"{label:>5} {part['t_start']:>7.3f}-{part['t_end']:<7.3f} {_shape(part):>13} "
            f"{_pair(row.get('controller_poles')):>18} {_pair(row.get('observer_poles')):>18} "
            f"{_fmt(m.get('amplitude')):>9} "
            f"{_fmt(p.get('amplitude')) if shot else ('none' if hold else '-'):>9} "
            f"{_fmt(m.get('period')):>8} {_fmt(p.get('period')) if shot else '-':>8} "
            f"{_fmt(err.get('amplitude'), '.2%') if err else '-':>7} "
            f"{_fmt(err.get('period'), '.2%') if err else '-':>7} "
            f"{_fmt(part.get('steady_state_error'), '.3g'):>9}")


def _ramp_line(label: str, part: dict) -> str:
    """Return the line of a ramp: its tracking error measured and the steady sliding's."""
    m, p = part['tracking'], part.get('predicted')
    text = f"  seg {label}: ramp at {part['velocity']:+.4g} rad/s: tracking error "
    if m is None:
        text += 'not measured (too few samples)'
    else:
        text += (f"{m['error']:.5g} rad (spread {m['error_spread']:.2g}, the arm at "
                 f"{m['velocity']:.4g} rad/s) over its last {part['tail']:.0%}")
    if p is None:
        return text
    if p.get('sliding'):
        text += f"; sliding predicts {p['error']:.5g} rad"
        if part.get('relative_error') and part['relative_error']['error'] is not None:
            text += f" ({part['relative_error']['error']:.2%} off)"
        return text
    return text + f"; not predicted: {p['reason']}"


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
        description='Per gain segment of an experiment bag, and per hold or ramp of its '
                    'reference: measured peak (about the set point) and period of the limit '
                    'cycle next to the shooting prediction at that set point, the steady-state '
                    'error, the tracking error along a ramp next to the steady sliding, and '
                    'optionally JSON and a plot.')
    parser.add_argument('bag', metavar='DIR', help='bag folder (MCAP or SQLite3)')
    parser.add_argument('--json', metavar='FILE', help='write the analysis as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='plot the recorded response')
    parser.add_argument('--tail', type=float, default=None,
                        help='fraction of each hold or ramp taken as settled (default: half, '
                             'or at a hold 2.5 predicted periods if more)')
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
