"""
Every candidate fitted and scored fairly, and the verdict.

:func:`explain` (recorded runs) and :func:`explain_cycles` (a table of
cycles) fit each candidate of :func:`friction_arm.gap.candidates.library` to
the data (in parallel, through :class:`friction_arm.parallel.Sweep`, when
one is given) and score it: on runs, by the RMS short-horizon error [rad] on
test horizons the fit has not seen, and a model fits within NOISE_FACTOR
times the error of the nominal model's encoder (its quantum, with the white
noise the data show); on a
table, by the relative error of the peaks and periods with the fitted
parameters paid for, and a model fits within CYCLE_TOL. The verdict:

- ``no-gap``: the nominal model fits;
- ``effect-found``: the best candidate fits, and it scores more than CLEARLY
  times better than the runner-up and than the nominal model;
- ``unexplained``: anything else (a real gap that no candidate closes, or two
  candidates that close it equally well). A wrong name is worse than none.

The runs of a realtime bag are replayed with the commands acting from their
arrival, the loop's own latency included. :func:`transport_delay` says how
much that latency matters: it fits ``transport_latency`` with every command
acting at its sample's time, as the model of the loop assumes, beside the
latency the arrivals give.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from . import candidates as cands, cycles, horizons as hz, metrics
from .runs import latency_ms
from ..model.spec import ModelSpec

CLEARLY = 1.5         # a winner scores more than this many times better than the runner-up
VERDICTS = ('effect-found', 'no-gap', 'unexplained')


@dataclass(frozen=True)
class Explanation:
    """
    What :func:`explain` or :func:`explain_cycles` found.

    verdict (one of VERDICTS) and why (``reason``); missing_effect and
    effect_parameters of the winner (None unless effect-found); nominal and
    augmented models (augmented None unless effect-found); main: the main
    metric's name; limit: the score within which a model fits; floor: the
    encoder's noise [rad] (None for a table); the metrics before (nominal) and
    after (augmented, or nominal again); where: the gap's place;
    candidates: every Fit, best first.
    """

    verdict: str
    reason: str
    missing_effect: str | None
    effect_parameters: dict | None
    nominal: ModelSpec
    augmented: ModelSpec | None
    main: str
    limit: float
    floor: float | None
    gap_before: dict
    gap_after: dict
    where: dict
    candidates: list

    def as_dict(self) -> dict:
        """Return the JSON document (augmented_model: null; the command sets its path)."""
        return {'verdict': self.verdict, 'reason': self.reason,
                'missing_effect': self.missing_effect,
                'effect_parameters': self.effect_parameters,
                'gap_before': self.gap_before, 'gap_after': self.gap_after,
                'main_metric': self.main, 'fit_limit': self.limit, 'noise_floor': self.floor,
                'where': self.where, 'candidates': [c.as_dict() for c in self.candidates],
                'augmented_model': None}

    def write_augmented(self, path, gains):
        """Write the augmented model under ``gains`` (the data's) to ``path``; its path or None."""
        if self.augmented is None:
            return None
        return self.augmented.with_gains(gains).to_yaml(path)


def nominal_from_runs(runs) -> ModelSpec:
    """Return the model the controller of the first run was designed with, under its gains."""
    return runs[0].settings.spec


def judge(nominal_score: float, limit: float, fits: list) -> tuple[str, object, str]:
    """
    Return (verdict, the winning Fit or None, reason) from the scores (module docstring).

    ``fits`` are sorted by score, best first.
    """
    if nominal_score <= limit:
        return 'no-gap', None, (f'the nominal model fits: {nominal_score:.3g} <= {limit:.3g}')
    best = fits[0] if fits else None
    if best is None or best.score > limit:
        score = 'none' if best is None else f'{best.name} {best.score:.3g}'
        return 'unexplained', None, (f'no candidate comes within {limit:.3g} (the nominal '
                                     f'model: {nominal_score:.3g}); best: {score}')
    runner = fits[1] if len(fits) > 1 else None
    if runner is not None and runner.score <= CLEARLY * best.score:     # a tie at 0 too
        return 'unexplained', None, (f'{best.name} ({best.score:.3g}) and {runner.name} '
                                     f'({runner.score:.3g}) fit about equally well')
    if nominal_score <= CLEARLY * best.score:
        return 'unexplained', None, f'{best.name} is not clearly better than the nominal model'
    after = f', next {runner.name} {runner.score:.3g}' if runner else ''
    return 'effect-found', best, (f'{best.name} scores {best.score:.3g} against '
                                  f'{nominal_score:.3g} for the nominal model{after}')


def candidate_names(names=None, exclude=()) -> list[str]:
    """
    Return the candidates to try: ``names`` (default: the whole library) less ``exclude``.

    ValueError (one line) for an unknown name or when none is left.
    """
    library = cands.library()
    names = list(library) if names is None else list(names)
    unknown = [n for n in [*names, *exclude] if n not in library]
    if unknown:
        raise ValueError(f"unknown candidate {unknown[0]!r}; known: {', '.join(library)}")
    names = [n for n in names if n not in exclude]
    if not names:
        raise ValueError('no candidate left to try')
    return names


def _explain(problem, nominal: ModelSpec, names, sweep, main: str) -> Explanation:
    """Fit the candidates ``names`` to ``problem``, judge, and return the Explanation."""
    nominal = replace(nominal, design=nominal.controller_model)   # fits vary the arm alone
    library = cands.library()
    tasks = [cands.Task(library[n], nominal, problem) for n in candidate_names(names)]
    if sweep is not None:
        fits = sweep.run(cands.fit, tasks, progress='fitting candidates')
    else:
        fits = [cands.fit(task) for task in tasks]
    fits.sort(key=lambda f: f.score)
    before = problem.gap(nominal)
    verdict, winner, reason = judge(before[main], problem.limit, fits)
    augmented = None
    if winner is not None:
        augmented = library[winner.name].apply(nominal, list(winner.parameters.values()))
        if augmented.design == augmented.arm:
            augmented = replace(augmented, design=None)
    return Explanation(
        verdict=verdict, reason=reason,
        missing_effect=winner.name if winner else None,
        effect_parameters=dict(winner.parameters) if winner else None,
        nominal=nominal, augmented=augmented, main=main, limit=problem.limit,
        floor=problem.floor,
        gap_before=before, gap_after=winner.gap_after if winner else before,
        where=problem.where(nominal), candidates=fits)


def explain(runs, nominal: ModelSpec | None = None, names=None, sweep=None) -> Explanation:
    """
    Find what model ``nominal`` misses in recorded ``runs`` (see the module docstring).

    nominal: the model to explain the data with (default: the controller's
    own model, :func:`nominal_from_runs`); names: the candidates tried
    (default: all of the library); sweep: a parallel.Sweep to fit on.
    """
    nominal = nominal_from_runs(runs) if nominal is None else nominal
    fit_set, test_set = hz.split(runs)
    J = nominal.controller_model.J
    problem = metrics.HorizonProblem(runs, fit_set, test_set, metrics.data_features(runs, J), J,
                                     nominal.effects.encoder_resolution)
    return _explain(problem, nominal, names, sweep, metrics.MAIN)


def explain_cycles(rows, nominal: ModelSpec | None = None, names=None,
                   sweep=None) -> Explanation:
    """
    Find what model ``nominal`` misses in a table of measured cycles (cycles.read_cycles).

    nominal: default the study's arm; the rows' poles give the gains.
    """
    nominal = ModelSpec() if nominal is None else nominal
    return _explain(cycles.CycleProblem(list(rows)), nominal, names, sweep, cycles.MAIN)


def transport_delay(runs, nominal: ModelSpec | None = None, sweep=None) -> dict | None:
    """
    Return how late the commands of the realtime ``runs`` acted, measured and fitted.

    None when no run is realtime. measured_ms: the commands' arrival after
    their samples, from the recorder's log (:func:`~friction_arm.gap.runs.latency_ms`);
    fitted_ms: ``transport_latency`` fitted to the positions
    with every command acting at its sample's time (``Run.answers``) [ms],
    on ``nominal`` (explain-gap passes its augmented model: the latency given
    what else was found; default: the controller's model); error_at_samples,
    error_as_arrived, error_fitted: the main metric [rad] on those runs with
    the commands at their samples, at their logged arrivals, and at their
    samples with the fitted latency; named: whether the latency clearly matters
    (error_at_samples more than CLEARLY times error_as_arrived): a transport
    delay the model of the loop does not have.

    The fitted latency is one constant, weighed where the arm moves most: when the
    latency varied (a stall at the start, say), it is the latency of those moments,
    not the mean, and error_fitted stays above error_as_arrived.
    """
    late = [r for r in runs if r.clock == 'realtime' and r.latency.size]
    if not late:
        return None
    found = explain([replace(r, commands=r.answers) for r in late], nominal,
                    ['transport_latency'], sweep)
    fit = found.candidates[0]
    before = found.gap_before[found.main]
    after = fit.gap_after[found.main] if fit.gap_after else float('inf')
    arrived = hz.rms(found.nominal, late, hz.split(late)[1])
    return {'measured_ms': latency_ms(late),
            'fitted_ms': float(fit.parameters['transport_latency']) * 1e3,
            'error_at_samples': before, 'error_as_arrived': arrived, 'error_fitted': after,
            'named': bool(before > CLEARLY * arrived)}
