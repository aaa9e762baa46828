"""
Benchmark: peak memory of ``friction-arm simulate`` against the simulated time.

Case: the study's first gains (row 1), xi(0) = [3.1, 0, 3, 0], tolerance
1e-9, --t-end 40 s and 4000 s (or the times given). Each run is a fresh
Python process that runs the verb with --json (and --plot with ``--plot``)
and reports its own peak resident memory (``ru_maxrss``), so that imports
and numba's compiled kernels count in every run alike; a first run,
unmeasured, fills numba's cache, so that no measured run compiles. The
verb keeps a bounded record (the measured stretch, the plot's envelope,
counts), so the peak should not grow with --t-end. Reports; never fails on
the numbers.

    .venv/bin/python benchmarks/memory.py [--t-end S [S ...]] [--plot]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import subprocess
import sys
import tempfile

from friction_arm.model.params import ROW1_GAINS

T_ENDS = (40.0, 4000.0)
ROW1 = ('--gains', *(str(g) for g in (*ROW1_GAINS.N, *ROW1_GAINS.L)))
MARKER = 'peak-rss-bytes'
# runs the verb, then prints its own peak RSS (ru_maxrss: KiB on Linux, bytes on macOS)
CHILD = ('import resource, sys\n'
         'from friction_arm.cli import main\n'
         'code = main(sys.argv[1:])\n'
         "unit = 1 if sys.platform == 'darwin' else 1024\n"
         f"print('{MARKER}', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit)\n"
         'sys.exit(code)\n')


def peak_memory(t_end: float, *options: str) -> int:
    """
    Return the peak RSS [bytes] of a fresh process running ``simulate`` for row 1 over t_end s.

    ``options`` are added to the command line (e.g. --json FILE, --plot FILE);
    RuntimeError with the verb's message if it fails.
    """
    argv = [sys.executable, '-c', CHILD, 'simulate', *ROW1, '--t-end', repr(float(t_end)),
            '--no-progress', *options]
    result = subprocess.run(argv, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f'simulate --t-end {t_end:g} failed: {result.stderr.strip()}')
    line = next(line for line in result.stdout.splitlines() if line.startswith(MARKER))
    return int(line.split()[1])


def warm_up(*options: str) -> None:
    """Run the verb once with ``options``, unmeasured, so that numba's cache holds its kernels."""
    peak_memory(1.0, *options)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--t-end', type=float, nargs='+', default=list(T_ENDS), metavar='S',
                        help='simulated times [s] (40 4000)')
    parser.add_argument('--plot', action='store_true', help='write the plot too')
    args = parser.parse_args(argv)
    print(f'peak memory (RSS) of `friction-arm simulate` with the row 1 gains, tol 1e-9, '
          f"--json{' --plot' if args.plot else ''}, one fresh process per run")
    print(f"{'--t-end [s]':>12} {'peak [MB]':>10} {'vs first [MB]':>14}")
    first = None
    with tempfile.TemporaryDirectory() as folder:
        options = ['--json', str(Path(folder) / 'run.json')]
        if args.plot:
            options += ['--plot', str(Path(folder) / 'run.png')]
        warm_up(*options)
        for t_end in args.t_end:
            peak = peak_memory(t_end, *options) / 2**20
            first = peak if first is None else first
            print(f'{t_end:>12g} {peak:>10.1f} {peak - first:>+14.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
