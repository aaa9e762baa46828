"""
One experiment: the nodes as processes on a ROS domain of their own, one bag.

- :mod:`~friction_arm.experiment.config`: the config format, :func:`load_config`
  (every scheduled change checked before anything starts), the shipped configs.
- :mod:`~friction_arm.experiment.processes`: :class:`NodeProcesses`, the node
  processes and their logs, and their ROS environment.
- :mod:`~friction_arm.experiment.runner`: :func:`run_experiment`, the run itself
  (parameter files, start, schedule, clean stop).

``friction-arm experiment`` (:mod:`friction_arm.commands.experiment`) is the verb.
"""
