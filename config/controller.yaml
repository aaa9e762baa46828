# The observer-based controller: estimates the velocity from the encoder
# samples and commands the torque on /arm/joint_command, regulating to the set
# point or to the trajectories it takes on /arm/joint_trajectory.
#
# Every parameter controller declares, at its default. Start the node from this file:
#   ros2 run friction_arm controller --ros-args --params-file $(ros2 pkg prefix friction_arm)/share/friction_arm/config/controller.yaml
# (read only: fixed at start; the others can also be set while the node runs).
controller:
  ros__parameters:
    # observer gain [l1, l2]
    # L: [2.3077, 1.4793]   (unset by default, like N)
    # controller gain [n1, n2], ubar = N xhat
    # N: [-0.26, -0.06]   (unset by default: the study's row-1 gains; give N and L, or the poles)
    # poll for samples instead of sleeping (faster replies, one core busy) (read only)
    busy_poll: true
    # friction compensation: switch or none
    compensation: 'switch'
    # controller pole pair [re, im] (re +- im i)
    # controller_poles: [-2.52, 1.91]   (unset by default: set instead of N)
    # s without samples before the controller holds zero torque
    encoder_timeout: 0.5
    # xhat(0) = [xhat1 rad, xhat2 rad/s] (read only)
    initial_estimate: [3.0, 0.0]
    # observer pole pair [re, im]
    # observer_poles: [-2.52, 1.20]   (unset by default: set instead of L)
    # [lo, hi] rad that set points and trajectories must keep within (read only)
    position_limits: [-.inf, .inf]
    # s each reply is held before it is published (realtime only) (read only)
    reply_delay: 0.0
    # sample rate the observer is discretised for [Hz] (read only)
    sample_rate: 5000.0
    # the angle held [rad]; set at runtime: a step to it at the next sample
    setpoint: 0.0
    # |u| limit [N m]; inf: none
    torque_limit: .inf
    model:
      # viscous coefficient [N m s/rad]
      D: 0.071
      # Coulomb friction level [N m]
      Fc: 0.4195
      # static friction level [N m]
      Fs: 0.5005
      # inertia [kg m^2]
      J: 0.026
      # half width of the stick band [rad/s]
      eta: 1.0e-05
      # Stribeck velocity [rad/s]
      vs: 0.15
