"""
The run that tells tied explanations apart: designed, predicted, written as an experiment.

When the verdict is ``ambiguous`` the fitted models of the tied candidates
(:class:`~friction_arm.gap.selection.Explanation`'s ``models``) all explain the
data. :func:`separate` simulates each of them (the sampled loop, as the plant
and controller nodes run it) over a small library of runs the nodes can do
as they are, each under the data's gains and gains of other radii of the
study's family: :func:`proposals`, a start at each of several angles and of
either sign, regulated to the origin (the arm swings and sticks at other
angles, in the other direction), and :func:`reference_proposals`, the
controller following a reference: holds at several angles in turn (steps
from one to the next: the arm rests where an effect of the angle differs)
and slow ramps either way (the arm slides at a known speed across a range
of angles, in one direction). It picks the run whose predicted encoder
angles differ most, relative to the data's noise floor, between the two
closest of the tied models (the run must separate every pair), and gives it
as an experiment config (:meth:`Separation.config`: a reference as the
config's ``setpoint`` and ``trajectory`` rows) that ``friction-arm
experiment`` runs as it is. Its bag, given to ``explain-gap`` with the first
ones, settles the tie when the contrast is large: the wrong model then
misses the new run by about that many noise floors.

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
from ..model.reference import Reference
from ..parallel import run_on
from ..sim.hybrid import SimulationError
from ..sim.sampled import sampled_loop

ANGLES = (0.4, 1.5, 3.1)       # rad: start angles, each of both signs
RADII = (5.0, 20.0)            # pole radii of the study's family, beside the data's gains
ALPHA = 1.2                    # the family's observer-to-controller ratio
DURATION = 2.0                 # s of one proposed run
HOLDS = ((-1.5, 0.0, 1.5, 3.0), (3.0, 1.5, 0.0, -1.5))   # rad: set points held in turn
HOLD = DURATION / 4            # s each is held
RAMPS = ((-0.5, 0.5), (0.5, -0.5))   # rad: from, to over the run (0.5 rad/s either way)
SEPARATES = 10.0               # floors of predicted difference a proposal needs
SMALLEST_FLOOR = 1e-9          # rad: the floor of data without noise or quantum


@dataclass(frozen=True)
class Proposal:
    """
    One run the nodes can do: start x0 [rad, rad/s], controller settings, label.

    setpoint [rad]: the set point held from the start; rows: trajectory rows
    [t s, position rad] from the run's start (a time given twice is a step,
    model.reference.Reference.from_rows), or None to hold the set point.
    """

    x0: tuple
    settings: object
    label: str
    setpoint: float = 0.0
    rows: tuple | None = None

    def reference(self) -> Reference:
        """Return the reference the controller follows over the run."""
        if self.rows is None:
            return Reference.hold(self.setpoint)
        return Reference.from_rows([list(row) for row in self.rows], self.setpoint)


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
               'initial_estimate': list(x0), **controller['gains'],   # a copy: no YAML alias
               'compensation': controller['compensation'], 'model': controller['model']}
        if math.isfinite(controller['torque_limit']):
            doc['torque_limit'] = controller['torque_limit']
        if self.chosen.setpoint != 0.0:
            doc['setpoint'] = float(self.chosen.setpoint)
        if self.chosen.rows is not None:
            doc['trajectory'] = [[float(v) for v in row] for row in self.chosen.rows]
        return doc

    def as_dict(self) -> dict:
        """Return the JSON form (the command adds the config's path as ``experiment``)."""
        def number(value):
            return float(value) if np.isfinite(value) else None

        return {'run': self.chosen.label if self.chosen else None,
                'contrast': number(self.contrast),
                'contrasts': {k: number(v) for k, v in self.contrasts.items()},
                'separates': self.chosen is not None, 'experiment': None}


def _gains(settings) -> list[tuple[str, object]]:
    """Return (name, settings) of the data's gains and of the family's at RADII."""
    gains = [("the data's gains", settings)]
    for r in RADII:
        gains.append((f'gains of r = {r:g}',
                      replace(settings, gains=radius_gains(r, ALPHA, settings.params))))
    return gains


def proposals(settings) -> list[Proposal]:
    """Return the runs from a start at rest, regulated to the origin, around ``settings``."""
    return [Proposal((sign * angle, 0.0), s, f'start x1 = {sign * angle:+g} rad, {name}')
            for angle, sign, (name, s) in itertools.product(ANGLES, (1.0, -1.0),
                                                            _gains(settings))]


def _holds(angles) -> tuple:
    """Return trajectory rows holding each of ``angles`` [rad] for HOLD s in turn, stepping."""
    return tuple(row for i, angle in enumerate(angles)
                 for row in ((i * HOLD, angle), ((i + 1) * HOLD, angle)))


def reference_proposals(settings) -> list[Proposal]:
    """
    Return the runs following a reference (module docstring) around ``settings``.

    Each starts at rest on its first set point: HOLDS (each angle held HOLD s,
    a step to the next) and RAMPS (a ramp over the whole run, then held).
    """
    shapes = [(angles[0], _holds(angles),
               f"holds at {', '.join(f'{a:g}' for a in angles)} rad ({HOLD:g} s each)")
              for angles in HOLDS]
    shapes += [(a, ((0.0, a), (DURATION, b)),
                f'ramp {a:g} -> {b:g} rad at {(b - a) / DURATION:+g} rad/s') for a, b in RAMPS]
    return [Proposal((start, 0.0), s, f'{label}, {name}', start, rows)
            for (start, rows, label), (name, s) in itertools.product(shapes, _gains(settings))]


def predict(task) -> np.ndarray | None:
    """
    Return the angles y (n,) [rad] a model predicts for a run; task: (ModelSpec, Proposal).

    None when the model cannot be simulated there.
    """
    spec, proposal = task
    try:
        return sampled_loop(spec, proposal.settings, proposal.x0, proposal.x0, DURATION,
                            reference=proposal.reference()).y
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
    runs = proposals(settings) + reference_proposals(settings)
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
