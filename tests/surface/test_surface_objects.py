"""Objects from meshes and scans (issue 26): `object fit` writes an object file that reads back, an
object file may name a `mesh_file` or `points_file` (fitted on load, cached by the file's digest),
grasps planned on the fit match those planned on the exact primitive, and are checked against the
real surface: a finger that would cut it beyond the tolerance is refused, saying where. Bad input is
one line with exit code 2."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from vine_plan.cli import main  # noqa: E402
from vine_plan.models.objects import load_object, parse_object  # noqa: E402
from vine_plan.planning.grasp import plan_grasp  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
GRASP = ROOT / "problems" / "grasp"


def _object(tmp_path, name, **fields) -> Path:
    lines = ['schema = "vine_plan.object/1"', f'name = "{name}"']
    for k, v in fields.items():
        lines.append(f"{k} = {json.dumps(v)}")
    p = tmp_path / f"{name}.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "vine_plan.cli", *args], capture_output=True, text=True, cwd=ROOT)


def _one_line_exit_2(p, *needles):
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1, p.stderr
    for n in needles:
        assert n in p.stderr, p.stderr


# ---------------------------------------------------------------------- the fit's file and cache
def test_object_fit_writes_an_object_file_that_reads_back(tmp_path):
    mesh = trimesh.creation.box((60.0, 40.0, 30.0))
    mesh.export(tmp_path / "box.stl")
    out = tmp_path / "box.toml"
    p = _cli("object", "fit", str(tmp_path / "box.stl"), "-o", str(out), "--density", "500",
             "--origin-mm", "0", "0", "520", "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["member"] == "box" and d["fit"]["sha256"] == d["sha256"] and d["fit"]["rms_mm"] < 0.01
    obj = load_object(out)
    assert obj.shape == "solid" and obj.fit["member"] == "box"
    assert sorted(obj.dims_m[:3]) == pytest.approx([0.030, 0.040, 0.060], abs=1e-6)
    assert obj.mass_kg == pytest.approx(500 * 60e-3 * 40e-3 * 30e-3, rel=1e-6)  # density × the mesh's volume
    assert np.allclose(obj.position_m, (0, 0, 0.52), atol=1e-6)
    text = out.read_text()
    assert "# friction: assumed" in text and "friction = 0.5" in text and "[fit]" in text


def test_the_fit_is_cached_by_the_files_digest(tmp_path, monkeypatch):
    from vine_plan.surface import objects as so

    mesh = trimesh.creation.icosphere(3, 25.0)
    mesh.export(tmp_path / "s.stl")
    f = _object(tmp_path, "s", mesh_file="s.stl", surface_origin_mm=[0, 0, 550], mass_g=21, friction=0.6)
    first = load_object(f)
    monkeypatch.setattr(so, "fit_solid", lambda *a, **k: pytest.fail("fitted again: the cache was not used"))
    again = load_object(f)
    assert again.dims_m == first.dims_m
    trimesh.creation.icosphere(3, 20.0).export(tmp_path / "s.stl")  # other bytes: a new digest, a new fit
    with pytest.raises(pytest.fail.Exception, match="fitted again"):
        load_object(f)


# ---------------------------------------------------------------------- bad input: one line, exit 2
def _nan_vertex_obj(folder: Path) -> None:
    """A 60×40×30 mm box as OBJ with its first vertex NaN."""
    lines = trimesh.creation.box((60.0, 40.0, 30.0)).export(file_type="obj").splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("v "))
    lines[first] = "v nan 20 15"
    (folder / "e.obj").write_text("\n".join(lines) + "\n")


FLAT_OBJ = "v 0 0 500\nv 40 0 500\nv 40 40 500\nv 0 40 500\nf 1 2 3\nf 1 3 4\n"


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda d: (d / "e.csv").write_text(""), "the file is empty"),
        (lambda d: (d / "e.stl").write_bytes(b"solid nothing\x00\x01garbage" * 3), "e.stl"),
        (lambda d: np.save(d / "e.npy", np.random.default_rng(0).normal(size=(10, 3)) * 30), "10 points"),
        (
            lambda d: np.save(d / "e.npy", np.r_[np.random.default_rng(0).normal(size=(30, 3)) * 30, [[np.nan, 0, 0]]]),
            "NaN",
        ),
        (lambda d: trimesh.creation.icosphere(3, 0.025).export(d / "e.stl"), "implausible"),  # metres read as mm
        (lambda d: (d / "e.csv").write_text("x,y,z\n1,2\n"), "x y z"),
        # from the independent check (issue 26): a wire (a traceback before), a NaN vertex in a mesh
        # (dropped silently by trimesh's processing before), a mesh of one flat face (a disc fitted to it)
        (lambda d: np.save(d / "e.npy", np.c_[np.zeros((40, 2)), np.linspace(480, 540, 40)]), "lie on a line"),
        (_nan_vertex_obj, "NaN"),
        (lambda d: (d / "e.obj").write_text(FLAT_OBJ), "the mesh is flat"),
    ],
)
def test_bad_surface_files_are_one_line_with_exit_2(tmp_path, make, needle):
    make(tmp_path)
    src = next(tmp_path.glob("e.*"))
    _one_line_exit_2(_cli("object", "fit", str(src), "-o", str(tmp_path / "o.toml"), "--mass-g", "10"), needle)
    assert not (tmp_path / "o.toml").exists()


def test_a_volume_needs_a_closed_mesh_and_a_poor_fit_is_refused(tmp_path):
    open_cyl = trimesh.creation.cylinder(20.0, 60.0, sections=32)
    open_cyl.update_faces(np.abs(open_cyl.face_normals[:, 2]) < 0.5)  # no caps: not closed
    open_cyl.export(tmp_path / "tube.stl")
    p = _cli("object", "fit", str(tmp_path / "tube.stl"), "-o", str(tmp_path / "o.toml"), "--density", "900")
    _one_line_exit_2(p, "--density", "not a closed, manifold mesh")
    shutil_mug = GRASP / "surfaces" / "mug.stl"
    p = _cli("object", "fit", str(shutil_mug), "-o", str(tmp_path / "o.toml"), "--mass-g", "550")
    _one_line_exit_2(p, "exceeds fit_tolerance_mm = 2")  # the handle: not one of the family's shapes
    f = _object(tmp_path, "both", shape="sphere", mesh_file=str(shutil_mug), mass_g=1, friction=0.5)
    _one_line_exit_2(_cli("grasp", str(f), "--json"), "shape", "mesh_file")
    f = _object(tmp_path, "gone", mesh_file="missing.stl", mass_g=1, friction=0.5)
    _one_line_exit_2(_cli("grasp", str(f)), "no such file")
    trimesh.creation.box((60.0, 40.0, 30.0)).export(tmp_path / "box.stl")
    box = str(tmp_path / "box.stl")
    p = _cli("object", "fit", box, "-o", str(tmp_path / "o.toml"), "--mass-g", "5", "--density", "9")
    _one_line_exit_2(p, "give one, not both")


def test_a_robust_fraction_leaves_out_at_most_that_share_and_a_scan_with_strays_is_told_of_it(tmp_path):
    """The fit encloses all but at most floor(f n) of n points (a quantile had left one more out),
    and a scan whose stray points spoil the fit is told how to leave them out."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(4000, 3))
    sphere = 25.0 * d / np.linalg.norm(d, axis=1, keepdims=True) + rng.normal(0, 0.3, (4000, 1)) * d / np.linalg.norm(
        d, axis=1, keepdims=True
    )
    pts = np.r_[sphere, rng.uniform(-60, 60, (60, 3))] + [0, 0, 500]  # 1.5 % strays
    np.save(tmp_path / "s.npy", pts)
    for f in (0.02, 0.0151, 0.05):
        p = _cli("object", "fit", str(tmp_path / "s.npy"), "-o", str(tmp_path / "o.toml"), "--mass-g", "20",
                 "--robust-fraction", str(f), "--json")  # fmt: skip
        assert p.returncode == 0, p.stderr
        enclosed = json.loads(p.stdout)["fit"]["enclosed_fraction"]
        assert round((1.0 - enclosed) * len(pts)) <= math.floor(f * len(pts)), (f, enclosed)
    p = _cli("object", "fit", str(tmp_path / "s.npy"), "-o", str(tmp_path / "o.toml"), "--mass-g", "20")
    _one_line_exit_2(p, "exceeds fit_tolerance_mm", "--robust-fraction")


