"""The equilibrium set of the loop and the steady-state bound (issue 2)."""

from friction_arm.analysis.equilibria import (
    equilibrium_set, rest_line, steady_state_bound, stick_condition
)
from friction_arm.model import ArmParams, Gains, loop, ModelError
from friction_arm.model.friction import BREAK_NEG, BREAK_POS, STICK
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import simulate
import numpy as np
import pytest

P = ArmParams()
ROW1 = Gains((-0.26, -0.06), (2.3077, 1.4793))
LARGE = Gains((-3.016, -0.449), (21.2677, 101.8901))


@pytest.fixture(scope='module', params=[ROW1, LARGE], ids=['row1', 'large'])
def case(request):
    return request.param, equilibrium_set(ModelSpec(gains=request.param))


def _field(gains, xi, mode=None):
    """Return the mode at xi (or ``mode``) and the loop's compiled vector field there."""
    p = ModelSpec(gains=gains).kernel_parameters
    out = np.empty(4)
    mode = loop.mode_at(0.0, xi, p) if mode is None else mode
    loop.field(mode, 0.0, xi, p, out)
    return mode, out


def test_the_line_is_where_the_field_has_its_null_space(case):
    """
    The set's direction is the one in which the loop's vector field does not change.

    A second method for equilibria.py's closed-form slopes: the Jacobian of the compiled
    field (loop.field) at a point of the set, held in its mode (the arm sticks, the field
    is linear in xi there), by central differences, has rank 3; the direction of its null
    space gives x1 / xhat2 and xhat1 / xhat2, to 1e-7.
    """
    gains, eqset = case
    seg = eqset.segments[len(eqset.segments) // 2]
    xi = eqset.line.state(0.5 * (seg.xhat2_lo + seg.xhat2_hi))
    mode, _ = _field(gains, xi)
    step = 1e-6 * np.maximum(np.abs(xi), 1e-3)
    columns = [(_field(gains, xi + h, mode)[1] - _field(gains, xi - h, mode)[1]) / (2 * h[k])
               for k, h in enumerate(np.diag(step))]
    _, sizes, vt = np.linalg.svd(np.column_stack(columns))
    assert sizes[-1] < 1e-9 * sizes[0] < sizes[-2]
    null = vt[-1]
    assert (null[0] / null[3], null[1], null[2] / null[3]) == pytest.approx(
        (eqset.line.x1_slope, 0.0, eqset.line.xhat1_slope), rel=1e-7, abs=1e-12)


def test_the_vector_field_vanishes_on_every_segment(case):
    gains, eqset = case
    for seg in eqset.segments:
        for xhat2 in np.linspace(seg.xhat2_lo, seg.xhat2_hi, 9):
            mode, f = _field(gains, eqset.line.state(xhat2))
            assert mode // loop.N_BRANCHES == STICK
            assert np.abs(f).max() <= 1e-12 * (1 + abs(xhat2))


def test_just_outside_a_segment_the_arm_breaks_away(case):
    gains, eqset = case
    for seg in eqset.segments:
        for end, outward in ((seg.xhat2_lo, -1.0), (seg.xhat2_hi, 1.0)):
            xhat2 = end + outward * 1e-7 * max(abs(end), P.eta)
            assert abs(stick_condition(xhat2, eqset.line, P)) > P.Fs
            mode, f = _field(gains, eqset.line.state(xhat2))
            assert mode // loop.N_BRANCHES in (BREAK_NEG, BREAK_POS)
            assert abs(f[1]) > 0


def test_segments_are_mirrored_and_the_origin_one_is_the_band(case):
    gains, eqset = case
    lows = [s.xhat2_lo for s in eqset.segments]
    highs = [s.xhat2_hi for s in eqset.segments]
    assert lows == pytest.approx([-h for h in reversed(highs)], rel=1e-12)
    assert sum(s.around_origin for s in eqset.segments) == 1
    assert (eqset.origin.xhat2_lo, eqset.origin.xhat2_hi) == pytest.approx((-P.eta, P.eta))
    assert len(eqset.others) == 2
    assert all(abs(s.xhat2_hi) <= eqset.search_limit for s in eqset.segments)


def test_stability_labels(case):
    _, eqset = case
    assert eqset.origin.stability == 'stable'
    assert eqset.origin.ends == ('attracting', 'attracting')
    for seg in eqset.others:
        assert seg.stability == 'unstable'
        inner = seg.ends[0] if seg.xhat2_lo > 0 else seg.ends[1]
        assert inner == 'repelling'


def test_reference_bound():
    assert steady_state_bound(ModelSpec(gains=LARGE)) == pytest.approx(2.6e-6, rel=0.01)
    assert steady_state_bound(ModelSpec(gains=LARGE)) == pytest.approx(
        abs(rest_line(P, LARGE).x1_slope) * P.eta)


def test_end_labels_by_simulation():
    """Past the repelling end the state leaves the segment; past the attracting end it returns."""
    eqset = equilibrium_set(ModelSpec(gains=LARGE))
    seg = eqset.others[-1]                          # xhat2 > 0
    past_inner = simulate(ModelSpec(gains=LARGE), eqset.line.state(seg.xhat2_lo * 0.99), 10.0)
    assert abs(past_inner.final_state[0]) <= eqset.bound          # went to the origin segment
    past_outer = simulate(ModelSpec(gains=LARGE), eqset.line.state(seg.xhat2_hi * 1.01), 10.0)
    xhat2 = past_outer.final_state[3]
    assert seg.xhat2_lo < xhat2 <= seg.xhat2_hi                   # back on the same segment
    assert past_outer.final_state[0] == pytest.approx(eqset.line.x1_slope * xhat2, rel=1e-6)


def test_interior_points_are_stable_not_attracting():
    eqset = equilibrium_set(ModelSpec(gains=LARGE))
    seg = eqset.others[-1]
    xi = eqset.line.state(0.5 * (seg.xhat2_lo + seg.xhat2_hi))
    kicked = simulate(ModelSpec(gains=LARGE), xi + np.array([0.0, 0.0, 1e-4, -1e-4]),
                      10.0).final_state
    assert abs(kicked[1]) <= P.eta and abs(kicked[3] - xi[3]) < 1e-2     # stays close, rests
    assert kicked[0] == pytest.approx(eqset.line.x1_slope * kicked[3], rel=1e-6)


def test_degenerate_gains_are_rejected():
    # J l2 / l1 + D = 0 would make the arm stick on the whole line; it is the observer
    # polynomial's a0 = (l1 / J)(J l2 / l1 + D) = 0, a pole at the origin, refused up front
    l1 = 2.0
    with pytest.raises(ModelError, match='unstable observer poles'):
        equilibrium_set(ModelSpec(gains=Gains((-0.26, -0.06), (l1, -P.D * l1 / P.J))))
    with pytest.raises(ModelError, match='l1 != 0'):
        rest_line(P, Gains((-0.26, -0.06), (0.0, 1.0)))


def test_negative_l1_extends_the_origin_segment_into_slip():
    """With l1 < 0 (slow observer) k < 0: the compensation slips on the origin segment too."""
    gains = Gains((-0.26, -0.06), (-1.0, 5.0))
    eqset = equilibrium_set(ModelSpec(gains=gains))
    assert eqset.line.k < 0
    assert eqset.origin.xhat2_hi > P.eta
    assert eqset.origin.stability == 'stable'
    for xhat2 in np.linspace(-eqset.origin.xhat2_hi, eqset.origin.xhat2_hi, 7):
        assert np.abs(_field(gains, eqset.line.state(xhat2))[1]).max() <= 1e-12


# the controller designed with other friction than the arm's: compensating 10 % less friction
# (the low end of an uncertainty box), and an arm with 7 % less static friction than compensated
MISMATCHED = {
    'lower compensation': ModelSpec(gains=LARGE).replace(
        **{'design.Fs': 0.9 * P.Fs, 'design.Fc': 0.9 * P.Fc, 'design.vs': 0.9 * P.vs}),
    'over-compensated arm': ModelSpec(gains=LARGE, design=P).replace(Fs=0.466, Fc=0.407),
}


@pytest.mark.parametrize('name', MISMATCHED)
def test_the_set_of_a_mismatched_controller_is_where_the_loop_rests(name):
    """The kernel's field vanishes on every segment and the arm breaks away just past each end."""
    spec = MISMATCHED[name]
    assert spec.controller_model != spec.arm
    eqset = equilibrium_set(spec)
    p = spec.kernel_parameters
    out = np.empty(4)
    for seg in eqset.segments:
        for xhat2 in np.linspace(seg.xhat2_lo, seg.xhat2_hi, 9):
            xi = eqset.line.state(xhat2)
            mode = loop.mode_at(0.0, xi, p)
            loop.rhs(mode, 0.0, xi, p, out, True)
            assert mode // loop.N_BRANCHES == STICK
            assert np.abs(out).max() <= 1e-12 * (1 + abs(xhat2))
        for end, outward in ((seg.xhat2_lo, -1.0), (seg.xhat2_hi, 1.0)):
            xi = eqset.line.state(end + outward * 1e-7 * max(abs(end), P.eta))
            mode = loop.mode_at(0.0, xi, p)
            loop.rhs(mode, 0.0, xi, p, out, True)
            assert mode // loop.N_BRANCHES in (BREAK_NEG, BREAK_POS) and abs(out[1]) > 0


def test_compensating_less_friction_widens_the_origin_segment():
    """Less compensated than the arm holds: the arm also sticks just outside the band."""
    lower = equilibrium_set(MISMATCHED['lower compensation'])
    assert lower.origin.xhat2_hi > 10 * P.eta
    assert lower.bound == pytest.approx(0.1639, rel=1e-3)      # docs/model.md: 0.16 rad


@pytest.mark.parametrize('r, bound', [(2.5, 0.7679), (20.0, 0.02186)])
def test_the_lowered_compensation_bounds_of_the_readme(r, bound):
    """The r family at alpha 1.2, Fs, Fc, vs compensated at 0.9 x the arm's (README)."""
    from friction_arm.analysis.design import family, lower_compensation

    spec = family(lower_compensation(ModelSpec(), 0.1), r, 1.2)
    assert steady_state_bound(spec) == pytest.approx(bound, rel=1e-3)
