"""
One model of the loop that can be passed around and varied: :class:`ModelSpec`.

A ModelSpec is an immutable, picklable value holding everything the
simulator, the shooting method, continuation and the plant node need:

- ``arm``: the true arm's parameters (:class:`~friction_arm.model.params.ArmParams`);
- ``effects``: physical effects acting on it (:class:`~friction_arm.model.effects.Effects`);
- ``gains``: controller gain N and observer gain L;
- ``compensation``: ``"switch"`` (friction compensation on the estimate) or ``"none"``;
- ``design``: the model the controller was designed with (its compensation and
  observer), None when it is the arm's own parameters;
- ``setpoint``: the angle y_d [rad] the controller holds the arm at (the study's
  origin by default): ubar = N (xhat - x_d), x_d = (y_d, 0). Where no effect
  depends on the angle, the loop about y_d is the loop about 0 moved by y_d in
  x1 and xhat1; where one does, y_d changes what the loop does. A set point that
  moves (a trajectory) is not part of the model: it is the ``reference`` given to
  :func:`friction_arm.sim.hybrid.simulate` (:mod:`friction_arm.model.reference`).

Parameters are reached by name (:meth:`ModelSpec.value`) and varied by name
(:meth:`ModelSpec.replace`):

    J, D, Fc, Fs, vs, eta      the arm (and the controller's model with it, unless
                               ``design`` is set)
    design.J ... design.eta    the controller's model alone
    n1, n2, l1, l2             single gains
    r, alpha                   pole radius: r = sqrt(a0) of the controller poles
                               (their modulus), alpha = the observer's over r;
                               varying them scales the poles, keeping their angles
    torque_offset, gravity, ...  an effect's parameter (model.effects)
    setpoint                   the held set point y_d [rad]

The YAML form (``--model FILE``) is a mapping with ``model:`` (arm
parameters) and ``effects:``, and optionally ``gains: {N, L}``,
``compensation:``, ``design:`` and ``setpoint:``; :func:`load_model` reads it and
:meth:`ModelSpec.to_yaml` writes it. Every invalid value fails with a
ModelError of one line.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
import functools
from pathlib import Path

import numpy as np
import yaml

from . import layout
from .effects import Effects
from .gains import check_stable, controller_poles, observer_poles, pole_radius, scaled_gains
from .params import ArmParams, finite, Gains, ModelError, read_yaml, ROW1_GAINS

COMPENSATION_LAWS = ('switch', 'none')
ARM_NAMES = tuple(f.name for f in fields(ArmParams))
GAIN_NAMES = ('n1', 'n2', 'l1', 'l2')
POLE_NAMES = ('r', 'alpha')
EFFECT_NAMES = tuple(f.name for f in fields(Effects))
DESIGN_PREFIX = 'design.'
SETPOINT = 'setpoint'
PARAMETER_NAMES = (ARM_NAMES + tuple(DESIGN_PREFIX + n for n in ARM_NAMES) + GAIN_NAMES
                   + POLE_NAMES + EFFECT_NAMES + (SETPOINT,))
FILE_KEYS = ('model', 'effects', 'gains', 'compensation', 'design', SETPOINT)
# the parameters that are angles [rad]: their size is no less than ANGLE_SIZE, however
# near zero their value (a set point of 0 rad is no small set point)
ANGLE_NAMES = (SETPOINT, 'gravity_angle', 'cogging_phase', 'friction_ripple_phase')
ANGLE_SIZE = 1.0
# the parameters that move the angle an effect is odd (or even) about, and that effect's amplitude
MOVES_SYMMETRY = {SETPOINT: ('gravity', 'cogging_amplitude', 'friction_ripple'),
                  'gravity_angle': ('gravity',), 'cogging_phase': ('cogging_amplitude',),
                  'cogging_period': ('cogging_amplitude',),
                  'friction_ripple_phase': ('friction_ripple',),
                  'friction_ripple_period': ('friction_ripple',)}


@dataclass(frozen=True)
class ModelSpec:
    """The arm, its effects, the gains, the compensation and the set point (module docstring)."""

    arm: ArmParams = field(default_factory=ArmParams)
    effects: Effects = field(default_factory=Effects)
    gains: Gains = ROW1_GAINS
    compensation: str = 'switch'
    design: ArmParams | None = None
    setpoint: float = 0.0

    def __post_init__(self):
        for name, kind in (('arm', ArmParams), ('effects', Effects), ('gains', Gains)):
            if not isinstance(getattr(self, name), kind):
                raise ModelError(f'{name} must be {kind.__name__}, got '
                                 f'{type(getattr(self, name)).__name__}')
        if self.design is not None and not isinstance(self.design, ArmParams):
            raise ModelError(f'design must be ArmParams or None, got {type(self.design).__name__}')
        if self.compensation not in COMPENSATION_LAWS:
            raise ModelError(f"compensation must be one of {', '.join(COMPENSATION_LAWS)}, "
                             f'got {self.compensation!r}')
        self.effects.check(self.arm)
        check_stable(self.gains, self.controller_model)
        object.__setattr__(self, SETPOINT, finite(SETPOINT, self.setpoint))

    # ---------------------------------------------------------------- views
    @property
    def controller_model(self) -> ArmParams:
        """Return the parameters the controller was designed with (compensation and observer)."""
        return self.arm if self.design is None else self.design

    @property
    def controller_poles(self) -> tuple[float, float]:
        """(re, im) of the controller pole pair re +- im i."""
        return controller_poles(self.gains.N, self.controller_model)

    @property
    def observer_poles(self) -> tuple[float, float]:
        """(re, im) of the observer pole pair."""
        return observer_poles(self.gains.L, self.controller_model)

    @property
    def center(self) -> np.ndarray:
        """Return the rest state at the set point, [y_d, 0, y_d, 0] (4,)."""
        return np.array([self.setpoint, 0.0, self.setpoint, 0.0])

    @property
    def symmetric(self) -> bool:
        """Whether the loop is odd-symmetric about its set point (:meth:`Effects.odd_about`)."""
        return self.effects.odd_about(self.setpoint)

    def keeps_symmetry(self, name: str) -> bool:
        """
        Whether the named parameter, varied, leaves the symmetry about the set point as it is.

        Not where it moves the angle of an effect that is on (MOVES_SYMMETRY): the
        loop is then odd-symmetric at isolated values of it at most. A parameter
        that scales an effect keeps it where it is (sampled by the callers).
        """
        return not any(self.value(effect) != 0 for effect in MOVES_SYMMETRY.get(name, ()))

    def mirrored(self, xi) -> np.ndarray:
        """
        Return the mirror image of loop state(s) xi (..., 4) about the set point: 2 center - xi.

        A solution's mirror image is a solution where the loop is odd-symmetric
        about the set point (no effect breaks the symmetry).
        """
        return 2.0 * self.center - np.asarray(xi, dtype=float)

    @functools.cached_property
    def kernel_parameters(self) -> np.ndarray:
        """
        Return the compiled kernels' parameter vector (model.layout), computed once.

        Do not modify it.
        """
        return layout.pack(self)

    @functools.cached_property
    def sampled_effects(self) -> tuple[str, ...]:
        """Names of the effects that are on and act on the sampled loop only (model.effects)."""
        return tuple(self.effects.sampled_only())

    def __getstate__(self):
        state = dict(self.__dict__)
        for cached in ('kernel_parameters', 'sampled_effects'):   # recomputed where used
            state.pop(cached, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)

    # ---------------------------------------------------------------- names
    def value(self, name: str) -> float:
        """Return the value of the named parameter (see the module docstring for the names)."""
        if name in ARM_NAMES:
            return getattr(self.arm, name)
        if name.startswith(DESIGN_PREFIX) and name[len(DESIGN_PREFIX):] in ARM_NAMES:
            return getattr(self.controller_model, name[len(DESIGN_PREFIX):])
        if name in GAIN_NAMES:
            return float(self.gains.as_array()[GAIN_NAMES.index(name)])
        if name in POLE_NAMES:
            return pole_radius(self.gains, self.controller_model)[POLE_NAMES.index(name)]
        if name in EFFECT_NAMES:
            return getattr(self.effects, name)
        if name == SETPOINT:
            return self.setpoint
        raise ModelError(_unknown(name))

    def replace(self, **changes) -> 'ModelSpec':
        """
        Return this model with the named parameters changed (validated).

        See the module docstring for the names. Arm, design, gain and effect
        parameters are set first, then ``r`` and ``alpha`` scale the poles of
        the resulting gains.
        """
        unknown = [name for name in changes if name not in PARAMETER_NAMES]
        if unknown:
            raise ModelError(_unknown(unknown[0]))
        arm = {n: changes[n] for n in ARM_NAMES if n in changes}
        design = {n: changes[DESIGN_PREFIX + n] for n in ARM_NAMES if DESIGN_PREFIX + n in changes}
        gains = self.gains.as_array()
        for i, n in enumerate(GAIN_NAMES):
            if n in changes:
                gains[i] = finite(n, changes[n])
        effects = {n: changes[n] for n in EFFECT_NAMES if n in changes}
        new_arm = dataclasses.replace(self.arm, **arm) if arm else self.arm
        new_design = self.design
        if design:
            base = self.design if self.design is not None else new_arm
            new_design = dataclasses.replace(base, **design)
        spec = ModelSpec(arm=new_arm,
                         effects=dataclasses.replace(self.effects, **effects) if effects
                         else self.effects,
                         gains=Gains.from_array(gains), compensation=self.compensation,
                         design=new_design, setpoint=changes.get(SETPOINT, self.setpoint))
        if 'r' in changes or 'alpha' in changes:
            model = spec.controller_model
            r, alpha = pole_radius(spec.gains, model)
            new_r = _positive('r', changes.get('r', r))
            new_alpha = _positive('alpha', changes.get('alpha', alpha))
            spec = dataclasses.replace(spec, gains=scaled_gains(
                spec.gains, model, new_r / r, new_r * new_alpha / (r * alpha)))
        return spec

    def with_gains(self, gains: Gains) -> 'ModelSpec':
        """Return this model with other gains (validated)."""
        return dataclasses.replace(self, gains=gains)

    def parameter_scale(self, name: str) -> float:
        """
        Return a typical size of the named parameter (for finite-difference steps).

        This is its magnitude, at least ANGLE_SIZE for an angle, or, when that
        is zero, the study's value of an arm parameter, or else 1.
        """
        value = abs(self.value(name))
        if name in ANGLE_NAMES:
            return max(value, ANGLE_SIZE)
        if value > 0:
            return value
        base = name[len(DESIGN_PREFIX):] if name.startswith(DESIGN_PREFIX) else name
        return getattr(ArmParams(), base) if base in ARM_NAMES else 1.0

    # ---------------------------------------------------------------- YAML
    def as_mapping(self) -> dict:
        """Return the YAML document of this model (plain types; effects only where on)."""
        doc = {'model': self.arm.as_dict(),
               'effects': {n: getattr(self.effects, n) for n in self.effects.active()
                           + (['seed'] if self.effects.seed else [])},
               'gains': {'N': list(self.gains.N), 'L': list(self.gains.L)},
               'compensation': self.compensation}
        if self.design is not None:
            doc['design'] = self.design.as_dict()
        if self.setpoint != 0.0:
            doc[SETPOINT] = self.setpoint
        return doc

    @classmethod
    def from_mapping(cls, doc, where: str = 'model') -> 'ModelSpec':
        """From a document such as :meth:`as_mapping` writes; ModelError names what is wrong."""
        if not isinstance(doc, dict):
            raise ModelError(f'{where} must be a YAML mapping with model: and effects:')
        unknown = sorted(map(str, set(doc) - set(FILE_KEYS)))
        if unknown:
            raise ModelError(f"{where}: unknown key(s) {', '.join(unknown)} "
                             f"(known: {', '.join(FILE_KEYS)})")
        try:
            gains = doc.get('gains')
            if gains is not None:
                if not isinstance(gains, dict) or set(gains) != {'N', 'L'}:
                    raise ModelError('gains must be a mapping {N: [n1, n2], L: [l1, l2]}')
                gains = Gains(N=gains['N'], L=gains['L'])
            design = doc.get('design')
            return cls(arm=ArmParams.from_mapping(doc.get('model')),
                       effects=Effects.from_mapping(doc.get('effects')),
                       gains=gains if gains is not None else ROW1_GAINS,
                       compensation=doc.get('compensation', 'switch'),
                       design=None if design is None
                       else ArmParams.from_mapping(design, block='design'),
                       setpoint=doc.get(SETPOINT, 0.0))
        except TypeError as err:
            raise ModelError(f'{where}: {err}') from None
        except ModelError as err:
            raise ModelError(f'{where}: {err}') from None

    def to_yaml(self, path) -> Path:
        """Write :meth:`as_mapping` to ``path`` atomically; returns the path."""
        from ..files import atomic_output

        with atomic_output(path) as tmp:
            Path(tmp).write_text(yaml.safe_dump(self.as_mapping(), sort_keys=False))
        return Path(path)


def read_model_file(path) -> tuple[ModelSpec, dict]:
    """
    Read a YAML model file as (ModelSpec, the document as read).

    Raise a ModelError (one line) if it is not one.
    """
    doc = read_yaml(path, 'model file')
    return ModelSpec.from_mapping(doc, where=f'model file {path}'), doc


def load_model(path) -> ModelSpec:
    """Load the ModelSpec of a YAML model file (ModelError with one line if it is not one)."""
    return read_model_file(path)[0]


def _positive(name: str, value) -> float:
    value = finite(name, value)
    if not value > 0:
        raise ModelError(f'{name} must be a positive number, got {value}')
    return value


def _unknown(name: str) -> str:
    import difflib

    close = difflib.get_close_matches(name, PARAMETER_NAMES, n=1, cutoff=0.5)
    hint = f' (did you mean {close[0]}?)' if close else ''
    return f"unknown model parameter {name!r}{hint}; known: {', '.join(PARAMETER_NAMES)}"
