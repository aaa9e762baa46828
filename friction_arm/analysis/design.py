"""
Gains that avoid limit cycling: the design chart and a recommendation.

The design family is the study's: controller poles r exp(+-2 pi i / 3) and
observer poles alpha times those (:func:`friction_arm.model.gains.radius_gains`,
with the controller's model of the arm). Its limit cycles end at the fold
III; past it, in the pole radius, the loop has none. The chart holds

- the fold boundary r_fold(alpha), continued in (r, alpha)
  (:func:`friction_arm.analysis.fold_boundary.fold_boundary`), for the nominal
  arm; under uncertainty u, the fold of each sample of the arm (Fs, Fc, vs
  and D each within +-u of nominal, a Latin hypercube; the controller's
  model kept nominal) at each alpha of the chart, found by shooting the
  nominal fold cycle at the sample's arm just below the nominal fold and
  tracing its branch in r until it turns; the robust boundary is their
  maximum at each alpha (not defined where a sample's fold is not found);
- the steady-state error bound (:func:`~.equilibria.steady_state_bound`,
  the widest rest position of the arm) over a grid of (alpha, r).

With the compensation at the nominal arm, an arm whose static level Fs lies
below the compensated one is over-compensated: the compensation can push
harder than its friction holds, and its loop limit-cycles at every radius the
chart covers (:func:`infeasible` lists such arms). ``compensation="lower"``
designs the compensation for the low end of the uncertainty box instead
(:func:`lower_compensation`: Fs, Fc and vs at (1 - u) times nominal), so that
no sampled arm is over-compensated; the price is the friction left
uncompensated, which widens the equilibrium set and so the steady-state
error bound.

The recommendation, for an allowed steady-state error E and a margin M in the
pole radius, is at each alpha the smallest radius that is at least M past
the robust boundary and whose bound (the largest over the samples) is at
most E; of those, the one of least control effort. When the diagram at
START_ALPHA has no fold at all (so no boundary to continue; with the
compensation lowered the loop may have no cycles left), only the error bound
limits the radius, from R_RANGE's lower end up. Either way the recommended
gains are verified (:func:`~.verify.verify`) for the nominal arm and for
every sampled one, and the design is ``robust`` only when all of them come
out cycle-free; a recommendation that verify finds a cycle for (the
nominal arm or a sample) is withheld (``recommended`` None, the gains it
would have been under ``rejected``). Control effort is the
controller pole radius r: the feedback gains grow with it (n1 = -J r^2,
n2 = D - J r), and with them the torque per unit error and the noise the
encoder feeds into the torque. Ties go to the smaller alpha (the slower
observer). The recommended gains are then checked by
:func:`~.verify.verify`.

Every fold boundary is one task of the package's parallel map
(:class:`friction_arm.parallel.Sweep`), and so is every grid point.

The design is for the set point the spec holds (``spec.setpoint``; every
model of the chart, sampled or not, keeps it): the fold boundary, the error
bounds (of |x1 - y_d|) and the verification are at it. Where no effect
depends on the angle they are those of the set point 0.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq
from scipy.stats import qmc

from .equilibria import steady_state_bound
from .fold_boundary import fold_boundary, NoFold
from .verify import folds_on, shoot, simulated_cycles, trace_up, verify
from ..model.gains import radius_gains
from ..model.params import ModelError
from ..model.spec import ModelSpec
from ..sim.hybrid import DEFAULT_TOL

UNCERTAIN = ('Fs', 'Fc', 'vs', 'D')     # arm parameters varied by the uncertainty study
LOWERED = ('Fs', 'Fc', 'vs')            # compensated at the box's low end by compensation="lower"
COMPENSATIONS = ('nominal', 'lower')
START_ALPHA = 1.2                        # the boundary is first located here (where III is found)
R_RANGE = (2.0, 30.0)                    # r over which the fold is first located
GRID = (13, 15)                          # (alpha, r) points of the error-bound grid
SAMPLE_SHARES = (0.98, 0.9)   # of the nominal fold r, where a sample's fold cycle is sought
MAX_RADIUS = 1000.0           # 1/s: no gains past this pole radius (a 5 kHz loop is no longer
#                               the continuous one there); the doubling search stops at it
CAP = 3.0                     # a sample's branch still there at CAP x the nominal fold: no fold


def check_settings(alpha_lo: float, alpha_hi: float, max_error: float, margin: float,
                   uncertainty: float, compensation: str = 'nominal') -> None:
    """Raise a one-line ModelError for a setting of the design that cannot be used."""
    if compensation not in COMPENSATIONS:
        raise ModelError(f"compensation must be one of {', '.join(COMPENSATIONS)}, got "
                         f'{compensation!r}')
    if not (np.isfinite(alpha_lo) and np.isfinite(alpha_hi) and 0 < alpha_lo < alpha_hi):
        raise ModelError(f'need 0 < alpha-min < alpha-max, got [{alpha_lo}, {alpha_hi}]')
    if not (np.isfinite(max_error) and max_error > 0):
        raise ModelError(f'the allowed steady-state error must be positive, got {max_error}')
    if not (np.isfinite(margin) and margin >= 0):
        raise ModelError(f'the margin must be >= 0 in the pole radius, got {margin}')
    if not (np.isfinite(uncertainty) and 0 <= uncertainty < 1):
        raise ModelError(f'uncertainty must be in [0, 1), got {uncertainty}')


def family(spec: ModelSpec, r: float, alpha: float) -> ModelSpec:
    """Return ``spec`` with the design family's gains at pole radius r and ratio alpha."""
    return spec.with_gains(radius_gains(r, alpha, spec.controller_model))


