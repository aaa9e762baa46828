"""
Benchmark: what the compiled kernels cost on a fresh machine, kernel by kernel.

Each kernel the package compiles is called once in a fresh interpreter whose
numba cache folder is empty (the first call on a fresh install: it compiles,
``cold``), then a second time in that interpreter (``warm``: the run time of
the call alone), then once more in a second fresh interpreter that finds the
cache the first one wrote (``cached``: a later start of a command, the
kernel loaded from disk). The calls run in the order of :data:`KERNELS`,
which is the order a user meets them (``simulate`` first), so a kernel's cold
time is what it adds to those before it; the total is the compile budget of
the whole package. With ``--alone`` every kernel is also compiled in an
interpreter of its own with an empty cache (what one command that needs only
that kernel pays). The last rows time the README's first ``friction-arm
simulate`` as a command, with an empty cache and then with the full one.

    .venv/bin/python benchmarks/cold_start.py [--alone] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

# the README's first simulate (section "The friction-arm command": row 1 from the study's start)
SIMULATE = ['simulate', '--controller-poles', '-2.519', '1.911', '--observer-poles', '-2.519',
            '1.198', '--t-end', '40']

SETUP = """
import numpy as np
from friction_arm.model import friction, layout, loop, lugre
from friction_arm.model.spec import ModelSpec
from friction_arm.sim import integrator
from friction_arm.sim.hybrid import flow, simulate
from friction_arm.sim.replay import replay
from friction_arm.sim.sampled import LugreStepper, PlantStepper
spec = ModelSpec()
heavy = spec.replace(gravity=0.02, coulomb_negative=0.01)
lugre_arm = spec.replace(bristle_stiffness=1e3)
xi = np.array([3.1, 0.0, 3.0, 0.0])
p = spec.kernel_parameters
"""

# name -> one call that needs the kernel (and nothing compiled after it in this list)
KERNELS = {
    'friction law (switch_friction)': 'friction.switch_friction(0.1, 0.0, spec.arm.as_array(), 0)',
    'loop mode (mode_at)': 'loop.mode_at(0.0, xi, p)',
    'loop simulate (state only)': 'simulate(spec, xi, 1.0)',
    'loop flow with Jacobian': 'flow(spec, xi, 1.0)',
    'loop with effects (Jacobian)': 'flow(heavy, xi, 1.0)',
    'loop field (shooting)': 'loop.field(0, 0.0, xi, p, np.empty(4))',
    'loop command (plots)': 'loop.command(0.0, xi, p)',
    'plant stepper': 'PlantStepper(spec, (0.1, 0.0)).step(0.1, 2e-4)',
    'LuGre stepper': 'LugreStepper(lugre_arm, (0.1, 0.0)).step(0.1, 2e-4)',
    'replay (switch law)': 'replay(spec, [0.1] * 4, 2e-4, [0], [[0.1, 0.0]], [3])',
    'replay (LuGre)': 'replay(lugre_arm, [0.1] * 4, 2e-4, [0], [[0.1, 0.0]], [3])',
    'bristle deflection (gap)': ('lugre.deflection_along(np.zeros(3), np.ones(3), 2e-4, '
                                 'lugre_arm.kernel_parameters, np.empty(3))'),
}

TIMER = """
import json, sys, time
t0 = time.perf_counter()
exec(compile({setup!r}, 'setup', 'exec'))
setup = time.perf_counter() - t0
rows = {{}}
for name, call in {calls!r}.items():
    t0 = time.perf_counter(); eval(call); first = time.perf_counter() - t0
    t0 = time.perf_counter(); eval(call); second = time.perf_counter() - t0
    rows[name] = [first, second]
print(json.dumps({{'setup': setup, 'rows': rows}}))
"""


def environment(cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != 'FRICTION_ARM_NUMBA_CACHE_DIR'}
    env['NUMBA_CACHE_DIR'] = str(cache)
    return env


def timed_calls(calls: dict, cache: Path) -> dict:
    """Run ``calls`` in a fresh interpreter on ``cache``: {'setup': s, 'rows': {name: [s, s]}}."""
    code = TIMER.format(setup=SETUP, calls=calls)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=environment(cache), check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def timed_command(args: list[str], cache: Path) -> float:
    """Wall time [s] of ``friction-arm ARGS`` from being started to its exit, on ``cache``."""
    exe = Path(sys.executable).with_name('friction-arm')
    t0 = time.perf_counter()
    subprocess.run([str(exe), *args], capture_output=True, env=environment(cache), check=True,
                   cwd=tempfile.gettempdir())
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--alone', action='store_true',
                        help='also compile each kernel alone, with an empty cache of its own')
    parser.add_argument('--json', type=Path, help='write the figures to this file')
    args = parser.parse_args()

    root = Path(tempfile.mkdtemp(prefix='friction-arm-cold-'))
    try:
        cold = timed_calls(KERNELS, root / 'sequence')
        cached = timed_calls(KERNELS, root / 'sequence')
        alone = ({name: timed_calls({name: call}, root / f'alone-{i}')['rows'][name][0]
                  for i, (name, call) in enumerate(KERNELS.items())} if args.alone else {})
        command_cold = timed_command(SIMULATE, root / 'command')
        command_cached = timed_command(SIMULATE, root / 'command')
    finally:
        shutil.rmtree(root, ignore_errors=True)

    width = max(map(len, KERNELS))
    header = f"{'kernel':<{width}}  {'cold [s]':>9}  {'warm [ms]':>10}  {'cached [ms]':>11}"
    if alone:
        header += f"  {'alone [s]':>9}"
    print(header)
    for name in KERNELS:
        first, second = cold['rows'][name]
        line = f'{name:<{width}}  {first:9.2f}  {1e3 * second:10.3f}  ' \
               f'{1e3 * cached["rows"][name][0]:11.3f}'
        if alone:
            line += f'  {alone[name]:9.2f}'
        print(line)
    total = sum(first for first, _ in cold['rows'].values())
    total_cached = sum(first for first, _ in cached['rows'].values())
    print(f"{'all kernels':<{width}}  {total:9.2f}  {'':>10}  {1e3 * total_cached:11.3f}")
    print(f"imports: {cold['setup']:.2f} s (empty cache), {cached['setup']:.2f} s (full cache)")
    print(f"friction-arm {' '.join(SIMULATE)}: {command_cold:.1f} s with an empty cache, "
          f'{command_cached:.1f} s with the full cache')
    if args.json:
        args.json.write_text(json.dumps({
            'cold': cold, 'cached': cached, 'alone': alone, 'total_cold': total,
            'command': {'args': SIMULATE, 'cold': command_cold, 'cached': command_cached},
        }, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
