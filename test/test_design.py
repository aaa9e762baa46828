"""
``design``: gains that avoid limit cycling, nominal and under friction uncertainty (issue 11).

The chart is computed once, on a real Dask cluster of two worker processes.
The recommendation is checked by methods other than the one that chose it:
``verify`` (many starts, shooting, continuation) must call it cycle-free,
and simulations at the recommended gains from the starts of verify and from
points on the cycles just below the boundary must all end with the arm
still to within a quarter of an encoder count. (The exact model keeps a
stable micro-cycle of a few micro-rad around the origin there, which reaches
up to a quarter past the extent of the equilibrium set: a finding, shown by
simulation and shooting, stated here and in the README.)
"""

import dataclasses
import json
import subprocess
import sys

from friction_arm import simulate
from friction_arm.analysis.design import (design, family, lower_compensation, UNCERTAIN,
                                          uncertainty_samples)
from friction_arm.analysis.shooting import find_cycle, guess_from_simulation
from friction_arm.analysis.verify import starts, verify
from friction_arm.model.spec import ModelSpec
from friction_arm.parallel import Sweep
import numpy as np
import pytest

ALPHAS = (1.0, 1.4)
MAX_ERROR = 1e-5          # rad: row 1's own bound
MARGIN = 0.5
ENCODER_COUNT = 3.84e-5    # rad


@pytest.fixture(scope='module')
def designed():
    """Return (chart, result) over alpha in [1, 1.4] for the nominal arm."""
    with Sweep(workers=2) as sweep:
        return design(ModelSpec(), *ALPHAS, MAX_ERROR, sweep, margin=MARGIN)


def test_uncertainty_samples_spread_over_the_box():
    """A Latin hypercube: each parameter within +-u, each of n strata of it used once."""
    arms = uncertainty_samples(ModelSpec(), 0.1, 5, seed=1)
    nominal = ModelSpec()
    for name in UNCERTAIN:
        shares = sorted(arm.value(name) / nominal.value(name) - 1 for arm in arms)
        assert all(-0.1 <= x <= 0.1 for x in shares)
        assert [int((x + 0.1) / 0.04) for x in shares] == [0, 1, 2, 3, 4]
    assert all(arm.controller_model == nominal.arm for arm in arms)     # the design is kept


def test_the_recommendation_is_past_the_robust_boundary(designed):
    """Least radius past the worst fold by the margin, error bound within the allowed one."""
    chart, result = designed
    rec = result['recommended']
    assert np.array_equal(chart.robust, chart.fold)            # no samples: the nominal fold
    k = int(np.argmin(np.abs(chart.alphas - rec['alpha'])))
    assert rec['r'] >= chart.robust[k] + MARGIN - 1e-9
    assert rec['r'] <= np.nanmin(chart.robust + MARGIN) + 1e-6 or \
        rec['steady_state_error_bound'] == pytest.approx(MAX_ERROR, rel=1e-4)
    assert rec['steady_state_error_bound'] <= MAX_ERROR
    spec = family(ModelSpec(), rec['r'], rec['alpha'])
    assert list(spec.gains.N) == pytest.approx(rec['N']) and \
        list(spec.controller_poles) == pytest.approx(rec['controller_poles'])


def test_verify_says_cycle_free_for_the_recommendation(designed):
    """The recommendation's own verification: no cycle, past the fold by the margin."""
    _, result = designed
    assert result['verified']['verdict'] == 'cycle-free'
    assert result['verified']['margin'] >= MARGIN - 1e-3
    # what is left is a stable micro-cycle, found by simulation and shot: a tenth of an
    # encoder count, yet past the equilibrium set's bound (a finding, in the README)
    micro, = result['verified']['micro_cycles']
    assert micro['stable'] and micro['peak'] > result['verified']['steady_state_error_bound']
    rec = result['recommended']
    late = simulate(family(ModelSpec(), rec['r'], rec['alpha']), [3.1, 0.0, 3.0, 0.0], 30.0)
    turns = late.extrema_xi[late.extrema_t > 25.0, 0]  # the simulation settles on it
    assert np.abs(turns).max() == pytest.approx(micro['peak'], rel=1e-3)


