"""The contact-force SOCP (cvxpy + Clarabel)."""

import numpy as np
import pytest

from vine_plan.planning.forces import Contact, check_contact_forces


def _pinch(cap, mu=0.5):
    return [
        Contact(np.array([0.03, 0, 0.5]), np.array([-1.0, 0, 0]), cap, "a"),
        Contact(np.array([-0.03, 0, 0.5]), np.array([1.0, 0, 0]), cap, "b"),
    ]


def test_margin_falls_with_weight_and_vanishes_past_the_friction_limit():
    """Two opposed contacts hold at most 2μF against a load across their line."""
    light = check_contact_forces(_pinch(2.0), [0, 0, 0.5], 0.01, 0.5, 0.005, [0, -1, 0], [0, 0, -1])
    heavy = check_contact_forces(_pinch(2.0), [0, 0, 0.5], 0.1, 0.5, 0.005, [0, -1, 0], [0, 0, -1])
    assert light.holds_weight and heavy.holds_weight
    assert light.margin_n > heavy.margin_n > 0
    # 2 mu F = 2 N: a 250 g object (2.45 N) slips
    assert not check_contact_forces(_pinch(2.0), [0, 0, 0.5], 0.25, 0.5, 0.005, [0, -1, 0], [0, 0, -1]).holds_weight


def test_margin_matches_the_friction_bound_along_the_worst_direction():
    """Without weight the worst-direction load of a pinch is 2μF (perpendicular to the squeeze)."""
    f = check_contact_forces(_pinch(2.0), [0, 0, 0.5], 0.0, 0.5, 0.005, [0, -1, 0], [0, 0, -1])
    assert f.margin_n == pytest.approx(2 * 0.5 * 2.0, rel=1e-3)


def test_frictionless_contacts_cannot_hold_an_out_of_plane_weight():
    """With μ → 0 nothing holds a load across the squeeze line."""
    f = check_contact_forces(_pinch(2.0), [0, 0, 0.5], 0.05, 1e-6, 0.005, [0, -1, 0], [0, 0, -1])
    assert not f.holds_weight
