"""Shooting, monodromy with saltation matrices, Floquet multipliers (issue 3)."""

import json

from friction_arm.analysis.reference import reproduce_table3, TABLE3
from friction_arm.analysis.shooting import (
    find_cycle, finite_difference_flow, search_guess, ShootingError
)
from friction_arm.cli import main
from friction_arm.model import ArmParams, Gains, gains_from_poles, radius_gains
from friction_arm.model.spec import ModelSpec
from friction_arm.sim import integrator
from friction_arm.sim.hybrid import flow, simulate
import numpy as np
import pytest

P = ArmParams()
ROW1 = gains_from_poles(*((TABLE3[0]['controller_poles'], TABLE3[0]['observer_poles'])))
LARGE = Gains((-3.016, -0.449), (21.2677, 101.8901))


@pytest.fixture(scope='module')
def table():
    return reproduce_table3()


def test_table3_within_0p3_percent_and_stable(table):
    assert len(table) == 4
    for row in table:
        ref = row['reference']
        assert row['amplitude'] == pytest.approx(ref['amplitude'], rel=3e-3)
        assert row['period'] == pytest.approx(ref['period'], rel=3e-3)
        assert row['stable'] is True
        mus = [abs(complex(*m)) for m in row['floquet_multipliers']]
        assert mus[0] == pytest.approx(1.0, abs=1e-4)        # the trivial multiplier
        assert max(mus[1:]) < 1.0


@pytest.mark.parametrize('gains, start, stick_phases, symmetric', [
    (ROW1, None, 0, True),                              # switches of the compensation, no stick
    (radius_gains(4.0), None, 1, False),                # branch C/D: asymmetric, one stick phase
    (radius_gains(2.5), (0.05, 0.0, 0.0, 0.0), 2, True),  # branch A: two stick phases
])
def test_monodromy_matches_finite_differences_only_with_saltation(gains, start, stick_phases,
                                                                  symmetric):
    guess = None if start is None else search_guess(ModelSpec(gains=gains), [start])
    cycle = find_cycle(ModelSpec(gains=gains), guess)
    assert cycle.stick_phases == stick_phases
    assert cycle.symmetric is symmetric
    fd = finite_difference_flow(ModelSpec(gains=gains), cycle.state, cycle.period, 1e-12,
                                step=1e-6).jacobian
    scale = np.abs(fd).max()
    with_jumps = flow(ModelSpec(gains=gains), cycle.state, cycle.period, 1e-12).jacobian
    without = flow(ModelSpec(gains=gains), cycle.state, cycle.period, 1e-12,
                   variational=integrator.WITHOUT_SALTATION).jacobian
    assert np.abs(with_jumps - fd).max() / scale < 1e-6
    assert np.abs(without - fd).max() / scale > 0.1   # leaving the jumps out is wrong


def test_stick_phase_contracts_one_direction():
    cycle = find_cycle(ModelSpec(gains=radius_gains(4.0)))
    assert abs(cycle.floquet_multipliers[-1]) < 1e-6


def test_unstable_cycle_found_from_guess_and_left_by_simulation():
    gains = radius_gains(17.0)
    stable = find_cycle(ModelSpec(gains=gains))                      # branch E
    unstable = find_cycle(ModelSpec(gains=gains), (0.7 * stable.state, stable.period))   # branch F
    assert stable.stable and stable.symmetric and stable.stick_phases == 0
    assert not unstable.stable and unstable.symmetric
    assert unstable.amplitude < 0.8 * stable.amplitude
    assert max(abs(unstable.floquet_multipliers[1:])) > 1.5
    # a simulation started on it (to the shooting accuracy) leaves it within a few periods
    traj = simulate(ModelSpec(gains=gains), unstable.state * (1 + 1e-7), 30 * unstable.period)
    tail = traj.t > 20 * unstable.period
    peak = traj.xi[tail, 0].max()
    assert abs(peak - unstable.amplitude) > 0.1 * unstable.amplitude


def test_past_the_fold_there_is_no_cycle_to_find():
    with pytest.raises(ShootingError, match='settles at rest'):
        find_cycle(ModelSpec(gains=radius_gains(19.0)))


def test_large_gains_hide_a_cycle_that_the_study_start_misses():
    """From the study's start the large gains settle; from a small push they cycle."""
    with pytest.raises(ShootingError):
        search_guess(ModelSpec(gains=LARGE), [(3.1, 0.0, 3.0, 0.0)])
    cycle = find_cycle(ModelSpec(gains=LARGE))
    assert cycle.stable and cycle.symmetric
    assert cycle.amplitude == pytest.approx(0.0297, rel=0.01)


def test_bad_guess_says_why():
    with pytest.raises(ShootingError):
        find_cycle(ModelSpec(gains=ROW1), ([np.nan, 0, 0, 0], 1.0))
    with pytest.raises(ShootingError, match='rest|diverged|singular'):
        find_cycle(ModelSpec(gains=LARGE), ([1e-7, 0, 0, 0], 1.0))


def test_cycle_verb_json_and_plot(tmp_path):
    out, png = tmp_path / 'cycle.json', tmp_path / 'cycle.png'
    code = main(['cycle', '--controller-poles', '-2.519', '1.911', '--observer-poles',
                 '-2.519', '1.198', '--json', str(out), '--plot', str(png)])
    assert code == 0
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    data = json.loads(out.read_text())
    for key in ('amplitude', 'period', 'floquet_multipliers', 'stable', 'symmetric',
                'stick_phases', 'newton_iterations', 'residual'):
        assert key in data
    assert data['amplitude'] == pytest.approx(0.2082, rel=3e-3)
    assert len(data['floquet_multipliers']) == 4 and len(data['floquet_multipliers'][0]) == 2


def test_cycle_verb_rejects_no_cycle(tmp_path, capsys):
    out = tmp_path / 'cycle.json'
    code = main(['cycle', '--controller-poles', '-9.5', '16.454', '--observer-poles', '-11.4',
                 '19.745', '--json', str(out)])   # r = 19 on the study's family: past the fold
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'no limit cycle' in err
    assert not out.exists()


def test_reproduce_table3_json(tmp_path):
    out = tmp_path / 't3.json'
    assert main(['reproduce', 'table3', '--json', str(out)]) == 0
    rows = json.loads(out.read_text())['rows']
    assert [r['controller_poles'] for r in rows] == [list(r['controller_poles']) for r in TABLE3]
    for row in rows:
        assert set(row['reference']) >= {'amplitude', 'period'}
        assert row['relative_error']['amplitude'] < 3e-3
