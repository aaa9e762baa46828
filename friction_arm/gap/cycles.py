"""
A table of measured cycles in place of bags: ``explain-gap --cycles FILE.csv``.

Labs often keep only what they measured: a row per experiment with the pole
pairs, the start (empty where unknown), the peak and period of the cycle
seen (empty where none was) and the steady-state error. A model predicts a
row by simulating the loop from the row's start for T_END seconds and
measuring the settled half (the sampled loop when the model has effects per
sample), or, with the start unknown, by shooting from simulations of its
own (:func:`friction_arm.analysis.shooting.find_cycle`). The residuals are
relative: peak and period each against the measured value; a cycle where
none was seen, or none where one was, counts 1 for each. The score pays for
the parameters a candidate fits (the residuals' RMS times sqrt(n / (n - k))),
and a model fits when it scores within CYCLE_TOL. Every row gives two
residuals, whatever the model does, so that no model escapes a row.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from ..analysis.response import limit_cycle, steady_state_error
from ..model.gains import gains_from_poles
from ..model.params import ModelError

COLUMNS = ('controller_pole_re', 'controller_pole_im', 'observer_pole_re', 'observer_pole_im',
           'x1_0', 'x2_0', 'xhat1_0', 'xhat2_0', 'peak', 'period', 'steady_state_error')
START = COLUMNS[4:8]
T_END = 40.0          # s simulated from a known start (the last half is measured)
CYCLE_TOL = 0.05      # relative: a model within this of every row fits the table
MAIN = 'cycle_error'
METRICS = (MAIN, 'peak', 'period', 'steady_state_error')


@dataclass(frozen=True)
class CycleRow:
    """
    One measured experiment.

    controller_poles, observer_poles: (re, im); start: [x1, x2, xhat1, xhat2]
    or None (unknown); peak [rad] and period [s] of the cycle seen, None for
    no cycle; steady_state_error [rad] or None.
    """

    controller_poles: tuple
    observer_poles: tuple
    start: tuple | None
    peak: float | None
    period: float | None
    steady_state_error: float | None


def _number(value: str, where: str, column: str) -> float | None:
    if value is None or value.strip() == '':
        return None
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f'{where}: {column} is not a number: {value!r}') from None
    if not math.isfinite(number):
        raise ValueError(f'{where}: {column} must be finite, got {value}')
    return number


def read_cycles(path) -> list[CycleRow]:
    """Read the table at ``path`` (ValueError with one line if it is not one)."""
    path = Path(path)
    try:
        with open(path, newline='') as stream:
            reader = csv.DictReader(stream)
            missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise ValueError(f"{path}: column(s) {', '.join(missing)} missing")
            rows = []
            for i, record in enumerate(reader, start=2):
                where = f'{path}, line {i}'
                values = {c: _number(record[c], where, c) for c in COLUMNS}
                for column in COLUMNS[:4]:
                    if values[column] is None:
                        raise ValueError(f'{where}: {column} is empty')
                start = [values[c] for c in START]
                if any(v is None for v in start) and any(v is not None for v in start):
                    raise ValueError(f'{where}: give all of the start or none of it')
                if (values['peak'] is None) != (values['period'] is None):
                    raise ValueError(f'{where}: peak and period go together (both empty: '
                                     f'no cycle)')
                rows.append(CycleRow(
                    (values['controller_pole_re'], values['controller_pole_im']),
                    (values['observer_pole_re'], values['observer_pole_im']),
                    None if start[0] is None else tuple(start),
                    values['peak'], values['period'], values['steady_state_error']))
    except OSError as err:
        raise ValueError(f'cannot read {path}: {err.strerror}') from None
    if not rows:
        raise ValueError(f'{path}: no rows')
    return rows


def row_spec(spec, row: CycleRow):
    """Return ``spec`` under the row's gains (placed with the controller's model)."""
    try:
        gains = gains_from_poles(row.controller_poles, row.observer_poles, spec.controller_model)
        return spec.with_gains(gains)
    except ModelError as err:
        raise ValueError(f'poles {row.controller_poles}, {row.observer_poles}: {err}') from None


def predict(spec, row: CycleRow) -> dict:
    """Return the model's {peak, period, steady_state_error} for ``row`` (None where none)."""
    from ..analysis.shooting import find_cycle, ShootingError

    spec = row_spec(spec, row)
    if row.start is None:
        try:
            cycle = find_cycle(spec)
        except ShootingError:
            return {'peak': None, 'period': None, 'steady_state_error': None}
        return {'peak': cycle.amplitude, 'period': cycle.period, 'steady_state_error': None}
    if spec.sampled_effects:
        from ..model.controller import ControllerSettings
        from ..sim.sampled import sampled_loop

        settings = ControllerSettings.of(spec)
        # the angle measured exactly, as the continuous loop of the other rows measures it
        run = sampled_loop(spec.replace(encoder_resolution=0.0), settings, row.start[:2],
                           row.start[2:], T_END)
        data = (run.t, run.x[:, 0])
    else:
        from ..sim.hybrid import simulate

        traj = simulate(spec, row.start, T_END)
        data = (traj.t, traj.xi[:, 0], traj.xi[:, 1])
    cycle = limit_cycle(data, start=T_END / 2, tol=1e-9)
    return {'peak': cycle['amplitude'] if cycle else None,
            'period': cycle['period'] if cycle else None,
            'steady_state_error': steady_state_error(data, start=T_END / 2, tol=1e-6)}


