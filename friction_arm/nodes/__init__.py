"""
The loop as ROS 2 nodes: plant, controller, analyzer, recorder (one module and entry point each).

These are the only modules that import rclpy; each wraps a numerical core that
does not (:mod:`friction_arm.sim.sampled`, :mod:`friction_arm.model.controller`,
:mod:`friction_arm.analysis.shooting`, :mod:`friction_arm.bags`). Run them with
``ros2 run friction_arm <name>`` under a ROS install, or as the console scripts
``plant``, ``controller``, ``analyzer``, ``recorder`` of the pip install, or as
``python -m friction_arm.nodes.<name>``; ``friction-arm experiment`` starts
them together.
"""
