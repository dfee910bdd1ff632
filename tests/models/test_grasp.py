"""Grasp geometry: enclosure, maximum enclosable cylinder, forces, workspaces (Fig. 5, S11)."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vine_plan.models.fingers import load_finger
from vine_plan.models.grasp import (
    best_enclosable_radius,
    body_region,
    collision_pressure,
    contact_on_cylinder,
    decompose_force,
    enclosure_margin,
    enclosure_workspace,
    fingertip_force_direction,
    friction_margin,
    max_enclosable_radius,
    max_enclosable_radius_scan,
    min_closable_radius,
    pair_config,
    reachable_workspace,
    torsional_capacity,
)
from vine_plan.units import DEG, KPA

RT = 0.03175
OFF = 25 * DEG
F12 = load_finger("pleated_120_np12")
F16 = load_finger("pleated_120_np16")
DESIGNS = [load_finger(f"pleated_120_np{n}") for n in (10, 12, 14, 16)] + [load_finger("pleated_70_np12")]
P = np.arange(0, 51, 1.0) * KPA
T = np.arange(0, 181, 1.0) * DEG


def _map(f):
    return 2 * max_enclosable_radius(f, RT, P[:, None], T[None, :], OFF)


MAPS = {f.name: _map(f) for f in DESIGNS}


def test_enclosure_condition_at_its_boundary():
    """The margin is zero where θ_t − θ_b − θ_off = 90° and changes sign across it."""
    th_b = 30 * DEG
    edge = math.pi / 2 + th_b + OFF
    assert enclosure_margin(edge, th_b, OFF) == pytest.approx(0.0, abs=1e-15)
    assert enclosure_margin(edge - 1e-6, th_b, OFF) > 0 > enclosure_margin(edge + 1e-6, th_b, OFF)


def test_larger_toroid_angle_needs_more_bending_for_enclosure():
    """The lowest pressure that encloses rises with toroid angle (paper Fig. 5D)."""
    need = []
    for th in np.arange(120, 181, 10) * DEG:
        c = pair_config(F16, RT, P, th, OFF)
        need.append(P[np.argmax(c.enclosing)] if c.enclosing.any() else np.inf)
    assert all(b >= a for a, b in itertools.pairwise(need))
    assert need[-1] > need[0]


@pytest.mark.parametrize(("p_kpa", "th_deg"), [(0, 105), (10, 110), (20, 120), (30, 140), (40, 150), (50, 160)])
def test_bisection_agrees_with_brute_force_scan(p_kpa, th_deg):
    """The bisection's maximum radius matches a fine radius grid scan within the grid step."""
    r_bis = float(max_enclosable_radius(F12, RT, p_kpa * KPA, th_deg * DEG, OFF))
    radii = np.arange(0.0, 0.15, 0.0002)
    r_scan = max_enclosable_radius_scan(F12, RT, p_kpa * KPA, th_deg * DEG, OFF, radii)
    assert not math.isnan(r_bis) and not math.isnan(r_scan)
    assert r_bis == pytest.approx(r_scan, abs=0.0003)


def test_diameter_at_fixed_toroid_shrinks_with_pressure():
    """At a fixed toroid angle, pressure closes the fingers and the largest object shrinks."""
    for name, d in MAPS.items():
        for j in range(d.shape[1]):
            col = d[:, j]
            ok = ~np.isnan(col)
            if ok.sum() > 1:
                v = col[ok]
                assert np.all(np.diff(v) <= 1e-6), (name, T[j] / DEG)


def test_diameter_at_fixed_pressure_grows_with_toroid_angle_up_to_the_limit():
    """At a fixed pressure the largest object grows with toroid angle across the feasible band."""
    for name, d in MAPS.items():
        for i, row in enumerate(d):
            v = row[~np.isnan(row)]
            assert np.all(np.diff(v) >= -1e-6), (name, P[i] / KPA)


