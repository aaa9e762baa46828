"""
``friction-arm simulate``: one exact simulation of the loop, measured and summarised.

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

from ..cli import add_model_options, CommandError, spec_from_args
from ..files import write_json
from ..model import loop
from ..model.params import ArmParams, ENCODER_RESOLUTION

CHUNK = 1.0             # simulated seconds per progress update
MEASURED = 200.0        # s: measured is the last half of the run, at most this (kept in full)
PLOT_INTERVALS = 500    # the plot's envelope of the run: intervals ~2 pixel columns wide
SAMPLE_RATE = 5000.0    # Hz: the rig's, for a model with effects that act per sample


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'simulate', help='simulate the loop exactly and measure the response',
        description='Event-driven simulation of arm, friction compensation and observer from '
                    'x(0), xhat(0); reports the final state, the switching events, the settled '
                    'limit cycle (peak of x1 and period) or the steady-state error, both about '
                    'the set point held at the end.')
    add_model_options(parser)
    parser.add_argument('--trajectory', metavar='FILE',
                        help='follow the reference of a trajectory file (YAML or CSV, rows '
                             '[t, position] or [t, position, velocity], t [s] from the start; '
                             'a time given twice is a step), starting from --setpoint')
    parser.add_argument('--x0', nargs=2, type=float, default=[3.1, 0.0], metavar=('X1', 'X2'),
                        help='initial arm angle [rad] and velocity [rad/s] (3.1 0)')
    parser.add_argument('--xhat0', nargs=2, type=float, default=[3.0, 0.0],
                        metavar=('XH1', 'XH2'), help='initial observer state (3 0)')
    parser.add_argument('--t-end', type=float, default=40.0, metavar='S',
                        help='simulated time [s] (40); the response is measured over its last '
                             f'half, at most {MEASURED:g} s')
    parser.add_argument('--tol', type=float, default=1e-9,
                        help='integration and event tolerance (1e-9)')
    parser.add_argument('--sample-rate', type=float, metavar='HZ',
                        help='simulate the sampled-data loop the nodes run (discrete '
                             'controller at HZ, encoder quantised) instead of the continuous '
                             f'one; implied at {SAMPLE_RATE:g} Hz by a model with effects '
                             'that act per sample (torque_delay, transport_latency, '
                             'latency_jitter, torque_saturation, '
                             "encoder_noise, an encoder_resolution other than the rig's)")
    parser.add_argument('--encoder-resolution', type=float, metavar='RAD',
                        help="sampled loop: the encoder quantum, the model's effect "
                             "encoder_resolution (default: the model's, "
                             f'{ENCODER_RESOLUTION:g} for the rig; 0: none)')
    parser.add_argument('--json', metavar='FILE', help='write the summary as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='plot the response')
    parser.add_argument('--no-progress', action='store_true',
                        help='no progress bar (it only shows on a terminal anyway)')
    parser.set_defaults(func=run)


# ---- checks shared by the simulation verbs --------------------------------

def check_output_path(path, figure: bool = False) -> Path | None:
    """Return ``path`` as a Path if it can be written (its folder exists), else CommandError."""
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
    """Raise CommandError if two output options name the same file."""
    given = [os.path.abspath(p) for p in paths if p is not None]
    if len(set(given)) != len(given):
        raise CommandError('the output files must differ')


def check_initial_state(x0, xhat0) -> np.ndarray:
    """Return xi0 = [x1, x2, xhat1, xhat2] from --x0 and --xhat0, all finite."""
    xi0 = np.array([*x0, *xhat0], dtype=float)
    if not np.all(np.isfinite(xi0)):
        raise CommandError(f'initial state must be finite, got --x0 {x0[0]:g} {x0[1]:g} '
                           f'--xhat0 {xhat0[0]:g} {xhat0[1]:g}')
    return xi0


def check_tolerance(tol: float) -> None:
    """Raise CommandError unless 0 < --tol < 1e-2 (the integrator's own range)."""
    if not (math.isfinite(tol) and 0 < tol < 1e-2):
        raise CommandError(f'--tol must be in (0, 1e-2), got {tol}')


def check_time_and_tol(t_end: float, tol: float, params: ArmParams) -> None:
    """
    Check --t-end and --tol; raise CommandError unless the run can be done.

    t_end > 0 finite; 0 < tol < eta (the stick band must be wider than the
    tolerance); time near t_end representable to tol
    (:func:`friction_arm.sim.hybrid.time_limit`).
    """
    from ..sim.hybrid import time_resolution_problem

    if not (math.isfinite(t_end) and t_end > 0):
        raise CommandError(f'--t-end must be a positive number of seconds, got {t_end:g}')
    if not (math.isfinite(tol) and 0 < tol < params.eta):
        raise CommandError(f'--tol must be in (0, eta = {params.eta:g}), got {tol:g}')
    problem = time_resolution_problem(t_end, tol)
    if problem:
        raise CommandError(f'--t-end {t_end:g} s at --tol {tol:g}: {problem}')


# ---- the verb ----------------------------------------------------------------

def measured_from(t_end: float) -> float:
    """Return the start [s] of the measured stretch: the run's last half, at most MEASURED s."""
    from ..analysis.response import DEFAULT_TAIL

    return t_end - min(DEFAULT_TAIL * t_end, MEASURED)


def simulate_with_progress(spec, xi0, t_end: float, tol: float, progress: bool = True,
                           reference=None):
    """
    Simulate over [0, t_end] s in CHUNK pieces, with a tqdm bar on stderr.

    ``reference``: the Reference followed (default: the spec's set point).

    The result is a :class:`friction_arm.sim.hybrid.Recording`: the last
    MEASURED s in full (the whole run if shorter), the envelope of the run
    over PLOT_INTERVALS intervals and the counts, so that memory does not
    grow with t_end. The bar shows only on a terminal (and never with
    progress=False).
    """
    from tqdm import tqdm

    from ..sim.hybrid import Recording, simulate_chunks

    record = Recording(0.0, t_end, window=MEASURED, intervals=PLOT_INTERVALS)
    with tqdm(total=t_end, unit='s', desc='simulating', file=sys.stderr,
              disable=None if progress else True,
              bar_format='{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s '
                         '[{elapsed}<{remaining}]') as bar:
        for part in simulate_chunks(spec, xi0, t_end, tol, CHUNK, reference):
            record.add(part)
            bar.update(part.t[-1] - part.t[0])
    return record


def _header(spec, xi0, t_end: float, reference) -> dict:
    """Return the part of a summary that says what was simulated."""
    return {
        'gains': {'N': list(spec.gains.N), 'L': list(spec.gains.L)},
        'controller_poles': list(spec.controller_poles),
        'observer_poles': list(spec.observer_poles),
        'model': spec.as_mapping(),
        'initial_state': xi0.tolist(),
        't_end': t_end,
        'reference': None if reference is None else {
            'starts': reference.starts.tolist(), 'coefficients': reference.coefficients.tolist()},
    }


def measured_setpoint(spec, reference, t_end: float) -> float | None:
    """
    Return the set point [rad] the measured stretch is held at, None if the reference moves in it.

    The stretch is the run's from measured_from(t_end) on; peaks and errors
    are measured about this set point (the spec's, without a reference).
    """
    if reference is None:
        return spec.setpoint
    start = measured_from(t_end)
    if np.any((reference.changes() > start) & (reference.changes() <= t_end)):
        return None
    y, v = reference.at(start)
    return y if v == 0.0 and reference.at(t_end) == (y, 0.0) else None


def _measurements(response, start: float, setpoint: float | None, **kw) -> dict:
    """Return the limit cycle and the steady-state error about ``setpoint`` (None: moving)."""
    from ..analysis.response import limit_cycle, steady_state_error

    if setpoint is None:
        return {'setpoint': None, 'limit_cycle': None, 'steady_state_error': None,
                'measured_from': start}
    return {'setpoint': setpoint,
            'limit_cycle': limit_cycle(response, start=start, setpoint=setpoint, **kw),
            'steady_state_error': steady_state_error(response, start=start, setpoint=setpoint,
                                                     **kw),
            'measured_from': start}


def summarise(spec, xi0, t_end, tol, record, wall_time=None, reference=None) -> dict:
    """
    Return the JSON summary of one simulation (measurements from analysis.response).

    ``record`` is what :func:`simulate_with_progress` returns; the counts
    cover the whole run, the measurements the stretch from measured_from(t_end)
    s, about the set point held over it (``setpoint``; None, and nothing
    measured, where the ``reference`` moves within it).
    """
    return {
        **_header(spec, xi0, t_end, reference),
        'tol': tol,
        'final_state': record.final_state.tolist(),
        'final_mode': loop.mode_name(record.mode),
        'events': record.n_events,
        'turning_points': record.n_extrema,
        'n_steps': record.n_steps,
        **_measurements(record.last_stretch(), measured_from(t_end),
                        measured_setpoint(spec, reference, t_end)),
        'wall_time_s': wall_time,
    }


def simulate_sampled(spec, xi0, t_end: float, rate: float, reference=None) -> tuple:
    """
    Run the sampled-data loop of ``spec`` (sim.sampled.sampled_loop) for t_end [s].

    The encoder quantises to the model's effect ``encoder_resolution``;
    ``reference``: the Reference followed (default: the spec's set point).

    Returns (summary dict, a response with t (n,), xi (n, 4) and the reference
    (n, 2) for the plot).
    """
    from types import SimpleNamespace

    from ..model.controller import ControllerSettings
    from ..sim.sampled import sampled_loop

    if not (math.isfinite(rate) and rate > 0):
        raise CommandError(f'--sample-rate must be a positive number of Hz, got {rate:g}')
    settings = ControllerSettings.of(spec, rate)
    start = time.perf_counter()
    run = sampled_loop(spec, settings, xi0[:2], xi0[2:], t_end, reference)
    resolution = spec.effects.encoder_resolution
    summary = {
        **_header(spec, xi0, t_end, reference),
        'sample_rate': rate, 'encoder_resolution': resolution, 'samples': int(run.t.size),
        'final_state': [*run.x[-1], *run.estimate[-1]],
        **_measurements((run.t, run.y), measured_from(t_end),
                        measured_setpoint(spec, reference, t_end), tol=max(resolution, 1e-9)),
        'wall_time_s': time.perf_counter() - start}
    return summary, SimpleNamespace(t=run.t, xi=np.column_stack([run.x, run.estimate]),
                                    reference=run.reference)


def describe(summary: dict) -> str:
    """Return a few lines for people."""
    x = summary['final_state']
    if 'sample_rate' in summary:
        head = (f"simulated {summary['t_end']:g} s of the sampled loop at "
                f"{summary['sample_rate']:g} Hz: {summary['samples']} samples, encoder "
                f"quantum {summary['encoder_resolution']:g} rad")
    else:
        head = (f"simulated {summary['t_end']:g} s at tol {summary['tol']:g}: "
                f"{summary['n_steps']} steps, {summary['events']} switching events")
    mode = f" ({summary['final_mode']})" if 'final_mode' in summary else ''
    lines = [head,
             f'final state x1 {x[0]:.6g} rad, x2 {x[1]:.3g} rad/s, xhat1 {x[2]:.6g} rad, '
             f'xhat2 {x[3]:.3g} rad/s{mode}']
    cycle, setpoint = summary['limit_cycle'], summary['setpoint']
    about = '' if setpoint in (None, 0.0) else f' about the set point {setpoint:g} rad'
    if setpoint is None:
        lines.append('the reference moves in the measured stretch (its last half): nothing '
                     'measured (hold it longer, or a longer --t-end)')
    elif cycle is not None:
        lines.append(f"limit cycle: peak x1 {cycle['amplitude']:.6g} rad{about}, "
                     f"period {cycle['period']:.6g} s")
    elif summary['steady_state_error'] is not None:
        lines.append(f'no limit cycle; settled with steady-state error '
                     f"{summary['steady_state_error']:.3g} rad{about}")
    else:
        lines.append('no settled limit cycle and not at rest yet (try a longer --t-end)')
    return '\n'.join(lines)


def plot(spec, response, summary: dict, path, reference=None) -> None:
    """
    Plot ``response`` (t, xi) to ``path``, titled with the summary's poles.

    A continuous run is passed as the envelope of its Recording
    (:meth:`~friction_arm.sim.hybrid.Recording.overview`), in full over the
    last period of the measured cycle, which the plot highlights; the
    ``reference`` followed is drawn with the angle.
    """
    from ..plots import plot_response

    c, o = summary['controller_poles'], summary['observer_poles']
    cycle = summary['limit_cycle']
    plot_response(response, path, spec=spec, cycle=cycle, reference=reference,
                  title=f'controller poles {c[0]:.4g} +- {abs(c[1]):.4g}i, observer poles '
                        f'{o[0]:.4g} +- {abs(o[1]):.4g}i')


def run(args) -> int:
    from ..model.reference import load_trajectory

    spec = spec_from_args(args)
    if args.encoder_resolution is not None:
        spec = spec.replace(encoder_resolution=args.encoder_resolution)
    xi0 = check_initial_state(args.x0, args.xhat0)
    check_time_and_tol(args.t_end, args.tol, spec.arm)
    reference = (None if args.trajectory is None
                 else load_trajectory(args.trajectory, setpoint=spec.setpoint))
    json_path = check_output_path(args.json)
    plot_path = check_output_path(args.plot, figure=True)
    check_distinct(json_path, plot_path)

    rate = args.sample_rate
    if rate is None and spec.sampled_effects:
        rate = SAMPLE_RATE
    if rate is not None:
        summary, response = simulate_sampled(spec, xi0, args.t_end, rate, reference)
    else:
        start = time.perf_counter()
        record = simulate_with_progress(spec, xi0, args.t_end, args.tol,
                                        progress=not args.no_progress, reference=reference)
        summary = summarise(spec, xi0, args.t_end, args.tol, record, time.perf_counter() - start,
                            reference)
        cycle = summary['limit_cycle']
        response = record.overview(full=cycle['period'] if cycle else 0.0)
    print(describe(summary))
    if plot_path is not None:
        plot(spec, response, summary, plot_path, reference)
        print(f'wrote {plot_path}')
    if json_path is not None:
        write_json(json_path, summary)
        print(f'wrote {json_path}')
    return 0
