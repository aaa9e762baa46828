"""
Experiment bags (the contract: docs/bag-contract.md), written and read with rosbags.

- :mod:`~friction_arm.bags.contract`: the topics, their types and the
  (de)serialization of their messages; the nodes use it too.
- :mod:`~friction_arm.bags.writer`: :class:`BagWriter` (MCAP or SQLite3,
  durable on ``flush``), :func:`write_experiment` (arrays as a bag) and
  :func:`write_sampled_run` (a simulated sampled loop as a bag).
- :mod:`~friction_arm.bags.reader`: :func:`read_bag`, an :class:`ExperimentBag`
  of numpy arrays and its gain segments (:class:`Segment`); an unfinished bag
  is read up to its last complete record.

A bag that cannot be read or written raises :class:`BagError` (one line).
"""

from .contract import (
    BagError, CONFIG, CONTRACT_TOPICS, ESTIMATE, JOINT_STATES, PARAMETER_EVENTS, REQUIRED_TOPICS,
    TORQUE
)
from .reader import ExperimentBag, read_bag, Segment
from .writer import BagWriter, write_experiment, write_sampled_run

__all__ = ['BagError', 'BagWriter', 'CONFIG', 'CONTRACT_TOPICS', 'ESTIMATE', 'ExperimentBag',
           'JOINT_STATES', 'PARAMETER_EVENTS', 'REQUIRED_TOPICS', 'Segment', 'TORQUE',
           'read_bag', 'write_experiment', 'write_sampled_run']
