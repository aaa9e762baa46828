"""The closed loop over DDS: plant and controller as separate processes.

1. lockstep at 5 kHz (the rig's rate): samples per second of wall time and the
   real-time factor (target: 5000 samples/s, i.e. factor 1, on a 2-core machine);
2. realtime at 1 kHz: the reply latency (sample published -> torque back at
   the plant) as percentiles, and how many samples were taken late.

Both nodes run as they do in an experiment (``python -m friction_arm.nodes.X``;
in lockstep they poll their input, see ``friction_arm.nodes.common.Inbox``); no
recorder runs, as the target is the loop itself. The numbers come from the
plant's ``stats_file``. ``--pin`` runs the plant on core 0 and the controller
on core 1 (``os.sched_setaffinity``), which makes the lockstep rate steadier from run to run.

    python benchmarks/loop_rate.py [--seconds 10] [--realtime-seconds 10] [--pin] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

from friction_arm.experiment.processes import NodeProcesses, ros_environment


def run_loop(mode: str, rate: float, seconds: float, domain: int, folder: Path,
             busy_poll: bool = True, pin: bool = False) -> dict:
    stats = folder / f'stats-{mode}.json'
    lockstep, poll = str(mode == 'lockstep').lower(), str(busy_poll).lower()
    nodes = NodeProcesses(folder, ros_environment(domain))
    try:
        controller = nodes.start('controller', '-p', f'sample_rate:={rate}',
                                 '-p', f'use_sim_time:={lockstep}', '-p', f'busy_poll:={poll}')
        plant = nodes.start('plant', '-p', f'clock_mode:={mode}', '-p', f'sample_rate:={rate}',
                            '-p', f'duration:={float(seconds)}', '-p', f'stats_file:={stats}',
                            '-p', f'busy_poll:={poll}')
        if pin:      # before the nodes start their threads, which inherit it
            os.sched_setaffinity(plant.pid, {0})
            os.sched_setaffinity(controller.pid, {1})
        plant.wait(120 + 20 * seconds)
    finally:
        nodes.stop_all(30.0)
    if plant.returncode != 0:
        raise RuntimeError(f"plant failed ({plant.returncode}): {nodes.log_tail('plant')}")
    return json.loads(stats.read_text())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='simulated seconds of the lockstep run (10)')
    parser.add_argument('--realtime-seconds', type=float, default=10.0,
                        help='wall seconds of the realtime run (10)')
    parser.add_argument('--no-busy-poll', action='store_true',
                        help='lockstep loops sleep in the executor instead of polling')
    parser.add_argument('--pin', action='store_true',
                        help='plant on core 0, controller on core 1')
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON')
    args = parser.parse_args(argv)
    domain = 1 + (os.getpid() * 13) % 200
    results = {'cpus': os.cpu_count(), 'domain_id': domain}
    with tempfile.TemporaryDirectory(prefix='loop-rate-') as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        lock = run_loop('lockstep', 5000.0, args.seconds, domain, folder,
                        busy_poll=not args.no_busy_poll, pin=args.pin)
        results['lockstep'] = lock
        rt = run_loop('realtime', 1000.0, args.realtime_seconds, domain, folder, pin=args.pin)
        results['realtime'] = rt
        results['benchmark_wall_time'] = time.perf_counter() - t0
    lat = rt.get('latency_us', {})
    lock_lat = lock.get('latency_us', {})
    print(f"machine: {results['cpus']} cores")
    print(f"lockstep 5 kHz, {args.seconds:g} s simulated: {lock['samples']} samples in "
          f"{lock['wall_time']:.2f} s = {lock['samples_per_second']:.0f} samples/s, "
          f"real-time factor {lock['real_time_factor']:.2f} (target 1.00); round trip p50 "
          f"{lock_lat.get('p50', float('nan')):.0f} us, p99 {lock_lat.get('p99', float('nan')):.0f} us")
    print(f"realtime 1 kHz, {args.realtime_seconds:g} s: {rt['samples']} samples, real-time "
          f"factor {rt['real_time_factor']:.3f}, {rt['late_samples']} taken late (> 1 sample), "
          f"{rt['replies']} replies")
    print('  reply latency [us]: ' + ', '.join(f'{k} {v:.0f}' for k, v in lat.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
