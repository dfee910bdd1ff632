"""A seeded random family of objects to grasp: the class of inputs the planner's verdicts are
checked on (issue 23), beyond the paper's own objects.

Spheres, cylinders and boxes in turn, 5–300 mm, 5–1000 g, friction 0.1–1.0, every fourth one
on the robot's axis and the others up to 80 mm off it, 450–750 mm in front of the base (within
the deployable length). The same seed gives the same objects on every machine.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vine_plan.errors import VinePlanError
from vine_plan.models.objects import ObjectSpec, parse_object

SHAPES = ("sphere", "cylinder", "box")
SIZE_MM = (5.0, 300.0)
MASS_G = (5.0, 1000.0)
FRICTION = (0.1, 1.0)
OFF_AXIS_MM = 80.0
DEPTH_MM = (450.0, 750.0)


def random_object_data(rng: np.random.Generator, i: int) -> dict:
    """The object file's table of member ``i`` (mm, g at the edge), drawn from ``rng``."""
    shape = SHAPES[i % len(SHAPES)]
    off = 0.0 if i % 4 == 0 else OFF_AXIS_MM
    d = {
        "shape": shape,
        "mass_g": float(rng.uniform(*MASS_G)),
        "friction": float(rng.uniform(*FRICTION)),
        "position_mm": [float(rng.uniform(-off, off)), float(rng.uniform(-off, off)), float(rng.uniform(*DEPTH_MM))],
    }
    size = float(rng.uniform(*SIZE_MM))
    if shape == "sphere":
        d["diameter_mm"] = size
    elif shape == "cylinder":
        d.update(diameter_mm=size, length_mm=float(rng.uniform(20.0, SIZE_MM[1])), axis=[1, 0, 0])
    else:
        d.update(size_mm=[size, float(rng.uniform(*SIZE_MM)), float(rng.uniform(*SIZE_MM))], axis=[0, 0, 1])
    return d


def random_objects(seed: int, n: int) -> Iterator[ObjectSpec]:
    """``n`` members of the family of ``seed``, named ``random <seed>-<i>``; a draw the object
    parser refuses (none in the ranges above) is skipped."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        data = random_object_data(rng, i)
        try:
            yield parse_object(data, f"random {seed}-{i}")
        except VinePlanError:
            continue
