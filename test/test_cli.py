"""
The simulate, equilibria and demo verbs (issue 2).

In-process calls go through friction_arm.cli.main; the one subprocess call
runs the installed console script.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

from friction_arm import cli
from friction_arm.bags import read_bag
from friction_arm.model import Gains
from friction_arm.model.effects import Effects
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
import numpy as np
import pytest
from test_watch import check_cure

ROW1 = ['--gains', '-0.26', '-0.06', '2.3077', '1.4793']
LARGE = ['--gains', '-3.016', '-0.449', '21.2677', '101.8901']
PNG = b'\x89PNG\r\n\x1a\n'


@pytest.fixture
def run(capsys):
    def call(*argv):
        try:
            code = cli.main([str(a) for a in argv])
        except SystemExit as stop:              # argparse errors
            code = stop.code
        captured = capsys.readouterr()
        return code, captured.out, captured.err
    return call


def test_simulate_row1_writes_json_and_plot(run, tmp_path):
    out_json, out_png = tmp_path / 'row1.json', tmp_path / 'row1.png'
    code, out, err = run('simulate', *ROW1, '--json', out_json, '--plot', out_png)
    assert code == 0, err
    assert 'limit cycle: peak x1 0.2082' in out
    summary = json.loads(out_json.read_text())
    assert summary['limit_cycle']['amplitude'] == pytest.approx(0.2082, rel=5e-3)
    assert summary['limit_cycle']['period'] == pytest.approx(2.2292, rel=5e-3)
    assert summary['steady_state_error'] is None
    assert summary['events'] > 100 and summary['t_end'] == 40.0 and summary['tol'] == 1e-9
    direct = simulate(ModelSpec(gains=Gains((-0.26, -0.06), (2.3077, 1.4793))), [3.1, 0, 3, 0],
                      40.0)
    np.testing.assert_allclose(summary['final_state'], direct.final_state, rtol=1e-5, atol=1e-6)
    assert summary['events'] == len(direct.events)
    assert out_png.read_bytes()[:8] == PNG
    assert sorted(os.listdir(tmp_path)) == ['row1.json', 'row1.png']     # no temporary files left


def test_simulate_large_gains_from_poles_settles(run, tmp_path):
    out_json = tmp_path / 'large.json'
    code, out, err = run('simulate', '--controller-poles', -10, 4, '--observer-poles', -12, 4,
                         '--t-end', 10, '--json', out_json)
    assert code == 0, err
    summary = json.loads(out_json.read_text())
    assert summary['limit_cycle'] is None
    assert 0 < summary['steady_state_error'] < 2.7e-6
    assert summary['controller_poles'] == pytest.approx([-10.0, 4.0])
    assert 'steady-state error' in out


def test_equilibria_json_and_plot(run, tmp_path):
    out_json, out_png = tmp_path / 'eq.json', tmp_path / 'eq.png'
    code, out, err = run('equilibria', *LARGE, '--json', out_json, '--plot', out_png)
    assert code == 0, err
    data = json.loads(out_json.read_text())
    assert data['steady_state_bound'] == pytest.approx(2.6e-6, rel=0.01)
    assert [s['stability'] for s in data['segments']] == ['unstable', 'stable', 'unstable']
    assert [s['around_origin'] for s in data['segments']] == [False, True, False]
    assert 'steady-state bound' in out
    assert out_png.read_bytes()[:8] == PNG


@pytest.mark.ros
def test_demo_prints_the_tables_and_writes_the_figures(run, tmp_path):
    out_dir = tmp_path / 'demo'
    code, out, err = run('demo', '--out', out_dir)
    assert code == 0, err
    assert 'peak x1 [rad]' in out and '0.2082' in out and '2.2292' in out
    assert 'steady-state error [rad]' in out and 'bound (origin segment) [rad]' in out
    for name in ('demo.png', 'a-limit-cycle.png', 'b-large-gains.png', 'b-equilibria.png'):
        assert (out_dir / name).read_bytes()[:8] == PNG
    sections = json.loads((out_dir / 'demo.json').read_text())['sections']
    rows = {s['title'][:3]: s for s in sections}             # by letter: '(a)' ... '(i)'
    assert list(rows) == [f'({c})' for c in 'abcdefghi']
    (a_peak, a_period), b = rows['(a)']['rows'], rows['(b)']['rows']
    assert a_peak['value'] == pytest.approx(0.2082, rel=5e-3)
    assert a_period['value'] == pytest.approx(2.2292, rel=5e-3)
    assert {r['quantity']: r['value'] for r in b}['error within bound'] == 'yes'
    design = {r['quantity']: r['value'] for r in rows['(g)']['rows']}
    assert design['verify on the recommendation'] == 'cycle-free'
    assert design["verify on the study's large gains"] == 'limit-cycling'
    assert (out_dir / 'g-design.png').read_bytes()[:8] == PNG
    gap = {r['quantity']: r['value'] for r in rows['(h)']['rows']}
    assert gap['verdict'] == 'effect-found' and gap['missing effect'] == 'torque_offset'
    assert gap['  its torque_offset'] == pytest.approx(0.03, rel=0.01)
    assert 'torque_offset' in (out_dir / 'h-gap-report' / 'report.md').read_text()
    assert (out_dir / 'h-gap-report' / 'augmented_model.yaml').exists()
    diagram = {r['quantity']: r['value'] for r in rows['(f)']['rows']}
    iii, = [v for k, v in diagram.items() if k.startswith('III: fold')]
    assert iii == pytest.approx(17.735, abs=2e-3)
    census, = [v for k, v in diagram.items() if k.startswith('census attractors')]
    assert census == diagram['... on a branch or at rest in SE'] + \
        diagram['... quasi-periodic or chaotic']          # every attractor explained or named
    cure = {r['quantity']: r['value'] for r in rows['(e)']['rows']}
    assert cure['predicted by the model'] is True
    assert cure['swing after the cure [counts]'] == 0.0
    assert (out_dir / 'e-cure.png').read_bytes()[:8] == PNG
    check_cure(read_bag(out_dir / 'e-cure-bag'))      # the watch and the cure: test_watch.py
    held = {r['quantity']: (r['value'], r['reference']) for r in rows['(i)']['rows']}
    error, bound = held['error about 1 rad after the step'][0], held[
        'bound (segment at the set point)'][0]
    assert 0 < error < bound == pytest.approx(2.607e-6, rel=1e-3)
    lag, predicted = held['tracking error on the ramp (model)']
    assert lag == pytest.approx(predicted, abs=1e-8) and predicted == pytest.approx(
        0.071 * 0.5 / -3.016, rel=1e-9)                 # D v / n1 of the large gains
    assert held['row 1 held at 1 rad: peak about it'][0] == pytest.approx(0.2082, rel=5e-4)
    assert (out_dir / 'i-setpoint.png').read_bytes()[:8] == PNG


@pytest.mark.parametrize('argv, message', [
    (['simulate', '--controller-poles', '1', '2', '--observer-poles', '-1', '1'], 'unstable'),
    (['simulate', '--gains', '1', '2', '3'], 'expected 4 arguments'),
    (['simulate', *ROW1, '--x0', 'nan', '0'], 'finite'),
    (['simulate', *ROW1, '--t-end', '-5'], '--t-end'),
    (['simulate', *ROW1, '--tol', '1e-3'], '--tol'),
    (['simulate', *ROW1, '--plot', '{tmp}/out.txt'], '.png'),
    (['simulate', *ROW1, '--json', '{tmp}/missing/out.json'], 'does not exist'),
    (['simulate', *ROW1, '--controller-poles', '-7', '3'], 'not both'),
    (['equilibria', '--controller-poles', '-1', '2', '--observer-poles', '0.5', '1'], 'unstable'),
    (['demo', '--out', '{tmp}/missing/deeper'], 'does not exist'),
])
def test_bad_input_exits_2_with_one_line_and_no_output(run, tmp_path, argv, message):
    argv = [a.format(tmp=tmp_path) for a in argv]
    if '--json' not in argv and argv[0] == 'simulate':
        argv += ['--json', str(tmp_path / 'out.json')]
    code, out, err = run(*argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'friction-arm {argv[0]}')
    assert any(part in lines[0] for part in message.split('|')), lines[0]
    assert os.listdir(tmp_path) == []


def test_console_script_in_a_subprocess(tmp_path):
    script = Path(sys.executable).with_name('friction-arm')
    out_json = tmp_path / 'run.json'
    result = subprocess.run([str(script), 'simulate', *ROW1, '--t-end', '5', '--json',
                             str(out_json)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'switching events' in result.stdout
    assert len(json.loads(out_json.read_text())['final_state']) == 4


def test_model_file_reaches_simulate_cycle_and_equilibria(run, tmp_path):
    """
    --model FILE: the file's arm and effects act in the verbs.

    Its gains serve when none are given; the JSON numbers are those of the same ModelSpec
    in Python.
    """
    heavy = ModelSpec(gains=Gains((-0.26, -0.06), (2.3077, 1.4793)),
                      effects=Effects(gravity=0.05))
    model = heavy.to_yaml(tmp_path / 'heavy.yaml')
    code, out, err = run('simulate', '--model', model, '--t-end', 10, '--json',
                         tmp_path / 's.json')
    assert code == 0, err
    summary = json.loads((tmp_path / 's.json').read_text())
    direct = simulate(heavy, [3.1, 0, 3, 0], 10.0)
    np.testing.assert_allclose(summary['final_state'], direct.final_state, rtol=1e-6, atol=1e-7)
    plain = simulate(heavy.replace(gravity=0.0), [3.1, 0, 3, 0], 10.0)
    assert abs(plain.final_state[0] - direct.final_state[0]) > 1e-3      # gravity acted
    assert summary['model']['effects'] == {'gravity': 0.05}
    code, out, err = run('cycle', '--model', model, '--json', tmp_path / 'c.json')
    assert code == 0, err
    from friction_arm.analysis.shooting import find_cycle
    assert json.loads((tmp_path / 'c.json').read_text())['amplitude'] == pytest.approx(
        find_cycle(heavy).amplitude, rel=1e-9)
    code, out, err = run('equilibria', '--model', model, '--json', tmp_path / 'e.json')
    assert code == 0, err
    from friction_arm.analysis.equilibria import equilibrium_set
    assert json.loads((tmp_path / 'e.json').read_text())['steady_state_bound'] == pytest.approx(
        equilibrium_set(heavy).bound, rel=1e-12)


@pytest.mark.parametrize('text, message', [
    ('effects: {torque_delay: 2}', 'torque_delay act on the sampled loop only'),
    ('model: {Fs: 0.3}', 'need Fs >= Fc'),
    ('effects: {backlash: 1}', 'unknown effect(s): backlash'),
])
def test_bad_model_file_is_one_line(run, tmp_path, text, message):
    (tmp_path / 'm.yaml').write_text(text)
    code, out, err = run('cycle', '--model', tmp_path / 'm.yaml', *ROW1, '--json',
                         tmp_path / 'c.json')
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'c.json').exists()


def test_bifurcation_verb_writes_the_diagram(run, tmp_path):
    out_json, out_png = tmp_path / 'bif.json', tmp_path / 'bif.png'
    code, out, err = run('bifurcation', '--r-min', 14, '--r-max', 19, '--no-progress',
                         '--continue', 'alpha', 1.0, 1.5, '--kinds', 'fold',
                         '--census', 3, '--workers', 1, '--json', out_json, '--plot', out_png)
    assert code == 0, err
    doc = json.loads(out_json.read_text())
    # the census on the Dask layer: 14, 16.5 and 19, and 17.735 halfway between nothing: past
    # III everything rests, below it the stable symmetric cycles (E) or rest
    census = {round(c['r'], 3): c['attractors'] for c in doc['census']}
    assert sorted(census) == [14.0, 16.5, 19.0]
    assert [a['kind'] for a in census[19.0]] == ['rest']
    assert census[19.0][0]['starts'] == 16 and census[19.0][0]['branch'] == 'SE'
    E, = [b for b in doc['branches'] if b['study_label'] == 'E']
    assert {a['branch'] for a in census[14.0] if a['kind'] == 'periodic'} == {E['label']}
    assert 'census: 3 values of r over [14, 19]' in out and 'on a stable branch' in out
    # the fold III continued in (r, alpha): docs/model.md's 21.754 at alpha 1, 13.217 at 1.5
    curve, = doc['curves']
    assert curve['kind'] == 'fold' and curve['parameters'] == ['r', 'alpha']
    at = {p['alpha']: p['r'] for p in curve['points']}
    assert at[1.0] == pytest.approx(21.754, abs=1e-3)
    assert at[1.5] == pytest.approx(13.217, abs=1e-3)
    assert doc['parameter'] == 'r' and doc['range'] == [14.0, 19.0]
    fold, = [b for b in doc['bifurcations'] if b['type'] == 'fold']
    assert fold['r'] == pytest.approx(17.735, abs=2e-3) and len(fold['branches']) == 2
    point = doc['branches'][0]['points'][0]
    assert set(point) == {'r', 'peak', 'period', 'stable', 'symmetric', 'stick_phases',
                          'floquet_multipliers', 'state'}
    assert all(b['ends'] and b['name'] for b in doc['branches']) and doc['equilibria']
    assert fold['study_label'] == 'III' and {b['study_label'] for b in doc['branches']} == {
        'E', 'F'}
    assert {'r', 'extent', 'stable'} <= set(doc['equilibria'][0])
    assert out_png.read_bytes()[:8] == PNG and 'fold' in out


@pytest.mark.parametrize('argv, message', [
    (['--parameter', 'zeta'], "unknown model parameter 'zeta' (did you mean eta?)"),
    (['--r-min', '5', '--r-max', '3'], 'need --r-min < --r-max'),
    (['--alpha', '-1'], '--alpha must be positive'),
    (['--continue', 'r', '1', '2'], '--continue needs a second parameter other than r'),
    (['--continue', 'alpha', 'one', '2'], '--continue needs SECOND LO HI with numbers'),
    (['--continue', 'alpha', '1.3', '1.5'], 'the start has alpha = 1.2, outside [1.3, 1.5]'),
    (['--continue', 'zeta', '1', '2'], "unknown model parameter 'zeta'"),
    (['--census', '-1'], 'need --max-period >= 1 and --census >= 0, got 4 and -1'),
    (['--max-period', '0'], 'need --max-period >= 1 and --census >= 0, got 0 and 40'),
])
def test_bifurcation_bad_input_is_one_line(run, tmp_path, argv, message):
    code, out, err = run('bifurcation', *argv, '--json', tmp_path / 'b.json')
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'b.json').exists()
