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

from conftest import fixed_point_limit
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
    """
    Each cycle reported comes back to itself, and perturbed returns or leaves as verify says.

    Integrated by another simulator, one period brings its state back; perturbed, it returns if
    verify calls it stable and leaves if not.

    test/independent_arm.py shares no code with the package (scipy's DOP853 with an event at
    every switch, the loop written out again). Over one period the state comes back within
    conftest.fixed_point_limit (Newton's stop, and the integration tolerance amplified by the
    largest multiplier; measured: 2.4e-9 and 9.7e-9). Started 1e-4 of
    the peak off in x1, the stable cycle's peaks come back to within a tenth of where they
    started off it in 8 periods (measured: 8.8e-8 -> 2.2e-10), the unstable one's move 100
    times farther away in 6 (3.8e-8 -> 1.2e-2).
    """
    from independent_arm import Arm, Ctrl, flow

    assert len(large.limit_cycles) >= 2         # the stable cycle and its unstable partner
    assert sorted(found.cycle.stable for found in large.limit_cycles) == [False, True]
    ctrl = Ctrl(LARGE.N, LARGE.L)
    for found in large.limit_cycles:
        c = found.cycle
        end, _ = flow(Arm(), ctrl, c.state, c.period)
        assert np.linalg.norm(end - c.state) < fixed_point_limit(c)
        off = c.state + np.array([1e-4 * c.amplitude, 0.0, 0.0, 0.0])
        _, peaks = flow(Arm(), ctrl, off, (8 if c.stable else 6) * c.period)
        away = np.abs(peaks[:, 1] - c.amplitude)
        if c.stable:
            assert away[-3:].max() < 0.1 * away[0], away
        else:
            assert away.max() > 100 * away[0], away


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


def test_verify_command_writes_the_json(large, tmp_path):
    """
    The verb writes what verify finds, says it on stdout, and exits 0.

    Its JSON is the in-process verification of the same gains, number for number; the
    gains are the ones given; the stable cycle is the study's missed one (peak 0.0297 rad,
    period 0.610 s) and the steady-state bound the study's 2.6e-6 rad (2.607e-6, the
    equilibria verb's); stdout counts the cycles and names the stable one's peak.
    """
    out = tmp_path / 'v.json'
    run = subprocess.run([sys.executable, '-m', 'friction_arm.cli', 'verify', '--no-progress',
                          '--gains', *map(str, LARGE.N + LARGE.L), '--json', str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    assert result.pop('model') == large.spec.as_mapping()          # the model verified
    assert result == json.loads(json.dumps(large.as_dict()))
    assert result['gains']['N'] == list(LARGE.N) and result['gains']['L'] == list(LARGE.L)
    stable, = [c for c in result['limit_cycles'] if c['stable']]
    assert (stable['peak'], stable['period']) == pytest.approx((0.0297, 0.610), abs=2e-3)
    assert result['steady_state_error_bound'] == pytest.approx(2.607e-6, rel=1e-3)
    assert run.stdout.startswith('limit-cycling: 2 limit cycle(s)')
    assert f"{stable['peak']:.4g}" in run.stdout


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
