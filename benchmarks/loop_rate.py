"""
The closed loop over DDS: plant, controller (and recorder) as separate processes.

1. lockstep at 5 kHz (the rig's rate): samples per second of wall time and the
   real-time factor (target: 5000 samples/s, i.e. factor 1, on a 2-core machine),
   the loop alone and as in an experiment, with the recorder writing the bag;
   for the latter, whether the bag holds every sample, torque and estimate
   once, at its sample's time; and the same with the analyzer watching the
   encoder (started ANALYZER_WARM_UP s before the plant, so that its start-up,
   the loading of its kernels, is not counted: the watch's cost alone), and
   what it detected (the plant's default run is row 1 from the study's start,
   whose cycle settles by 7 s: ``--seconds 14`` shows the detection at 5 kHz);
2. realtime at 1 kHz: the reply latency (sample published -> torque back at
   the plant) as percentiles, and how many samples were taken late.

The nodes run as they do in an experiment (``python -m friction_arm.nodes.X``;
in lockstep the plant and the controller poll their input, see
``friction_arm.nodes.common.Inbox``). The numbers come from the plant's
``stats_file``. As in an experiment, the plant and the controller run on a
core each (``friction_arm.experiment.processes.loop_cores``; the recorder is
left to the scheduler); ``--no-pin`` leaves all to the scheduler, for the
comparison. The machine may be busy with other
work: each lockstep run reports how many cores other processes kept busy
meanwhile (from ``/proc``), and ``--repeat`` runs each lockstep case several
times, alternately. A benchmark reports; it never fails on a timing.

    python benchmarks/loop_rate.py [--seconds 10] [--realtime-seconds 10] [--repeat 3]
                                   [--no-pin] [--no-recorder] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time

from friction_arm.experiment.processes import loop_cores, NodeProcesses, ros_environment
import numpy as np

POLL = 0.05                 # s between looks at the running plant
ANALYZER_WARM_UP = 8.0      # s the analyzer is given to start before the plant


def _cpu_seconds(pid: int) -> float:
    """Return the CPU time [s] process ``pid`` has used so far (0 once it is gone)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _tree_cpu_seconds(pid: int) -> float:
    """Return the CPU time [s] process ``pid`` and its live descendants have used so far."""
    parents = {}
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            parents[int(stat.parent.name)] = int(stat.read_text().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
    tree, grown = {pid}, True
    while grown:
        more = {p for p, parent in parents.items() if parent in tree} - tree
        tree |= more
        grown = bool(more)
    return sum(_cpu_seconds(p) for p in tree)


def _busy_seconds() -> float:
    """Return the CPU time [s] all cores of the machine have been busy (not idle) so far."""
    ticks = [int(v) for v in Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]]
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf('SC_CLK_TCK')


class OtherLoad:
    """The cores [1] that processes other than ``pids`` kept busy between start() and stop()."""

    def __init__(self, pids):
        self.pids = list(pids)
        self.ours = dict.fromkeys(self.pids, 0.0)

    def sample(self) -> None:
        """Note the CPU time of our processes while they run (an exited one reads 0)."""
        for pid in self.pids:
            self.ours[pid] = max(self.ours[pid], _cpu_seconds(pid))

    def start(self) -> None:
        self.sample()
        self.t0, self.busy0, self.ours0 = time.monotonic(), _busy_seconds(), dict(self.ours)

    def stop(self) -> float | None:
        """Return the mean number of cores others used, None where /proc tells nothing."""
        wall = time.monotonic() - self.t0
        ours = sum(self.ours.values()) - sum(self.ours0.values())
        return max(0.0, (_busy_seconds() - self.busy0 - ours) / wall) if wall > 0 else None


def check_bag(bag: Path, n: int, rate: float) -> dict:
    """
    Return what the bag of a lockstep run of n samples at ``rate`` [Hz] holds.

    The counts of the samples, torques and estimates (n each when none is
    lost), the duplicates, and whether each topic's times are those of its
    samples, in order (``in_order``).
    """
    from friction_arm.bags import contract, read_bag

    data = read_bag(bag)
    t = np.arange(n) / rate
    in_order = (data.t.size == n and data.torque_t.size == n and data.estimate_t.size == n
                and bool(np.all(np.abs(data.t - t) < 1e-9))
                and bool(np.all(data.torque_t == data.t))
                and bool(np.all(data.estimate_t == data.t)))
    return {'complete': data.complete, 'expected': n,
            'samples': data.counts.get(contract.JOINT_STATES, 0),
            'torques': data.counts.get(contract.COMMAND, 0),
            'estimates': data.counts.get(contract.ESTIMATE, 0),
            'duplicates': data.duplicates, 'in_order': in_order}


