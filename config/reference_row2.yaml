# Reference row 2: controller -2.519 +- 1.911i, observer -6.519 +- 1.260i.
# Reached from the study's start: peak 0.1524 rad, period 1.8541 s.
description: reference row 2 (limit cycle, peak 0.1524 rad, period 1.8541 s)
duration: 10.0
clock: lockstep
sample_rate: 5000.0
initial_state: [3.1, 0.0]
initial_estimate: [3.0, 0.0]
controller_poles: [-2.519, 1.911]
observer_poles: [-6.519, 1.260]