def test_the_recommendation_never_limit_cycles_from_many_starts(designed):
    """From verify's starts and from the cycles just below the boundary: still, to 1/4 count."""
    chart, result = designed
    rec = result['recommended']
    k = int(np.argmin(np.abs(chart.alphas - rec['alpha'])))
    below = verify(family(ModelSpec(), 0.97 * chart.fold[k], chart.alphas[k]))
    assert below.verdict == 'limit-cycling'
    on_cycles = [simulate(below.spec, f.cycle.state, f.cycle.period).xi[::50]
                 for f in below.limit_cycles]
    tried = list(starts()) + [xi for orbit in on_cycles for xi in orbit[:6]]
    spec = family(ModelSpec(), rec['r'], rec['alpha'])
    for xi0 in tried:
        traj = simulate(spec, xi0, 20.0)
        late = traj.xi[traj.t > 15.0, 0]
        # what is left is a micro-cycle around the origin (2.7e-6 rad at alpha 1.4 against
        # the equilibrium set's 2.2e-6): no motion of a quarter of an encoder count
        assert np.abs(late).max() < 0.25 * ENCODER_COUNT, f'from {xi0}'
        assert np.ptp(late) < 0.25 * ENCODER_COUNT, f'from {xi0}'


# a sampled arm of the +-10 % box (seed 0) whose static level lies below the nominal 0.5005
OVER_COMPENSATED = {'Fs': 0.466, 'Fc': 0.407, 'vs': 0.157, 'D': 0.078}


def test_an_over_compensated_arm_cycles_past_the_fold_until_compensated_lower():
    """
    Nominal compensation on an arm with less friction: a stable cycle at 1.8 x the fold.

    Shown by simulation (the study's start settles on it) and by shooting from there (its
    multipliers); with the compensation at the box's low end verify finds no cycle.
    """
    nominal = ModelSpec()
    arm = dataclasses.replace(nominal, design=nominal.arm).replace(**OVER_COMPENSATED)
    over = family(arm, 40.0, 1.0)                  # the fold III at alpha 1: r = 21.754
    late = simulate(over, [3.1, 0.0, 3.0, 0.0], 25.0)
    x1 = late.xi[late.t > 15.0, 0]
    assert np.ptp(x1) > 0.005                      # peak 0.0052 rad: a cycle, not a rest
    cycle = find_cycle(over, guess_from_simulation(over, (3.1, 0.0, 3.0, 0.0)))
    assert cycle.stable and cycle.amplitude == pytest.approx(np.ptp(x1) / 2, rel=0.02)

    lowered = family(lower_compensation(nominal, 0.1).replace(**OVER_COMPENSATED), 40.0, 1.0)
    assert lowered.controller_model.Fs == pytest.approx(0.9 * 0.5005)
    assert lowered.arm == over.arm
    assert verify(lowered).verdict == 'cycle-free'


def test_simulation_sees_cycles_of_a_few_encoder_counts():
    """
    The over-compensated arm at r = 100: a cycle of peak 6.7e-4 rad (17 counts), stable.

    Simulation settles on it (a swing above REST_SWING is not rest: the old threshold of
    0.01 rad called it rest) and shooting from there converges, to the swing simulated.
    """
    from friction_arm.analysis.shooting import REST_SWING

    nominal = ModelSpec()
    spec = family(dataclasses.replace(nominal, design=nominal.arm).replace(**OVER_COMPENSATED),
                  100.0, 1.0)
    late = simulate(spec, [3.1, 0.0, 3.0, 0.0], 25.0)
    swing = np.ptp(late.xi[late.t > 15.0, 0])
    assert REST_SWING < swing < 0.01
    cycle = find_cycle(spec, guess_from_simulation(spec, (3.1, 0.0, 3.0, 0.0)))
    assert cycle.stable and cycle.amplitude == pytest.approx(swing / 2, rel=0.01)
    assert cycle.amplitude == pytest.approx(6.69e-4, rel=0.01)


