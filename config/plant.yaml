# The plant simulator: the arm with its friction (and optional effects), publishing
# encoder samples on /arm/joint_states and reading torques on /arm/joint_command.
#
# Every parameter plant declares, at its default. Start the node from this file:
#   ros2 run friction_arm plant --ros-args --params-file $(ros2 pkg prefix friction_arm)/share/friction_arm/config/plant.yaml
# (read only: fixed at start; the others can also be set while the node runs).
plant:
  ros__parameters:
    # poll for the torque instead of sleeping (faster loop, one core busy) (read only)
    busy_poll: true
    # lockstep or realtime (read only)
    clock_mode: 'lockstep'
    # lockstep: /clock published every this much simulated time [s], at least 0.005 (read only)
    clock_period: 0.01
    # realtime: s of run time without a command after which the plant applies zero torque (read only)
    command_timeout: 0.02
    # length of the run [s]; 0: until stopped (read only)
    duration: 0.0
    # x(0) = [angle rad, velocity rad/s] (read only)
    initial_state: [3.1, 0.0]
    # realtime: realtime is kept when at most this share of samples and of commands is late (and no command timed out) (read only)
    late_fraction: 0.01
    # realtime: a sample published, or a command arriving, later than this after its sample time is late [s] (read only)
    late_limit: 0.001
    # model file (model: and effects:, as explain-gap writes it) giving the arm and its effects instead of model.* and effects.* (read only)
    model_file: ''
    # lockstep: simulated times [s] to pause at (read only)
    # pause_at: [10.0, 20.0]   (unset by default: no pauses)
    # lockstep: paused (set false to go on)
    paused: false
    # lockstep: held by another node while it decides (set false to go on)
    held: false
    # encoder sample rate [Hz] (read only)
    sample_rate: 5000.0
    # lockstep: simulated time of sample 0 [s] (read only)
    start_time: 0.0
    # s to wait for subscribers before giving up (read only)
    start_timeout: 60.0
    # JSON file for loop statistics at exit (read only)
    stats_file: ''
    # subscribers of /arm/joint_states to wait for before the first sample (read only)
    wait_subscribers: 1
    effects:
      # LuGre friction: damping ratio of the arm on its bristles (default: 1.0) (read only)
      bristle_damping_ratio: 1.0
      # LuGre friction: stiffness sigma0 of the bristles [N m/rad] (off: 0.0) (read only)
      bristle_stiffness: 0.0
      # cogging torque amplitude [N m] (off: 0.0) (read only)
      cogging_amplitude: 0.0
      # angle of one cogging period [rad] (off: 0.0) (read only)
      cogging_period: 0.0
      # phase of the cogging torque [rad] (off: 0.0) (read only)
      cogging_phase: 0.0
      # extra Coulomb level for negative velocity [N m] (off: 0.0) (read only)
      coulomb_negative: 0.0
      # standard deviation of encoder noise [rad] (off: 0.0) (read only)
      encoder_noise: 0.0
      # quantum of the measured angle (0: not quantised) [rad] (default: 3.84e-05) (read only)
      encoder_resolution: 3.84e-05
      # relative change of the friction levels over the angle (off: 0.0) (read only)
      friction_ripple: 0.0
      # angle of one period of the friction ripple [rad] (off: 0.0) (read only)
      friction_ripple_period: 0.0
      # phase of the friction ripple [rad] (off: 0.0) (read only)
      friction_ripple_phase: 0.0
      # unbalance torque -gravity sin(x1 + gravity_angle) [N m] (off: 0.0) (read only)
      gravity: 0.0
      # angle of the unbalance [rad] (off: 0.0) (read only)
      gravity_angle: 0.0
      # standard deviation of the latency from sample to sample [s] (off: 0.0) (read only)
      latency_jitter: 0.0
      # seed of the encoder noise (default: 0) (read only)
      seed: 0
      # extra static level for negative velocity [N m] (off: 0.0) (read only)
      static_negative: 0.0
      # shape exponent of the Stribeck curve (off: 2.0) (read only)
      stribeck_exponent: 2.0
      # samples between command and actuator [samples] (off: 0) (read only)
      torque_delay: 0
      # constant torque added to the command [N m] (off: 0.0) (read only)
      torque_offset: 0.0
      # largest torque the actuator delivers [N m] (off: inf) (read only)
      torque_saturation: .inf
      # time from a sample to its command acting [s] (off: 0.0) (read only)
      transport_latency: 0.0
    model:
      # viscous coefficient [N m s/rad] (read only)
      D: 0.071
      # Coulomb friction level [N m] (read only)
      Fc: 0.4195
      # static friction level [N m] (read only)
      Fs: 0.5005
      # inertia [kg m^2] (read only)
      J: 0.026
      # half width of the stick band [rad/s] (read only)
      eta: 1.0e-05
      # Stribeck velocity [rad/s] (read only)
      vs: 0.15
