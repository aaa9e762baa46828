# The limit-cycle analyzer: ~/analyze shoots for the cycles of the live gains, ~/verify checks
# whether they can limit-cycle at all, ~/recommend designs gains that cannot; it watches the
# encoder for a limit cycle (/diagnostics) and ~/cure (or auto_cure) sets verified gains.
#
# Every parameter analyzer declares, at its default. Start the node from this file:
#   ros2 run friction_arm analyzer --ros-args --params-file $(ros2 pkg prefix friction_arm)/share/friction_arm/config/analyzer.yaml
# (read only: fixed at start; the others can also be set while the node runs).
analyzer:
  ros__parameters:
    # node whose gains to analyse
    controller_node: 'controller'
    # s to wait for the controller's parameters
    timeout: 5.0
    # integration tolerance of the shooting method
    tol: 1.0e-09
    # ~/recommend: smallest observer/controller pole radius ratio
    recommend.alpha_min: 0.8
    # ~/recommend: largest observer/controller pole radius ratio
    recommend.alpha_max: 3.0
    # ~/recommend: allowed steady-state error bound [rad]
    recommend.max_steady_state_error: 1.0e-05
    # ~/recommend: distance past the fold, in the pole radius [1/s]
    recommend.margin: 1.0
    # ~/recommend: relative uncertainty of Fs, Fc, vs and D (0.1: +-10 %)
    recommend.uncertainty: 0.0
    # ~/recommend: arms sampled under uncertainty
    recommend.samples: 8
    # ~/recommend: compensate the nominal friction, or (lower) Fs, Fc, vs at (1 - uncertainty) times it
    recommend.compensation: 'nominal'
    # ~/recommend: worker processes of the embedded Dask cluster
    recommend.workers: 1
    # ~/recommend: address of a running Dask scheduler (empty: embedded)
    recommend.scheduler: ''
    # scheduling niceness of this process and its workers (0-19): the loop goes first (read only)
    nice: 10
    # watch the encoder for limit cycles (read only)
    watch: true
    # watch: s of encoder samples kept (read only)
    watch.window: 30.0
    # watch: encoder samples kept per second (read only)
    watch.rate: 500.0
    # watch: the encoder's count [rad] (read only)
    watch.resolution: 3.84e-05
    # watch: share of peak and period a sustained oscillation spreads by at most (read only)
    watch.tolerance: 0.02
    # watch: s of sample time between checks (read only)
    watch.check_period: 1.0
    # cure a limit cycle the watch sees (once per gains)
    auto_cure: false
    # periods of the cycle the arm has to come to rest after a cure, else it is undone
    cure.periods: 5.0
    # lockstep: hold the plant while asking the model and curing (no simulated time passes meanwhile)
    hold_plant: false
    # node to hold (hold_plant)
    plant_node: 'plant'
