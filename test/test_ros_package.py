"""
The package built and run the way ROS builds and runs it (issue 12, items 6 and 9).

colcon builds a copy of the package in a temporary workspace. Each node then
starts as ``ros2 run friction_arm <node> --ros-args --params-file ...`` would
start it: the environment is the install tree's own ``setup.bash`` (nothing
else is sourced), the executable is ``lib/friction_arm/<node>`` under the
package prefix that ament_index finds, and the parameter file is
``config/<node>.yaml`` in the package share that ament_index finds. Each
node must come up with every parameter it declares listed in its file, at
the file's value (the few without a default are listed commented out).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

from conftest import parameter_client, rclpy_available, REPO, seed_kernel_cache
import pytest
import yaml

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')]

NODES = ('plant', 'controller', 'analyzer', 'recorder')
SOURCES = ('setup.py', 'setup.cfg', 'package.xml', 'resource', 'config', 'friction_arm')
RCLPY_OWN = {'use_sim_time', 'start_type_description_service'}
UNSET = '(unset by default'        # marks a commented-out parameter that has no default
FIND = """
import json
import friction_arm
from ament_index_python.packages import get_package_prefix, get_package_share_directory
print(json.dumps({'prefix': get_package_prefix('friction_arm'),
                  'share': get_package_share_directory('friction_arm'),
                  'module': friction_arm.__file__}))
"""


def sourced_environment(setup: Path) -> dict:
    """Return os.environ after ``source setup`` in bash (ROS isolation settings kept)."""
    out = subprocess.run(['bash', '-c', f'source "{setup}" && env -0'], capture_output=True,
                         check=True, env=dict(os.environ, PYTHONPATH=''))
    pairs = (item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    return dict(pairs, PYTHONUNBUFFERED='1')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build a copy of the package with colcon; return (install tree's environment, paths)."""
    root = tmp_path_factory.mktemp('colcon_ws')
    source = root / 'src' / 'friction_arm'
    source.mkdir(parents=True)
    for name in SOURCES:                   # copy2 keeps mtimes: numba checks them
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, source / name,
                            ignore=shutil.ignore_patterns('__pycache__'))
        else:
            shutil.copy2(REPO / name, source / name)
    build = subprocess.run([str(Path(sys.executable).with_name('colcon')), 'build',
                            '--event-handlers', 'console_direct-'],
                           cwd=root, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    env = sourced_environment(root / 'install' / 'setup.bash')
    found = json.loads(subprocess.run([sys.executable, '-c', FIND], env=env, cwd=root,
                                      capture_output=True, text=True, check=True).stdout)
    package = Path(found['module']).parent
    seed_kernel_cache(package)             # the repository's compiled kernels: no compile here
    return env, {'root': root, 'prefix': Path(found['prefix']),
                 'share': Path(found['share']), 'package': package}


def test_colcon_installs_a_ros_package(workspace):
    """ament_index finds the install tree; it holds the nodes, their files and the package."""
    env, paths = workspace
    prefix = paths['root'] / 'install' / 'friction_arm'
    assert paths['prefix'] == prefix and paths['share'] == prefix / 'share' / 'friction_arm'
    assert paths['package'].is_relative_to(prefix / 'lib')       # not the repository's copy
    assert env['AMENT_PREFIX_PATH'].split(os.pathsep)[0] == str(prefix)
    for node in NODES:
        assert os.access(prefix / 'lib' / 'friction_arm' / node, os.X_OK), node
        assert (paths['share'] / 'config' / f'{node}.yaml').read_text() == \
            (REPO / 'config' / f'{node}.yaml').read_text()
    assert (paths['share'] / 'package.xml').is_file()


def file_parameters(path: Path, node: str) -> tuple[dict, set]:
    """Return the parameters set in ``path`` ({dotted name: value}) and those commented out."""
    section = yaml.safe_load(path.read_text())[node]['ros__parameters']

    def flatten(tree, prefix=''):
        for key, value in tree.items():
            if isinstance(value, dict):
                yield from flatten(value, f'{prefix}{key}.')
            else:
                yield f'{prefix}{key}', value
    unset = {line.strip()[1:].split(':')[0].strip()       # all at the top level
             for line in path.read_text().splitlines() if UNSET in line}
    return dict(flatten(section)), unset


def value_of(parameter_value):
    """Return the Python value of an rcl_interfaces ParameterValue."""
    from rclpy.parameter import parameter_value_to_python

    value = parameter_value_to_python(parameter_value)
    return list(value) if not isinstance(value, (bool, int, float, str)) else value


def parameters_of(ros, node: str, names: list) -> dict:
    """Return {name: value} of the running ``node``'s parameters ``names``."""
    client = parameter_client(ros, node)
    values = ros.wait(client.get_parameters(names)).values
    return dict(zip(names, map(value_of, values)))


@pytest.mark.parametrize('node', NODES)
def test_each_node_starts_from_its_installed_file(workspace, ros, tmp_path, node):
    """
    Start ``<prefix>/lib/friction_arm/<node> --ros-args --params-file <share>/config/<node>.yaml``.

    The node declares exactly the file's parameters (and the commented-out
    ones), runs with the file's values, and those are its defaults: the same
    executable started without the file (renamed, beside it) has them too.
    """
    env, paths = workspace
    config = paths['share'] / 'config' / f'{node}.yaml'
    given, unset = file_parameters(config, node)
    executable = str(paths['prefix'] / 'lib' / 'friction_arm' / node)
    env = dict(env, ROS_DOMAIN_ID=os.environ['ROS_DOMAIN_ID'])
    plain = f'{node}_without_file'
    runs = {node: ['--params-file', str(config)], plain: ['-r', f'__node:={plain}']}
    procs = {}
    for name, args in runs.items():         # a folder each: a recorder writes its bag there
        (tmp_path / name).mkdir()
        with open(tmp_path / f'{name}.log', 'w') as log:
            procs[name] = subprocess.Popen([executable, '--ros-args', *args], cwd=tmp_path / name,
                                           env=env, stdout=log, stderr=subprocess.STDOUT,
                                           stdin=subprocess.DEVNULL)
    try:
        client = parameter_client(ros, node)
        declared = set(ros.wait(client.list_parameters([], 0)).result.names) - RCLPY_OWN
        assert declared == set(given) | unset, 'file and node disagree on the parameter names'
        assert parameters_of(ros, node, sorted(given)) == given
        assert parameters_of(ros, plain, sorted(given)) == given, 'the file is not the defaults'
        for name, proc in procs.items():
            assert proc.poll() is None, (tmp_path / f'{name}.log').read_text()
    finally:
        for proc in procs.values():
            proc.terminate()
        for proc in procs.values():
            proc.wait(30)
