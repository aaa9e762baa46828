"""Observer-based position control of a rotating arm with friction.

The numerical core (:mod:`friction_arm.model`, :mod:`friction_arm.sim`,
:mod:`friction_arm.analysis`) never imports rclpy; :mod:`friction_arm.nodes`
holds the thin ROS 2 adapters around it.

The names below are the Python API for notebooks and scripts; each is
imported on first use (so that ``import friction_arm`` stays cheap):

    ModelSpec, load_model            the loop: arm, effects, gains, compensation
    ArmParams, Gains, Effects        its parts
    gains_from_poles, radius_gains   gains from pole pairs, the study's r family
    simulate                         exact event-driven simulation
    find_cycle                       a limit cycle by shooting, with Floquet multipliers
    equilibrium_set                  the equilibrium set and the steady-state bound
    bifurcation_diagram              every branch of cycles over a parameter range
    limit_cycle, steady_state_error  measurements of a simulated or recorded response
"""

import importlib

__version__ = "0.1.0"

_API = {
    "ModelSpec": "model.spec", "load_model": "model.spec",
    "ArmParams": "model.params", "Gains": "model.params", "ModelError": "model.params",
    "Effects": "model.effects",
    "gains_from_poles": "model.gains", "radius_gains": "model.gains",
    "simulate": "sim.hybrid", "SimulationError": "sim.hybrid",
    "find_cycle": "analysis.shooting", "ShootingError": "analysis.shooting",
    "equilibrium_set": "analysis.equilibria",
    "bifurcation_diagram": ("analysis.bifurcation", "diagram"),
    "limit_cycle": "analysis.response", "steady_state_error": "analysis.response",
}
__all__ = sorted(_API)


def __getattr__(name):
    if name in _API:
        module, attribute = _API[name] if isinstance(_API[name], tuple) else (_API[name], name)
        return getattr(importlib.import_module(f"{__name__}.{module}"), attribute)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
