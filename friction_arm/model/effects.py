"""
Physical effects of the true arm beyond the switch model: the one place they live.

Each effect is one field of :class:`Effects` (its default is the study's
arm: the effect off, or for a setting such as the encoder's quantum the
rig's value) and, if it acts inside a sample, its slot in the kernels'
parameter vector and its term in the kernel functions below. Everything that
integrates the arm uses these functions: the plant node's exact sampled arm,
the closed-loop simulator and the shooting method. How each one enters:

- ``torque_offset`` [N m]: added to every commanded torque (an amplifier
  offset, or a constant load). The arm sees u + offset.
- ``gravity`` [N m], ``gravity_angle`` [rad]: an unbalanced arm, torque
  -gravity * sin(x1 + gravity_angle) (with angle 0, x1 = 0 hangs down; the
  heavy side at another angle of the encoder is the angle).
- ``cogging_amplitude`` [N m], ``cogging_period`` [rad], ``cogging_phase``
  [rad]: the motor's cogging, torque cogging_amplitude * sin(2 pi x1 /
  cogging_period + cogging_phase).
- ``coulomb_negative`` [N m], ``static_negative`` [N m]: asymmetric
  friction; for negative velocity the Coulomb level is Fc + coulomb_negative
  and the static (break-away) level Fs + static_negative, the Stribeck curve
  joining them with its shape.
- ``friction_ripple`` [-], ``friction_ripple_period`` [rad]: friction that
  depends on the angle (a bearing or seal that binds over a turn), with
  ``friction_ripple_phase`` [rad]: the Coulomb and static levels are scaled
  by 1 + friction_ripple * sin(2 pi x1 / friction_ripple_period +
  friction_ripple_phase). The stick band moves with the angle.

- ``stribeck_exponent`` [-]: the shape of the arm's Stribeck curve,
  g(v) = Fc + (Fs - Fc) exp(-|v/vs|^delta); the switch model has delta = 2.
- ``torque_delay`` [samples]: the actuator applies the command of that many
  samples ago (a delay of whole samples).
- ``transport_latency`` [s], ``latency_jitter`` [s]: the command answering
  a sample acts that long after the sample (a fraction of a sample, or
  more: a controller or a bus slower than the model assumes), its latency
  drawn per sample with that standard deviation (clipped at 0, from a
  generator seeded with ``seed``); a command overtaken by a later one never
  acts, as a realtime plant drops it. Over the sample period the arm is
  under the command before it until it acts.
- ``torque_saturation`` [N m]: the actuator delivers at most this much torque
  (the command is clipped to +-torque_saturation before the offset is added;
  inf: no limit).
- ``bristle_stiffness`` [N m/rad], ``bristle_damping_ratio`` [-]: frictional
  memory. With a stiffness sigma0 > 0 the arm's friction is the LuGre model
  (:mod:`friction_arm.model.lugre`): the contact deflects like a spring
  before it breaks away (presliding) and its friction lags the velocity. Its
  steady sliding is the switch law's curve with the effects above.
- ``encoder_noise`` [rad]: white Gaussian noise (standard deviation) on the
  measured angle before quantisation, drawn from a generator seeded with
  ``seed`` so that runs repeat.
- ``encoder_resolution`` [rad]: the encoder's quantum; the measured angle is
  rounded to a multiple of it (0: not quantised). Its default is the rig's
  encoder, ENCODER_RESOLUTION = 3.84e-5 rad; another value is the effect.

The three phases (one convention: a phase is added to the sine's argument)
are 0 by default, which is the effect as it was without one; a phase needs
its amplitude. A fit reports an amplitude with its sign and its phase in
[-pi/2, pi/2) (:func:`canonical_phase`: the same torque).

The ones listed before ``torque_delay`` act in the flow (kind ``"flow"``):
they are part of the exact hybrid integration, in the plant and in the
closed loop alike. Delay, latency, saturation, LuGre friction and noise act
on the sampled loop only (kind
``"sample"``): :class:`friction_arm.sim.sampled.SampledArm` applies them (in
the plant node, the sampled-loop simulation and the replay of recorded
commands), and the continuous-time loop of the switch law, with its
switching surfaces and saltation matrices, cannot represent them. So does
the encoder's quantisation: the continuous-time loop measures the angle
exactly, which at the rig's resolution changes nothing the study reports.

Kernel functions read ``p``, the vector of :mod:`friction_arm.model.layout`;
with every slot zero they return exactly zero, so results without effects
are bit for bit those of the switch model alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
import math

import numpy as np

from . import friction
from .jit import jitable
from .layout import ARM, EFFECT_SLOTS, EFFECTS
from .params import ArmParams, ENCODER_RESOLUTION, from_mapping, ModelError

# slots of the effects that act in the flow
OFFSET, GRAVITY, COG_AMP, COG_K, FC_NEG, DELTA, FS_NEG, RIP_AMP, RIP_K = range(
    EFFECTS, EFFECTS + 9)
# slots of LuGre friction (model.lugre), read by the sampled arm's own stepper only
SIGMA0, ZETA = RIP_K + 1, RIP_K + 2
# the phases of the effects that depend on the angle (flow)
GRAVITY_ANGLE, COG_PHASE, RIP_PHASE = range(ZETA + 1, ZETA + 4)
assert RIP_PHASE < EFFECTS + EFFECT_SLOTS
SYMMETRY_TOL = 1e-12    # |sin| of an angle this small: the effect is odd about it
# each phase and the amplitude it needs
PHASES = {'gravity_angle': 'gravity', 'cogging_phase': 'cogging_amplitude',
          'friction_ripple_phase': 'friction_ripple'}


def _effect(default, kind: str, unit: str, what: str, off: bool = True):
    """Return a field of Effects; ``off``: its default turns the effect off (else: a setting)."""
    return field(default=default, metadata={'kind': kind, 'unit': unit, 'what': what, 'off': off})


@dataclass(frozen=True)
class Effects:
    """The physical effects of the true arm (see the module docstring); by default the study's."""

    torque_offset: float = _effect(0.0, 'flow', 'N m', 'constant torque added to the command')
    torque_delay: int = _effect(0, 'sample', 'samples', 'samples between command and actuator')
    transport_latency: float = _effect(0.0, 'sample', 's',
                                       'time from a sample to its command acting')
    latency_jitter: float = _effect(0.0, 'sample', 's',
                                    'standard deviation of the latency from sample to sample')
    torque_saturation: float = _effect(math.inf, 'sample', 'N m',
                                       'largest torque the actuator delivers')
    gravity: float = _effect(0.0, 'flow', 'N m',
                             'unbalance torque -gravity sin(x1 + gravity_angle)')
    gravity_angle: float = _effect(0.0, 'flow', 'rad', 'angle of the unbalance')
    cogging_amplitude: float = _effect(0.0, 'flow', 'N m', 'cogging torque amplitude')
    cogging_period: float = _effect(0.0, 'flow', 'rad', 'angle of one cogging period')
    cogging_phase: float = _effect(0.0, 'flow', 'rad', 'phase of the cogging torque')
    coulomb_negative: float = _effect(0.0, 'flow', 'N m',
                                      'extra Coulomb level for negative velocity')
    static_negative: float = _effect(0.0, 'flow', 'N m',
                                     'extra static level for negative velocity')
    friction_ripple: float = _effect(0.0, 'flow', '',
                                     'relative change of the friction levels over the angle')
    friction_ripple_period: float = _effect(0.0, 'flow', 'rad',
                                            'angle of one period of the friction ripple')
    friction_ripple_phase: float = _effect(0.0, 'flow', 'rad',
                                           'phase of the friction ripple')
    stribeck_exponent: float = _effect(2.0, 'flow', '', 'shape exponent of the Stribeck curve')
    bristle_stiffness: float = _effect(0.0, 'sample', 'N m/rad',
                                       'LuGre friction: stiffness sigma0 of the bristles')
    bristle_damping_ratio: float = _effect(1.0, 'sample', '',
                                           'LuGre friction: damping ratio of the arm on its '
                                           'bristles', off=False)
    encoder_noise: float = _effect(0.0, 'sample', 'rad', 'standard deviation of encoder noise')
    seed: int = _effect(0, 'sample', '', 'seed of the encoder noise', off=False)
    encoder_resolution: float = _effect(ENCODER_RESOLUTION, 'sample', 'rad',
                                        'quantum of the measured angle (0: not quantised)',
                                        off=False)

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
        for name in ('transport_latency', 'latency_jitter'):
            if getattr(self, name) < 0:
                raise ModelError(f'{name} must be >= 0 s, got {getattr(self, name)}')
        if not self.torque_saturation > 0:
            raise ModelError(f'torque_saturation must be positive (inf: none), got '
                             f'{self.torque_saturation}')
        if self.encoder_noise < 0:
            raise ModelError(f'encoder_noise must be >= 0, got {self.encoder_noise}')
        if self.encoder_resolution < 0:
            raise ModelError(f'encoder_resolution must be >= 0 rad (0: not quantised), got '
                             f'{self.encoder_resolution}')
        if self.cogging_period < 0:
            raise ModelError(f'cogging_period must be >= 0, got {self.cogging_period}')
        if self.cogging_amplitude != 0 and self.cogging_period == 0:
            raise ModelError('cogging_amplitude needs a positive cogging_period [rad]')
        if self.friction_ripple_period < 0:
            raise ModelError(f'friction_ripple_period must be >= 0, got '
                             f'{self.friction_ripple_period}')
        if self.friction_ripple != 0 and self.friction_ripple_period == 0:
            raise ModelError('friction_ripple needs a positive friction_ripple_period [rad]')
        for phase, amplitude in PHASES.items():
            if getattr(self, phase) != 0 and getattr(self, amplitude) == 0:
                raise ModelError(f'{phase} needs a nonzero {amplitude}')
        if not abs(self.friction_ripple) < 1:
            raise ModelError(f'friction_ripple must lie in (-1, 1) (the levels stay positive), '
                             f'got {self.friction_ripple}')
        if self.bristle_stiffness < 0:
            raise ModelError(f'bristle_stiffness must be >= 0 (0: the switch law), got '
                             f'{self.bristle_stiffness}')
        if not self.bristle_damping_ratio > 0:
            raise ModelError(f'bristle_damping_ratio must be positive, got '
                             f'{self.bristle_damping_ratio}')
        if self.bristle_damping_ratio != 1.0 and self.bristle_stiffness == 0:
            raise ModelError('bristle_damping_ratio needs a positive bristle_stiffness [N m/rad]')
        if not self.stribeck_exponent > 0:
            raise ModelError(f'stribeck_exponent must be positive, got {self.stribeck_exponent}')

    @classmethod
    def description(cls, name: str) -> str:
        """Return what effect parameter ``name`` is, with its unit and its off or default value."""
        f = cls.__dataclass_fields__[name]
        unit = f' [{f.metadata["unit"]}]' if f.metadata['unit'] else ''
        default = 'off' if f.metadata['off'] else 'default'
        return f"{f.metadata['what']}{unit} ({default}: {f.default})"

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

    def depends_on_angle(self) -> bool:
        """Whether an effect torque or friction level depends on the angle x1."""
        return self.gravity != 0 or self.cogging_amplitude != 0 or self.friction_ripple != 0

    def odd_about(self, angle: float) -> bool:
        """
        Whether the effects keep the loop odd-symmetric about ``angle`` [rad].

        They do when none adds a torque or friction that differs by direction
        (offset, negative-side levels) and the angle-dependent ones are odd
        (the torques) or even (the ripple's factor) about it: an unbalance
        hanging straight down or up there, cogging and ripple at a phase that
        makes them so (to SYMMETRY_TOL). The Stribeck exponent keeps it.
        """
        if self.torque_offset or self.coulomb_negative or self.static_negative:
            return False
        odd = [math.sin(angle + self.gravity_angle) if self.gravity else 0.0,
               math.sin(_wavenumber(self.cogging_period) * angle + self.cogging_phase)
               if self.cogging_amplitude else 0.0,
               math.cos(_wavenumber(self.friction_ripple_period) * angle
                        + self.friction_ripple_phase) if self.friction_ripple else 0.0]
        return all(abs(v) <= SYMMETRY_TOL for v in odd)

    def sampled_only(self) -> list[str]:
        """
        Names of the effects that are on and that only the sampled loop represents.

        Those of kind ``"sample"``, less an exact encoder (encoder_resolution 0):
        the continuous-time loop measures the angle exactly.
        """
        kinds = {f.name: f.metadata['kind'] for f in fields(self)}
        return [name for name in self.active() if kinds[name] == 'sample'
                and not (name == 'encoder_resolution' and self.encoder_resolution == 0)]

    def check(self, params: ArmParams) -> None:
        """Raise ModelError if the effects do not fit the arm ``params``."""
        fc = params.Fc + self.coulomb_negative
        fs = params.Fs + self.static_negative
        if not 0 < fc <= fs:
            raise ModelError(f'coulomb_negative {self.coulomb_negative} and static_negative '
                             f'{self.static_negative} give negative-side levels Fc = {fc:g}, '
                             f'Fs = {fs:g}; they need 0 < Fc <= Fs')

    def kernel_entries(self) -> np.ndarray:
        """Return the effect slots of the kernel vector, (EFFECT_SLOTS,), zero where off."""
        out = np.zeros(EFFECT_SLOTS)
        out[np.array([OFFSET, GRAVITY, COG_AMP, COG_K, FC_NEG, DELTA, FS_NEG, RIP_AMP, RIP_K,
                      SIGMA0, ZETA, GRAVITY_ANGLE, COG_PHASE, RIP_PHASE]) - EFFECTS] = (
            self.torque_offset, self.gravity, self.cogging_amplitude,
            _wavenumber(self.cogging_period), self.coulomb_negative,
            self.stribeck_exponent - 2.0, self.static_negative, self.friction_ripple,
            _wavenumber(self.friction_ripple_period), self.bristle_stiffness,
            self.bristle_damping_ratio if self.bristle_stiffness > 0 else 0.0,
            self.gravity_angle, self.cogging_phase, self.friction_ripple_phase)
        return out


