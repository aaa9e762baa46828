"""
The model-gap workflow: where model and data disagree, which effect is missing, and the fix.

- :mod:`~friction_arm.gap.runs`: the recorded runs (bag segments) the workflow reads;
- :mod:`~friction_arm.gap.horizons`: short-horizon replays anchored to the data, the
  error beyond a model's encoder, and the encoder's noise floor;
- :mod:`~friction_arm.gap.metrics`: the named metrics of the gap and where it sits;
- :mod:`~friction_arm.gap.candidates`: the candidate effects and their fits;
- :mod:`~friction_arm.gap.selection`: fitting every candidate (and pairs), scoring on
  held-out horizons and the verdict;
- :mod:`~friction_arm.gap.separation`: the run that tells tied explanations apart;
- :mod:`~friction_arm.gap.report`: the Markdown report with its figures.
"""
