"""
One run of the nodes on a config's schedule and trajectory: :func:`run_experiment`.

The nodes (recorder, controller, plant, optionally the analyzer) run as
separate processes on a ROS domain of their own (``domain_id``, or one
picked from the process id) with discovery limited to this machine. In
lockstep mode the plant pauses at every scheduled time and at the start of
every part of the trajectory after the first; the run then changes the
controller's parameters through its parameter service, as a user would at
runtime, and sends the part as a JointTrajectory stamped with its time
(:class:`friction_arm.experiment.sender.TrajectorySender`), waits for the
controller to accept it, and lets the plant go on, so each change and each
step takes effect at exactly the sample at its time (a change and a part at
the same time: the change first). The part at 0 s goes out before the plant
starts. In realtime the times are wall-clock seconds from the plant's first
sample (when it reached the run) and the parts go out stamped 0 ("start
now"). When the plant has run ``duration`` it exits; the controller and then
the recorder are stopped with SIGINT, and the recorder closes the bag.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
import shutil
import tempfile
import threading
import time

import yaml

from .config import ExperimentConfig
from .processes import loop_cores, NodeProcesses, pick_domain_id, ros_environment, START_TIMEOUT
from .sender import TrajectorySender
from ..bags.contract import JOINT_STATES
from ..cli import CommandError
from ..sim.warmup import warm_up_arm, warm_up_loop


def _params_files(cfg: ExperimentConfig, bag: Path, folder: Path,
                  stats_file: Path) -> dict[str, Path]:
    """
    Write the nodes' parameter files for ``cfg`` (``<node>.yaml`` in ``folder``).

    Return their paths by node name.
    """
    lockstep = cfg.clock == 'lockstep'
    s = cfg.settings
    common = {'use_sim_time': lockstep}
    plant = {**{f'model.{k}': float(v) for k, v in cfg.plant_model.as_dict().items()},
             **{f'effects.{k}': v for k, v in cfg.effects.as_dict().items()},
             'initial_state': [float(v) for v in cfg.initial_state],
             'sample_rate': float(cfg.sample_rate),
             'clock_mode': cfg.clock, 'duration': float(cfg.duration),
             'wait_subscribers': 2, 'use_sim_time': False}
    pauses = sorted({float(at) for at, _ in _timeline(cfg)})
    if lockstep and pauses:
        plant['pause_at'] = pauses
    plant['stats_file'] = str(stats_file)
    controller = {**common, **{f'model.{k}': float(v) for k, v in s.params.as_dict().items()},
                  'sample_rate': float(cfg.sample_rate), 'N': [float(v) for v in s.gains.N],
                  'L': [float(v) for v in s.gains.L], 'compensation': s.compensation,
                  'torque_limit': float(s.torque_limit),
                  'initial_estimate': [float(v) for v in cfg.initial_estimate],
                  'setpoint': float(cfg.setpoint),
                  'position_limits': [float(v) for v in cfg.position_limits]}
    recorder = {'bag': str(bag), 'storage': cfg.storage}
    # on the wall clock (it needs no /clock); in lockstep it holds the plant while it decides
    analyzer = {'hold_plant': lockstep, **(cfg.analyzer or {})}
    if cfg.analyzer is not None and analyzer.get('watch', True):
        plant['wait_subscribers'] += 1                   # the analyzer's watch takes samples
    files = {}
    for name, params in (('plant', plant), ('controller', controller), ('recorder', recorder),
                         ('analyzer', analyzer)):
        f = folder / f'{name}.yaml'
        f.write_text(yaml.safe_dump({name: {'ros__parameters': params}}, sort_keys=False))
        files[name] = f
    return files


def _timeline(cfg: ExperimentConfig) -> list:
    """
    Return what the run does at its times: (at [s], (kind, what)), in time order.

    kind "change": the schedule's {parameter: value}; "part": a trajectory
    part's points (those after the first, which goes out before the start).
    At the same time a change comes before a part.
    """
    events = [(at, ('change', changes)) for at, changes, _ in cfg.schedule]
    events += [(at, ('part', points)) for at, points in cfg.trajectory if at > 0]
    return sorted(events, key=lambda e: (e[0], e[1][0] == 'part'))


def _pause_sample(at: float, rate: float) -> int:
    """Return the sample the lockstep plant pauses at for a pause at ``at`` [s] (plant.py)."""
    return math.ceil(at * rate - 0.25)


def _plant_stats(stats: Path) -> dict:
    """Return the plant's stats ({} if it wrote none)."""
    try:
        return json.loads(stats.read_text())
    except (OSError, ValueError):
        return {}


