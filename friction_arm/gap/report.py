"""
The gap report: Markdown with four figures, written into a folder at once.

The figures overlay the data, the nominal model and the augmented one (when
one was found) on the first run: the angle over time (with the reference the
controller followed, when it is not the origin), the phase plane, the
friction-velocity map, and a bar chart of every metric before and after.
When the verdict is ambiguous, a fifth shows what each tied model predicts
for the separating run (:mod:`~friction_arm.gap.separation`).
"""

from __future__ import annotations

from pathlib import Path
import shutil
import tempfile

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from . import horizons as hz, metrics
from .separation import SEPARATES

FIGURES = ('time_series.png', 'phase_plane.png', 'friction_map.png', 'metrics.png')
SEPARATION = 'separation.png'
EXPERIMENT = 'separating_experiment.yaml'
STYLES = {'data': {'color': 'black', 'lw': 1.0}, 'nominal': {'color': 'tab:blue', 'lw': 1.0},
          'augmented': {'color': 'tab:red', 'lw': 1.0, 'ls': '--'}}


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)


def _traces(explanation, run) -> dict:
    """{label: (t, y, commands)} of the data and the models' sampled loops from its start."""
    out = {'data': (run.t, run.y, run.commands)}
    for label, spec in (('nominal', explanation.nominal), ('augmented', explanation.augmented)):
        if spec is not None:
            sim = metrics.simulate_run(spec, run)
            out[label] = (sim.t, sim.y, sim.torque)
    return out


def _time_series(traces, run, path: Path) -> None:
    """Plot the angle of each trace over time, and the run's reference y_d unless all 0."""
    fig = Figure(figsize=(8, 3.6), layout='constrained')
    ax = fig.add_subplot()
    for label, (t, y, _) in traces.items():
        ax.plot(t, y, label=label, **STYLES[label])
    if np.any(run.reference[:, 0] != 0.0):
        ax.plot(run.t, run.reference[:, 0], ':', color='0.4', lw=1.0, label='y_d (reference)')
    ax.set(xlabel='t [s]', ylabel='x1 [rad]', title='angle: data and models, same start')
    ax.legend()
    _save(fig, path)


def _phase_plane(traces, dt: float, path: Path) -> None:
    fig = Figure(figsize=(5, 4.4), layout='constrained')
    ax = fig.add_subplot()
    for label, (_, y, _) in traces.items():
        v = hz.start_states(y, dt)[:, 1]
        ax.plot(y, v, label=label, **STYLES[label])
    ax.set(xlabel='x1 [rad]', ylabel='x2 [rad/s] (from the samples)', title='phase plane')
    ax.legend()
    _save(fig, path)


def _friction_map(traces, dt: float, J: float, path: Path) -> None:
    fig = Figure(figsize=(6, 4.2), layout='constrained')
    ax = fig.add_subplot()
    centres = np.sign(metrics.VELOCITY_BINS[:-1]) * np.sqrt(
        np.abs(metrics.VELOCITY_BINS[:-1] * metrics.VELOCITY_BINS[1:]))
    for label, (_, y, u) in traces.items():
        ax.plot(centres, metrics.friction_map(y, u, dt, J), marker='o', ms=3, label=label,
                **STYLES[label])
    ax.set_xscale('symlog', linthresh=0.01)
    ax.set(xlabel='x2 [rad/s]', ylabel='u - J dx2/dt [N m]', title='friction-velocity map')
    ax.legend()
    _save(fig, path)


def _bars(explanation, path: Path) -> None:
    names = list(explanation.gap_before)
    before = np.array([explanation.gap_before[n] for n in names])
    after = np.array([explanation.gap_after[n] for n in names])
    ref = np.where(before > 0, before, 1.0)
    fig = Figure(figsize=(8, 3.8), layout='constrained')
    ax = fig.add_subplot()
    x = np.arange(len(names))
    ax.bar(x - 0.2, before / ref, 0.4, label='nominal', color='tab:blue')
    ax.bar(x + 0.2, after / ref, 0.4, label='augmented' if explanation.augmented else 'after',
           color='tab:red')
    ax.set_xticks(x, names, rotation=25, ha='right')
    ax.set_yscale('log')
    ax.set(ylabel='gap / gap of the nominal model', title='each metric before and after')
    ax.legend()
    _save(fig, path)


def _separation_figure(separation, path: Path) -> None:
    """Plot each tied model's predicted angle over the separating run."""
    fig = Figure(figsize=(7, 3.5), layout='constrained')
    ax = fig.add_subplot()
    for name, y in separation.predictions.items():
        ax.plot(separation.t, y, lw=1.0, label=name)
    ax.set(xlabel='t [s]', ylabel='x1 [rad]', title=separation.chosen.label)
    ax.legend(fontsize=8)
    _save(fig, path)


