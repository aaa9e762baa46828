"""
Realtime that says when it is not (issue 23): plant, controller and recorder as processes.

- A controller killed in a realtime run: within the plant's command timeout
  the arm is under zero torque, the plant says so (its log, ERROR on
  /diagnostics), and the recorded figures say realtime was not kept.
- A realtime bag with an effect hidden in the arm (gravity) is explained as
  in lockstep: the commands replayed as they acted, from when they arrived.
- A controller slowed on purpose (``reply_delay``) is named a transport
  delay, its latency the same from the bag, the plant and the positions.
- A realtime run on a machine loaded by CPU hogs started here (the last test,
  so that nothing runs after them): the plant reports it late and the
  experiment exits non-zero, the bag left whole.
"""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path
import re
import subprocess
import sys

from conftest import next_domain, rclpy_available, REPO
import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.alone,
              pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')]

RATE = 5000.0
CLI = str(Path(sys.executable).with_name('friction-arm'))
POLES = {'controller_poles': [-5.0, 8.660254], 'observer_poles': [-6.0, 10.392305]}
GAINS = [f'{name}:={value}'.replace(' ', '') for name, value in POLES.items()]


def _hog(seconds: float) -> None:
    """Keep a core busy for ``seconds``."""
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def test_a_killed_controller_leaves_the_arm_under_zero_torque(nodes, tmp_path):
    """SIGKILL to the controller at about 1 s: zero torque within command_timeout, and ERROR."""
    from friction_arm.bags import read_bag
    from friction_arm.bags.timing import COMMAND_TIMEOUT, ERROR

    bag, stats = tmp_path / 'killed', tmp_path / 'stats.json'
    nodes.start('recorder', f'bag:={bag}')
    controller = nodes.start('controller')
    plant = nodes.start('plant', 'clock_mode:=realtime', 'duration:=2.0', 'wait_subscribers:=2',
                        f'stats_file:={stats}')
    import time

    deadline = time.monotonic() + 120
    while 'realtime at' not in nodes.log('plant'):
        assert time.monotonic() < deadline and plant.poll() is None, nodes.log('plant')
        time.sleep(0.05)
    time.sleep(0.6)
    controller.kill()
    plant.wait(60)
    assert plant.returncode == 0, nodes.log('plant')
    assert nodes.stop('recorder') == 0
    data = read_bag(bag)
    # the plant's word for when it timed out: the reference, since commands still in flight
    # when the controller died reached the plant but not the recorder
    cut = data.t[0] + float(re.search(r'no command for 20 ms at t = (\S+) s',
                                      nodes.log('plant'))[1])
    last = data.arrival.max()                     # the last command the recorder saw
    assert 0.4 < last - data.t[0] < 1.6
    assert last + COMMAND_TIMEOUT - 2 / RATE <= cut <= last + COMMAND_TIMEOUT + 0.02
    after = data.t > cut + 1 / RATE                # samples whose period began after the cut
    assert after.sum() > 0.3 * RATE
    assert np.all(data.effort[after] == 0.0)           # zero torque from the timeout on
    before = (data.t > cut - 0.2) & (data.t < cut - COMMAND_TIMEOUT)
    assert np.all(np.abs(data.effort[before]) > 0.0)   # and a torque before it
    assert '[ERROR]' in nodes.log('plant')
    assert data.timing is not None and data.timing.command_timeouts == 1
    assert not data.timing.kept and data.timing.level == ERROR
    assert data.timing.timed_out == pytest.approx(data.t[-1] - cut, abs=2e-3)
    report = json.loads(stats.read_text())
    assert report['realtime_kept'] is False and report['command_timeouts'] == 1


def _realtime_run(nodes, tmp_path, controller=(), plant=()):
    """
    Run recorder, controller and plant (2 s realtime from x = [3.1, 0]); (runs, stats).

    Realtime counts as kept with up to 5 % of the samples late (``late_fraction``; the
    default 1 % this 2-core machine, three nodes on it, rarely keeps); a run that does not
    keep even that is skipped with the plant's verdict.
    """
    from friction_arm.gap.runs import runs_from_bag

    bag, stats = tmp_path / 'bag', tmp_path / 'stats.json'
    nodes.start('recorder', f'bag:={bag}')
    nodes.start('controller', *GAINS, *controller)
    node = nodes.start('plant', 'clock_mode:=realtime', 'duration:=2.0', 'wait_subscribers:=2',
                       'initial_state:=[3.1,0.0]', 'late_fraction:=0.05', f'stats_file:={stats}',
                       *plant)
    assert node.wait(120) == 0, nodes.log('plant')
    assert nodes.stop('recorder') == 0
    report = json.loads(stats.read_text())
    runs = runs_from_bag(bag)
    assert runs[0].clock == 'realtime' and runs[0].timing.kept == report['realtime_kept']
    if not report['realtime_kept']:        # what the callers check holds for a kept loop
        pytest.skip(f"the machine did not keep realtime: {report['verdict']}")
    return runs, report


