"""The contact-force SOCP (cvxpy + Clarabel) on the contact model's contacts."""

import numpy as np
import pytest

from vine_plan.models.contact import RING_SAMPLES, Contact
from vine_plan.planning.forces import check_contact_forces

R_PATCH = 0.005


def _finger(sign, squeeze_n, passive_nm=0.0, x=0.03):
    """A finger whose base is 0.1 m below its contact at (±x, 0.1, 0), pressing along ∓x."""
    point = np.array([sign * x, 0.1, 0.0])
    base = np.array([sign * x, 0.0, 0.0])
    m_a = squeeze_n * 0.1  # the squeeze's moment about the base (lever 0.1 m)
    return Contact(
        f"finger {'R' if sign > 0 else 'L'}",
        point,
        np.array([-sign, 0.0, 0.0]),
        0.0,
        10.0,
        base,
        sign,
        m_a,
        passive_nm,
        10 * 0.1,
        0.1,
    )


def _ring(gap=0.01):
    return [Contact("torus", np.array([0.0, 0.05, 0.0]), np.array([0.0, 1.0, 0.0]), gap, 50.0)] * RING_SAMPLES


def _check(contacts, weight, mu=0.5):
    return check_contact_forces(contacts, np.array([0.0, 0.1, 0.0]), np.asarray(weight, float), mu, R_PATCH)


def test_a_pinch_holds_up_to_twice_mu_times_its_squeeze_across_the_finger_plane():
    """Squeeze N at both fingers: a weight across the plane is held up to 2μN, no more; the
    margin (extra load in every direction) falls as the weight grows."""
    pinch = [_finger(1, 2.0, 0.1), _finger(-1, 2.0, 0.1), *_ring()]
    light, heavy = _check(pinch, [0, 0, -0.5]), _check(pinch, [0, 0, -1.9])
    assert light.holds_weight and heavy.holds_weight and light.margin_n > heavy.margin_n + 0.1
    assert not _check(pinch, [0, 0, -2.1]).holds_weight  # 2 μ N = 2 N


def test_a_pinch_without_passive_stiffness_has_no_margin_along_its_line():
    """With the squeeze fixed by the pressure and no pivot compliance, a push along the squeeze
    line cannot be balanced: the grasp holds its weight but has no margin."""
    f = _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], [0, 0, -0.5])
    assert f.holds_weight and f.margin_n == pytest.approx(0.0, abs=1e-6)


def test_reported_forces_hold_the_weight_inside_the_cones():
    """The weight-alone forces balance the weight and its moment, each inside its friction cone."""
    pinch = [_finger(1, 2.0), _finger(-1, 2.0), *_ring()]
    w = np.array([0.0, 0.0, -0.8])
    f = _check(pinch, w)
    forces = np.array([v for v, _ in f.forces])
    assert np.allclose(forces.sum(axis=0) + w, 0.0, atol=1e-6)
    com = np.array([0.0, 0.1, 0.0])
    moment = sum(np.cross(c.point - com, v) + t * c.normal for c, (v, t) in zip(pinch, f.forces, strict=True))
    assert np.allclose(moment, 0.0, atol=1e-6)
    for c, (v, _) in zip(pinch, f.forces, strict=True):
        n = float(v @ c.normal)
        assert np.linalg.norm(v - n * c.normal) <= 0.5 * n + 1e-6


def test_frictionless_contacts_cannot_hold_a_weight_across_the_squeeze():
    """With μ → 0 nothing holds a load across the squeeze line."""
    assert not _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], [0, 0, -0.05], mu=1e-6).holds_weight


def test_passive_pivot_resists_an_in_plane_load_but_makes_no_squeeze():
    """A weight pushing the object into the right finger is held by its passive pivot; without
    the pivot the squeeze alone cannot; and the pivot adds nothing across the plane."""
    w = np.array([1.5, 0.0, 0.0])  # pushes toward the right finger
    assert _check([_finger(1, 0.5, 0.3), _finger(-1, 0.5, 0.3), *_ring()], w).holds_weight
    assert not _check([_finger(1, 0.5), _finger(-1, 0.5), *_ring()], w).holds_weight
    across = [0.0, 0.0, -0.6]  # 2 μ N = 0.5 N from the squeeze alone
    assert not _check([_finger(1, 0.5, 10.0), _finger(-1, 0.5, 10.0), *_ring()], across).holds_weight


def test_the_torus_pushes_only_where_the_object_touches_it():
    """A load toward the robot is carried by the torus when the object rests on it, not across a gap."""
    fingers = [_finger(1, 0.2), _finger(-1, 0.2)]
    w = [0.0, -3.0, 0.0]
    assert _check([*fingers, *_ring(gap=0.0)], w).holds_weight
    assert not _check([*fingers, *_ring(gap=2e-3)], w).holds_weight