def run_loop(mode: str, rate: float, seconds: float, domain: int, folder: Path,
             busy_poll: bool = True, pin: bool = True, record: bool = False,
             watch: bool = False) -> dict:
    """
    Run plant and controller (the recorder if ``record``, the analyzer's watch if ``watch``).

    Return the plant's stats.
    Added: ``other_cores`` (see :class:`OtherLoad`), ``cpu_seconds`` (of each node and
    its worker processes, up to the plant's end) and, if recorded, ``bag`` (:func:`check_bag`).
    """
    run = folder / f'{mode}-{len(list(folder.iterdir()))}'
    run.mkdir()
    stats, bag = run / 'stats.json', run / 'bag'
    lockstep, poll = str(mode == 'lockstep').lower(), str(busy_poll).lower()
    nodes = NodeProcesses(run, ros_environment(domain), loop_cores() if pin else None)
    try:
        if record:
            nodes.start('recorder', '-p', f'bag:={bag}')
        nodes.start('controller', '-p', f'sample_rate:={rate}',
                    '-p', f'use_sim_time:={lockstep}', '-p', f'busy_poll:={poll}')
        if watch:
            nodes.start('analyzer')                  # wall clock, as in an experiment
            time.sleep(ANALYZER_WARM_UP)
        plant = nodes.start('plant', '-p', f'clock_mode:={mode}', '-p', f'sample_rate:={rate}',
                            '-p', f'duration:={float(seconds)}', '-p', f'stats_file:={stats}',
                            '-p', f'busy_poll:={poll}',
                            '-p', f'wait_subscribers:={1 + record + watch}')
        load = OtherLoad(p.pid for p in nodes.procs.values())
        load.start()
        deadline = time.monotonic() + 120 + 20 * seconds
        while plant.poll() is None and time.monotonic() < deadline:
            load.sample()
            time.sleep(POLL)
        other = load.stop()
        cpu = {name: _tree_cpu_seconds(proc.pid) for name, proc in nodes.procs.items()}
    finally:
        nodes.stop_all(60.0)          # the last started first: the recorder closes its bag last
    if plant.returncode != 0:
        raise RuntimeError(f"plant failed ({plant.returncode}): {nodes.log_tail('plant')}")
    result = {**json.loads(stats.read_text()), 'other_cores': other, 'cpu_seconds': cpu}
    if record:
        result['bag'] = check_bag(bag, round(seconds * rate) + 1, rate)
    if watch:
        from friction_arm.bags import read_bag

        result['events'] = [{'t': e.t, **e.doc} for e in read_bag(bag).events]
    return result


def _lockstep_line(res: dict) -> str:
    lat = res.get('latency_us', {})
    line = (f"{res['samples_per_second']:.0f} samples/s (real-time factor "
            f"{res['real_time_factor']:.2f}), round trip p50 {lat.get('p50', float('nan')):.0f} "
            f"us, p99 {lat.get('p99', float('nan')):.0f} us")
    if 'bag' in res:
        bag = res['bag']
        whole = all(bag[k] == bag['expected'] for k in ('samples', 'torques', 'estimates'))
        line += (f"; bag: {bag['samples']}/{bag['torques']}/{bag['estimates']} of "
                 f"{bag['expected']} samples/torques/estimates"
                 f"{'' if whole else ' (MESSAGES LOST)'}, "
                 f"{'in order' if bag['in_order'] else 'NOT IN ORDER'}")
    other = res['other_cores']
    cpu = ', '.join(f'{name} {sec:.1f}' for name, sec in res['cpu_seconds'].items())
    return line + ('' if other is None else f'; other processes: {other:.2f} cores') + \
        f'; CPU s: {cpu}'


def _summary(runs: list) -> str:
    rates = [r['samples_per_second'] for r in runs]
    return (f'median {statistics.median(rates):.0f}, range {min(rates):.0f}-{max(rates):.0f} '
            f'samples/s over {len(rates)} run(s)')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='simulated seconds of each lockstep run (10)')
    parser.add_argument('--realtime-seconds', type=float, default=10.0,
                        help='wall seconds of the realtime run (10)')
    parser.add_argument('--repeat', type=int, default=1,
                        help='lockstep runs of each case, alternately (1)')
    parser.add_argument('--no-recorder', action='store_true',
                        help='lockstep without the recorder only')
    parser.add_argument('--no-busy-poll', action='store_true',
                        help='lockstep loops sleep in the executor instead of polling')
    parser.add_argument('--no-pin', action='store_true',
                        help='leave plant and controller to the scheduler (an experiment pins '
                             'them to a core each)')
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON')
    args = parser.parse_args(argv)
    domain = 1 + (os.getpid() * 13) % 200
    cases = {'lockstep': (False, False)} if args.no_recorder else {  # (record, watch)
        'lockstep': (False, False), 'lockstep_recorded': (True, False),
        'lockstep_watched': (True, True)}
    results = {'cpus': os.cpu_count(), 'domain_id': domain, 'pin': not args.no_pin,
               **{case: [] for case in cases}}
    with tempfile.TemporaryDirectory(prefix='loop-rate-') as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        for _ in range(args.repeat):
            for case, (record, watch) in cases.items():
                results[case].append(run_loop('lockstep', 5000.0, args.seconds, domain, folder,
                                              busy_poll=not args.no_busy_poll, pin=not args.no_pin,
                                              record=record, watch=watch))
        rt = run_loop('realtime', 1000.0, args.realtime_seconds, domain, folder,
                      pin=not args.no_pin)
        results['realtime'] = rt
        results['benchmark_wall_time'] = time.perf_counter() - t0
    print(f"machine: {results['cpus']} cores{', plant and controller pinned' * (not args.no_pin)}")
    titles = {'lockstep': 'the loop alone', 'lockstep_recorded': 'with the recorder',
              'lockstep_watched': "with the recorder and the analyzer's watch"}
    for case in cases:
        print(f'lockstep 5 kHz, {args.seconds:g} s simulated, {titles[case]}: '
              f'{_summary(results[case])}')
        for i, res in enumerate(results[case], 1):
            print(f'  run {i}: {_lockstep_line(res)}')
            for e in res.get('events', []):
                print(f"    analyzer: {e['event']} at {e['t']:.3f} s" + (
                    f", peak {e['peak']:.5g} rad, period {e['period']:.5g} s"
                    if e['event'] == 'detected' else ''))
    if 'lockstep_watched' in results:
        ratio = (statistics.median(r['samples_per_second'] for r in results['lockstep_watched'])
                 / statistics.median(r['samples_per_second']
                                     for r in results['lockstep_recorded']))
        results['watched_over_recorded'] = ratio
        print(f'watched / recorded (medians): {ratio:.3f} (target: >= 0.95)')
    lat = rt.get('latency_us', {})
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
