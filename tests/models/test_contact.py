"""The contact model's force laws and bodies on floats, arrays and CasADi (paper Fig. 5E, S10-S12)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vine_plan.models.contact import (
    Config,
    FingerGeom,
    credited_pivot,
    finger_axis,
    finger_contacts,
    finger_normal_capacity,
    friction_margin,
    penetrations,
    pivot_stiffness,
    tip_travel,
    torsion_lever,
    torus_gap,
)
from vine_plan.models.fingers import finger_of
from vine_plan.models.grasp import torsional_capacity
from vine_plan.models.shapes import ShapeParams
from vine_plan.robot import default_robot
from vine_plan.units import DEG

R = default_robot()
DESIGN = finger_of(R, "fingers_120")
FG = FingerGeom.of(DESIGN, R.tool("fingers_120").anchor_offset_rad, R.torus_radius_m)


def _ball(diameter_m):
    return ShapeParams((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, diameter_m / 2)


def test_friction_cone_admits_exactly_the_torsional_capacity():
    """With no sliding force, the soft-patch cone's margin is zero at the torsional capacity (2/3) μ a N."""
    mu, a, n = 0.6, 0.004, 1.7
    cap = torsional_capacity(mu, a, n)
    assert cap == pytest.approx(2 / 3 * mu * a * n, rel=1e-15)
    spin = cap / torsion_lever(a)
    assert friction_margin(mu, n, 0.0, 0.0, spin) == pytest.approx(0.0, abs=1e-15)
    assert friction_margin(mu, n, 0.0, 0.0, 1.01 * spin) < 0 < friction_margin(mu, n, 0.0, 0.0, 0.99 * spin)
    assert friction_margin(mu, n, 0.3, 0.4, 0.0) == pytest.approx(mu * n - 0.5, abs=1e-15)


def test_friction_margin_casadi_agrees_with_floats():
    """The friction margin evaluates the same on CasADi symbols as on floats."""
    import casadi as ca

    z = ca.SX.sym("z", 5)
    f = ca.Function("f", [z], [friction_margin(z[0], z[1], z[2], z[3], z[4], eps=1e-6)])
    v = [0.5, 2.0, 0.3, -0.2, 0.4]
    assert float(f(v)) == pytest.approx(friction_margin(*v, eps=1e-6), abs=1e-15)


def test_finger_contacts_use_the_normal_capacity_law_at_their_own_pivots():
    """A finger contact's largest normal force is (F_block L + k_rot φ) / lever at its planned pivot
    (at the credited pivot under a disturbance), at most the object's limit; its passive moment is
    the stiffness times its pivot, and none without a pivot."""
    k_rot = float(pivot_stiffness(R, DESIGN, 5e3, 30e3))
    for pivots in ((0.0, 0.0), (0.05, 0.02)):
        cfg = Config(120 * DEG, 0.5, 30e3, 5e3, 0.06, 1.0, pivots)
        for limit in (math.inf, 0.3):
            for c, phi in zip(finger_contacts(R, DESIGN, FG, _ball(0.05), cfg, limit), pivots, strict=True):
                assert c.pivot_rad == phi and c.m_passive == pytest.approx(k_rot * phi, rel=1e-12)
                assert c.m_credit == pytest.approx(k_rot * credited_pivot(R, DESIGN), rel=1e-12)
                law = min(finger_normal_capacity(c.m_block, c.m_passive, c.lever_m), limit)
                assert c.max_normal_n == law == c.normal_capacity()
                assert c.normal_capacity(True) == min(finger_normal_capacity(c.m_block, c.m_credit, c.lever_m), limit)
                held = c.m_active + c.m_passive
                lo, hi = c.moment_range()
                assert lo <= held <= hi and hi - lo <= 0.02 * abs(held) + 2e-6 + 1e-12  # M_a + k φ within 1 %
                assert c.moment_range(True) == (c.m_active, c.m_active + max(c.m_credit, c.m_passive))


