"""
The limit-cycle watch and the cure: offline on simulated encoders, and on the running loop.

Offline, a :class:`~friction_arm.analysis.watch.Watch` is fed an encoder made
from the exact event-driven simulation (interpolated to 5 kHz, quantised to
the rig's count) in the analyzer's takes, with the reference the controller
followed at each sample; the cycle's settling is found from the simulation's
exact turning points and its peak and period by shooting, which the watch
does not use. On the running loop, the nodes run an
experiment (``config/cure.yaml``) with the analyzer's auto_cure, and the bag
is read back: its events, its segments and the encoder after the change
(:func:`check_cure`, on the bag of the demo's section (e), which runs that
config: ``test_cli.py``; and a cure that cannot work, here).
"""

from __future__ import annotations

import dataclasses
import json

from conftest import CONFIG, parameter_client, rclpy_available
from friction_arm.analysis.shooting import find_cycle
from friction_arm.analysis.watch import predicted, Watch
from friction_arm.bags.contract import encode_string, EVENTS
from friction_arm.model.gains import gains_from_poles
from friction_arm.model.params import ArmParams, ENCODER_RESOLUTION, LARGE_GAINS
from friction_arm.model.reference import Reference
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
import numpy as np
import pytest

STUDY_START = (3.1, 0.0, 3.0, 0.0)
TAKE = 0.05                      # s of samples per take, as the analyzer's TAKE_PERIOD
RATE = 5000.0                    # Hz: the encoder's
# an arm with less friction than the controller's model compensates: its row-1 cycle is
# another one (peak 0.54 rad, period 1.98 s), and the gains designed for the model cycle on it
LESS_FRICTION = dataclasses.replace(ArmParams(), Fs=0.8 * ArmParams().Fs, Fc=0.8 * ArmParams().Fc)
# ~/recommend's settings in the node tests: a narrow chart, so that the design takes seconds
OK, WARN = 0, 1                  # diagnostic_msgs/DiagnosticStatus levels
RECOMMEND = {'recommend.alpha_min': 1.2, 'recommend.alpha_max': 1.5,
             'recommend.max_steady_state_error': 1e-3, 'recommend.margin': 0.5}


def encoder(spec: ModelSpec, xi0, duration: float, reference: Reference | None = None):
    """
    Return (t, x1, traj) of a 5 kHz encoder on the exact simulation: quantised to one count.

    The loop follows ``reference`` (default: the spec's set point).
    """
    traj = simulate(spec, xi0, duration, reference=reference)
    t = np.arange(0.0, duration, 1.0 / RATE)
    x1 = np.interp(t, traj.t, traj.xi[:, 0])
    return t, np.floor(x1 / ENCODER_RESOLUTION) * ENCODER_RESOLUTION, traj


def watched(t, x1, check_period: float = 1.0, reference=None):
    """
    Feed a Watch the samples in takes of TAKE s; return it and its (t, Oscillation) checks.

    ``reference`` (n, 2): y_d, dy_d/dt at each sample, fed with them (None: none, the origin).
    """
    w, checks, next_check = Watch(), [], -np.inf
    step = int(round(TAKE * RATE))
    for k in range(0, t.size, step):
        w.add(t[k:k + step], x1[k:k + step],
              None if reference is None else reference[k:k + step])
        if w.t.size and w.t[-1] >= next_check:
            next_check = w.t[-1] + check_period
            checks.append((float(w.t[-1]), w.check()[0]))
    return w, checks


def settled_at(traj, peak: float, rel: float = 0.01) -> float:
    """Return the first maximum [s] from which every maximum is within ``rel`` of ``peak``."""
    x2_before = traj.xi[np.searchsorted(traj.t, traj.extrema_t) - 1, 1]
    t_max = traj.extrema_t[x2_before > 0]
    off = np.abs(traj.extrema_xi[x2_before > 0, 0] - peak) > rel * peak
    return float(t_max[np.flatnonzero(off)[-1] + 1])


