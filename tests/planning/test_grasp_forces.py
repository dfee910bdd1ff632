"""Issue 22's force law, checked on what ``grasp --json`` reports: every finger's moment about its
base, from the reported contact point and force, within F_block(p) L + k_tip(P_body) L · (tip travel
credited); the passive moment the stiffness times the pivot; the reported fingers the deflected ones."""

import itertools
import math

import numpy as np
import pytest

from vine_plan.models.body import coupling_of
from vine_plan.models.fingers import finger_of
from vine_plan.models.objects import load_object, parse_object
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

ROBOT = default_robot()


def _random_objects(seed: int, n: int):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        shape = ("sphere", "cylinder", "box")[i % 3]
        d = {
            "name": f"random_{seed}_{i}",
            "shape": shape,
            "mass_g": float(rng.uniform(15, 200)),
            "friction": float(rng.uniform(0.4, 0.8)),
            "position_mm": [0.0, 0.0, float(rng.uniform(520, 620))],
        }
        if shape == "sphere":
            d["diameter_mm"] = float(rng.uniform(30, 90))
        elif shape == "cylinder":
            d.update(diameter_mm=float(rng.uniform(20, 60)), length_mm=float(rng.uniform(60, 160)), axis=[1, 0, 0])
        else:
            d.update(size_mm=[float(v) for v in rng.uniform(25, 80, 3)], axis=[0, 0, 1])
        out.append(parse_object(d, d["name"]))
    return out


def _summaries():
    objs = [load_object(f"problems/grasp/{n}.toml") for n in ("strawberry", "plastic_screw", "domino_box")]
    objs += _random_objects(22, 4)
    out = [(o, plan_grasp(ROBOT, o)) for o in objs]
    feasible = [(o, r.summary()) for o, r in out if r.feasible]
    assert len(feasible) >= 4, [r.why for _, r in out]
    return feasible


@pytest.fixture(scope="module")
def summaries():
    return _summaries()


def _distance_to_polyline(p, pts):
    best = math.inf
    for a, b in itertools.pairwise(pts):
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-18), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def test_every_reported_finger_moment_is_paid_for_by_squeeze_and_measured_pivot_travel(summaries):
    """|M about the base| ≤ F_block(p) L + k_tip(P_body) L · travel, travel ≤ 20 mm, computed with
    numpy from the reported points and forces alone (the finger plane from the finger's points)."""
    c = coupling_of(ROBOT)
    checked = 0
    for _obj, s in summaries:
        design = finger_of(ROBOT, s["finger_set"])
        p_f, p_b = s["finger_pressure_kpa"] * 1e3, s["body_pressure_kpa"] * 1e3
        k_tip = float(c.stiffness(p_b))
        for f in s["geometry"]["fingers"]:
            pts = np.array(f["points_mm"]) * 1e-3
            base = pts[0]
            normal = np.linalg.svd(pts - pts.mean(axis=0))[2][2]  # the finger's plane
            contacts = [k for k in s["contacts"] if k["on"] == f["name"]]
            travel = f["tip_travel_mm"] * 1e-3
            assert travel <= 0.020 + 1e-9 and f["credited_tip_travel_mm"] <= 20.0 + 1e-9
            assert travel == pytest.approx(design.length_m * math.radians(f["pivot_deg"]), rel=1e-3, abs=1e-7)
            bound = float(design.blocking_force(p_f)) * design.length_m + k_tip * design.length_m * travel
            for k in contacts:
                arm = np.array(k["point_mm"]) * 1e-3 - base
                m = abs(float(np.dot(np.cross(arm, np.array(k["force_n"])), normal)))
                assert m <= bound * (1 + 1e-3) + 1e-6, (s["object"], f["name"], m, bound)
                checked += 1
    assert checked >= 4