def canonical_phase(amplitude: float, phase: float) -> tuple[float, float]:
    """
    Return (amplitude, phase [rad]) of the same a sin(. + phase), the phase in [-pi/2, pi/2).

    a sin(s + phase) = -a sin(s + phase - pi): the sign of the amplitude
    carries the half turn.
    """
    turns = math.floor((phase + math.pi / 2) / math.pi)
    return (-amplitude if turns % 2 else amplitude), phase - turns * math.pi


def _wavenumber(period: float) -> float:
    """2 pi / period [1/rad], 0 for no period."""
    return 2.0 * math.pi / period if period > 0 else 0.0


@jitable
def any_on(p) -> bool:
    """Whether any effect slot of p is nonzero (if not, every effect term below is zero)."""
    for i in range(EFFECTS, EFFECTS + EFFECT_SLOTS):
        if p[i] != 0.0:
            return True
    return False


@jitable
def torque(x1, u, p):
    """Return w [N m], the command u plus the torques of the effects at angle x1 [rad]."""
    w = u
    if p[OFFSET] != 0.0:
        w += p[OFFSET]
    if p[GRAVITY] != 0.0:
        w -= p[GRAVITY] * math.sin(x1 + p[GRAVITY_ANGLE])
    if p[COG_AMP] != 0.0:
        w += p[COG_AMP] * math.sin(p[COG_K] * x1 + p[COG_PHASE])
    return w


