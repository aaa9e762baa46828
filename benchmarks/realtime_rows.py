"""
The study's four reference rows run in realtime: each cycle measured, and what the latency does.

For each config/reference_row*.yaml, run with ``clock: realtime`` (the nodes
at 5 kHz on the wall clock, `friction-arm experiment`), started on the
shooting cycle (rows 1 and 2 coexist with an equilibrium set too, which a
realtime run from the study's start may fall into: ``--study-start`` starts
there instead), and:

1. ``analyze-bag``'s measurement of the settled cycle (peak and period, and
   the spread of the peaks and periods) beside the shooting method's;
2. the commands' latency from the bag (the recorder's arrivals: median and
   spread) and the plant's verdict;
3. the sampled loop simulated in-process (``sim.sampled.sampled_loop``) with
   that latency as the effects ``transport_latency`` (the mean) and
   ``latency_jitter`` (the spread), from the config's start, measured alike:
   how far the latency alone moves the cycle from shooting's, a second
   method for what the realtime run shows.

A run the machine could not keep in realtime is reported as such (its row
says so); the script never fails on a timing.

    python benchmarks/realtime_rows.py [--rows 1 2 3 4] [--duration 20] [--json out.json]
                                       [--keep DIR] [--study-start]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import tempfile

from friction_arm.analysis.bag_analysis import analyze
from friction_arm.analysis.response import limit_cycle
from friction_arm.analysis.shooting import find_cycle
from friction_arm.experiment.config import load_config
from friction_arm.experiment.runner import run_experiment
from friction_arm.gap.runs import latency_ms, runs_from_bag
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.sampled import sampled_loop
import yaml

CONFIG = Path(__file__).resolve().parent.parent / 'config'


def row(number: int, folder: Path, duration: float, on_cycle: bool = True) -> dict:
    """Run reference row ``number`` in realtime for ``duration`` [s] in ``folder``; its figures."""
    doc = yaml.safe_load((CONFIG / f'reference_row{number}.yaml').read_text())
    doc.update(clock='realtime', duration=duration)
    if on_cycle:
        state = find_cycle(load_config_doc(doc, folder).settings.spec).state
        doc['initial_state'], doc['initial_estimate'] = state[:2].tolist(), state[2:].tolist()
    config = load_config_doc(doc, folder)
    bag = folder / f'row{number}'
    summary = run_experiment(config, bag, quiet=True, accept_late=True)
    segment = analyze(bag).as_dict()['segments'][0]
    measured, predicted = segment['measured'], segment['predicted']
    latency = latency_ms(runs_from_bag(bag))
    spec = ModelSpec(arm=config.plant_model, effects=config.effects).replace(
        transport_latency=latency['mean'] * 1e-3, latency_jitter=latency['spread'] * 1e-3)
    run = sampled_loop(spec, config.settings, config.initial_state, config.initial_estimate,
                       config.duration)
    simulated = limit_cycle((run.t, run.y), tail=segment['tail'],
                            tol=spec.effects.encoder_resolution)
    return {'row': number, 'realtime_kept': summary['realtime_kept'],
            'verdict': summary['verdict'], 'latency_ms': latency, 'measured': measured,
            'shooting': {k: predicted.get(k) for k in ('amplitude', 'period')},
            'relative_error': segment.get('relative_error'), 'sampled_with_latency': simulated}


def load_config_doc(doc: dict, folder: Path):
    """Return the experiment config of ``doc``, written to ``folder`` and loaded."""
    path = folder / 'config.yaml'
    path.write_text(yaml.safe_dump(doc))
    return load_config(path)


def _pct(value, reference) -> str:
    return '-' if value is None or reference is None else f'{(value / reference - 1):+.2%}'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rows', nargs='+', type=int, default=[1, 2, 3, 4])
    parser.add_argument('--json', metavar='FILE')
    parser.add_argument('--keep', metavar='DIR', help='keep the configs and bags here (new)')
    parser.add_argument('--study-start', action='store_true',
                        help="start from the configs' own states, not on the cycle")
    parser.add_argument('--duration', type=float, default=20.0,
                        help='s of each run (20: the settled half holds 5 to 12 periods)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=args.keep is None)
        results = [row(n, folder, args.duration, not args.study_start) for n in args.rows]
    print(f"{'row':>3} {'kept':>5} {'lat p50':>8} {'spread':>7} {'peak':>9} {'+-':>8} "
          f"{'shoot':>8} {'d peak':>7} {'period':>8} {'+-':>8} {'shoot':>8} {'d per.':>7} "
          f"{'sim peak':>9} {'d':>7} {'sim per.':>8} {'d':>7}")
    nan = float('nan')
    for r in results:
        m, s, sim = r['measured'] or {}, r['shooting'], r['sampled_with_latency'] or {}
        lat = r['latency_ms']
        print(f"{r['row']:>3} {str(r['realtime_kept']):>5} {lat['p50']:>7.3f}m "
              f"{lat['spread']:>6.3f}m {m.get('amplitude', nan):>9.5f} "
              f"{m.get('amplitude_spread', nan):>8.2g} {s['amplitude']:>8.5f} "
              f"{_pct(m.get('amplitude'), s['amplitude']):>7} "
              f"{m.get('period', nan):>8.4f} {m.get('period_spread', nan):>8.2g} "
              f"{s['period']:>8.4f} {_pct(m.get('period'), s['period']):>7} "
              f"{sim.get('amplitude', nan):>9.5f} "
              f"{_pct(sim.get('amplitude'), s['amplitude']):>7} "
              f"{sim.get('period', nan):>8.4f} {_pct(sim.get('period'), s['period']):>7}")
        if not r['realtime_kept']:
            print(f"    {r['verdict']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == '__main__':
    main()
