"""The grasp JSON checked as an outsider would: with its own distance functions, no planner code.

For every feasible plan of ``problems/grasp`` (and a few new objects): the fingers,
thickened by half their thickness, stay outside the true object, the torus and each other
(0.5 mm tolerance); every contact lies on the object; the reported contact forces balance
the weight and its moment and stay inside their friction cones.
"""

from pathlib import Path

import numpy as np
import pytest

from tests.lazy import LazyMap
from vine_plan.models.objects import load_object, parse_object
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

R = default_robot()
TOL_MM = 0.5
EXTRA = {
    "box_across": {"shape": "box", "size_mm": [60, 40, 30], "axis": [1, 0, 0], "mass_g": 40},
    "box_along_tip_turned": {
        "shape": "box",
        "size_mm": [70, 30, 50],
        "axis": [0, 0, 1],
        "mass_g": 30,
        "approach_roll_deg": 90,
    },
    "short_cylinder_along_tip": {
        "shape": "cylinder",
        "diameter_mm": 50,
        "length_mm": 40,
        "axis": [0, 0, 1],
        "mass_g": 30,
    },
    "light_sphere_90": {"shape": "sphere", "diameter_mm": 90, "mass_g": 30},
}


def _extra(name, d):
    return parse_object({"name": name, "friction": 0.5, "position_mm": [0, 0, 520], **d}, name)


OBJECTS = [load_object(p) for p in sorted(Path("problems/grasp").glob("*.toml"))] + [
    _extra(k, v) for k, v in EXTRA.items()
]
SUMMARIES = LazyMap((o.name for o in OBJECTS), lambda name: plan_grasp(R, _object(name)).summary())
NAMES = [o.name for o in OBJECTS]


def _object(name):
    return next(o for o in OBJECTS if o.name == name)


def _grasped(name) -> dict:
    """The object's plan summary; an object without a grasp has nothing to check here."""
    s = SUMMARIES[name]
    if not s["feasible"]:
        pytest.skip(f"{name}: no grasp to check")
    return s


def _box_frame(axis):
    """The object format's box frame: first edge along axis, second ⟂ to it in the plane with base z."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    ref = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    b = np.cross(ref, a)
    b /= np.linalg.norm(b)
    return np.stack([a, b, np.cross(a, b)])


def distance_to_object(obj: dict, p: np.ndarray) -> np.ndarray:
    """Signed distance [mm] from points (n, 3) to the object of the JSON."""
    q = p - np.asarray(obj["center_mm"])
    if obj["shape"] == "sphere":
        return np.linalg.norm(q, axis=1) - obj["diameter_mm"] / 2
    if obj["shape"] == "cylinder":
        a = np.asarray(obj["axis"]) / np.linalg.norm(obj["axis"])
        t = q @ a
        radial = np.linalg.norm(q - t[:, None] * a, axis=1) - obj["diameter_mm"] / 2
        axial = np.abs(t) - obj["length_mm"] / 2
        out = np.hypot(np.maximum(radial, 0), np.maximum(axial, 0))
        return out + np.minimum(np.maximum(radial, axial), 0)
    frame = np.asarray(obj["edges"]) if "edges" in obj else _box_frame(obj["axis"])
    assert np.allclose(frame[0], obj["axis"], atol=1e-6)
    local = np.abs(q @ frame.T) - np.asarray(obj["size_mm"]) / 2
    if obj["shape"] == "solid":  # the rounded family (a fitted object): the core box's section rounded, then all
        sec = np.hypot(np.maximum(local[:, 1], 0), np.maximum(local[:, 2], 0)) + np.minimum(local[:, 1:].max(axis=1), 0)
        sec -= obj["section_rounding_mm"]
        out = np.hypot(np.maximum(local[:, 0], 0), np.maximum(sec, 0)) + np.minimum(np.maximum(local[:, 0], sec), 0)
        return out - obj["rounding_mm"]
    return np.linalg.norm(np.maximum(local, 0), axis=1) + np.minimum(local.max(axis=1), 0)


def distance_to_torus(torus: dict, p: np.ndarray) -> np.ndarray:
    """Signed distance [mm] from points to the distal torus (ring and tube radius)."""
    n = np.asarray(torus["axis"])
    q = p - np.asarray(torus["center_mm"])
    h = q @ n
    rho = np.linalg.norm(q - h[:, None] * n, axis=1)
    return np.hypot(rho - torus["ring_radius_mm"], h) - torus["tube_radius_mm"]


def _dense(points):
    p = np.asarray(points, float)
    mids = [p[:-1] + f * (p[1:] - p[:-1]) for f in np.linspace(0, 1, 8, endpoint=False)]
    return np.vstack([*mids, p[-1:]])


def _segment_distance(a, b):
    return np.min(np.linalg.norm(_dense(a)[:, None, :] - _dense(b)[None, :, :], axis=-1))


def test_enough_feasible_plans_to_check():
    """The check covers the paper's retained objects and the new ones."""
    feasible = {n for n, s in SUMMARIES.items() if s["feasible"]}
    assert {"strawberry", "plastic_screw", "rectangular_object", "blue_mug", "box_across"} <= feasible


