"""
The model-gap workflow on rigs nobody here built: effects at any angle, two at once, ties.

Every rig is test/independent_arm.py (its own integrator, a continuous-time
controller, its own laws for every effect, noise 1.5e-5 rad quantised to the
rig's encoder) with effects drawn at random (seeded): the angles, signs and
sizes a real rig has and nobody chose. Three runs of 1 s per rig, as a lab
would take them: gains of r = 10 from the study's start, the study's row-1
gains from the start mirrored (-3.1 rad), the study's large gains from 0.6 rad.
The workflow is told nothing. It must name the effect (or the pair) and bring
its parameters back within 20 % (angles within 0.1 rad), and say
``unexplained`` for an effect outside its library (a shaking base).

The tie: an unbalance with its heavy side near the horizontal, seen only over
a small angle, is a constant torque there; gravity and an offset both fit.
Recorded from the plant and controller nodes, the verdict is ``ambiguous``; the
separating experiment it writes, run by the nodes on the same arm, settles it.
"""

from __future__ import annotations

import json
import math

from conftest import next_domain, rclpy_available
from friction_arm.gap import metrics
import numpy as np
import pytest
import yaml

SEED = 20261223
DURATION = 1.0
RUNS = (  # (controller poles, observer poles), x(0) = xhat(0) but for the study's start
    (((-5.0, 8.660254), (-6.0, 10.392305)), (3.1, 0.0), (3.0, 0.0)),
    (((-2.519, 1.911), (-2.519, 1.198)), (-3.1, 0.0), (-3.0, 0.0)),
    (((-10.0, 4.0), (-12.0, 4.0)), (0.6, 0.0), (0.6, 0.0)),
)
PARAMETER_TOL = 0.2       # relative
ANGLE_TOL = 0.1           # rad
SHRINK = 5.0


def draw(rng) -> dict:
    """
    Return {rig: (the independent arm's effects, the names expected, their values)}.

    A periodic effect's values are its period and, under ``wave``, the
    independent arm's (amplitude, wavenumber, angle of its peak): the
    package's amplitude and phase are checked on the curve they give.
    """
    def u(lo, hi):
        return float(rng.uniform(lo, hi))

    def sign():
        return float(rng.choice([-1.0, 1.0]))

    dfc, dfs = -u(0.03, 0.06), -u(0.04, 0.07)
    gravity, heavy = sign() * u(0.1, 0.3), sign() * u(0.4, 1.0)
    pair = (sign() * u(0.1, 0.2), u(-0.6, 0.6), u(0.8, 1.2))
    ripple, ripple_period = sign() * u(0.15, 0.3), u(0.1, 0.4)
    ripple_peak = u(0.0, ripple_period)

    return {
        'asymmetric': ({'dFc_neg': dfc, 'dFs_neg': dfs}, 'asymmetric_friction',
                       {'coulomb_negative': dfc, 'static_negative': dfs}),
        'unbalance': ({'gravity': gravity, 'heavy': heavy}, 'gravity',
                      {'gravity': gravity, 'gravity_angle': -heavy}),
        'unbalance_saturation': ({'gravity': pair[0], 'heavy': pair[1], 'saturation': pair[2]},
                                 'gravity + torque_saturation',
                                 {'gravity': pair[0], 'gravity_angle': -pair[1],
                                  'torque_saturation': pair[2]}),
        'ripple': ({'bind': (ripple, 2 * math.pi / ripple_period, ripple_peak)},
                   'friction_ripple', {'friction_ripple_period': ripple_period,
                                       'wave': (ripple, 2 * math.pi / ripple_period,
                                                ripple_peak)}),
        'shaking_base': ({'shake': (u(0.02, 0.04), u(4.0, 9.0))}, None, None),
    }


RIGS = draw(np.random.default_rng(SEED))


