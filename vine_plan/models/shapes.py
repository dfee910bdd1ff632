"""True object geometry for grasping: one signed distance function for every shape.

Every object shape is written as one parametric solid in its own frame (e1, e2, e3): a
cross-section in (e2, e3) that is a rectangle of half extents (a2, a3) rounded by
``rho_cs``, swept along e1 over half length a1, the whole rounded by ``rho``:

- sphere of radius r:            a = (0, 0, 0), rho_cs = 0, rho = r
- cylinder (axis e1, radius r):   a = (L/2, 0, 0), rho_cs = r, rho = 0
- box (edges along e1, e2, e3):   a = (a, b, c)/2, rho_cs = 0, rho = 0
- capsule (axis e1, radius r):    a = (L/2, 0, 0), rho_cs = 0, rho = r (``solid``, as fitted)

:func:`sdf` is the exact signed distance (negative inside) of that solid, for any
orientation, written on components so it runs on floats, NumPy arrays and CasADi
expressions (:mod:`vine_plan.models._ops`). With ``eps > 0`` the absolute values and
maxima are smoothed (sqrt(z² + eps²)) for the NLP; the error is below ``eps`` except
within ``eps`` of an edge, and the numeric checks use ``eps = 0``.

Grasp geometry is written in the finger frame of :mod:`vine_plan.models.torus`, extended
to 3D: x along the finger set's lateral direction u, y along the tip direction n_E, w
along v = u × n_E (out of the finger plane); origin at the distal-plane centre G.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from vine_plan.models._ops import ops


class ShapeParams(NamedTuple):
    """An object's solid in the finger frame, without its centre height (a decision)."""

    axes: tuple[float, ...]
    """Object axes e1, e2, e3 as rows in finger-frame coordinates (x, y, w), 9 numbers."""
    half: tuple[float, float, float]
    """Half extents (a1, a2, a3) [m]."""
    rho_cs: float
    """Rounding of the cross-section [m] (the cylinder radius)."""
    rho: float
    """Rounding of the whole solid [m] (the sphere radius)."""

    def vector(self) -> list[float]:
        """The 14 numbers of the NLP's shape parameters."""
        return [*self.axes, *self.half, self.rho_cs, self.rho]


def _sabs(z, eps, o):
    return o.sqrt(z * z + eps * eps) if eps else o.fabs(z)


def _relu(z, eps, o):
    return 0.5 * (z + o.sqrt(z * z + eps * eps)) if eps else o.fmax(z, 0.0 * z)


def _smax(a, b, eps, o):
    return 0.5 * (a + b + o.sqrt((a - b) * (a - b) + eps * eps)) if eps else o.fmax(a, b)


def _sneg(z, eps, o):
    return 0.5 * (z - o.sqrt(z * z + eps * eps)) if eps else o.fmin(z, 0.0 * z)


def _box2(d1, d2, eps, o):
    """Signed distance of a 2-D rounded-box test from the per-axis excesses."""
    r1, r2 = _relu(d1, eps, o), _relu(d2, eps, o)
    return o.sqrt(r1 * r1 + r2 * r2) + _sneg(_smax(d1, d2, eps, o), eps, o)


def sdf(shape, x, y, w, center_y, eps: float = 0.0):
    """Signed distance [m] from finger-frame point (x, y, w) to the object centred at
    (0, center_y, 0); ``shape`` is a :class:`ShapeParams` or its 14-number vector."""
    s = list(shape.vector()) if isinstance(shape, ShapeParams) else [shape[i] for i in range(14)]
    o = ops(x, y, w, center_y, *s)
    e = s[:9]
    a1, a2, a3, rho_cs, rho = s[9:14]
    qy = y - center_y
    l1 = e[0] * x + e[1] * qy + e[2] * w
    l2 = e[3] * x + e[4] * qy + e[5] * w
    l3 = e[6] * x + e[7] * qy + e[8] * w
    cs = _box2(_sabs(l2, eps, o) - a2, _sabs(l3, eps, o) - a3, eps, o) - rho_cs
    return _box2(_sabs(l1, eps, o) - a1, cs, eps, o) - rho