def test_a_realtime_bag_with_gravity_hidden_is_explained(nodes, tmp_path):
    """
    Gravity hidden in the arm of a realtime run: named, within 20 %, the gap 5x smaller.

    The commands are replayed as they acted, from their arrival. On a run the machine
    did not keep in realtime (the bag says so, as the plant did) the test is skipped with
    the plant's verdict: in CI, with 19 % of the samples late and replies 5 ms late, the
    gap stayed above the encoder's limit.
    """
    from friction_arm.gap.selection import explain

    gravity = -0.15
    runs, _ = _realtime_run(nodes, tmp_path, plant=(f'effects.gravity:={gravity}',
                                                    'effects.encoder_noise:=1e-5'))
    result = explain(runs, names=['gravity', 'torque_offset', 'coulomb_negative',
                                  'transport_latency'])
    assert result.verdict == 'effect-found', result.reason
    assert result.missing_effect == 'gravity'
    assert result.effect_parameters['gravity'] == pytest.approx(gravity, rel=0.2)
    assert result.gap_before[result.main] >= 5.0 * result.gap_after[result.main]


def test_a_slow_controller_is_named_a_transport_delay(nodes, tmp_path):
    """
    A controller that holds each reply 1 ms (reply_delay) is a transport delay, named.

    Three clocks agree: the recorder's arrivals (the bag) and the plant's receipt (its
    reply latency, stats file) on the median within 25 %; the positions and the
    arrivals: the replay with each command acting from its logged arrival is more
    than CLEARLY times closer to the encoder than with it at its sample's time, and
    the constant latency fitted to the positions is at least 3/4 of the median. (Not
    the mean: the fit weighs where the arm moves, the first tenth of a second, and a
    CI run whose loop stalled there fitted 7 ms beside a median of 1.9 ms.)
    """
    from friction_arm.gap.selection import CLEARLY, transport_delay

    delay = 1e-3
    runs, report = _realtime_run(nodes, tmp_path, controller=(f'reply_delay:={delay}',))
    found = transport_delay(runs)
    measured = found['measured_ms']
    assert measured['p50'] >= delay * 1e3
    assert measured['p50'] == pytest.approx(report['latency_us']['p50'] * 1e-3, rel=0.25)
    assert measured['max'] < 250.0          # the controller's zero at its shutdown is not in
    assert found['error_at_samples'] > CLEARLY * found['error_as_arrived'], found
    assert found['named']
    assert found['fitted_ms'] >= 0.75 * measured['p50']


def _config(tmp_path, name, effects, duration):
    doc = {'duration': duration, 'clock': 'realtime', 'initial_state': [3.1, 0.0],
           'initial_estimate': [3.0, 0.0], 'effects': effects, **POLES}
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_loaded_machine_is_reported_not_realtime(tmp_path):
    """Two CPU hogs on two cores: the plant falls behind, the experiment exits non-zero."""
    config = _config(tmp_path, 'loaded', {}, 1.0)
    hogs = [multiprocessing.Process(target=_hog, args=(60.0,)) for _ in range(2)]
    command = [CLI, 'experiment', str(config), '--domain-id', str(next_domain())]
    try:
        for hog in hogs:
            hog.start()
        loaded = subprocess.run(command + ['--bag', str(tmp_path / 'loaded')], cwd=REPO,
                                capture_output=True, text=True, timeout=300)
    finally:
        for hog in hogs:
            hog.terminate()
            hog.join()
    assert loaded.returncode != 0, loaded.stdout
    error = loaded.stderr.strip().splitlines()[-1]
    assert 'realtime NOT kept' in error and 'later than 1 ms' in error
    assert (tmp_path / 'loaded' / 'metadata.yaml').exists()          # the bag stays whole
    assert 'plant: realtime NOT kept' in loaded.stdout
    analysis = subprocess.run([CLI, 'analyze-bag', str(tmp_path / 'loaded'), '--no-shooting'],
                              cwd=REPO,
                              capture_output=True, text=True, timeout=120)
    assert analysis.returncode == 0, analysis.stderr
    assert 'clock: realtime' in analysis.stdout
    assert 'WARNING: realtime NOT kept' in analysis.stdout