def record(folder, name, effects, runs=RUNS):
    """Write the bags of the independent arm with ``effects`` for ``runs``; return them."""
    from friction_arm.bags import write_experiment
    from friction_arm.model.controller import ControllerSettings
    from friction_arm.model.gains import gains_from_poles
    from independent_arm import Arm, Ctrl, run

    bags = []
    for i, (poles, x0, xhat0) in enumerate(runs):
        gains = gains_from_poles(*poles)
        r = run(Arm(**effects), Ctrl(gains.N, gains.L), x0, xhat0, DURATION, noise_std=1.5e-5,
                seed=SEED + i)
        bags.append(write_experiment(
            folder / f'{name}_{i}', r['t'], r['y'], torque=r['u'],
            configs=[(0.0, ControllerSettings(gains=gains).as_config())], effort=r['w'],
            estimate=r['xhat']))
    return bags


@pytest.fixture(scope='module')
def sweep():
    from friction_arm.parallel import Sweep

    with Sweep(workers=2) as s:
        yield s


def _explain(bags, sweep):
    from friction_arm.gap.runs import runs_from_bags
    from friction_arm.gap.selection import explain

    return explain(runs_from_bags(bags), sweep=sweep)


def _angle_error(a: float, b: float) -> float:
    """Return |a - b| [rad] modulo a whole turn."""
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _wave_error(fitted: dict, wave) -> float:
    """
    Return how far the fitted ripple's curve lies from the arm's, relative to its amplitude.

    The package's r sin(2 pi x1 / period + phase) against the independent
    arm's b cos(k (x1 - peak)), largest difference over x1 in [-3.1, 3.1] rad
    (the angles the runs cover), over |b|.
    """
    b, k, peak = wave
    x1 = np.linspace(-3.1, 3.1, 2001)
    r = fitted['friction_ripple'] * np.sin(2 * np.pi * x1 / fitted['friction_ripple_period']
                                           + fitted['friction_ripple_phase'])
    return float(np.max(np.abs(r - b * np.cos(k * (x1 - peak)))) / abs(b))


@pytest.mark.parametrize('rig', RIGS)
def test_a_rig_we_did_not_build_is_explained_or_unexplained(rig, sweep, tmp_path):
    effects, name, true = RIGS[rig]
    result = _explain(record(tmp_path, rig, effects), sweep)
    if name is None:                      # an effect outside the library: no name
        assert result.verdict == 'unexplained', result.reason
        assert result.missing_effect is None and result.augmented is None
        return
    assert result.verdict == 'effect-found', result.reason
    assert set(result.missing_effect.split(' + ')) == set(name.split(' + ')), result.reason
    for parameter, value in true.items():
        if parameter == 'wave':
            assert _wave_error(result.effect_parameters, value) < PARAMETER_TOL
            continue
        fitted = result.effect_parameters[parameter]
        if parameter.endswith('_angle'):
            assert _angle_error(fitted, value) < ANGLE_TOL, parameter
        else:
            assert fitted == pytest.approx(value, rel=PARAMETER_TOL), parameter
    before, after = result.gap_before[metrics.MAIN], result.gap_after[metrics.MAIN]
    assert before >= SHRINK * after, (before, after)
    wave = ['friction_ripple', 'friction_ripple_phase'] if 'wave' in true else []
    names = [n for n in true if n != 'wave'] + wave
    assert result.augmented.effects.active() == sorted(
        names, key=list(result.augmented.effects.as_dict()).index)
    if ' + ' in name:
        assert 'no single candidate fits' in result.reason and result.pairs


TIE = {'gravity': 0.2, 'gravity_angle': 1.45}     # heavy side near the horizontal
TIE_RUN = {'duration': 1.5, 'initial_state': [0.3, 0.0], 'initial_estimate': [0.3, 0.0],
           'controller_poles': [-10.0, 4.0], 'observer_poles': [-12.0, 4.0]}