def test_row1_cycle_is_detected_within_three_periods_of_settling():
    spec = ModelSpec()
    cycle = find_cycle(spec)
    t, x1, traj = encoder(spec, STUDY_START, 20.0)
    _, checks = watched(t, x1)
    seen = [(tc, osc) for tc, osc in checks if osc is not None]
    assert seen, 'the row-1 cycle was not detected in 20 s'
    t_seen, osc = seen[0]
    settled = settled_at(traj, cycle.amplitude)
    assert 5.0 < settled < 9.0                       # the transient from the study's start
    assert t_seen - settled <= 3 * cycle.period, (t_seen, settled)
    assert all(o is not None for tc, o in checks if tc >= t_seen)   # and it stays
    assert osc.peak == pytest.approx(cycle.amplitude, rel=0.02)
    assert osc.period == pytest.approx(cycle.period, rel=0.02)
    assert osc.periods >= 2 and osc.since < t_seen - 2 * cycle.period
    w, _ = watched(t, x1)
    assert not w.resting(cycle.period)


def test_a_sustained_oscillation_needs_two_periods():
    """Equal swings, then rest: two maxima (one period) are no cycle yet, three (two) are."""
    period, t = 2.2, np.arange(0.0, 12.0, 1.0 / RATE)
    for maxima, expected in ((2, False), (3, True)):
        end = (maxima - 0.5) * period        # maxima at (k + 1/4) period, then a zero crossing
        x1 = np.where(t < end, 0.2 * np.sin(2 * np.pi * t / period), 0.0)
        x1 = np.floor(x1 / ENCODER_RESOLUTION) * ENCODER_RESOLUTION
        w = Watch()
        w.add(t[t < end + 0.3 * period], x1[t < end + 0.3 * period])
        assert (w.check()[0] is not None) is expected, maxima


@pytest.mark.parametrize('peak, period', [(0.2082, 2.5), (0.25, 2.2293)])
def test_a_cycle_differing_in_peak_or_period_is_not_predicted(peak, period):
    """The model's row-1 cycle (0.2082 rad, 2.2293 s) against a measured one off in one of them."""
    from friction_arm.analysis.watch import Oscillation

    told = predicted(ModelSpec(), Oscillation(peak, period, 0.0, 10.0, 3))
    assert told['model_cycle']['amplitude'] == pytest.approx(0.2082, abs=1e-4)
    assert told['predicted'] is False
    assert predicted(ModelSpec(), Oscillation(0.2082, 2.2293, 0.0, 10.0, 3))['predicted'] is True


@pytest.mark.parametrize('gains, xi0, turns', [
    (LARGE_GAINS, STUDY_START, 3),                                         # to rest
    (gains_from_poles((-1.5, 5.0), (-12.0, 4.0)), (0.3, 0.0, 0.3, 0.0), 20),  # swings die out
], ids=['large-gains', 'decaying-swings'])
def test_no_false_alarm(gains, xi0, turns):
    spec = ModelSpec(gains=gains)
    t, x1, traj = encoder(spec, xi0, 30.0)
    w, checks = watched(t, x1)
    assert traj.extrema_t.size >= turns             # it does swing before it rests
    assert [tc for tc, osc in checks if osc is not None] == []
    assert w.resting(5.0)


def test_model_predicts_its_own_cycle_and_not_another_arms():
    arm = ModelSpec(arm=LESS_FRICTION, design=ArmParams())    # the controller's model: nominal
    t, x1, _ = encoder(arm, STUDY_START, 20.0)
    w, _ = watched(t, x1)
    assert w.last is not None and w.last.peak > 0.4           # the other arm's cycle
    told = predicted(ModelSpec(), w.last)
    assert told['predicted'] is False
    assert told['model_cycle']['amplitude'] == pytest.approx(0.2082, abs=1e-3)
    assert predicted(arm, w.last)['predicted'] is True