# ---------------------------------------------------------------------- grasps on the fit, checked on the surface
def _primitive_and_mesh(tmp_path, kind):
    if kind == "sphere":  # the strawberry (Table S2)
        prim = {"shape": "sphere", "diameter_mm": 50.0, "position_mm": [0, 0, 550]}
        mesh, at = trimesh.creation.icosphere(4, 25.0), [0, 0, 550]
        mass = {"mass_g": 21.0, "friction": 0.6, "max_contact_force_n": 1.5}
    else:  # the small cylinder's class: a 40 mm cylinder, axis vertical
        prim = {"shape": "cylinder", "diameter_mm": 40.0, "length_mm": 70.0, "axis": [0, 1, 0],
                "position_mm": [0, 0, 500]}  # fmt: skip
        mesh = trimesh.creation.cylinder(20.0, 70.0, sections=128)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
        at = [0, 0, 500]
        mass = {"mass_g": 80.0, "friction": 0.6}
    mesh.export(tmp_path / f"{kind}.stl")
    exact = parse_object({"schema": "vine_plan.object/1", "name": kind, **prim, **mass}, "exact")
    fitted = load_object(_object(tmp_path, f"{kind}_mesh", mesh_file=f"{kind}.stl", surface_origin_mm=at, **mass))
    return exact, fitted


