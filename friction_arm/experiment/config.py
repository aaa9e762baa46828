"""
Experiment configs: the format, :func:`load_config` and the shipped configs.

Config (YAML; unknown keys are errors):

    duration: 12.0                  # s of (simulated, in lockstep) time, > 0
    clock: lockstep                 # or realtime
    sample_rate: 5000.0             # Hz
    initial_state: [3.1, 0.0]       # x(0) of the arm
    initial_estimate: [3.0, 0.0]    # xhat(0) of the observer
    controller_poles: [-2.519, 1.911]   # or N: [n1, n2]
    observer_poles: [-2.519, 1.198]     # or L: [l1, l2]
    compensation: switch            # or none
    torque_limit: .inf              # N m
    model: {J: 0.026, ...}          # the controller's model (and the arm's, unless plant_model)
    plant_model: {...}              # the true arm, when it differs; or the path of a
                                    # model file (explain-gap's augmented model, say):
                                    # its model: and effects: are the true arm's
    effects: {torque_offset: 0.0, ...}  # physical effects of the true arm (model/effects.py),
                                    # the encoder's encoder_resolution among them
    storage: mcap                   # or sqlite3
    analyzer: false                 # also start the analyzer node; or its parameters:
                                    # {auto_cure: true, recommend.alpha_min: 1.2, ...}
    setpoint: 0.0                   # rad: the controller's set point at the start
    position_limits: [-.inf, .inf]  # rad: the controller's, for set points and trajectories
    trajectory:                     # rows [t, position(, velocity)], t [s] from the start
      - [0.0, 0.0]                  # (as a trajectory file: model/reference.py), a time
      - [2.0, 0.0]                  # given twice a step: here 0 rad held until 2 s,
      - [2.0, 1.0]                  # then 1 rad (a step), a ramp to 0.5 rad from 4 s
      - [4.0, 1.0]                  # to 5 s, held
      - [5.0, 0.5]
    schedule:                       # runtime changes, in time order
      - at: 8.0
        controller_poles: [-9.5, 16.4545]
        observer_poles: [-11.4, 19.7454]
        setpoint: 0.2               # the set point too (a step), like the gains

Every change is checked before anything starts (it must give a stable loop);
a bad config is a :class:`~friction_arm.cli.CommandError` of one line (the
command ends with exit code 2, and no bag). The trajectory is sent to the
controller as JointTrajectory messages, one per part (the first at 0 s, then
one from each step on, :func:`friction_arm.model.reference.trajectory_parts`);
each part must end at rest, as the controller takes only such trajectories.
In lockstep a step, like a schedule's setpoint, must lie on a sample (a
multiple of 1 / sample_rate), the sample it acts at; a schedule's setpoint
at 0 s is the top-level ``setpoint``. ``ExperimentConfig.reference`` is the
reference the controller will track.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
import sys

from ..cli import CommandError
from ..model.controller import ControllerSettings
from ..model.effects import Effects
from ..model.params import ArmParams, ModelError, read_yaml
from ..model.reference import check_setpoint, Point, position_limits, Reference, trajectory_parts

CONTROLLER_KEYS = ('controller_poles', 'observer_poles', 'N', 'L', 'compensation',
                   'torque_limit')
TOP_KEYS = {'description', 'duration', 'clock', 'sample_rate',
            'initial_state', 'initial_estimate', 'model', 'plant_model', 'effects', 'storage',
            'analyzer', 'schedule', 'setpoint', 'position_limits', 'trajectory',
            *CONTROLLER_KEYS}
ON_SAMPLE = 1e-6      # samples: a time this close to a multiple of 1 / sample_rate is on it


@dataclass
class ExperimentConfig:
    """
    A validated experiment: settings at the start and the scheduled changes.

    duration [s] of run time; clock "lockstep" or "realtime"; sample_rate
    [Hz]; initial_state x(0) of the arm and
    initial_estimate xhat(0) of the observer [rad, rad/s]; settings: the
    controller's at the start; plant_model, effects: the true arm; schedule:
    (at [s], {parameter: value}, settings after) in time order (``setpoint``
    among the parameters, which the settings do not hold); setpoint [rad] at
    the start; position_limits (lo, hi) [rad]; trajectory: the parts to send,
    (at [s], points) (:func:`~friction_arm.model.reference.trajectory_parts`;
    empty without ``trajectory:``); reference: the Reference the controller
    will track (set point, schedule and trajectory); source: the config file.
    """

    duration: float
    clock: str = 'lockstep'
    sample_rate: float = 5000.0
    initial_state: tuple = (3.1, 0.0)
    initial_estimate: tuple = (3.0, 0.0)
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    plant_model: ArmParams = field(default_factory=ArmParams)
    effects: Effects = field(default_factory=Effects)
    storage: str = 'mcap'
    analyzer: dict | None = None
    schedule: list = field(default_factory=list)
    setpoint: float = 0.0
    position_limits: tuple = (-math.inf, math.inf)
    trajectory: list = field(default_factory=list)
    reference: Reference = field(default_factory=Reference.hold)
    description: str = ''
    source: str = ''


def _analyzer(value, path) -> dict | None:
    """Return the analyzer's parameters ({} for true), None for false (not started)."""
    if isinstance(value, bool):
        return {} if value else None
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise CommandError(f'config {path}: analyzer must be true, false or a mapping of the '
                           f"analyzer node's parameters, got {value!r}")
    return dict(value)