def lower_compensation(spec: ModelSpec, share: float) -> ModelSpec:
    """
    Return ``spec`` with the controller's Fs, Fc and vs at (1 - share) times the arm's.

    The arm stays (it is the centre of the uncertainty box); the controller
    (its compensation and its observer's friction model; its J, D and eta
    as they were) is designed for the least friction of the box, so that no
    arm within +-share is compensated with more friction than it has.
    """
    return spec.replace(**{f'design.{name}': (1 - share) * getattr(spec.arm, name)
                           for name in LOWERED})


def uncertainty_samples(spec: ModelSpec, share: float, count: int, seed: int = 0) -> list:
    """
    Return ``count`` arms around ``spec``'s: Fs, Fc, vs, D each within +-share of nominal.

    A Latin hypercube (seeded), so that every parameter is spread over its
    whole interval; the controller's model stays the nominal arm. Samples
    with Fs <= Fc (no Stribeck drop) are moved to Fs = Fc * 1.001.
    """
    if count < 1 or share == 0:
        return []
    nominal = dataclasses.replace(spec, design=spec.controller_model)
    unit = qmc.LatinHypercube(d=len(UNCERTAIN), seed=seed).random(count)
    samples = []
    for row in unit:
        values = {name: nominal.value(name) * (1 + share * (2 * u - 1))
                  for name, u in zip(UNCERTAIN, row)}
        values['Fs'] = max(values['Fs'], 1.001 * values['Fc'])
        samples.append(nominal.replace(**values))
    return samples


def boundary_task(task) -> dict:
    """
    Return the nominal fold boundary and its fold cycles at the chart's alphas (a map task).

    {"alpha": [..], "r": [..]} with every point, and "folds": [(state, period,
    r)] at each of ``alphas``; {"no_fold": reason} when the diagram in r at
    START_ALPHA has no fold.
    """
    spec, alpha_lo, alpha_hi, alphas, tol = task
    try:
        boundary = fold_boundary(family(spec, 6.9, START_ALPHA), alpha_lo, alpha_hi, *R_RANGE,
                                 alphas=alphas, tol=tol)
    except NoFold as reason:
        return {'no_fold': str(reason)}
    points = boundary.points()
    return {'alpha': [p['alpha'] for p in points], 'r': [p['r'] for p in points],
            'folds': [boundary.fold_cycle(a) for a in alphas]}


