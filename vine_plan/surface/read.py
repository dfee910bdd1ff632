"""Read a real surface: a mesh (STL, OBJ, PLY, OFF, GLB through trimesh, the ``mesh`` extra) or a
point cloud (PLY through trimesh; ``.npy``; CSV or whitespace text, three columns x y z), in mm or m.

Every bad file is one line naming the file and what is wrong (:class:`~vine_plan.errors.InvalidInputError`):
unreadable, empty, fewer than :data:`MIN_POINTS` points, NaN or infinite coordinates, or a size no
object has in the units given (a mesh in m read as mm is 1000 times too small).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.units import MM

MIN_POINTS = 20
"""Fewest points a fit takes [-]."""
SIZE_RANGE_MM = (1.0, 5000.0)
"""Plausible extents of a graspable object [mm] (below a millimetre or above 5 m, the units are wrong)."""
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
POINT_SUFFIXES = (".ply", ".npy", ".csv", ".txt", ".xyz")
UNITS = {"mm": MM, "m": 1.0}
"""Length units a surface file may be in, to metres."""


@dataclass(frozen=True)
class SurfaceFile:
    """What a surface file holds, in metres, in the file's own frame."""

    kind: str
    """``mesh`` or ``points``."""
    points_m: np.ndarray
    """The mesh's vertices or the cloud's points (n, 3) [m]."""
    faces: np.ndarray | None
    """Triangles (m, 3) of a mesh, else None."""
    path: str
    sha256: str
    """SHA-256 of the file's bytes (the fit's cache key)."""
    watertight: bool = False
    """Whether the mesh is closed and manifold (it has a volume and a volume centroid)."""

    def mesh(self):
        """The trimesh of a mesh file (None for points)."""
        if self.faces is None:
            return None
        import trimesh

        return trimesh.Trimesh(self.points_m, self.faces, process=False)


def digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _trimesh(path: Path, field: str):
    try:
        import trimesh
    except ImportError as e:
        raise InvalidInputError(
            f"{field} = {str(path)!r}: reading {path.suffix} files needs trimesh: pip install 'vine_plan[mesh]'"
        ) from e
    try:
        loaded = trimesh.load(str(path), force=None, process=False)
    except Exception as e:
        raise InvalidInputError(f"{field} = {str(path)!r}: cannot read it ({' '.join(str(e).split())[:160]})") from e
    if hasattr(loaded, "dump") and not hasattr(loaded, "faces"):  # a scene: its meshes as one
        loaded = loaded.dump(concatenate=True)
    # processing (merging duplicate vertices) drops non-finite ones silently: they are refused first
    _check_finite(np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), float), str(path), field)
    if isinstance(loaded, trimesh.Trimesh):
        loaded.process(validate=False)
    return loaded


def _text_points(path: Path, field: str) -> np.ndarray:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InvalidInputError(f"{field} = {str(path)!r}: cannot read it ({e.__class__.__name__})") from e
    rows = []
    for i, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cells = line.replace(",", " ").replace(";", " ").split()
        try:
            values = [float(c) for c in cells[:3]]
        except ValueError as e:
            if not rows:  # a header line
                continue
            raise InvalidInputError(
                f"{field} = {str(path)!r}: line {i} is not three numbers x y z: {line[:60]!r}"
            ) from e
        if len(values) != 3:
            raise InvalidInputError(f"{field} = {str(path)!r}: line {i} has {len(values)} columns; x y z are needed")
        rows.append(values)
    return np.array(rows, float).reshape(-1, 3)


