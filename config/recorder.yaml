# The recorder: writes the experiment topics into a bag (see docs/bag-contract.md).
#
# Every parameter recorder declares, at its default. Start the node from this file:
#   ros2 run friction_arm recorder --ros-args --params-file $(ros2 pkg prefix friction_arm)/share/friction_arm/config/recorder.yaml
# (read only: fixed at start; the others can also be set while the node runs).
recorder:
  ros__parameters:
    # bag folder to create (default: arm_YYYYmmdd_HHMMSS) (read only)
    bag: ''
    # s between takes (read only)
    batch_period: 0.01
    # on stop: s of silence before closing (read only)
    drain_time: 0.3
    # s between flushes (kill safety) (read only)
    flush_period: 0.5
    # s a message is held back so that later arrivals published before it go first (read only)
    hold_time: 0.2
    # on stop: s at most spent draining (read only)
    max_drain: 30.0
    # mcap or sqlite3 (read only)
    storage: 'mcap'
    # subscribe to /arm/joint_states only once command and estimate publishers are matched (see sync()) (read only)
    sync_start: true
    # s to wait for them at most (read only)
    sync_timeout: 10.0
    # topics to record (read only)
    topics: ['/arm/joint_states', '/arm/joint_command', '/arm/state_estimate', '/arm/controller/config', '/parameter_events', '/diagnostics', '/arm/events']
    # types of topics outside the contract, 'topic=pkg/msg/Type' (read only)
    # types: ['/my/topic=std_msgs/msg/Float64']   (unset by default: contract topics only)