def run_experiment(cfg: ExperimentConfig, bag, *, domain_id: int | None = None,
                   log_dir=None, timeout: float | None = None, quiet: bool = False,
                   stats_file: str | None = None, accept_late: bool = False) -> dict:
    """
    Run ``cfg`` and leave one bag at ``bag``; return a summary dict.

    The summary: bag, domain_id, duration [s], clock, wall_time [s], messages
    (per topic), the changes applied ({"at" [s], "changes"}), the trajectory
    parts sent ({"at" [s], "points", "verdict": the controller's}) and the loop's
    samples_per_second (from the plant's stats: samples over the wall time
    of its run, pauses for scheduled changes included; None if it wrote none); in realtime
    also realtime_kept and the plant's verdict on it (:mod:`friction_arm.bags.timing`).
    CommandError on failure (the nodes are stopped; a partial bag stays for inspection),
    and when a realtime run did not keep realtime, unless ``accept_late``: the bag is
    then complete, and its figures say what happened.
    ``timeout``: wall seconds for the whole run (default: generous);
    ``log_dir``: keep the nodes' logs there; ``stats_file``: the plant's.
    """
    from rcl_interfaces.msg import ParameterEvent
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import qos_profile_parameter_events
    from sensor_msgs.msg import JointState

    bag = Path(bag)
    if bag.exists():
        raise CommandError(f'{bag} exists already; give a new folder for the bag')
    if not bag.absolute().parent.is_dir():
        raise CommandError(f'cannot create {bag}: folder {bag.absolute().parent} does not exist')
    domain_id = pick_domain_id() if domain_id is None else int(domain_id)
    if not 0 <= domain_id <= 232:
        raise CommandError(f'domain id must be in 0..232, got {domain_id}')
    warm_up_arm()                      # the nodes then load their kernels from the cache
    if cfg.analyzer is not None:
        warm_up_loop()
    tmp = Path(tempfile.mkdtemp(prefix='friction-arm-experiment-'))
    logs = Path(log_dir) if log_dir else tmp
    logs.mkdir(parents=True, exist_ok=True)
    stats = Path(stats_file) if stats_file else tmp / 'plant-stats.json'
    files = _params_files(cfg, bag.absolute(), tmp, stats.absolute())
    if timeout is None:
        timeout = START_TIMEOUT + 30.0 * cfg.duration + 60.0
    run = NodeProcesses(logs, ros_environment(domain_id), loop_cores())

    def say(text):
        if not quiet:
            print(text, flush=True)

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('experiment', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    paused = threading.Event()

    def on_event(event: ParameterEvent):
        if event.node.rstrip('/').endswith('plant'):
            for p in event.changed_parameters:
                if p.name == 'paused' and p.value.bool_value:
                    paused.set()

    node.create_subscription(ParameterEvent, '/parameter_events', on_event,
                             qos_profile_parameter_events)
    t_start = time.monotonic()
    deadline = t_start + timeout
    applied, sent = [], []

    def spin(seconds):
        end = time.monotonic() + seconds
        while True:
            executor.spin_once(timeout_sec=max(0.0, min(0.05, end - time.monotonic())))
            if time.monotonic() >= end:
                return

    def wait_future(future, what):
        end = time.monotonic() + 30.0
        while not future.done():
            if time.monotonic() > end:
                raise CommandError(f'no answer to {what} within 30 s')
            executor.spin_once(timeout_sec=0.05)
        return future.result()

    try:
        say(f"experiment {cfg.source or ''}: {cfg.duration:g} s {cfg.clock} at "
            f'{cfg.sample_rate:g} Hz on ROS domain {domain_id}, bag {bag}')
        run.start('recorder', '--params-file', str(files['recorder']))
        run.start('controller', '--params-file', str(files['controller']))
        if cfg.analyzer is not None:
            run.start('analyzer', '--params-file', str(files['analyzer']))
        controller = AsyncParameterClient(node, 'controller')
        plant = AsyncParameterClient(node, 'plant')
        while not controller.services_are_ready():
            run.check_alive()
            if time.monotonic() - t_start > START_TIMEOUT:
                raise CommandError('the controller did not come up')
            spin(0.1)
        sender = TrajectorySender(node, executor) if cfg.trajectory else None
        if sender is not None:
            sender.connect(START_TIMEOUT)

        def send_part(at, points):
            """Send a trajectory part and wait for the controller to accept it."""
            stamp = round(at * cfg.sample_rate) / cfg.sample_rate if cfg.clock == 'lockstep' \
                else 0.0
            try:
                verdict = sender.send(points, stamp, 30.0)
            except CommandError as err:
                raise CommandError(f'trajectory from {at:g} s: {err}') from None
            sent.append({'at': at, 'points': len(points), 'verdict': verdict})
            say(f'  t = {at:g} s: {verdict}')

        for at, points in cfg.trajectory:
            if at == 0:
                send_part(at, points)                   # before the first sample
        pending = _timeline(cfg)
        first_sample = []           # realtime: when the plant's first sample came (monotonic)
        watch = None
        if pending and cfg.clock == 'realtime':
            watch = node.create_subscription(
                JointState, JOINT_STATES,
                lambda _: first_sample or first_sample.append(time.monotonic()), 10, raw=True)
        run.start('plant', '--params-file', str(files['plant']))

        def apply_next():
            """Send the next part, or set the next change through the parameter service."""
            at, (kind, what) = pending.pop(0)
            if kind == 'part':
                send_part(at, what)
                return
            changes = what
            result = wait_future(controller.set_parameters_atomically(
                [Parameter(k, value=v) for k, v in changes.items()]),
                "the controller's parameter change").result
            if not result.successful:
                raise CommandError(f'the controller rejected the change at {at:g} s: '
                                   f'{result.reason}')
            applied.append({'at': at, 'changes': changes})
            say(f"  t = {at:g} s: set {', '.join(f'{k}={v}' for k, v in changes.items())}")

        next_poll = time.monotonic() + 2.0
        while True:
            run.check_alive(allow_exit=('plant',))
            if run.procs['plant'].poll() is not None:
                break
            if time.monotonic() > deadline:
                raise CommandError(f'the run took longer than {timeout:g} s; stopped')
            if pending and cfg.clock == 'lockstep':
                if not paused.is_set() and time.monotonic() >= next_poll:
                    next_poll = time.monotonic() + 0.5      # in case an event was missed
                    if plant.services_are_ready():
                        got = wait_future(plant.get_parameters(['paused']), 'the plant')
                        if got.values and got.values[0].bool_value:
                            paused.set()
                if paused.is_set():
                    paused.clear()
                    first = _pause_sample(pending[0][0], cfg.sample_rate)
                    while pending and _pause_sample(pending[0][0], cfg.sample_rate) == first:
                        apply_next()
                    wait_future(plant.set_parameters([Parameter('paused', value=False)]),
                                "the plant's resume")
            elif pending and first_sample:   # realtime: by wall clock from the first sample
                if watch is not None:
                    node.destroy_subscription(watch)
                    watch = None
                if time.monotonic() - first_sample[0] >= pending[0][0]:
                    apply_next()
            spin(0.02)
        code = run.procs['plant'].returncode
        if code != 0:
            raise CommandError(f"node plant exited with code {code}: {run.log_tail('plant')}")
        for name in ('analyzer', 'controller', 'recorder'):
            code = run.stop(name)
            if code not in (None, 0):
                raise CommandError(f'node {name} ended with code {code}: {run.log_tail(name)}')
        plant_stats = _plant_stats(stats)
    except BaseException:
        run.stop_all()
        raise
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        if log_dir is None:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            for f in files.values():
                f.unlink(missing_ok=True)
    if not (bag / 'metadata.yaml').exists():
        raise CommandError(f'the recorder did not finish the bag {bag}')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    wall = time.monotonic() - t_start
    rate = plant_stats.get('samples_per_second')
    summary = {'bag': str(bag), 'domain_id': domain_id, 'duration': cfg.duration,
               'clock': cfg.clock, 'wall_time': wall, 'messages': counts, 'changes': applied,
               'trajectory': sent,
               'samples_per_second': rate}
    say(f"wrote {bag}: {', '.join(f'{t} {n}' for t, n in counts.items())} "
        f"in {wall:.1f} s{'' if rate is None else f' (the loop ran at {rate:.0f} samples/s)'}")
    if cfg.clock == 'realtime':
        summary['realtime_kept'] = plant_stats.get('realtime_kept')
        summary['verdict'] = plant_stats.get('verdict')
        say(f"plant: {summary['verdict']}")
        if not summary['realtime_kept'] and not accept_late:
            raise CommandError(f"{summary['verdict']}: the bag {bag} is complete, but its loop "
                               f'is not the one configured (--accept-late to accept it)')
    return summary