def support(shape: ShapeParams, direction) -> float:
    """Support distance [m] of the solid from its centre along a unit finger-frame direction:
    the largest d·x over the solid (box ⊕ cross-section disc ⊕ ball, added up)."""
    d = np.asarray(direction, float)
    e = np.asarray(shape.axes, float).reshape(3, 3)
    c = e @ d  # the direction in the object's frame
    a1, a2, a3 = shape.half
    return float(
        a1 * abs(c[0])
        + a2 * abs(c[1])
        + a3 * abs(c[2])
        + shape.rho_cs * math.hypot(c[1], c[2])
        + shape.rho * np.linalg.norm(d)
    )


def sdf_gradient(shape, x, y, w, center_y, h: float = 1e-6) -> np.ndarray:
    """Unit outward normal (the SDF gradient) at numeric points, by central differences,
    shape (..., 3)."""
    g = np.stack(
        [
            sdf(shape, x + h, y, w, center_y) - sdf(shape, x - h, y, w, center_y),
            sdf(shape, x, y + h, w, center_y) - sdf(shape, x, y - h, w, center_y),
            sdf(shape, x, y, w + h, center_y) - sdf(shape, x, y, w - h, center_y),
        ],
        axis=-1,
    ) / (2 * h)
    return g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-12)


def object_shape(obj, u, n) -> ShapeParams:
    """The object's solid in the finger frame (u lateral, n tip direction, v = u × n)."""
    u = np.asarray(u, float)
    n = np.asarray(n, float)
    v = np.cross(u, n)
    frame = np.stack([u, n, v])  # base -> finger frame

    def local(vec):
        return frame @ np.asarray(vec, float)

    if obj.shape == "sphere":
        r = obj.dims_m[0] / 2
        return ShapeParams((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, r)
    e = obj.frame()  # rows e1, e2, e3 in the base frame
    axes = tuple(float(c) for row in e for c in local(row))
    if obj.shape == "cylinder":
        d, length = obj.dims_m
        return ShapeParams(axes, (length / 2, 0.0, 0.0), d / 2, 0.0)
    if obj.shape == "solid":  # the whole family (a fitted object): core box, section and overall rounding
        l1, l2, l3, rho_cs, rho = obj.dims_m
        return ShapeParams(axes, (l1 / 2, l2 / 2, l3 / 2), rho_cs, rho)
    return ShapeParams(axes, tuple(x / 2 for x in obj.dims_m), 0.0, 0.0)


class Widest(NamedTuple):
    """Where the object is widest across the fingers, in the finger plane."""

    half_width_m: float
    """Largest lateral half-width of the object's section in the finger plane [m]."""
    top_m: float
    """Height above the object centre up to which the section keeps that width [m]:
    the fingertips must pass it to enclose (0 for a circle, the half depth for a box)."""
    half_depth_m: float
    """Half the section's extent along the tip direction [m]."""


@lru_cache(maxsize=256)
def widest_section(shape: ShapeParams, n: int = 721) -> Widest:
    """The widest part of the object's central section in the finger plane (w = 0), by
    ray casting the exact SDF (bisection along each of ``n`` directions); cached per shape."""
    ang = np.linspace(0.0, 2 * math.pi, n)
    dx, dy = np.cos(ang), np.sin(ang)
    lo, hi = np.zeros(n), np.full(n, 10.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = sdf(shape, mid * dx, mid * dy, 0.0 * mid, 0.0) <= 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    x, y = lo * dx, lo * dy
    half_w = float(np.max(np.abs(x)))
    wide = np.abs(x) >= half_w - 2e-4  # within 0.2 mm of the widest
    return Widest(half_w, float(np.max(y[wide])), float(np.max(np.abs(y))))
