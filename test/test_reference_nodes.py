"""
Set points and trajectories on real nodes (issue 31): steps, holds, refusals, goto, trajectory.

Lockstep at 1 kHz: the loop is deterministic, so a run is the in-process
sampled loop (sim.sampled.sampled_loop) sample for sample; 1 kHz moves the
row-1 cycle by 0.2 % from the study's (the sampled loop's own measurement:
peak 0.20860 rad, period 2.2335 s), inside the 0.5 % checked.
"""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import next_domain, parameter_client, rclpy_available
import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')]

RATE = 1000.0                                      # Hz
LARGE = {'N': [-3.016, -0.449], 'L': [21.2677, 101.8901]}
ROW1 = {'N': [-0.26, -0.06], 'L': [2.3077, 1.4793]}
LIMITS = [-2.0, 2.0]                               # rad: the running controller's
HELD = 0.5                                         # rad: its set point at the start


def experiment(tmp_path, doc):
    """Run the experiment config ``doc`` (lockstep, 1 kHz); return (config, summary, bag)."""
    from friction_arm.bags import read_bag
    from friction_arm.experiment.config import load_config
    from friction_arm.experiment.runner import run_experiment

    path = tmp_path / 'config.yaml'
    path.write_text(yaml.safe_dump({'clock': 'lockstep', 'sample_rate': RATE, **doc}))
    cfg = load_config(path)
    summary = run_experiment(cfg, tmp_path / 'bag', domain_id=next_domain(), quiet=True,
                             log_dir=tmp_path / 'logs')
    return cfg, summary, read_bag(tmp_path / 'bag')


def twin(cfg):
    """Return the in-process sampled loop of experiment ``cfg``, following cfg.reference."""
    from friction_arm.model.spec import ModelSpec
    from friction_arm.sim.sampled import sampled_loop

    return sampled_loop(ModelSpec(arm=cfg.plant_model, effects=cfg.effects), cfg.settings,
                        cfg.initial_state, cfg.initial_estimate, cfg.duration, cfg.reference)


def test_a_step_at_2_s_settles_inside_the_equilibrium_bound(tmp_path):
    """
    0 -> 1 rad at t = 2 s, the study's large gains, from rest at 0 (the true angle recorded).

    The step acts at exactly the sample of 2 s (the plant paused there while
    the part was sent); the bag is the sampled loop with the same Reference,
    sample for sample; over the last 0.5 s the arm rests within the
    equilibrium set's bound about 1 rad, which is the bound at 0 translated
    (2.607e-6 rad).
    """
    from friction_arm.analysis.equilibria import steady_state_bound
    from friction_arm.model.params import LARGE_GAINS
    from friction_arm.model.spec import ModelSpec

    rows = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    cfg, summary, data = experiment(tmp_path, {
        'duration': 6.0, **LARGE, 'initial_state': [0.0, 0.0], 'initial_estimate': [0.0, 0.0],
        'effects': {'encoder_resolution': 0.0}, 'trajectory': rows})
    assert cfg.reference.at(1.9995) == (0.0, 0.0) and cfg.reference.at(2.0) == (1.0, 0.0)
    assert [(s['at'], s['points']) for s in summary['trajectory']] == [(0.0, 2), (2.0, 1)]
    assert 'from t = 2 s' in summary['trajectory'][1]['verdict']
    assert data.reference_missing == 0 and data.t.size == 6001
    np.testing.assert_array_equal(data.torque_t, data.t)
    k = int(np.searchsorted(data.t, 2.0))
    assert data.t[k] == 2.0
    assert not np.any(data.reference[:k]) and np.all(data.reference[k:] == [1.0, 0.0])
    sim = twin(cfg)
    np.testing.assert_array_equal(data.x1, sim.y)
    np.testing.assert_array_equal(data.torque, sim.torque)
    np.testing.assert_array_equal(data.reference, sim.reference)
    bound = steady_state_bound(ModelSpec(gains=LARGE_GAINS))
    assert bound == pytest.approx(2.607e-6, rel=1e-3)
    end = data.t >= data.t[-1] - 0.5
    assert np.max(np.abs(data.x1[end] - 1.0)) < bound