def read_surface(path: str | Path, kind: str, units: str = "mm", field: str = "") -> SurfaceFile:
    """Read ``path`` as a ``mesh`` or as ``points`` in ``units`` (``mm`` or ``m``); ``field`` names it in errors."""
    p = Path(path)
    field = field or f"{kind}_file"
    if not p.is_file():
        raise InvalidInputError(f"{field} = {str(p)!r}: {'a folder, not a file' if p.is_dir() else 'no such file'}")
    if p.stat().st_size == 0:
        raise InvalidInputError(f"{field} = {str(p)!r}: the file is empty")
    suffix = p.suffix.lower()
    allowed = MESH_SUFFIXES if kind == "mesh" else POINT_SUFFIXES
    if suffix not in allowed:
        raise InvalidInputError(f"{field} = {str(p)!r}: a {kind} file is one of {', '.join(allowed)}")
    faces = None
    watertight = False
    if suffix == ".npy":
        try:
            pts = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise InvalidInputError(f"{field} = {str(p)!r}: cannot read it as a NumPy array ({e})") from e
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.issubdtype(pts.dtype, np.number):
            raise InvalidInputError(f"{field} = {str(p)!r}: holds an array of shape {pts.shape}; (n, 3) numbers needed")
    elif suffix in (".csv", ".txt", ".xyz"):
        pts = _text_points(p, field)
    else:
        loaded = _trimesh(p, field)
        pts = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), float)
        f = getattr(loaded, "faces", None)
        if kind == "mesh":
            if f is None or len(f) == 0:
                raise InvalidInputError(
                    f"{field} = {str(p)!r}: holds no faces (a point cloud?); give it as points_file"
                )
            faces = np.asarray(f, np.int64)
            watertight = bool(loaded.is_watertight and loaded.is_winding_consistent)
    pts = np.asarray(pts, float) * UNITS[units]
    _check_points(pts, str(p), field, units, 4 if faces is not None else MIN_POINTS)  # a mesh is sampled
    return SurfaceFile(kind, pts, faces, str(p), digest(p), watertight)


def read_any(path: str | Path, units: str = "mm", field: str = "file") -> SurfaceFile:
    """A mesh or a point cloud, told apart by the file: ``.npy``, CSV and text are points; a PLY is a
    mesh when it has faces; the other formats are meshes."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in POINT_SUFFIXES and suffix != ".ply":
        return read_surface(p, "points", units, field)
    if suffix == ".ply":
        try:
            return read_surface(p, "mesh", units, field)
        except InvalidInputError as e:
            if "holds no faces" not in str(e):
                raise
            return read_surface(p, "points", units, field)
    return read_surface(p, "mesh", units, field)


def _check_finite(pts: np.ndarray, path: str, field: str) -> None:
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            f"{field} = {path!r}: {int(bad.sum())} of its points {'has' if bad.sum() == 1 else 'have'} NaN or "
            f"infinite coordinates (the first is point {int(np.argmax(bad))}); remove them"
        )


def _check_points(pts: np.ndarray, path: str, field: str, units: str, least: int = MIN_POINTS) -> None:
    """The checks every surface file passes (``least`` < MIN_POINTS: a mesh's vertices, which are sampled)."""
    mesh = least < MIN_POINTS
    if len(pts) < least:
        raise InvalidInputError(
            f"{field} = {path!r}: {len(pts)} {'vertices' if mesh else 'points'}; a fit needs at least {least}"
        )
    _check_finite(pts, path, field)
    spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) / math.sqrt(len(pts))  # rms along each axis
    if spread[1] <= 1e-6 * spread[0]:  # no solid has them as its surface (a sampled edge, a wire)
        raise InvalidInputError(
            f"{field} = {path!r}: its {len(pts)} points lie on a line (their spread across it is "
            f"{spread[1] / MM:.2g} mm); a fit needs a surface: scan the object itself"
        )
    if mesh and spread[2] <= 1e-6 * spread[0]:  # a scan this flat is refused by the fit (one side seen)
        raise InvalidInputError(
            f"{field} = {path!r}: the mesh is flat (its vertices lie in one plane): it has no thickness to fit a "
            "solid to; give the object's thickness (a closed mesh), or its shape"
        )
    size_mm = float(np.ptp(pts, axis=0).max()) / MM
    lo, hi = SIZE_RANGE_MM
    if not lo <= size_mm <= hi:
        other = "m" if units == "mm" else "mm"
        raise InvalidInputError(
            f"{field} = {path!r}: the surface is {size_mm:.4g} mm across read in {units}, implausible for an object "
            f"({lo:g} to {hi:g} mm); is the file in {other}? (units = {other!r})"
        )