def _separation_lines(e) -> list[str]:
    """Return the report's section on the tie and the run that would settle it."""
    lines = ['## The tie', '', f"The data cannot tell apart: {', '.join(e.tied)}.", '']
    sep = e.separation
    if sep is None:
        return lines
    if sep.chosen is None:
        return lines + [f'No run of the library predicts a difference of {SEPARATES:g} noise '
                        f'floors between them (the best: {sep.contrast:.3g}): the runs the '
                        'nodes can do do not tell them apart.', '']
    lines += [f'The run that separates them: **{sep.chosen.label}** (predicted difference '
              f'{sep.contrast:.3g} noise floors, RMS over the run); the experiment config '
              'explain-gap writes (--experiment) runs it (friction-arm experiment). Give its '
              'bag to explain-gap with the first ones.', '',
              '| run | predicted difference [noise floors] |', '|---|---|']
    best = sorted(sep.contrasts.items(), key=lambda kv: -np.nan_to_num(kv[1], nan=-1.0))
    lines += [f'| {label} | {value:.3g} |' for label, value in best]
    return lines + ['', f'![separation]({SEPARATION})', '']


def _where(where: dict) -> str:
    if 'rows' in where:
        worst = where['rows'][0]
        return (f"Where the gap sits: row {worst['row']} (controller poles "
                f"{worst['controller_poles'][0]:.4g} +- {abs(worst['controller_poles'][1]):.4g}i)"
                f" carries the largest residual, {worst['residual']:.3g}.")
    return (f"Where the gap sits: mostly in **{where['phase']}**, direction "
            f"{where['direction']}, angles {where['angle_range'][0]:.4g} to "
            f"{where['angle_range'][1]:.4g} rad.")


def _markdown(explanation, sources, figures) -> str:
    e = explanation
    lines = ['# Model gap report', '', f'Data: {", ".join(sources)}', '',
             f'**Verdict: {e.verdict}**: {e.reason}.', '']
    if e.missing_effect:
        params = ', '.join(f'{k} = {v:.5g}' for k, v in e.effect_parameters.items())
        lines += [f'Missing effect: **{e.missing_effect}** ({params}).', '']
    lines += [_where(e.where), '', '| metric | nominal | after |', '|---|---|---|']
    lines += [f'| {n} | {e.gap_before[n]:.4g} | {e.gap_after[n]:.4g} |' for n in e.gap_before]
    floor = '' if e.floor is None else f" (the model's encoder error: {e.floor:.3g} rad)"
    lines += ['', f'A model fits when {e.main} is within {e.limit:.3g}{floor}.', '',
              '| candidate | score | parameters |', '|---|---|---|']
    for c in [*e.candidates, *e.pairs]:
        params = ', '.join(f'{k} = {v:.4g}' for k, v in c.parameters.items())
        lines.append(f'| {c.name} | {c.score:.3g} | {params} |')
    lines += ['']
    if e.pairs:
        lines += ['No single candidate fits, so each other one was fitted together with the '
                  f'best, {e.candidates[0].name} (the pairs above).', '']
    if e.tied:
        lines += _separation_lines(e)
    for name in figures:
        lines += [f'![{name[:-4]}]({name})', '']
    return '\n'.join(lines)


REPORT_FILES = {'report.md', *FIGURES, SEPARATION, 'augmented_model.yaml', EXPERIMENT}


def check_folder(folder) -> None:
    """
    Raise ValueError unless ``folder`` can take a report.

    It may be new, empty, or an earlier report (nothing but REPORT_FILES):
    the report replaces it whole, so a folder holding anything else is refused.
    """
    folder = Path(folder).absolute()
    if not folder.parent.is_dir():
        raise ValueError(f'cannot write the report into {folder}: no folder {folder.parent}')
    if folder.exists():
        if not folder.is_dir():
            raise ValueError(f'cannot write the report into {folder}: it is a file')
        others = sorted(p.name for p in folder.iterdir() if p.name not in REPORT_FILES)
        if others:
            raise ValueError(f'{folder} holds other files than a report ({others[0]}, ...); '
                             f'give a new folder for the report')


def write_report(explanation, runs, folder, sources) -> Path:
    """
    Write report.md and its figures into ``folder`` (replaced whole, or left as it was).

    The folder must pass :func:`check_folder`.

    With ``runs`` (recorded runs) all of FIGURES; without (a table of cycles)
    the bar chart of the metrics alone.
    """
    check_folder(folder)
    folder = Path(folder).absolute()
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f'.{folder.name}-'))
    try:
        figures = FIGURES if runs else FIGURES[-1:]
        if runs:
            run = runs[0]
            traces = _traces(explanation, run)
            J = explanation.nominal.controller_model.J
            _time_series(traces, run, tmp / FIGURES[0])
            _phase_plane(traces, run.dt, tmp / FIGURES[1])
            _friction_map(traces, run.dt, J, tmp / FIGURES[2])
        _bars(explanation, tmp / FIGURES[3])
        if explanation.separation is not None and explanation.separation.chosen is not None:
            _separation_figure(explanation.separation, tmp / SEPARATION)
        (tmp / 'report.md').write_text(_markdown(explanation, sources, figures))
        if folder.exists():
            shutil.rmtree(folder)
        tmp.rename(folder)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return folder / 'report.md'
