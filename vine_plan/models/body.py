"""Body mechanics: roller traction, collapse, finger–body coupling, pressures (MODEL.md §6).

- Wall-roller traction (paper S1–S3): F_tail = P_body A_body − 4 F_WR, each roller holds
  at most P_WR A_contact (e^{μ θ_wrap} − 1) before slipping.
- Collapse of the unsupported horizontal body (Comer & Levy; McFarland & Coad 2023):
  wrinkling at M_w = ½ π P r³, collapse at M_c = π P r³, against the base moment
  cos β (w L²/2 + m g L) of a span L at launch angle β. A knock-down factor k on M_w is
  calibrated in the robot file; a support (bracing) shortens the unsupported span.
- Fingertip stiffness and pull-out versus body pressure (paper Fig. 5F–G), from a
  replaceable data file.

Scalar laws accept floats, NumPy arrays and CasADi expressions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.models._ops import ops
from vine_plan.models.fingers import Cubic, check_monotone_table
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import KPA

G = 9.81
"""Gravitational acceleration [m/s^2]."""
COUPLING_SCHEMA = "vine_plan.coupling/1"
ROLLERS = 4
"""Active wall rollers on the prototype (paper S2)."""


# --------------------------------------------------------------------------------------
# Roller traction (S1–S3).


def roller_slip_force(traction_n, friction, wrap_rad):
    """Largest force one roller holds before slip, P_WR A_contact (e^{μθ} − 1) [N] (S2)."""
    o = ops(traction_n, friction, wrap_rad)
    return traction_n * (o.exp(friction * wrap_rad) - 1.0)


def body_area(robot: RobotSpec) -> float:
    """Internal cross-section A_body = π R_body² [m²] (S1)."""
    return math.pi * robot.body_radius_m**2


def traction_margin(robot: RobotSpec, body_pressure_pa, tail_force_n=0.0):
    """Slack in the no-slip condition F_tail + 4 F_max − P A [N]; ≥ 0 when retraction holds (S3)."""
    fmax = roller_slip_force(robot.roller_traction_n, robot.roller_friction, robot.wrap_angle_rad)
    return tail_force_n + ROLLERS * fmax - body_pressure_pa * body_area(robot)


def max_retraction_pressure(robot: RobotSpec, tail_force_n: float = 0.0) -> float:
    """Highest body pressure [Pa] at which wall retraction holds without roller slip (S3)."""
    fmax = roller_slip_force(robot.roller_traction_n, robot.roller_friction, robot.wrap_angle_rad)
    return (tail_force_n + ROLLERS * fmax) / body_area(robot)


# --------------------------------------------------------------------------------------
# Collapse of the unsupported body.


def weight_per_length(robot: RobotSpec) -> float:
    """Body weight per length w [N/m]: outer wall plus inner tail, 2 · 2πR · ρ_A · g."""
    return 2.0 * 2.0 * math.pi * robot.body_radius_m * robot.areal_density_kg_m2 * G


def wrinkle_moment(body_pressure_pa, radius_m):
    """Moment at which wrinkling starts, ½ π P r³ [N m]."""
    return 0.5 * math.pi * body_pressure_pa * radius_m**3


def collapse_moment(body_pressure_pa, radius_m):
    """Moment of full collapse, π P r³ [N m]."""
    return math.pi * body_pressure_pa * radius_m**3


def base_moment(weight_n_m, span_m, tip_mass_kg, launch_rad):
    """Gravity moment at the root of a span, cos β (w L²/2 + m g L) [N m]."""
    o = ops(span_m, tip_mass_kg, launch_rad)
    return o.cos(launch_rad) * (0.5 * weight_n_m * span_m * span_m + tip_mass_kg * G * span_m)


def collapse_margin(robot: RobotSpec, body_pressure_pa, span_m, tip_mass_kg=0.0, launch_rad=0.0):
    """K · M_w − M_base [N m]; ≥ 0 while the unsupported span holds without wrinkling."""
    mw = robot.collapse_knockdown * wrinkle_moment(body_pressure_pa, robot.body_radius_m)
    return mw - base_moment(weight_per_length(robot), span_m, tip_mass_kg, launch_rad)


def max_unsupported_span(
    robot: RobotSpec, body_pressure_pa: float, tip_mass_kg: float = 0.0, launch_rad: float = 0.0
) -> float:
    """Longest unsupported span [m] before wrinkling (positive root of the moment balance);
    infinite when the body points straight up."""
    c = math.cos(launch_rad)
    if c <= 1e-12:
        return math.inf
    w = weight_per_length(robot)
    mw = robot.collapse_knockdown * wrinkle_moment(body_pressure_pa, robot.body_radius_m) / c
    mg = tip_mass_kg * G
    return (-mg + math.sqrt(mg * mg + 2.0 * w * mw)) / w


def unsupported_span(body_length_m: float, support_at_m: float | None = None) -> float:
    """The span a collapse check sees: from the base, or from a support (brace) at a
    distance along the body [m]."""
    if support_at_m is None:
        return body_length_m
    if not 0.0 <= support_at_m <= body_length_m:
        raise InvalidInputError(f"support_at = {support_at_m!r} m: must lie on the body, 0-{body_length_m:g} m")
    return body_length_m - support_at_m


# --------------------------------------------------------------------------------------
# Pressures.


BODY_DEFAULT_PA = 4e3
"""Body pressure when a plan does not set one [Pa]: the paper's S6 inflation pressure (an
assumption for the manipulation demos, whose pressure the paper does not give)."""


def pressure_range(robot: RobotSpec, channel: str) -> tuple[float, float]:
    """Lowest and highest commandable pressure of a channel [Pa]; the body's lowest is at least
    the eversion threshold (below it the membrane goes slack, paper S1)."""
    if channel not in robot.pressure:
        raise InvalidInputError(
            f"pressure channel {channel!r} is not on robot {robot.name!r}: "
            f"known channels are {', '.join(robot.pressure)}"
        )
    c = robot.pressure[channel]
    return (max(c.min_pa, robot.eversion_threshold_pa) if channel == "body" else c.min_pa), c.max_pa


def default_body_pressure(robot: RobotSpec) -> float:
    """The body pressure a plan starts at [Pa]: BODY_DEFAULT_PA inside the body channel's range."""
    lo, hi = pressure_range(robot, "body")
    return max(lo, min(BODY_DEFAULT_PA, hi))