def test_a_commanded_step_or_ramp_is_no_limit_cycle():
    """
    The large gains following steps of 0.5 rad every s, then ramps of 0.5 rad/s up and down.

    The arm settles at every hold (the large gains from rest) and follows every
    ramp, so the watch, fed the reference, never reports an oscillation, and
    watches nothing while a ramp runs. The same samples without the reference
    do look like one (peak 0.5 rad, period 2 s): the record would fool a watch
    that ignored the reference.
    """
    rows = [row for k in range(8) for row in ([2 * k, 0.0], [2 * k + 1, 0.0],
                                              [2 * k + 1, 0.5], [2 * k + 2, 0.5])]
    rows += [[16.0 + k, 0.5 * (k % 2)] for k in range(9)]       # ramps at +-0.5 rad/s
    reference = Reference.from_rows(rows)
    t, x1, _ = encoder(ModelSpec(gains=LARGE_GAINS), (0.0, 0.0, 0.0, 0.0), 26.0, reference)
    followed = np.column_stack(reference.values(t))
    w, checks = watched(t, x1, reference=followed)
    # checked once a second while a set point is held (18 s of the 26)
    assert len(checks) >= 16 and [tc for tc, osc in checks if osc is not None] == []
    w.add(t[-1] + 1.0 / RATE + np.arange(3) / RATE, np.full(3, 0.2), [[0.1, 0.5]] * 3)
    assert w.setpoint is None and w.t.size == 0 and w.check() == (None, False)
    _, blind = watched(t, x1)
    fooled = [osc for _, osc in blind if osc is not None]
    assert fooled and fooled[0].peak == pytest.approx(0.5, abs=1e-3)
    assert fooled[0].period == pytest.approx(2.0, rel=1e-3)


def test_a_cycle_is_measured_about_the_set_point_held_and_anew_after_a_step():
    """
    Row 1 held at 1 rad from the study's start about it, then a step to -0.5 rad at 12 s.

    Held at y_d the loop is the loop at the origin moved by y_d (docs/model.md),
    so the watch measures the row-1 cycle about 1 rad: peak and period within
    2 % of shooting's at that set point (0.2082 rad about it), which predicted()
    finds and matches. After the step the window starts anew: nothing is
    reported until the cycle about -0.5 rad has held two periods, and then it is
    that cycle, from maxima after the step.
    """
    spec = ModelSpec()
    held = find_cycle(spec.replace(setpoint=1.0))
    assert held.amplitude == pytest.approx(0.2082, abs=1e-4)
    reference = Reference.from_rows([[12.0, 1.0], [12.0, -0.5]], setpoint=1.0)
    start = (1.0 + STUDY_START[0], 0.0, 1.0 + STUDY_START[2], 0.0)
    t, x1, _ = encoder(spec, start, 30.0, reference)
    _, checks = watched(t, x1, reference=np.column_stack(reference.values(t)))
    before = [osc for tc, osc in checks if osc is not None and tc < 12.0]
    after = [(tc, osc) for tc, osc in checks if osc is not None and tc >= 12.0]
    assert before and after
    osc = before[-1]
    assert osc.setpoint == 1.0
    assert osc.peak == pytest.approx(held.amplitude, rel=0.02)
    assert osc.period == pytest.approx(held.period, rel=0.02)
    told = predicted(spec, osc)
    assert told['predicted'] is True and told['model_cycle']['setpoint'] == 1.0
    assert told['model_cycle']['amplitude'] == pytest.approx(held.amplitude, rel=1e-3)
    t_after, first = after[0]
    assert first.setpoint == -0.5 and first.since > 12.0 and t_after > 12.0 + 2 * held.period
    assert first.peak == pytest.approx(held.amplitude, rel=0.02)


def test_a_new_run_starts_the_window_anew():
    t, x1, _ = encoder(ModelSpec(), STUDY_START, 20.0)
    w, _ = watched(t, x1)
    assert w.last is not None
    w.add(t[:1000], np.zeros(1000))                 # time goes back: another run
    assert w.t.size < 200 and w.last is None and w.check() == (None, False)


@pytest.mark.parametrize('name, value', [('window', 0.0), ('rate', -1.0),
                                         ('tolerance', float('nan'))])
