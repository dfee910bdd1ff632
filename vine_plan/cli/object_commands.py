"""``vine-plan object fit``: the object solid fitted to a mesh or a scan, written as an object file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tomli_w

from vine_plan.cli.commands import Result
from vine_plan.errors import InvalidInputError
from vine_plan.units import GRAM, MM


def object_fit(args) -> Result:
    """Fit the solid to a mesh or point cloud and write a normal object file (exit 2 on bad input)."""
    from vine_plan.io import atomic_write_text, check_folder
    from vine_plan.models.objects import parse_object
    from vine_plan.surface.objects import check_fit, fit_info, fit_surface, placed, solid_dims_mm, volume_of
    from vine_plan.surface.read import read_any

    check_folder(args.output)
    args.friction_given = args.friction is not None
    args.friction = 0.5 if args.friction is None else args.friction
    sf = read_any(args.file, args.units, "file")
    pts = placed(sf, args.origin_mm or (0.0, 0.0, 0.0), None)
    fit = fit_surface(sf, pts, args.robust_fraction)
    stray = "--robust-fraction" if sf.kind == "points" and args.robust_fraction == 0.0 else ""
    check_fit(fit, args.tolerance_mm, f"file = {args.file!r}", stray)
    volume, centroid = volume_of(sf, pts)
    if args.density is not None and args.mass_g is not None:
        raise InvalidInputError(f"--mass-g {args.mass_g:g} and --density {args.density:g}: give one, not both")
    if args.density is not None:
        if volume is None:
            raise InvalidInputError(
                f"--density = {args.density:g}: needs a volume, and {args.file} is not a closed, manifold mesh "
                "(give --mass-g)"
            )
        mass_g = args.density * volume / GRAM
    elif args.mass_g is not None:
        mass_g = args.mass_g
    else:
        raise InvalidInputError("--mass-g or --density: one is needed (the object's mass, or its density [kg/m^3])")
    com = [0.0, 0.0, 0.0] if centroid is None else ((centroid - np.asarray(fit.center_m)) / MM).tolist()
    dims = solid_dims_mm(fit)
    info = fit_info(fit, sf, args.robust_fraction)
    notes = [
        f"# Fitted by vine-plan object fit: a {fit.member}, RMS residual {fit.rms_m / MM:.3f} mm, largest "
        f"{fit.max_residual_m / MM:.3f} mm, pushed out {fit.inflation_m / MM:.3f} mm to enclose "
        f"{fit.enclosed_fraction:.1%} of {fit.points} points.",
        "# Edit the pose (position_mm, axes), mass and friction as needed; the fit table is for the record.",
    ]
    if args.density is not None:
        notes.append(f"# mass_g: --density {args.density:g} kg/m^3 x the volume (com_offset_mm: its centroid)")
    if not args.friction_given:
        notes.append("# friction: assumed (--friction not given)")
    body = {
        "schema": "vine_plan.object/1",
        "name": Path(args.file).stem,
        "source": f"fitted to {sf.path} (SHA-256 {sf.sha256[:16]}...)",
        "shape": "solid",
        "size_mm": list(dims[:3]),
        "section_rounding_mm": dims[3],
        "rounding_mm": dims[4],
        "axes": [[round(v, 9) for v in row] for row in fit.axes],
        "position_mm": [round(v / MM, 6) for v in fit.center_m],
        "mass_g": round(float(mass_g), 6),
        "friction": args.friction,
        "com_offset_mm": [round(float(v), 6) for v in com],
        "fit": info,
    }
    text = "\n".join(notes) + "\n" + tomli_w.dumps(body)
    from vine_plan.schema import parse_toml

    obj = parse_object(parse_toml(text, args.output), args.output)  # what is written reads back
    atomic_write_text(args.output, text)
    return {
        "object_file": str(args.output),
        "source_file": sf.path,
        "sha256": sf.sha256,
        "kind": sf.kind,
        "member": fit.member,
        "dimensions": obj.dimensions_mm(),
        "position_mm": np.round(np.asarray(obj.position_m) / MM, 4).tolist(),
        "mass_g": round(obj.mass_kg / GRAM, 4),
        "fit": info,
    }, 0