def check_pressure(robot: RobotSpec, channel: str, pressure_pa: float, field: str = "") -> float:
    """A pressure within the channel's range (and above the eversion threshold for the body)."""
    lo, _ = pressure_range(robot, channel)
    c = robot.pressure[channel]
    name = field or f"{channel} pressure"
    if not math.isfinite(pressure_pa) or not lo - 1e-9 <= pressure_pa <= c.max_pa + 1e-9:
        shown = pressure_pa / KPA if math.isfinite(pressure_pa) else pressure_pa
        extra = " (the body stays above the eversion threshold)" if channel == "body" else ""
        raise field_error("", f"{name}_kpa", shown, f"must be within {lo / KPA:g}-{c.max_pa / KPA:g} kPa{extra}")
    return pressure_pa


# --------------------------------------------------------------------------------------
# Finger–body coupling (Fig. 5F–G).


@dataclass(frozen=True)
class Coupling:
    """Fingertip stiffness and pull-out force against body pressure."""

    stiffness: Cubic
    """Stiffness [N/m] of body pressure [Pa]."""
    pullout_enclosure: Cubic
    """Enclosure-grasp pull-out [N] of body pressure [Pa]."""
    pullout_fingertip: Cubic
    """Fingertip-grasp pull-out [N] of body pressure [Pa] (reference data, Fig. 5G; the
    planner's forces come from :mod:`vine_plan.models.contact`, which reproduces its trend)."""
    anchor_limit_rad: float
    """Largest outward pivot of a finger base the anchor strings allow [rad] (an estimate
    unless measured)."""
    measured_travel_m: float
    """Fingertip travel over which the stiffness was measured [m] (paper S12: 20 mm); a pivot
    whose tip travel exceeds it is not credited."""
    finger_rigidity_ratio: float
    """Finger bending stiffness over the interface's at the measuring pressure [-]."""
    torus_contact_area_m2: float
    """Contact patch area of an object pressed on the torus [m²] (force ≤ P_body · A)."""
    estimate: bool
    """True when (part of) the data are estimates."""
    source: str
    """The file the data came from."""


PAPER_TRAVEL_MM = 20.0
"""Stage displacement over which the paper fitted the fingertip stiffness [mm] (S12, Methods:
"a linear fit to the force-displacement response over this 20 mm displacement window")."""