@jitable
def torque_slope(x1, p):
    """dw/dx1 [N m/rad] of :func:`torque`."""
    return (-p[GRAVITY] * math.cos(x1 + p[GRAVITY_ANGLE])
            + p[COG_AMP] * p[COG_K] * math.cos(p[COG_K] * x1 + p[COG_PHASE]))


@jitable
def moves_with_angle(p) -> bool:
    """Whether any effect torque or friction level depends on the angle."""
    return p[GRAVITY] != 0.0 or p[COG_AMP] != 0.0 or p[RIP_AMP] != 0.0


@jitable
def ripple(x1, p):
    """(m, dm/dx1 [1/rad]): the factor on the friction levels at angle x1 [rad], 1 without."""
    if p[RIP_AMP] == 0.0:
        return 1.0, 0.0
    angle = p[RIP_K] * x1 + p[RIP_PHASE]
    return 1.0 + p[RIP_AMP] * math.sin(angle), p[RIP_AMP] * p[RIP_K] * math.cos(angle)


@jitable
def levels(s, p):
    """(Coulomb, static) level [N m] of the arm for slip direction s (+1.0 or -1.0), no ripple."""
    if s < 0.0:
        return p[ARM + friction.FC] + p[FC_NEG], p[ARM + friction.FS] + p[FS_NEG]
    return p[ARM + friction.FC], p[ARM + friction.FS]


