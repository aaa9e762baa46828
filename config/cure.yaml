# Detection to cure on the running loop: the study's row-1 gains from its start (x(0) = [3.1, 0],
# xhat(0) = [3, 0]) reach their limit cycle (peak 0.2082 rad, period 2.2292 s). The analyzer
# watches the encoder, reports the cycle on /diagnostics (and whether the model predicts it) and,
# with auto_cure, sets the gains ~/recommend designs (verified cycle-free) on the controller
# through its parameter service; the arm comes to rest. Every step is an event on /arm/events,
# in the bag (friction-arm analyze-bag lists them). In lockstep the analyzer holds the plant
# while it asks the model and cures (hold_plant), so no simulated time passes meanwhile. At
# 1 kHz, so that the demo's section (e) takes seconds; benchmarks/loop_rate.py runs the watch
# at the rig's 5 kHz.
description: row 1 gains from the study's start; the analyzer detects the cycle and cures it
duration: 18.0
clock: lockstep
sample_rate: 1000.0
initial_state: [3.1, 0.0]
initial_estimate: [3.0, 0.0]
controller_poles: [-2.519, 1.911]
observer_poles: [-2.519, 1.198]
analyzer:
  auto_cure: true
