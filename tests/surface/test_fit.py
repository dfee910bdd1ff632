"""The solid fitted to real surfaces (issue 26): trimesh's primitives at random poses and sizes are
recovered within 2 %, a fit encloses what it is fitted to (all of a mesh, all but the stated robust
fraction of a scan), and a single noisy view of a sphere gives a fit that encloses the true sphere."""

import math

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from vine_plan.surface.fit import fit_solid  # noqa: E402

RUNS = 20


def _pose(rng):
    t = np.eye(4)
    t[:3, :3] = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
    t[:3, 3] = rng.uniform(-0.3, 0.3, 3) + np.array([0.0, 0.0, 0.5])
    return t


def _primitive(kind, rng):
    """A trimesh primitive of random size [m] and its true (half extents, section rounding, rounding)."""
    if kind == "sphere":
        r = rng.uniform(0.01, 0.08)
        return trimesh.creation.icosphere(4, r), ((0, 0, 0), 0.0, r)
    if kind == "cylinder":
        r, h = rng.uniform(0.01, 0.06), rng.uniform(0.02, 0.2)
        return trimesh.creation.cylinder(r, h, sections=128), ((h / 2, 0, 0), r, 0.0)
    if kind == "capsule":
        r, h = rng.uniform(0.01, 0.04), rng.uniform(0.03, 0.15)
        return trimesh.creation.capsule(height=h, radius=r, count=[64, 64]), ((h / 2, 0, 0), 0.0, r)
    e = np.sort(rng.uniform(0.02, 0.15, 3))[::-1]
    while np.min(np.diff(e[::-1])) < 0.004:  # distinct edges: the frame is then defined
        e = np.sort(rng.uniform(0.02, 0.15, 3))[::-1]
    return trimesh.creation.box(e), (tuple(e / 2), 0.0, 0.0)


def _dims(half, rho_cs, rho):
    """Sizes to compare, frame-free: the solid's full extents along its axes, sorted."""
    h = np.asarray(half, float)
    return np.sort(2 * (h + rho + np.array([0.0, rho_cs, rho_cs])))


@pytest.mark.parametrize("kind", ["sphere", "cylinder", "capsule", "box"])
def test_primitives_at_random_poses_are_recovered_within_2_percent(kind):
    rng = np.random.default_rng({"sphere": 1, "cylinder": 2, "capsule": 3, "box": 4}[kind])
    worst = 0.0
    for _ in range(RUNS):
        mesh, truth = _primitive(kind, rng)
        pose = _pose(rng)
        mesh.apply_transform(pose)
        samples, _ = trimesh.sample.sample_surface(mesh, 6000, seed=int(rng.integers(1 << 30)))
        fit = fit_solid(samples, enclose=mesh.vertices)
        assert fit.member == ("sphere" if kind == "sphere" else kind), fit
        got, want = _dims(fit.half_m, fit.section_rounding_m, fit.rounding_m), _dims(*truth)
        err = np.max(np.abs(got - want) / want)
        worst = max(worst, err)
        assert err < 0.02, (kind, got, want)
        if kind in ("cylinder", "capsule"):  # the axis is the primitive's (trimesh's are along z)
            assert abs(np.dot(fit.axes[0], pose[:3, 2])) > 0.999
        if kind == "box":  # each edge along one of the box's
            assert np.allclose(np.sort(np.abs(np.asarray(fit.axes) @ pose[:3, :3]).max(axis=1)), 1.0, atol=1e-3)
        assert np.linalg.norm(np.asarray(fit.center_m) - mesh.bounds.mean(axis=0)) < 0.01 * want.max()
        assert fit.distance(mesh.vertices).max() <= 1e-9  # it encloses the mesh
    print(f"{kind}: worst relative error {worst:.4%}")


def test_a_robust_fit_leaves_out_at_most_its_fraction():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(4000, 3))
    p = 0.03 * d / np.linalg.norm(d, axis=1, keepdims=True) + rng.normal(0, 0.001, (4000, 3))
    fit = fit_solid(p, robust_fraction=0.02)
    outside = float(np.mean(fit.distance(p) > 1e-12))
    assert outside <= 0.02 + 1e-9 and fit.enclosed_fraction >= 0.98
    assert abs(fit.rounding_m - fit.inflation_m - 0.03) < 0.001  # the least-squares radius, before inflation
    exact = fit_solid(p)
    assert exact.distance(p).max() <= 1e-12  # without a fraction it encloses every point


