"""
The gap workflow on realtime bags: each flow effect hidden in the plant, and none.

For the nominal arm and for each effect (gravity, torque offset, Coulomb
asymmetry, Stribeck exponent; the values below, signs included), run the
nodes in realtime at 5 kHz (`friction-arm experiment`, 2 s from the study's
start, fast poles, encoder noise 1e-5 rad) and explain the bag
(`explain-gap`'s :func:`friction_arm.gap.selection.explain` on every
candidate of the library): the verdict, the effect named and its fitted
value against the hidden one, the short-horizon error before and after, the
plant's verdict on realtime and the commands' latency
(:func:`~friction_arm.gap.runs.latency_ms`). A run the machine
could not keep in realtime says so; the script never fails on a timing.

    python benchmarks/realtime_gap.py [--effects gravity ...] [--value V] [--seconds 2]
                                      [--clock realtime|lockstep] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import tempfile

from friction_arm.experiment.config import load_config
from friction_arm.experiment.runner import run_experiment
from friction_arm.gap.runs import latency_ms, runs_from_bag
from friction_arm.gap.selection import explain
from friction_arm.parallel import Sweep
import yaml

HIDDEN = {'none': {}, 'gravity': {'gravity': 0.15}, 'torque_offset': {'torque_offset': -0.04},
          'coulomb_negative': {'coulomb_negative': 0.05},
          'stribeck_exponent': {'stribeck_exponent': 1.2}}
POLES = {'controller_poles': [-5.0, 8.660254], 'observer_poles': [-6.0, 10.392305]}


def case(name: str, folder: Path, seconds: float, clock: str, sweep, value=None) -> dict:
    """Run the plant with effect ``name`` hidden and explain the bag; return the figures."""
    hidden = {k: v if value is None else value for k, v in HIDDEN[name].items()}
    doc = {'duration': seconds, 'clock': clock, 'initial_state': [3.1, 0.0],
           'initial_estimate': [3.0, 0.0], **POLES,
           'effects': {**hidden, 'encoder_noise': 1e-5}}
    path = folder / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc))
    bag = folder / f'{name}-{clock}-{value}'
    summary = run_experiment(load_config(path), bag, quiet=True, accept_late=True)
    runs = runs_from_bag(bag)
    result = explain(runs, sweep=sweep).as_dict()
    main = result['main_metric']
    return {'hidden': name, 'true': hidden, 'clock': clock, 'verdict': result['verdict'],
            'missing_effect': result['missing_effect'],
            'effect_parameters': result['effect_parameters'],
            'before': result['gap_before'][main], 'after': result['gap_after'][main],
            'realtime_kept': summary.get('realtime_kept'),
            'latency_ms': latency_ms(runs), 'reason': result['reason']}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--effects', nargs='+', choices=list(HIDDEN), default=list(HIDDEN))
    parser.add_argument('--value', type=float, help="the hidden effect's value (default: above)")
    parser.add_argument('--seconds', type=float, default=2.0)
    parser.add_argument('--clock', choices=('realtime', 'lockstep'), default='realtime',
                        help='lockstep: the same runs on simulated time, for the comparison')
    parser.add_argument('--json', metavar='FILE')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, Sweep(workers=2) as sweep:
        results = [case(name, Path(tmp), args.seconds, args.clock, sweep, args.value)
                   for name in args.effects]
    print(f"{'hidden':>17} {'true':>8} {'verdict':>12} {'named':>17} {'fitted':>8} "
          f"{'before':>9} {'after':>9} {'ratio':>6} {'kept':>5} {'lat p50':>8}")
    for r in results:
        true = next(iter(r['true'].values()), None)
        fitted = (r['effect_parameters'] or {}).get(r['hidden'])
        print(f"{r['hidden']:>17} {'-' if true is None else f'{true:.4g}':>8} "
              f"{r['verdict']:>12} {r['missing_effect'] or '-':>17} "
              f"{'-' if fitted is None else f'{fitted:.4g}':>8} {r['before']:>9.3g} "
              f"{r['after']:>9.3g} {r['before'] / r['after']:>6.1f} "
              f"{str(r['realtime_kept']):>5} "
              f"{r['latency_ms']['p50'] if r['latency_ms'] else 0.0:>7.3f}m")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == '__main__':
    main()
