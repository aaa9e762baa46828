"""
The model-gap workflow on bags of the loop, one hidden effect per bag.

Every bag is a lockstep run of plant and controller (1.5 s from
x = [3.1, 0], gains of the pole radius r = 10, alpha = 1.2) whose arm has one
effect of the library switched on with parameters drawn at random (seeded,
so that a failure repeats); the workflow is told nothing about it. For each,
the right candidate must be named, its parameters must come back within
20 % (the effects of the angle sit at a phase drawn at random, which must come
back within 0.1 rad), and the short-horizon error (the main gap metric) must
shrink at least 5 times. On clean data (encoder noise only) the verdict must be no-gap, and
with the true effect left out of the candidates it must be unexplained.

The README's bag (config/hidden_offset.yaml) is recorded from plant and
controller nodes by ``friction-arm experiment`` once, to show that the bag
writer fed by the in-process sampled loop (sim.sampled.sampled_loop: the
plant node's SampledArm and the controller node's DiscreteController) gives
the nodes' bag sample for sample
(test_the_sampled_loop_is_the_experiment_sample_for_sample); every other bag
here is written so, in a fraction of the time. Realtime node bags are
test_realtime's.
"""

from __future__ import annotations

import json

from conftest import next_domain, rclpy_available
from friction_arm.gap import metrics
import numpy as np
import pytest
import yaml

SEED = 20261215
DURATION = 1.5
POLES = {'controller_poles': [-5.0, 8.660254], 'observer_poles': [-6.0, 10.392305]}
PARAMETER_TOL = 0.2      # relative
ANGLE_TOL = 0.1          # rad
SHRINK = 5.0


def draw(rng) -> dict:
    """Return {case: (effects, plant_model changes, candidate, true parameters)}."""
    def u(lo, hi):
        return float(rng.uniform(lo, hi))

    sign = [float(s) for s in rng.choice([-1.0, 1.0], size=3)]
    offset = sign[0] * u(0.02, 0.06)
    gravity = sign[1] * u(0.1, 0.3)
    cogging = {'cogging_amplitude': u(0.02, 0.05), 'cogging_period': u(0.08, 0.3)}
    coulomb = u(0.03, 0.07) if sign[2] > 0 else -u(0.04, 0.1)
    scale = u(0.8, 0.92)
    arm = {'Fc': 0.4195 * scale, 'Fs': 0.5005 * scale}
    return {
        'torque_offset': ({'torque_offset': offset}, {}, {'torque_offset': offset}),
        'gravity': ({'gravity': gravity}, {}, {'gravity': gravity}),
        'cogging': (cogging, {}, cogging),
        'coulomb_negative': ({'coulomb_negative': coulomb}, {}, {'coulomb_negative': coulomb}),
        'stribeck_exponent': ({'stribeck_exponent': u(1.0, 1.3)}, {}, None),
        'torque_delay': ({'torque_delay': int(rng.integers(8, 21))}, {}, None),
        'torque_saturation': ({'torque_saturation': u(0.6, 1.5)}, {}, None),
        'reidentify': ({}, arm, arm),
        # a negative-side break-away level between Fc and Fs - 0.06: the arm keeps moving (a
        # higher level sticks it for good, and the data cannot tell how much higher)
        'static_negative': ({'static_negative': -u(0.06, 0.08)}, {}, None),
        'friction_ripple': ({'friction_ripple': float(rng.choice([-1.0, 1.0])) * u(0.15, 0.3),
                             'friction_ripple_period': u(0.1, 0.4)}, {}, None),
        'frictional_memory': ({'bristle_stiffness': u(400.0, 2000.0)}, {}, None),
        # an encoder of 12 600 to 31 400 counts a turn where the model has the rig's 164 000
        'encoder_quantisation': ({'encoder_resolution': u(2e-4, 5e-4)}, {}, None),
        # a controller slower than the model assumes: 0.3 to 4 samples late at 5 kHz, jittering
        'transport_latency': ({'transport_latency': (late := u(0.3, 4.0) * 2e-4),
                               'latency_jitter': u(0.05, 0.2) * 2e-4}, {},
                              {'transport_latency': late}),
    }


