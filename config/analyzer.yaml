# The limit-cycle analyzer: ~/analyze shoots for the cycles of the live gains.
#
# Every parameter analyzer declares, at its default. Start the node from this file:
#   ros2 run friction_arm analyzer --ros-args --params-file $(ros2 pkg prefix friction_arm)/share/friction_arm/config/analyzer.yaml
# (read only: fixed at start; the others can also be set while the node runs).
analyzer:
  ros__parameters:
    # node whose gains to analyse
    controller_node: 'controller'
    # s to wait for the controller's parameters
    timeout: 5.0
    # integration tolerance of the shooting method
    tol: 1.0e-09