@pytest.mark.parametrize("name", NAMES)
def test_fingers_stay_outside_object_torus_and_each_other(name):
    """Fingers thickened by half their thickness overlap nothing beyond the tolerance."""
    s = _grasped(name)
    geo = s["geometry"]
    fingers = geo["fingers"]
    assert len(fingers) == 2 and all(len(f["points_mm"]) >= 16 for f in fingers)
    for f in fingers:
        pts = _dense(f["points_mm"])
        h2 = f["thickness_mm"] / 2
        assert distance_to_object(geo["object"], pts).min() >= h2 - TOL_MM, f["name"]
        assert distance_to_torus(geo["torus"], pts[1:]).min() >= h2 - TOL_MM, f["name"]
    a, b = fingers
    assert _segment_distance(a["points_mm"], b["points_mm"]) >= a["thickness_mm"] - TOL_MM


@pytest.mark.parametrize("name", NAMES)
def test_contacts_lie_on_the_object_and_hold_the_weight(name):
    """Contacts are on the object's surface; forces balance the weight and its moment inside
    the friction cones; the finger contacts touch their finger."""
    s = _grasped(name)
    geo = s["geometry"]
    obj = _object(name)
    contacts = s["contacts"]
    assert contacts
    pts = np.array([c["point_mm"] for c in contacts])
    assert np.abs(distance_to_object(geo["object"], pts)).max() <= TOL_MM
    forces = np.array([c["force_n"] for c in contacts])
    weight = np.asarray(s["weight_n"])
    assert np.linalg.norm(weight) == pytest.approx(obj.mass_kg * 9.81, rel=1e-6)
    assert np.allclose(forces.sum(axis=0) + weight, 0, atol=2e-3)
    com = np.asarray(s["center_of_mass_mm"]) * 1e-3
    moment = sum(
        np.cross(np.asarray(c["point_mm"]) * 1e-3 - com, f) + c["torsion_nm"] * np.asarray(c["normal"])
        for c, f in zip(contacts, forces, strict=True)
    )
    assert np.linalg.norm(moment) <= 2e-4
    for c, f in zip(contacts, forces, strict=True):
        n = np.asarray(c["normal"])
        fn = float(f @ n)
        assert fn >= -1e-6
        assert np.linalg.norm(f - fn * n) <= obj.friction * fn + 1e-4
        if c["on"] != "torus":
            finger = next(g for g in geo["fingers"] if g["name"] == c["on"])
            d = np.linalg.norm(_dense(finger["points_mm"]) - np.asarray(c["point_mm"]), axis=1).min()
            assert d <= finger["thickness_mm"] / 2 + TOL_MM
        else:
            assert abs(distance_to_torus(geo["torus"], np.asarray([c["point_mm"]]))[0]) <= TOL_MM


def test_every_candidate_says_whether_it_passed_every_check():
    """`candidates[].feasible` is true only for candidates that passed every check; the chosen is one."""
    for s in SUMMARIES.values():
        flags = [c["feasible"] for c in s["candidates"]]
        assert all(isinstance(f, bool) for f in flags)
        assert any(flags) == s["feasible"]
        if s["feasible"]:
            assert any(
                c["feasible"] and c["finger_set"] == s["finger_set"] and c["mode"] == s["mode"] for c in s["candidates"]
            )
