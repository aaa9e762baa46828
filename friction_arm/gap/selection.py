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
parameters paid for, and a model fits within CYCLE_TOL.

When no single candidate fits, pairs are tried by forward selection: the
best single one with each other candidate, refitted jointly (its start from
the single fit) and scored alike. A pair counts only if it fits and scores
more than CLEARLY times better than every single candidate.

The contenders are the candidates that fit (singles, or pairs if no single
fits) and that the data cannot rank below the best: those within CLEARLY
of it, and every one within the noise floor (below the noise a ratio of
scores says nothing; a table of cycles, which has no floor, counts its
limit). A contender whose parameters hold another contender's
(``asymmetric_friction`` holds ``coulomb_negative``) is dropped: the
smaller one explains the data without the rest. The verdict:

- ``no-gap``: the nominal model fits;
- ``effect-found``: one contender is left, and it scores more than CLEARLY
  times better than the nominal model (a pair's ``missing_effect`` is
  "first + second");
- ``ambiguous``: two or more contenders are left (``tied``), the best
  clearly better than the nominal model: the data cannot tell them apart;
  :mod:`~friction_arm.gap.separation` designs the run that would (for
  recorded runs);
- ``unexplained``: anything else (a real gap that no candidate or pair
  closes). A wrong name is worse than none.

A torque offset o is the arm whose friction levels are o lower for
positive slip and o higher for negative: no position data can tell the two
apart, and the offset is the name given.

The runs of a realtime bag are replayed with the commands acting from their
arrival, the loop's own latency included. :func:`transport_delay` says how
much that latency matters: it fits ``transport_latency`` with every command
acting at its sample's time, as the model of the loop assumes, beside the
latency the arrivals give.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import candidates as cands, cycles, horizons as hz, metrics
from .runs import latency_ms
from .separation import separate
from ..model.spec import ModelSpec
from ..parallel import run_on

CLEARLY = 1.5         # a winner scores more than this many times better than the runner-up
VERDICTS = ('effect-found', 'no-gap', 'ambiguous', 'unexplained')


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
    candidates: every Fit, best first; pairs: the pairs' Fits, best first
    (empty when a single one fits); tied: the contenders' names when
    ambiguous; models: {name: fitted ModelSpec} of every candidate and pair;
    separation: the separating experiment when ambiguous
    (:func:`~friction_arm.gap.separation.separate`).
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
    pairs: list = field(default_factory=list)
    tied: list = field(default_factory=list)
    models: dict = field(default_factory=dict)
    separation: object = None

    def as_dict(self) -> dict:
        """Return the JSON document (augmented_model, experiment: null; the command sets them)."""
        return {'verdict': self.verdict, 'reason': self.reason,
                'missing_effect': self.missing_effect,
                'effect_parameters': self.effect_parameters,
                'gap_before': self.gap_before, 'gap_after': self.gap_after,
                'main_metric': self.main, 'fit_limit': self.limit, 'noise_floor': self.floor,
                'where': self.where, 'candidates': [c.as_dict() for c in self.candidates],
                'pairs': [c.as_dict() for c in self.pairs], 'tied': list(self.tied),
                'separation': self.separation.as_dict() if self.separation else None,
                'augmented_model': None}

    def write_augmented(self, path, gains):
        """Write the augmented model under ``gains`` (the data's) to ``path``; its path or None."""
        if self.augmented is None:
            return None
        return self.augmented.with_gains(gains).to_yaml(path)


def nominal_from_runs(runs) -> ModelSpec:
    """Return the model the controller of the first run was designed with, under its gains."""
    return runs[0].settings.spec


def needs_pairs(nominal_score: float, limit: float, fits: list) -> bool:
    """Whether pairs are tried: there is a gap and no single candidate fits."""
    return nominal_score > limit and bool(fits) and fits[0].score > limit


def contenders(fits: list, limit: float, floor: float) -> list:
    """
    Return the Fits that fit and that the data cannot rank below the best (module docstring).

    ``fits`` sorted by score; limit: the score within which a model fits;
    floor: the score below which the data rank nothing. A contender whose
    parameters hold another contender's is dropped.
    """
    close = [f for f in fits if f.score <= min(limit, max(floor, CLEARLY * fits[0].score))]
    return [f for f in close if not any(set(g.parameters) < set(f.parameters) for g in close)]


