"""
The nodes as separate processes over DDS (localhost only, a fresh domain per test).

The shared experiment (conftest.switch_bag: row-1 gains on their limit cycle,
then large gains at 7 s, all through the real nodes in lockstep at 5 kHz)
serves the checks on the recorded response and on the bag; the other tests
start the nodes they need themselves.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import time

from conftest import parameter_client, rclpy_available
import numpy as np
import pytest

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')]

SAMPLE_RATE = 5000.0
RESOLUTION = 3.84e-5


# --------------------------------------------------------------------------- helpers

def get_doubles(ros, client, names):
    values = ros.wait(client.get_parameters(names)).values
    return [list(v.double_array_value) for v in values]


# --------------------------------------------------------------------------- parameters

def test_rejected_update_keeps_gains(nodes, ros):
    """Unstable poles, NaN, wrong lengths: rejected with the reason, the old gains stay."""
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    configs = []
    from friction_arm.nodes.common import CONFIG_QOS

    ros.node.create_subscription(String, '/arm/controller/config',
                                 lambda m: configs.append(m.data), CONFIG_QOS)
    nodes.start('controller')
    client = parameter_client(ros, 'controller')
    ros.until(lambda: configs, 30.0, 'the start config')
    before = get_doubles(ros, client, ['N', 'L', 'controller_poles', 'observer_poles'])
    assert before[0] == pytest.approx([-0.26, -0.06])

    for params, expected in (
            ([Parameter('controller_poles', value=[0.5, 1.0])], 'unstable pole pair'),
            ([Parameter('observer_poles', value=[float('nan'), 1.0])], 'finite'),
            ([Parameter('N', value=[-1.0, -0.1, 3.0])], '2 entries'),
            ([Parameter('L', value=[-50.0, 1.0])], 'unstable observer poles'),
            ([Parameter('controller_poles', value=[-3.0, 1.0]),
              Parameter('N', value=[-0.1, -0.2])], 'disagrees')):
        result = ros.wait(client.set_parameters_atomically(params)).result
        assert not result.successful
        assert expected in result.reason, result.reason
        assert get_doubles(ros, client, ['N', 'L', 'controller_poles',
                                         'observer_poles']) == before
    ros.spin(0.3)
    assert len(configs) == 1                      # nothing accepted, nothing published
    assert 'rejected parameter change: unstable pole pair' in nodes.log('controller')

    # a good change sets the other form too and is published
    result = ros.wait(client.set_parameters_atomically(
        [Parameter('controller_poles', value=[-7.0, 3.0])])).result
    assert result.successful, result.reason
    n, poles = get_doubles(ros, client, ['N', 'controller_poles'])
    assert n == pytest.approx([-0.026 * 58.0, 0.071 - 0.026 * 14.0])
    assert poles == pytest.approx([-7.0, 3.0])
    update = [Parameter('L', value=[10.30723, 15.93829])]
    result = ros.wait(client.set_parameters(update)).results[0]
    assert result.successful
    assert get_doubles(ros, client, ['observer_poles'])[0] == pytest.approx([-6.519, 1.26],
                                                                            abs=1e-4)
    ros.until(lambda: len(configs) == 3, 10.0, 'two more configs')
    import yaml

    last = yaml.safe_load(configs[-1])
    assert last['gains']['L'] == pytest.approx([10.30723, 15.93829])
    assert last['gains']['N'] == pytest.approx(n)


def test_analyzer_answers_for_gains_in_force(nodes, ros):
    """
    ~/analyze and ~/verify read the controller's loop live and answer for it.

    ~/recommend is checked in test_watch.py, where the cure's design is cached.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    diagnostics = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: diagnostics.append(m), 10)
    nodes.start('controller')
    nodes.start('analyzer', 'controller_node:=controller')     # a declared override starts it
    client = parameter_client(ros, 'controller')
    service = ros.node.create_client(Trigger, '/analyzer/analyze')
    ros.until(service.service_is_ready, 60.0, 'the analyzer')

    def analyze():
        response = ros.wait(service.call_async(Trigger.Request()), timeout=120.0)
        return response.success, json.loads(response.message)

    ok, first = analyze()
    assert ok, first
    assert first['gains']['N'] == pytest.approx([-0.26, -0.06])
    assert first['cycle'] and first['stable']
    assert first['amplitude'] == pytest.approx(0.2082, rel=5e-3)
    assert first['period'] == pytest.approx(2.2292, rel=5e-3)
    assert len(first['floquet_multipliers']) == 4

    # row 2 of the reference table, set at runtime: the answer follows the gains in force
    assert ros.wait(client.set_parameters_atomically(
        [Parameter('observer_poles', value=[-6.519, 1.26])])).result.successful
    ok, second = analyze()
    assert ok, second
    assert second['observer_poles'] == pytest.approx([-6.519, 1.26], abs=1e-6)
    assert second['amplitude'] == pytest.approx(0.1524, rel=5e-3)
    assert second['period'] == pytest.approx(1.8541, rel=5e-3)

    # past the fold: no cycle, still an answer
    assert ros.wait(client.set_parameters_atomically(
        [Parameter('controller_poles', value=[-9.5, 16.454482671904337]),
         Parameter('observer_poles', value=[-11.4, 19.745379206285204])])).result.successful
    # while it computes, the analyzer's other services answer
    future = service.call_async(Trigger.Request())
    analyzer = parameter_client(ros, 'analyzer')
    t0 = time.monotonic()
    ros.wait(analyzer.get_parameters(['tol']), timeout=5.0)
    assert time.monotonic() - t0 < 2.0
    third = json.loads(ros.wait(future, timeout=120.0).message)
    assert third['cycle'] is False and 'reason' in third
    ros.until(lambda: len(diagnostics) >= 3, 10.0, 'diagnostics')
    assert diagnostics[0].status[0].name == 'friction_arm: limit cycle'

    # ~/verify on the same live gains: past the fold III of the r family (r = 17.735)
    verify = ros.node.create_client(Trigger, '/analyzer/verify')
    ros.until(verify.service_is_ready, 10.0, '~/verify')
    response = ros.wait(verify.call_async(Trigger.Request()), timeout=120.0)
    checked = json.loads(response.message)
    assert response.success and checked['verdict'] == 'cycle-free'
    assert checked['gains']['N'] == third['gains']['N']
    assert checked['margin'] == pytest.approx(19.0 - 17.735, abs=2e-3)
    # ~/recommend: test_watch.py::test_cure_refusals_say_why (the cure's design, cached)