def test_watch_settings_are_checked(name, value):
    with pytest.raises(ValueError, match=f'watch {name} must be a positive number'):
        Watch(**{name: value})


# ------------------------------------------------------------------ the running loop
def cure_run(tmp_path, duration: float, plant_model, initial_state, initial_estimate,
             **analyzer):
    """Run config/cure.yaml for ``duration`` s on another arm and start; return the bag."""
    from friction_arm.bags import read_bag
    from friction_arm.experiment.config import load_config
    from friction_arm.experiment.runner import run_experiment

    cfg = load_config(CONFIG / 'cure.yaml')
    cfg.duration = duration
    cfg.analyzer = {**cfg.analyzer, **RECOMMEND, **analyzer}
    cfg.plant_model = plant_model
    cfg.initial_state, cfg.initial_estimate = tuple(initial_state), tuple(initial_estimate)
    bag = tmp_path / 'bag'
    run_experiment(cfg, bag, quiet=True, log_dir=tmp_path / 'logs')
    return read_bag(bag)


def events_of(bag) -> list[str]:
    return [e.name for e in bag.events]


def watch_statuses(bag_path):
    """Return (level, message) of every watch status on /diagnostics in the bag."""
    from friction_arm.bags.contract import decode_diagnostics, DIAGNOSTICS
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([bag_path]) as reader:
        for conn, _, data in reader.messages([c for c in reader.connections
                                              if c.topic == DIAGNOSTICS]):
            out += [(level, msg) for name, level, msg, _ in decode_diagnostics(data)
                    if name == 'friction_arm: limit cycle watch']
    return out


def check_cure(bag) -> None:
    """
    Check a cure run of config/cure.yaml (the demo's section (e) runs it; test_cli checks it).

    The row-1 cycle from the study's start detected within 3 periods of its
    settling (the exact simulation's), with peak and period within 2 % of
    shooting's, predicted; the gains chosen verified and set as the bag's
    second segment; the encoder still (not one count of swing) within 5
    periods of the change, to the end; the watch's WARN on /diagnostics, OK at the end.
    """
    names = events_of(bag)
    assert names == ['detected', 'predicted', 'gains-chosen', 'gains-set', 'cured'], names
    ev = {e.name: e for e in bag.events}
    cycle = find_cycle(ModelSpec())
    t_seen = ev['detected'].doc['stamp']
    settled = settled_at(simulate(ModelSpec(), STUDY_START, 20.0), cycle.amplitude)
    assert t_seen - settled <= 3 * cycle.period
    assert ev['detected'].doc['peak'] == pytest.approx(cycle.amplitude, rel=0.02)
    assert ev['detected'].doc['period'] == pytest.approx(cycle.period, rel=0.02)
    assert ev['predicted'].doc['model_cycle']['amplitude'] == pytest.approx(cycle.amplitude,
                                                                            rel=0.01)
    assert ev['gains-chosen'].doc['verified'] == 'cycle-free'
    assert len(bag.configs) == 2 and bag.segment_of_event(ev['gains-set']) == 1
    seg = bag.segments()[1]
    assert seg.config['controller_poles'] == pytest.approx(ev['gains-chosen'].doc[
        'controller_poles'], rel=1e-9)
    t_set = ev['gains-set'].doc['stamp']
    moving = seg.t[np.flatnonzero(seg.x1 != seg.x1[-1])]      # the last change of a count
    t_still = moving[-1] if moving.size else seg.t[0]
    assert t_still - t_set <= 5 * cycle.period and seg.t[-1] - t_still >= cycle.period
    assert ev['cured'].doc['stamp'] - t_set <= 5 * cycle.period
    levels = watch_statuses(bag.path)
    warns = [msg for level, msg in levels if level == WARN]
    assert any('predicted by the model' in m and 'not predicted' not in m for m in warns)
    assert levels[-1][0] == OK                      # OK again at the end


