"""
The run that tells tied explanations apart: designed, predicted, written as an experiment.

When the verdict is ``ambiguous`` the fitted models of the tied candidates
(:class:`~friction_arm.gap.selection.Explanation`'s ``models``) all explain the
data. :func:`separate` simulates each of them (the sampled loop, as the plant
and controller nodes run it) over :func:`proposals`, a small library of runs
the nodes can do as they are: a start at each of several angles and of
either sign (the arm swings and sticks at other angles, in the other
direction) under the data's gains and gains of other radii of the study's
family. It picks the run whose predicted encoder angles differ most,
relative to the data's noise floor, between the two closest of the tied
models (the run must separate every pair), and gives it as an experiment
config (:meth:`Separation.config`) that ``friction-arm experiment`` runs as
it is. Its bag, given to ``explain-gap`` with the first ones, settles the tie
when the contrast is large: the wrong model then misses the new run by
about that many noise floors.

When no run of the library predicts a difference of SEPARATES floors, none
is proposed: the data the nodes can take do not tell the tied models apart.
A run that a tied model cannot simulate (it diverges) is left out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import itertools
import math

import numpy as np

from ..model.gains import radius_gains
from ..model.params import ModelError
from ..parallel import run_on
from ..sim.hybrid import SimulationError
from ..sim.sampled import sampled_loop

ANGLES = (0.4, 1.5, 3.1)       # rad: start angles, each of both signs
RADII = (5.0, 20.0)            # pole radii of the study's family, beside the data's gains
ALPHA = 1.2                    # the family's observer-to-controller ratio
DURATION = 2.0                 # s of one proposed run
SEPARATES = 10.0               # floors of predicted difference a proposal needs
SMALLEST_FLOOR = 1e-9          # rad: the floor of data without noise or quantum


@dataclass(frozen=True)
class Proposal:
    """One run the nodes can do: start x0 [rad, rad/s], controller settings, label."""

    x0: tuple
    settings: object
    label: str


@dataclass(frozen=True)
class Separation:
    """
    The separating run: the proposal, its contrast and what each tied model predicts.

    contrast [noise floors]: the RMS difference of the predicted angles
    between the two closest tied models, over the floor, of the best
    proposal; contrasts: {label: contrast} of every proposal (NaN: one model
    could not be simulated); predictions: {model: y (n,)} [rad] of the best
    proposal, t (n,) [s]; chosen: that proposal, None when it does not reach
    SEPARATES (or none could be simulated).
    """

    chosen: Proposal | None
    contrast: float
    contrasts: dict
    t: np.ndarray
    predictions: dict

    def config(self, description: str) -> dict | None:
        """Return the chosen run as an experiment config document (None if none separates)."""
        if self.chosen is None:
            return None
        controller = self.chosen.settings.as_config()
        x0 = [float(v) for v in self.chosen.x0]
        doc = {'description': description, 'duration': DURATION, 'clock': 'lockstep',
               'sample_rate': controller['sample_rate'], 'initial_state': x0,
               'initial_estimate': x0, **controller['gains'],
               'compensation': controller['compensation'], 'model': controller['model']}
        if math.isfinite(controller['torque_limit']):
            doc['torque_limit'] = controller['torque_limit']
        return doc

    def as_dict(self) -> dict:
        """Return the JSON form (the command adds the config's path as ``experiment``)."""
        def number(value):
            return float(value) if np.isfinite(value) else None

        return {'run': self.chosen.label if self.chosen else None,
                'contrast': number(self.contrast),
                'contrasts': {k: number(v) for k, v in self.contrasts.items()},
                'separates': self.chosen is not None, 'experiment': None}


def proposals(settings) -> list[Proposal]:
    """Return the library of runs (module docstring) around the data's controller ``settings``."""
    gains = [("the data's gains", settings)]
    for r in RADII:
        gains.append((f'gains of r = {r:g}',
                      replace(settings, gains=radius_gains(r, ALPHA, settings.params))))
    return [Proposal((sign * angle, 0.0), s, f'start x1 = {sign * angle:+g} rad, {name}')
            for angle, sign, (name, s) in itertools.product(ANGLES, (1.0, -1.0), gains)]


def predict(task) -> np.ndarray | None:
    """
    Return the angles y (n,) [rad] a model predicts for a run; task: (ModelSpec, Proposal).

    None when the model cannot be simulated there.
    """
    spec, proposal = task
    try:
        return sampled_loop(spec, proposal.settings, proposal.x0, proposal.x0, DURATION).y
    except (ModelError, SimulationError):
        return None


def _contrast(predicted: dict, floor: float) -> float:
    """Return the smallest RMS difference [floors] of the predictions {model: y (n,)}."""
    if any(y is None for y in predicted.values()):
        return math.nan
    return min(float(np.sqrt(np.mean((predicted[a] - predicted[b]) ** 2)))
               for a, b in itertools.combinations(predicted, 2)) / floor


def separate(models: dict, settings, floor: float, sweep=None) -> Separation:
    """
    Return the run that best separates ``models`` ({name: ModelSpec}, two or more).

    settings: the data's controller; floor: the data's noise floor [rad].
    """
    runs = proposals(settings)
    names = list(models)
    tasks = [(models[n], p) for p in runs for n in names]
    ys = run_on(sweep, predict, tasks, progress='predicting')
    by_run = [dict(zip(names, ys[i * len(names):(i + 1) * len(names)]))
              for i in range(len(runs))]
    floor = max(floor, SMALLEST_FLOOR)
    contrasts = np.array([_contrast(predicted, floor) for predicted in by_run])
    labels = dict(zip((p.label for p in runs), contrasts))
    if np.all(np.isnan(contrasts)):
        return Separation(None, math.nan, labels, np.zeros(0), {})
    best = int(np.nanargmax(contrasts))
    chosen = runs[best] if contrasts[best] >= SEPARATES else None
    t = np.arange(DURATION * settings.sample_rate + 1) / settings.sample_rate
    return Separation(chosen, float(contrasts[best]), labels, t, by_run[best])
