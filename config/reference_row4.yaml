# Reference row 4: controller -7 +- 3i, observer -12 +- 4i: peak 0.0484 rad, period 0.8363 s.
# Started on the cycle, as row 3 (from the study's start the loop comes to rest).
description: reference row 4 (limit cycle, peak 0.0484 rad, period 0.8363 s), started on the cycle
duration: 6.0
clock: lockstep
sample_rate: 5000.0
initial_state: [0.0122840, -0.2751062]
initial_estimate: [0.0176924, -0.1342025]
controller_poles: [-7.0, 3.0]
observer_poles: [-12.0, 4.0]
