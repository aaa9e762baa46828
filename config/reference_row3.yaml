# Reference row 3: controller -7 +- 3i, observer -6.519 +- 1.260i: peak 0.0527 rad, period 0.8915 s.
# From the study's start this loop ends on its equilibrium set (cycle and equilibria coexist),
# so the run starts on the cycle (a point of it found by shooting).
description: reference row 3 (limit cycle, peak 0.0527 rad, period 0.8915 s), started on the cycle
duration: 6.0
clock: lockstep
sample_rate: 5000.0
initial_state: [0.0222716, -0.2568998]
initial_estimate: [0.0258420, -0.1237266]
controller_poles: [-7.0, 3.0]
observer_poles: [-6.519, 1.260]
