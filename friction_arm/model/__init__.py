"""The arm, its friction, the controller gains and the closed loop."""

from .gains import (check_stable, controller_poles, gains_from_poles, observer_poles,
                    radius_gains)
from .params import ArmParams, Gains, ModelError

__all__ = ['ArmParams', 'Gains', 'ModelError', 'check_stable', 'controller_poles',
           'gains_from_poles', 'observer_poles', 'radius_gains']
