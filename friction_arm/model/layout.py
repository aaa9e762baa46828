"""
The compiled kernels' parameter vector: one layout for the arm, its effects and the controller.

Every kernel (the arm alone in :mod:`~friction_arm.model.plant`, the closed
loop in :mod:`~friction_arm.model.loop`, the effects in
:mod:`~friction_arm.model.effects`) reads one float64 vector ``p`` of
``SIZE`` entries, laid out here and filled by :func:`pack` from a
:class:`~friction_arm.model.spec.ModelSpec`:

    ARM + (J, D, FC, FS, VS, ETA)      the true arm (offsets from model.friction)
    EFFECTS ... EFFECTS + EFFECT_SLOTS the physical effects acting in the flow
                                       (their slots are named in model.effects)
    DESIGN + (J, D, FC, FS, VS, ETA)   the model the controller was designed with:
                                       its compensation and its observer
    COMPENSATE                         1.0: switch-law compensation, 0.0: none
    U                                  the arm alone: the torque held over a sample
    N1, N2, L1, L2                     the closed loop: controller and observer gains
    REF_T, REF_C0 ... REF_C3           the closed loop's reference over one piece of it:
                                       y_d(t) = c0 + c1 s + c2 s^2 + c3 s^3 [rad] with
                                       s = t - REF_T [s] (model.reference)

The arm's kernel reads ARM, EFFECTS and U; the loop's reads all but U. All
effect slots are zero when an effect is off, which leaves every result
exactly what it is without effects. :func:`pack` holds the model's set point
(REF_C0, the rest zero); a moving reference is written piece by piece by
:func:`friction_arm.sim.hybrid.simulate` into a copy.
"""

from __future__ import annotations

import numpy as np

from .friction import ETA, J

ARM = 0
BLOCK = ETA - J + 1                  # entries of one parameter block
EFFECTS = ARM + BLOCK
EFFECT_SLOTS = 16                    # room for the effects acting in the flow
DESIGN = EFFECTS + EFFECT_SLOTS
COMPENSATE = DESIGN + BLOCK
U = COMPENSATE + 1
N1, N2, L1, L2 = range(U + 1, U + 5)
REF_T, REF_C0, REF_C1, REF_C2, REF_C3 = range(L2 + 1, L2 + 6)
SIZE = REF_C3 + 1


def pack(spec) -> np.ndarray:
    """Return the parameter vector (SIZE,) of ModelSpec ``spec`` (the held torque U zero)."""
    p = np.zeros(SIZE)
    p[ARM:ARM + BLOCK] = spec.arm.as_array()
    p[EFFECTS:EFFECTS + EFFECT_SLOTS] = spec.effects.kernel_entries()
    p[DESIGN:DESIGN + BLOCK] = spec.controller_model.as_array()
    p[COMPENSATE] = 1.0 if spec.compensation == 'switch' else 0.0
    p[N1:L2 + 1] = spec.gains.as_array()
    p[REF_C0] = spec.setpoint
    return p


def with_piece(p: np.ndarray, t_ref: float, coefficients) -> np.ndarray:
    """Return a copy of ``p`` whose reference is the piece c0 ... c3 (4,) about t_ref [s]."""
    out = p.copy()
    out[REF_T] = t_ref
    out[REF_C0:REF_C3 + 1] = coefficients
    return out
