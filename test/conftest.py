"""Test set-up shared by the node, bag and experiment tests.

ROS isolation: every test run gets ROS domains of its own (derived from the
pid, within Fast DDS's valid range 0..232; a fresh one per test that asks for
``ros_domain``) and discovery limited to this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). Both are set in os.environ, so
every process a test starts inherits them.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)
_BASE = 1 + (os.getpid() * 37) % 150          # this run's first domain
_DOMAINS = itertools.count()
os.environ['ROS_DOMAIN_ID'] = str(_BASE)


def next_domain() -> int:
    """A domain id not used before in this test run."""
    return _BASE + 1 + next(_DOMAINS) % 80


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A fresh ROS domain for this test, set in the environment its processes inherit."""
    domain = next_domain()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain


class Nodes:
    """Node processes of one test (experiment.processes.NodeProcesses), ``-p`` parameters as
    "name:=value"; all are stopped at the end."""

    def __init__(self, tmp_path: Path):
        from friction_arm.experiment.processes import NodeProcesses

        self.processes = NodeProcesses(tmp_path)
        self.procs = self.processes.procs
        self.log = self.processes.log
        self.stop = self.processes.stop
        self.stop_all = self.processes.stop_all

    def start(self, name, *params):
        return self.processes.start(name, *(arg for p in params for arg in ('-p', p)))


@pytest.fixture
def nodes(tmp_path, ros_domain):
    """Node processes for this test, on its fresh domain."""
    n = Nodes(tmp_path)
    yield n
    n.stop_all()


def rclpy_available() -> bool:
    try:
        import rclpy  # noqa: F401
    except Exception:  # noqa: BLE001 - the wheels missing or broken
        return False
    return True


@pytest.fixture(scope='session')
def switch_bag(tmp_path_factory):
    """One lockstep experiment shared by several tests: config/small_to_large.yaml.

    Row-1 gains on their limit cycle for 7 s, then (through the controller's
    parameter service) large gains past the fold until 10 s. Returns
    (bag path, run summary, wall seconds).
    """
    if not rclpy_available():
        pytest.skip('rclpy (ros-jazzy wheels) not installed')
    import time

    from friction_arm.experiment.config import load_config
    from friction_arm.experiment.runner import run_experiment

    bag = tmp_path_factory.mktemp('experiment') / 'small_to_large'
    t0 = time.monotonic()
    summary = run_experiment(load_config(CONFIG / 'small_to_large.yaml'), bag,
                             domain_id=next_domain(), quiet=True,
                             log_dir=bag.parent / 'logs')
    return bag, summary, time.monotonic() - t0