def test_row_1_held_at_1_rad_cycles_as_the_study_says(tmp_path):
    """
    Row 1 held at 1 rad (the setpoint: at the start) from [4.1, 0], estimate [4.0, 0].

    The study's start moved by 1 rad: its cycle about 1 rad, peak 0.2082 rad and
    period 2.2292 s (within 0.5 %, see the module docstring); the bag is the
    sampled loop's, and every command regulated to [1, 0].
    """
    from friction_arm.analysis.response import limit_cycle

    cfg, _, data = experiment(tmp_path, {
        'duration': 13.0, **ROW1, 'setpoint': 1.0, 'initial_state': [4.1, 0.0],
        'initial_estimate': [4.0, 0.0]})
    assert np.all(data.reference == [1.0, 0.0]) and data.reference_missing == 0
    np.testing.assert_array_equal(data.x1, twin(cfg).y)
    cycle = limit_cycle((data.t, data.x1), setpoint=1.0)
    assert cycle is not None, 'no settled cycle'
    assert cycle['amplitude'] == pytest.approx(0.2082, rel=5e-3)
    assert cycle['period'] == pytest.approx(2.2292, rel=5e-3)


# ------------------------------------------------------------------ a running loop
@pytest.fixture
def loop(nodes, ros, tmp_path):
    """
    Start recorder, controller (large gains, set point 0.5 rad, limits [-2, 2]) and plant there.

    Lockstep at 1 kHz, running until stopped, /clock every 50 ms of simulated
    time (at the default 10 ms it comes, 5 to 8 times faster than real time,
    more often than the controller's polling loop gives its executor a turn,
    every 2 ms, and parameter and trajectory requests wait behind it).
    Returns (the last simulated second /clock showed, a function that stops
    the nodes and returns the bag read back).
    """
    from friction_arm.bags import read_bag
    from friction_arm.nodes.common import CLOCK_QOS
    from rosgraph_msgs.msg import Clock

    sim = []
    ros.node.create_subscription(Clock, '/clock', lambda m: sim.append(m.clock.sec), CLOCK_QOS)
    bag = tmp_path / 'bag'
    nodes.start('recorder', f'bag:={bag}')
    nodes.start('controller', 'use_sim_time:=true', f'sample_rate:={RATE}',
                f'setpoint:={HELD}', f'position_limits:={LIMITS}', f"N:={LARGE['N']}",
                f"L:={LARGE['L']}", f'initial_estimate:=[{HELD}, 0.0]')
    nodes.start('plant', f'sample_rate:={RATE}', 'wait_subscribers:=2', 'clock_period:=0.05',
                f'initial_state:=[{HELD}, 0.0]')
    ros.until(lambda: sim and sim[-1] >= 1, 120.0, 'a second of the loop')

    def stop():
        for name in ('plant', 'controller', 'recorder'):
            assert nodes.stop(name) == 0, nodes.log(name)
        return read_bag(bag)
    return (lambda: sim[-1]), stop


def trajectory(joints, *points, stamp=0.0):
    """Return a JointTrajectory: points (t [s], positions[, velocities[, accelerations]])."""
    from builtin_interfaces.msg import Duration, Time
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=list(joints))
    msg.header.stamp = Time(sec=int(stamp), nanosec=round((stamp % 1) * 1e9))
    for t, *fields in points:
        p = JointTrajectoryPoint(time_from_start=Duration(sec=int(t),
                                                          nanosec=round((t % 1) * 1e9)))
        for name, values in zip(('positions', 'velocities', 'accelerations'), fields):
            setattr(p, name, [float(v) for v in values])
        msg.points.append(p)
    return msg


