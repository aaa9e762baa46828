"""
One warm-up of the compiled kernels, for every process that runs them.

numba compiles a kernel on its first call and caches the machine code on
disk, in a folder keyed on the kernel sources (NUMBA_CACHE_DIR, set by
``import friction_arm``); a process that calls :func:`warm_up` first loads
(or, on a fresh install or after a change to ``model/`` or ``sim/``,
compiles) every kernel the package runs: the plant steppers (plant node:
the switch law's and LuGre's),
the replay of recorded commands (the gap workflow), the friction law (the
controller's compensation) and the closed loop's flow map with its Jacobian
(simulation, shooting, continuation, the analyzer node, sweep workers).
Later calls in the same process cost nothing.
"""

from __future__ import annotations

import functools


@functools.cache
def warm_up() -> None:
    """Compile or load every numba kernel of the package (once per process)."""
    from ..model import friction
    from ..model.spec import ModelSpec
    from .hybrid import flow
    from .replay import replay
    from .sampled import LugreStepper, PlantStepper

    spec = ModelSpec()
    PlantStepper(spec).step(0.1, 1e-4)
    LugreStepper(spec.replace(bristle_stiffness=1e3)).step(0.1, 1e-4)
    replay(spec, [0.1], 1e-4, [0], [[0.0, 0.0]], [1])
    friction.switch_friction(0.0, 0.0, spec.arm.as_array(), 0)
    flow(spec, [0.1, 0.0, 0.0, 0.0], 1e-3)
