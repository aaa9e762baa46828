"""Observer-based position control of a rotating arm with friction.

The numerical core (:mod:`friction_arm.model`, :mod:`friction_arm.sim`,
:mod:`friction_arm.analysis`) never imports rclpy; :mod:`friction_arm.nodes`
holds the thin ROS 2 adapters around it.
"""

__version__ = "0.1.0"