@pytest.mark.ros
@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_a_cure_that_cannot_work_is_reverted(tmp_path, ros_domain):
    """On an arm with less friction than the model: not predicted; its cure cycles, undone."""
    own = find_cycle(ModelSpec(arm=LESS_FRICTION, design=ArmParams())).state   # on its cycle
    # detected at 6.2-6.3 s (its period 1.98 s), undone at the first watch check (every 1 s
    # of sample time) after 2 periods, 10.2-10.3 s: 12.5 s leaves a check after that whatever
    # its phase (with 11 s, the run ended before it in 3 runs of 7)
    bag = cure_run(tmp_path, 12.5, plant_model=LESS_FRICTION, initial_state=own[:2],
                   initial_estimate=own[2:], **{'cure.periods': 2.0})
    names = events_of(bag)
    # the new gains' own cycle may be detected (and not predicted) before the cure is undone
    assert names[:4] == ['detected', 'not-predicted', 'gains-chosen', 'gains-set'], names
    assert 'reverted' in names and names.count('gains-set') == 1, names
    assert set(names[4:names.index('reverted')]) <= {'detected', 'not-predicted'}, names
    ev = {e.name: e for e in bag.events[:4]}
    ev['reverted'] = bag.events[names.index('reverted')]
    assert ev['detected'].doc['peak'] > 0.4                  # the arm's own cycle
    assert ev['not-predicted'].doc['model_cycle']['amplitude'] == pytest.approx(0.2082, abs=1e-3)
    # both changes are in the bag: three configurations, the last the first's gains again
    assert len(bag.configs) == 3
    assert [bag.segment_of_event(ev[n]) for n in ('gains-set', 'reverted')] == [1, 2]
    first, _, last = (c.doc for c in bag.configs)
    assert last['controller_poles'] == pytest.approx(first['controller_poles'])
    assert last['observer_poles'] == pytest.approx(first['observer_poles'])
    warns = [msg for level, msg in watch_statuses(bag.path) if level == WARN]
    assert any('not predicted by the model' in m and 'explain-gap' in m for m in warns)


def test_events_are_read_back_with_the_segment_they_start(tmp_path):
    """A bag's /arm/events: read back in time order, in their segments, in analyze-bag's JSON."""
    from friction_arm.analysis.bag_analysis import analyze
    from friction_arm.bags import BagError, BagWriter, read_bag
    from friction_arm.model.controller import ControllerSettings

    t = np.arange(0.0, 2.0, 0.01)
    with BagWriter(tmp_path / 'bag') as bag:
        bag.config(0.0, ControllerSettings().as_config())
        bag.config(1.0, ControllerSettings(gains=LARGE_GAINS).as_config())
        for tk in t:
            bag.joint_state(tk, 0.1 * np.sin(3 * tk))
            bag.command(tk, 0.0)
        bag.event(1.0, {'event': 'gains-set', 'stamp': 0.999, 'controller_poles': [-1, 2]})
        bag.event(0.5, {'event': 'detected', 'stamp': 0.5, 'peak': 0.1})
    data = read_bag(tmp_path / 'bag')
    assert [(e.t, e.name, data.segment_of_event(e)) for e in data.events] == [
        (0.5, 'detected', 0), (1.0, 'gains-set', 1)]
    report = analyze(data, predict=False).as_dict()
    assert report['events'] == [
        {'t': 0.5, 'segment': 0, 'event': 'detected', 'peak': 0.1},
        {'t': 1.0, 'segment': 1, 'event': 'gains-set', 'controller_poles': [-1, 2]}]
    with BagWriter(tmp_path / 'bad') as bag:
        bag.config(0.0, ControllerSettings().as_config())
        bag.joint_state(0.0, 0.0)
        bag.command(0.0, 0.0)
        bag.write_raw(EVENTS, 0, encode_string('{"event": '))
    with pytest.raises(BagError, match='an /arm/events message is not JSON'):
        read_bag(tmp_path / 'bad')


