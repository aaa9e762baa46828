# The study's large gains N = [-3.016, -0.449], L = [21.2677, 101.8901] (poles -10 +- 4i and
# -12 +- 4i) moving the arm from rest at 0 rad along a trajectory (times from the start, a time
# given twice a step: friction_arm/experiment/config.py): 0 rad held until 2 s, a step to
# 1 rad, held; a ramp (a straight line) down to -0.5 rad from 4 s to 6 s, held; a smooth move
# back to 0 rad from 8 s to 10 s (rows with velocities: a cubic from rest to rest; the repeated
# time 8 starts it as a trajectory of its own, from where the arm is held); then at 11 s the
# schedule sets the controller's setpoint to 0.3 rad (a step, as a runtime change would be).
# The encoder is exact here, so the bag shows the true angle.
description: large gains along steps, a ramp and a cubic move, then a set point (holds between)
duration: 13.0
clock: lockstep
sample_rate: 5000.0
initial_state: [0.0, 0.0]
initial_estimate: [0.0, 0.0]
N: [-3.016, -0.449]
L: [21.2677, 101.8901]
effects: {encoder_resolution: 0.0}
position_limits: [-1.5, 1.5]
trajectory:
  - [0.0, 0.0]
  - [2.0, 0.0]
  - [2.0, 1.0]
  - [4.0, 1.0]
  - [6.0, -0.5]
  - [8.0, -0.5]
  - [8.0, -0.5, 0.0]
  - [10.0, 0.0, 0.0]
schedule:
  - at: 11.0
    setpoint: 0.3
