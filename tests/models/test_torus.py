"""Torus geometry and finger placement (paper Fig. 5A, S11)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vine_plan.errors import InvalidInputError
from vine_plan.models.fingers import load_finger
from vine_plan.models.kinematics import TipState, membrane_point
from vine_plan.models.torus import (
    check_toroid,
    cross_section_to_base,
    finger_base,
    finger_set_pose,
    fingertip,
    toroid_angle,
    zeta_for_toroid,
)
from vine_plan.robot import default_robot
from vine_plan.units import DEG

R = default_robot()
RT = R.torus_radius_m


@given(st.floats(-0.05, 0.05))
def test_toroid_angle_offset_round_trip(zeta):
    """θ_t = 90° + ζ/R_t and back."""
    assert zeta_for_toroid(RT, toroid_angle(RT, zeta)) == pytest.approx(zeta, abs=1e-15)
    assert toroid_angle(RT, 0.0) == pytest.approx(math.pi / 2)


def test_finger_base_landmarks():
    """Inner side at the origin, distal point on top of the circle, outer equator at 2 R_t."""
    assert finger_base(RT, 0.0, 0.0)[:2] == pytest.approx((0.0, 0.0), abs=1e-15)
    x, y, h = finger_base(RT, math.pi / 2, 25 * DEG)
    assert (x, y) == pytest.approx((RT, RT))
    assert h == pytest.approx(math.radians(115))  # outward normal (90°) turned 25° inward
    assert finger_base(RT, math.pi, 0.0)[:2] == pytest.approx((2 * RT, 0.0), abs=1e-15)


def test_finger_base_is_the_membrane_point_in_the_base_frame():
    """The cross-section finger base mapped to the base frame is the kinematic membrane point."""
    s = TipState(np.array([0.05, -0.03, 0.5]), 0.01)
    for az in (0.0, 0.7, 2.5):
        for zeta in (-0.03, 0.0, 0.04):
            th = toroid_angle(RT, zeta)
            x, y, _ = finger_base(RT, th, 0.0)
            p = cross_section_to_base(R, s, az, np.array([x, y]))
            assert p == pytest.approx(membrane_point(R, s, zeta, az), abs=1e-12)


def test_mirrored_pair_is_symmetric_about_the_body_axis():
    """On a straight body, the two fingers of a set mirror each other through the axis."""
    tool = R.tools_of("finger_set")[0]
    s = TipState(np.array([0.0, 0.0, 0.4]), -tool.material_m + 0.02)
    pose = finger_set_pose(R, s, tool.name, 30e3)
    a, b = pose.centerlines_m
    assert a[:, :2] == pytest.approx(-b[:, :2], abs=1e-12)
    assert a[:, 2] == pytest.approx(b[:, 2], abs=1e-12)


def test_fingertip_casadi_matches_numeric_with_fd_derivatives():
    """The fingertip in CasADi equals the numeric one, derivatives match finite differences."""
    import casadi as ca

    f = load_finger("pleated_120_np12")
    th, p = ca.SX.sym("th"), ca.SX.sym("p")
    x, y, h = fingertip(f, RT, th, p, 25 * DEG)
    e = ca.vertcat(x, y, h)
    fn = ca.Function("t", [th, p], [e, ca.jacobian(e, ca.vertcat(th, p))])
    for tv, pv in ((1.9, 10e3), (2.3, 33e3), (2.8, 47e3)):
        val, jac = fn(tv, pv)
        assert np.array(val).ravel() == pytest.approx(fingertip(f, RT, tv, pv, 25 * DEG), abs=1e-12)
        num = np.zeros((3, 2))
        for k, (dt, dp) in enumerate(((1e-6, 0), (0, 1e-1))):
            hi = np.array(fingertip(f, RT, tv + dt, pv + dp, 25 * DEG))
            lo = np.array(fingertip(f, RT, tv - dt, pv - dp, 25 * DEG))
            num[:, k] = (hi - lo) / (2 * (dt + dp))
        assert np.array(jac) == pytest.approx(num, rel=1e-4, abs=1e-9)


def test_toroid_angle_must_be_on_the_torus():
    """A finger set on the tail or the wall has no torus pose."""
    with pytest.raises(InvalidInputError, match="0-180 deg"):
        check_toroid(math.radians(200))
    with pytest.raises(InvalidInputError, match="toroid angle of fingers_120"):
        finger_set_pose(R, TipState.home(R), "fingers_120", 0.0)  # stored in the tail at home