NAN, INF = float('nan'), float('inf')
BAD = [  # (what, trajectory(*args, stamp), the reason the controller gives)
    ('empty', (['arm'],), 0.0, 'empty trajectory: no points'),
    ('times not increasing', (['arm'], (1.0, [0.6]), (0.5, [0.7])), 0.0,
     'time_from_start must increase: point 1 at 0.5 s follows point 0 at 1 s'),
    ('NaN', (['arm'], (1.0, [NAN])), 0.0, 'point 0: position must be finite, got nan'),
    ('inf', (['arm'], (1.0, [0.6], [INF]), (2.0, [0.7], [0.0])), 0.0,
     'point 0: velocity must be finite, got inf'),
    ('unknown joint', (['elbow'], (1.0, [0.6])), 0.0,
     "unknown joint(s) ['elbow']: this controller moves the joint 'arm' alone"),
    ('another joint beside', (['other', 'arm'], (1.0, [9.0, 0.6])), 0.0,
     "unknown joint(s) ['other']: this controller moves the joint 'arm' alone"),
    ('outside the limits', (['arm'], (1.0, [0.6]), (2.0, [2.5])), 0.0,
     'point 1: position 2.5 rad is outside the position limits [-2, 2] rad'),
    ('ends before it starts', (['arm'], (0.0, [0.6])), 0.25,
     'the trajectory ends at 0.25 s, before it starts at'),
    ('ends moving', (['arm'], (1.0, [0.6], [0.1])), 0.0,
     'the last point must be at rest (velocity 0)'),
    ('accelerations', (['arm'], (1.0, [0.6], [0.0], [0.0])), 0.0,
     'point 0: accelerations and efforts are not followed'),
    ('two positions', (['arm'], (1.0, [0.6, 0.7])), 0.0,
     'point 0: 2 position(s) and 0 velocities for the one joint'),
]
HALF = 0.5 / RATE          # s: half a sample, between a change's sample and the one before