def sample_fold_task(task) -> float:
    """
    Return the largest fold radius of a sampled arm's cycles at one alpha (a map task).

    The sample's cycles near the nominal fold are those that shooting finds
    from the nominal fold cycle at SAMPLE_SHARES of its radius and those that
    simulations from :func:`~.verify.starts` settle on at the nominal fold
    radius; each is traced towards larger r until its branch turns. Returns
    inf when a branch is still there at CAP times the nominal fold radius
    (the cycles outlive every gain the chart covers), NaN when no cycle is
    found near the nominal fold (the sample's fold lies lower, and the
    nominal one bounds it).
    """
    arm, alpha, (state, period, r_fold), tol = task
    cycles = []
    for share in SAMPLE_SHARES:
        spec = family(arm, share * r_fold, alpha)
        cycle = shoot(spec, (state, period), tol)
        cycles += [] if cycle is None else [(spec, cycle)]
    at_fold = family(arm, r_fold, alpha)
    cycles += [(at_fold, found.cycle) for found in simulated_cycles(at_fold, tol)]
    branches = [trace_up(spec, cycle, CAP * r_fold, np.inf, tol) for spec, cycle in cycles]
    if any(branch.ends != 'folded' for branch in branches):
        return float('inf')
    return max(folds_on(branches), default=float('nan'))


def verify_task(task) -> dict:
    """
    Return :func:`~.verify.verify` of one (spec, tol, fold) as JSON-ready data (a map task).

    ``fold``: the last fold at the gains' alpha when known, else None.
    """
    spec, tol, fold = task
    return verify(spec, tol, fold=fold).as_dict()


def bound_task(task) -> float:
    """Return the steady-state error bound [rad] of one (spec, r, alpha) (a map task)."""
    spec, r, alpha = task
    return steady_state_bound(family(spec, r, alpha))


@dataclass
class Chart:
    """
    The design chart over [alpha_lo, alpha_hi] (see the module docstring).

    alphas (m,): the grid of alpha; fold (m,): the nominal boundary r_fold
    there, fold_cycles: its fold cycles (state, period, r) at each alpha
    (none without a fold); robust (m,): the largest boundary over nominal and samples (NaN
    where a boundary does not reach); grid_r (k,), bounds (m, k): the
    nominal steady-state error bound [rad] at (alpha, r); curves: every
    boundary as {alpha: [..], r: [..]}, nominal first (none without a fold);
    no_fold: why there is no boundary (None when there is one).
    """

    spec: ModelSpec
    alphas: np.ndarray
    fold: np.ndarray
    robust: np.ndarray
    grid_r: np.ndarray
    bounds: np.ndarray
    curves: list
    fold_cycles: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    uncertainty: float = 0.0
    no_fold: str | None = None

    def fold_at(self, alpha: float):
        """Return the nominal fold cycle (state, period, r) at grid value ``alpha``, or None."""
        hits = [fold for a, fold in zip(self.alphas, self.fold_cycles) if a == alpha]
        return hits[0] if hits else None


def chart(spec: ModelSpec, alpha_lo: float, alpha_hi: float, sweep, *, uncertainty: float = 0.0,
          samples: int = 8, tol: float = DEFAULT_TOL) -> Chart:
    """
    Compute the design chart of ``spec``'s arm over alpha in [alpha_lo, alpha_hi].

    ``sweep`` is a :class:`friction_arm.parallel.Sweep`; every fold
    boundary (nominal and one per uncertainty sample) and every grid point
    of the error bound is one of its tasks.
    """
    alphas = np.linspace(alpha_lo, alpha_hi, GRID[0])
    arms = uncertainty_samples(spec, uncertainty, samples)
    nominal, = sweep.run(boundary_task, [(spec, alpha_lo, alpha_hi, tuple(alphas), tol)],
                         progress='fold boundary')
    if 'no_fold' in nominal:
        return _chart_without_fold(spec, alphas, arms, sweep, uncertainty, nominal['no_fold'])
    folds = sweep.run(sample_fold_task, [(arm, a, fold, tol) for arm in arms
                                         for a, fold in zip(alphas, nominal['folds'])],
                      progress='fold under uncertainty')
    on_grid = np.vstack([[fold[2] for fold in nominal['folds']],
                         np.reshape(folds, (len(arms), alphas.size))])
    robust = np.nanmax(on_grid, axis=0)       # NaN: no sample cycle near the nominal fold
    curves = [{'alpha': nominal['alpha'], 'r': nominal['r']}] + \
        [{'alpha': alphas.tolist(), 'r': row.tolist()} for row in on_grid[1:]]
    finite = np.where(np.isfinite(on_grid), on_grid, np.nan)
    grid_r = np.linspace(0.5 * on_grid[0].min(), 1.25 * np.nanmax(finite), GRID[1])
    bounds = _bounds(spec, alphas, grid_r, sweep)
    return Chart(spec, alphas, on_grid[0], robust, grid_r, bounds, curves, nominal['folds'],
                 arms, uncertainty)