def test_the_passive_moment_is_the_stiffness_times_the_pivot(summaries):
    """passive_moment_nm = pivot_stiffness × pivot (within 1 %), none without a pivot, and the
    stiffness is the measured tip stiffness times the finger's own length squared at most."""
    c = coupling_of(ROBOT)
    for _obj, s in summaries:
        design = finger_of(ROBOT, s["finger_set"])
        k_meas = float(c.stiffness(s["body_pressure_kpa"] * 1e3)) * design.length_m**2
        for f in s["geometry"]["fingers"]:
            k = f["pivot_stiffness_nm_per_rad"]
            assert k <= k_meas * (1 + 1e-6)
            want = k * math.radians(f["pivot_deg"])
            assert f["passive_moment_nm"] == pytest.approx(want, rel=0.01, abs=1e-7)


def test_the_reported_fingers_are_the_deflected_ones(summaries):
    """Each reported finger contact lies on the reported (deflected) finger's surface, half its
    thickness from its axis; and the axis is the undeflected one turned by the reported pivot."""
    from vine_plan.models.contact import finger_axis
    from vine_plan.planning.grasp_params import finger_geom

    pivoted = 0
    for _obj, s in summaries:
        _, fg = finger_geom(ROBOT, s["finger_set"])
        for f in s["geometry"]["fingers"]:
            pts = np.array(f["points_mm"]) * 1e-3
            for k in (k for k in s["contacts"] if k["on"] == f["name"]):
                d = _distance_to_polyline(np.array(k["point_mm"]) * 1e-3, pts)
                assert d == pytest.approx(fg.thickness_m / 2, abs=0.6e-3), (s["object"], f["name"])
            phi = math.radians(f["pivot_deg"])
            g = np.array(s["geometry"]["torus"]["center_mm"]) * 1e-3
            n = np.array(s["geometry"]["torus"]["axis"])
            rel = pts - g
            lateral = rel[0] - np.dot(rel[0], n) * n
            lateral /= np.linalg.norm(lateral)
            planar = np.column_stack([rel @ lateral, rel @ n])  # the finger in its own cross-section
            th, bend = math.radians(s["toroid_deg"]), math.radians(s["bending_deg"])
            deflected = finger_axis(fg, th, bend, len(pts) - 1, pivot_rad=phi)
            assert planar == pytest.approx(deflected, abs=5e-5), (s["object"], f["name"])
            if phi > 1e-3:
                pivoted += 1
                free = finger_axis(fg, th, bend, len(pts) - 1)
                reach = np.max(np.linalg.norm(free - free[0], axis=1))
                moved = np.max(np.linalg.norm(planar - free, axis=1))
                assert moved == pytest.approx(2 * math.sin(phi / 2) * reach, rel=0.02, abs=2e-5)
    assert pivoted >= 1


def test_body_pressure_is_not_penalised_where_it_raises_the_margin(summaries):
    """Pull-out rises with body pressure (paper Fig. 5G) and so does every margin of the model (pivot
    stiffness, torus capacity): each chosen grasp runs at the highest body pressure the robot allows
    (its channel's 40 kPa; roller traction holds to 47.8 kPa here)."""
    from vine_plan.models.body import max_retraction_pressure

    top = min(ROBOT.pressure["body"].max_pa, max_retraction_pressure(ROBOT)) / 1e3
    for _obj, s in summaries:
        assert s["body_pressure_kpa"] == pytest.approx(top, abs=0.05), s["object"]


def test_a_finger_channel_below_the_inflation_pressure_is_refused_by_the_precheck(tmp_path):
    """A robot whose finger channel ends below the 10 kPa that inflates the fingers refuses that set's
    candidates with the reason (it used to reach IPOPT with crossed bounds)."""
    from importlib import resources

    from vine_plan.robot import load_robot

    text = (resources.files("vine_plan") / "robots" / "prototype.toml").read_text(encoding="utf-8")
    i, j = text.index("[pressure.finger_a]"), text.index("[pressure.finger_b]")
    (tmp_path / "robot.toml").write_text(
        text[:i] + text[i:j].replace("max_kpa = { value = 50", "max_kpa = { value = 8") + text[j:]
    )
    robot = load_robot(str(tmp_path / "robot.toml"))
    res = plan_grasp(robot, load_object("problems/grasp/strawberry.toml"))
    refused = [c for c in res.candidates if c.solution.finger_set == "fingers_120"]
    assert refused and all("reaches only 8 kPa" in c.reason for c in refused)
    assert res.feasible and res.chosen.solution.finger_set == "fingers_70"
