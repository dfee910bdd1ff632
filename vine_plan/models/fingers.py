"""Pleated inflatable fingers (paper: Stowable pleated fingers, S7–S10; MODEL.md §4).

A finger design is a length, a pleat count and two monotone tables against pressure:
bending angle (S9, θ = κL) and blocking force (S10). Between table points both are
monotone cubic Hermite (PCHIP) curves, smooth and monotone, evaluated by one generic
piecewise-cubic evaluator that runs on floats, NumPy arrays and CasADi expressions.

The shape is constant curvature: from a base point with heading γ0 the centerline is
γ(s) = γ0 + κs, written with sinc so the straight limit κ → 0 has no singularity.

Shipped designs are estimates read from the paper's curves; ``calibrate_finger`` fits a
monotone model to measured samples (cvxpy + Clarabel) and writes a design file.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.models._ops import ops
from vine_plan.robot.resources import resolve_finger_design
from vine_plan.schema import Table, check_number, parse_toml, read_text
from vine_plan.units import DEG, KPA, MM

FINGER_SCHEMA = "vine_plan.finger/1"


class Cubic(NamedTuple):
    """A piecewise cubic in Hermite-free power form: on [x_k, x_{k+1}] the value is
    c0 + c1 t + c2 t² + c3 t³ with t = x − x_k; constant beyond the ends."""

    breaks: tuple[float, ...]
    """Break points x_k, increasing, shape (n,)."""
    coeffs: tuple[tuple[float, float, float, float], ...]
    """Per interval (c0, c1, c2, c3), shape (n-1, 4)."""

    @classmethod
    def pchip(cls, x, y) -> Cubic:
        """The monotone PCHIP interpolant of samples (scipy's slopes; kept in the disk cache, so
        that loading a robot does not import scipy.interpolate)."""
        from vine_plan import cache

        xs, ys = tuple(float(v) for v in x), tuple(float(v) for v in y)
        return cache.cached("curve", cache.digest("pchip", xs, ys), lambda: cls._pchip(xs, ys))

    @classmethod
    def _pchip(cls, x, y) -> Cubic:
        from scipy.interpolate import PchipInterpolator

        pp = PchipInterpolator(np.asarray(x, float), np.asarray(y, float))
        c = pp.c  # shape (4, n-1), highest power first
        coeffs = tuple((float(c[3, k]), float(c[2, k]), float(c[1, k]), float(c[0, k])) for k in range(c.shape[1]))
        return cls(tuple(float(v) for v in x), coeffs)

    def _eval(self, x, derivative: bool):
        o = ops(x)
        b = self.breaks
        xc = o.fmin(o.fmax(x, b[0]), b[-1])
        out = 0.0 * xc
        last = len(self.coeffs) - 1
        for k, (c0, c1, c2, c3) in enumerate(self.coeffs):
            t = xc - b[k]
            val = c1 + t * (2 * c2 + 3 * c3 * t) if derivative else c0 + t * (c1 + t * (c2 + t * c3))
            inside = (xc >= b[k]) * ((xc <= b[k + 1]) if k == last else (xc < b[k + 1]))
            if o.name == "math":
                if inside:
                    return val
            else:
                out = out + o.where(inside, val, 0.0 * xc)
        return out

    def __call__(self, x):
        """Evaluate on a float, an array or a CasADi expression; constant outside the breaks."""
        return self._eval(x, derivative=False)

    def derivative(self, x):
        """First derivative, on the clamped argument (the end slopes hold outside the breaks)."""
        return self._eval(x, derivative=True)


@dataclass(frozen=True)
class FingerDesign:
    """A pleated finger design with its bending and blocking-force tables."""

    name: str
    """Design name."""
    length_m: float
    """Undeformed finger length L [m]."""
    pleats: int
    """Pleat count N_p."""
    pressure_pa: tuple[float, ...]
    """Table pressures [Pa], increasing, shape (n,)."""
    bending_rad: tuple[float, ...]
    """Bending angle θ = κL at each table pressure [rad], non-decreasing, shape (n,)."""
    force_pressure_pa: tuple[float, ...]
    """Blocking-force table pressures [Pa], increasing, shape (m,)."""
    force_n: tuple[float, ...]
    """Blocking force at each pressure [N], non-decreasing, shape (m,)."""
    thickness_m: float = 0.012
    """Diameter of the inflated finger [m] (fingers are tubes of this diameter)."""
    standoff_m: float = 0.0
    """Straight base standoff between the membrane and the pleats [m]."""
    estimate: bool = True
    """True when the tables are estimates rather than measurements."""
    source: str = ""
    """Where the tables come from."""
    fit_residual: dict = field(default_factory=dict, compare=False)
    """RMS residuals of a calibration fit, if this design came from one."""

    @cached_property
    def bending_curve(self) -> Cubic:
        """θ(p) as a monotone cubic [rad] of pressure [Pa]."""
        return Cubic.pchip(self.pressure_pa, self.bending_rad)

    @cached_property
    def force_curve(self) -> Cubic:
        """Blocking force F(p) as a monotone cubic [N] of pressure [Pa]."""
        return Cubic.pchip(self.force_pressure_pa, self.force_n)

    @property
    def max_pressure_pa(self) -> float:
        """Highest tabulated pressure [Pa]."""
        return self.pressure_pa[-1]

    def bending(self, pressure_pa):
        """Bending angle [rad] at pressure [Pa] (float, array or CasADi)."""
        return self.bending_curve(pressure_pa)

    def curvature(self, pressure_pa):
        """Curvature κ = θ/L [1/m]."""
        return self.bending_curve(pressure_pa) / self.length_m

    def blocking_force(self, pressure_pa):
        """Blocking force [N] at pressure [Pa]."""
        return self.force_curve(pressure_pa)

    def pressure_for_bending(self, bending_rad: float) -> float:
        """Lowest pressure [Pa] reaching ``bending_rad`` (monotone inverse); raises when unreachable."""
        from scipy.optimize import brentq

        lo, hi = self.pressure_pa[0], self.pressure_pa[-1]
        if bending_rad <= self.bending(lo):
            return lo
        if bending_rad > self.bending(hi) + 1e-12:
            raise InvalidInputError(
                f"bending {bending_rad / DEG:.1f} deg is beyond finger {self.name} "
                f"(at most {self.bending(hi) / DEG:.1f} deg at {hi / KPA:g} kPa)"
            )
        return float(brentq(lambda p: self.bending(p) - bending_rad, lo, hi, xtol=1e-9))

    def to_toml(self) -> str:
        """The design as a finger file (``vine_plan.finger/1``)."""
        import tomli_w

        d = {
            "schema": FINGER_SCHEMA,
            "name": self.name,
            "length_mm": round(self.length_m / MM, 9),
            "pleats": self.pleats,
            "thickness_mm": round(self.thickness_m / MM, 9),
            "base_standoff_mm": round(self.standoff_m / MM, 9),
            "estimate": self.estimate,
            "source": self.source,
            "bending": {
                "pressure_kpa": [round(p / KPA, 9) for p in self.pressure_pa],
                "angle_deg": [round(a / DEG, 9) for a in self.bending_rad],
            },
            "blocking_force": {
                "pressure_kpa": [round(p / KPA, 9) for p in self.force_pressure_pa],
                "force_n": [round(f, 9) for f in self.force_n],
            },
        }
        if self.fit_residual:
            d["fit_residual"] = dict(self.fit_residual)
        return tomli_w.dumps(d)


def check_monotone_table(where: str, xname: str, xs, yname: str, ys, yunit: str) -> None:
    """Pressures >= 0 and strictly increasing, values >= 0 and non-decreasing, equal lengths;
    else a one-line error naming the field."""
    if len(xs) != len(ys):
        raise field_error(where, yname, ys, f"must have as many entries as {xname} ({len(xs)})")
    if any(b <= a for a, b in itertools.pairwise(xs)) or xs[0] < 0:
        raise field_error(where, xname, xs, "must be >= 0 and strictly increasing [kPa]")
    if any(b < a for a, b in itertools.pairwise(ys)):
        raise field_error(
            where,
            yname,
            ys,
            f"must be non-decreasing with pressure [{yunit}] "
            "(a monotone curve; fit noisy data with `vine-plan calibrate finger`)",
        )
    if ys[0] < 0:
        raise field_error(where, yname, ys, f"must be >= 0 [{yunit}]")


MAX_TABLE = 1000
"""Most points in a finger or coupling table."""


def read_curve(r: Table, key: str, xkey: str, ykey: str, yunit: str, yhi: float) -> tuple[tuple, tuple]:
    """A monotone table ``[key]`` with columns ``xkey`` (pressure [kPa]) and ``ykey``."""
    t = r.sub(key)
    xs = t.numbers(xkey, "kPa", min_len=2, max_len=MAX_TABLE, lo=0, hi=1e3)
    ys = t.numbers(ykey, yunit, min_len=2, max_len=MAX_TABLE, lo=0, hi=yhi)
    t.string("source", default="", empty=True)
    t.finish()
    check_monotone_table(r.where, f"{key}.{xkey}", xs, f"{key}.{ykey}", ys, yunit)
    return xs, ys


def parse_finger(data: dict, where: str = "<finger>") -> FingerDesign:
    """Validate a parsed finger table and build the design."""
    r = Table(data, where)
    r.string("schema", default=FINGER_SCHEMA, choices=(FINGER_SCHEMA,))
    name = r.string("name", max_len=200)
    length = r.number("length_mm", "mm", lo=0, lo_open=True, hi=1e3)
    pleats = r.integer("pleats", lo=1, hi=1000)
    thickness = r.number("thickness_mm", "mm", lo=0, lo_open=True, hi=length)
    standoff = r.number("base_standoff_mm", "mm", lo=0, hi=length)
    bp, ba = read_curve(r, "bending", "pressure_kpa", "angle_deg", "deg", 360.0)
    fp, ff = read_curve(r, "blocking_force", "pressure_kpa", "force_n", "N", 1e4)
    estimate = r.boolean("estimate", default=False)
    source = r.string("source", default="", empty=True)
    fit = {}
    if r.has("fit_residual"):
        ft = r.sub("fit_residual")
        for k, v in ft.items():
            check_number(where, f"fit_residual.{k}", v, "-", 0, 1e9)
            fit[k] = v
    r.finish()
    return FingerDesign(
        name=name,
        length_m=length * MM,
        pleats=pleats,
        pressure_pa=tuple(p * KPA for p in bp),
        bending_rad=tuple(a * DEG for a in ba),
        force_pressure_pa=tuple(p * KPA for p in fp),
        force_n=tuple(ff),
        thickness_m=thickness * MM,
        standoff_m=standoff * MM,
        estimate=estimate,
        source=source,
        fit_residual=fit,
    )


def load_finger(design: str | Path, relative_to: Path | None = None) -> FingerDesign:
    """Load a finger design by built-in name or file path (cached per file contents)."""
    path = resolve_finger_design(str(design), relative_to).resolve()
    return parse_finger_text(read_text(path, "finger file"), str(path))


@lru_cache(maxsize=64)
def parse_finger_text(text: str, where: str) -> FingerDesign:
    """A finger design from a finger file's text (cached per text: the same contents parse once)."""
    return parse_finger(parse_toml(text, where), where)


