"""``friction-arm experiment CONFIG.yaml --bag DIR``: one run of the nodes, one bag.

The nodes (recorder, controller, plant, optionally the analyzer) run as
separate processes on a ROS domain of their own (``--domain-id``, or one
picked from the process id) with discovery limited to this machine. In
lockstep mode the plant pauses at every scheduled time; the command then
changes the controller's parameters through its parameter service, as a
user would at runtime, and lets the plant go on, so each change takes effect
at exactly the sample at its time. When the plant has run ``duration`` it
exits; the controller and then the recorder are stopped with SIGINT, and
the recorder closes the bag.

Config (YAML; unknown keys are errors):

    duration: 12.0                  # s of (simulated, in lockstep) time, > 0
    clock: lockstep                 # or realtime
    sample_rate: 5000.0             # Hz
    encoder_resolution: 3.84e-5     # rad, 0: off
    initial_state: [3.1, 0.0]       # x(0) of the arm
    initial_estimate: [3.0, 0.0]    # xhat(0) of the observer
    controller_poles: [-2.519, 1.911]   # or N: [n1, n2]
    observer_poles: [-2.519, 1.198]     # or L: [l1, l2]
    compensation: switch            # or none
    torque_limit: .inf              # N m
    model: {J: 0.026, ...}          # the controller's model (and the arm's, unless plant_model)
    plant_model: {...}              # the true arm, when it differs
    effects: {torque_offset: 0.0, ...}  # physical effects of the true arm (model/effects.py)
    storage: mcap                   # or sqlite3
    analyzer: false                 # also start the analyzer node
    schedule:                       # runtime changes, in time order
      - at: 8.0
        controller_poles: [-9.5, 16.4545]
        observer_poles: [-11.4, 19.7454]

Every change is checked before anything starts (it must give a stable loop);
a bad config ends the command with one line and exit code 2, and no bag.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..cli import CommandError
from ..model.controller import ControllerSettings
from ..model.effects import Effects
from ..model.params import ArmParams, ModelError
from ..sim.warmup import warm_up

CONTROLLER_KEYS = ("controller_poles", "observer_poles", "N", "L", "compensation",
                   "torque_limit")
TOP_KEYS = {"description", "duration", "clock", "sample_rate", "encoder_resolution",
            "initial_state", "initial_estimate", "model", "plant_model", "effects", "storage",
            "analyzer", "schedule", *CONTROLLER_KEYS}
NODES = ("recorder", "controller", "analyzer", "plant")
START_TIMEOUT = 120.0       # s for the nodes to come up (numba may compile on a first run)
STOP_TIMEOUT = 60.0         # s for a node to finish after SIGINT


@dataclass
class ExperimentConfig:
    """A validated experiment: settings at the start and the scheduled changes."""

    duration: float
    clock: str = "lockstep"
    sample_rate: float = 5000.0
    encoder_resolution: float = 3.84e-5
    initial_state: tuple = (3.1, 0.0)
    initial_estimate: tuple = (3.0, 0.0)
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    plant_model: ArmParams = field(default_factory=ArmParams)
    effects: Effects = field(default_factory=Effects)
    storage: str = "mcap"
    analyzer: bool = False
    schedule: list = field(default_factory=list)    # [(at, {param: value}, settings after)]
    description: str = ""
    source: str = ""


def _pair(name, value):
    try:
        items = [float(v) for v in value]
    except (TypeError, ValueError):
        raise CommandError(f"{name} must be two numbers, got {value!r}") from None
    if len(items) != 2 or not all(math.isfinite(v) for v in items):
        raise CommandError(f"{name} must be two finite numbers, got {value!r}")
    return tuple(items)


def _number(name, value, positive=True, allow_zero=False):
    if isinstance(value, bool):
        raise CommandError(f"{name} must be a number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise CommandError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or (positive and (value < 0 or (value == 0 and not allow_zero))):
        need = "a non-negative" if allow_zero else "a positive"
        raise CommandError(f"{name} must be {need} finite number, got {value}")
    return value


def _changes(entry: dict, where: str) -> dict:
    """Controller parameter changes of a config block (model: {...} becomes model.X)."""
    changes = {}
    for key, value in entry.items():
        if key == "model":
            if not isinstance(value, dict):
                raise CommandError(f"{where}: model must be a mapping")
            for name, v in value.items():
                changes[f"model.{name}"] = v
        elif key in CONTROLLER_KEYS:
            if key in ("controller_poles", "observer_poles", "N", "L"):
                changes[key] = list(_pair(f"{where}: {key}", value))
            elif key == "torque_limit":
                changes[key] = _number(f"{where}: torque_limit", value)
            else:
                changes[key] = value
    return changes


def load_config(path) -> ExperimentConfig:
    """Read and check an experiment config; CommandError (one line) if anything is wrong."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as err:
        raise CommandError(f"cannot read config {path}: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise CommandError(f"config {path} is not YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise CommandError(f"config {path} must be a YAML mapping")
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise CommandError(f"config {path}: unknown key(s) {', '.join(unknown)} "
                           f"(known: {', '.join(sorted(TOP_KEYS))})")
    if "duration" not in doc:
        raise CommandError(f"config {path}: duration missing (s of run time)")
    cfg = ExperimentConfig(duration=_number("duration", doc["duration"]), source=str(path))
    cfg.description = str(doc.get("description", ""))
    cfg.clock = doc.get("clock", "lockstep")
    if cfg.clock not in ("lockstep", "realtime"):
        raise CommandError(f"clock must be lockstep or realtime, got {cfg.clock!r}")
    cfg.sample_rate = _number("sample_rate", doc.get("sample_rate", 5000.0))
    cfg.encoder_resolution = _number("encoder_resolution", doc.get("encoder_resolution", 3.84e-5),
                                     allow_zero=True)
    cfg.initial_state = _pair("initial_state", doc.get("initial_state", (3.1, 0.0)))
    cfg.initial_estimate = _pair("initial_estimate", doc.get("initial_estimate", (3.0, 0.0)))
    cfg.storage = doc.get("storage", "mcap")
    if cfg.storage not in ("mcap", "sqlite3"):
        raise CommandError(f"storage must be mcap or sqlite3, got {cfg.storage!r}")
    cfg.analyzer = bool(doc.get("analyzer", False))
    try:
        model = ArmParams.from_mapping(doc.get("model"))
        cfg.plant_model = (ArmParams.from_mapping(doc["plant_model"]) if "plant_model" in doc
                           else model)
        cfg.effects = Effects.from_mapping(doc.get("effects"))
        cfg.effects.check(cfg.plant_model)
        start = _changes({k: doc[k] for k in CONTROLLER_KEYS if k in doc}, "config")
        if not any(k in start for k in ("controller_poles", "N")) or \
                not any(k in start for k in ("observer_poles", "L")):
            raise CommandError(f"config {path}: give the gains: controller_poles or N, and "
                               f"observer_poles or L")
        cfg.settings = ControllerSettings(params=model, sample_rate=cfg.sample_rate).updated(start)
    except ModelError as err:
        raise CommandError(f"config {path}: {err}") from None
    schedule = doc.get("schedule") or []
    if not isinstance(schedule, list):
        raise CommandError(f"config {path}: schedule must be a list of changes")
    settings, last = cfg.settings, -math.inf
    allowed = {"at", "model", *CONTROLLER_KEYS}
    for i, entry in enumerate(schedule):
        where = f"schedule[{i}]"
        if not isinstance(entry, dict) or "at" not in entry:
            raise CommandError(f"config {path}: {where} must be a mapping with at: TIME")
        unknown = sorted(set(entry) - allowed)
        if unknown:
            raise CommandError(f"config {path}: {where}: unknown key(s) {', '.join(unknown)}")
        at = _number(f"{where}: at", entry["at"], allow_zero=True)
        if at <= last:
            raise CommandError(f"config {path}: {where}: times must increase ({at} after {last})")
        if at >= cfg.duration:
            raise CommandError(f"config {path}: {where}: at {at} s is not before the end "
                               f"({cfg.duration} s)")
        changes = _changes({k: v for k, v in entry.items() if k != "at"}, where)
        if not changes:
            raise CommandError(f"config {path}: {where} changes nothing")
        try:
            settings = settings.updated(changes)
        except ModelError as err:
            raise CommandError(f"config {path}: {where}: {err}") from None
        cfg.schedule.append((at, changes, settings))
        last = at
    return cfg


# --------------------------------------------------------------------------- running

def _params_files(cfg: ExperimentConfig, bag: Path, folder: Path, stats_file: str | None):
    lockstep = cfg.clock == "lockstep"
    s = cfg.settings
    common = {"use_sim_time": lockstep}
    plant = {**{f"model.{k}": float(v) for k, v in cfg.plant_model.as_dict().items()},
             **{f"effects.{k}": v for k, v in cfg.effects.as_dict().items()},
             "initial_state": [float(v) for v in cfg.initial_state],
             "sample_rate": float(cfg.sample_rate),
             "encoder_resolution": float(cfg.encoder_resolution),
             "clock_mode": cfg.clock, "duration": float(cfg.duration),
             "wait_subscribers": 2, "use_sim_time": False}
    if lockstep and cfg.schedule:
        plant["pause_at"] = [float(at) for at, _, _ in cfg.schedule]
    if stats_file:
        plant["stats_file"] = stats_file
    controller = {**common, **{f"model.{k}": float(v) for k, v in s.params.as_dict().items()},
                  "sample_rate": float(cfg.sample_rate), "N": [float(v) for v in s.gains.N],
                  "L": [float(v) for v in s.gains.L], "compensation": s.compensation,
                  "torque_limit": float(s.torque_limit),
                  "initial_estimate": [float(v) for v in cfg.initial_estimate]}
    recorder = {"bag": str(bag), "storage": cfg.storage}
    analyzer = {**common}
    files = {}
    for name, params in (("plant", plant), ("controller", controller), ("recorder", recorder),
                         ("analyzer", analyzer)):
        f = folder / f"{name}.yaml"
        f.write_text(yaml.safe_dump({name: {"ros__parameters": params}}, sort_keys=False))
        files[name] = f
    return files


def ros_environment(domain_id: int) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def pick_domain_id() -> int:
    """A domain for this run (valid ids for Fast DDS's default ports: 0-232)."""
    return 1 + (os.getpid() * 7919) % 200


class NodeProcesses:
    """Node processes (``python -m friction_arm.nodes.<name> --ros-args ...``).

    Each logs to ``logs/<name>.log``; ``env`` is their environment (None:
    this process's). :meth:`stop` sends SIGINT, so that the node finishes
    cleanly, and SIGKILL only after ``timeout`` s.
    """

    def __init__(self, logs: Path, env: dict | None = None):
        self.logs, self.env = Path(logs), env
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *ros_args: str) -> subprocess.Popen:
        cmd = [sys.executable, "-m", f"friction_arm.nodes.{name}", "--ros-args", *ros_args]
        with open(self.logs / f"{name}.log", "w") as log:
            self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL, env=self.env)
        return self.procs[name]

    def log(self, name: str) -> str:
        try:
            return (self.logs / f"{name}.log").read_text()
        except OSError:
            return ""

    def log_tail(self, name: str, lines: int = 5) -> str:
        return " | ".join(line.strip() for line in self.log(name).strip().splitlines()[-lines:])

    def check_alive(self, allow_exit=()) -> None:
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None and (name not in allow_exit or code != 0):
                raise CommandError(f"node {name} exited with code {code}: {self.log_tail(name)}")

    def stop(self, name: str, timeout: float = STOP_TIMEOUT) -> int | None:
        proc = self.procs.get(name)
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self, timeout: float = 10.0) -> None:
        for name in reversed(list(self.procs)):
            self.stop(name, timeout)