def _pair(name, value):
    try:
        items = [float(v) for v in value]
    except (TypeError, ValueError):
        raise CommandError(f'{name} must be two numbers, got {value!r}') from None
    if len(items) != 2 or not all(math.isfinite(v) for v in items):
        raise CommandError(f'{name} must be two finite numbers, got {value!r}')
    return tuple(items)


def _number(name, value, positive=True, allow_zero=False):
    if isinstance(value, bool):
        raise CommandError(f'{name} must be a number, got {value!r}')
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise CommandError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value) or (positive and (value < 0 or (value == 0 and not allow_zero))):
        need = 'a non-negative' if allow_zero else 'a positive'
        raise CommandError(f'{name} must be {need} finite number, got {value}')
    return value


def _changes(entry: dict, where: str) -> dict:
    """Return the controller parameter changes of a config block (model: {...} becomes model.X)."""
    changes = {}
    for key, value in entry.items():
        if key == 'model':
            if not isinstance(value, dict):
                raise CommandError(f'{where}: model must be a mapping')
            for name, v in value.items():
                changes[f'model.{name}'] = v
        elif key in CONTROLLER_KEYS:
            if key in ('controller_poles', 'observer_poles', 'N', 'L'):
                changes[key] = list(_pair(f'{where}: {key}', value))
            elif key == 'torque_limit':
                changes[key] = _number(f'{where}: torque_limit', value)
            else:
                changes[key] = value
    return changes


def _true_arm(doc: dict, model: ArmParams, path: Path) -> tuple[ArmParams, Effects]:
    """
    Return the true arm's (parameters, effects) of config ``doc``.

    ``plant_model`` may name a model file (relative to the config's folder),
    whose ``model:`` and ``effects:`` then hold; ``effects:`` beside it is an
    error (one place for the effects).
    """
    plant = doc.get('plant_model')
    if isinstance(plant, str):
        from ..model.spec import load_model

        if 'effects' in doc:
            raise CommandError(f'config {path}: plant_model names a model file; give the '
                               f'effects there, not in the config')
        spec = load_model(path.parent / plant)
        return spec.arm, spec.effects
    arm = ArmParams.from_mapping(plant) if plant is not None else model
    return arm, Effects.from_mapping(doc.get('effects'))


def load_config(path) -> ExperimentConfig:
    """Read and check an experiment config; CommandError (one line) if anything is wrong."""
    path = Path(path)
    try:
        doc = read_yaml(path, 'config')
    except ModelError as err:
        raise CommandError(str(err)) from None
    if not isinstance(doc, dict):
        raise CommandError(f'config {path} must be a YAML mapping')
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise CommandError(f"config {path}: unknown key(s) {', '.join(unknown)} "
                           f"(known: {', '.join(sorted(TOP_KEYS))})")
    if 'duration' not in doc:
        raise CommandError(f'config {path}: duration missing (s of run time)')
    cfg = ExperimentConfig(duration=_number('duration', doc['duration']), source=str(path))
    cfg.description = str(doc.get('description', ''))
    cfg.clock = doc.get('clock', 'lockstep')
    if cfg.clock not in ('lockstep', 'realtime'):
        raise CommandError(f'clock must be lockstep or realtime, got {cfg.clock!r}')
    cfg.sample_rate = _number('sample_rate', doc.get('sample_rate', 5000.0))
    cfg.initial_state = _pair('initial_state', doc.get('initial_state', (3.1, 0.0)))
    cfg.initial_estimate = _pair('initial_estimate', doc.get('initial_estimate', (3.0, 0.0)))
    cfg.storage = doc.get('storage', 'mcap')
    if cfg.storage not in ('mcap', 'sqlite3'):
        raise CommandError(f'storage must be mcap or sqlite3, got {cfg.storage!r}')
    cfg.analyzer = _analyzer(doc.get('analyzer', False), path)
    try:
        model = ArmParams.from_mapping(doc.get('model'))
        cfg.plant_model, cfg.effects = _true_arm(doc, model, path)
        cfg.effects.check(cfg.plant_model)
        if cfg.clock == 'realtime' and (cfg.effects.transport_latency or
                                        cfg.effects.latency_jitter):
            raise CommandError(f'config {path}: effects transport_latency and latency_jitter '
                               "act in lockstep; in realtime the loop's own latency acts")
        start = _changes({k: doc[k] for k in CONTROLLER_KEYS if k in doc}, 'config')
        if not any(k in start for k in ('controller_poles', 'N')) or \
                not any(k in start for k in ('observer_poles', 'L')):
            raise CommandError(f'config {path}: give the gains: controller_poles or N, and '
                               f'observer_poles or L')
        cfg.settings = ControllerSettings(params=model, sample_rate=cfg.sample_rate).updated(start)
    except ModelError as err:
        raise CommandError(f'config {path}: {err}') from None
    schedule = doc.get('schedule') or []
    if not isinstance(schedule, list):
        raise CommandError(f'config {path}: schedule must be a list of changes')
    settings, last = cfg.settings, -math.inf
    allowed = {'at', 'model', 'setpoint', *CONTROLLER_KEYS}
    for i, entry in enumerate(schedule):
        where = f'schedule[{i}]'
        if not isinstance(entry, dict) or 'at' not in entry:
            raise CommandError(f'config {path}: {where} must be a mapping with at: TIME')
        unknown = sorted(set(entry) - allowed)
        if unknown:
            raise CommandError(f"config {path}: {where}: unknown key(s) {', '.join(unknown)}")
        at = _number(f'{where}: at', entry['at'], allow_zero=True)
        if at <= last:
            raise CommandError(f'config {path}: {where}: times must increase ({at} after {last})')
        if at >= cfg.duration:
            raise CommandError(f'config {path}: {where}: at {at} s is not before the end '
                               f'({cfg.duration} s)')
        changes = _changes({k: v for k, v in entry.items() if k != 'at'}, where)
        if 'setpoint' in entry:
            changes['setpoint'] = _number(f'{where}: setpoint', entry['setpoint'], positive=False)
        if not changes:
            raise CommandError(f'config {path}: {where} changes nothing')
        try:
            settings = settings.updated({k: v for k, v in changes.items() if k != 'setpoint'})
        except ModelError as err:
            raise CommandError(f'config {path}: {where}: {err}') from None
        cfg.schedule.append((at, changes, settings))
        last = at
    _plan_reference(cfg, doc, path)
    return cfg


