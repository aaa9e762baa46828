"""
Test set-up shared by the node, bag and experiment tests.

ROS isolation: every test run gets ROS domains of its own (derived from the
pid, or from pytest-xdist's run id, within Fast DDS's valid range 0..232; each
xdist worker its own part of them, WORKER_DOMAINS; a fresh one per test that
asks for ``ros_domain``) and discovery limited to this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). Both are set in os.environ, so
every process a test starts inherits them.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path
import shutil
import time
import zlib

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)
WORKER_DOMAINS = 40                            # domains of one xdist worker
_RUN = os.environ.get('PYTEST_XDIST_TESTRUNUID')          # the same in every worker of a run
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:])
_BASE = (1 + (zlib.crc32(_RUN.encode()) if _RUN else os.getpid() * 37) % 150
         + _WORKER * WORKER_DOMAINS)            # this run's (worker's) first domain
_DOMAINS = itertools.count()
os.environ['ROS_DOMAIN_ID'] = str(_BASE)


def pytest_configure(config) -> None:
    """
    Register the ``ros`` and ``alone`` markers; compile (or load) every kernel first.

    Tests marked ``ros`` run nodes over DDS: the suite runs them after the
    rest, on two pytest-xdist workers too (a lockstep loop keeps its step
    however busy the machine is, only slower). Tests marked ``alone`` as well
    need the machine to themselves (a realtime loop, or a count of every
    message from the first, which a recorder that starts late under load
    misses): they run last, one at a time (the README's test command). The
    kernels are compiled here, in the process that
    starts the workers (or runs the tests), so that the workers only load
    them from the cache and no compile runs beside a lockstep experiment (a
    compile there slows it several times). Not for --collect-only.
    """
    config.addinivalue_line('markers', 'ros: runs ROS 2 nodes over DDS')
    config.addinivalue_line('markers', 'alone: needs the machine to itself (the serial part)')
    if config.option.collectonly or hasattr(config, 'workerinput'):
        return
    from friction_arm.sim.warmup import warm_up

    warm_up()


NEWTON_STOP = 1e-8        # shooting's stop on |phi_T(xi) - xi| / max(1, |xi|)


def fixed_point_limit(cycle, tol: float = 1e-9) -> float:
    """
    Return how far the true flow may carry a state of ``cycle`` off itself in one period.

    Shooting stops at NEWTON_STOP (relative: shooting.NEWTON_TOL, as its
    docs give it, held here so that a change there shows) on the flow it integrates at
    ``tol``; an error of the state of size tol comes back M times larger, M
    the largest Floquet multiplier's modulus. The limit is both, relative
    to the state's size (at least 1), doubled for the other integrator's own
    error (test/independent_arm.py: measured within 2 % of the package's at
    1e-11 on the cycles of test_two_parameter).
    """
    largest = float(np.max(np.abs(cycle.floquet_multipliers)))
    return 2 * (NEWTON_STOP + tol * largest) * max(1.0, float(np.linalg.norm(cycle.state)))


def next_domain() -> int:
    """Return a domain id not used before in this test run (by this worker)."""
    return _BASE + 1 + next(_DOMAINS) % (WORKER_DOMAINS - 1)


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """Return a fresh ROS domain for this test, set in the environment its processes inherit."""
    domain = next_domain()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain


class Nodes:
    """
    Node processes of one test (experiment.processes.NodeProcesses).

    Their ``-p`` parameters are given as "name:=value"; all are stopped at the end.
    """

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


@pytest.fixture
def ros(ros_domain):
    """Return an rclpy context and node of this test process on the test's domain."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node('test_client', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    class Ros:
        def __init__(self):
            self.node, self.executor = node, executor

        def wait(self, future, timeout=30.0):
            end = time.monotonic() + timeout
            while not future.done():
                assert time.monotonic() < end, 'no answer in time'
                executor.spin_once(timeout_sec=0.05)
            return future.result()

        def spin(self, seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)

        def until(self, condition, timeout=60.0, what='condition'):
            end = time.monotonic() + timeout
            while not condition():
                assert time.monotonic() < end, \
                    f'timed out waiting for {what() if callable(what) else what}'
                executor.spin_once(timeout_sec=0.05)

    yield Ros()
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def parameter_client(ros, name):
    """Return a parameter client of node ``name``, once its services are ready."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(ros.node, name)
    ros.until(client.services_are_ready, 60.0, f'parameter services of {name}')
    return client


def rclpy_available() -> bool:
    try:
        import rclpy  # noqa: F401
    except Exception:  # noqa: BLE001 - the wheels missing or broken
        return False
    return True


@pytest.fixture(scope='session')
def switch_bag(tmp_path_factory):
    """
    One lockstep experiment shared by several tests: config/small_to_large.yaml.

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


def seed_kernel_cache(package: Path) -> None:
    """
    Give a copy of the package this process's compiled kernels of the same sources.

    ``package`` is the copy's ``friction_arm`` folder; the kernels go to the
    NUMBA_CACHE_DIR ``import friction_arm`` picks there,
    ``<package>/__pycache__/numba-<kernel hash>``. This only saves the copy a
    compile: numba names a cache subfolder after the source folder's path, so
    the files go under the copy's names; numba checks their sources (size and
    mtime: copy them with their times) and its version before it uses any. A
    numba that names them otherwise gets no seed (and the copy one more
    compile).
    """
    import friction_arm
    try:
        from numba.core.caching import _CacheLocator
        subpath = _CacheLocator.get_suitable_cache_subpath
    except (ImportError, AttributeError):
        return
    from friction_arm.sim.warmup import warm_up

    warm_up()                              # this process's cache holds the kernels (loads them)
    ours = Path(os.environ['NUMBA_CACHE_DIR'])
    own = Path(friction_arm.__file__).parent
    cache = package / '__pycache__' / f'numba-{friction_arm.kernel_hash()}'
    for folder in friction_arm.KERNEL_PACKAGES:
        source = ours / subpath(str(own / folder / 'x.py'))
        target = cache / subpath(str(package / folder / 'x.py'))
        if source.is_dir():
            shutil.copytree(source, target, dirs_exist_ok=True)