def parse_coupling(data: dict, where: str) -> Coupling:
    """Validate a parsed coupling file (``data/body_coupling.toml`` is the template)."""
    from vine_plan.models.fingers import read_curve
    from vine_plan.schema import Table

    r = Table(data, where)
    r.string("schema", default=COUPLING_SCHEMA, choices=(COUPLING_SCHEMA,))
    ps, k = read_curve(r, "stiffness", "body_pressure_kpa", "stiffness_n_mm", "N/mm", 1e4)
    pt = r.sub("pullout")
    pp = pt.numbers("body_pressure_kpa", "kPa", min_len=2, max_len=1000, lo=0, hi=1e3)
    enc = pt.numbers("enclosure_n", "N", min_len=2, max_len=1000, lo=0, hi=1e5)
    tip = pt.numbers("fingertip_n", "N", min_len=2, max_len=1000, lo=0, hi=1e5)
    pt.string("source", default="", empty=True)
    pt.finish()
    check_monotone_table(where, "pullout.body_pressure_kpa", pp, "pullout.enclosure_n", enc, "N")
    check_monotone_table(where, "pullout.body_pressure_kpa", pp, "pullout.fingertip_n", tip, "N")
    pv = r.sub("pivot", required=True)
    anchor = pv.number("anchor_limit_deg", "deg", lo=0, lo_open=True, hi=90)
    travel = pv.number("measured_travel_mm", "mm", lo=0, lo_open=True, hi=1000, default=PAPER_TRAVEL_MM)
    travel_source = pv.string("measured_travel_source", default="", empty=True)
    if travel > PAPER_TRAVEL_MM and not travel_source.strip():
        raise field_error(
            where,
            "pivot.measured_travel_mm",
            travel,
            f"a travel beyond the paper's measured {PAPER_TRAVEL_MM:g} mm (S12) needs pivot.measured_travel_source "
            "naming the measurement",
        )
    rigidity = pv.number("finger_rigidity_ratio", "-", lo=0, lo_open=True, hi=1e6)
    pv.string("source", default="", empty=True)
    pv.finish()
    to = r.sub("torus")
    area = to.number("contact_area_mm2", "mm^2", lo=0, lo_open=True, hi=1e5)
    to.string("source", default="", empty=True)
    to.finish()
    estimate = r.boolean("estimate", default=False)
    r.string("source", default="", empty=True)
    r.finish()
    return Coupling(
        stiffness=Cubic.pchip([x * KPA for x in ps], [v * 1e3 for v in k]),
        pullout_enclosure=Cubic.pchip([x * KPA for x in pp], enc),
        pullout_fingertip=Cubic.pchip([x * KPA for x in pp], tip),
        anchor_limit_rad=math.radians(anchor),
        measured_travel_m=travel * 1e-3,
        finger_rigidity_ratio=rigidity,
        torus_contact_area_m2=area * 1e-6,
        estimate=estimate,
        source=where,
    )


@lru_cache(maxsize=8)
def parse_coupling_text(text: str, where: str) -> Coupling:
    """Coupling data from a coupling file's text (cached per text)."""
    from vine_plan.schema import parse_toml

    return parse_coupling(parse_toml(text, where), where)


def load_coupling(path: str = "builtin") -> Coupling:
    """Load coupling data: ``builtin`` (estimates shipped with the package) or a file path
    (cached per file contents)."""
    from vine_plan.robot.resources import resolve_coupling
    from vine_plan.schema import read_text

    p = resolve_coupling(path)
    if p is None:
        raise InvalidInputError(f'coupling file {path!r} not found: use "builtin" or a path to a coupling file')
    return parse_coupling_text(read_text(p, "coupling file"), str(p))


def coupling_of(robot: RobotSpec) -> Coupling:
    """The robot's coupling data: the one read with the robot (the contents its hash covers)."""
    return robot.coupling if robot.coupling is not None else load_coupling(robot.coupling_file)


def fingertip_stiffness(robot: RobotSpec, body_pressure_pa):
    """Fingertip stiffness normal to the contact [N/m] at a body pressure (Fig. 5F)."""
    return coupling_of(robot).stiffness(body_pressure_pa)


def pullout_force(robot: RobotSpec, body_pressure_pa, mode: str):
    """Peak pull-out force [N] of a grasp mode (``enclosure``/``fingertip``) at a body pressure (Fig. 5G)."""
    c = coupling_of(robot)
    if mode == "enclosure":
        return c.pullout_enclosure(body_pressure_pa)
    if mode == "fingertip":
        return c.pullout_fingertip(body_pressure_pa)
    raise InvalidInputError(f"grasp mode {mode!r}: must be enclosure or fingertip")