def phased(cases: dict, rng) -> dict:
    """
    Return ``cases`` with the effects of the angle at a phase drawn in [-1.5, 1.5] rad.

    From a generator of their own, so that every other draw stays as it was.
    """
    out = dict(cases)
    for case, phase in (('gravity', 'gravity_angle'), ('cogging', 'cogging_phase'),
                        ('friction_ripple', 'friction_ripple_phase')):
        effects, arm, true = cases[case]
        drawn = {phase: float(rng.uniform(-1.5, 1.5))}
        out[case] = ({**effects, **drawn}, arm, true and {**true, **drawn})
    return out


CASES = phased(draw(np.random.default_rng(SEED)), np.random.default_rng(SEED + 1))


def _written(folder, name, effects, plant_model):
    """Write the bag the nodes would record, from the in-process sampled loop."""
    from friction_arm.bags import write_sampled_run
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.model.effects import Effects
    from friction_arm.model.gains import gains_from_poles
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.sampled import sampled_loop

    spec = ModelSpec(effects=Effects(**effects)).replace(**plant_model)
    settings = ControllerSettings(gains=gains_from_poles(POLES['controller_poles'],
                                                         POLES['observer_poles']))
    run = sampled_loop(spec, settings, (3.1, 0.0), (3.0, 0.0), DURATION)
    return write_sampled_run(folder / name, run, settings)


def _written_config(bag, config):
    """Write the bag of experiment ``config`` from the in-process sampled loop to ``bag``."""
    from friction_arm.bags import write_sampled_run
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.sampled import sampled_loop

    run = sampled_loop(ModelSpec(arm=config.plant_model, effects=config.effects),
                       config.settings, config.initial_state, config.initial_estimate,
                       config.duration)
    return write_sampled_run(bag, run, config.settings)


NODE_BAGS = {'shipped'}     # recorded from the nodes: tests marked ros (the rest: in-process)


class Bags(dict):
    """
    The bags of the module, each made when a test first asks for it: bags[name].

    A case's bag (CASES), ``clean`` (encoder noise 2e-5 rad), ``shipped``
    (the shipped config hidden_offset.yaml, recorded from the nodes) or
    ``offset`` (the same config's run written from the in-process sampled
    loop, which is the nodes' sample for sample: the test of ``shipped``
    shows it); tests of the bags in NODE_BAGS are marked ``ros``.
    """

    def __init__(self, folder):
        super().__init__()
        self.folder = folder

    def __missing__(self, name):
        from friction_arm.experiment.config import load_config, shipped_config
        from friction_arm.experiment.runner import run_experiment

        if name in NODE_BAGS and not rclpy_available():
            pytest.skip('rclpy (ros-jazzy wheels) not installed')
        if name == 'clean':
            bag = _written(self.folder, 'clean', {'encoder_noise': 2e-5, 'seed': 3}, {})
        elif name == 'offset':
            bag = _written_config(self.folder / 'offset', load_config(
                shipped_config('hidden_offset.yaml')))
        elif name == 'shipped':
            bag = self.folder / 'hidden_offset'
            run_experiment(load_config(shipped_config('hidden_offset.yaml')), bag,
                           domain_id=next_domain(), quiet=True)
        else:
            effects, arm, _ = CASES[name]
            bag = _written(self.folder, name, effects, arm)
        self[name] = bag
        return bag


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Return the module's :class:`Bags`."""
    return Bags(tmp_path_factory.mktemp('gap'))


@pytest.fixture(scope='module')
def sweep():
    from friction_arm.parallel import Sweep

    with Sweep(workers=2) as s:
        yield s


def _explain(bag, sweep, names=None):
    from friction_arm.gap.runs import runs_from_bags
    from friction_arm.gap.selection import explain

    return explain(runs_from_bags([bag]), names=names, sweep=sweep)


@pytest.mark.parametrize('case', [pytest.param(case, marks=pytest.mark.ros)
                                  if case in NODE_BAGS else case for case in CASES])