@pytest.mark.ros
@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_cure_refusals_say_why(nodes, ros):
    """
    ~/cure refuses with the reason, each refusal an event.

    The encoder is the test's: a 0.2 rad, 2.2 s sine published on
    /arm/joint_states; the controller is first absent, then a node of the
    test's own whose parameter service rejects every change.
    """
    from friction_arm.nodes import wire
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    events = []
    ros.node.create_subscription(String, '/arm/events',
                                 lambda m: events.append(json.loads(m.data)), 100)
    nodes.start('analyzer', 'timeout:=1.0', 'recommend.alpha_min:=1.2',
                'recommend.alpha_max:=1.5', 'recommend.margin:=0.5',
                'recommend.max_steady_state_error:=1e-12')      # no radius up to 1000 is enough
    cure = ros.node.create_client(Trigger, '/analyzer/cure')
    ros.until(cure.service_is_ready, 60.0, 'the analyzer')

    def refused(*futures):
        answers = [ros.wait(f, timeout=120.0) for f in futures]
        assert not any(a.success for a in answers)
        return [json.loads(a.message)['reason'] for a in answers]

    assert refused(cure.call_async(Trigger.Request())) == [
        'no sustained oscillation on the encoder to cure']
    samples = ros.node.create_publisher(JointState, '/arm/joint_states', 5000)
    for k, t in enumerate(np.arange(0.0, 9.0, 1 / 500)):   # paced: 9 s of samples in about 1 s
        x1 = np.floor(0.2 * np.sin(2 * np.pi * t / 2.2) / ENCODER_RESOLUTION) * ENCODER_RESOLUTION
        samples.publish(wire.sample(round(t * 1e9), x1, 0.0))
        if k % 100 == 99:
            ros.spin(0.02)
    ros.until(lambda: any(e['event'] == 'detected' for e in events), 30.0, 'the detection')
    detected = next(e for e in events if e['event'] == 'detected')
    assert detected['peak'] == pytest.approx(0.2, rel=1e-3)
    assert detected['period'] == pytest.approx(2.2, rel=1e-3)
    assert refused(cure.call_async(Trigger.Request())) == [
        'controller node /controller does not answer parameter requests']

    controller = rclpy_node(ros, 'controller')
    spec = ModelSpec()
    for name, value in [('N', list(spec.gains.N)), ('L', list(spec.gains.L)),
                        ('controller_poles', list(spec.controller_poles)),
                        ('observer_poles', list(spec.observer_poles)), ('compensation', 'switch'),
                        *((f'model.{k}', v) for k, v in ArmParams().as_dict().items())]:
        controller.declare_parameter(name, value)
    controller.add_on_set_parameters_callback(
        lambda _p: SetParametersResult(successful=False, reason='the drive is locked'))
    first, second = cure.call_async(Trigger.Request()), None
    ros.spin(1.0)                                  # the first is designing now
    second = cure.call_async(Trigger.Request())
    in_progress, no_gains = refused(second, first)
    assert in_progress.startswith('a cure is in progress')
    assert no_gains.startswith('no gains meet the constraints') and 'no pole radius up to 1000' \
        in no_gains
    analyzer = parameter_client(ros, 'analyzer')
    assert ros.wait(analyzer.set_parameters(
        [Parameter('recommend.max_steady_state_error', value=1e-3)])).results[0].successful
    assert refused(cure.call_async(Trigger.Request())) == [
        '/controller rejected the gains chosen: the drive is locked']
    # ~/recommend answers with that design (cached): settings set at runtime, over alpha in
    # [1.2, 1.5] the fold III is lowest at 1.5 (r 13.217, docs/model.md), so with a loose error
    # bound the least effort is 13.217 + margin there
    recommend = ros.node.create_client(Trigger, '/analyzer/recommend')
    response = ros.wait(recommend.call_async(Trigger.Request()), timeout=240.0)
    design = json.loads(response.message)
    assert response.success, design
    assert design['gains']['N'] == pytest.approx(list(spec.gains.N))
    assert design['recommended']['alpha'] == pytest.approx(1.5)
    assert design['recommended']['r'] == pytest.approx(13.217 + 0.5, abs=2e-3)
    assert design['recommended']['steady_state_error_bound'] <= 1e-3
    assert design['verified']['verdict'] == 'cycle-free'
    assert design['settings']['alpha_range'] == [1.2, 1.5]
    ros.spin(0.5)
    reasons = [e['reason'] for e in events if e['event'] == 'cure-refused']
    assert len(reasons) == 5 and reasons[-1].endswith('the drive is locked')


