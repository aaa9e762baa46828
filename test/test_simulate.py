"""Exact simulation of the loop and the measurement of its response (issue 2)."""

import importlib.util
from pathlib import Path
import sys

from friction_arm.analysis import response
from friction_arm.analysis.equilibria import steady_state_bound
from friction_arm.model import ArmParams, Gains, gains_from_poles, loop
from friction_arm.model.friction import BREAK_NEG, BREAK_POS, STICK
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import concatenate, simulate
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

P = ArmParams()
TOL = 1e-9
ROW1 = Gains((-0.26, -0.06), (2.3077, 1.4793))
LARGE = Gains((-3.016, -0.449), (21.2677, 101.8901))
XI0 = np.array([3.1, 0.0, 3.0, 0.0])
NEAR_CYCLE = np.array([0.05, 0.0, 0.0, 0.0])   # arm displaced, observer at rest: on the cycle
BAND_MODES = (STICK, BREAK_NEG, BREAK_POS)     # arm branches inside |x2| <= eta


@pytest.fixture(scope='module')
def row1():
    return simulate(ModelSpec(gains=ROW1), XI0, 40.0, TOL)


@pytest.fixture(scope='module')
def large():
    return simulate(ModelSpec(gains=LARGE), XI0, 20.0, TOL)


def _benchmark():
    """Return the benchmark module: its restarted solve_ivp baseline is the reference."""
    path = Path(__file__).resolve().parents[1] / 'benchmarks' / 'simulate.py'
    spec = importlib.util.spec_from_file_location('benchmark_simulate', path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module                 # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _modes_at(traj, xi0_mode, times):
    """Return the mode in force at each time (after the last event at or before it)."""
    i = np.searchsorted(traj.events.t, times, side='right') - 1
    return np.where(i >= 0, traj.events.after[np.clip(i, 0, None)], xi0_mode)


# ---- the reference results ---------------------------------------------------

def test_first_reference_row_by_simulation(row1):
    cycle = response.limit_cycle(row1)
    assert cycle['amplitude'] == pytest.approx(0.2082, rel=5e-3)
    assert cycle['period'] == pytest.approx(2.2292, rel=5e-3)


@pytest.mark.parametrize('observer, amplitude, period', [
    ((-6.519, 1.260), 0.0527, 0.8915),
    ((-12.0, 4.0), 0.0484, 0.8363),
])
def test_last_two_reference_rows_coexist_with_the_equilibrium_set(observer, amplitude, period):
    gains = gains_from_poles((-7.0, 3.0), observer, P)
    cycle = response.limit_cycle(simulate(ModelSpec(gains=gains), NEAR_CYCLE, 20.0, TOL))
    assert cycle['amplitude'] == pytest.approx(amplitude, rel=5e-3)
    assert cycle['period'] == pytest.approx(period, rel=5e-3)
    # from the standard start the same gains come to rest on the equilibrium set
    rest = simulate(ModelSpec(gains=gains), XI0, 20.0, TOL)
    assert response.limit_cycle(rest) is None
    assert response.steady_state_error(rest) <= steady_state_bound(ModelSpec(gains=gains))


def test_large_gains_settle_inside_the_bound(large):
    bound = steady_state_bound(ModelSpec(gains=LARGE))
    assert bound == pytest.approx(2.6e-6, rel=0.01)
    assert response.limit_cycle(large) is None
    error = response.steady_state_error(large)
    # the reference quotes about 1.57e-6; this model settles at 6.2e-7, also inside the bound
    assert 1e-7 < error <= bound
    assert abs(large.final_state[1]) <= P.eta


# ---- properties of the exact simulation --------------------------------------------------

def test_events_lie_on_their_switching_surface(row1):
    p = ModelSpec(gains=ROW1).kernel_parameters
    g = np.empty(loop.N_GUARDS)
    assert len(row1.events) > 100
    for t, k, before in zip(row1.events.t, row1.events.surface, row1.events.before):
        i = np.searchsorted(row1.t, t)
        assert row1.t[i] == t                       # event states are recorded
        loop.guards(before, 0.0, row1.xi[i], p, g, True)
        assert abs(g[k]) <= TOL


def test_turning_points_are_zero_crossings_of_x2(row1):
    assert row1.extrema_t.size > 20
    assert np.all(np.abs(row1.extrema_xi[:, 1]) <= 1e-9)


def test_odd_symmetry(row1):
    mirror = simulate(ModelSpec(gains=ROW1), -XI0, 40.0, TOL)
    assert mirror.t.size == row1.t.size
    np.testing.assert_allclose(mirror.xi, -row1.xi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mirror.events.t, row1.events.t, rtol=0, atol=1e-12)


def test_stick_phases_stay_in_the_band(row1):
    p = ModelSpec(gains=ROW1).kernel_parameters
    modes = _modes_at(row1, loop.mode_at(0.0, XI0, p), row1.t)
    in_band = np.isin(modes // loop.N_BRANCHES, BAND_MODES)
    entering = np.isin(row1.events.after // loop.N_BRANCHES, BAND_MODES)
    assert entering.sum() > 30 and in_band.sum() > 30      # the cycle of row 1 sticks
    assert np.all(np.abs(row1.xi[in_band, 1]) <= P.eta * (1 + 1e-9))


def test_recorded_steps_satisfy_the_ode(row1):
    """Each recorded step, re-integrated in its mode by DOP853 at 1e-12, lands on the next one."""
    p = ModelSpec(gains=ROW1).kernel_parameters
    out = np.empty(4)

    def field(t, y, mode):
        loop.rhs(mode, 0.0, y, p, out, True)
        return out.copy()

    ends = set(row1.events.t.tolist())
    modes = _modes_at(row1, loop.mode_at(0.0, XI0, p), row1.t)
    checked = 0
    for i in range(0, row1.t.size - 1, 7):
        if row1.t[i + 1] in ends:           # the step ends with a switch: mode changes there
            continue
        sol = solve_ivp(field, (row1.t[i], row1.t[i + 1]), row1.xi[i], method='DOP853',
                        rtol=1e-12, atol=1e-12, args=(int(modes[i]),))
        np.testing.assert_allclose(sol.y[:, -1], row1.xi[i + 1], rtol=1e-7, atol=1e-9)
        checked += 1
    assert checked > 200


def test_agrees_with_restarted_solve_ivp():
    bench = _benchmark()
    ours = simulate(ModelSpec(gains=ROW1), XI0, 6.0, TOL)
    ref = bench.baseline(P, ROW1, XI0, 6.0, TOL)
    assert ours.events.surface.tolist() == ref.event_surface.tolist()
    np.testing.assert_allclose(ours.events.t, ref.event_t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours.final_state, ref.final_state, rtol=1e-5, atol=1e-6)


def test_continuation_in_chunks_matches_one_run(row1):
    parts, state, mode = [], XI0, None
    for t0, t1 in zip(np.arange(0.0, 40.0, 5.0), np.arange(5.0, 40.1, 5.0)):
        parts.append(simulate(ModelSpec(gains=ROW1), state, t1, TOL, t0=t0, mode=mode))
        state, mode = parts[-1].final_state, parts[-1].mode
    joined = concatenate(parts)
    assert np.all(np.diff(joined.t) > 0)
    assert len(joined.events) == len(row1.events)
    np.testing.assert_allclose(joined.events.t, row1.events.t, atol=1e-6)
    chunked, whole = response.limit_cycle(joined), response.limit_cycle(row1)
    for key in ('amplitude', 'period'):
        assert chunked[key] == pytest.approx(whole[key], rel=1e-6)
    for key in ('amplitude_spread', 'period_spread'):        # both at the integration error
        assert chunked[key] == pytest.approx(whole[key], abs=1e-8)


# ---- measuring responses from samples --------------------------------------------------

def _encoder(traj, rate=5000.0, resolution=response.ENCODER_RESOLUTION):
    """x1 sampled at ``rate`` and quantised like the rig's encoder (cubic Hermite in between)."""
    t = np.arange(traj.t[0], traj.t[-1], 1.0 / rate)
    x1 = CubicHermiteSpline(traj.t, traj.xi[:, 0], traj.xi[:, 1])(t)
    return t, np.round(x1 / resolution) * resolution


def test_cycle_from_encoder_samples_matches_the_exact_one(row1):
    exact = response.limit_cycle(row1)
    sampled = response.limit_cycle(_encoder(row1))
    assert sampled['amplitude'] == pytest.approx(exact['amplitude'],
                                                 abs=2 * response.ENCODER_RESOLUTION)
    assert sampled['period'] == pytest.approx(exact['period'], rel=1e-3)
    t = row1.t
    with_velocity = response.limit_cycle((t, row1.xi[:, 0], row1.xi[:, 1]))
    assert with_velocity['period'] == pytest.approx(exact['period'], rel=1e-2)


def test_settled_encoder_record_has_no_cycle_and_a_steady_error(large):
    t, x1 = _encoder(large)
    assert response.limit_cycle((t, x1)) is None
    assert response.steady_state_error((t, x1)) == pytest.approx(
        0.0, abs=response.ENCODER_RESOLUTION)


def test_decaying_and_growing_oscillations_are_not_cycles():
    t = np.linspace(0.0, 40.0, 200001)
    steady = np.sin(2 * np.pi * t / 2.0) * 0.2
    cycle = response.limit_cycle((t, steady))
    assert (cycle['amplitude'], cycle['period']) == pytest.approx((0.2, 2.0), rel=1e-3)
    assert response.limit_cycle((t, steady * np.exp(-t / 20))) is None
    assert response.limit_cycle((t, steady * np.exp((t - 40) / 20))) is None
    stops_late = np.where(t < 25, steady, 0.01)     # rests for the last 15 s of the 20 s tail
    assert response.limit_cycle((t, stops_late)) is None
    assert response.steady_state_error((t, stops_late)) is None
    stops_early = np.where(t < 15, steady, 0.01)
    assert response.limit_cycle((t, stops_early)) is None
    assert response.steady_state_error((t, stops_early)) == pytest.approx(0.01)
    assert response.steady_state_error((t, steady)) is None


def test_a_jittery_cycle_is_measured_with_the_spread_of_its_peaks():
    """
    Peaks and periods that jitter (a realtime loop): measured, the spreads reported.

    A 2 s cycle of 0.2 rad whose every swing has its own peak (0.2 + 1e-3 z) and period
    (2 + 2e-3 z), z standard normal, and encoder noise of 1e-5 rad (more than an encoder
    count from peak to peak): few maxima lie within 1e-3 of the swing of the highest, too
    few to span the record (a tolerance for noise-free data finds no cycle); with the
    jitter and the noise from the data it is measured, the period within 1e-3, the
    spreads (robust, of 9 periods) within 35 % and 30 %.
    Alternate peaks of 0.2 and 0.15 (two maxima a period) jitter at lag 2 only: the
    period is the two swings'. A decay of 2 % a period is still no cycle.
    """
    rng = np.random.default_rng(5)
    swings = 20
    periods = 2.0 + 2e-3 * rng.standard_normal(swings)
    peaks = 0.2 + 1e-3 * rng.standard_normal(swings)
    edges = np.concatenate([[0.0], np.cumsum(periods)])
    t = np.arange(0.0, edges[-1], 2e-4)
    k = np.searchsorted(edges, t, side='right') - 1
    phase = (t - edges[k]) / periods[k]
    x1 = peaks[k] * np.sin(2 * np.pi * phase) + 1e-5 * rng.standard_normal(t.size)
    cycle = response.limit_cycle((t, x1), tol=3.84e-5)
    assert cycle['period'] == pytest.approx(2.0, rel=1e-3)
    assert cycle['amplitude'] == pytest.approx(peaks[swings // 2:].max(), abs=5e-5)
    assert cycle['amplitude_spread'] == pytest.approx(1e-3, rel=0.35)
    # a maximum a quarter period into its swing: spacings 0.75 T_k + 0.25 T_k+1
    assert cycle['period_spread'] == pytest.approx(2e-3 * np.sqrt(0.625), rel=0.3)
    assert response.peak_jitter(np.tile([0.2, 0.15], 8) + 1e-4 * rng.standard_normal(16)) \
        == pytest.approx(1e-4, rel=0.5)
    decaying = (0.2 * 0.98 ** (t / 2.0)) * np.sin(2 * np.pi * t / 2.0)
    assert response.limit_cycle((t, decaying)) is None


def test_hysteresis_ignores_steps_smaller_than_tol():
    t = np.arange(12.0)
    x1 = np.array([0, 1, 2, 3, 3, 3, 2.5, 3, 1, 0, 0.5, 1.5])
    points = response.turning_points_of_samples(t, x1, tol=0.6)
    assert points.t.tolist() == [4.0, 9.0]          # plateau middle; the 0.5 dip is noise
    assert points.x1.tolist() == [3.0, 0.0]
    assert points.is_max.tolist() == [True, False]


def test_two_surfaces_crossed_at_one_instant_are_taken_in_turn():
    """With x = xhat, x2 and xhat2 leave the band at the same instant: no endless switching."""
    traj = simulate(ModelSpec(gains=LARGE), [3.0, 0.0, 3.0, 0.0], 10.0)
    assert len(traj.events) < 50
    assert abs(traj.final_state[0]) <= steady_state_bound(ModelSpec(gains=LARGE))
