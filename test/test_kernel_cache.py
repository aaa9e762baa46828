"""
numba's kernel cache is keyed on the kernel sources (issue 12, item 7).

numba checks only the file of each cached function, and the model functions
are inlined into the integrator's kernel. ``import friction_arm`` therefore
points NUMBA_CACHE_DIR at a folder named after a hash of every source under
``model/`` and ``sim/``. The real test runs a copy of the package in
subprocesses: a change to ``model/plant.py`` alone changes what the
integrator computes, and without a change a run reuses the cache untouched.
"""

import atexit
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile

from conftest import seed_kernel_cache
import friction_arm
import numpy as np

PACKAGE = Path(os.path.abspath(friction_arm.__file__)).parent
OURS = 'FRICTION_ARM_NUMBA_CACHE_DIR'
# the arm's viscous term, doubled: a change in model/plant.py only (the controller's model,
# its compensation and observer, stays as it was; a change in the friction law would change
# the compensation too, which cancels most of it)
VISCOUS = 'return (w - p[ARM + D] * x2 - f) / p[ARM + J]'
CHANGED = 'return (w - 2.0 * p[ARM + D] * x2 - f) / p[ARM + J]'
X0, T_END = [3.1, 0.0, 3.0, 0.0], 0.5
SIMULATE = f"""
import json, os, friction_arm
from friction_arm import ModelSpec, simulate
x = simulate(ModelSpec(), {X0}, {T_END}).final_state
print(json.dumps({{"x": [float(v) for v in x], "cache": os.environ["NUMBA_CACHE_DIR"],
                  "package": friction_arm.__file__}}))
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


def simulated(root: Path, stdout: str) -> dict:
    out = json.loads(stdout)
    assert Path(out['package']).parent == root / 'friction_arm'        # the copy ran
    return out


def simulate_in(root: Path) -> dict:
    return simulated(root, run_in(root, SIMULATE))


class ChangedCopy:
    """
    A copy of the package with the arm's viscous term doubled, simulating in the background.

    Before the change, the copy's cache folder for the unchanged sources is
    seeded with what this process's cache holds already (on a machine that
    ran the package before, the compiled integrator: a cache keyed as numba
    alone keys it would load that stale kernel; ``seeded`` says whether it
    was there). The run is the suite's one compile besides this process's
    first; ``conftest.pytest_collection_finish`` starts it beside that one,
    before the first test.
    """

    def __init__(self):
        self.root = self.proc = self.error = None
        self.seeded = False

    @property
    def started(self) -> bool:
        return self.root is not None

    def start(self) -> None:
        """Copy, seed, change and start the simulation (once; a problem is kept for result)."""
        if self.started:
            return
        self.root = Path(tempfile.mkdtemp(prefix='friction-arm-changed-'))
        copy = copy_package(self.root)
        seed_kernel_cache(copy, warm=False)
        self.seeded = any((copy / '__pycache__').rglob('integrator._integrate*.nbi'))
        plant = copy / 'model' / 'plant.py'
        source = plant.read_text()
        if source.count(VISCOUS) != 1:
            self.error = f'model/plant.py has {source.count(VISCOUS)} copies of {VISCOUS!r}'
            return
        plant.write_text(source.replace(VISCOUS, CHANGED))
        self.proc = subprocess.Popen([sys.executable, '-c', SIMULATE], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True,
                                     env=environment(self.root), cwd=self.root)

    def result(self) -> dict:
        """Wait for the simulation and return its output."""
        self.start()
        assert self.error is None, self.error
        stdout, stderr = self.proc.communicate(timeout=900)
        assert self.proc.returncode == 0, stderr
        return simulated(self.root, stdout)

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)


CHANGED_COPY = ChangedCopy()
atexit.register(CHANGED_COPY.close)      # also when the test never runs


def listing(folder: Path) -> dict:
    """{path: (size, mtime_ns)} of every file under ``folder``."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob('*')) if p.is_file()}


def test_every_compiled_module_is_hashed():
    """Every module that numba compiles lies in KERNEL_PACKAGES, so its source is in the hash."""
    compiled = {p.relative_to(PACKAGE).parts[0] for p in PACKAGE.rglob('*.py')
                if re.search(r'^\s*@(numba\.)?(njit|jit|vectorize|guvectorize|cfunc|stencil)\b',
                             p.read_text(), re.M)}
    assert compiled and compiled <= set(friction_arm.KERNEL_PACKAGES), compiled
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


def test_a_changed_model_function_reaches_the_compiled_integrator(tmp_path):
    """
    Copies of the package simulate 0.5 s of row 1: one as it is, one changed.

    In the changed copy only the arm's acceleration in model/plant.py differs. That
    function is inlined into the integrator's kernel, which numba alone would load
    unchanged from its cache (the result would not move); here the changed copy compiles
    afresh into a folder of another name and the response changes, and a run after it
    reuses that folder without writing to it.

    One compile (one to three minutes, :class:`ChangedCopy`, started in the background
    before the first test): the unchanged copy's cache is seeded from this process's
    (conftest.seed_kernel_cache), and so is the changed copy's folder for the unchanged
    sources where this process had compiled before the suite began.
    """
    from friction_arm import ModelSpec, simulate

    try:
        copy = copy_package(tmp_path)
        show = "import os, friction_arm; print(os.environ['NUMBA_CACHE_DIR'])"
        cache = Path(run_in(tmp_path, show).strip())
        seed_kernel_cache(copy, cache)
        before = simulate_in(tmp_path)
        assert before['cache'] == str(cache)
        assert before['x'] == simulate(ModelSpec(), X0, T_END).final_state.tolist()

        after = CHANGED_COPY.result()                      # the one compile
        assert Path(after['cache']).name != cache.name     # keyed on the changed source
        if CHANGED_COPY.seeded:       # the stale kernel lay in the old folder, unused
            seeded = CHANGED_COPY.root / 'friction_arm' / '__pycache__' / cache.name
            assert any(seeded.rglob('integrator._integrate*.nbi'))
        assert np.max(np.abs(np.subtract(after['x'], before['x']))) > 1e-3

        kept = listing(Path(after['cache']))
        assert any('integrator._integrate' in name for name in kept)
        again = simulate_in(CHANGED_COPY.root)
        assert again == after and listing(Path(after['cache'])) == kept
    finally:
        CHANGED_COPY.close()