@jitable
def static_levels(x1, p):
    """
    (Fs+, Fs-, dFs+/dx1, dFs-/dx1): the break-away levels [N m] at angle x1, both positive.

    The stick band of the arm is -Fs- <= w <= Fs+.
    """
    m, dm = ripple(x1, p)
    fs_pos, fs_neg = p[ARM + friction.FS], levels(-1.0, p)[1]
    return m * fs_pos, m * fs_neg, dm * fs_pos, dm * fs_neg


@jitable
def changes_statics(p) -> bool:
    """Whether any effect moves the arm's stick band away from +-Fs."""
    return p[FS_NEG] != 0.0 or p[RIP_AMP] != 0.0


@jitable
def changes_friction(p) -> bool:
    """Whether any effect changes the arm's friction law."""
    return p[FC_NEG] != 0.0 or p[DELTA] != 0.0 or changes_statics(p)


@jitable
def curve(x1, speed, s, p):
    """
    (g [N m], dg/dspeed, dg/dx1): the arm's friction sliding at ``speed`` = |x2| in direction s.

    g = m(x1) (fc + (fs - fc) exp(-(speed/vs)^delta)) with the levels of
    direction s (+1.0 or -1.0, :func:`levels`), the Stribeck exponent delta
    (slot: delta - 2) and the ripple m(x1).
    """
    m, dm = ripple(x1, p)
    fc, fs = levels(s, p)
    vs, delta = p[ARM + friction.VS], 2.0 + p[DELTA]
    a = speed / vs
    e = math.exp(-(a * a if delta == 2.0 else a ** delta))
    g = fc + (fs - fc) * e
    return m * g, -m * (fs - fc) * delta * a ** (delta - 1.0) * e / vs, dm * g


@jitable
def arm_friction(mode, x1, x2, w, p):
    """
    (f [N m], df/dx2, df/dw, df/dx1) of the arm's friction in branch ``mode``, with effects.

    The switch law with the levels per direction (:func:`levels`), the Stribeck
    exponent and the ripple m(x1): in slip f = s g(x1, |x2|) (:func:`curve`),
    s = sign(x2); in break-away f = s m fs; in stick f = w.
    """
    if mode == friction.STICK:
        return w, 0.0, 1.0, 0.0
    s = 1.0 if mode == friction.SLIP_POS or mode == friction.BREAK_POS else -1.0
    if mode == friction.BREAK_POS or mode == friction.BREAK_NEG:
        g, _, dg_dx1 = curve(x1, 0.0, s, p)
        return s * g, 0.0, 0.0, s * dg_dx1
    g, dg_dspeed, dg_dx1 = curve(x1, abs(x2), s, p)
    return s * g, dg_dspeed, 0.0, s * dg_dx1     # s sign(x2) = 1 where the branch holds