def _bounds(spec: ModelSpec, alphas: np.ndarray, grid_r: np.ndarray, sweep) -> np.ndarray:
    """Return the nominal steady-state error bounds (alphas.size, grid_r.size) [rad]."""
    return np.array(sweep.run(bound_task, [(spec, r, a) for a in alphas for r in grid_r],
                              progress='error bounds')).reshape(alphas.size, grid_r.size)


def _chart_without_fold(spec: ModelSpec, alphas: np.ndarray, arms: list, sweep,
                        uncertainty: float, reason: str) -> Chart:
    """Return the chart when there is no fold boundary: error bounds over R_RANGE only."""
    grid_r = np.linspace(*R_RANGE, GRID[1])
    none = np.full(alphas.size, np.nan)
    return Chart(spec, alphas, none, none.copy(), grid_r, _bounds(spec, alphas, grid_r, sweep),
                 [], [], arms, uncertainty, reason)


def worst_bound(chart_: Chart, r: float, alpha: float) -> float:
    """Return the largest steady-state error bound [rad] over the nominal arm and the samples."""
    return max(steady_state_bound(family(s, r, alpha)) for s in [chart_.spec] + chart_.samples)


def smallest_radius(chart_: Chart, alpha: float, r_min: float, max_error: float) -> float:
    """
    Return the smallest r >= r_min whose worst steady-state error bound is at most max_error.

    The bound falls as r grows (the gains hold the arm closer); the radius is
    found by doubling up to MAX_RADIUS, then by Brent's method to 1e-6
    relative. ModelError when no radius up to MAX_RADIUS is enough.
    """
    def excess(r):
        return worst_bound(chart_, r, alpha) - max_error
    if excess(r_min) <= 0:
        return r_min
    hi = r_min
    while hi < MAX_RADIUS:
        hi = min(2.0 * hi, MAX_RADIUS)
        if excess(hi) <= 0:
            return brentq(excess, hi / 2, hi, rtol=1e-6)
    raise ModelError(f'no pole radius up to {MAX_RADIUS:g} keeps the steady-state error bound '
                     f'within {max_error:g} rad at alpha {alpha:g}')


def recommend(chart_: Chart, max_error: float, margin: float) -> dict | None:
    """
    Return the recommended gains: least pole radius past the robust boundary by ``margin``.

    Keys: r, alpha, N, L, controller_poles, observer_poles,
    steady_state_error_bound (the worst over the samples, <= max_error),
    controller_model (the arm parameters the controller is to be designed
    with: its model.* parameters).
    None when at every alpha some sampled arm keeps limit cycles up to CAP
    times the nominal fold radius (see :func:`infeasible`). Without a fold
    boundary (``chart_.no_fold``) the radius starts at R_RANGE's lower end.
    """
    lowest_r = np.full(chart_.alphas.size, R_RANGE[0]) if chart_.no_fold else \
        chart_.robust + margin                         # no radius below this is allowed
    usable = np.flatnonzero(np.isfinite(lowest_r))
    if usable.size == 0:
        return None
    best = (np.inf, np.nan)
    for k in sorted(usable, key=lambda k: (lowest_r[k], chart_.alphas[k])):
        lowest = lowest_r[k]
        if lowest >= best[0]:
            break
        best = min(best, (smallest_radius(chart_, chart_.alphas[k], lowest, max_error),
                          chart_.alphas[k]))
    r, alpha = best
    spec = family(chart_.spec, r, alpha)
    return {'r': r, 'alpha': float(alpha), 'N': list(spec.gains.N), 'L': list(spec.gains.L),
            'controller_poles': list(spec.controller_poles),
            'observer_poles': list(spec.observer_poles),
            'steady_state_error_bound': worst_bound(chart_, r, alpha),
            'controller_model': chart_.spec.controller_model.as_dict()}


