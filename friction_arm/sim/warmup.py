"""
Warm-ups of the compiled kernels, for the processes that run them.

numba compiles a kernel on its first call and caches the machine code on
disk, in a folder keyed on the kernel sources (NUMBA_CACHE_DIR, set by
``import friction_arm``). Each function here compiles (on a fresh install,
or after a change to ``model/`` or ``sim/``) or loads one group of kernels,
so that a process pays for them before its work starts rather than in the
middle of it (a node before its loop, a sweep before its workers start), and
only for what it runs:

- :func:`warm_up_loop`: the closed loop (simulation with and without the
  Jacobian, shooting, continuation; the analyzer node);
- :func:`warm_up_arm`: the arm alone over one sample (the plant node's
  stepper, the switch law's and LuGre's) and the friction law (the
  controller's compensation);
- :func:`warm_up_replay`: recorded commands replayed through the arm (the
  gap workflow);
- :func:`warm_up`: all of them.

Later calls in the same process cost nothing. ``benchmarks/cold_start.py``
measures what each kernel costs on a fresh install.
"""

from __future__ import annotations

import functools


@functools.cache
def warm_up_loop() -> None:
    """Compile or load the closed loop's kernels: its flow (with or without Phi), its field."""
    import numpy as np

    from ..model import loop
    from ..model.spec import ModelSpec
    from .hybrid import flow

    spec = ModelSpec()
    xi = np.array([0.1, 0.0, 0.0, 0.0])
    flow(spec, xi, 1e-3)
    loop.field(loop.mode_at(0.0, xi, spec.kernel_parameters), 0.0, xi,
               spec.kernel_parameters, np.empty(4))


@functools.cache
def warm_up_arm() -> None:
    """Compile or load the arm's sample steppers (switch law, LuGre) and the friction law."""
    from ..model import friction
    from ..model.spec import ModelSpec
    from .sampled import LugreStepper, PlantStepper

    spec = ModelSpec()
    PlantStepper(spec).step(0.1, 1e-4)
    LugreStepper(spec.replace(bristle_stiffness=1e3)).step(0.1, 1e-4)
    friction.switch_friction(0.0, 0.0, spec.arm.as_array(), 0)


@functools.cache
def warm_up_replay() -> None:
    """Compile or load the replay of recorded commands and the bristles' deflection of data."""
    import numpy as np

    from ..model import lugre
    from ..model.spec import ModelSpec
    from .replay import replay

    warm_up_arm()
    replay(ModelSpec(), [0.1], 1e-4, [0], [[0.0, 0.0]], [1])
    bristles = ModelSpec().replace(bristle_stiffness=1e3)
    lugre.deflection_along(np.zeros(2), np.ones(2), 1e-4, bristles.kernel_parameters,
                           np.empty(2))


def warm_up() -> None:
    """Compile or load every kernel of the package (once per process)."""
    warm_up_loop()
    warm_up_arm()
    warm_up_replay()
