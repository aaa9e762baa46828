"""
numba's kernel cache is keyed on the kernel sources (issue 12, item 7).

numba checks only the file of each cached function, and a kernel compiles
into itself the model functions of other files. ``import friction_arm``
therefore points NUMBA_CACHE_DIR at a folder named after a hash of every
source under ``model/`` and ``sim/``. The test runs copies of the package in
subprocesses on the smallest kernel that shows it (issue 18, item 4):
``loop.field``, the loop's vector field, in ``model/loop.py``, whose arm
acceleration lives in ``model/plant.py``. A change to ``model/plant.py``
alone changes what the compiled kernel computes.
"""

import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

import friction_arm

PACKAGE = Path(os.path.abspath(friction_arm.__file__)).parent
OURS = 'FRICTION_ARM_NUMBA_CACHE_DIR'
# the arm's viscous term, doubled: a change in model/plant.py only (the controller's model,
# its compensation and observer, stays as it was)
VISCOUS = 'return (w - p[ARM + D] * x2 - f) / p[ARM + J]'
CHANGED = 'return (w - 2.0 * p[ARM + D] * x2 - f) / p[ARM + J]'
# the field at a point in slip (x2 = 0.5 rad/s), where the viscous term acts
FIELD = """
import json, os, numpy as np, friction_arm
from friction_arm.model import loop
from friction_arm.model.spec import ModelSpec
xi, p, out = np.array([0.1, 0.5, 0.1, 0.5]), ModelSpec().kernel_parameters, np.empty(4)
loop.field(loop.mode_at(0.0, xi, p), 0.0, xi, p, out)
print(json.dumps({"dx2": float(out[1]), "cache": os.environ["NUMBA_CACHE_DIR"],
                  "package": friction_arm.__file__}))
"""


def copy_package(root: Path) -> Path:
    """Copy the package's sources (no caches) to root/friction_arm."""
    shutil.copytree(PACKAGE, root / 'friction_arm', ignore=shutil.ignore_patterns('__pycache__'))
    return root / 'friction_arm'


def environment(root: Path, **env) -> dict:
    """Return an environment that imports the package from ``root``, NUMBA_CACHE_DIR as in env."""
    environ = {k: v for k, v in os.environ.items() if k not in ('NUMBA_CACHE_DIR', OURS)}
    environ.update(env, PYTHONPATH=str(root))
    return environ


def run_in(root: Path, code: str, **env) -> str:
    """
    Return stdout of ``code`` run by a new interpreter that imports the package from ``root``.

    NUMBA_CACHE_DIR and its marker are as in ``env`` (not inherited).
    """
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            env=environment(root, **env), cwd=root, timeout=900)
    assert result.returncode == 0, result.stderr
    return result.stdout


def field_in(root: Path, **env) -> dict:
    """Return what FIELD prints, run by a new interpreter on the copy at ``root``."""
    out = json.loads(run_in(root, FIELD, **env))
    assert Path(out['package']).parent == root / 'friction_arm'         # the copy ran
    return out


def listing(folder: Path) -> dict:
    """{path: (size, mtime_ns)} of every file under ``folder``."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob('*')) if p.is_file()}


# a decorator that hands a function to numba: numba's own, or model/jit.py's and the
# integrator's wrappers of them
COMPILED = re.compile(r'^\s*@(numba\.)?(njit|jit|vectorize|guvectorize|cfunc|stencil|overload'
                      r'|register_jitable|kernel|jitable|allocating|_per_system|_inlined)\b', re.M)


def test_every_compiled_module_is_hashed():
    """Every module that numba compiles lies in KERNEL_PACKAGES, so its source is in the hash."""
    compiled = {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob('*.py')
                if COMPILED.search(p.read_text())}
    assert {'model/friction.py', 'model/loop.py', 'sim/integrator.py'} <= compiled
    assert {path.split('/')[0] for path in compiled} <= set(friction_arm.KERNEL_PACKAGES), \
        compiled
    names = {Path(p).relative_to(PACKAGE).as_posix() for p in friction_arm.kernel_sources()}
    assert {'model/friction.py', 'model/layout.py', 'sim/integrator.py'} <= names


def test_cache_folder_follows_the_sources_and_a_user_setting(tmp_path):
    """
    The folder's name changes with any kernel source (not with other files).

    A NUMBA_CACHE_DIR the user set stays; one inherited from the package is keyed again;
    numba imported first reads it too; an unwritable package folder falls back to
    XDG_CACHE_HOME.
    """
    copy = copy_package(tmp_path)
    show = ('import numba, friction_arm, os; from numba.core import config; '
            "print(os.environ['NUMBA_CACHE_DIR'], config.CACHE_DIR)")
    first, seen_by_numba = run_in(tmp_path, show).split()
    assert seen_by_numba == first                          # numba was imported before
    assert Path(first).parent == copy / '__pycache__' and Path(first).name.startswith('numba-')
    (copy / 'plots.py').write_text((copy / 'plots.py').read_text() + '\n# no kernel here\n')
    assert run_in(tmp_path, show).split()[0] == first
    layout = copy / 'model' / 'layout.py'
    layout.write_text(layout.read_text() + '\n# a comment is a change too\n')
    changed = run_in(tmp_path, show).split()[0]
    assert changed != first and Path(changed).parent == Path(first).parent

    assert run_in(tmp_path, show, NUMBA_CACHE_DIR='/mine').split() == ['/mine', '/mine']
    inherited = run_in(tmp_path, show, NUMBA_CACHE_DIR=first, **{OURS: first}).split()[0]
    assert inherited == changed                            # the parent's, keyed again here

    shutil.rmtree(copy / '__pycache__')
    (copy / '__pycache__').write_text('not a folder')      # unwritable, even for root
    fallback = run_in(tmp_path, show, XDG_CACHE_HOME=str(tmp_path / 'xdg')).split()[0]
    assert fallback == str(tmp_path / 'xdg' / 'friction_arm' / Path(changed).name)


def test_a_changed_model_function_reaches_the_compiled_kernel(tmp_path):
    """
    A change to model/plant.py reaches loop.field, compiled in model/loop.py; nothing else moves.

    The copy first compiles the kernel into its cache folder. With the arm's viscous term
    doubled, it compiles afresh into a folder of another name, and the acceleration at a
    point in slip changes by D x2 / J; a run after it reuses that folder without writing to
    it. Given the old folder as NUMBA_CACHE_DIR (a user's setting, left as it is), the changed
    copy loads the stale kernel and computes the old value: what numba's own check, which
    looks at model/loop.py only, would do without the keyed folder.
    """
    from friction_arm.model.params import ArmParams

    copy = copy_package(tmp_path)
    before = field_in(tmp_path)
    plant = copy / 'model' / 'plant.py'
    source = plant.read_text()
    assert source.count(VISCOUS) == 1, f'model/plant.py has {source.count(VISCOUS)} copies'
    plant.write_text(source.replace(VISCOUS, CHANGED))

    after = field_in(tmp_path)
    assert Path(after['cache']).name != Path(before['cache']).name
    arm = ArmParams()
    assert abs((before['dx2'] - after['dx2']) - arm.D * 0.5 / arm.J) < 1e-12

    kept = listing(Path(after['cache']))
    assert any('loop.field' in name for name in kept)
    assert field_in(tmp_path) == after and listing(Path(after['cache'])) == kept

    stale = field_in(tmp_path, NUMBA_CACHE_DIR=before['cache'])
    assert stale['dx2'] == before['dx2']
