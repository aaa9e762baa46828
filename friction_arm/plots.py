"""
Figures of the project, drawn with matplotlib's object API (no pyplot state).

Layout of this module: shared helpers first (saving, derived signals, axes
decorations), then one ``plot_*`` function per figure, each taking the data
and a target path and returning the path written. Every figure is written
atomically by :func:`save_figure`. Add new figures below the existing ones.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from .analysis import response
from .analysis.equilibria import stick_band
from .files import atomic_output
from .model import friction

FORMATS = ('png', 'pdf', 'svg')
CYCLE_STYLE = {'color': 'tab:red', 'lw': 2.0, 'zorder': 3}
SHADE_STYLE = {'color': 'tab:red', 'alpha': 0.08, 'lw': 0}


# ---- helpers -------------------------------------------------------------

def figure_format(path) -> str:
    """Return the image format of ``path`` from its suffix; ValueError unless one of FORMATS."""
    suffix = Path(path).suffix.lower().lstrip('.')
    if suffix not in FORMATS:
        raise ValueError(f"figure file must end in one of {', '.join('.' + f for f in FORMATS)}, "
                         f'got {str(path)!r}')
    return suffix


def save_figure(fig: Figure, path) -> Path:
    """Write ``fig`` to ``path`` atomically (through a temporary file beside it)."""
    fmt = figure_format(path)
    FigureCanvasAgg(fig)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=120)
    return Path(path)


def control_torque(t, xi: np.ndarray, spec, reference=None) -> np.ndarray:
    """
    Return the command u = ubar + fhat [N m] of ``spec`` at times t (n,) and states xi (n, 4).

    ``reference``: the Reference the loop followed (default: the spec's set point).
    """
    from .model import layout, loop

    p = spec.kernel_parameters
    out = []
    for time, row in zip(np.asarray(t, dtype=float), np.asarray(xi, dtype=float)):
        if reference is not None:
            _, _, start, coefficients = next(reference.pieces(time, time))
            out.append(loop.command(time, row, layout.with_piece(p, start, coefficients)))
        else:
            out.append(loop.command(time, row, p))
    return np.array(out)


def _torque_curve(t, xi, spec, reference=None):
    """
    Return (t, u) of the command at the samples t (n,), xi (n, 4) [s, N m].

    Where a piece of ``reference`` starts between two samples, the command just
    before and just after it is added at that time (the state interpolated
    there), so that a step of the reference shows as one.
    """
    if reference is None:
        return t, control_torque(t, xi, spec)
    knots = reference.changes()
    knots = knots[(knots > t[0]) & (knots < t[-1])]
    at = np.column_stack([np.interp(knots, t, column) for column in xi.T]) \
        if knots.size else np.zeros((0, 4))
    times = np.concatenate((t, np.nextafter(knots, -np.inf), knots))
    states = np.concatenate((xi, at, at))
    order = np.argsort(times, kind='stable')
    return times[order], control_torque(times[order], states[order], spec, reference)


def _reference_curve(reference, t0: float, t1: float, points: int = 400):
    """Return (t, y_d) of a Reference over [t0, t1] [s], each piece drawn on its own (steps)."""
    times, values = [], []
    for a, b, _, _ in reference.pieces(t0, t1):
        t = np.linspace(a, b, max(2, int(points * (b - a) / max(t1 - t0, 1e-12))))
        times.append(t)
        values.append(reference.values(np.minimum(t, np.nextafter(b, a)) if b < t1 else t)[0])
    return np.concatenate(times), np.concatenate(values)


def _last_period(traj, cycle) -> np.ndarray:
    """Boolean mask of the samples in the last period of a settled cycle (all False if none)."""
    if cycle is None:
        return np.zeros(traj.t.size, dtype=bool)
    return traj.t >= traj.t[-1] - cycle['period']


def _shade_period(ax, traj, cycle) -> None:
    if cycle is not None:
        ax.axvspan(traj.t[-1] - cycle['period'], traj.t[-1], **SHADE_STYLE)


def _zoom_to(ax, x, y, margin: float = 0.35) -> None:
    """Limit ax to the range of (x, y) plus a margin (fraction of the range) on each side."""
    for setter, values in ((ax.set_xlim, x), (ax.set_ylim, y)):
        lo, hi = float(values.min()), float(values.max())
        pad = margin * (hi - lo) or 1e-9
        setter(lo - pad, hi + pad)


def _cycle_label(cycle) -> str:
    if cycle is None:
        return 'no limit cycle'
    return f"limit cycle: peak {cycle['amplitude']:.4f} rad, period {cycle['period']:.4f} s"


# ---- figures -------------------------------------------------------------

def plot_response(traj, path, title: str | None = None, spec=None,
                  cycle: dict | None = None, reference=None) -> Path:
    """
    Plot the time series of x1, xhat1, x2, xhat2 and the phase plane.

    The torque u of ModelSpec ``spec`` is plotted too when ``spec`` is given,
    and the reference y_d when ``reference`` (a Reference) is. The last period
    of the settled limit cycle (``cycle``, measured with
    :func:`friction_arm.analysis.response.limit_cycle` when not given) is
    highlighted.
    """
    if cycle is None:
        cycle = response.limit_cycle(traj)
    rows = 3 if spec is not None else 2
    fig = Figure(figsize=(13, 2.6 * rows + 0.6), layout='constrained')
    grid = fig.add_gridspec(rows, 2, width_ratios=(1.6, 1))
    t, xi = traj.t, traj.xi
    ax = fig.add_subplot(grid[0, 0])
    ax.plot(t, xi[:, 0], label='x1 (arm)')
    ax.plot(t, xi[:, 2], '--', label='xhat1 (observer)')
    if reference is not None:
        ax.plot(*_reference_curve(reference, t[0], t[-1]), ':', color='black',
                label='y_d (reference)')
    ax.set_ylabel('angle [rad]')
    axes = [ax]
    ax = fig.add_subplot(grid[1, 0], sharex=axes[0])
    ax.plot(t, xi[:, 1], label='x2 (arm)')
    ax.plot(t, xi[:, 3], '--', label='xhat2 (observer)')
    ax.set_ylabel('velocity [rad/s]')
    axes.append(ax)
    if spec is not None:
        ax = fig.add_subplot(grid[2, 0], sharex=axes[0])
        ax.plot(*_torque_curve(t, xi, spec, reference), color='tab:green', label='u')
        ax.set_ylabel('torque u [N m]')
        axes.append(ax)
    for ax in axes:
        _shade_period(ax, traj, cycle)
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right', fontsize='small')
    axes[-1].set_xlabel('time [s]')
    phase = fig.add_subplot(grid[:, 1])
    phase.plot(xi[:, 0], xi[:, 1], lw=0.8, color='tab:blue', label='response')
    last = _last_period(traj, cycle)
    if last.any():
        phase.plot(xi[last, 0], xi[last, 1], label='settled cycle', **CYCLE_STYLE)
    phase.plot(xi[0, 0], xi[0, 1], 'o', color='k', label='start')
    if last.any():
        _zoom_to(phase, xi[last, 0], xi[last, 1])
    phase.set_xlabel('x1 [rad]')
    phase.set_ylabel('x2 [rad/s]')
    phase.set_title(_cycle_label(cycle)
                    + ('\n(zoomed on the settled cycle)' if last.any() else ''),
                    fontsize='medium')
    phase.grid(alpha=0.3)
    phase.legend(loc='best', fontsize='small')
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_equilibria(eqset, spec, path, title: str | None = None) -> Path:
    """
    Plot the stick condition along the rest line and the segments of the equilibrium set.

    ``spec``: the loop (a ModelSpec) the set ``eqset`` belongs to. Top: the
    torque on the arm w (the command c(xhat2) and the effect torques) on the
    rest line against its stick band -Fs-(x1) <= w <= Fs+(x1), segments
    shaded. Bottom: the segments on the axis of x1 - y_d, the angle about the
    set point (symmetric-log scale, so the tiny segment at the set point
    shows next to the outer ones), with the steady-state bound.
    """
    eta = spec.controller_model.eta
    fig = Figure(figsize=(10, 6.5), layout='constrained')
    top, bottom = fig.subplots(2, 1, height_ratios=(2, 1))
    limit = eqset.search_limit
    v = np.concatenate((-np.geomspace(limit, eta * 1e-2, 2000), np.linspace(-eta, eta, 201),
                        np.geomspace(eta * 1e-2, limit, 2000)))
    v.sort()
    w, fs_pos, fs_neg = stick_band(v, eqset.line, spec)
    top.plot(v, w, color='k', lw=1, label='w on the rest line')
    top.plot(v, fs_pos, color='tab:gray', ls='--', lw=1, label='stick band: -Fs- <= w <= Fs+')
    top.plot(v, -fs_neg, color='tab:gray', ls='--', lw=1)
    colours = {'stable': 'tab:green', 'unstable': 'tab:orange'}
    y_d = eqset.setpoint
    for seg in eqset.segments:
        top.axvspan(seg.xhat2_lo, seg.xhat2_hi, color=colours[seg.stability], alpha=0.25)
        bottom.plot([seg.x1_lo - y_d, seg.x1_hi - y_d], [0, 0], lw=8, solid_capstyle='butt',
                    color=colours[seg.stability])
    top.set_xscale('symlog', linthresh=eta)
    top.set_xlabel('xhat2 [rad/s]')
    top.set_ylabel('torque on the arm w [N m]')
    top.grid(alpha=0.3)
    top.legend(loc='upper left', fontsize='small')
    bound = eqset.bound
    for x in (bound, -bound):
        bottom.axvline(x, color='tab:green', ls=':', lw=1)
    bottom.set_xscale('symlog', linthresh=bound)
    bottom.set_yticks([])
    bottom.set_xlabel(f'x1 - y_d [rad]  (set point y_d = {y_d:.6g} rad)')
    bottom.set_title(f'equilibrium segments (green stable, orange unstable); '
                     f'steady-state bound |x1 - y_d| <= {bound:.3g} rad', fontsize='medium')
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_side_by_side(panels, path, title: str | None = None) -> Path:
    """
    Plot responses next to each other: x1 and xhat1 on top, |x1| on a log scale below.

    ``panels`` is a list of dicts with ``traj`` and ``title`` and optionally
    ``cycle`` (the settled limit cycle) and ``bound`` (a steady-state bound
    drawn as a line) and ``steady_state_error``.
    """
    fig = Figure(figsize=(6.5 * len(panels), 7), layout='constrained')
    axes = fig.subplots(2, len(panels), squeeze=False, sharex='col')
    for column, panel in enumerate(panels):
        traj, cycle = panel['traj'], panel.get('cycle')
        top, bottom = axes[0, column], axes[1, column]
        top.plot(traj.t, traj.xi[:, 0], label='x1')
        top.plot(traj.t, traj.xi[:, 2], '--', label='xhat1')
        top.set_ylabel('angle [rad]')
        top.set_title(f"{panel['title']}\n{_cycle_label(cycle)}", fontsize='medium')
        bottom.semilogy(traj.t, np.maximum(np.abs(traj.xi[:, 0]), 1e-12), label='|x1|')
        if cycle is not None:
            bottom.axhline(cycle['amplitude'], color='tab:red', ls='--', lw=1,
                           label=f"peak {cycle['amplitude']:.4f} rad")
        if panel.get('bound') is not None:
            bottom.axhline(panel['bound'], color='tab:green', ls='--', lw=1,
                           label=f"bound {panel['bound']:.3g} rad")
        if panel.get('steady_state_error') is not None:
            bottom.axhline(panel['steady_state_error'], color='tab:purple', ls=':', lw=1,
                           label=f"steady error {panel['steady_state_error']:.3g} rad")
        bottom.set_ylim(1e-9, None)
        bottom.set_xlabel('time [s]')
        bottom.set_ylabel('|x1| [rad]')
        for ax in (top, bottom):
            _shade_period(ax, traj, cycle)
            ax.grid(alpha=0.3)
            ax.legend(loc='upper right', fontsize='small')
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_cycle(spec, cycle, path, title: str | None = None) -> Path:
    """
    Plot a limit cycle of ModelSpec ``spec`` in the phase plane (x1, x2).

    Its Floquet multipliers are drawn beside it, against the unit circle.
    """
    from .model import loop
    from .sim.hybrid import simulate

    orbit = simulate(spec, cycle.state, cycle.period)
    fig = Figure(figsize=(11, 4.6), layout='constrained')
    phase, circle = fig.subplots(1, 2, width_ratios=(1.6, 1))
    phase.plot(orbit.xi[:, 0], orbit.xi[:, 1], label='arm (x1, x2)', **CYCLE_STYLE)
    phase.plot(orbit.xi[:, 2], orbit.xi[:, 3], '--', color='tab:blue', lw=1.2,
               label='estimate (xhat1, xhat2)')
    sticks = orbit.events.t[(orbit.events.after // loop.N_BRANCHES) == friction.STICK]
    if sticks.size:
        at = orbit.xi[np.searchsorted(orbit.t, sticks).clip(0, orbit.t.size - 1)]
        phase.plot(at[:, 0], at[:, 1], 'ko', ms=5, label='stick phase starts')
    phase.set_xlabel('angle x1 [rad]')
    phase.set_ylabel('velocity x2 [rad/s]')
    phase.grid(alpha=0.3)
    phase.legend(loc='best', fontsize=8)
    phase.set_title(f'peak {cycle.amplitude:.4f} rad, period {cycle.period:.4f} s, '
                    f"{'stable' if cycle.stable else 'unstable'}"
                    f"{', symmetric' if cycle.symmetric else ''}, "
                    f'{cycle.stick_phases} stick phase(s)',
                    fontsize=9)
    theta = np.linspace(0.0, 2.0 * np.pi, 361)
    circle.plot(np.cos(theta), np.sin(theta), color='0.5', lw=1)
    mus = cycle.floquet_multipliers
    circle.plot(mus[1:].real, mus[1:].imag, 'x', color='tab:red', ms=10, mew=2,
                label='non-trivial')
    circle.plot([mus[0].real], [mus[0].imag], 'o', mfc='none', color='k', ms=10,
                label='trivial (1)')
    reach = max(1.2, 1.1 * float(np.abs(mus).max()))
    circle.set_xlim(-reach, reach)
    circle.set_ylim(-reach, reach)
    circle.set_aspect('equal')
    circle.axhline(0, color='0.8', lw=0.8)
    circle.axvline(0, color='0.8', lw=0.8)
    circle.set_xlabel('Re')
    circle.set_ylabel('Im')
    circle.set_title('Floquet multipliers', fontsize=9)
    circle.legend(loc='lower left', fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_recorded(data, report: dict, path, title: str | None = None) -> Path:
    """
    Plot a recorded experiment: angle (with the estimate) and torque over time.

    ``data`` is a :class:`friction_arm.bags.ExperimentBag`, ``report`` its
    analysis (:func:`friction_arm.analysis.bag_analysis.analyze`, as a dict); segment starts
    are marked, the reference y_d the commands carried (when it is not the origin
    all along), and at each hold the shooting prediction of the peak about its
    set point where there is a cycle (and the trough, minus the peak, where
    the cycle is symmetric).
    Time runs from the bag's first sample (``data.t0``), as the report's does.
    """
    t0 = data.t0
    fig = Figure(figsize=(10, 6.5), layout='constrained')
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(data.t - t0, data.x1, lw=0.8, label='x1 (encoder)')
    if data.estimate_t.size:
        ax1.plot(data.estimate_t - t0, data.estimate[:, 0], lw=0.6, alpha=0.7,
                 label='xhat1 (observer)')
    if np.any(data.reference[:, 0] != 0.0):
        ax1.plot(data.torque_t - t0, data.reference[:, 0], lw=0.8, ls=':', color='black',
                 label='y_d (reference)')
    ax2.plot(data.torque_t - t0, data.torque, lw=0.6, color='C2', label='u (torque command)')
    labelled = False
    for row in report['segments']:
        for ax in (ax1, ax2):
            ax.axvline(row['t_start'], color='0.5', lw=0.8, ls=':')
        for part in row['parts']:
            predicted = part.get('predicted') or {}
            if part['kind'] == 'hold' and predicted.get('cycle'):
                for sign in (1, -1)[:2 if predicted['symmetric'] else 1]:
                    ax1.hlines(part['setpoint'] + sign * predicted['amplitude'],
                               part['t_start'], part['t_end'], colors='C3', lw=0.8, ls='--',
                               label=None if labelled else 'shooting peak')
                    labelled = True
        poles = row.get('controller_poles')
        if poles:
            ax1.annotate(f"seg {row['segment']}: {poles[0]:.3g}+-{abs(poles[1]):.3g}i",
                         (row['t_start'], 1.0), xycoords=('data', 'axes fraction'),
                         va='top', fontsize=8)
    ax1.set_ylabel('angle [rad]')
    ax2.set_ylabel('torque [N m]')
    ax2.set_xlabel('time from the first sample [s]')
    ax1.legend(loc='lower right', fontsize=8)
    ax2.legend(loc='lower right', fontsize=8)
    if title:
        ax1.set_title(title)
    return save_figure(fig, path)


EVENT_STYLE = {'detected': 'C3', 'gains-set': 'C2', 'cured': 'C0', 'reverted': 'C1'}
EVENT_LINE = {'detected': '--'}


def plot_watch(data, path, title: str | None = None) -> Path:
    """
    Plot the encoder of a watched run with the analyzer's events marked.

    ``data`` is a :class:`friction_arm.bags.ExperimentBag` with /arm/events.
    Top: the angle over the run, the detection (and the part of the cycle it
    measured, about the set point then held), the gain change and the cure or
    its undoing marked; bottom: the angle from the change to the end in
    encoder counts about its last value (symmetric log scale, linear within
    one count), where the rest (or the cycle going on) is seen.
    """
    t0 = data.t0
    events = {e.name: e for e in data.events}
    fig = Figure(figsize=(10, 6.5), layout='constrained')
    ax1, ax2 = fig.subplots(2, 1)
    ax1.plot(data.t - t0, data.x1, lw=0.8, color='0.2', label='x1 (encoder)')
    detected = events.get('detected')
    if detected is not None:
        doc = detected.doc
        ax1.axvspan(doc['since'] - t0, doc['stamp'] - t0, color='C3', alpha=0.1,
                    label=f"cycle measured: peak {doc['peak']:.4g} rad, period "
                          f"{doc['period']:.4g} s")
        centre, span = doc.get('setpoint', 0.0), 1.6 * doc['peak']    # the peak is about it
        ax1.set_ylim(centre - span, centre + span)
    for name, color in EVENT_STYLE.items():
        if name in events:
            ax1.axvline(events[name].t - t0, color=color, lw=1.2, ls=EVENT_LINE.get(name, '-'),
                        label=f'{name} at {events[name].t - t0:.2f} s')
    changed = events.get('gains-set')
    start = changed.t if changed else data.t[0]
    tail = data.t >= start
    counts = (data.x1[tail] - data.x1[-1]) / max(response.smallest_step(data.x1[tail]), 1e-12)
    ax2.plot(data.t[tail] - t0, counts, lw=0.8, color='0.2')
    ax2.set_yscale('symlog', linthresh=1.0)
    for name, color in EVENT_STYLE.items():
        if name in events and events[name].t >= start:
            ax2.axvline(events[name].t - t0, color=color, lw=1.2)
    if changed is not None:
        poles = changed.doc['controller_poles']
        ax2.annotate(f'controller poles {poles[0]:.4g}+-{abs(poles[1]):.4g}i',
                     (changed.t - t0, 0.95), xycoords=('data', 'axes fraction'), va='top',
                     fontsize=8)
    ax1.set_ylabel('angle [rad]')
    ax2.set_ylabel('angle - final [encoder counts]')
    ax2.set_xlabel('time from the first sample [s]')
    ax1.legend(loc='lower left', fontsize=8)
    if title:
        ax1.set_title(title)
    return save_figure(fig, path)


BIFURCATION_MARKERS = {'fold': 's', 'symmetry-breaking': 'D', 'period-doubling': 'v',
                       'discontinuous': 'X', 'torus': 'o'}


def plot_bifurcation(result, path, title: str | None = None, curves=None) -> Path:
    """
    Plot the bifurcation diagram (analysis.bifurcation.Diagram): peak against the parameter.

    Upper panel, a linear axis of the peak of x1 - y_d (about the set point
    y_d): every branch, stable solid and unstable dashed, one colour and one
    legend entry per branch and its mirror image (named by what it is, with
    the study's letter where it has one); bifurcations marked by type, the
    study's I, II, III written beside them; the census's attractors (a dot
    on a branch, a cross where none explains it, a bar over the peak range
    of a quasi-periodic or chaotic one). Lower panel: the equilibrium sets'
    extent in x1 - y_d (stable: the set point's, unstable: the outer ones;
    :func:`_plot_equilibria`). The parameter's axis is the set point y_d
    [rad] when it varies (``result.setpoint`` None), else the parameter
    named, the set point held given in the title. ``curves`` (the JSON of
    ``bifurcation --continue``): a third panel with each continued
    bifurcation in the plane of the two parameters.
    """
    fig = Figure(figsize=(13, 7.5) if not curves else (19, 7.5), layout='constrained')
    grid = fig.add_gridspec(2, 2 if curves else 1, height_ratios=[3, 1],
                            width_ratios=[13, 6] if curves else None)
    ax = fig.add_subplot(grid[0, 0])
    low = fig.add_subplot(grid[1, 0], sharex=ax)
    if curves:
        _plot_curves(fig.add_subplot(grid[:, 1]), curves, result.parameter)
    palette = [f'tab:{c}' for c in ('blue', 'orange', 'green', 'red', 'purple', 'brown',
                                    'pink', 'olive', 'cyan', 'gray')]
    heads = [b for b in result.branches if not b.label.endswith("'")]
    colours = {b.label: palette[k % len(palette)] for k, b in enumerate(heads)}
    for branch in result.branches:
        head = branch.label.rstrip("'")
        v = np.array([p.value for p in branch.points])
        peak = np.array([p.peak for p in branch.points])
        ax.plot(v, peak, '-' if branch.stable else '--', color=colours[head],
                lw=2.0 if branch.stable else 1.2,
                label=None if branch.label.endswith("'") else _branch_legend(branch))
    for kind, marker in BIFURCATION_MARKERS.items():
        found = [b for b in result.bifurcations if b.kind == kind]
        if found:
            ax.plot([b.value for b in found], [b.peak for b in found], marker, color='black',
                    ms=6, ls='none', label=kind, zorder=4)
    for b in (b for b in result.bifurcations if b.study_label):
        ax.annotate(b.study_label, (b.value, b.peak), textcoords='offset points',
                    xytext=(4, 14), fontsize=11, fontweight='bold', zorder=6,
                    bbox={'boxstyle': 'round,pad=0.15', 'fc': 'white', 'ec': 'none'})
    crowd = _crowded(result)
    if crowd is not None:
        zoom = ax.inset_axes([0.5, 0.38, 0.48, 0.58])
        for line in ax.get_lines():             # the branches and bifurcations, copied
            zoom.plot(*line.get_data(), ls=line.get_linestyle(), marker=line.get_marker(),
                      color=line.get_color(), lw=line.get_linewidth(), ms=line.get_markersize())
        _plot_census(zoom, result.census)
        zoom.set_xlim(*crowd)
        shown = [p.peak for b in result.branches for p in b.points
                 if crowd[0] <= p.value <= crowd[1]] or [0.0, 1.0]
        pad = 0.05 * (max(shown) - min(shown)) or 0.05
        zoom.set_ylim(min(shown) - pad, max(shown) + pad)
        zoom.grid(True, alpha=0.3)
        zoom.tick_params(labelsize=7)
        ax.indicate_inset_zoom(zoom, edgecolor='black')
    _plot_census(ax, result.census)
    _plot_equilibria(low, result.equilibria, result.symmetric)
    ax.set_ylabel('peak of x1 - y_d on the cycle [rad]')
    ax.set_ylim(bottom=min([0.0] + [p.peak for b in result.branches for p in b.points]))
    ax.set_xlim(result.lo, result.hi)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    held = '' if result.setpoint is None else f', held at y_d = {result.setpoint:.4g} rad'
    ax.set_title(title or f'limit cycles and equilibria over {result.parameter}{held}')
    low.set_xlabel('set point y_d [rad]' if result.setpoint is None else result.parameter)
    return save_figure(fig, path)


def _crowded(result) -> tuple[float, float] | None:
    """
    Return the parameter interval to magnify, or None.

    It is the shortest interval holding half of the bifurcations, when it is
    shorter than a tenth of the range.
    """
    values = sorted(b.value for b in result.bifurcations)
    half = len(values) // 2
    if half < 4:
        return None
    lo, hi = min(((values[k], values[k + half]) for k in range(len(values) - half)),
                 key=lambda pair: pair[1] - pair[0])
    pad = 0.1 * (hi - lo)
    if hi - lo > 0.1 * (result.hi - result.lo):
        return None
    return max(result.lo, lo - pad), min(result.hi, hi + pad)


def _branch_legend(branch) -> str:
    """Return the legend entry of a branch and its mirror: label, study letter, name, range."""
    labels = branch.label + (f', {branch.mirror}' if branch.mirror else '')
    study = branch.study_label and f"study's {branch.study_label}" + (
        '/D' if branch.study_label == 'C' else '')
    head = f'{labels} ({study})' if study else labels
    return f'{head}: {branch.name}, {branch.start:.4g}-{branch.stop:.4g}'


def _plot_census(ax, census) -> None:
    """Mark the census's attractors on the peak axis (module docstring of plot_bifurcation)."""
    matched = [(c.value, a.peak) for c in census for a in c.attractors
               if a.kind == 'periodic' and a.branch is not None]
    unmatched = [(c.value, a.peak) for c in census for a in c.attractors
                 if a.kind == 'periodic' and a.branch is None]
    irregular = [(c.value, a) for c in census for a in c.attractors
                 if a.kind in ('quasi-periodic', 'chaotic', 'unsettled')]
    if matched:
        ax.plot(*zip(*matched), '.', color='black', ms=3, zorder=5,
                label='census: on a branch')
    if unmatched:
        ax.plot(*zip(*unmatched), 'x', color='red', ms=7, zorder=5,
                label='census: on no branch')
    for k, (value, a) in enumerate(irregular):
        ax.vlines(value, *a.peak_range, color='magenta', lw=3, zorder=5,
                  label='census: quasi-periodic, chaotic or unsettled (peak range)' if k == 0
                  else None)


def _plot_equilibria(ax, equilibria, symmetric: bool = True) -> None:
    """
    Draw the equilibrium sets' extent in x1 - y_d [rad] over the parameter.

    A family odd-symmetric about its set point on a log axis: the set
    point's segment from 0 to its extent, the outer ones over theirs on the
    positive side (those on the negative side are their mirror images); any
    other family on a linear axis, each segment over its whole range.
    """
    for stable, colour, label in ((True, 'tab:green', 'stable equilibria (x1 - y_d extent)'),
                                  (False, 'tab:grey', 'unstable equilibria (x1 - y_d extent)')):
        rows = [e for e in equilibria if e['stable'] == stable
                and (e['extent'][1] > 0 or not symmetric)]
        for e in rows:
            lo = (e['extent'][0] if not symmetric else 1e-12 if e['around_origin']
                  else max(e['extent'][0], 1e-12))
            ax.vlines(e['r'], lo, e['extent'][1], color=colour, alpha=0.5, lw=4)
        if rows:
            ax.plot([], [], 's', color=colour, alpha=0.5, label=label)
    origin = [e['extent'][1] for e in equilibria if e['around_origin']]
    if symmetric:
        ax.set_yscale('log')
        if origin:
            ax.set_ylim(bottom=0.3 * min(origin))
    ax.set_ylabel(f"{'|x1 - y_d|' if symmetric else 'x1 - y_d'} at rest [rad]")
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def _plot_curves(ax, curves, first: str) -> None:
    """Draw continued bifurcation curves (``bifurcation --continue`` JSON) in (second, first)."""
    for curve in (c for c in curves if 'points' in c):
        second = curve['parameters'][1]
        ax.plot([p[second] for p in curve['points']], [p[first] for p in curve['points']],
                BIFURCATION_MARKERS.get(curve['kind'], 'o') + '-', ms=2, lw=1.2,
                label=f"{curve['kind']} from {first} = {curve[first]:.4g}")
        ax.set_xlabel(second)
    ax.set_ylabel(first)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=7)
    ax.set_title('bifurcations continued in two parameters', fontsize='medium')


def plot_design(chart, recommended: dict, margin: float, path, title: str | None = None) -> Path:
    """
    Plot the design chart (analysis.design.Chart) in the (alpha, r) plane.

    The region with no limit cycle (past the robust fold boundary by the
    margin; nothing when the chart has no boundary, ``chart.no_fold``) is
    shaded; the nominal and sampled fold boundaries are lines;
    lines of equal steady-state error bound [rad] are contours; the
    recommended gains are a star (None: no recommendation).
    """
    fig = Figure(figsize=(9, 6), layout='constrained')
    ax = fig.add_subplot()
    top = chart.grid_r[-1]
    ok = np.isfinite(chart.robust)
    ax.fill_between(chart.alphas[ok], chart.robust[ok] + margin, top, color='tab:green',
                    alpha=0.15, label=f'past the fold by the margin ({margin:g} in r): '
                                      'no limit cycle found')
    for curve in chart.curves[1:]:            # inf (cycles past the cap) is left out
        ax.plot(curve['alpha'], np.where(np.isinf(curve['r']), np.nan, curve['r']), '-',
                color='tab:grey', lw=0.8, alpha=0.6)
    if len(chart.curves) > 1:
        ax.plot([], [], '-', color='tab:grey', lw=0.8,
                label=f'fold, {len(chart.curves) - 1} arms within +-{chart.uncertainty:.0%}')
    for curve in chart.curves[:1]:
        ax.plot(curve['alpha'], curve['r'], '-', color='black', lw=2,
                label='fold III (nominal arm): cycles below, none above')
    levels = np.unique(np.quantile(chart.bounds, [0.1, 0.3, 0.5, 0.7, 0.9]))
    contours = ax.contour(chart.alphas, chart.grid_r, chart.bounds.T, levels=levels,
                          colors='tab:blue', linewidths=0.8)
    ax.clabel(contours, fmt=lambda v: f'{v:.2g} rad', fontsize=7)
    ax.plot([], [], '-', color='tab:blue', lw=0.8, label='steady-state error bound')
    if recommended is not None:
        ax.plot(recommended['alpha'], recommended['r'], '*', color='tab:red', ms=15,
                label=f"recommended: r = {recommended['r']:.3g}, "
                      f"alpha = {recommended['alpha']:.3g}")
    ax.set_xlabel('alpha (observer pole radius / controller pole radius)')
    ax.set_ylabel('controller pole radius r [1/s]')
    ax.set_xlim(chart.alphas[0], chart.alphas[-1])
    ax.set_ylim(chart.grid_r[0], top if recommended is None else max(top, 1.1 * recommended['r']))
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title(title or 'design chart: gains without limit cycles')
    return save_figure(fig, path)
