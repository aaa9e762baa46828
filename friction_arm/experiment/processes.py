"""
The node processes of an experiment and their ROS environment.

Each node runs as ``python -m friction_arm.nodes.<name> --ros-args ...`` with
its log in a file; a run has a ROS domain of its own, with discovery limited
to this machine.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

from ..cli import CommandError

START_TIMEOUT = 120.0       # s for the nodes to come up (numba may compile on a first run)
STOP_TIMEOUT = 60.0         # s for a node to finish after SIGINT


def ros_environment(domain_id: int) -> dict:
    """
    Return this process's environment for nodes on ROS domain ``domain_id``.

    The nodes are found on this machine only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST),
    and their output is unbuffered.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def loop_cores() -> dict[str, set[int]]:
    """
    Return the cores to pin the loop's nodes to: plant and controller on one each.

    In lockstep the two hand every sample back and forth; on cores of their
    own neither waits for the other to be scheduled, and the recorder and
    the rest share what is left (on a 2-core machine this takes a lockstep
    experiment with the recorder from about 4400 to about 5200 samples/s,
    see ``benchmarks/loop_rate.py``). Empty (no pinning) with fewer than two
    usable cores.
    """
    usable = sorted(os.sched_getaffinity(0))
    if len(usable) < 2:
        return {}
    return {'plant': {usable[0]}, 'controller': {usable[1]}}


def pick_domain_id() -> int:
    """Pick a domain for this run (valid ids for Fast DDS's default ports: 0-232)."""
    return 1 + (os.getpid() * 7919) % 200


class NodeProcesses:
    """
    Node processes (``python -m friction_arm.nodes.<name> --ros-args ...``).

    Each logs to ``logs/<name>.log``; ``env`` is their environment (None:
    this process's); ``cores`` maps a node's name to the set of cores it
    runs on (see :func:`loop_cores`; others are left to the scheduler).
    :meth:`stop` sends SIGINT, so that the node finishes cleanly, and
    SIGKILL only after ``timeout`` s.
    """

    def __init__(self, logs: Path, env: dict | None = None,
                 cores: dict[str, set[int]] | None = None):
        self.logs, self.env, self.cores = Path(logs), env, cores or {}
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *ros_args: str) -> subprocess.Popen:
        """Start node ``name`` with ``ros_args`` (after ``--ros-args``), on its cores if pinned."""
        cmd = [sys.executable, '-m', f'friction_arm.nodes.{name}', '--ros-args', *ros_args]
        with open(self.logs / f'{name}.log', 'w') as log:
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, env=self.env)
        if name in self.cores:
            # set while the interpreter starts up (the child has just exec'd; Popen returns
            # after that), before the node creates a thread: every thread inherits it
            try:
                os.sched_setaffinity(proc.pid, self.cores[name])
            except OSError:                # exited already: check_alive reports it
                pass
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        try:
            return (self.logs / f'{name}.log').read_text()
        except OSError:
            return ''

    def log_tail(self, name: str, lines: int = 5) -> str:
        """Return the last ``lines`` of node ``name``'s log as one line."""
        return ' | '.join(line.strip() for line in self.log(name).strip().splitlines()[-lines:])

    def check_alive(self, allow_exit=()) -> None:
        """
        Raise CommandError if a node has exited.

        A node in ``allow_exit`` may exit, but only with code 0.
        """
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None and (name not in allow_exit or code != 0):
                raise CommandError(f'node {name} exited with code {code}: {self.log_tail(name)}')

    def stop(self, name: str, timeout: float = STOP_TIMEOUT) -> int | None:
        """Stop node ``name`` and return its exit code (None if it was never started)."""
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
        """Stop every node, the last started first."""
        for name in reversed(list(self.procs)):
            self.stop(name, timeout)
