"""
The source study's reference results and their reproduction.

Table 3 of Putra & Nijmeijer: limit cycles of the loop for four pole
placements (amplitude = peak of x1 [rad], period [s]), all stable.
"""

from __future__ import annotations

from .shooting import find_cycle
from ..model.gains import gains_from_poles
from ..model.spec import ModelSpec

TABLE3 = (
    {'controller_poles': (-2.519, 1.911), 'observer_poles': (-2.519, 1.198),
     'amplitude': 0.2082, 'period': 2.2292, 'stable': True},
    {'controller_poles': (-2.519, 1.911), 'observer_poles': (-6.519, 1.260),
     'amplitude': 0.1524, 'period': 1.8541, 'stable': True},
    {'controller_poles': (-7.00, 3.00), 'observer_poles': (-6.519, 1.260),
     'amplitude': 0.0527, 'period': 0.8915, 'stable': True},
    {'controller_poles': (-7.00, 3.00), 'observer_poles': (-12.00, 4.00),
     'amplitude': 0.0484, 'period': 0.8363, 'stable': True},
)


def relative_error(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference)


def reproduce_table3(model: ModelSpec = ModelSpec(), **shooting) -> list[dict]:
    """
    Reproduce each reference row by shooting on ``model`` with the row's gains.

    The row's poles are placed with the controller model of ``model``, and the
    study's numbers are given beside the results.

    Keys per row: controller_poles, observer_poles, amplitude, period, stable,
    floquet_multipliers ([re, im], the trivial one first), symmetric,
    stick_phases, newton_iterations, reference {amplitude, period, stable},
    relative_error {amplitude, period}.
    """
    rows = []
    for ref in TABLE3:
        gains = gains_from_poles(ref['controller_poles'], ref['observer_poles'],
                                 model.controller_model)
        cycle = find_cycle(model.with_gains(gains), **shooting).as_dict()
        rows.append({
            'controller_poles': list(ref['controller_poles']),
            'observer_poles': list(ref['observer_poles']),
            **{key: cycle[key] for key in ('amplitude', 'period', 'stable', 'floquet_multipliers',
                                           'symmetric', 'stick_phases', 'newton_iterations')},
            'reference': {key: ref[key] for key in ('amplitude', 'period', 'stable')},
            'relative_error': {key: relative_error(cycle[key], ref[key])
                               for key in ('amplitude', 'period')},
        })
    return rows


def format_table3(rows: list[dict]) -> str:
    """Format the rows as a plain-text table."""
    head = (f"{'controller poles':>17} {'observer poles':>17} {'amplitude':>10} {'(study)':>8} "
            f"{'period':>8} {'(study)':>8} {'stable':>6}  |mu| non-trivial")
    lines = [head, '-' * len(head)]
    for row in rows:
        mus = ', '.join(f'{abs(complex(*m)):.3g}' for m in row['floquet_multipliers'][1:])
        c, o = row['controller_poles'], row['observer_poles']
        lines.append(
            f'{c[0]:>7.3f} +- {c[1]:.3f}i {o[0]:>7.3f} +- {o[1]:.3f}i '
            f"{row['amplitude']:>10.4f} {row['reference']['amplitude']:>8.4f} "
            f"{row['period']:>8.4f} {row['reference']['period']:>8.4f} "
            f"{'yes' if row['stable'] else 'no':>6}  {mus}")
    return '\n'.join(lines)