def _relative(model, measured) -> float:
    return (model - measured) / max(abs(measured), 1e-12)


def row_residuals(prediction: dict, row: CycleRow) -> list[float]:
    """
    Return the two relative residuals of one row (see the module docstring).

    [peak, period] when both the data and the model have a cycle; [1, 1] when
    only one of them has; [steady-state error, 0] when both settled and the
    error was measured; else [0, 0] (nothing to compare).
    """
    seen, predicted = row.peak is not None, prediction['peak'] is not None
    if seen and predicted:
        return [_relative(prediction['peak'], row.peak),
                _relative(prediction['period'], row.period)]
    if seen or predicted:
        return [1.0, 1.0]
    if row.steady_state_error is not None and prediction['steady_state_error'] is not None:
        return [_relative(prediction['steady_state_error'], max(row.steady_state_error, 1e-6)),
                0.0]
    return [0.0, 0.0]


@dataclass(frozen=True)
class CycleProblem:
    """The candidates' problem on a table of cycles (see candidates.Task)."""

    rows: list

    @property
    def limit(self) -> float:
        """Return the score within which a model fits: CYCLE_TOL."""
        return CYCLE_TOL

    @property
    def floor(self) -> None:
        """Return None: a table of cycles has no encoder samples, so no noise floor."""
        return None

    def missing_torque(self, spec, at_most: int | None = None) -> None:
        """Return None: a table of cycles has no samples to read a torque off."""
        return None

    def measured(self, name: str) -> None:
        """Return None: a table of cycles shows no parameter directly."""
        return None

    def residuals(self, spec) -> np.ndarray:
        return np.array([r for row in self.rows for r in row_residuals(predict(spec, row), row)])

    def score(self, spec, parameters: int = 0) -> float:
        """Return the residuals' RMS times sqrt(n / (n - parameters)) (inf if n <= that)."""
        r = self.residuals(spec)
        if r.size <= parameters:
            return math.inf
        return float(np.sqrt(np.mean(r ** 2) * r.size / (r.size - parameters)))

    def gap(self, spec) -> dict:
        """Return {metric: value}: MAIN and the mean absolute differences per quantity."""
        out = {MAIN: self.score(spec)}
        predictions = [predict(spec, row) for row in self.rows]
        for name in METRICS[1:]:
            diffs = [abs((p[name] or 0.0) - (getattr(row, name) or 0.0))
                     for p, row in zip(predictions, self.rows)
                     if p[name] is not None or getattr(row, name) is not None]
            out[name] = float(np.mean(diffs)) if diffs else 0.0
        return out

    def where(self, spec) -> dict:
        """Return the rows carrying the gap: {"rows": [{row, controller_poles, residual}]}."""
        out = []
        for i, row in enumerate(self.rows):
            r = row_residuals(predict(spec, row), row)
            out.append({'row': i + 1, 'controller_poles': list(row.controller_poles),
                        'residual': float(np.linalg.norm(r))})
        return {'rows': sorted(out, key=lambda w: -w['residual'])}
