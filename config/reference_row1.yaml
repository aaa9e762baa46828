# Reference row 1 of the study: controller poles -2.519 +- 1.911i, observer -2.519 +- 1.198i.
# From the study's start the loop settles on its limit cycle: peak 0.2082 rad, period 2.2292 s.
description: reference row 1 (limit cycle, peak 0.2082 rad, period 2.2292 s)
duration: 15.0
clock: lockstep
sample_rate: 5000.0
initial_state: [3.1, 0.0]
initial_estimate: [3.0, 0.0]
controller_poles: [-2.519, 1.911]
observer_poles: [-2.519, 1.198]
compensation: switch
