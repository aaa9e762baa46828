# Row-1 gains (controller -2.519 +- 1.911i, observer -2.519 +- 1.198i), started on their limit
# cycle (a point of it found by shooting; peak 0.2082 rad, period 2.2292 s), switched at t = 7 s
# through the controller's parameter service to large gains past the fold III of the study's
# r-family (r = 19, alpha = 1.2: controller poles 19 exp(+-2 pi i/3), observer poles 1.2 times
# those), where no limit cycle remains: the cycling ends and the arm comes to rest.
# (The study's large gains N = [-3.016, -0.449], L = [21.2677, 101.8901] are not enough here:
# switched on during the row-1 cycle they end on a small cycle of their own, peak ~0.03 rad.)
description: row 1 gains on their cycle, then at 7 s large gains past the fold (cycling ends)
duration: 10.0
clock: lockstep
sample_rate: 5000.0
initial_state: [-0.0702169, 0.4313351]
initial_estimate: [-0.0830576, 0.1778842]
controller_poles: [-2.519, 1.911]
observer_poles: [-2.519, 1.198]
schedule:
  - at: 7.0
    controller_poles: [-9.5, 16.454482671904337]
    observer_poles: [-11.4, 19.745379206285204]
