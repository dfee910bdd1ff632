"""Reading a robot file (``vine_plan.robot/1``, ``docs/robot_format.md``) into a RobotSpec.

Every number may be written plain or as ``{ value = …, source = "…" }``; sources are kept
and shown by ``robot show``. The finger designs and coupling data the robot refers to are
read here too, so the spec holds exactly the contents its hash covers.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.robot.resources import package_file, resolve_coupling, resolve_finger_design, text_digest
from vine_plan.robot.spec import (
    DEFAULT_ANCHOR_OFFSET_DEG,
    ROBOT_SCHEMA,
    TOOL_KINDS,
    CanopenSpec,
    PressureChannel,
    RobotSpec,
    Tool,
)
from vine_plan.schema import Table, load_toml, parse_toml, read_text
from vine_plan.units import DEG, GRAM, KPA, MM

BIG_MM = 1e5
"""Bound on positions and lengths in a robot file [mm] (100 m)."""
MAX_TOOLS = 64
MAX_CHANNELS = 16


def _read_tool(r: Table, channels: dict) -> Tool:
    kind = r.string("kind", choices=TOOL_KINDS)
    name = r.string("name", max_len=100)
    az = r.number("azimuth_deg", "deg", lo=-360, hi=360, default=0.0) * DEG
    mat = r.number("material_mm", "mm", lo=-BIG_MM, hi=BIG_MM) * MM
    if kind == "finger_set":
        design = r.string("design")
        ch = r.string("pressure_channel")
        if ch not in channels or ch == "body":
            allowed = ", ".join(c for c in channels if c != "body") or "none (add a [pressure.<name>] channel)"
            raise r.error("pressure_channel", ch, f"must name a finger channel: {allowed}")
        offset = r.number("anchor_offset_deg", "deg", lo=0, hi=90, default=DEFAULT_ANCHOR_OFFSET_DEG) * DEG
        t = Tool(kind, name, az, mat, design=design, pressure_channel=ch, anchor_offset_rad=offset)
    elif kind == "camera":
        fov = r.number("fov_deg", "deg", lo=0, lo_open=True, hi=180, default=70.0)
        t = Tool(kind, name, az, mat, fov_rad=fov * DEG)
    else:
        mass = r.number("mass_g", "g", lo=0, hi=1e5)
        size = r.number("size_mm", "mm", lo=0, lo_open=True, hi=1e3)
        t = Tool(kind, name, az, mat, mass_kg=mass * GRAM, size_m=size * MM)
    r.finish()
    return t


def _read_canopen(cr: Table, channels: dict) -> CanopenSpec:
    d = CanopenSpec()
    ids = cr.integers("axis_node_ids", min_len=5, max_len=5, lo=1, hi=127, default=d.axis_node_ids)
    io_id = cr.integer("io_node_id", lo=1, hi=127, default=d.io_node_id)
    if len(set(ids) | {io_id}) != 6:
        raise cr.error(
            "axis_node_ids", list(ids), "must be five distinct node IDs 1-127, all different from canopen.io_node_id"
        )
    sub = dict(d.pressure_subindex)
    if cr.has("pressure_subindex"):
        sr = cr.sub("pressure_subindex")
        sub = {ch: sr.integer(ch, lo=1, hi=254) for ch in channels}
        sr.finish()
    out = CanopenSpec(
        drive=cr.string("drive", default=d.drive, max_len=100),
        axis_node_ids=ids,
        io_node_id=io_id,
        heartbeat_ms=cr.integer("heartbeat_ms", lo=1, hi=65535, default=d.heartbeat_ms),
        analog_output_index=cr.integer("analog_output_index", lo=0x1000, hi=0xFFFF, default=d.analog_output_index),
        analog_input_index=cr.integer("analog_input_index", lo=0x1000, hi=0xFFFF, default=d.analog_input_index),
        pressure_subindex=tuple((k, int(v)) for k, v in sub.items()),
        analog_counts_per_kpa=cr.number(
            "analog_counts_per_kpa", "counts/kPa", lo=0, lo_open=True, hi=1e6, default=d.analog_counts_per_kpa
        ),
    )
    cr.finish()
    return out


def parse_robot(data: dict, where: str = "<robot>", base_dir: Path | None = None) -> RobotSpec:
    """Validate a parsed robot table and build the RobotSpec; ``where`` names it in errors,
    ``base_dir`` is where relative finger and coupling paths are found."""
    sources: dict[str, str] = {}
    top = Table(data, where, sources=sources)
    top.string("schema", default=ROBOT_SCHEMA, choices=(ROBOT_SCHEMA,))
    name = top.string("name", max_len=200)

    b = top.sub("body")
    radius = b.number("radius_mm", "mm", lo=0, lo_open=True, hi=1e3) * MM
    deploy = b.number("deployable_length_mm", "mm", lo=0, lo_open=True, hi=BIG_MM) * MM
    minlen = b.number("min_length_mm", "mm", lo=0, lo_open=True, hi=BIG_MM) * MM
    if minlen >= deploy:
        raise b.error("min_length_mm", minlen / MM, f"must be below body.deployable_length_mm ({deploy / MM:g} mm)")
    bend = b.number("max_bend_deg", "deg", lo=0, lo_open=True, hi=89) * DEG
    density = b.number("areal_density_g_m2", "g/m^2", lo=0, lo_open=True, hi=1e4) * GRAM
    threshold = b.number("eversion_threshold_kpa", "kPa", lo=0, hi=1e3) * KPA
    b.finish()

    mech = top.sub("mechanics", required=False)
    knockdown = mech.number("collapse_knockdown", "-", lo=0, lo_open=True, hi=1, default=1.0)
    patch = mech.number("contact_patch_mm", "mm", lo=0, lo_open=True, hi=100, default=5.0) * MM
    coupling_ref = mech.string("coupling_file", default="builtin")
    coupling_path = resolve_coupling(coupling_ref, base_dir)
    if coupling_path is None:
        raise mech.error("coupling_file", coupling_ref, 'must be "builtin" or an existing file')
    mech.finish()

    mount = top.sub("mounting", required=False)
    gdir = mount.vector("gravity", 3, "-", lo=-1e3, hi=1e3, default=(0.0, -1.0, 0.0))
    gn = math.sqrt(sum(v * v for v in gdir))
    if gn < 1e-9:
        raise mount.error("gravity", list(gdir), "must be a non-zero direction")
    gdir = tuple(v / gn for v in gdir)
    rolls = tuple(
        r * DEG for r in mount.numbers("roll_deg", "deg", min_len=1, max_len=8, lo=-180, hi=180, default=(0.0,))
    )
    if len(set(rolls)) < len(rolls):
        raise mount.error("roll_deg", [r / DEG for r in rolls], "must list distinct rolls")
    mount.finish()

    m = top.sub("membrane")
    stock = m.number("spool_stock_mm", "mm", lo=0, hi=BIG_MM) * MM
    cap = m.number("reservoir_capacity_mm", "mm", lo=0, lo_open=True, hi=BIG_MM) * MM
    res_home = m.number("reservoir_home_mm", "mm", lo=0, hi=cap / MM) * MM
    m.finish()

    t = top.sub("tail")
    anchor = tuple(v * MM for v in t.vector("anchor_mm", 3, "mm", lo=-BIG_MM, hi=BIG_MM))
    if anchor[2] >= 0:
        raise t.error(
            "anchor_mm",
            [v / MM for v in anchor],
            "anchor_mm[2] must be < 0: the tail anchor lies behind the base plane",
        )
    spool_d = t.number("spool_diameter_mm", "mm", lo=0, lo_open=True, hi=1e3) * MM
    t.finish()

    w = top.sub("walls")
    roller_d = w.number("roller_diameter_mm", "mm", lo=0, lo_open=True, hi=1e3) * MM
    wrap = w.number("wrap_angle_deg", "deg", lo=0, hi=360) * DEG
    traction = w.number("traction_n", "N", lo=0, lo_open=True, hi=1e5)
    friction = w.number("friction", "-", lo=0, lo_open=True, hi=10)
    w.finish()

    e = top.sub("encoders")
    cpr = e.integer("counts_per_rev", lo=1, hi=2**24) * e.integer("quadrature", lo=1, hi=4)
    gear = e.number("gear_ratio", "-", lo=0, lo_open=True, hi=1e4)
    e.finish()

    lim = top.sub("limits")
    vel = tuple(v * MM for v in lim.vector("velocity_mm_s", 5, "mm/s", lo=0, lo_open=True, hi=1e4))
    acc = tuple(v * MM for v in lim.vector("acceleration_mm_s2", 5, "mm/s^2", lo=0, lo_open=True, hi=1e6))
    jerk = tuple(v * MM for v in lim.vector("jerk_mm_s3", 5, "mm/s^3", lo=0, lo_open=True, hi=1e8))
    lim.finish()

    pr = top.sub("pressure")
    if len(pr.keys()) > MAX_CHANNELS:
        raise field_error(where, "pressure", len(pr.keys()), f"at most {MAX_CHANNELS} channels")
    channels: dict[str, PressureChannel] = {}
    for cname in pr.keys():
        c = pr.sub(cname)
        lo = c.number("min_kpa", "kPa", lo=0, hi=1e3)
        hi = c.number("max_kpa", "kPa", lo=lo, lo_open=True, hi=1e3)
        rate = c.number("rate_kpa_s", "kPa/s", lo=0, lo_open=True, hi=1e5)
        c.finish()
        channels[cname] = PressureChannel(cname, lo * KPA, hi * KPA, rate * KPA)
    if "body" not in channels:
        raise field_error(where, "pressure.body", None, "missing: the body pressure channel is required")

    cspec = _read_canopen(top.sub("canopen", required=False), channels)

    h = top.sub("home")
    home_tip = tuple(v * MM for v in h.vector("tip_mm", 3, "mm", lo=-BIG_MM, hi=BIG_MM))
    home_zeta = h.number("zeta_mm", "mm", lo=-BIG_MM, hi=BIG_MM) * MM
    h.finish()

    tools = [_read_tool(r, channels) for r in top.tables("tools", min_len=0, max_len=MAX_TOOLS, required=False)]
    names = [tl.name for tl in tools]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise field_error(where, f"tools[{i}].name", n, "must be unique among the robot's tools")
    used: dict[str, str] = {}
    for i, tl in enumerate(tools):
        if tl.kind == "finger_set":
            if tl.pressure_channel in used:
                raise field_error(
                    where,
                    f"tools[{i}].pressure_channel",
                    tl.pressure_channel,
                    f"already drives finger set {used[tl.pressure_channel]!r}: each finger set needs its own channel",
                )
            used[tl.pressure_channel] = tl.name
    top.finish()

    from vine_plan.models.body import parse_coupling_text

    designs, digests = _read_finger_designs(where, tools, base_dir)
    ctext = read_text(coupling_path, "coupling file")  # read once: what is parsed is what is hashed
    coupling = parse_coupling_text(ctext, str(coupling_path))
    digests[f"coupling:{coupling_ref if coupling_ref == 'builtin' else coupling_path.name}"] = text_digest(ctext)
    resources = tuple(sorted(digests.items()))
    spec = RobotSpec(
        name=name,
        body_radius_m=radius,
        deployable_length_m=deploy,
        min_length_m=minlen,
        max_bend_rad=bend,
        areal_density_kg_m2=density,
        eversion_threshold_pa=threshold,
        spool_stock_m=stock,
        reservoir_capacity_m=cap,
        reservoir_home_m=res_home,
        tail_anchor_m=anchor,
        spool_diameter_m=spool_d,
        roller_diameter_m=roller_d,
        counts_per_rev=cpr,
        gear_ratio=gear,
        velocity_m_s=vel,
        acceleration_m_s2=acc,
        jerk_m_s3=jerk,
        wrap_angle_rad=wrap,
        roller_traction_n=traction,
        roller_friction=friction,
        pressure=channels,
        home_tip_m=home_tip,
        home_zeta_m=home_zeta,
        tools=tuple(tools),
        collapse_knockdown=knockdown,
        contact_patch_m=patch,
        coupling_file=coupling_ref if coupling_ref == "builtin" else str(coupling_path),
        gravity_dir=gdir,
        rolls_rad=rolls,
        canopen=cspec,
        resources=resources,
        finger_designs=designs,
        coupling=coupling,
        sources=sources,
        source_file=where,
    )
    _check_home(spec, where)
    return spec


def _read_finger_designs(where, tools, base_dir) -> tuple[dict, dict[str, str]]:
    """Every finger design the tools name, and the digest of each file's contents."""
    from vine_plan.models.fingers import parse_finger_text

    designs = {}
    digests: dict[str, str] = {}
    for i, tl in enumerate(tools):
        if tl.kind != "finger_set":
            continue
        try:
            path = resolve_finger_design(tl.design, base_dir)
        except InvalidInputError as e:
            raise InvalidInputError(f"{where}: tools[{i}].design = {tl.design!r}: {e}") from e
        text = read_text(path, "finger file")  # read once: what is parsed is what is hashed
        designs[tl.name] = parse_finger_text(text, str(path.resolve()))
        digests[f"finger:{tl.design}"] = text_digest(text)
    return designs, digests


def _check_home(spec: RobotSpec, where: str) -> None:
    """The home state must itself lie inside the workspace."""
    from vine_plan.models.kinematics import workspace_violations

    problems = workspace_violations(spec, np.array(spec.home_tip_m))
    if problems:
        raise field_error(
            where,
            "home.tip_mm",
            [round(v / MM, 3) for v in spec.home_tip_m],
            f"home is outside the workspace: {problems[0]}",
        )


def load_robot(path: str | Path | None = None) -> RobotSpec:
    """Load and validate a robot file; ``None`` loads the embedded paper prototype."""
    if path is None:
        p = package_file("robots/prototype.toml")
        return parse_robot(parse_toml(read_text(p, "robot file"), "prototype.toml"), "prototype.toml", None)
    p = Path(path)
    return parse_robot(load_toml(p, "robot file"), str(p), p.parent)


@lru_cache(maxsize=1)
def default_robot() -> RobotSpec:
    """The embedded paper prototype (loaded once)."""
    return load_robot(None)