@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
def test_a_grasp_on_the_fit_matches_the_grasp_on_the_exact_primitive(robot, tmp_path, kind):
    exact, fitted = _primitive_and_mesh(tmp_path, kind)
    a, b = plan_grasp(robot, exact), plan_grasp(robot, fitted)
    assert a.feasible and b.feasible
    sa, sb = a.chosen.solution, b.chosen.solution
    assert (sb.finger_set, sb.mode) == (sa.finger_set, sa.mode)
    assert b.force.margin_n == pytest.approx(a.force.margin_n, rel=0.10)
    geo = b.summary()["geometry"]["object"]["surface"]
    assert geo["kind"] == "mesh" and geo["finger_clearance_mm"] > -geo["tolerance_mm"]
    assert max(geo["contact_distance_mm"]) <= geo["fit"]["max_residual_mm"] + geo["fit"]["inflation_mm"] + 0.05


def test_the_scan_grasp_touches_the_true_sphere_within_3_mm(robot):
    obj = load_object(GRASP / "strawberry_scan.toml")
    res = plan_grasp(robot, obj)
    assert res.feasible
    s = res.summary()
    centre, r = np.array([0.0, 0.0, 550.0]), 25.0  # the sphere the scan was made from (surfaces/make.py)
    pts = np.array([c["point_mm"] for c in s["contacts"]])
    assert len(pts) >= 2
    assert np.abs(np.linalg.norm(pts - centre, axis=1) - r).max() <= 3.0
    assert obj.surface.kind == "points" and obj.fit["robust_fraction"] == 0.02


def test_the_mug_grasp_clears_the_handle_by_trimeshs_own_distance(robot):
    obj = load_object(GRASP / "mug_mesh.toml")
    res = plan_grasp(robot, obj)
    assert res.feasible, res.why
    mesh = trimesh.load(GRASP / "surfaces" / "mug.stl")  # in the base frame already (surfaces/make.py)
    handle = mesh.submesh([np.flatnonzero(mesh.triangles_center[:, 2] > 380 + 41 - 3 + 0.5)], append=True)
    assert handle.bounds[1, 2] == pytest.approx(380 + 41 + 24, abs=0.1)  # the handle: 24 mm out beyond the wall
    for f in res.summary()["geometry"]["fingers"]:
        pts = np.asarray(f["points_mm"])
        _p, dist, _t = trimesh.proximity.closest_point(handle, pts)
        assert dist.min() - f["thickness_mm"] / 2 > 0.0, (f["name"], dist.min())
        _p, dist, _t = trimesh.proximity.closest_point(mesh, pts)
        assert dist.min() - f["thickness_mm"] / 2 > -1.0  # the whole mug: within the planner's touch
    # the contacts are on the real mug (the independent check of issue 26: on a solid enclosing the
    # handle too, the fingers pressed 10 mm off it), and the margin is the bare cylinder's (mug_mesh.toml)
    contacts = np.array([c["point_mm"] for c in res.summary()["contacts"]])
    _p, dist, _t = trimesh.proximity.closest_point(mesh, contacts)
    assert len(contacts) >= 2 and dist.max() <= 1.0, dist
    lo, hi = obj.expected["margin_n_min"], obj.expected["margin_n_max"]
    assert lo <= res.force.margin_n <= hi