def test_best_diameter_grows_with_pressure_while_enclosure_bounds_the_band():
    """The best diameter over all toroid angles grows with pressure where the enclosure
    condition sets the band's upper edge (MODEL.md §5): higher pressure keeps enclosure at
    larger toroid angles, where the aperture is wider."""
    for f in DESIGNS:
        best = []
        for p in np.arange(0, 51, 2.5) * KPA:
            b = best_enclosable_radius(f, RT, p, OFF)
            if b.limit != "enclosure":
                break  # from here the fingertip-extraction limit binds instead (see the note)
            best.append(b.radius_m)
        assert len(best) >= 4, f.name
        assert np.all(np.diff(best) > -1e-4), (f.name, np.round(np.array(best) * 2e3, 2))
        assert best[-1] > best[0] + 0.005


def test_best_toroid_angle_rises_with_pressure():
    """Higher pressure keeps enclosure at larger toroid angles (the band moves outward)."""
    for f in DESIGNS:
        th = [best_enclosable_radius(f, RT, p, OFF).toroid_rad for p in np.arange(0, 51, 5) * KPA]
        assert np.all(np.diff(th) > 0), f.name


def test_beach_ball_exceeds_the_enclosure_limit():
    """No configuration of either finger set encloses the 200 mm ball (paper Fig. 6C)."""
    assert np.nanmax(MAPS["pleated_120_np12"]) < 0.2
    assert np.nanmax(MAPS["pleated_70_np12"]) < 0.2


def test_no_enclosure_where_fingers_cross_or_enclosure_fails():
    """Cells are empty where the centerlines cross the midline or θ_t − θ_b − θ_off ≥ 90°."""
    pp, tt = np.meshgrid(P, T, indexing="ij")
    c = pair_config(F12, RT, pp, tt, OFF)
    d = MAPS["pleated_120_np12"].ravel()
    assert np.all(np.isnan(d[c.crossing | ~c.enclosing]))


def test_interdigitation_smallest_closable_object():
    """Objects smaller than the pocket left at the collision pressure are never squeezed:
    the smallest closable object is below the largest enclosable one, and shrinks as the
    fingers close further."""
    th = 115 * DEG
    pc = collision_pressure(F12, RT, th, OFF, 50 * KPA)
    assert 0 < pc < 50 * KPA
    rmin = min_closable_radius(F12, RT, th, OFF, 50 * KPA)
    rmax = np.nanmax(max_enclosable_radius(F12, RT, P, th, OFF))
    assert 0 < rmin < rmax
    c_open = pair_config(F12, RT, pc * 0.5, th, OFF)
    assert not c_open.crossing[0]


@given(st.floats(0, 2 * math.pi), st.floats(0, 2 * math.pi))
def test_force_decomposition_preserves_magnitude(h, a):
    """A unit fingertip force splits into normal and tangential parts of unit norm."""
    fx, fy = fingertip_force_direction(h)
    fn, ft = decompose_force(fx, fy, math.cos(a), math.sin(a))
    assert fn * fn + ft * ft == pytest.approx(1.0)


def test_friction_and_torsion():
    """|F_t| ≤ μ F_n holds inside the cone; the patch resists (2/3) μ a F_n."""
    assert friction_margin(1.0, 0.4, 0.5) == pytest.approx(0.1)
    assert friction_margin(1.0, -0.6, 0.5) < 0
    assert torsional_capacity(0.5, 0.005, 2.0) == pytest.approx(2 / 3 * 0.5 * 0.005 * 2.0)


def test_fingertip_force_presses_into_a_cylinder_between_the_tips():
    """A closing fingertip on a cylinder between the fingers pushes into it (F_n > 0)."""
    fn, ft = contact_on_cylinder(F12, RT, 40 * KPA, 140 * DEG, OFF, 0.06)
    assert fn > 0
    assert math.hypot(fn, ft) == pytest.approx(1.0)


def test_workspaces_are_nested_and_outside_the_body():
    """The enclosure-compatible workspace lies within the reachable one, outside the robot."""
    pr = np.arange(0, 51, 10) * KPA
    tr = np.arange(0, 181, 5) * DEG
    reach = reachable_workspace(F12, RT, OFF, pr, tr)
    encl = enclosure_workspace(F12, RT, OFF, pr, tr)
    assert reach.area > 0 and encl.area > 0
    assert encl.difference(reach).area < 0.02 * encl.area
    assert reach.intersection(body_region(RT)).area < 1e-9
