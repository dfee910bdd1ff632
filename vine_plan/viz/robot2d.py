"""The robot, its tools and the things around it, projected on a plane through the body axis."""

from __future__ import annotations

import math

import numpy as np

from vine_plan.units import KPA, MM

VIEWS = {"top": ((2, 0), "view along −y (z–x plane)"), "side": ((2, 1), "view along x (z–y plane)")}
TOOL_MARKERS = {"finger_set": "s", "camera": "^", "payload": "o"}


def view_axes(ax, view: str, title: str = "") -> None:
    """Labels, units and an equal aspect that fills the panel (no thin strips)."""
    (i, j), name = VIEWS[view]
    ax.set_xlabel(f"{'xyz'[i]} [mm]")
    ax.set_ylabel(f"{'xyz'[j]} [mm]")
    ax.set_title(f"{name}{': ' + title if title else ''}", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def draw_robot(
    ax,
    robot,
    state,
    pressures_pa: dict,
    view: str,
    color="tab:blue",
    label=None,
    bending=None,
    tools=True,
    markers=True,
):
    """The body's outline (the two wall lines bounding the view, round the torus), the tail
    (dashed), the finger sets as their axes at their pressure, and every other tool as a marker."""
    from vine_plan.models.kinematics import membrane_point
    from vine_plan.view.scene import finger_lines

    (i, j), _ = VIEWS[view]
    base = 0.0 if j == 0 else math.pi / 2
    half = robot.torus_length_m / 2
    for k, az in enumerate((base, base + math.pi)):
        offs = np.linspace(-half, half + 2.0, 240)
        pts = membrane_point(robot, state, offs, az)
        ax.plot(pts[:, i] / MM, pts[:, j] / MM, color=color, lw=1.8, label=label if k == 0 else None)
    tail = membrane_point(robot, state, np.linspace(-3.0, -half, 60), 0.0)
    ax.plot(tail[:, i] / MM, tail[:, j] / MM, color=color, lw=0.9, ls="--", label=f"{label}: tail" if label else None)
    # (``markers=False``: deployed fingers only, the other tools are drawn at another pose)
    if not tools:
        return
    colors = pyplot_colors()
    for n_tool, tool in enumerate(robot.tools):
        if tool.kind == "finger_set":
            p = float(pressures_pa.get(tool.pressure_channel, 0.0))
            lines = finger_lines(robot, state, tool.name, p, (bending or {}).get(tool.name))
            if lines is not None:
                for k, ln in enumerate(lines):
                    lab = f"{tool.name} at {p / KPA:.0f} kPa" if k == 0 and label else None
                    c = colors(n_tool % 10)
                    ax.plot(ln[:, i] / MM, ln[:, j] / MM, color=c, lw=3.5, solid_capstyle="round", label=lab)
                continue
            if markers is False:
                continue
        elif markers is False:
            continue
        q = membrane_point(robot, state, float(state.zeta_m) + tool.material_m, tool.azimuth_rad)
        ax.plot(
            q[i] / MM,
            q[j] / MM,
            TOOL_MARKERS[tool.kind],
            ms=6,
            mfc="white",
            mew=1.4,
            color=colors(n_tool % 10),
            label=tool.name if label else None,
        )


def pyplot_colors():
    """One colour per tool, the same in every pose and panel."""
    from vine_plan.viz.common import pyplot

    return pyplot().get_cmap("tab10")


def draw_thing(ax, shape, view: str, label=None, **kw) -> None:
    """A scene thing (:class:`vine_plan.view.scene.Shape`) as its outline in the view."""
    import matplotlib.patches as mp

    (i, j), _ = VIEWS[view]
    d = shape.data
    style = {"color": kw.pop("color", np.array(shape.color) / 255), "alpha": kw.pop("alpha", 0.55), **kw}
    if shape.kind == "sphere":
        c = np.asarray(d["center"]) / MM
        ax.add_patch(mp.Circle((c[i], c[j]), d["radius"] / MM, label=label, **style))
        return
    if shape.kind == "points":  # a scan: its points
        p = np.asarray(d["points"]) / MM
        ax.plot(p[:, i], p[:, j], ".", ms=1.5, label=label, color=style["color"], alpha=min(1.0, style["alpha"] + 0.3))
        return
    from vine_plan.view.scene import box_mesh, cylinder_mesh

    if shape.kind == "mesh":
        v = np.asarray(d["vertices"], float)
        if d.get("wireframe"):  # a fitted solid over the real surface: its outline only
            style.update(fill=False, ls="--", lw=1.0)
    else:
        v, _ = cylinder_mesh(d) if shape.kind == "cylinder" else box_mesh(d)
    pts = v[:, [i, j]] / MM
    hull = _hull(pts)
    ax.add_patch(mp.Polygon(hull, closed=True, label=label, **style))


def _turn(o, a, b) -> float:
    """The z component of (a − o) × (b − o): > 0 for a left turn."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _hull(p: np.ndarray) -> np.ndarray:
    """Convex hull of 2D points (monotone chain)."""
    pts = sorted(map(tuple, np.round(p, 9)))

    def half(seq):
        out: list = []
        for q in seq:
            while len(out) >= 2 and _turn(out[-2], out[-1], q) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def draw_base(ax, robot, view: str) -> None:
    """The roller plane (z = 0) and the tail anchor."""
    (i, j), _ = VIEWS[view]
    rb = robot.body_radius_m / MM
    if i == 2:
        ax.plot([0, 0], [-1.6 * rb, 1.6 * rb], color="0.25", lw=3, label="base (wall rollers)")
    t = np.asarray(robot.tail_anchor_m) / MM
    ax.plot(t[i], t[j], "kx", ms=6, label="tail anchor")


OFFSETS = ((6, 6), (6, -12), (-6, 6), (-6, -12), (6, 18), (-6, 18), (6, -24), (-6, -24), (14, 30), (-14, 30))
"""Label offsets [points] tried in turn until a label overlaps no other."""


def place_label(ax, text: str, xy, **kw) -> None:
    """Annotate ``xy`` with ``text`` at the first offset where it overprints no other label."""
    r = ax.figure.canvas.get_renderer()
    taken = [t.get_window_extent(r) for t in ax.texts if t.get_text().strip()]
    inside = ax.get_window_extent(r)
    for dx, dy in OFFSETS:
        t = ax.annotate(text, xy, xytext=(dx, dy), textcoords="offset points", ha="left" if dx > 0 else "right", **kw)
        box = t.get_window_extent(r)
        within = inside.x0 <= box.x0 and box.x1 <= inside.x1 and inside.y0 <= box.y0 and box.y1 <= inside.y1
        if within and not any(box.overlaps(b) for b in taken):
            return
        t.remove()
    ax.annotate(text, xy, xytext=OFFSETS[0], textcoords="offset points", **kw)
