"""
Every candidate fitted and scored on held-out horizons, and the verdict.

:func:`explain` fits each candidate of :func:`friction_arm.gap.candidates.library`
to the fit horizons of the runs (in parallel, through
:class:`friction_arm.parallel.Sweep`, when one is given) and scores it on the
test horizons. Scores are short-horizon RMS errors [rad]; the floor is the
encoder's noise the data show (what a perfect model leaves). The verdict:

- ``no-gap``: the nominal model scores within NOISE_FACTOR times the floor;
- ``effect-found``: the best candidate scores within NOISE_FACTOR times the
  floor, and at least CLEARLY times better than the runner-up and than the
  nominal model;
- ``unexplained``: anything else (a real gap that no candidate closes, or two
  candidates that close it equally well). A wrong name is worse than none.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from . import candidates as cands, horizons as hz, metrics
from ..model.spec import ModelSpec

NOISE_FACTOR = 2.5    # a model within this many times the encoder's noise fits the data
CLEARLY = 1.5         # a winner scores at least this many times better than the runner-up
VERDICTS = ('effect-found', 'no-gap', 'unexplained')


@dataclass(frozen=True)
class Explanation:
    """
    What :func:`explain` found.

    verdict (one of VERDICTS) and why (``reason``); missing_effect and
    effect_parameters of the winner (None unless effect-found); nominal and
    augmented models (augmented None unless effect-found); floor [rad]; the
    metrics before (nominal) and after (augmented, or nominal again);
    where: the gap's place (metrics.where); candidates: every Fit, best first.
    """

    verdict: str
    reason: str
    missing_effect: str | None
    effect_parameters: dict | None
    nominal: ModelSpec
    augmented: ModelSpec | None
    floor: float
    gap_before: dict
    gap_after: dict
    where: dict
    candidates: list

    def as_dict(self, augmented_path=None) -> dict:
        """Return the JSON document (``augmented_path``: where the augmented model was written)."""
        return {'verdict': self.verdict, 'reason': self.reason,
                'missing_effect': self.missing_effect,
                'effect_parameters': self.effect_parameters,
                'gap_before': self.gap_before, 'gap_after': self.gap_after,
                'main_metric': metrics.MAIN, 'noise_floor': self.floor, 'where': self.where,
                'candidates': [c.as_dict() for c in self.candidates],
                'augmented_model': None if augmented_path is None else str(augmented_path)}


def nominal_from_runs(runs) -> ModelSpec:
    """Return the model the controller of the first run was designed with, under its gains."""
    return runs[0].settings.spec


def judge(nominal_score: float, floor: float, fits: list) -> tuple[str, object, str]:
    """Return (verdict, the winning Fit or None, reason) from the scores (module docstring)."""
    fits = sorted(fits, key=lambda f: f.score)
    limit = NOISE_FACTOR * floor
    if nominal_score <= limit:
        return 'no-gap', None, (f'the nominal model is within {NOISE_FACTOR:g} x the encoder '
                                f'noise ({nominal_score:.3g} <= {limit:.3g} rad)')
    best = fits[0] if fits else None
    if best is None or best.score > limit:
        score = 'none' if best is None else f'{best.name} {best.score:.3g} rad'
        return 'unexplained', None, (f'no candidate comes within {NOISE_FACTOR:g} x the encoder '
                                     f'noise ({limit:.3g} rad); best: {score}')
    runner = fits[1] if len(fits) > 1 else None
    if runner is not None and runner.score < CLEARLY * best.score:
        return 'unexplained', None, (f'{best.name} ({best.score:.3g} rad) and {runner.name} '
                                     f'({runner.score:.3g} rad) fit about equally well')
    if nominal_score < CLEARLY * best.score:
        return 'unexplained', None, f'{best.name} is not clearly better than the nominal model'
    return 'effect-found', best, (f'{best.name}: {best.score:.3g} rad against {nominal_score:.3g}'
                                  f' (nominal) and {runner.score if runner else float("nan"):.3g}'
                                  f' (next: {runner.name if runner else "none"})')


def explain(runs, nominal: ModelSpec | None = None, names=None, sweep=None) -> Explanation:
    """
    Find what model ``nominal`` misses in ``runs`` (see the module docstring).

    nominal: the model to explain the data with (default: the controller's
    own model, :func:`nominal_from_runs`); names: the candidates tried
    (default: all of the library); sweep: a parallel.Sweep to fit on.
    """
    library = cands.library()
    names = list(library) if names is None else list(names)
    unknown = [n for n in names if n not in library]
    if unknown:
        raise ValueError(f"unknown candidate {unknown[0]!r}; known: {', '.join(library)}")
    nominal = nominal_from_runs(runs) if nominal is None else nominal
    nominal = replace(nominal, design=nominal.controller_model)   # fits vary the arm alone
    J = nominal.controller_model.J
    fit_set, test_set = hz.split(runs)
    data = metrics.data_features(runs, J)
    tasks = [cands.Task(library[n], nominal, runs, fit_set, test_set, data, J) for n in names]
    if sweep is not None:
        fits = sweep.run(cands.fit, tasks, progress='fitting candidates')
    else:
        fits = [cands.fit(task) for task in tasks]
    fits.sort(key=lambda f: f.score)
    before = metrics.gap(nominal, runs, test_set, data, J)
    verdict, winner, reason = judge(before[metrics.MAIN], test_set.floor, fits)
    augmented = None
    if winner is not None:
        augmented = library[winner.name].apply(nominal, list(winner.parameters.values()))
        if augmented.design == augmented.arm:
            augmented = replace(augmented, design=None)
    return Explanation(
        verdict=verdict, reason=reason,
        missing_effect=winner.name if winner else None,
        effect_parameters=dict(winner.parameters) if winner else None,
        nominal=nominal, augmented=augmented, floor=test_set.floor, gap_before=before,
        gap_after=winner.gap_after if winner else before,
        where=metrics.where(nominal, runs, (fit_set, test_set)), candidates=fits)