def test_a_single_noisy_view_of_a_sphere_encloses_the_true_sphere():
    """The strawberry-sized sphere (50 mm) seen once from the base: its near half, 1 mm depth noise."""
    rng = np.random.default_rng(11)
    c, r = np.array([0.0, 0.0, 0.55]), 0.025
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = c + r * d
    ray = p / np.linalg.norm(p, axis=1, keepdims=True)
    seen = np.einsum("ij,ij->i", d, -ray) > 0.05
    p = p[seen][:3000] + rng.normal(0, 0.001, (3000, 1)) * ray[seen][:3000]
    fit = fit_solid(p, robust_fraction=0.02)
    assert fit.member == "sphere"
    truth = c + r * d  # the whole sphere, the unseen half too
    assert fit.distance(truth).max() <= 0.0, "the fit must enclose the true object"
    assert fit.distance(truth).min() >= -0.003  # and stay within 3 mm of it


def test_a_mug_handle_deepens_the_section_instead_of_rounding_everything_out():
    body = trimesh.creation.cylinder(radius=0.041, height=0.095, sections=96)
    ring = trimesh.creation.torus(major_radius=0.022, minor_radius=0.005)
    ring.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    ring.apply_translation([0.0, 0.0, 0.041 - 0.003])
    mug = trimesh.util.concatenate([body, ring])
    samples, _ = trimesh.sample.sample_surface(mug, 6000, seed=0)
    fit = fit_solid(samples, enclose=mug.vertices)
    assert fit.distance(mug.vertices).max() <= 1e-9
    ext = sorted(2 * (np.asarray(fit.half_m) + fit.rounding_m + np.array([0, 1, 1]) * fit.section_rounding_m))
    # about 82 mm across, 95 tall and 82 + 27 mm deep with the handle: not 109 mm across everywhere
    assert ext[0] < 0.086 and ext[2] < 0.115, ext


def _view(mesh, n, rng, noise=0.001):
    """One view from the base (the origin) of a mesh [m]: its facing side, depth noise along each ray."""
    pts, face = trimesh.sample.sample_surface(mesh, 4 * n, seed=int(rng.integers(1 << 30)))
    ray = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    seen = np.einsum("ij,ij->i", mesh.face_normals[face], ray) < -0.05
    return pts[seen][:n] + rng.normal(0.0, noise, (min(n, int(seen.sum())), 1)) * ray[seen][:n]


def test_a_noisy_view_of_a_turned_box_fits_a_box_not_a_huge_cylinder():
    """Found by the independent check: 1 mm of noise put every member within 10 % of the best RMS, and
    the simplest, a cylinder 1.7 m across, was kept. A solid reaching beyond the points' extent is not
    what they show."""
    rng = np.random.default_rng(2)
    box = trimesh.creation.box((0.05, 0.04, 0.06))
    box.apply_transform(trimesh.transformations.rotation_matrix(math.radians(30), [0, 1, 0]))
    box.apply_translation([0, 0, 0.52])
    fit = fit_solid(_view(box, 3000, rng), robust_fraction=0.02)
    reach = np.asarray(fit.half_m) + fit.rounding_m + np.array([0, 1, 1]) * fit.section_rounding_m
    assert np.sort(2 * reach) == pytest.approx([0.04, 0.05, 0.06], abs=0.005), (fit.member, 2 * reach)
    assert np.linalg.norm(np.asarray(fit.center_m) - [0, 0, 0.52]) < 0.003


def test_a_scan_of_one_face_is_refused_its_depth_unknown():
    from vine_plan.errors import InvalidInputError

    rng = np.random.default_rng(4)
    box = trimesh.creation.box((0.05, 0.04, 0.06))
    box.apply_translation([0, 0, 0.52])  # face-on: the view sees only its near face
    with pytest.raises(InvalidInputError, match="one side of a thin solid"):
        fit_solid(_view(box, 3000, rng), robust_fraction=0.02, scan=True)


def test_gross_outliers_within_the_robust_fraction_do_not_steer_the_fit():
    rng = np.random.default_rng(6)
    d = rng.normal(size=(2000, 3))
    centre = np.array([0, 0, 0.5])
    ball = centre + 0.03 * d / np.linalg.norm(d, axis=1, keepdims=True) + rng.normal(0, 0.0005, (2000, 3))
    far = centre + rng.uniform(-0.1, 0.1, (20, 3))  # 1 % anywhere in a 200 mm cube
    fit = fit_solid(np.vstack([ball, far]), robust_fraction=0.02, scan=True)
    assert fit.member == "sphere" and abs(fit.rounding_m - fit.inflation_m - 0.03) < 0.001
    assert fit.rms_m < 0.001