# --------------------------------------------------------------------------- recorder

def _wait_for_bag_data(folder: Path, timeout=120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        files = list(folder.glob('*.mcap'))
        if files and files[0].stat().st_size > 200_000:
            return
        time.sleep(0.1)
    raise AssertionError('the recorder wrote nothing')


def test_recorder_killed_mid_run_leaves_readable_bag(nodes, ros, tmp_path):
    """SIGKILL: no metadata, no MCAP summary, yet the bag reads, losing at most the last second."""
    from friction_arm.bags import read_bag
    from friction_arm.nodes.common import CLOCK_QOS
    from rosgraph_msgs.msg import Clock

    sim = []                                  # (wall, simulated time) as /clock shows it
    ros.node.create_subscription(
        Clock, '/clock', lambda m: sim.append((time.monotonic(),
                                               m.clock.sec + 1e-9 * m.clock.nanosec)), CLOCK_QOS)
    bag = tmp_path / 'killed'
    recorder = nodes.start('recorder', f'bag:={bag}')
    nodes.start('controller', 'use_sim_time:=true')
    nodes.start('plant', 'duration:=60.0', 'wait_subscribers:=2')
    _wait_for_bag_data(bag)
    ros.until(lambda: sim, what='/clock at this test node')   # discovery may lag under load
    ros.spin(2.0)
    recorder.kill()
    t_kill = time.monotonic()
    recorder.wait()
    ros.spin(0.2)
    nodes.stop('plant')
    assert not (bag / 'metadata.yaml').exists()

    data = read_bag(bag)
    assert not data.complete and 'unfinished' in data.note
    n = data.t.size
    np.testing.assert_allclose(data.t, np.arange(n) / SAMPLE_RATE, atol=1e-9)   # no gap
    # each torque is logged at the time of the sample it answers, none missing before the cut
    m = data.torque.size
    np.testing.assert_allclose(data.torque_t, data.t[:m], atol=1e-9)
    assert data.counts['/arm/controller/config'] == 1
    # everything that was simulated a second (wall) before the kill is in the bag
    earlier = [s for w, s in sim if w <= t_kill - 1.0]
    assert earlier, 'no /clock seen a second before the kill'
    assert data.t[-1] >= earlier[-1] - 1e-3
    assert data.torque_t[-1] >= earlier[-1] - 1e-3
    print(f'\nkilled at simulated {sim[-1][1]:.3f} s, bag holds up to {data.t[-1]:.3f} s')


def test_recorder_sigint_closes_bag(nodes, ros, tmp_path):
    """SIGINT while data flows: the recorder drains, closes, and the bag is complete (SQLite3)."""
    from friction_arm.bags import read_bag

    bag = tmp_path / 'stopped'
    nodes.start('recorder', f'bag:={bag}', 'storage:=sqlite3')
    nodes.start('controller', 'use_sim_time:=true')
    plant = nodes.start('plant', 'duration:=1.0', 'wait_subscribers:=2')
    plant.wait(120)
    assert plant.returncode == 0
    assert nodes.stop('controller') == 0
    assert nodes.stop('recorder') == 0
    data = read_bag(bag)
    assert data.complete and data.storage == 'sqlite3'
    assert data.counts['/arm/joint_states'] == 5001
    assert data.counts['/arm/joint_command'] == 5001


# --------------------------------------------------------------------------- controller safety

def test_controller_holds_zero_torque_when_samples_stop(nodes, ros):
    """Realtime: samples stop -> one 0 N m command (stamped with the last sample) and a warning."""
    from friction_arm.bags import contract
    from friction_arm.nodes import wire
    from friction_arm.nodes.common import DATA_QOS
    from sensor_msgs.msg import JointState

    torques, stamps = [], []

    def on_command(data):
        stamp, u = wire.read_command(data)
        stamps.append(stamp)
        torques.append(u)

    ros.node.create_subscription(JointState, '/arm/joint_command', on_command, DATA_QOS,
                                 raw=True)
    pub = ros.node.create_publisher(JointState, '/arm/joint_states', DATA_QOS)
    nodes.start('controller', 'encoder_timeout:=0.3')
    ros.until(lambda: pub.get_subscription_count() > 0, 60.0, 'the controller')
    ros.spin(0.5)
    for k in range(20):
        pub.publish(contract.encode_joint_state(k * 200_000, 0.2))     # at its 5 kHz
        ros.spin(0.001)
    ros.until(lambda: len(torques) >= 20, 10.0, '20 torques')
    assert all(abs(u) > 0.1 for u in torques[:20])        # x1 = 0.2 rad: a real command
    ros.until(lambda: len(torques) >= 21, 5.0, 'the zero torque')
    assert torques[20] == 0.0
    assert stamps == [k * 200_000 for k in range(20)] + [19 * 200_000]   # the sample answered
    holding = 'no encoder samples for 0.3 s: holding zero torque'
    ros.until(lambda: holding in nodes.log('controller'),
              5.0, 'the warning')


@pytest.mark.alone
def test_plant_realtime_mode(nodes, ros, tmp_path):
    """Realtime at 1 kHz: samples on the wall clock, torques applied as they arrive."""
    stats = tmp_path / 'stats.json'
    nodes.start('controller', 'sample_rate:=1000.0')
    plant = nodes.start('plant', 'clock_mode:=realtime', 'sample_rate:=1000.0',
                        'duration:=2.0', f'stats_file:={stats}')
    nodes.procs['controller'].poll()
    plant.wait(120)
    assert plant.returncode == 0, nodes.log('plant')
    log = nodes.log('controller')
    assert 'samples arrive at 1000 Hz, as sample_rate 1000 Hz says' in log
    assert '[ERROR]' not in log and 'until they agree' not in log
    report = json.loads(stats.read_text())
    assert report['samples'] == 2000
    assert report['wall_time'] == pytest.approx(2.0, abs=0.2)
    assert report['replies'] > 1900
    # latency is a speed figure: benchmarks/loop_rate.py measures it; here it must only exist
    assert 0.0 < report['latency_us']['p50'] <= report['latency_us']['p99']
    assert math.isfinite(report['latency_us']['p99'])


def test_controller_holds_zero_torque_at_a_wrong_sample_rate(nodes, ros):
    """
    Plant at 1 kHz, controller at its default 5 kHz (lockstep, started by hand).

    The median of the first 10 sample spacings gives 1000 Hz, so from the 11th
    sample on the controller answers 0 N m, says so on its log (error) and on
    /diagnostics (ERROR, both rates, repeated while it lasts), and the plant
    runs on to its end.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from friction_arm.bags import contract
    from friction_arm.nodes import wire
    from friction_arm.nodes.common import DATA_QOS
    from sensor_msgs.msg import JointState

    torques, efforts, statuses = [], {}, []
    torque_sub = ros.node.create_subscription(
        JointState, '/arm/joint_command', lambda m: torques.append(wire.read_command(m)[1]),
        DATA_QOS, raw=True)

    def on_sample(data):
        stamp, _, _, _, effort = contract.decode_joint_state(data)
        efforts[round(stamp * 1e-6)] = effort[0]          # sample k at k ms

    ros.node.create_subscription(JointState, '/arm/joint_states', on_sample, DATA_QOS, raw=True)
    diagnostics_sub = ros.node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: statuses.extend(s for s in m.status if s.name == 'friction_arm: sample rate'),
        10)
    nodes.start('controller', 'use_sim_time:=true')
    # the controller's first torques reach this node only once its writers know our readers
    # (volatile durability; the plant waits for our joint_states reader alone)
    ros.until(lambda: torque_sub.get_publisher_count() > 0
              and diagnostics_sub.get_publisher_count() > 0, 60.0,
              "the controller's torque and diagnostics publishers")
    plant = nodes.start('plant', 'sample_rate:=1000.0', 'duration:=0.3', 'wait_subscribers:=2')
    ros.until(lambda: plant.poll() is not None, 120.0, 'the plant to finish')
    assert plant.returncode == 0, nodes.log('plant')
    # every torque too: a datagram lost on the way is repaired at the writer's next
    # heartbeat (Fast DDS: every 3 s), and the torques are counted below
    ros.until(lambda: len(statuses) >= 2 and len(efforts) == 301 and len(torques) >= 301, 10.0,
              lambda: 'the ERROR status twice, every sample and a torque for each (had '
                      f'{len(statuses)}, {len(efforts)}, {len(torques)})')
    error = statuses[0]
    assert error.level == DiagnosticStatus.ERROR and error.hardware_id == 'arm'
    assert '1000 Hz' in error.message and '5000 Hz' in error.message
    assert {v.key: v.value for v in error.values} == {
        'measured_rate': '1000', 'sample_rate': '5000', 'holding_zero_torque': 'True'}
    assert all(s.level == DiagnosticStatus.ERROR for s in statuses)
    assert ('[ERROR]' in nodes.log('controller') and 'samples arrive at 1000 Hz, but '
            "sample_rate (the observer's step) is 5000 Hz: holding zero torque until they agree"
            in nodes.log('controller'))
    # the effort of sample k is the torque that answered sample k - 1: samples 0..9 got the
    # control law (x1 = 3.1 rad: a large command), every sample from the 11th on 0 N m
    assert all(abs(efforts[k]) > 0.1 for k in range(1, 11))
    assert all(efforts[k] == 0.0 for k in range(11, 301))
    first_zero = torques.index(0.0)
    assert 0 < first_zero <= 10 + nodes.log('plant').count('sending it again')
    assert all(abs(u) > 0.1 for u in torques[:first_zero])
    assert torques[first_zero:] == [0.0] * (len(torques) - first_zero)
    assert len(torques) - first_zero >= 290


def test_lockstep_survives_lost_and_late_torques(nodes, ros):
    """
    Lockstep over best-effort loop subscriptions survives lost and late torques.

    A torque that never comes and one that comes 1.5 s late both end in the
    sample being sent again, and the plant steps exactly once per sample
    (each sample's effort is the answer to the sample before).
    """
    from friction_arm.bags import contract
    from friction_arm.nodes import wire
    from friction_arm.nodes.common import DATA_QOS
    from sensor_msgs.msg import JointState

    lost, late = 50, 120
    seen = []                                   # (k, effort) of every sample received
    pub = ros.node.create_publisher(JointState, '/arm/joint_command', DATA_QOS)

    def answer(k):
        return 1e-4 * (k + 1)

    def on_sample(data):
        stamp, _, _, _, effort = contract.decode_joint_state(data)
        k = round(stamp * SAMPLE_RATE * 1e-9)
        first = all(k != j for j, _ in seen)
        seen.append((k, effort[0]))
        if k == lost and first:
            return                              # this answer is lost
        if k == late and first:
            time.sleep(1.5)                     # and this one comes late
        pub.publish(wire.command(stamp, answer(k)))

    ros.node.create_subscription(JointState, '/arm/joint_states', on_sample, DATA_QOS, raw=True)
    plant = nodes.start('plant', 'duration:=0.06', 'wait_subscribers:=1')
    ros.until(lambda: plant.poll() is not None, 120.0, 'the plant to finish')
    assert plant.returncode == 0, nodes.log('plant')
    assert nodes.log('plant').count('sending it again') == 2
    ks = [k for k, _ in seen]
    assert sorted(set(ks)) == list(range(301))
    assert sorted(k for k in set(ks) if ks.count(k) > 1) == [lost, late]
    efforts = dict(seen)
    for k in range(1, 301):
        assert efforts[k] == pytest.approx(answer(k - 1), abs=1e-15), k


# --------------------------------------------------------------------------- parameters

def run_node(name, *ros_args, cwd, domain):
    """
    Run node ``name`` to its end with ``ros_args``.

    Return the CompletedProcess (stdout and stderr apart); raise
    subprocess.TimeoutExpired if it keeps running.
    """
    import subprocess
    import sys

    from friction_arm.experiment.processes import ros_environment

    return subprocess.run([sys.executable, '-m', f'friction_arm.nodes.{name}', '--ros-args',
                           *ros_args], capture_output=True, text=True, timeout=60, cwd=cwd,
                          env=ros_environment(domain), stdin=subprocess.DEVNULL)


@pytest.mark.parametrize('name, node_class, given, meant', [
    ('plant', 'PlantNode', 'clock:=realtime', 'clock_mode'),
    ('controller', 'ControllerNode', 'controller_pole:=[-7.0,3.0]', 'controller_poles'),
    ('analyzer', 'AnalyzerNode', 'controler_node:=controller', 'controller_node'),
    ('recorder', 'RecorderNode', 'storage_plugin:=sqlite3', 'storage'),
])
def test_unknown_parameter_is_refused(ros_domain, tmp_path, name, node_class, given, meant):
    """
    A mistyped -p override ends the node before it does anything.

    Exit code 2 and one line on stderr naming the parameter and the one meant
    (the recorder creates no bag).
    """
    wrong = given.split(':=')[0]
    result = run_node(name, '-p', given, '-p', 'use_sim_time:=false', cwd=tmp_path,
                      domain=ros_domain)
    assert result.returncode == 2, result.stderr
    assert result.stderr == (f"{node_class}: error: unknown parameter '{wrong}' "
                             f'(did you mean {meant}?)\n')
    assert result.stdout == ''
    assert list(tmp_path.iterdir()) == []


def test_unknown_parameter_in_a_params_file_is_refused(ros_domain, tmp_path):
    """
    An unknown name in a --params-file is refused too.

    The node's own section counts (another node's does not); several unknown
    names go in one line, the declared ones listed when a name is like none
    of them.
    """
    import yaml

    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({
        'controller': {'ros__parameters': {'sample_rat': 1000.0, 'xyz': 1, 'use_sim_time': True,
                                           'compensation': 'none'}},
        'plant': {'ros__parameters': {'clock': 'realtime'}}}))
    result = run_node('controller', '--params-file', str(params), cwd=tmp_path,
                      domain=ros_domain)
    assert result.returncode == 2, result.stderr
    line, = result.stderr.splitlines()
    assert line.startswith("ControllerNode: error: unknown parameters 'sample_rat' (did you mean "
                           "sample_rate?), 'xyz'; known: L, N, busy_poll, compensation, ")