def test_the_pivot_stiffness_is_the_measured_tip_stiffness_times_the_fingers_own_length_squared():
    """k_rot = k_tip(P_body) L² at the measuring finger pressure, for each finger length (the 70-mm
    set does not borrow the 120-mm lever), never stiffer above it, softer below it."""
    from vine_plan.models.body import coupling_of

    k_tip = coupling_of(R).stiffness(40e3)
    for name in ("fingers_120", "fingers_70"):
        d = finger_of(R, name)
        assert pivot_stiffness(R, d, 40e3, 50e3) == pytest.approx(k_tip * d.length_m**2, rel=1e-12)
        assert pivot_stiffness(R, d, 40e3, 80e3) == pytest.approx(k_tip * d.length_m**2, rel=1e-12)
        assert pivot_stiffness(R, d, 40e3, 20e3) < k_tip * d.length_m**2
    assert k_tip == pytest.approx(70.0, rel=1e-9)  # paper Fig. 5F: 0.07 N/mm at 40 kPa


def test_the_credited_pivot_is_the_anchor_limit_or_the_measured_tip_travel():
    """φ_credit = min(anchor limit, 20 mm / L): a pivot is credited no further than the tip travel the
    stiffness was measured over (paper S12)."""
    from vine_plan.models.body import coupling_of

    c = coupling_of(R)
    for name in ("fingers_120", "fingers_70"):
        d = finger_of(R, name)
        phi = credited_pivot(R, d)
        assert phi == pytest.approx(min(c.anchor_limit_rad, 0.020 / d.length_m), rel=1e-12)
        assert tip_travel(d, phi) <= 0.020 + 1e-12


@settings(max_examples=60, deadline=None)
@given(
    toroid=st.floats(0.1, 3.0),
    bend=st.floats(0.0, 1.7),
    phi=st.floats(0.0, 0.4),
    frac=st.floats(0.0, 1.0),
)
def test_a_pivot_turns_the_whole_finger_about_its_base(toroid, bend, phi, frac):
    """The deflected finger is the free one rotated by −φ about its base point: every point keeps
    its distance from the base, its heading drops by φ, and the base does not move."""
    from vine_plan.models.contact import finger_base, finger_point

    bx, by, h0 = finger_base(FG, toroid)
    assert finger_base(FG, toroid, phi)[:2] == (bx, by) and finger_base(FG, toroid, phi)[2] == pytest.approx(h0 - phi)
    x0, y0, hh0 = finger_point(FG, toroid, bend, frac)
    x1, y1, hh1 = finger_point(FG, toroid, bend, frac, phi)
    c, s = math.cos(-phi), math.sin(-phi)
    rx, ry = bx + c * (x0 - bx) - s * (y0 - by), by + s * (x0 - bx) + c * (y0 - by)
    assert (x1, y1) == pytest.approx((rx, ry), abs=1e-12)
    assert hh1 == pytest.approx(hh0 - phi, abs=1e-12)


def test_torus_gap_is_the_distance_to_the_tube():
    """The torus gap is zero on the tube, R_t at its far side's mirror point, negative inside."""
    rt = R.torus_radius_m
    assert torus_gap(rt, rt + rt * math.cos(0.3), rt * math.sin(0.3)) == pytest.approx(0.0, abs=1e-15)
    assert torus_gap(rt, rt, 0.0) == pytest.approx(-rt)
    xs = np.array([0.0, 3 * rt])
    assert torus_gap(rt, xs, np.zeros(2)) == pytest.approx([0.0, rt])


def test_penetrations_measure_the_finger_torus_gap():
    """The finger-torus penetration is half the finger's thickness less the smallest torus gap along its pleats."""
    cfg = Config(100 * DEG, 0.2, 20e3, 5e3, 0.2, 1.0)
    axis = finger_axis(FG, cfg.toroid_rad, cfg.bending_rad, 129)[2:]
    gap = float(np.min(torus_gap(FG.torus_radius_m, axis[:, 0], axis[:, 1])))
    assert penetrations(FG, _ball(0.02), cfg)["finger_torus"] == pytest.approx(FG.thickness_m / 2 - gap, abs=0)
