"""
``verify``: whether the loop with given gains can limit-cycle (issue 11).

Each finding is checked by a second method: a cycle reported is a fixed
point of an independent simulation over one period, and a ``cycle-free``
verdict is checked by simulations from starts on the cycles just below the
fold, which must all come to rest within the steady-state error bound.
"""

import json
import subprocess
import sys

from friction_arm import ModelSpec, simulate
from friction_arm.analysis.verify import starts, trace_up, verify
from friction_arm.model.params import Gains
import numpy as np
import pytest

LARGE = Gains(N=(-3.016, -0.449), L=(21.2677, 101.8901))     # the study's large gains


@pytest.fixture(scope='module')
def large():
    """Return the verification of the study's large gains."""
    return verify(ModelSpec().with_gains(LARGE))


def test_the_study_large_gains_limit_cycle(large):
    """The stable cycle the study's single start missed: peak 0.0297 rad, period 0.610 s."""
    result = large.as_dict()
    assert result['verdict'] == 'limit-cycling'
    stable = [c for c in result['limit_cycles'] if c['stable']]
    assert len(stable) == 1
    assert stable[0]['peak'] == pytest.approx(0.0297, abs=2e-4)
    assert stable[0]['period'] == pytest.approx(0.610, abs=2e-3)
    assert stable[0]['start'] is not None and list(stable[0]['start']) != [3.1, 0.0, 3.0, 0.0]
    assert result['starts_tried'] == len(starts()) >= 20
    assert result['margin'] < 0                 # the gains lie below the fold of their cycle


def test_every_cycle_reported_is_a_cycle_of_the_loop(large):
    """Simulated independently over one period, each state comes back to itself."""
    spec = ModelSpec().with_gains(LARGE)
    assert len(large.limit_cycles) >= 2         # the stable cycle and its unstable partner
    for found in large.limit_cycles:
        c = found.cycle
        end = simulate(spec, c.state, c.period, tol=1e-10).final_state
        assert np.linalg.norm(end - c.state) < 1e-6 * max(1.0, np.linalg.norm(c.state))
        assert c.stable == bool(np.all(np.abs(c.floquet_multipliers[1:]) < 1))


def test_gains_past_the_fold_are_cycle_free_and_stay_so_from_the_cycles_below():
    """
    Poles at radius 18 (row-1 angles) are past the fold at r = 14.73: no cycle.

    Second method: the stable and unstable cycles at r = 14.7, just below the
    fold, are starts for simulations at r = 18; every one comes to rest
    within the steady-state error bound.
    """
    spec = ModelSpec().replace(r=18.0)
    result = verify(spec)
    assert result.verdict == 'cycle-free' and result.limit_cycles == []
    assert result.margin == pytest.approx(18.0 - 14.734, abs=2e-3)
    below = verify(ModelSpec().replace(r=14.7))
    assert below.verdict == 'limit-cycling' and len(below.limit_cycles) == 2
    branch = trace_up(below.spec, below.limit_cycles[0].cycle, 20.0, 14.7)
    assert branch.ends == 'folded'
    for found in below.limit_cycles:
        traj = simulate(spec, found.cycle.state, 30.0)
        assert abs(traj.final_state[0]) <= result.steady_state_error_bound * (1 + 1e-9)
        assert np.ptp(traj.xi[traj.t > 25.0, 0]) < 1e-9         # at rest


def test_verify_command_writes_the_json(tmp_path):
    """The verb: JSON keys of the issue, a summary on stdout, exit 0."""
    out = tmp_path / 'v.json'
    run = subprocess.run([sys.executable, '-m', 'friction_arm.cli', 'verify', '--no-progress',
                          '--gains', *map(str, LARGE.N + LARGE.L), '--json', str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    assert {'verdict', 'limit_cycles', 'starts_tried', 'steady_state_error_bound',
            'margin'} <= set(result)
    assert {'peak', 'period', 'stable', 'floquet_multipliers', 'start'} <= \
        set(result['limit_cycles'][0])
    assert run.stdout.startswith('limit-cycling: 2 limit cycle(s)')


@pytest.mark.parametrize('args, message', [
    (['--gains', '-0.26', '-0.06', '2.3077', '1.4793', '--tol', '0.5'],
     'friction-arm verify: error: --tol must be in (0, 1e-2), got 0.5'),
    (['--controller-poles', '1', '2', '--observer-poles', '-3', '1'],
     'friction-arm verify: error: unstable pole pair 1.0 +- 2.0i: the real part must be negative'),
])
def test_verify_refuses_bad_input_in_one_line(tmp_path, args, message):
    """Bad input: one line on stderr, exit 2, no JSON written."""
    out = tmp_path / 'v.json'
    run = subprocess.run([sys.executable, '-m', 'friction_arm.cli', 'verify', *args,
                          '--json', str(out)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.strip() == message
    assert not out.exists()