def test_the_hidden_effect_is_named_and_the_gap_shrinks(case, bags, sweep):
    effects, arm, true = CASES[case]
    result = _explain(bags[case], sweep)
    assert result.verdict == 'effect-found', result.reason
    if case == 'torque_delay':            # whole samples: the one delay candidate names it
        case, true = 'transport_latency', {'transport_latency': effects['torque_delay'] * 2e-4}
    assert result.missing_effect == case
    true = true or effects
    for name, value in true.items():
        if name.endswith(('_angle', '_phase')):
            assert abs(result.effect_parameters[name] - value) < ANGLE_TOL, name
        else:
            assert result.effect_parameters[name] == pytest.approx(value, rel=PARAMETER_TOL), name
    before, after = result.gap_before[metrics.MAIN], result.gap_after[metrics.MAIN]
    assert before >= SHRINK * after, (before, after)


def test_clean_data_has_no_gap(bags, sweep):
    result = _explain(bags['clean'], sweep)
    assert result.verdict == 'no-gap', result.reason
    assert result.missing_effect is None and result.augmented is None


def test_an_effect_left_out_of_the_candidates_is_unexplained(bags, sweep):
    from friction_arm.gap.candidates import library

    others = [name for name in library() if name != 'gravity']
    result = _explain(bags['gravity'], sweep, others)
    assert result.verdict == 'unexplained', result.reason
    assert result.missing_effect is None


def test_clean_bags_of_another_simulator_have_no_gap(tmp_path, sweep):
    """
    A clean bag of a simulator written apart from the package's (test/independent_arm.py).

    A continuous-time controller and its own noise (1.5e-5 rad, quantised to the
    rig's 3.84e-5): no-gap. Its rigs with effects are test_gap_rigs's.
    """
    from friction_arm.bags import write_experiment
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.model.gains import gains_from_poles
    from independent_arm import Arm, Ctrl, run

    gains = gains_from_poles(POLES['controller_poles'], POLES['observer_poles'])
    r = run(Arm(), Ctrl(gains.N, gains.L), (3.1, 0.0), (3.0, 0.0), DURATION,
            noise_std=1.5e-5, seed=101)
    bag = write_experiment(tmp_path / 'clean', r['t'], r['y'], torque=r['u'],
                           configs=[(0.0, ControllerSettings(gains=gains).as_config())],
                           effort=r['w'], estimate=r['xhat'])
    result = _explain(bag, sweep)
    assert result.verdict == 'no-gap', result.reason


def test_explain_gap_command_writes_json_model_and_report(bags, sweep, tmp_path, capsys):
    """
    The command on the bag of config/hidden_offset.yaml, as the README shows it.

    It names torque_offset, fitted to the config's 0.03 N m, and the
    short-horizon error drops from 2.67e-4 to below the encoder's noise
    (1.1e-5 rad); the JSON has every key, the augmented model file loads, and
    the report holds its tables and four figures.
    """
    from friction_arm.cli import main
    from friction_arm.model.spec import load_model

    out = tmp_path / 'gap.json'
    assert main(['explain-gap', str(bags['offset']), '--json', str(out), '--report',
                 str(tmp_path / 'report'), '--scheduler', sweep.cluster.scheduler_address]) == 0
    result = json.loads(out.read_text())
    for key in ('gap_before', 'where', 'missing_effect', 'verdict', 'effect_parameters',
                'candidates', 'gap_after', 'augmented_model'):
        assert key in result
    assert result['verdict'] == 'effect-found' and result['missing_effect'] == 'torque_offset'
    assert {'name', 'score', 'parameters', 'gap_after'} <= set(result['candidates'][0])
    assert result['where']['phase'] in metrics.PHASES
    assert result['effect_parameters']['torque_offset'] == pytest.approx(0.03, rel=0.01)
    assert result['gap_before'][metrics.MAIN] == pytest.approx(2.67e-4, rel=0.05)
    assert result['gap_after'][metrics.MAIN] < 1e-5
    assert result['noise_floor'] == pytest.approx(1.1e-5, rel=0.05)
    augmented = load_model(result['augmented_model'])
    assert augmented.effects.torque_offset == result['effect_parameters']['torque_offset']
    assert augmented.effects.active() == ['torque_offset']
    report = (tmp_path / 'report' / 'report.md').read_text()
    assert 'torque_offset' in report
    for figure in ('time_series.png', 'phase_plane.png', 'friction_map.png', 'metrics.png'):
        assert f'({figure})' in report and (tmp_path / 'report' / figure).stat().st_size > 1000
    assert 'effect-found' in capsys.readouterr().out