@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_the_analyzer_reads_the_reference_of_each_command():
    """
    The reader of /arm/joint_command's reference: wire.command's layout, rosbags', the old one.

    A command packed by nodes.wire gives its stamp and reference; one serialized by
    rosbags' typestore (bags.contract) the same; one of the layout before, with
    no position or velocity, the origin its controller regulated to.
    """
    from friction_arm.bags.contract import encode_joint_state
    from friction_arm.nodes import wire
    from friction_arm.nodes.wire import read_reference

    stamp = 1_700_000_000_123_456_789
    assert read_reference(wire.command(stamp, 0.3, 1.25, -0.5)) == (stamp, 1.25, -0.5)
    assert read_reference(encode_joint_state(stamp, 1.25, effort=0.3, velocity=-0.5)) == (
        stamp, 1.25, -0.5)
    assert read_reference(encode_joint_state(stamp, None, effort=0.3)) == (stamp, 0.0, 0.0)


@pytest.mark.ros
@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_the_analyzer_watches_about_the_set_point_its_commands_carry(nodes, ros):
    """
    On DDS: the analyzer takes each command's reference with the samples it answers.

    The test publishes an encoder and the commands answering it: 8 s of steps
    between 0 and 0.5 rad every second, the encoder on them (a square wave that a
    watch blind to the reference calls a cycle, peak 0.5 rad, period 2 s:
    test_a_commanded_step_or_ramp_is_no_limit_cycle), then a hold at 1 rad with a
    0.2 rad, 2.2 s sine about it. One detection, of the sine about 1 rad.
    """
    from friction_arm.nodes import wire
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    events = []
    ros.node.create_subscription(String, '/arm/events',
                                 lambda m: events.append(json.loads(m.data)), 100)
    nodes.start('analyzer', 'timeout:=1.0')
    cure = ros.node.create_client(Trigger, '/analyzer/cure')
    ros.until(cure.service_is_ready, 60.0, 'the analyzer')
    samples = ros.node.create_publisher(JointState, '/arm/joint_states', 5000)
    commands = ros.node.create_publisher(JointState, '/arm/joint_command', 5000)
    for k, t in enumerate(np.arange(0.0, 17.0, 1 / 500)):  # paced: 17 s of samples in ~2 s
        y_d = 0.5 * (np.floor(t) % 2) if t < 8.0 else 1.0
        x1 = y_d + (0.2 * np.sin(2 * np.pi * (t - 8.0) / 2.2) if t >= 8.0 else 0.0)
        t_ns = round(t * 1e9)
        samples.publish(wire.sample(t_ns, np.floor(x1 / ENCODER_RESOLUTION) * ENCODER_RESOLUTION,
                                    0.0))
        commands.publish(wire.command(t_ns, 0.0, y_d, 0.0))
        if k % 100 == 99:
            ros.spin(0.02)
    ros.until(lambda: any(e['event'] == 'detected' for e in events), 30.0, 'the detection')
    ros.spin(1.0)
    detected = [e for e in events if e['event'] == 'detected']
    assert len(detected) == 1, events
    assert detected[0]['setpoint'] == 1.0 and detected[0]['since'] > 8.0
    assert detected[0]['peak'] == pytest.approx(0.2, rel=1e-3)
    assert detected[0]['period'] == pytest.approx(2.2, rel=1e-3)


def rclpy_node(ros, name: str):
    """Create a node ``name`` in the test's context, spun by its executor."""
    import rclpy

    node = rclpy.create_node(name, context=ros.node.context)
    ros.executor.add_node(node)
    return node
