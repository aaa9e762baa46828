"""
One warm-up of the compiled kernels, for every process that runs them.

numba compiles a kernel on its first call and caches the machine code on
disk, in a folder keyed on the kernel sources (NUMBA_CACHE_DIR, set by
``import friction_arm``); a process that calls :func:`warm_up` first loads
(or, on a fresh install or after a change to ``model/`` or ``sim/``,
compiles) every kernel the package runs: the plant steppers (plant node:
the switch law's and LuGre's), the replay of recorded commands (the gap
workflow), the friction law (the controller's compensation) and the closed
loop's flow map with its Jacobian (simulation, shooting, continuation, the
analyzer node, sweep workers).
Later calls in the same process cost nothing. :func:`warm_up_simulation` is
all but the replay (what the nodes and the simulations run); the replay
kernel compiles the integrator into itself once more, about a minute on a
fresh install.
"""

from __future__ import annotations

import functools


@functools.cache
def warm_up_simulation() -> None:
    """Compile or load what simulates: the plant steppers, the friction law, the loop's flow."""
    from ..model import friction
    from ..model.spec import ModelSpec
    from .hybrid import flow
    from .sampled import LugreStepper, PlantStepper

    spec = ModelSpec()
    PlantStepper(spec).step(0.1, 1e-4)
    LugreStepper(spec.replace(bristle_stiffness=1e3)).step(0.1, 1e-4)
    friction.switch_friction(0.0, 0.0, spec.arm.as_array(), 0)
    flow(spec, [0.1, 0.0, 0.0, 0.0], 1e-3)


@functools.cache
def warm_up() -> None:
    """Compile or load every numba kernel of the package (once per process)."""
    from ..model.spec import ModelSpec
    from .replay import replay

    warm_up_simulation()
    replay(ModelSpec(), [0.1], 1e-4, [0], [[0.0, 0.0]], [1])
