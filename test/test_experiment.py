"""The experiment, analyze-bag and param commands."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time

from conftest import CONFIG, rclpy_available
from friction_arm.cli import CommandError
from friction_arm.experiment.config import load_config
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.ros      # nodes over DDS

NODE_RATE = 5000.0         # Hz: the shared run's
RESOLUTION = 3.84e-5       # rad: its encoder

GOOD = {'duration': 2.0, 'controller_poles': [-2.519, 1.911], 'observer_poles': [-2.519, 1.198]}


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'friction_arm.cli', *args], capture_output=True,
                          text=True, timeout=timeout)


def write(tmp_path, doc, name='c.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


NODE_FILES = {'plant.yaml', 'controller.yaml', 'analyzer.yaml', 'recorder.yaml'}  # params


@pytest.mark.parametrize('name', sorted(p.name for p in CONFIG.glob('*.yaml')
                                        if p.name not in NODE_FILES))
def test_shipped_configs_are_valid(name):
    cfg = load_config(CONFIG / name)
    assert cfg.duration > 0 and cfg.clock == 'lockstep'


def test_shipped_configs_cover_the_study():
    rows = [load_config(CONFIG / f'reference_row{i}.yaml').settings for i in (1, 2, 3, 4)]
    assert [tuple(round(v, 3) for v in s.controller_poles) for s in rows] == [
        (-2.519, 1.911), (-2.519, 1.911), (-7.0, 3.0), (-7.0, 3.0)]
    assert [tuple(round(v, 3) for v in s.observer_poles) for s in rows] == [
        (-2.519, 1.198), (-6.519, 1.26), (-6.519, 1.26), (-12.0, 4.0)]
    large = load_config(CONFIG / 'large_gains.yaml').settings
    assert large.gains.N == (-3.016, -0.449) and large.gains.L == (21.2677, 101.8901)
    switch = load_config(CONFIG / 'small_to_large.yaml')
    assert len(switch.schedule) == 1 and switch.schedule[0][0] == 7.0


@pytest.mark.parametrize('change, message', [
    ({'gain': 1}, 'unknown key(s) gain'),
    ({'duration': -1.0}, 'duration must be a positive'),
    ({'duration': 'long'}, 'duration must be a number'),
    ({'controller_poles': [0.5, 1.0]}, 'unstable pole pair'),
    ({'observer_poles': [1.0, 2.0, 3.0]}, 'two finite numbers'),
    ({'clock': 'fast'}, 'clock must be lockstep or realtime'),
    ({'model': {'J': -1}}, 'J must be positive'),
    ({'effects': {'backlash': 1.0}}, 'unknown effect(s): backlash'),
    ({'schedule': [{'at': 1.0, 'N': [0.1, 0.0]}]}, 'unstable controller poles'),
    ({'schedule': [{'at': 5.0, 'N': [-1.0, -0.1]}]}, 'is not before the end'),
    ({'schedule': [{'at': 1.0, 'gains': 1}]}, 'unknown key(s) gains'),
    ({'schedule': [{'at': 1.0, 'N': [-1, -0.1]}, {'at': 0.5, 'N': [-1, -0.2]}]}, 'must increase'),
])
def test_bad_config_is_one_line(tmp_path, change, message):
    with pytest.raises(CommandError, match=None) as err:
        load_config(write(tmp_path, {**GOOD, **change}))
    assert message in str(err.value) and '\n' not in str(err.value)


@pytest.mark.parametrize('change, message', [
    ({'setpoint': 'high'}, 'setpoint must be a number'),
    ({'setpoint': 3.0, 'position_limits': [-2, 2]},
     'setpoint 3 rad is outside the position limits [-2, 2] rad'),
    ({'position_limits': [2, -2]}, 'position_limits must be [lo, hi] rad with lo <= hi'),
    ({'position_limits': 2}, 'position_limits must be [lo, hi] rad, got 2'),
    ({'trajectory': [[0, 0], [1, float('nan')]]}, 'trajectory: trajectory row 1 must be finite'),
    ({'trajectory': [[0, 0], [1, 3]], 'position_limits': [-2, 2]},
     'point 1: position 3 rad is outside the position limits'),
    ({'trajectory': [[0, 0, 0], [1, 1, 0.5], [1, 0, 0]]},
     'trajectory: trajectory from 0 s: the last point must be at rest'),
    ({'trajectory': [[0, 0], [1.00001, 0], [1.00001, 1]]},
     'trajectory from 1.00001 s: 1.00001 s lies between two samples at 5000 Hz'),
    ({'trajectory': [[0, 0], [2, 0], [2, 1]]}, 'trajectory from 2 s: 2 s is not before the end'),
    ({'schedule': [{'at': 0.0, 'setpoint': 0.5}]},
     'schedule[0]: setpoint at 0 s: give it as the top-level setpoint'),
    ({'schedule': [{'at': 1.0, 'setpoint': 5.0}], 'position_limits': [-2, 2]},
     'schedule[0]: setpoint: point 0: position 5 rad is outside the position limits'),
    ({'schedule': [{'at': 1.0, 'setpoint': None}]}, 'schedule[0]: setpoint must be a number'),
])
def test_bad_reference_in_a_config_is_one_line(tmp_path, change, message):
    """Set points, limits and trajectories are checked before anything starts (GOOD: 2 s)."""
    with pytest.raises(CommandError) as err:
        load_config(write(tmp_path, {**GOOD, **change}))
    assert message in str(err.value) and '\n' not in str(err.value)


def test_a_config_plans_the_reference_the_controller_will_track(tmp_path):
    """
    setpoint, the schedule's set points and the trajectory's parts, in time order.

    Held at 0.5 rad, a ramp to 1 rad at 1 s, a step to 0.25 rad at 1.5 s (the
    schedule), a step to -0.5 rad at 2 s (the trajectory's second part) held.
    """
    from friction_arm.model.reference import Point

    cfg = load_config(write(tmp_path, {
        **GOOD, 'duration': 3.0, 'setpoint': 0.5,
        'trajectory': [[1.0, 1.0], [2.0, 1.0], [2.0, -0.5]],
        'schedule': [{'at': 1.5, 'setpoint': 0.25, 'N': [-1.0, -0.1]}]}))
    assert cfg.setpoint == 0.5 and cfg.position_limits == (-math.inf, math.inf)
    assert cfg.trajectory == [(0.0, (Point(1.0, 1.0), Point(2.0, 1.0))),
                              (2.0, (Point(0.0, -0.5),))]
    at, changes, settings = cfg.schedule[0]
    assert changes == {'N': [-1.0, -0.1], 'setpoint': 0.25} and settings.gains.N == (-1.0, -0.1)
    t = np.array([0.0, 0.5, 1.0, 1.4, 1.5, 1.9, 2.0, 2.9])
    y, v = cfg.reference.values(t)
    np.testing.assert_allclose(y, [0.5, 0.75, 1.0, 1.0, 0.25, 0.25, -0.5, -0.5])
    np.testing.assert_allclose(v, [0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_missing_gains(tmp_path):
    with pytest.raises(CommandError, match='give the gains'):
        load_config(write(tmp_path, {'duration': 1.0, 'N': [-0.26, -0.06]}))


@pytest.mark.parametrize('change', [{'gain': 1}, {'controller_poles': [0.5, 1.0]},
                                    {'duration': -2.0}])
def test_experiment_bad_config_exit_2_no_bag(tmp_path, change):
    bag = tmp_path / 'bag'
    result = cli('experiment', str(write(tmp_path, {**GOOD, **change})), '--bag', str(bag))
    assert result.returncode == 2
    assert result.stderr.startswith('friction-arm experiment: error:')
    assert len(result.stderr.strip().splitlines()) == 1
    assert not bag.exists()


def test_experiment_refuses_existing_bag(tmp_path):
    (tmp_path / 'bag').mkdir()
    result = cli('experiment', str(write(tmp_path, GOOD)), '--bag', str(tmp_path / 'bag'))
    assert result.returncode == 2 and 'exists already' in result.stderr


def test_analyze_bag_errors(tmp_path):
    result = cli('analyze-bag', str(tmp_path / 'none'))
    assert result.returncode == 2 and 'no such file' in result.stderr
    (tmp_path / 'empty').mkdir()
    result = cli('analyze-bag', str(tmp_path / 'empty'))
    assert result.returncode == 2 and 'is not a bag' in result.stderr


def test_analyze_bag_on_a_written_bag(tmp_path):
    """analyze-bag needs no ROS: a bag written from a sampled simulation."""
    from friction_arm.bags import write_experiment
    from friction_arm.model.controller import ControllerSettings, DiscreteController
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.sampled import PlantStepper
    import numpy as np

    settings = ControllerSettings()                   # row 1
    ctrl = DiscreteController(settings, (-0.0830576, 0.1778842))
    arm = PlantStepper(ModelSpec(), (-0.0702169, 0.4313351))
    n = 35000
    t = np.arange(n) / 5000.0
    x1, u = np.empty(n), np.empty(n)
    for k in range(n):
        x1[k] = round(arm.x[0] / 3.84e-5) * 3.84e-5
        u[k] = ctrl.update(x1[k])[0]
        arm.step(u[k], 2e-4)
    doc = {**ctrl.settings.as_config()}
    bag = write_experiment(tmp_path / 'bag', t, x1, torque=u, configs=[(0.0, doc)])
    out = tmp_path / 'a.json'
    result = cli('analyze-bag', str(bag), '--json', str(out), '--plot', str(tmp_path / 'a.png'))
    assert result.returncode == 0, result.stderr
    seg, = json.loads(out.read_text())['segments']
    assert seg['predicted']['cycle'] is True
    assert seg['relative_error']['amplitude'] < 0.02 and seg['relative_error']['period'] < 0.02
    assert (tmp_path / 'a.png').stat().st_size > 10_000
    assert '0.208' in result.stdout


def test_analyze_bag_times_from_the_first_sample(tmp_path, monkeypatch, capsys):
    """
    A realtime bag is stamped in seconds since 1970.

    Table, JSON and plot count from its first sample, and the JSON's t0 is that sample's
    absolute time.
    """
    from friction_arm import cli as cli_main
    from friction_arm import plots
    from friction_arm.bags import write_experiment
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.model.params import LARGE_GAINS
    import numpy as np

    epoch = 1.7e9 + 0.25                       # the first sample's stamp [s]
    t = epoch + np.arange(1000) / 1000.0
    x1 = 0.1 * np.sin(2 * np.pi * (t - epoch))
    small = ControllerSettings(sample_rate=1000.0)
    large = ControllerSettings(gains=LARGE_GAINS, sample_rate=1000.0)
    bag = write_experiment(tmp_path / 'bag', t, x1, torque=-x1, estimate=np.c_[x1, 0 * x1],
                           configs=[(epoch, small.as_config()),
                                    (epoch + 0.5, large.as_config())])
    figures, save = [], plots.save_figure
    monkeypatch.setattr(plots, 'save_figure',
                        lambda fig, path: figures.append(fig) or save(fig, path))
    out = tmp_path / 'report.json'
    code = cli_main.main(['analyze-bag', str(bag), '--no-shooting', '--json', str(out),
                          '--plot', str(tmp_path / 'bag.png')])
    printed = capsys.readouterr().out
    assert code == 0
    report = json.loads(out.read_text())
    assert report['t0'] == pytest.approx(epoch, abs=1e-6)
    assert [(seg['t_start'], seg['t_end']) for seg in report['segments']] == [(0.0, 0.5),
                                                                              (0.5, 0.999)]
    rows = [line.split() for line in printed.splitlines() if line.lstrip()[:2] in ('0 ', '1 ')]
    assert [row[1] for row in rows] == ['0.000-0.500', '0.500-0.999']
    assert f't0 = {epoch:.3f} s' in printed and '1700000000.250-' not in printed
    fig, = figures
    angle, torque = fig.axes
    x1_line, estimate_line, *marks = angle.get_lines()
    for line in (x1_line, estimate_line, torque.get_lines()[0]):
        assert line.get_xdata()[0] == pytest.approx(0.0, abs=1e-6)
        assert line.get_xdata()[-1] == pytest.approx(0.999, abs=1e-6)
    starts = sorted({mark.get_xdata()[0] for mark in marks})
    assert starts == pytest.approx([0.0, 0.5], abs=1e-6)
    assert torque.get_xlabel() == 'time from the first sample [s]'


@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_analyze_bag_on_the_experiment(switch_bag, tmp_path):
    bag, _, _ = switch_bag
    out = tmp_path / 'report.json'
    result = cli('analyze-bag', str(bag), '--json', str(out), '--plot', str(tmp_path / 'r.png'))
    assert result.returncode == 0, result.stderr
    report = json.loads(out.read_text())
    small, large = report['segments']
    assert small['relative_error']['amplitude'] < 0.02
    assert small['relative_error']['period'] < 0.02
    assert large['measured'] is None and large['predicted']['cycle'] is False
    assert large['steady_state_error'] is not None and large['steady_state_error'] < 1e-3


def test_the_experiment_reports_its_loop_rate(switch_bag):
    """
    The summary's loop rate is the samples over the wall time the plant's log shows, to 10 %.

    A second measurement: the plant logs its first sample and its last with their wall time
    (ROS's log stamps); the summary's rate comes from the plant's own clock in its stats
    file. The first reply's wait, which only the log counts, is well under a tenth of the
    run (a number, not a target: CI may be busy).
    """
    bag, summary, _ = switch_bag
    log = (bag.parent / 'logs' / 'plant.log').read_text()
    stamps = {what: float(re.search(rf'\[INFO\] \[(\d+\.\d+)\] \[plant\]: {what}', log).group(1))
              for what in ('lockstep at', 'done:')}
    samples = summary['messages']['/arm/joint_states']
    assert samples == int(re.search(r'done: (\d+) samples', log).group(1)) == 50001
    from_log = samples / (stamps['done:'] - stamps['lockstep at'])
    assert summary['samples_per_second'] == pytest.approx(from_log, rel=0.1)


@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_loop_nodes_are_pinned_to_their_cores(tmp_path, ros_domain):
    """Plant and controller get a core each from loop_cores; a node not named is left free."""
    from friction_arm.experiment.processes import loop_cores, NodeProcesses

    cores = loop_cores()
    if len(os.sched_getaffinity(0)) < 2:
        assert cores == {}
        return
    assert cores['plant'] != cores['controller'] and all(len(c) == 1 for c in cores.values())
    nodes = NodeProcesses(tmp_path, cores={'controller': cores['controller']})
    try:
        pinned = nodes.start('controller')
        free = nodes.start('recorder', '-p', f"bag:={tmp_path / 'bag'}")
        assert os.sched_getaffinity(pinned.pid) == cores['controller']
        assert os.sched_getaffinity(free.pid) == os.sched_getaffinity(0)
    finally:
        for proc in nodes.procs.values():      # only their placement matters here
            proc.kill()
            proc.wait()


@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_param_command(tmp_path, ros_domain):
    log = open(tmp_path / 'controller.log', 'w')
    proc = subprocess.Popen([sys.executable, '-m', 'friction_arm.nodes.controller'], stdout=log,
                            stderr=subprocess.STDOUT)
    try:
        listed = cli('param', 'list', 'controller', '--timeout', '60')
        assert listed.returncode == 0, listed.stderr
        assert 'controller_poles: [' in listed.stdout and 'model.J: 0.026' in listed.stdout
        result = cli('param', 'set', 'controller', 'controller_poles', '[-7, 3]')
        assert result.returncode == 0, result.stderr
        got = cli('param', 'get', 'controller', 'N')
        assert got.returncode == 0
        n = yaml.safe_load(got.stdout)
        assert n == pytest.approx([-1.508, -0.293])
        bad = cli('param', 'set', 'controller', 'controller_poles', '[0.5, 1]')
        assert bad.returncode == 2
        assert 'rejected controller_poles' in bad.stderr and 'unstable pole pair' in bad.stderr
        assert yaml.safe_load(cli('param', 'get', 'controller', 'N').stdout) == \
            pytest.approx([-1.508, -0.293])
        missing = cli('param', 'get', 'controller', 'nothing')
        assert missing.returncode == 2 and 'has no parameter nothing' in missing.stderr
        absent = cli('param', 'get', 'nobody', 'x', '--timeout', '1')
        assert absent.returncode == 2 and 'not found' in absent.stderr
    finally:
        proc.terminate()
        proc.wait(30)
        log.close()
    time.sleep(0.1)


# ----------------------------------- the shared run (conftest.switch_bag): one module, one run

def test_limit_cycle_matches_shooting(switch_bag):
    """Row 1 at 5 kHz through the real nodes: peak and period within 2 % of shooting."""
    from friction_arm.analysis.response import limit_cycle
    from friction_arm.analysis.shooting import find_cycle
    from friction_arm.bags import read_bag

    bag, _, _ = switch_bag
    first = read_bag(bag).segments()[0]
    settings = first.settings
    predicted = find_cycle(settings.spec)
    measured = limit_cycle((first.t, first.x1), tail=0.8)
    assert measured is not None, 'no settled cycle in the recorded segment'
    assert measured['amplitude'] == pytest.approx(predicted.amplitude, rel=0.02)
    assert measured['period'] == pytest.approx(predicted.period, rel=0.02)
    assert predicted.amplitude == pytest.approx(0.2082, rel=0.01)


def test_gain_change_ends_limit_cycling(switch_bag):
    """The change to the large gains at 7 s (a parameter service call) stops the cycling."""
    from friction_arm.analysis.response import limit_cycle, steady_state_error
    from friction_arm.bags import read_bag

    bag, summary, _ = switch_bag
    segments = read_bag(bag).segments()
    assert len(segments) == 2
    assert [c['at'] for c in summary['changes']] == [7.0]
    large = segments[1]
    assert large.t[0] == pytest.approx(7.0, abs=1e-9)       # exactly the sample at 7 s
    assert large.config['gains']['N'] == pytest.approx([-9.386, -0.423])
    assert limit_cycle((large.t, large.x1)) is None
    assert steady_state_error((large.t, large.x1), tail=0.5) is not None
    tail = large.x1[large.t > large.t_end - 1.0]
    assert np.ptp(tail) <= 3 * RESOLUTION and np.max(np.abs(tail)) < 1e-3
    # before the change the arm was cycling with the full swing
    assert np.ptp(segments[0].x1) > 0.4


def test_bag_reads_back_every_message(switch_bag):
    """Every sample, torque and estimate of the run is in the bag, once, in order."""
    from friction_arm.bags import read_bag
    import yaml

    bag, _, _ = switch_bag
    data = read_bag(bag)
    n = round(10.0 * NODE_RATE) + 1
    assert data.complete and data.storage == 'mcap'
    assert data.counts['/arm/joint_states'] == n
    assert data.counts['/arm/joint_command'] == n
    assert data.counts['/arm/state_estimate'] == n
    assert data.counts['/arm/controller/config'] == 2
    assert data.parameter_events > 0
    assert data.duplicates == 0
    np.testing.assert_allclose(data.t, np.arange(n) / NODE_RATE, atol=1e-9)
    np.testing.assert_allclose(data.estimate_t, data.t, atol=1e-9)
    # quantised to the encoder's resolution, the torque of each sample recorded as effort next
    np.testing.assert_allclose(data.x1 / RESOLUTION, np.round(data.x1 / RESOLUTION), atol=1e-6)
    np.testing.assert_allclose(data.effort[1:], data.torque[:-1], rtol=0, atol=1e-12)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    stored = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert stored == {topic: data.counts.get(topic, 0) for topic in stored}


def test_lockstep_rate_is_reported(switch_bag):
    bag, summary, wall = switch_bag
    print(f'\nshared experiment: 10 s simulated in {wall:.1f} s wall')
    assert wall < 240
    # samples at the controller's sample_rate: judged so, no error, no zero-torque hold
    log = (bag.parent / 'logs' / 'controller.log').read_text()
    assert 'samples arrive at 5000 Hz, as sample_rate 5000 Hz says' in log
    assert '[ERROR]' not in log and 'until they agree' not in log
