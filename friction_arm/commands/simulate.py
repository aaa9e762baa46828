"""``friction-arm simulate``: one exact simulation of the loop, measured and summarised.

Also home of the checks the other simulation verbs share: output paths,
time spans and tolerances are validated here before anything is computed.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import sys
import time

import numpy as np

from ..cli import add_model_options, CommandError, spec_from_args, write_json
from ..model import loop
from ..model.params import ArmParams

CHUNK = 1.0     # simulated seconds per progress update


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'simulate', help='simulate the loop exactly and measure the response',
        description='Event-driven simulation of arm, friction compensation and observer from '
                    'x(0), xhat(0); reports the final state, the switching events, the settled '
                    'limit cycle (peak of x1 and period) or the steady-state error.')
    add_model_options(parser)
    parser.add_argument('--x0', nargs=2, type=float, default=[3.1, 0.0], metavar=('X1', 'X2'),
                        help='initial arm angle [rad] and velocity [rad/s] (3.1 0)')
    parser.add_argument('--xhat0', nargs=2, type=float, default=[3.0, 0.0],
                        metavar=('XH1', 'XH2'), help='initial observer state (3 0)')
    parser.add_argument('--t-end', type=float, default=40.0, metavar='S',
                        help='simulated time [s] (40)')
    parser.add_argument('--tol', type=float, default=1e-9,
                        help='integration and event tolerance (1e-9)')
    parser.add_argument('--json', metavar='FILE', help='write the summary as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='plot the response')
    parser.add_argument('--no-progress', action='store_true',
                        help='no progress bar (it only shows on a terminal anyway)')
    parser.set_defaults(func=run)


# ---- checks shared by the simulation verbs --------------------------------

def check_output_path(path, figure: bool = False) -> Path | None:
    """``path`` as a Path if it can be written (folder exists, not a folder itself), else CommandError."""
    if path is None:
        return None
    path = Path(path)
    if path.is_dir():
        raise CommandError(f'cannot write {path}: it is a folder')
    if not path.absolute().parent.is_dir():
        raise CommandError(f'cannot write {path}: folder {path.absolute().parent} does not exist')
    if figure:
        from ..plots import figure_format
        try:
            figure_format(path)
        except ValueError as err:
            raise CommandError(str(err)) from None
    return path


def check_distinct(*paths) -> None:
    """CommandError if two output options name the same file."""
    given = [os.path.abspath(p) for p in paths if p is not None]
    if len(set(given)) != len(given):
        raise CommandError('the output files must differ')


def check_initial_state(x0, xhat0) -> np.ndarray:
    """xi0 = [x1, x2, xhat1, xhat2] from --x0 and --xhat0, all finite."""
    xi0 = np.array([*x0, *xhat0], dtype=float)
    if not np.all(np.isfinite(xi0)):
        raise CommandError(f'initial state must be finite, got --x0 {x0[0]:g} {x0[1]:g} '
                           f'--xhat0 {xhat0[0]:g} {xhat0[1]:g}')
    return xi0


def check_time_and_tol(t_end: float, tol: float, params: ArmParams) -> None:
    """t_end > 0 finite; 0 < tol < eta (the stick band must be wider than the tolerance)."""
    if not (math.isfinite(t_end) and t_end > 0):
        raise CommandError(f'--t-end must be a positive number of seconds, got {t_end:g}')
    if not (math.isfinite(tol) and 0 < tol < params.eta):
        raise CommandError(f'--tol must be in (0, eta = {params.eta:g}), got {tol:g}')


# ---- the verb ----------------------------------------------------------------

def simulate_with_progress(spec, xi0, t_end: float, tol: float,
                           progress: bool = True):
    """hybrid.simulate over [0, t_end] in CHUNK pieces, with a tqdm bar on stderr.

    Each piece continues from the previous one's final state, time and mode.
    The bar shows only on a terminal (and never with progress=False).
    """
    from tqdm import tqdm

    from ..sim.hybrid import concatenate, simulate

    parts = []
    state, mode, t = xi0, None, 0.0
    with tqdm(total=t_end, unit='s', desc='simulating', file=sys.stderr,
              disable=None if progress else True,
              bar_format='{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s '
                         '[{elapsed}<{remaining}]') as bar:
        while t < t_end:
            t_next = min(t + CHUNK, t_end)
            part = simulate(spec, state, t_next, tol, t0=t, mode=mode)
            parts.append(part)
            state, mode = part.final_state, part.mode
            bar.update(t_next - t)
            t = t_next
    return concatenate(parts)


def summarise(spec, xi0, t_end, tol, traj, wall_time=None) -> dict:
    """The JSON summary of one simulation (measurements from analysis.response)."""
    from ..analysis.response import limit_cycle, steady_state_error

    return {
        'gains': {'N': list(spec.gains.N), 'L': list(spec.gains.L)},
        'controller_poles': list(spec.controller_poles),
        'observer_poles': list(spec.observer_poles),
        'model': spec.as_mapping(),
        'initial_state': xi0.tolist(),
        't_end': t_end,
        'tol': tol,
        'final_state': traj.final_state.tolist(),
        'final_mode': loop.mode_name(traj.mode),
        'events': len(traj.events),
        'turning_points': int(traj.extrema_t.size),
        'n_steps': traj.n_steps,
        'limit_cycle': limit_cycle(traj),
        'steady_state_error': steady_state_error(traj),
        'wall_time_s': wall_time,
    }


def describe(summary: dict) -> str:
    """A few lines for people."""
    x = summary['final_state']
    lines = [f"simulated {summary['t_end']:g} s at tol {summary['tol']:g}: "
             f"{summary['n_steps']} steps, {summary['events']} switching events",
             f'final state x1 {x[0]:.6g} rad, x2 {x[1]:.3g} rad/s, xhat1 {x[2]:.6g} rad, '
             f"xhat2 {x[3]:.3g} rad/s ({summary['final_mode']})"]
    cycle = summary['limit_cycle']
    if cycle is not None:
        lines.append(f"limit cycle: peak x1 {cycle['amplitude']:.6g} rad, "
                     f"period {cycle['period']:.6g} s")
    elif summary['steady_state_error'] is not None:
        lines.append(f'no limit cycle; settled with steady-state error '
                     f"{summary['steady_state_error']:.3g} rad")
    else:
        lines.append('no settled limit cycle and not at rest yet (try a longer --t-end)')
    return '\n'.join(lines)


def run(args) -> int:
    spec = spec_from_args(args)
    xi0 = check_initial_state(args.x0, args.xhat0)
    check_time_and_tol(args.t_end, args.tol, spec.arm)
    json_path = check_output_path(args.json)
    plot_path = check_output_path(args.plot, figure=True)
    check_distinct(json_path, plot_path)

    start = time.perf_counter()
    traj = simulate_with_progress(spec, xi0, args.t_end, args.tol,
                                  progress=not args.no_progress)
    summary = summarise(spec, xi0, args.t_end, args.tol, traj, time.perf_counter() - start)
    print(describe(summary))
    if plot_path is not None:
        from ..plots import plot_response
        c, o = summary['controller_poles'], summary['observer_poles']
        plot_response(traj, plot_path, spec=spec, cycle=summary['limit_cycle'],
                      title=f'controller poles {c[0]:.4g} +- {abs(c[1]):.4g}i, observer poles '
                            f'{o[0]:.4g} +- {abs(o[1]):.4g}i')
        print(f'wrote {plot_path}')
    if json_path is not None:
        write_json(json_path, summary)
        print(f'wrote {json_path}')
    return 0
