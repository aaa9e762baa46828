# The study's large gains N = [-3.016, -0.449], L = [21.2677, 101.8901] (poles -10 +- 4i and
# -12 +- 4i) from its start x(0) = [3.1, 0], xhat(0) = [3, 0]: no limit cycling, the arm comes to
# rest with a small steady-state error (about 1.6e-6 rad in the continuous model; with the
# encoder's 3.84e-5 rad quantum the measured error is below one count).
# Note: these gains still have a stable small cycle (peak about 0.03 rad, found by shooting)
# that the loop reaches from other states, e.g. when they are switched on during the row-1 cycle; small_to_large.yaml
# therefore switches to gains past the fold (bifurcation III), where no cycle remains.
description: study's large gains from its start (no limit cycle, small steady-state error)
duration: 6.0
clock: lockstep
sample_rate: 5000.0
initial_state: [3.1, 0.0]
initial_estimate: [3.0, 0.0]
N: [-3.016, -0.449]
L: [21.2677, 101.8901]