def run_experiment(cfg: ExperimentConfig, bag, *, domain_id: int | None = None,
                   log_dir=None, timeout: float | None = None, quiet: bool = False,
                   stats_file: str | None = None) -> dict:
    """Run ``cfg`` and leave one bag at ``bag``; returns a summary dict.

    CommandError on failure (the nodes are stopped; a partial bag stays for
    inspection). ``timeout``: wall seconds for the whole run (default: generous).
    """
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import qos_profile_parameter_events
    from rcl_interfaces.msg import ParameterEvent

    bag = Path(bag)
    if bag.exists():
        raise CommandError(f"{bag} exists already; give a new folder for the bag")
    if not bag.absolute().parent.is_dir():
        raise CommandError(f"cannot create {bag}: folder {bag.absolute().parent} does not exist")
    domain_id = pick_domain_id() if domain_id is None else int(domain_id)
    if not 0 <= domain_id <= 232:
        raise CommandError(f"domain id must be in 0..232, got {domain_id}")
    warm_up()
    tmp = Path(tempfile.mkdtemp(prefix="friction-arm-experiment-"))
    logs = Path(log_dir) if log_dir else tmp
    logs.mkdir(parents=True, exist_ok=True)
    files = _params_files(cfg, bag.absolute(), tmp, stats_file)
    if timeout is None:
        timeout = START_TIMEOUT + 30.0 * cfg.duration + 60.0
    run = NodeProcesses(logs, ros_environment(domain_id))

    def say(text):
        if not quiet:
            print(text, flush=True)

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("experiment", context=context)
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    paused = threading.Event()

    def on_event(event: ParameterEvent):
        if event.node.rstrip("/").endswith("plant"):
            for p in event.changed_parameters:
                if p.name == "paused" and p.value.bool_value:
                    paused.set()

    node.create_subscription(ParameterEvent, "/parameter_events", on_event,
                             qos_profile_parameter_events)
    t_start = time.monotonic()
    deadline = t_start + timeout
    applied = []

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
                raise CommandError(f"no answer to {what} within 30 s")
            executor.spin_once(timeout_sec=0.05)
        return future.result()

    try:
        say(f"experiment {cfg.source or ''}: {cfg.duration:g} s {cfg.clock} at "
            f"{cfg.sample_rate:g} Hz on ROS domain {domain_id}, bag {bag}")
        run.start("recorder", "--params-file", str(files["recorder"]))
        run.start("controller", "--params-file", str(files["controller"]))
        if cfg.analyzer:
            run.start("analyzer", "--params-file", str(files["analyzer"]))
        controller = AsyncParameterClient(node, "controller")
        plant = AsyncParameterClient(node, "plant")
        while not controller.services_are_ready():
            run.check_alive()
            if time.monotonic() - t_start > START_TIMEOUT:
                raise CommandError("the controller did not come up")
            spin(0.1)
        run.start("plant", "--params-file", str(files["plant"]))
        pending = list(cfg.schedule)

        def apply_next_change():
            """Set the next scheduled change through the controller's parameter service."""
            at, changes, _ = pending.pop(0)
            result = wait_future(controller.set_parameters_atomically(
                [Parameter(k, value=v) for k, v in changes.items()]),
                "the controller's parameter change").result
            if not result.successful:
                raise CommandError(f"the controller rejected the change at {at:g} s: "
                                   f"{result.reason}")
            applied.append({"at": at, "changes": changes})
            say(f"  t = {at:g} s: set {', '.join(f'{k}={v}' for k, v in changes.items())}")

        t_wall0 = None
        next_poll = time.monotonic() + 2.0
        while True:
            run.check_alive(allow_exit=("plant",))
            if run.procs["plant"].poll() is not None:
                break
            if time.monotonic() > deadline:
                raise CommandError(f"the run took longer than {timeout:g} s; stopped")
            if pending and cfg.clock == "lockstep":
                if not paused.is_set() and time.monotonic() >= next_poll:
                    next_poll = time.monotonic() + 0.5      # in case an event was missed
                    if plant.services_are_ready():
                        got = wait_future(plant.get_parameters(["paused"]), "the plant")
                        if got.values and got.values[0].bool_value:
                            paused.set()
                if paused.is_set():
                    paused.clear()
                    apply_next_change()
                    wait_future(plant.set_parameters([Parameter("paused", value=False)]),
                                "the plant's resume")
            elif pending:                              # realtime: by wall clock
                if t_wall0 is None and plant.services_are_ready():
                    t_wall0 = time.monotonic()
                if t_wall0 is not None and time.monotonic() - t_wall0 >= pending[0][0]:
                    apply_next_change()
            spin(0.02)
        code = run.procs["plant"].returncode
        if code != 0:
            raise CommandError(f"node plant exited with code {code}: {run.log_tail('plant')}")
        for name in ("analyzer", "controller", "recorder"):
            code = run.stop(name)
            if code not in (None, 0):
                raise CommandError(f"node {name} ended with code {code}: {run.log_tail(name)}")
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
    if not (bag / "metadata.yaml").exists():
        raise CommandError(f"the recorder did not finish the bag {bag}")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    wall = time.monotonic() - t_start
    summary = {"bag": str(bag), "domain_id": domain_id, "duration": cfg.duration,
               "clock": cfg.clock, "wall_time": wall, "messages": counts, "changes": applied}
    say(f"wrote {bag}: {', '.join(f'{t} {n}' for t, n in counts.items())} "
        f"in {wall:.1f} s")
    return summary


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "experiment", help="run the nodes on a config's schedule and record one bag",
        description="Start recorder, controller and plant as separate processes on an "
                    "isolated ROS domain, run the config's schedule (gain changes through the "
                    "controller's parameter service), stop them cleanly, leave one bag. "
                    "Configs: the package's config/ folder.")
    parser.add_argument("config", help="experiment config (YAML), a path or the name of a "
                                        "shipped one, e.g. small_to_large.yaml")
    parser.add_argument("--bag", required=True, metavar="DIR", help="bag folder to create")
    parser.add_argument("--domain-id", type=int, help="ROS domain (default: from the pid)")
    parser.add_argument("--log-dir", metavar="DIR", help="keep the nodes' logs here")
    parser.add_argument("--timeout", type=float, help="wall seconds for the whole run")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def shipped_config(name) -> Path:
    """A config of the package's config/ folder, installed (share/friction_arm/config) or in
    the source tree; ``name`` itself when that is an existing file."""
    path = Path(name)
    if path.is_file():
        return path
    for folder in (Path(sys.prefix) / "share" / "friction_arm" / "config",
                   Path(__file__).resolve().parents[2] / "config"):
        if (folder / path.name).is_file():
            return folder / path.name
    raise CommandError(f"no config {name}: not a file, nor one of the package's configs")


def run(args) -> int:
    cfg = load_config(shipped_config(args.config))
    run_experiment(cfg, args.bag, domain_id=args.domain_id, log_dir=args.log_dir,
                   timeout=args.timeout, quiet=args.quiet)
    return 0
