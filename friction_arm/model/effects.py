"""Physical effects of the true arm beyond the model: all off by default.

The plant node can add them to the arm it simulates, so that a bag shows the
kind of mismatch between rig and model that the gap workflow has to find.
How each one enters:

- ``torque_offset`` [N m]: added to every commanded torque (an amplifier
  offset, or a constant load). The arm sees u + offset.
- ``torque_delay`` [samples]: the actuator applies the command of that many
  samples ago (transport delay).
- ``gravity`` [N m]: an unbalanced arm, torque -gravity * sin(x1) (x1 = 0
  hanging down).
- ``cogging_amplitude`` [N m], ``cogging_period`` [rad]: the motor's cogging,
  torque cogging_amplitude * sin(2 pi x1 / cogging_period).
- ``coulomb_negative`` [N m]: asymmetric friction; the Coulomb level for
  negative velocity is Fc + coulomb_negative (the Stribeck curve keeps its
  static level Fs and its shape).
- ``encoder_noise`` [rad]: white Gaussian noise (standard deviation) on the
  measured angle before quantisation, drawn from a generator seeded with
  ``seed`` so that runs repeat.

Offset, delay and noise act at the sample level (the plant node applies
them). Gravity, cogging and the asymmetry act inside a sample and so are part
of the exact hybrid integration: they are extra entries of the plant kernel's
parameter array (:func:`kernel_entries`, read by :mod:`friction_arm.model.plant`),
all zero when off, which leaves the kernel's results unchanged. Encoder
quantisation is not an effect: the plant node's ``encoder_resolution`` does it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from .params import ArmParams, ModelError, from_mapping


@dataclass(frozen=True)
class Effects:
    torque_offset: float = 0.0
    torque_delay: int = 0
    gravity: float = 0.0
    cogging_amplitude: float = 0.0
    cogging_period: float = 0.0
    coulomb_negative: float = 0.0
    encoder_noise: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("int", int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                if not isinstance(value, int) or isinstance(value, bool):
                    raise ModelError(f"effect {f.name} must be an integer, got {value!r}")
            else:
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise ModelError(f"effect {f.name} must be a number, got {value!r}") from None
                if not math.isfinite(value):
                    raise ModelError(f"effect {f.name} must be finite, got {value}")
            object.__setattr__(self, f.name, value)
        if self.torque_delay < 0:
            raise ModelError(f"torque_delay must be >= 0 samples, got {self.torque_delay}")
        if self.encoder_noise < 0:
            raise ModelError(f"encoder_noise must be >= 0, got {self.encoder_noise}")
        if self.cogging_period < 0:
            raise ModelError(f"cogging_period must be >= 0, got {self.cogging_period}")
        if self.cogging_amplitude != 0 and self.cogging_period == 0:
            raise ModelError("cogging_amplitude needs a positive cogging_period [rad]")

    @classmethod
    def from_mapping(cls, mapping) -> "Effects":
        """From a dict such as the ``effects`` block of a config; unknown keys fail."""
        return from_mapping(cls, mapping, "effects", "plant effect(s)")

    def as_dict(self) -> dict:
        return asdict(self)

    def active(self) -> list[str]:
        """Names of the effects that are on."""
        off = Effects()
        return [f.name for f in fields(self)
                if f.name != "seed" and getattr(self, f.name) != getattr(off, f.name)]

    def check(self, params: ArmParams) -> None:
        """Raise ModelError if the effects do not fit the arm ``params``."""
        fc = params.Fc + self.coulomb_negative
        if not 0 < fc <= params.Fs:
            raise ModelError(f"coulomb_negative {self.coulomb_negative} gives a negative-side "
                             f"Coulomb level {fc:g}; it must lie in (0, Fs = {params.Fs:g}]")

    def kernel_entries(self) -> np.ndarray:
        """[gravity, cogging amplitude, cogging wavenumber 2 pi/period, coulomb_negative]."""
        k = 2.0 * math.pi / self.cogging_period if self.cogging_period > 0 else 0.0
        return np.array([self.gravity, self.cogging_amplitude, k, self.coulomb_negative])

    @property
    def in_kernel(self) -> bool:
        """Whether any effect acts inside a sample (needs the extended plant kernel)."""
        return bool(np.any(self.kernel_entries()[[0, 1, 3]] != 0))


NO_EFFECTS = Effects()
