"""
Arm parameters and controller gains, validated.

Units are SI throughout: J in kg m^2, D in N m s/rad, Fc and Fs in N m,
vs and eta in rad/s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from pathlib import Path

import numpy as np


class ModelError(ValueError):
    """A parameter or gain set that cannot describe the arm or a stable loop."""


def finite(name: str, value) -> float:
    """``value`` as a float, or ModelError naming ``name`` if it is no finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ModelError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise ModelError(f'{name} must be finite, got {value}')
    return value


def read_yaml(path, what: str):
    """
    Return the YAML document in file ``path``.

    Raise a ModelError of one line naming ``what`` it should be (e.g.
    "config", "model file") when it cannot be read or is not YAML.
    """
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as err:
        raise ModelError(f'cannot read {what} {path}: {err.strerror}') from None
    except UnicodeDecodeError:
        raise ModelError(f'{what} {path} is not YAML text (not UTF-8)') from None
    except yaml.YAMLError as err:
        raise ModelError(f'{what} {path} is not YAML: {str(err).splitlines()[0]}') from None


def from_mapping(cls, mapping, block: str, what: str):
    """
    Dataclass ``cls`` from the config block ``mapping`` (None: the defaults).

    A block that is not a mapping, or has keys ``cls`` does not know, fails
    with a ModelError that names them (``what``: how to call the keys).
    """
    if mapping is None:
        return cls()
    if not isinstance(mapping, dict):
        raise ModelError(f'{block} must be a mapping, got {type(mapping).__name__}')
    known = {f.name for f in fields(cls)}
    unknown = sorted(map(str, set(mapping) - known))
    if unknown:
        raise ModelError(
            f"unknown {what}: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return cls(**mapping)


@dataclass(frozen=True)
class ArmParams:
    """
    Rotating arm with switch-model friction (defaults: the source study).

    J: inertia [kg m^2]; D: viscous coefficient [N m s/rad]; Fc: Coulomb
    level [N m]; Fs: static (break-away) level [N m]; vs: Stribeck velocity
    [rad/s]; eta: half width of the stick band |x2| <= eta [rad/s].
    """

    J: float = 0.0260
    D: float = 0.0710
    Fc: float = 0.4195
    Fs: float = 0.5005
    vs: float = 0.15
    eta: float = 1.0e-5

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, finite(f.name, getattr(self, f.name)))
        if self.J <= 0:
            raise ModelError(f'J must be positive, got {self.J}')
        if self.D < 0:
            raise ModelError(f'D must be non-negative, got {self.D}')
        if not (self.Fs >= self.Fc > 0):
            raise ModelError(f'need Fs >= Fc > 0, got Fs={self.Fs}, Fc={self.Fc}')
        if self.vs <= 0:
            raise ModelError(f'vs must be positive, got {self.vs}')
        if self.eta <= 0:
            raise ModelError(f'eta must be positive, got {self.eta}')

    @classmethod
    def from_mapping(cls, mapping, block: str = 'model') -> 'ArmParams':
        """
        Build from a dict such as the ``model`` block of a config.

        The dict is named ``block`` in errors; unknown keys fail.
        """
        return from_mapping(cls, mapping, block, f'{block} parameter(s)')

    def as_dict(self) -> dict:
        return asdict(self)

    def as_array(self) -> np.ndarray:
        """[J, D, Fc, Fs, vs, eta], the layout the compiled kernels read."""
        return np.array([self.J, self.D, self.Fc, self.Fs, self.vs, self.eta])


@dataclass(frozen=True)
class Gains:
    """Controller gain N = [n1, n2] and observer gain L = [l1, l2] (ubar = N xhat)."""

    N: tuple[float, float]
    L: tuple[float, float]

    def __post_init__(self):
        for name in ('N', 'L'):
            value = getattr(self, name)
            try:
                items = tuple(value)
            except TypeError:
                raise ModelError(f'{name} must be a pair of numbers, got {value!r}') from None
            if len(items) != 2:
                raise ModelError(f'{name} must have 2 entries, got {len(items)}')
            object.__setattr__(
                self, name, tuple(finite(f'{name}[{i}]', v) for i, v in enumerate(items))
            )

    @classmethod
    def from_array(cls, values) -> 'Gains':
        """From [n1, n2, l1, l2]."""
        values = list(values)
        if len(values) != 4:
            raise ModelError(f'gains need 4 numbers n1 n2 l1 l2, got {len(values)}')
        return cls(N=values[:2], L=values[2:])

    def as_array(self) -> np.ndarray:
        """[n1, n2, l1, l2]."""
        return np.array([*self.N, *self.L])


# The study's gains: its first reference row (controller poles -2.519 +- 1.911i, observer
# poles -2.519 +- 1.198i, rounded as the study gives them) and the large gains it reports
# free of limit cycling (controller poles -10 +- 4i, observer poles -12 +- 4i).
ENCODER_RESOLUTION = 3.84e-5    # rad per count of the rig's encoder
ROW1_GAINS = Gains(N=(-0.26, -0.06), L=(2.3077, 1.4793))
LARGE_GAINS = Gains(N=(-3.016, -0.449), L=(21.2677, 101.8901))