def infeasible(chart_: Chart) -> list[dict]:
    """
    Return the sampled arms whose cycles outlive CAP times the nominal fold, with where.

    Each {"parameters": {Fs, Fc, vs, D}, "alphas": [..]}: at those alphas a
    branch of the arm's cycles was still there at CAP times the nominal fold
    radius (in the study's arm, those with a static level Fs below the one
    the compensation uses: it pushes harder than friction holds).
    """
    out = []
    for arm, curve in zip(chart_.samples, chart_.curves[1:]):
        alphas = [a for a, r in zip(curve['alpha'], curve['r']) if r == np.inf]
        if alphas:
            out.append({'parameters': {name: arm.value(name) for name in UNCERTAIN},
                        'alphas': alphas})
    return out


def design(spec: ModelSpec, alpha_lo: float, alpha_hi: float, max_error: float, sweep, *,
           uncertainty: float = 0.0, margin: float = 1.0, samples: int = 8,
           compensation: str = 'nominal', tol: float = DEFAULT_TOL) -> tuple[Chart, dict]:
    """
    Compute the chart, the recommendation and its verification: (chart, JSON-ready dict).

    The dict has the keys ``fold_curve`` ([{alpha, r}], nominal; empty and
    ``no_fold`` the reason when there is none), ``robust_fold_curve`` (the
    same under uncertainty), ``recommended`` (None when no alpha is robust
    or verify rejects it), ``rejected`` (the gains recommended and withheld
    because verify found a cycle for an arm, else None), ``verified``
    (:func:`~.verify.verify` of those gains for the nominal arm; None when
    there was nothing to verify), ``verified_samples`` (verify's verdict
    for each sampled arm at those gains), ``robust`` (a recommendation
    stands: verify found no cycle for the nominal arm or any sample; with
    no uncertainty, for the nominal arm only), ``cycling_arms``
    (:func:`infeasible`), ``model`` (the model designed for, with the
    controller's part), ``setpoint`` (the set point it holds [rad]) and
    the settings.

    ``compensation``: "nominal" (the controller's model as in ``spec``) or
    "lower" (:func:`lower_compensation` by ``uncertainty``); the chart's
    ``spec`` is the model designed for.
    """
    check_settings(alpha_lo, alpha_hi, max_error, margin, uncertainty, compensation)
    if compensation == 'lower':
        spec = lower_compensation(spec, uncertainty)
    chart_ = chart(spec, alpha_lo, alpha_hi, sweep, uncertainty=uncertainty, samples=samples,
                   tol=tol)
    recommended = recommend(chart_, max_error, margin)
    checks, rejected = [], None
    if recommended is not None:
        r, alpha = recommended['r'], recommended['alpha']
        known = [chart_.fold_at(alpha)] + [None] * len(chart_.samples)   # the nominal arm's
        checks = sweep.run(verify_task, [(family(arm, r, alpha), tol, fold) for arm, fold
                                         in zip([chart_.spec] + chart_.samples, known)],
                           progress='verify the recommendation')
        if any(check['verdict'] != 'cycle-free' for check in checks):
            recommended, rejected = None, recommended
    points = [{'alpha': a, 'r': r} for curve in chart_.curves[:1]
              for a, r in zip(curve['alpha'], curve['r'])]
    robust = [{'alpha': float(a), 'r': float(r)} for a, r in zip(chart_.alphas, chart_.robust)
              if np.isfinite(r)]
    return chart_, {
        'fold_curve': points, 'robust_fold_curve': robust, 'no_fold': chart_.no_fold,
        'recommended': recommended, 'rejected': rejected,
        'verified': checks[0] if checks else None,
        'verified_samples': [{'parameters': {name: arm.value(name) for name in UNCERTAIN},
                              'verdict': check['verdict'],
                              'peaks': [c['peak'] for c in check['limit_cycles']]}
                             for arm, check in zip(chart_.samples, checks[1:])],
        'robust': recommended is not None,
        'cycling_arms': infeasible(chart_),
        'model': chart_.spec.as_mapping(),
        'setpoint': chart_.spec.setpoint,
        'settings': {'alpha_range': [alpha_lo, alpha_hi], 'max_steady_state_error': max_error,
                     'margin': margin, 'uncertainty': uncertainty, 'compensation': compensation,
                     'samples': len(chart_.samples), 'uncertain_parameters': list(UNCERTAIN)},
    }
