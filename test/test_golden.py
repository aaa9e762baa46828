"""
The package's numbers stay what they were before the ModelSpec refactor.

``data/golden.json`` was written by the code before it (commit 6c6cb70): Table 3
by shooting, three 40 s simulations, two cycles, a monodromy matrix, the
equilibrium set of the large gains and the sampled plant under each in-sample
effect. Everything must agree to 1e-10 (relative, 1e-13 absolute for values
that are zero up to rounding); counts exactly. Two results of shooting are
held to their own accuracy instead: since the kernels no longer inline the
model into the integrator (issue 18), their floating-point operations are
grouped otherwise, which moved the converged cycle of the large gains by
1.9e-9 relative (Newton stops at 1e-8) and the row-1 monodromy matrix by
1.7e-10 of its largest entry (its integration tolerance is 1e-9).
"""

import json
from pathlib import Path

from friction_arm.analysis.equilibria import equilibrium_set
from friction_arm.analysis.reference import reproduce_table3
from friction_arm.analysis.response import limit_cycle, steady_state_error
from friction_arm.analysis.shooting import find_cycle, NEWTON_TOL
from friction_arm.model.controller import ControllerSettings, DiscreteController
from friction_arm.model.effects import Effects
from friction_arm.model.gains import radius_gains
from friction_arm.model.params import LARGE_GAINS, ROW1_GAINS
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import flow, simulate
from friction_arm.sim.sampled import PlantStepper
import numpy as np
import pytest

GOLDEN = json.loads((Path(__file__).parent / 'data' / 'golden.json').read_text())
RTOL, ATOL = 1e-10, 1e-13


def same(value, reference, rtol=RTOL):
    if isinstance(reference, dict):
        assert set(value) == set(reference)
        for key in reference:
            same(value[key], reference[key], rtol)
    elif isinstance(reference, list):
        assert len(value) == len(reference)
        for v, r in zip(value, reference):
            same(v, r, rtol)
    elif isinstance(reference, (bool, str)) or reference is None:
        assert value == reference
    elif isinstance(reference, int):
        assert value == reference
    else:
        np.testing.assert_allclose(value, reference, rtol=rtol, atol=ATOL)


def test_table3_unchanged():
    rows = [{k: r[k] for k in ('amplitude', 'period', 'newton_iterations')}
            | {'abs_mu': sorted(abs(complex(*m)) for m in r['floquet_multipliers'])}
            for r in reproduce_table3()]
    same(rows, GOLDEN['table3'])


@pytest.mark.parametrize('name, gains, xi0', [
    ('row1', ROW1_GAINS, (3.1, 0, 3, 0)), ('large', LARGE_GAINS, (3.1, 0, 3, 0)),
    ('large_small_start', LARGE_GAINS, (0.05, 0, 0, 0))])
def test_simulations_unchanged(name, gains, xi0):
    tr = simulate(ModelSpec(gains=gains), xi0, 40.0)
    cycle = limit_cycle(tr)          # its spreads are the integration's error: not golden
    same({'final_state': tr.final_state.tolist(), 'events': len(tr.events),
          'n_steps': tr.n_steps,
          'limit_cycle': cycle and {k: cycle[k] for k in ('amplitude', 'period')},
          'steady_state_error': steady_state_error(tr)}, GOLDEN['simulate_' + name])


def test_cycles_monodromy_and_equilibria_unchanged():
    c = find_cycle(ModelSpec(gains=LARGE_GAINS))
    same({'amplitude': c.amplitude, 'period': c.period}, {
        key: GOLDEN['cycle_large'][key] for key in ('amplitude', 'period')})
    same(c.state.tolist(), GOLDEN['cycle_large']['state'], rtol=NEWTON_TOL)
    F = find_cycle(ModelSpec(gains=radius_gains(17.0)),
                   ((0.00109, -0.12242, 0.00241, -0.07204), 0.4176))
    same({'amplitude': F.amplitude, 'period': F.period,
          'abs_mu': sorted(abs(m) for m in F.floquet_multipliers)}, GOLDEN['cycle_F17'])
    row1 = ModelSpec(gains=ROW1_GAINS)
    c1 = find_cycle(row1)
    monodromy = flow(row1, c1.state, c1.period).jacobian.ravel()
    reference = GOLDEN['monodromy_row1']
    assert np.max(np.abs(monodromy - reference)) <= 1e-9 * np.max(np.abs(reference))
    same(equilibrium_set(ModelSpec(gains=LARGE_GAINS)).as_dict(), GOLDEN['equilibria_large'])


@pytest.mark.parametrize('name, effects', [
    ('none', Effects()), ('gravity', Effects(gravity=0.05)),
    ('cogging', Effects(cogging_amplitude=0.03, cogging_period=0.1)),
    ('asym', Effects(coulomb_negative=0.05)), ('offset', Effects(torque_offset=0.02))])
def test_sampled_plant_unchanged(name, effects):
    stepper = PlantStepper(ModelSpec(effects=effects), (0.3, 0.0))
    controller = DiscreteController(ControllerSettings(), (0.3, 0.0))
    y = 0.3
    for _ in range(5000):
        u, _, _ = controller.update(y)
        y = float(stepper.step(u, 2e-4)[0])
    same({'x': stepper.x.tolist(), 'events': stepper.n_events}, GOLDEN['plant_' + name])
