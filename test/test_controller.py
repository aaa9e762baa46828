"""
The controller's numerical core: the check of the samples' rate and the zero-torque hold.

Both are issue 12, item 2; the node that uses them is tested in test_nodes.py.
"""

from friction_arm.model.controller import (
    ControllerSettings, DiscreteController, discretise, RATE_WINDOW, RateCheck
)
from friction_arm.model.params import ArmParams, ROW1_GAINS
import numpy as np
import pytest

MS = 1_000_000                      # ns


def feed(check, spacings):
    """Return the verdict changes (True/False per spacing) of ``check`` for ``spacings`` [ns]."""
    return [check.spacing(s) for s in spacings]


def test_rate_is_judged_on_the_median_of_each_window():
    check = RateCheck(5000.0)
    assert feed(check, [MS] * (RATE_WINDOW - 1)) == [False] * (RATE_WINDOW - 1)
    assert check.agrees is None and check.measured is None          # nothing judged yet
    assert check.spacing(MS)                                         # 10 spacings: a verdict
    assert check.agrees is False and check.measured == pytest.approx(1000.0)
    assert not any(feed(check, [MS] * RATE_WINDOW))                  # the same: no news
    changes = feed(check, [MS // 5] * RATE_WINDOW)                   # 5 kHz now: agrees again
    assert changes == [False] * (RATE_WINDOW - 1) + [True]
    assert check.agrees is True and check.measured == pytest.approx(5000.0)


def test_median_ignores_odd_spacings_and_the_tolerance_is_one_percent():
    step = 200_000                                                   # 5 kHz
    lost = [step] * 6 + [2 * step] * 3 + [step + 150]                # 3 lost samples, jitter
    check = RateCheck(5000.0)
    feed(check, lost)
    assert check.agrees is True and check.measured == pytest.approx(5000.0)
    for spacing, agrees in ((round(step / 1.009), True), (round(step / 0.991), True),
                            (round(step / 1.011), False), (round(step / 0.989), False)):
        check = RateCheck(5000.0)
        feed(check, [spacing] * RATE_WINDOW)
        assert check.agrees is agrees, spacing


def test_a_restart_keeps_the_verdict_until_a_new_window_is_judged():
    check = RateCheck(5000.0)
    feed(check, [MS] * RATE_WINDOW)
    assert check.agrees is False
    feed(check, [200_000] * (RATE_WINDOW - 1))
    check.restart()                                  # a new run: the window begun is dropped
    assert not any(feed(check, [200_000] * (RATE_WINDOW - 1))) and check.agrees is False
    assert check.spacing(200_000) and check.agrees is True


def test_hold_commands_zero_torque_and_the_observer_sees_it():
    settings = ControllerSettings()
    held, free = DiscreteController(settings, (0.3, 0.0)), DiscreteController(settings, (0.3, 0.0))
    u_free, fhat = free.torque()
    assert free.update(0.3)[0] == u_free != 0.0
    u, xhat1, xhat2 = held.update(0.3, hold=True)
    assert (u, xhat1, xhat2) == (0.0, 0.3, 0.0)
    phi, gamma_u, gamma_y = discretise(ArmParams(), ROW1_GAINS, 1.0 / settings.sample_rate)
    expected = phi @ [0.3, 0.0] + gamma_u * (0.0 - fhat) + gamma_y * 0.3
    np.testing.assert_allclose([held.xhat1, held.xhat2], expected, rtol=1e-12, atol=1e-15)
    assert held.update(0.3)[0] != 0.0                # no hold: the law again
