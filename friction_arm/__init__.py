"""
Observer-based position control of a rotating arm with friction.

The numerical core (:mod:`friction_arm.model`, :mod:`friction_arm.sim`,
:mod:`friction_arm.analysis`) never imports rclpy; :mod:`friction_arm.nodes`
holds the thin ROS 2 adapters around it.

The names below are the Python API for notebooks and scripts; each is
imported on first use (so that ``import friction_arm`` stays cheap):

    ModelSpec, load_model            the loop: arm, effects, gains, compensation
    ArmParams, Gains, Effects        its parts
    gains_from_poles, radius_gains   gains from pole pairs, the study's r family
    simulate                         exact event-driven simulation
    find_cycle                       a limit cycle by shooting, with Floquet multipliers
    equilibrium_set                  the equilibrium set and the steady-state bound
    bifurcation_diagram              every branch of cycles over a parameter range
    limit_cycle, steady_state_error  measurements of a simulated or recorded response

numba's cache of the compiled kernels is keyed on their sources: importing
the package sets NUMBA_CACHE_DIR (numba reads it when it is imported, and
each kernel picks its cache folder where it is defined) to a folder
``numba-<hash>`` whose hash covers the text of every module under
``model/`` and ``sim/`` (all the code numba compiles). numba itself checks
only the file of each cached kernel, so a change to a model function that a
kernel of another file compiles into itself would otherwise leave the old
compiled kernel in use; with a folder per source state it compiles afresh
instead. The folder is the first writable of ``friction_arm/__pycache__/``,
``$XDG_CACHE_HOME/friction_arm/`` (default ``~/.cache/friction_arm/``) and
``<tempdir>/friction_arm-<uid>/``; folders of earlier sources stay there
(delete ``numba-*`` to reclaim the space). A NUMBA_CACHE_DIR set by the
user is left as it is (its kernels are then the user's to clear); child
processes inherit the one set here and, importing the package, key it on
their own sources again.
"""

import hashlib
import importlib
import os
import sys

__version__ = '0.1.0'

KERNEL_PACKAGES = ('model', 'sim')     # every module numba compiles (njit) is in these
_OWN_CACHE_DIR = 'FRICTION_ARM_NUMBA_CACHE_DIR'   # the NUMBA_CACHE_DIR this package set


def kernel_sources() -> list[str]:
    """Paths of every .py file under KERNEL_PACKAGES (subfolders included), sorted."""
    root = os.path.dirname(os.path.abspath(__file__))
    paths = []
    for package in KERNEL_PACKAGES:
        for folder, dirs, files in os.walk(os.path.join(root, package)):
            dirs[:] = [d for d in dirs if d != '__pycache__']
            paths += [os.path.join(folder, name) for name in files if name.endswith('.py')]
    return sorted(paths)


def kernel_hash() -> str:
    """16 hex digits of sha256 over the path (in the package) and text of each kernel_sources()."""
    root = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha256()
    for path in kernel_sources():
        digest.update(os.path.relpath(path, root).encode() + b'\0')
        with open(path, 'rb') as source:
            digest.update(source.read() + b'\0')
    return digest.hexdigest()[:16]


def _cache_bases():
    """Where the kernel cache may go, in order of preference (tempfile only if needed)."""
    yield os.path.join(os.path.dirname(os.path.abspath(__file__)), '__pycache__')
    yield os.path.join(os.environ.get('XDG_CACHE_HOME')
                       or os.path.join(os.path.expanduser('~'), '.cache'), 'friction_arm')
    import tempfile

    user = os.getuid() if hasattr(os, 'getuid') else os.environ.get('USERNAME', 'user')
    yield os.path.join(tempfile.gettempdir(), f'friction_arm-{user}')


def _usable(folder: str) -> bool:
    """Whether ``folder`` exists (created if need be), is writable and is this user's own."""
    try:
        os.makedirs(folder, mode=0o700, exist_ok=True)
        owned = not hasattr(os, 'getuid') or os.stat(folder).st_uid == os.getuid()
    except OSError:
        return False
    return owned and os.access(folder, os.W_OK | os.X_OK)


def _key_numba_cache() -> None:
    """
    Set NUMBA_CACHE_DIR to the first usable ``<base>/numba-<kernel_hash()>`` (see above).

    A NUMBA_CACHE_DIR that the user set is left as it is.
    """
    given = os.environ.get('NUMBA_CACHE_DIR')
    if given and given != os.environ.get(_OWN_CACHE_DIR):
        return
    name = f'numba-{kernel_hash()}'
    folder = next((os.path.join(base, name) for base in _cache_bases()
                   if _usable(os.path.join(base, name))), None)
    if folder is None:
        return                           # nowhere to write: numba will not cache either
    os.environ['NUMBA_CACHE_DIR'] = os.environ[_OWN_CACHE_DIR] = folder
    if 'numba.core.config' in sys.modules:  # numba came first: make it read the variable again
        sys.modules['numba.core.config'].reload_config()


_key_numba_cache()

_API = {
    'ModelSpec': 'model.spec', 'load_model': 'model.spec',
    'ArmParams': 'model.params', 'Gains': 'model.params', 'ModelError': 'model.params',
    'Effects': 'model.effects',
    'gains_from_poles': 'model.gains', 'radius_gains': 'model.gains',
    'simulate': 'sim.hybrid', 'SimulationError': 'sim.hybrid',
    'find_cycle': 'analysis.shooting', 'ShootingError': 'analysis.shooting',
    'equilibrium_set': 'analysis.equilibria',
    'bifurcation_diagram': ('analysis.bifurcation', 'diagram'),
    'limit_cycle': 'analysis.response', 'steady_state_error': 'analysis.response',
}
__all__ = sorted(_API)


def __getattr__(name):
    if name in _API:
        module, attribute = _API[name] if isinstance(_API[name], tuple) else (_API[name], name)
        return getattr(importlib.import_module(f'{__name__}.{module}'), attribute)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


def __dir__():
    return sorted(list(globals()) + __all__)
