"""Object files: parsing, geometry and validation."""

import math

import numpy as np
import pytest

from vine_plan.errors import InvalidInputError
from vine_plan.models.objects import check_object_outside_robot, load_object, parse_object
from vine_plan.robot import default_robot


def test_half_widths_follow_the_shape():
    """Sphere: radius in every direction; cylinder: radius across, half-length along its axis."""
    s = parse_object({"shape": "sphere", "diameter_mm": 50, "mass_g": 21, "friction": 0.5, "position_mm": [0, 0, 500]})
    assert s.half_width_m([1, 0, 0]) == pytest.approx(0.025)
    c = parse_object(
        {
            "shape": "cylinder",
            "diameter_mm": 20,
            "length_mm": 100,
            "axis": [0, 1, 0],
            "mass_g": 10,
            "friction": 0.5,
            "position_mm": [0, 0, 500],
        }
    )
    assert c.half_width_m([1, 0, 0]) == pytest.approx(0.01)
    assert c.half_width_m([0, 1, 0]) == pytest.approx(0.05)
    b = parse_object(
        {
            "shape": "box",
            "size_mm": [10, 20, 30],
            "axis": [1, 0, 0],
            "mass_g": 10,
            "friction": 0.5,
            "position_mm": [0, 0, 500],
        }
    )
    assert b.half_width_m([1, 0, 0]) == pytest.approx(0.005)
    assert b.main_dimension_m == pytest.approx(0.03)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"diameter_mm": None}, "diameter_mm = None: missing"),
        ({"mass_g": -5}, "mass_g = -5: must be a finite number > 0"),
        ({"friction": 0}, "friction = 0: must be a finite number > 0"),
        ({"friction": float("nan")}, "friction = nan: must be a finite number"),
        ({"shape": "torus"}, "shape = 'torus': must be one of cylinder, sphere, box"),
        ({"position_mm": [0, 0]}, "position_mm = [0, 0]: must be a list of 3 numbers"),
        ({"colour": "red"}, "colour = 'red': unknown field"),
        ({"axis": [0, 0, 0]}, "must be a non-zero direction"),
        ({"com_offset_mm": [0, 0, 45]}, "com_offset_mm = [0.0, 0.0, 45.0]: must lie inside the object"),
        ({"friction": None}, "friction = None: missing"),
        ({"approach_roll_deg": 200}, "approach_roll_deg = 200: must be a finite number >= -180 and <= 180"),
    ],
)
def test_bad_object_fields(change, needle):
    """Missing dimension, negative mass, μ ≤ 0, unknown shape… give one-line errors naming the field."""
    d = {
        "shape": "cylinder",
        "diameter_mm": 40,
        "length_mm": 80,
        "mass_g": 50,
        "friction": 0.5,
        "position_mm": [0, 0, 500],
    }
    for k, v in change.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    with pytest.raises(InvalidInputError, match=needle.replace("[", r"\[").replace("]", r"\]")) as e:
        parse_object(d, "obj.toml")
    assert str(e.value).startswith("obj.toml: ") and "\n" not in str(e.value)


def test_object_inside_the_robot_is_refused():
    """An object whose centre lies within the body at the start is invalid input."""
    r = default_robot()
    o = parse_object(
        {"shape": "sphere", "diameter_mm": 30, "mass_g": 10, "friction": 0.5, "position_mm": [0, 0, 150]}, "o"
    )
    with pytest.raises(InvalidInputError, match="inside the robot's body"):
        check_object_outside_robot(o, r, np.array(r.home_tip_m))
    behind = parse_object(
        {"shape": "sphere", "diameter_mm": 30, "mass_g": 10, "friction": 0.5, "position_mm": [0, 0, -50]}, "o"
    )
    with pytest.raises(InvalidInputError, match="in front of the base plane"):
        check_object_outside_robot(behind, r, np.array(r.home_tip_m))


def test_problem_files_load():
    """Every grasp problem file loads, with a paper source (a real-surface example: where it was made from)."""
    from pathlib import Path

    files = sorted(Path("problems/grasp").glob("*.toml"))
    # Table S2 (9), stacking, beach ball, small cylinder, two of our own; four meshes and scans (issue 26)
    assert len(files) == 18
    for f in files:
        o = load_object(f)
        assert o.mass_kg > 0 and math.isfinite(o.friction)
        assert ("paper" in o.source) if o.surface is None else ("surfaces/make.py" in f.read_text() and o.source)


def test_a_world_fixed_object_seen_from_a_turned_base_turns_the_other_way():
    """Rolling the base by +90 deg rotates position, axis and centre-of-mass offset by -90 deg about z."""
    o = parse_object(
        {
            "shape": "cylinder",
            "diameter_mm": 40,
            "length_mm": 80,
            "axis": [0, 1, 0],
            "mass_g": 50,
            "friction": 0.5,
            "com_offset_mm": [0, 10, 0],
            "position_mm": [30, 0, 500],
        }
    )
    r = o.rolled(math.pi / 2)
    assert np.allclose(r.axis, [1, 0, 0]) and np.allclose(r.position_m, [0, -0.03, 0.5])
    assert np.allclose(r.com_offset_m, [0.01, 0, 0]) and o.rolled(0.0) is o
    robot = default_robot()
    g = np.asarray(robot.gravity_at_roll(math.pi / 2))
    assert np.dot(g, r.axis) == pytest.approx(np.dot(robot.gravity_dir, o.axis))  # still upright


def test_a_box_keeps_its_edges_when_seen_from_a_turned_base():
    """The whole frame turns with the roll, also for an axis near z (where the second edge's
    convention uses x, which is not invariant under a turn about z)."""
    b = parse_object(
        {
            "shape": "box",
            "size_mm": [70, 30, 50],
            "axis": [0, 0, 1],
            "mass_g": 30,
            "friction": 0.5,
            "position_mm": [0, 0, 560],
        }
    )
    r = b.rolled(math.pi / 2)
    rot = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # base (x, y, z) -> turned frame
    assert np.allclose(r.frame(), b.frame() @ rot.T)
    for d in np.eye(3):
        assert r.half_width_m(rot @ d) == pytest.approx(b.half_width_m(d))