def test_compensating_the_low_end_makes_the_design_robust(tmp_path):
    """
    +-10 %: with Fs, Fc, vs compensated at 0.9 x nominal no fold is left to bound r.

    The error bound alone sets the radius; verify clears the nominal arm and every sample
    at it, and each sample, simulated from the study's start, rests within the bound.
    """
    out, plot = tmp_path / 'design.json', tmp_path / 'chart.png'
    run = subprocess.run([sys.executable, '-m', 'friction_arm.cli', 'design', '--alpha-min',
                          str(ALPHAS[0]), '--alpha-max', str(ALPHAS[1]),
                          '--max-steady-state-error', '1e-3', '--uncertainty', '0.1',
                          '--samples', '3', '--compensation', 'lower', '--workers', '2',
                          '--json', str(out), '--plot', str(plot)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    assert 'no fold of limit cycles' in result['no_fold'] and result['fold_curve'] == []
    rec = result['recommended']
    assert rec['controller_model']['Fs'] == pytest.approx(0.9 * 0.5005)
    assert result['model']['design']['Fs'] == pytest.approx(0.9 * 0.5005)
    assert rec['steady_state_error_bound'] == pytest.approx(1e-3, rel=1e-4)
    assert (rec['r'], rec['alpha']) == pytest.approx((82.80, 1.4), rel=1e-3)    # the README's
    assert result['verified']['verdict'] == 'cycle-free'
    assert [c['verdict'] for c in result['verified_samples']] == ['cycle-free'] * 3
    assert result['robust'] and result['rejected'] is None
    assert {'robust_fold_curve', 'settings', 'model'} <= set(result)
    assert {'r', 'alpha', 'N', 'L', 'controller_poles', 'observer_poles',
            'steady_state_error_bound'} <= set(rec)
    assert run.stdout.startswith('no fold boundary: no fold of limit cycles')
    assert 'robust: yes' in run.stdout and plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    arms = uncertainty_samples(lower_compensation(ModelSpec(), 0.1), 0.1, 3)
    assert [arm.value('Fs') for arm in arms] == \
        pytest.approx([c['parameters']['Fs'] for c in result['verified_samples']])
    for arm in arms:
        traj = simulate(family(arm, rec['r'], rec['alpha']), [3.1, 0.0, 3.0, 0.0], 20.0)
        late = traj.xi[traj.t > 15.0, 0]
        assert np.abs(late).max() <= rec['steady_state_error_bound'] * (1 + 1e-6)
        assert np.ptp(late) < 0.25 * ENCODER_COUNT


@pytest.mark.parametrize('args, message', [
    (['--alpha-min', '2', '--alpha-max', '1', '--max-steady-state-error', '1e-5'],
     'need 0 < alpha-min < alpha-max, got [2.0, 1.0]'),
    (['--alpha-min', '1', '--alpha-max', '2', '--max-steady-state-error', '-1'],
     'the allowed steady-state error must be positive, got -1.0'),
    (['--alpha-min', '1', '--alpha-max', '2', '--max-steady-state-error', '1e-5',
      '--uncertainty', '1.5'], 'uncertainty must be in [0, 1), got 1.5'),
    (['--alpha-min', '1', '--alpha-max', '2', '--max-steady-state-error', '1e-5',
      '--workers', '0'], '--workers must be at least 1, got 0'),
])
def test_design_refuses_bad_input_in_one_line(tmp_path, args, message):
    """Bad settings: one line, exit 2, nothing written."""
    out = tmp_path / 'design.json'
    run = subprocess.run([sys.executable, '-m', 'friction_arm.cli', 'design', *args,
                          '--json', str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == f'friction-arm design: error: {message}'
    assert not out.exists()
