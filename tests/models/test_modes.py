"""The five motion modes (paper Fig. 2) and their composition."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import tip_states
from vine_plan.errors import InvalidInputError
from vine_plan.models import modes
from vine_plan.models.kinematics import TipState, encoder_counts, forward_kinematics
from vine_plan.robot import default_robot

R = default_robot()
H = TipState.home(R)


def test_eversion_growth_holds_the_walls_and_everts_the_tip_material():
    """Straight eversion growth: walls still, tail pays 2x, tip material moves out by x."""
    m = modes.eversion_growth(R, H, 0.1)
    assert m.travel_m == pytest.approx([0.2, 0, 0, 0, 0], abs=1e-12)
    assert m.end.zeta_m == pytest.approx(H.zeta_m + 0.1)
    assert m.end.tip_m == pytest.approx([0, 0, 0.4])


def test_wall_retraction_holds_the_tail():
    """Wall retraction: tail still, walls pay in 2x, tip retreats x."""
    m = modes.wall_retraction(R, H, 0.05)
    assert m.travel_m == pytest.approx([0, -0.1, -0.1, -0.1, -0.1], abs=1e-12)
    assert m.end.tip_m == pytest.approx([0, 0, 0.25])


@settings(deadline=None)
@given(tip_states(), st.floats(-0.1, 0.1))
def test_cycling_and_extension_at_any_pose(s, x):
    """Cycling keeps the tip; extension keeps ζ; both agree with forward kinematics."""
    c = modes.cycling(R, s, x)
    assert c.end.tip_m == pytest.approx(s.tip_m)
    e = modes.body_extension(R, s, x)
    assert e.end.zeta_m == s.zeta_m
    fk = forward_kinematics(R, s, e.travel_m)
    assert fk.state.tip_m == pytest.approx(e.end.tip_m, abs=1e-9)


def test_steering_pitch_and_yaw_directions():
    """Pitch moves the tip toward +x, yaw toward +y, distance from the base kept."""
    p = modes.steering(R, H, pitch_rad=0.2)
    assert p.end.tip_m[0] > 0 and abs(p.end.tip_m[1]) < 1e-12
    assert p.travel_m[1] < 0 and p.travel_m[3] > 0  # w1 shortens, w3 lengthens
    y = modes.steering(R, H, yaw_rad=0.2)
    assert y.end.tip_m[1] > 0
    assert np.linalg.norm(y.end.tip_m) == pytest.approx(np.linalg.norm(H.tip_m))
    assert math.degrees(math.acos(p.end.tip_m[2] / np.linalg.norm(p.end.tip_m))) == pytest.approx(math.degrees(0.2))


def test_composed_moves_equal_the_direct_move():
    """Growth, cycling, steering and extension compose to the direct move; counts add exactly."""
    m = modes.eversion_growth(R, H, 0.1).then(modes.cycling(R, modes.eversion_growth(R, H, 0.1).end, -0.04))
    m = m.then(modes.steering(R, m.end, 0.1, -0.05))
    m = m.then(modes.body_extension(R, m.end, 0.05))
    direct = modes.move_to(R, H, m.end)
    assert m.travel_m == pytest.approx(direct.travel_m, abs=1e-12)
    assert m.counts.tolist() == direct.counts.tolist()
    assert m.counts.tolist() == (encoder_counts(R, m.end) - encoder_counts(R, H)).tolist()
    assert m.mode == "eversion_growth+cycling+steering+body_extension"


def test_composing_disjoint_moves_is_refused():
    """A move that does not start where the previous one ended cannot be composed."""
    with pytest.raises(InvalidInputError, match="does not start"):
        modes.cycling(R, H, 0.1).then(modes.cycling(R, H, 0.1))


def test_move_to_rejects_nan_and_targets_behind_the_base():
    """NaN or a tip behind the base plane is invalid input."""
    with pytest.raises(InvalidInputError, match="finite"):
        modes.move_to(R, H, TipState(np.array([np.nan, 0, 0.3]), 0.0))
    with pytest.raises(InvalidInputError, match="z must be > 0"):
        modes.move_to(R, H, TipState(np.array([0, 0, -0.3]), 0.0))
