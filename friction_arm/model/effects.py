"""
Physical effects of the true arm beyond the switch model: the one place they live.

Each effect is one field of :class:`Effects` (off at its default) and, if it
acts inside a sample, its slot in the kernels' parameter vector and its term
in the kernel functions below. Everything that integrates the arm uses these
functions: the plant node's exact sampled arm, the closed-loop simulator and
the shooting method. How each one enters:

- ``torque_offset`` [N m]: added to every commanded torque (an amplifier
  offset, or a constant load). The arm sees u + offset.
- ``gravity`` [N m]: an unbalanced arm, torque -gravity * sin(x1) (x1 = 0
  hanging down).
- ``cogging_amplitude`` [N m], ``cogging_period`` [rad]: the motor's cogging,
  torque cogging_amplitude * sin(2 pi x1 / cogging_period).
- ``coulomb_negative`` [N m]: asymmetric friction; the Coulomb level for
  negative velocity is Fc + coulomb_negative (the Stribeck curve keeps its
  static level Fs and its shape).
- ``stribeck_exponent`` [-]: the shape of the arm's Stribeck curve,
  g(v) = Fc + (Fs - Fc) exp(-|v/vs|^delta); the switch model has delta = 2.
- ``torque_delay`` [samples]: the actuator applies the command of that many
  samples ago (transport delay).
- ``torque_saturation`` [N m]: the actuator delivers at most this much torque
  (the command is clipped to +-torque_saturation before the offset is added;
  inf: no limit).
- ``encoder_noise`` [rad]: white Gaussian noise (standard deviation) on the
  measured angle before quantisation, drawn from a generator seeded with
  ``seed`` so that runs repeat.

The first five act in the flow (kind ``"flow"``): they are part of the exact
hybrid integration, in the plant and in the closed loop alike. Delay,
saturation and noise act on the sampled loop only (kind ``"sample"``):
:class:`friction_arm.sim.sampled.SampledArm` applies them (in the plant node
and in the sampled-loop simulation), and the continuous-time loop cannot
represent them. Encoder quantisation is the sampled arm's ``resolution`` (the
plant node's ``encoder_resolution``).

Kernel functions read ``p``, the vector of :mod:`friction_arm.model.layout`;
with every slot zero they return exactly zero, so results without effects
are bit for bit those of the switch model alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
import math

from numba import njit
import numpy as np

from . import friction
from .layout import ARM, EFFECT_SLOTS, EFFECTS
from .params import ArmParams, from_mapping, ModelError

# slots of the effects that act in the flow
OFFSET, GRAVITY, COG_AMP, COG_K, FC_NEG, DELTA = range(EFFECTS, EFFECTS + 6)
assert DELTA < EFFECTS + EFFECT_SLOTS


def _effect(default, kind: str, unit: str, what: str):
    return field(default=default, metadata={'kind': kind, 'unit': unit, 'what': what})


@dataclass(frozen=True)
class Effects:
    """The physical effects of the true arm (see the module docstring); all off by default."""

    torque_offset: float = _effect(0.0, 'flow', 'N m', 'constant torque added to the command')
    torque_delay: int = _effect(0, 'sample', 'samples', 'samples between command and actuator')
    torque_saturation: float = _effect(math.inf, 'sample', 'N m',
                                       'largest torque the actuator delivers')
    gravity: float = _effect(0.0, 'flow', 'N m', 'unbalance torque -gravity sin(x1)')
    cogging_amplitude: float = _effect(0.0, 'flow', 'N m', 'cogging torque amplitude')
    cogging_period: float = _effect(0.0, 'flow', 'rad', 'angle of one cogging period')
    coulomb_negative: float = _effect(0.0, 'flow', 'N m',
                                      'extra Coulomb level for negative velocity')
    stribeck_exponent: float = _effect(2.0, 'flow', '', 'shape exponent of the Stribeck curve')
    encoder_noise: float = _effect(0.0, 'sample', 'rad', 'standard deviation of encoder noise')
    seed: int = _effect(0, 'sample', '', 'seed of the encoder noise')

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ('int', int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                if not isinstance(value, int) or isinstance(value, bool):
                    raise ModelError(f'effect {f.name} must be an integer, got {value!r}')
            else:
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise ModelError(f'effect {f.name} must be a number, got {value!r}') from None
                if not (math.isfinite(value) or f.name == 'torque_saturation' and value > 0):
                    raise ModelError(f'effect {f.name} must be finite, got {value}')
            object.__setattr__(self, f.name, value)
        if self.torque_delay < 0:
            raise ModelError(f'torque_delay must be >= 0 samples, got {self.torque_delay}')
        if not self.torque_saturation > 0:
            raise ModelError(f'torque_saturation must be positive (inf: none), got '
                             f'{self.torque_saturation}')
        if self.encoder_noise < 0:
            raise ModelError(f'encoder_noise must be >= 0, got {self.encoder_noise}')
        if self.cogging_period < 0:
            raise ModelError(f'cogging_period must be >= 0, got {self.cogging_period}')
        if self.cogging_amplitude != 0 and self.cogging_period == 0:
            raise ModelError('cogging_amplitude needs a positive cogging_period [rad]')
        if not self.stribeck_exponent > 0:
            raise ModelError(f'stribeck_exponent must be positive, got {self.stribeck_exponent}')

    @classmethod
    def description(cls, name: str) -> str:
        """Return what effect parameter ``name`` is, with its unit and its off value."""
        f = cls.__dataclass_fields__[name]
        unit = f' [{f.metadata["unit"]}]' if f.metadata['unit'] else ''
        return f"{f.metadata['what']}{unit} (off: {f.default})"

    @classmethod
    def from_mapping(cls, mapping) -> 'Effects':
        """From a dict such as the ``effects`` block of a config; unknown keys fail."""
        return from_mapping(cls, mapping, 'effects', 'effect(s)')

    def as_dict(self) -> dict:
        return asdict(self)

    def active(self) -> list[str]:
        """Names of the effects that are on."""
        off = Effects()
        return [f.name for f in fields(self)
                if f.name != 'seed' and getattr(self, f.name) != getattr(off, f.name)]

    def active_of_kind(self, kind: str) -> list[str]:
        """Names of the effects that are on and act in the ``"flow"`` or per ``"sample"``."""
        kinds = {f.name: f.metadata['kind'] for f in fields(self)}
        return [name for name in self.active() if kinds[name] == kind]

    def check(self, params: ArmParams) -> None:
        """Raise ModelError if the effects do not fit the arm ``params``."""
        fc = params.Fc + self.coulomb_negative
        if not 0 < fc <= params.Fs:
            raise ModelError(f'coulomb_negative {self.coulomb_negative} gives a negative-side '
                             f'Coulomb level {fc:g}; it must lie in (0, Fs = {params.Fs:g}]')

    def kernel_entries(self) -> np.ndarray:
        """Return the effect slots of the kernel vector, (EFFECT_SLOTS,), zero where off."""
        k = 2.0 * math.pi / self.cogging_period if self.cogging_period > 0 else 0.0
        out = np.zeros(EFFECT_SLOTS)
        out[np.array([OFFSET, GRAVITY, COG_AMP, COG_K, FC_NEG, DELTA]) - EFFECTS] = (
            self.torque_offset, self.gravity, self.cogging_amplitude, k, self.coulomb_negative,
            self.stribeck_exponent - 2.0)
        return out


@njit(cache=True, inline='always')
def torque(x1, u, p):
    """Return w [N m], the command u plus the torques of the effects at angle x1 [rad]."""
    w = u
    if p[OFFSET] != 0.0:
        w += p[OFFSET]
    if p[GRAVITY] != 0.0:
        w -= p[GRAVITY] * math.sin(x1)
    if p[COG_AMP] != 0.0:
        w += p[COG_AMP] * math.sin(p[COG_K] * x1)
    return w


@njit(cache=True, inline='always')
def torque_slope(x1, p):
    """dw/dx1 [N m/rad] of :func:`torque`."""
    return -p[GRAVITY] * math.cos(x1) + p[COG_AMP] * p[COG_K] * math.cos(p[COG_K] * x1)


@njit(cache=True, inline='always')
def moves_with_angle(p) -> bool:
    """Whether any effect torque depends on the angle."""
    return p[GRAVITY] != 0.0 or p[COG_AMP] != 0.0


@njit(cache=True, inline='always')
def friction_change(mode, x2, p):
    """
    (extra friction [N m], its slope d/dx2) of the arm in friction branch ``mode``.

    The arm slips with s (fc + (Fs - fc) exp(-|v/vs|^delta)), s = sign(v): the
    asymmetric Coulomb level fc = Fc + coulomb_negative for negative velocity,
    and the Stribeck exponent delta (slot: delta - 2), each added as its
    difference to the switch law's curve.
    """
    extra = slope = 0.0
    vs = p[ARM + friction.VS]
    if mode == friction.SLIP_NEG and p[FC_NEG] != 0.0:
        e = math.exp(-(x2 / vs) ** 2)
        extra, slope = -p[FC_NEG] * (1.0 - e), -p[FC_NEG] * 2.0 * x2 / vs ** 2 * e
    if p[DELTA] != 0.0 and (mode == friction.SLIP_POS or mode == friction.SLIP_NEG):
        s = 1.0 if mode == friction.SLIP_POS else -1.0
        fc = p[ARM + friction.FC] + (p[FC_NEG] if s < 0 else 0.0)
        a, delta = abs(x2) / vs, 2.0 + p[DELTA]
        e_delta, e_2 = math.exp(-a ** delta), math.exp(-a * a)
        extra += s * (p[ARM + friction.FS] - fc) * (e_delta - e_2)
        slope += (p[ARM + friction.FS] - fc) * (2.0 * a * e_2
                                                - delta * a ** (delta - 1.0) * e_delta) / vs
    return extra, slope


@njit(cache=True, inline='always')
def changes_friction(p) -> bool:
    """Whether any effect changes the arm's friction law."""
    return p[FC_NEG] != 0.0 or p[DELTA] != 0.0