@pytest.mark.ros
def test_the_sampled_loop_is_the_experiment_sample_for_sample(bags):
    """
    The in-process sampled loop (the gap workflow's model) records what the nodes recorded.

    Plant and controller nodes in lockstep against sim.sampled.sampled_loop
    of the same arm, controller and start (the config's x(0) = [3.1, 0]; the
    run's own x0 is its first sample, quantised): every encoder sample and
    torque equal.
    """
    from friction_arm.gap.runs import runs_from_bags
    from friction_arm.model.effects import Effects
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.sampled import sampled_loop

    run, = runs_from_bags([bags['shipped']])
    sim = sampled_loop(ModelSpec(effects=Effects(torque_offset=0.03)), run.settings,
                       (3.1, 0.0), run.xhat0, float(run.t[-1]))
    np.testing.assert_array_equal(sim.y, run.y)
    np.testing.assert_array_equal(sim.torque, run.commands)


def test_the_augmented_model_runs_in_simulate_and_the_experiment(tmp_path, capsys):
    """
    A model file with an effect per sample: simulate runs the sampled loop, cycle refuses.

    An experiment config takes the same file as its plant_model.
    """
    from friction_arm.cli import main
    from friction_arm.experiment.config import load_config

    model = tmp_path / 'augmented.yaml'
    model.write_text(yaml.safe_dump({'model': {'Fc': 0.41}, 'effects': {'torque_delay': 5},
                                     'gains': {'N': [-0.26, -0.06], 'L': [2.3077, 1.4793]}}))
    out = tmp_path / 'sim.json'
    assert main(['simulate', '--model', str(model), '--t-end', '2', '--json', str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary['sample_rate'] == 5000.0 and summary['samples'] == 10001
    assert summary['model']['effects'] == {'torque_delay': 5}
    assert main(['cycle', '--model', str(model)]) == 2
    assert 'torque_delay act on the sampled loop only' in capsys.readouterr().err
    config = tmp_path / 'config.yaml'
    config.write_text(yaml.safe_dump({'duration': 1.0, 'plant_model': 'augmented.yaml',
                                      **POLES}))
    cfg = load_config(config)
    assert cfg.plant_model.Fc == 0.41 and cfg.effects.torque_delay == 5
    assert cfg.settings.params.Fc == 0.4195               # the controller keeps its model
    config.write_text(yaml.safe_dump({'duration': 1.0, 'plant_model': 'augmented.yaml',
                                      'effects': {'gravity': 0.1}, **POLES}))
    with pytest.raises(Exception, match='give the effects there'):
        load_config(config)


@pytest.mark.ros
@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_the_plant_node_takes_a_model_file(nodes, tmp_path):
    """The plant's model_file gives arm and effects; a model.* or effects.* beside is refused."""
    model = tmp_path / 'augmented.yaml'
    model.write_text(yaml.safe_dump({'model': {'Fc': 0.41}, 'effects': {'gravity': 0.05}}))
    plant = nodes.start('plant', f'model_file:={model}', 'start_timeout:=0.5')
    plant.wait(60)
    assert 'plant effects on: gravity' in nodes.log('plant')
    refused = nodes.start('plant', f'model_file:={model}', 'effects.gravity:=0.1')
    assert refused.wait(60) == 2
    assert f'model_file {model} gives the arm and its effects; do not set effects.gravity' \
        in nodes.log('plant')


@pytest.mark.parametrize('args, message', [
    (['/nonexistent/bag'], 'nonexistent'),
    (['BAG', '--candidates', 'gravity', 'friction_memory'], "unknown candidate 'friction_memory'"),
    (['BAG', '--candidates', 'gravity', '--exclude', 'gravity'], 'no candidate left'),
])
def test_explain_gap_refuses_bad_input_with_one_line(args, message, bags, tmp_path, capsys):
    from friction_arm.cli import main

    out = tmp_path / 'gap.json'
    args = [str(bags['gravity']) if a == 'BAG' else a for a in args]      # any bag
    assert main(['explain-gap', *args, '--json', str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count('\n') == 1
    assert list(tmp_path.iterdir()) == []


def _measured(arm, poles, start, rng):
    """
    Return (peak, period, steady-state error) the other simulator's arm gives from ``start``.

    test/independent_arm.py integrates the continuous loop for 40 s; a cycle
    is read off its last maxima of x1 (their largest, their mean spacing),
    rest where x1 moved less than 1e-6 rad over the last 10 s. Peak and
    period carry a lab's measurement error, 0.3 % (standard deviation).
    """
    from friction_arm.model.gains import gains_from_poles
    from independent_arm import Ctrl, flow

    gains = gains_from_poles(*poles)
    end, peaks = flow(arm, Ctrl(gains.N, gains.L), start, 40.0, rtol=1e-9, atol=1e-12)
    late = peaks[peaks[:, 0] > 30.0]
    if len(late) < 2 or np.ptp(late[:, 1]) + abs(late[-1, 1] - end[0]) < 1e-6:
        return None, None, abs(end[0])
    noise = 1.0 + 3e-3 * rng.standard_normal(2)
    return late[:, 1].max() * noise[0], np.diff(late[:, 0]).mean() * noise[1], None


def _table(path, arm, rng):
    """
    Write the table of cycles the other simulator's ``arm`` gives, as a lab would keep it.

    Table 3's rows 1 and 4 with the start known (the study's for row 1, one on
    the cycle for row 4, whose study start comes to rest) and with the same
    measurements but the start left out, and the study's large gains (poles
    -10 +- 4i, -12 +- 4i) from its start: they settle, and the row holds the
    steady-state error alone.
    """
    from friction_arm.analysis.reference import TABLE3
    from friction_arm.gap import cycles

    study, near = (3.1, 0.0, 3.0, 0.0), (0.05, 0.0, 0.0, 0.0)
    runs = [(TABLE3[0], study), (TABLE3[3], near)]
    rows = []
    for ref, start in runs:
        poles = (ref['controller_poles'], ref['observer_poles'])
        measured = _measured(arm, poles, start, rng)
        rows += [(poles, start, measured), (poles, None, measured)]
    large = ((-10.0, 4.0), (-12.0, 4.0))
    rows.append((large, study, _measured(arm, large, study, rng)))
    with open(path, 'w') as stream:
        stream.write(','.join(cycles.COLUMNS) + '\n')
        for (controller, observer), start, measured in rows:
            values = [*controller, *observer, *(start or ('',) * 4), *measured]
            stream.write(','.join('' if v is None else str(v) for v in values) + '\n')


def test_a_table_of_cycles_names_the_effect(sweep, tmp_path, capsys):
    """
    --cycles: what another simulator's arm with a Stribeck exponent of 1.5 does, as a lab's table.

    The table comes from test/independent_arm.py (not from the predictor the fit
    uses), with 0.3 % of measurement error on peak and period: known starts
    (simulated) and unknown ones (shot from the model's own search), and a row
    that settles. The exponent comes back to 2 %, the cycle error (0.24 here) drops
    ten times and to the tolerance, and the JSON has the same keys as for bags.
    """
    from friction_arm.cli import main
    from friction_arm.gap.cycles import CYCLE_TOL
    from independent_arm import Arm

    table = tmp_path / 'cycles.csv'
    _table(table, Arm(delta=1.5), np.random.default_rng(SEED))
    out = tmp_path / 'gap.json'
    assert main(['explain-gap', '--cycles', str(table), '--candidates', 'stribeck_exponent',
                 'torque_offset', 'gravity', '--json', str(out), '--report',
                 str(tmp_path / 'report'), '--scheduler', sweep.cluster.scheduler_address]) == 0
    result = json.loads(out.read_text())
    assert result['verdict'] == 'effect-found', result['reason']
    assert result['missing_effect'] == 'stribeck_exponent'
    assert result['effect_parameters']['stribeck_exponent'] == pytest.approx(1.5, rel=0.02)
    before, after = result['gap_before']['cycle_error'], result['gap_after']['cycle_error']
    assert before > 4 * CYCLE_TOL and after <= CYCLE_TOL and before > 10 * after
    assert sorted(w['row'] for w in result['where']['rows']) == [1, 2, 3, 4, 5]
    assert (tmp_path / 'report' / 'metrics.png').exists()
    assert 'effect-found' in capsys.readouterr().out


def test_a_table_no_candidate_or_pair_explains_stays_unexplained(sweep, tmp_path):
    """
    --cycles of an arm on a shaking base (an effect outside the library): unexplained.

    The table comes from test/independent_arm.py, whose base shakes the arm
    with 0.06 N m at 3 Hz; no single candidate fits it, so the pairs are
    tried, none fits either, and no name is given.
    """
    from friction_arm.cli import main
    from independent_arm import Arm

    table = tmp_path / 'cycles.csv'
    _table(table, Arm(shake=(0.06, 3.0)), np.random.default_rng(SEED))
    out = tmp_path / 'gap.json'
    assert main(['explain-gap', '--cycles', str(table), '--candidates', 'stribeck_exponent',
                 'torque_offset', 'gravity', '--json', str(out),
                 '--scheduler', sweep.cluster.scheduler_address]) == 0
    result = json.loads(out.read_text())
    assert result['verdict'] == 'unexplained', result['reason']
    assert result['missing_effect'] is None and result['augmented_model'] is None
    assert len(result['pairs']) == 2 and 'best pair' in result['reason']


def test_a_malformed_table_is_one_line(tmp_path, capsys):
    from friction_arm.cli import main

    table = tmp_path / 'cycles.csv'
    table.write_text('controller_pole_re,controller_pole_im\n-2.5,1.9\n')
    assert main(['explain-gap', '--cycles', str(table)]) == 2
    err = capsys.readouterr().err
    assert 'column(s) observer_pole_re' in err and err.count('\n') == 1
    table.write_text('controller_pole_re,controller_pole_im,observer_pole_re,observer_pole_im,'
                     'x1_0,x2_0,xhat1_0,xhat2_0,peak,period,steady_state_error\n'
                     '2.5,1.9,-2.5,1.2,,,,,0.2,,\n')
    assert main(['explain-gap', '--cycles', str(table)]) == 2
    assert 'peak and period go together' in capsys.readouterr().err


def test_replay_from_the_true_states_is_the_sampled_loop():
    """
    sim.replay from the states the sampled loop passed through predicts it exactly.

    With a delay of 7 samples, the replay of the arm that has it is exact, and
    the replay of one with 6 is not: the commands line up with their samples.
    """
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.model.effects import Effects
    from friction_arm.model.gains import radius_gains
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.replay import replay
    from friction_arm.sim.sampled import sampled_loop

    spec = ModelSpec(effects=Effects(torque_delay=7, gravity=0.1, encoder_resolution=0.0))
    settings = ControllerSettings(gains=radius_gains(10.0, 1.2))
    run = sampled_loop(spec, settings, (3.1, 0.0), (3.0, 0.0), 0.5)
    starts, n = np.arange(50, 2000, 300), 250
    measured = np.concatenate([run.x[s + 1:s + 1 + n, 0] for s in starts])
    lengths = np.full(starts.size, n)
    exact = replay(spec, run.torque, 2e-4, starts, run.x[starts], lengths)
    np.testing.assert_allclose(exact, measured, rtol=0, atol=1e-12)
    shifted = replay(spec.replace(torque_delay=6), run.torque, 2e-4, starts, run.x[starts],
                     lengths)
    assert np.abs(shifted - measured).max() > 1e-5


def test_a_report_never_replaces_a_folder_of_other_files(tmp_path, capsys):
    from friction_arm.cli import main
    from friction_arm.gap.cycles import COLUMNS

    folder = tmp_path / 'results'
    folder.mkdir()
    (folder / 'thesis.tex').write_text('keep me')
    table = tmp_path / 'cycles.csv'
    table.write_text(','.join(COLUMNS) + '\n-2.519,1.911,-2.519,1.198,,,,,0.2,2.0,\n')
    assert main(['explain-gap', '--cycles', str(table), '--report', str(folder)]) == 2
    assert 'holds other files than a report (thesis.tex' in capsys.readouterr().err
    assert (folder / 'thesis.tex').read_text() == 'keep me'


def test_a_canonical_phase_is_the_same_torque_within_a_half_turn():
    """The canonical phase gives the same a sin(x + phase) on a grid, in [-pi/2, pi/2)."""
    from friction_arm.model.effects import canonical_phase

    x = np.linspace(-7.0, 7.0, 101)
    for phase in np.linspace(-9.0, 9.0, 37):
        for a in (0.3, -0.2):
            b, folded = canonical_phase(a, phase)
            assert -np.pi / 2 <= folded < np.pi / 2
            np.testing.assert_allclose(b * np.sin(x + folded), a * np.sin(x + phase),
                                       atol=1e-12)


def test_the_verdict_ranks_only_what_the_data_can_rank():
    """
    The verdict of made-up scores (limit 2.5e-5, floor 1e-5): ties, nesting, pairs, nominal.

    Below the floor a ratio says nothing (2.2e-6 against 4.3e-6: ambiguous);
    above it CLEARLY does (1e-6 against 1.2e-5 names the first); a candidate
    holding another's parameters yields to it; a pair counts only when no
    single fits and it beats every single CLEARLY; the nominal model fitting
    is no-gap.
    """
    from friction_arm.gap.candidates import Fit
    from friction_arm.gap.selection import judge

    def fit(name, score, *parameters):
        return Fit(name, dict.fromkeys(parameters or (name,), 0.0), score, score)

    limit, floor = 2.5e-5, 1e-5
    ripple, cogging = fit('friction_ripple', 2.2e-6), fit('cogging', 4.3e-6)
    assert judge(1e-3, limit, floor, [ripple, cogging])[:2] == ('ambiguous', [ripple, cogging])
    far = fit('cogging', 1.2e-5)
    assert judge(1e-3, limit, floor, [ripple, far])[:2] == ('effect-found', [ripple])
    assert judge(1e-3, limit, floor, [ripple, fit('cogging', 3.2e-6)])[0] == 'ambiguous'
    one = fit('coulomb_negative', 2e-6)
    both = fit('asymmetric_friction', 1.9e-6, 'coulomb_negative', 'static_negative')
    assert judge(1e-3, limit, floor, [both, one])[:2] == ('effect-found', [one])
    singles = [fit('gravity', 3e-4), fit('torque_saturation', 5e-4)]
    pair = fit('gravity + torque_saturation', 2e-6, 'gravity', 'torque_saturation')
    verdict, chosen, reason = judge(1e-2, limit, floor, singles, [pair])
    assert (verdict, chosen) == ('effect-found', [pair]) and 'no single candidate' in reason
    close = [fit('gravity', 3e-5), *singles[1:]]
    assert judge(1e-2, limit, floor, close, [fit('a + b', 2.4e-5, 'a', 'b')])[0] == \
        'unexplained'                                  # fits, but not CLEARLY better
    assert judge(1e-2, limit, floor, singles, [fit('a + b', 3e-5, 'a', 'b')])[0] == \
        'unexplained'                                  # does not fit
    assert judge(2e-5, limit, floor, [ripple])[0] == 'no-gap'
    one_short = fit('coulomb_negative', 3.5e-5)              # within CLEARLY, but no fit
    both_fit = fit('asymmetric_friction', 2.4e-5, 'coulomb_negative', 'static_negative')
    assert judge(1e-3, limit, floor, [both_fit, one_short])[:2] == ('effect-found', [both_fit])
    assert judge(2.6e-5, limit, floor, [fit('gravity', 2.4e-5), fit('cogging', 2.4e-5)])[0] \
        == 'unexplained'                                  # no better than the nominal model
    assert judge(1e-3, limit, None, [ripple, fit('cogging', 2e-5)])[0] == 'ambiguous'