def test_bad_trajectories_and_set_points_are_refused_the_reference_kept(loop, nodes, ros):
    """
    Each bad trajectory or set point: WARN with its reason (log and /diagnostics), nothing changed.

    The commands regulate to the set point held (0.5 rad) and the arm rests
    there until the first accepted trajectory: a step to 0.6 rad at the sample its
    status names; then a set point of 0.25 rad, set at runtime: a step at its sample.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from friction_arm.experiment.sender import TrajectorySender
    from rclpy.parameter import Parameter

    setpoints = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: setpoints.extend(
        s for s in m.status if s.name == 'friction_arm: reference'
        and {kv.key: kv.value for kv in s.values}.get('source') == 'setpoint'), 10)
    sender = TrajectorySender(ros.node, ros.executor)
    sender.connect(60.0)
    assert len(BAD) == 11
    for what, args, stamp, reason in BAD:
        status = sender.publish(trajectory(*args, stamp=stamp), 30.0)
        assert status.level == DiagnosticStatus.WARN, what
        assert status.message.startswith(f'trajectory refused: {reason}'), status.message
    client = parameter_client(ros, 'controller')
    for value, reason in ((NAN, 'setpoint must be finite, got nan'),
                          (-3.0, 'setpoint -3 rad is outside the position limits [-2, 2] rad')):
        result = ros.wait(client.set_parameters([Parameter('setpoint', value=value)])).results[0]
        assert not result.successful and result.reason == reason
    ros.until(lambda: len(setpoints) == 2, 10.0, 'the two set point statuses')
    assert [s.level for s in setpoints] == [DiagnosticStatus.WARN] * 2
    assert ros.wait(client.get_parameters(['setpoint'])).values[0].double_value == HELD

    def start_of(status):
        return float({kv.key: kv.value for kv in status.values}['start'])
    step = sender.publish(trajectory(['arm'], (0.0, [0.6])), 30.0)
    assert step.level == DiagnosticStatus.OK, step.message
    assert ros.wait(client.set_parameters([Parameter('setpoint', value=0.25)])).results[0] \
        .successful
    ros.until(lambda: len(setpoints) == 3, 10.0, 'the accepted set point')
    t_step, t_setpoint = start_of(step), start_of(setpoints[2])
    clock, stop = loop
    ros.until(lambda: clock() >= t_setpoint + 3.0, 60.0, '3 s at the new set point')
    data = stop()

    warnings = [line for line in nodes.log('controller').splitlines() if 'refused: ' in line]
    assert len(warnings) == len(BAD) + 2 and all('[WARN]' in line for line in warnings)
    t, ref = data.torque_t, data.reference
    assert data.reference_missing == 0 and t[0] < 1.0 < t_step < t_setpoint < t[-1]
    for at in (t_step, t_setpoint):                         # each acts at its sample
        assert np.min(np.abs(t - at)) < 1e-9
    before, held = t < t_step - HALF, (t > t_step - HALF) & (t < t_setpoint - HALF)
    assert np.all(ref[before] == [HELD, 0.0]) and np.all(ref[held] == [0.6, 0.0])
    assert np.all(ref[t > t_setpoint - HALF] == [0.25, 0.0])
    arm = data.t < t_step                                   # at rest at the set point
    assert np.max(np.abs(data.x1[arm] - HELD)) < 1e-4
    assert abs(data.x1[-1] - 0.25) < 1e-3


def test_the_reference_is_on_the_samples_clock_and_a_new_run_holds_the_setpoint(nodes, ros):
    """
    The controller against samples this test publishes (stamped k ms): when each change acts.

    Stamp 0: a step at the next sample; a stamp of 50 ms: a straight line from
    the next sample to the point at 50 ms; a sample stamped earlier (a new
    run): the set point held again.
    """
    from friction_arm.bags import contract
    from friction_arm.experiment.sender import TrajectorySender
    from friction_arm.model.reference import Point
    from friction_arm.nodes.common import DATA_QOS
    from sensor_msgs.msg import JointState

    commands = {}                                  # sample stamp [ns]: (y_d, dy_d/dt)

    def on_command(data):
        stamp, _, position, velocity, _ = contract.decode_joint_state(data)
        commands[stamp] = (position[0], velocity[0])

    ros.node.create_subscription(JointState, '/arm/joint_command', on_command, DATA_QOS,
                                 raw=True)
    samples = ros.node.create_publisher(JointState, '/arm/joint_states', DATA_QOS)
    nodes.start('controller', f'sample_rate:={RATE}', f'setpoint:={HELD}', 'encoder_timeout:=60.0')
    sender = TrajectorySender(ros.node, ros.executor)
    sender.connect(60.0)
    ros.until(lambda: samples.get_subscription_count() > 0, 60.0, 'the controller')

    def reference(k):
        """Publish sample k (at k ms) and return the reference its command regulated to."""
        samples.publish(contract.encode_joint_state(k * 1_000_000, HELD))
        ros.until(lambda: k * 1_000_000 in commands, 10.0, f'the command of sample {k}')
        return commands.pop(k * 1_000_000)

    assert [reference(k) for k in range(10)] == [(HELD, 0.0)] * 10
    assert sender.send((Point(0.0, 0.7),)) == ('trajectory of 1 point(s) accepted: from t = '
                                               '0.01 s to 0.01 s')
    assert reference(10) == (0.7, 0.0)
    assert 'from t = 0.011 s to 0.05 s' in sender.send((Point(0.0, 0.9),), stamp=0.05)
    ramp = np.array([reference(k) for k in range(11, 61)])
    t = np.arange(11, 61) * 1e-3
    slope = 0.2 / 0.039
    np.testing.assert_allclose(ramp[:, 0], np.minimum(0.7 + slope * (t - 0.011), 0.9), atol=1e-12)
    np.testing.assert_allclose(ramp[:, 1], np.where(t < 0.05, slope, 0.0), atol=1e-9)
    assert reference(3) == (HELD, 0.0)                         # time went back: a new run
    assert 'the reference holds setpoint' in nodes.log('controller')


def friction_arm(*args):
    return subprocess.run([sys.executable, '-m', 'friction_arm.cli', *args], capture_output=True,
                          text=True, timeout=120)


def accepted_span(result) -> tuple[float, float]:
    """Return (start, end) [s] of the verdict a goto or trajectory command printed."""
    assert result.returncode == 0, result.stderr
    found = re.fullmatch(r'trajectory of 1 point\(s\) accepted: from t = (\S+) s to (\S+) s\n',
                         result.stdout)
    assert found, result.stdout
    return float(found.group(1)), float(found.group(2))


def test_goto_and_trajectory_against_running_nodes(loop, ros, tmp_path):
    """
    The verbs send to a running controller, print its verdict and exit 0, or 2 when refused.

    goto 1 over 0.5 s (a ramp), then a trajectory file to 0.8 rad in 0.5 s;
    refused: a goto outside the limits and a file that is, by the
    controller; a file with a step, by the command; no controller of that
    name. The bag's reference holds 0.5 rad, ramps at 1 rad/s, holds 1 rad,
    ramps at -0.4 rad/s, holds 0.8 rad.
    """
    outside = friction_arm('goto', '3.0')
    assert outside.returncode == 2 and outside.stdout == ''
    assert outside.stderr == ('friction-arm goto: error: /controller: trajectory refused: point '
                              '0: position 3 rad is outside the position limits [-2, 2] rad; the '
                              'reference in force stays\n')
    t_goto, end = accepted_span(friction_arm('goto', '1.0', '--duration', '0.5'))
    assert end == pytest.approx(t_goto + 0.5, abs=1e-9)
    (tmp_path / 'far.yaml').write_text('trajectory: [[0.5, 1.0], [1.0, 2.5]]\n')
    far = friction_arm('trajectory', str(tmp_path / 'far.yaml'))
    assert far.returncode == 2 and 'point 1: position 2.5 rad is outside' in far.stderr
    (tmp_path / 'steps.csv').write_text('t,position\n0,1\n1,1\n1,0.5\n')
    steps = friction_arm('trajectory', str(tmp_path / 'steps.csv'))
    assert steps.returncode == 2 and len(steps.stderr.splitlines()) == 1
    assert 'has a step at 1 s (a time given twice)' in steps.stderr
    nobody = friction_arm('goto', '0.1', '--node', 'nobody', '--timeout', '2')
    assert nobody.returncode == 2 and 'node /nobody not found' in nobody.stderr
    (tmp_path / 'good.csv').write_text('t,position\n0.5,0.8\n')
    t_file, _ = accepted_span(friction_arm('trajectory', str(tmp_path / 'good.csv')))
    clock, stop = loop
    ros.until(lambda: clock() >= t_file + 3.0, 60.0, '3 s at the end of the trajectory')
    data = stop()

    t, (y_d, v_d) = data.torque_t, data.reference.T
    assert t[0] < t_goto < t_goto + 0.5 < t_file < t[-1]
    ends = [-np.inf, t_goto, t_goto + 0.5, t_file, t_file + 0.5, np.inf]
    values = [(HELD, 0.0), (HELD + (t - t_goto), 1.0), (1.0, 0.0),
              (1.0 - 0.4 * (t - t_file), -0.4), (0.8, 0.0)]
    phases = [((t > a - HALF) & (t < b - HALF), y, v)
              for a, b, (y, v) in zip(ends[:-1], ends[1:], values)]
    for inside, y, v in phases:
        assert np.count_nonzero(inside) >= 400              # each phase sampled
        np.testing.assert_allclose(y_d[inside], np.broadcast_to(y, t.shape)[inside], atol=1e-9)
        np.testing.assert_allclose(v_d[inside], v, atol=1e-9)
    assert abs(data.x1[-1] - 0.8) < 1e-3