@pytest.mark.ros
@pytest.mark.skipif(not rclpy_available(), reason='rclpy (ros-jazzy wheels) missing')
def test_a_tie_is_ambiguous_and_its_separating_experiment_settles_it(sweep, tmp_path, capsys):
    """
    Node bags of an unbalance seen over 0.3 rad: ambiguous, and the proposed run settles it.

    The first run (the large gains from 0.3 rad) never leaves the angles where
    -0.2 sin(x1 + 1.45) is about constant: gravity and torque_offset both fit
    within the limit, so the verdict is ambiguous with both tied and no name;
    the command writes the separating experiment, which loads as a config and
    runs on the nodes as it is (here with the arm's hidden unbalance, as the
    rig has it). Its bag with the first: gravity, the angle within 0.1 rad.
    """
    from friction_arm.cli import main
    from friction_arm.experiment.config import load_config
    from friction_arm.experiment.runner import run_experiment

    def record_nodes(doc, name):
        config = tmp_path / f'{name}.yaml'
        config.write_text(yaml.safe_dump({**doc, 'effects': TIE}))
        run_experiment(load_config(config), tmp_path / name, domain_id=next_domain(),
                       quiet=True)
        return str(tmp_path / name)

    first = record_nodes(TIE_RUN, 'first')
    out, experiment = tmp_path / 'gap.json', tmp_path / 'separate.yaml'
    address = ['--scheduler', sweep.cluster.scheduler_address]
    assert main(['explain-gap', first, '--json', str(out), '--experiment', str(experiment),
                 '--report', str(tmp_path / 'report'), *address]) == 0
    result = json.loads(out.read_text())
    assert result['verdict'] == 'ambiguous', result['reason']
    assert set(result['tied']) == {'gravity', 'torque_offset'}
    assert result['missing_effect'] is None and result['augmented_model'] is None
    assert result['separation']['separates'] and result['separation']['experiment'] == str(
        experiment)
    assert 'to separate gravity and torque_offset' in capsys.readouterr().out
    assert (tmp_path / 'report' / 'separation.png').stat().st_size > 1000
    doc = yaml.safe_load(experiment.read_text())
    load_config(experiment)                                     # runs as it is
    second = record_nodes(doc, 'second')
    assert main(['explain-gap', first, second, '--json', str(out), *address]) == 0
    settled = json.loads(out.read_text())
    assert settled['verdict'] == 'effect-found', settled['reason']
    assert settled['missing_effect'] == 'gravity'
    assert settled['effect_parameters']['gravity'] == pytest.approx(0.2, rel=PARAMETER_TOL)
    assert _angle_error(settled['effect_parameters']['gravity_angle'], 1.45) < ANGLE_TOL


def test_a_separating_run_is_a_config_the_experiment_takes(tmp_path):
    """
    Separation.config loads as an experiment config with the run's gains, limit and start.

    A proposal of gains of r = 5 under a torque limit: the config gives the
    same gains, limit, start and controller model back; a run no model could
    simulate is null in the JSON, and the summary and report of a tie that no
    run separates say so (no crash on a missing contrast).
    """
    from friction_arm.commands.explain_gap import summary
    from friction_arm.experiment.config import load_config
    from friction_arm.gap.separation import proposals, Separation
    from friction_arm.model.controller import ControllerSettings

    settings = ControllerSettings(torque_limit=2.0)
    runs = proposals(settings)
    assert len({p.label for p in runs}) == len(runs) == 18
    chosen = next(p for p in runs if p.label == 'start x1 = -3.1 rad, gains of r = 5')
    sep = Separation(chosen, 120.0, {chosen.label: 120.0, 'other': float('nan')},
                     np.zeros(0), {})
    config = tmp_path / 'separate.yaml'
    config.write_text(yaml.safe_dump(sep.config('separates a and b')))
    cfg = load_config(config)
    assert cfg.settings.gains == chosen.settings.gains and cfg.settings.torque_limit == 2.0
    assert cfg.initial_state == cfg.initial_estimate == (-3.1, 0.0)
    assert cfg.settings.params == settings.params and cfg.effects.active() == []
    assert sep.as_dict()['contrasts']['other'] is None
    result = {'verdict': 'ambiguous', 'reason': 'r', 'missing_effect': None, 'tied': ['a', 'b'],
              'separation': Separation(None, float('nan'), {}, np.zeros(0), {}).as_dict(),
              'main_metric': 'm', 'gap_before': {'m': 1.0}, 'gap_after': {'m': 1.0},
              'fit_limit': 0.1, 'augmented_model': None, 'where': {'rows': [{'row': 1}]}}
    assert 'no run of the library separates a and b (none could be simulated)' in \
        summary(result)