def _plan_reference(cfg: ExperimentConfig, doc: dict, path: Path) -> None:
    """
    Set cfg's setpoint, position_limits, trajectory and reference from ``doc``, all checked.

    The reference starts at the set point, held; the schedule's set points
    and the trajectory's parts replace it at their times, in time order (a
    part after a set point of the same time), as the controller will.
    """
    cfg.setpoint = _number('setpoint', doc.get('setpoint', 0.0), positive=False)
    try:
        cfg.position_limits = position_limits(doc.get('position_limits', (-math.inf, math.inf)))
    except ModelError as err:
        raise CommandError(f'config {path}: {err}') from None
    steps = [(at, f'schedule[{i}]: setpoint', (Point(0.0, changes['setpoint']),))
             for i, (at, changes, _) in enumerate(cfg.schedule) if 'setpoint' in changes]
    if steps and steps[0][0] == 0:
        raise CommandError(f'config {path}: {steps[0][1]} at 0 s: give it as the top-level '
                           f'setpoint')
    try:
        check_setpoint(cfg.setpoint, cfg.position_limits)
    except ModelError as err:
        raise CommandError(f'config {path}: {err}') from None
    if 'trajectory' in doc:
        try:
            cfg.trajectory = trajectory_parts(doc['trajectory'], cfg.position_limits)
        except ModelError as err:
            raise CommandError(f'config {path}: trajectory: {err}') from None
    reference = Reference.hold(cfg.setpoint)
    parts = [(at, f'trajectory from {at:g} s', points) for at, points in cfg.trajectory]
    for at, what, points in sorted(steps + parts, key=lambda e: e[0]):
        if at > 0:
            _check_time(cfg, at, what, path)
        try:
            reference = reference.replaced(points, at, limits=cfg.position_limits)
        except ModelError as err:
            raise CommandError(f'config {path}: {what}: {err}') from None
    cfg.reference = reference


def _check_time(cfg: ExperimentConfig, at: float, what: str, path: Path) -> None:
    """Refuse a step at ``at`` [s] at or after the end, or in lockstep between two samples."""
    if at >= cfg.duration:
        raise CommandError(f'config {path}: {what}: {at:g} s is not before the end '
                           f'({cfg.duration:g} s)')
    samples = at * cfg.sample_rate
    if cfg.clock == 'lockstep' and abs(samples - round(samples)) > ON_SAMPLE:
        raise CommandError(f'config {path}: {what}: {at:g} s lies between two samples at '
                           f'{cfg.sample_rate:g} Hz; in lockstep a step acts at a sample, so '
                           f'put it on one')


def shipped_config(name) -> Path:
    """
    Find a config of the package's config/ folder, installed or in the source tree.

    The installed folder is share/friction_arm/config. Return ``name`` itself when
    that is an existing file.
    """
    path = Path(name)
    if path.is_file():
        return path
    for folder in (Path(sys.prefix) / 'share' / 'friction_arm' / 'config',
                   Path(__file__).resolve().parents[2] / 'config'):
        if (folder / path.name).is_file():
            return folder / path.name
    raise CommandError(f"no config {name}: not a file, nor one of the package's configs")