def test_fingers_that_would_cut_the_real_surface_are_refused_saying_where(robot, tmp_path):
    """A scan whose fit leaves out a ridge (its robust fraction): the ridge stands where the fingers
    close, so every grasp would cut it and is refused, naming the finger and the point."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ball = np.array([0, 0, 550.0]) + 25.0 * d
    a = np.linspace(0, 2 * math.pi, 120, endpoint=False)
    ridges = [np.array([0, 0, 550.0]) + 31.0 * np.column_stack([np.cos(a), np.sin(a), 0 * a])]
    ridges.append(np.array([0, 0, 550.0]) + 31.0 * np.column_stack([np.cos(a), 0 * a, np.sin(a)]))
    ridges.append(np.array([0, 0, 550.0]) + 31.0 * np.column_stack([0 * a, np.cos(a), np.sin(a)]))
    np.save(tmp_path / "ridged.npy", np.vstack([ball, *ridges]))
    f = _object(tmp_path, "ridged", points_file="ridged.npy", robust_fraction=0.12, mass_g=21, friction=0.6)
    obj = load_object(f)
    assert obj.fit["member"] == "sphere" and obj.fit["enclosed_fraction"] < 0.9  # the ridges left out
    res = plan_grasp(robot, obj, all_candidates=True)
    assert not res.feasible
    cut = [c.reason for c in res.candidates if "cuts the real surface" in c.reason]
    assert cut, [c.reason for c in res.candidates]
    assert "points" in cut[0] and " mm at [" in cut[0] and "tolerance 1 mm" in cut[0]


# ---------------------------------------------------------------------- the plan, the viewer, the figure
def test_the_plan_keeps_the_real_surface_for_drawing(robot, tmp_path):
    from vine_plan.plan.read import load_plan
    from vine_plan.view.scene import object_shapes

    res = plan_grasp(robot, load_object(GRASP / "capsule_mesh.toml"))
    path = res.plan.save(tmp_path / "p.json")
    back = load_plan(path, robot)
    solid = back.scene.objects[0].solid
    assert solid.shape == "solid" and solid.surface.kind == "mesh" and solid.surface.faces
    kept = res.plan.scene.objects[0].solid.surface
    assert np.allclose(solid.surface.points_m, kept.points_m, atol=1e-6) and solid.surface.faces == kept.faces
    real, fit = object_shapes("/things/object", solid)
    assert real.kind == "mesh" and fit.kind == "mesh" and fit.data["wireframe"]
    d = np.linalg.norm(fit.data["vertices"] - np.asarray(solid.center_m), axis=1)
    assert d.min() == pytest.approx(0.02, abs=2e-4) and d.max() == pytest.approx(0.04, abs=2e-4)  # the capsule


def test_the_grasp_figure_draws_the_real_surface(tmp_path, capsys):
    out = tmp_path / "g.png"
    assert main(["grasp", str(GRASP / "strawberry_scan.toml"), "--plot", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert out.stat().st_size > 50_000 and d["geometry"]["object"]["surface"]["kind"] == "points"


def test_the_examples_script_reproduces_the_surfaces(tmp_path):
    p = subprocess.run([sys.executable, str(GRASP / "surfaces" / "make.py"), "--surfaces-only", str(tmp_path)],
                       capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0, p.stderr
    for f in tmp_path.iterdir():
        assert f.read_bytes() == (GRASP / "surfaces" / f.name).read_bytes(), f.name
    assert {f.name for f in tmp_path.iterdir()} == {"capsule.stl", "rotated_box.stl", "mug.stl", "strawberry_scan.npy"}