def finger_of(robot, finger_set: str) -> FingerDesign:
    """The finger design of a robot's finger set: the one read with the robot (the contents its
    hash covers)."""
    tool = robot.tool(finger_set)
    if tool.kind != "finger_set":
        raise InvalidInputError(f"tool {finger_set!r} is a {tool.kind}, not a finger set")
    if finger_set in robot.finger_designs:
        return robot.finger_designs[finger_set]
    return load_finger(tool.design, Path(robot.source_file).parent if robot.source_file else None)


# --------------------------------------------------------------------------------------
# Constant-curvature shape.


def _sinc(u):
    o = ops(u)
    small = o.fabs(u) < 1e-4
    us = o.where(small, 1.0, u) if o.name != "math" else (1.0 if small else u)
    return (
        o.where(small, 1.0 - u * u / 6.0, o.sin(us) / us)
        if o.name != "math"
        else (1.0 - u * u / 6.0 if small else math.sin(u) / u)
    )


def arc_point(x0, y0, heading0, curvature, s):
    """Point and heading at arc length ``s`` on a constant-curvature curve from (x0, y0)
    with initial heading ``heading0`` [rad]: ``(x, y, heading)``. Smooth through κ = 0."""
    o = ops(x0, y0, heading0, curvature, s)
    half = 0.5 * curvature * s
    mid = heading0 + half
    k = s * _sinc(half)
    return x0 + k * o.cos(mid), y0 + k * o.sin(mid), heading0 + curvature * s


def centerline(design: FingerDesign, pressure_pa, x0=0.0, y0=0.0, heading0=math.pi / 2, n: int = 32):
    """Centerline points of a finger at a pressure, shape (..., n, 2) [m] (numeric).

    ``pressure_pa``, ``x0``, ``y0``, ``heading0`` broadcast together.
    """
    p = np.asarray(pressure_pa, dtype=float)[..., None]
    s = np.linspace(0.0, design.length_m, n)
    kappa = design.curvature(p)
    x, y, _ = arc_point(
        np.asarray(x0, float)[..., None],
        np.asarray(y0, float)[..., None],
        np.asarray(heading0, float)[..., None],
        kappa,
        s,
    )
    x, y = np.broadcast_arrays(x, y)
    return np.stack([x, y], axis=-1)
