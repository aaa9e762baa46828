"""
Benchmark: one 30 s bag at 5 kHz explained by ``friction-arm explain-gap``, on 1 and 2 workers.

The bag holds a lockstep run of the loop (gains of r = 10, alpha = 1.2, from
x = [3.1, 0]) whose arm has hidden effects (default: two at once, an unbalance
of 0.15 N m at 0.4 rad and an amplifier saturating at 0.9 N m, so that no single
candidate fits and the pairs are fitted too). It is written by the bag writer
from the in-process sampled loop, which records what the plant and controller
nodes record, sample for sample
(test_gap::test_the_sampled_loop_is_the_experiment_sample_for_sample). Each
timing is the whole command, as a user runs it: reading the bag, starting
the embedded cluster, fitting every candidate of the library and then the
pairs, writing the JSON and the augmented model. Target: under 90 s on 2
workers of this 2-core machine.
Prints both wall times and their ratio (the speed-up of the second worker).

    python benchmarks/explain_gap.py [--duration S] [--effect NAME=VALUE ...]
"""

import argparse
import json
from pathlib import Path
import tempfile
import time

from friction_arm.bags import write_sampled_run
from friction_arm.cli import main as cli
from friction_arm.model.controller import ControllerSettings
from friction_arm.model.gains import gains_from_poles
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.sampled import sampled_loop
from friction_arm.sim.warmup import warm_up

POLES = ([-5.0, 8.660254], [-6.0, 10.392305])      # r = 10, alpha = 1.2


def record(folder: Path, duration: float, effects: dict) -> Path:
    """Write the bag of ``duration`` s with ``effects`` on the arm; return its folder."""
    spec = ModelSpec().replace(**effects)
    settings = ControllerSettings(gains=gains_from_poles(*POLES))
    run = sampled_loop(spec, settings, (3.1, 0.0), (3.0, 0.0), duration)
    return write_sampled_run(folder / 'bag', run, settings)


def explain(bag: Path, workers: int, out: Path) -> tuple[float, dict]:
    """Return (wall time [s], JSON) of explain-gap on ``bag`` with ``workers`` processes."""
    t0 = time.perf_counter()
    code = cli(['explain-gap', str(bag), '--workers', str(workers), '--json',
                str(out / f'gap{workers}.json'), '--augmented', str(out / f'model{workers}.yaml')])
    wall = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(code)
    return wall, json.loads((out / f'gap{workers}.json').read_text())


def _effect(text: str) -> tuple[str, float]:
    name, _, value = text.partition('=')
    return name, float(value)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--duration', type=float, default=30.0, help='bag length [s] (30)')
    parser.add_argument('--effect', type=_effect, nargs='+', metavar='NAME=VALUE',
                        default=[('gravity', 0.15), ('gravity_angle', 0.4),
                                 ('torque_saturation', 0.9)],
                        help='the hidden effects (gravity=0.15 gravity_angle=0.4 '
                             'torque_saturation=0.9)')
    args = parser.parse_args()
    warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        bag = record(folder, args.duration, dict(args.effect))
        print(f'bag of {args.duration:g} s at 5 kHz written in {time.perf_counter() - t0:.1f} s')
        times = {}
        for workers in (1, 2):
            wall, result = explain(bag, workers, folder)
            times[workers] = wall
            main_metric = result['main_metric']
            print(f"{workers} worker(s): {wall:.1f} s; {result['verdict']}, "
                  f"{result['missing_effect']} {result['effect_parameters']}, {main_metric} "
                  f"{result['gap_before'][main_metric]:.3g} -> "
                  f"{result['gap_after'][main_metric]:.3g}")
    print(f'speed-up of 2 workers over 1: {times[1] / times[2]:.2f}x (target: 2 workers under '
          '90 s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