def judge(nominal_score: float, limit: float, floor: float | None, fits: list,
          pairs: list = ()) -> tuple[str, list, str]:
    """
    Return (verdict, the contenders, reason) from the scores (module docstring).

    limit: the score within which a model fits; floor: the noise floor (None:
    the limit stands for it); ``fits``, ``pairs``: sorted by score, best first.
    The contenders: the winner alone when effect-found, the tied ones when
    ambiguous, else none.
    """
    if nominal_score <= limit:
        return 'no-gap', [], f'the nominal model fits: {nominal_score:.3g} <= {limit:.3g}'
    if not fits:
        return 'unexplained', [], 'no candidate could be fitted'
    best, why = fits[0], ''
    group = fits
    if best.score > limit:
        group = [p for p in pairs if p.score <= limit and CLEARLY * p.score < best.score]
        tried = f'; best pair: {pairs[0].name} {pairs[0].score:.3g}' if pairs else ''
        if not group:
            return 'unexplained', [], (f'no candidate comes within {limit:.3g} (the nominal '
                                       f'model: {nominal_score:.3g}); best: {best.name} '
                                       f'{best.score:.3g}{tried}')
        why = (f' (no single candidate fits: best {best.name} {best.score:.3g} > '
               f'{limit:.3g})')
    floor = limit if floor is None else floor
    tied = contenders(group, limit, floor)
    if nominal_score <= CLEARLY * tied[0].score:
        return 'unexplained', [], f'{tied[0].name} is not clearly better than the nominal model'
    if len(tied) > 1:
        scores = ', '.join(f'{f.name} {f.score:.3g}' for f in tied)
        return 'ambiguous', tied, (f'the data cannot rank {scores} (within {CLEARLY:g}x of '
                                   f'the best or of the noise floor {floor:.3g}){why}')
    winner, = tied
    runner = next((f for f in group if f is not winner and f.score >= winner.score), None)
    after = f', next {runner.name} {runner.score:.3g}' if runner else ''
    return 'effect-found', tied, (f'{winner.name} scores {winner.score:.3g} against '
                                  f'{nominal_score:.3g} for the nominal model{after}{why}')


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


def _fit_all(tasks, sweep, progress: str) -> list:
    """Return the Fits of ``tasks`` (on ``sweep`` if given), best first."""
    return sorted(run_on(sweep, cands.fit, tasks, progress), key=lambda f: f.score)


def _pairs(fits, nominal, problem, sweep) -> tuple[list, dict]:
    """
    Return (the pairs' Fits, best first; {name: Candidate} of the pairs) of forward selection.

    ``fits``: the single Fits, best first; the best one that can make pairs
    (fitted, not measured) is fitted jointly with every other one that can
    make a pair with it (no shared parameter, fitted, not measured), each
    starting from the two single fits.
    """
    library = cands.library()
    usable = [f for f in fits if f.error is None and f.parameters and np.isfinite(f.score)
              and not library[f.name].measured]
    if not usable:
        return [], {}
    best, *others = usable
    first = library[best.name]
    joined = {}
    for other in others:
        try:
            pair = first.joined(library[other.name], nominal, list(best.parameters.values()),
                                list(other.parameters.values()))
        except ValueError:
            continue                        # one sharing a parameter
        joined[pair.name] = pair
    tasks = [cands.Task(c, nominal, problem, gap=False) for c in joined.values()]
    return _fit_all(tasks, sweep, 'fitting pairs'), joined


def _explain(problem, nominal: ModelSpec, names, sweep, main: str) -> Explanation:
    """Fit the candidates ``names`` (and pairs) to ``problem``, judge, return the Explanation."""
    nominal = replace(nominal, design=nominal.controller_model)   # fits vary the arm alone
    library = cands.library()
    names = candidate_names(names)
    fits = _fit_all([cands.Task(library[n], nominal, problem) for n in names], sweep,
                    'fitting candidates')
    before = problem.gap(nominal)
    pairs, joined = [], {}
    if needs_pairs(before[main], problem.limit, fits):
        pairs, joined = _pairs(fits, nominal, problem, sweep)
    verdict, chosen, reason = judge(before[main], problem.limit, problem.floor, fits, pairs)
    kinds = {**library, **joined}
    models = {f.name: kinds[f.name].apply(nominal, list(f.parameters.values()))
              for f in [*fits, *pairs] if f.parameters and f.error is None}
    winner = chosen[0] if verdict == 'effect-found' else None
    augmented = None
    if winner is not None:
        augmented = models[winner.name]
        if winner.gap_after is None:                       # a pair: its metrics now
            winner = replace(winner, gap_after=problem.gap(augmented))
            pairs = [winner if p.name == winner.name else p for p in pairs]
        if augmented.design == augmented.arm:
            augmented = replace(augmented, design=None)
    return Explanation(
        verdict=verdict, reason=reason,
        missing_effect=winner.name if winner else None,
        effect_parameters=dict(winner.parameters) if winner else None,
        nominal=nominal, augmented=augmented, main=main, limit=problem.limit,
        floor=problem.floor,
        gap_before=before, gap_after=winner.gap_after if winner else before,
        where=problem.where(nominal), candidates=fits, pairs=pairs,
        tied=[f.name for f in chosen] if verdict == 'ambiguous' else [], models=models)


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
    found = _explain(problem, nominal, names, sweep, metrics.MAIN)
    if found.verdict != 'ambiguous':
        return found
    tied = {name: found.models[name] for name in found.tied}
    return replace(found, separation=separate(tied, runs[0].settings, problem.floor, sweep))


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
