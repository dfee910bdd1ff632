"""Plan figures, one layout for every plan kind: the robot in two views on the left (start in
grey, the decisive poses in colour, the tip path, tools, objects, targets, supports and the
limits that decide the outcome), and on the right the phases, motors, pressures and the tools'
membrane offsets against the torus, on one time axis."""

from __future__ import annotations

import math

import numpy as np

from vine_plan.models.contact import FingerShape
from vine_plan.units import DEG, KPA, MM
from vine_plan.viz.common import motor_panel, offsets_panel, pressure_panel, pyplot, seg_tuples, segment_strip
from vine_plan.viz.robot2d import draw_base, draw_robot, draw_thing, place_label, view_axes


def _gravity_note(robot, roll_rad: float = 0.0) -> str:
    g = [round(v, 3) + 0.0 for v in robot.gravity_at_roll(roll_rad)]  # + 0.0: no "-0"
    turned = f"base turned {math.degrees(roll_rad):.0f}°, " if roll_rad else ""
    return f" ({turned}gravity along ({g[0]:g}, {g[1]:g}, {g[2]:g}) in the base frame)"


def _layout(title: str):
    import textwrap

    title = "\n".join(textwrap.wrap(title, 140))  # a long title wraps: every figure keeps its width
    plt = pyplot()
    fig = plt.figure(figsize=(18, 10.5))
    gs = fig.add_gridspec(4, 2, height_ratios=[0.28, 1, 1, 1], width_ratios=[1, 1.05], hspace=0.42, wspace=0.18)
    left = (fig.add_subplot(gs[0:2, 0]), fig.add_subplot(gs[2:4, 0]))
    strip = fig.add_subplot(gs[0, 1])
    right = [fig.add_subplot(gs[k, 1], sharex=strip) for k in (1, 2, 3)]
    fig.suptitle(title, fontsize=12)
    fig.subplots_adjust(bottom=0.12, top=0.93, left=0.05, right=0.86)  # the timelines' legends to the right
    return fig, left, strip, right


def _timelines(robot, plan, strip, right, payloads=()) -> None:
    segment_strip(strip, seg_tuples(plan), plan.duration_s)
    motor_panel(right[0], plan)
    pressure_panel(right[1], robot, plan)
    offsets_panel(right[2], robot, plan, payloads=payloads)
    for ax in right[:2]:
        ax.tick_params(labelbottom=False)


def _state(p):
    """A plan's :class:`~vine_plan.plan.PlanState` as its TipState."""
    return p.state


def _pressures_at(plan, t: float) -> dict:
    """The plan's pressure setpoints at ``t`` [Pa]."""
    return plan.pressure_pa_at(t)


def _arrow(ax, xy, vec, **style) -> None:
    """An arrow from ``xy`` along ``vec`` (data units)."""
    ax.annotate("", (xy[0] + vec[0], xy[1] + vec[1]), xy, arrowprops={"arrowstyle": "->", **style})


def _tip_path(ax, plan, view: str) -> None:
    from vine_plan.viz.robot2d import VIEWS

    (i, j), _ = VIEWS[view]
    tp = plan.tip_path_m / MM
    ax.plot(tp[:, i], tp[:, j], "k:", lw=1.2, label="tip path")
    ax.plot(tp[0, i], tp[0, j], "ks", ms=5, mfc="white", label="tip at start")


def _legend(ax) -> None:
    ax.legend(fontsize=6.5, loc="best", ncol=2, framealpha=0.85)


def _views_legend(fig, ax) -> None:
    """The robot views' legend, once, under the left column (it never covers the robot)."""
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, lab in zip(handles, labels, strict=True):
        seen.setdefault(lab, h)
    fig.legend(
        list(seen.values()),
        list(seen),
        loc="upper left",
        bbox_to_anchor=(0.04, 0.065),
        ncol=5,
        fontsize=7.5,
        frameon=False,
    )


def _span_limits(ax, robot, plan, view: str, support_mm: float | None) -> None:
    """Where an unsupported body would collapse (paper Fig. 6D: it sags at about 70 cm), from
    the base and, when braced, from the support."""
    from vine_plan.models.body import max_unsupported_span
    from vine_plan.models.kinematics import launch_angle
    from vine_plan.viz.robot2d import VIEWS

    (i, j), _ = VIEWS[view]
    end = _state(plan.segments[-1].end)
    pb = _pressures_at(plan, plan.duration_s).get("body", 0.0)
    limit = max_unsupported_span(robot, pb, 0.0, launch_angle(end.tip_m, -np.asarray(robot.gravity_dir)))
    if not math.isfinite(limit) or limit > 5.0:
        return
    n = np.asarray(end.tip_m) / np.linalg.norm(end.tip_m)
    rb = robot.body_radius_m / MM
    marks = [(limit, f"unsupported span limit {limit / MM:.0f} mm at {pb / KPA:.0f} kPa")]
    if support_mm:
        marks.append((support_mm * MM + limit, f"limit from the brace at {support_mm:.0f} mm"))
    for (s, text), ls in zip(marks, ("--", "-."), strict=False):
        c = n * s / MM
        ax.plot([c[i], c[i]], [c[j] - 2 * rb, c[j] + 2 * rb], color="tab:red", ls=ls, lw=1.4, label=text)


def _inflations(plan, most: int = 4) -> list:
    """The segments that end with a finger set inflated on something (at most ``most``)."""
    out = [s for s in plan.segments if s.kind == "inflate"]
    return out[:most]


def plan_figure(robot, plan, title: str = "", source=None):
    """A task (or any) plan: the robot at its start and end, its tools, the task's objects, place
    targets and supports (``source``: a :class:`vine_plan.view.sources.ViewSource`), and the span
    limits, beside the timelines."""
    fig, left, strip, right = _layout((title or f"{plan.kind} plan") + _gravity_note(robot))
    start, end = _state(plan.start), _state(plan.segments[-1].end)
    support = plan.scene.supports[0].distance_m / MM if plan.scene.supports else None
    for ax, view in zip(left, ("top", "side"), strict=True):
        draw_base(ax, robot, view)
        draw_robot(ax, robot, start, {}, view, color="0.7", label="start pose", tools=False)
        draw_robot(ax, robot, end, _pressures_at(plan, plan.duration_s), view, label="end pose")
        for k, seg in enumerate(_inflations(plan)):  # the decisive poses: fingers inflated, drawn on top
            t = seg.t_start_s + seg.duration_s
            st = _state(seg.end)
            color = pyplot().get_cmap("Dark2")(k % 8)
            label = f"at {t:.1f} s ({seg.kind})"
            draw_robot(ax, robot, st, _pressures_at(plan, t), view, color=color, label=label, markers=False)
        _tip_path(ax, plan, view)
        for th in source.things if source else ():
            name = th.shape.name.rsplit("/", 1)[-1]
            if name.endswith("_pose"):  # where a placed object should end up: an outline, not a body
                draw_thing(ax, th.shape, view, label=name.replace("_", " "), fill=False, ls="--", lw=1.6, alpha=0.9)
            else:
                draw_thing(ax, th.shape, view, label=name.replace("_", " "))
        _span_limits(ax, robot, plan, view, support)
        view_axes(ax, view)
        if view == "top":
            _views_legend(fig, ax)
    _timelines(robot, plan, strip, right)
    return fig


def grasp_figure(robot, result):
    """A grasp: the robot at the grasp with the object (top view), the grasp's cross-section in
    the finger plane with the contact forces, the force margin and the pressures, and the
    timelines with the release marked."""
    from vine_plan.models.kinematics import TipState

    plan, ch = result.plan, result.chosen.solution
    obj = result.chosen.obj  # as the robot sees it: at an approach roll the base frame is the turned one
    title = (
        f"{ch.mode} grasp of {obj.name} with {ch.finger_set}: robustness {ch.robustness:.2f}, "
        f"force margin {result.force.margin_n:.2f} N" + _gravity_note(robot, ch.roll_rad)
    )
    fig, left, strip, right = _layout(title)
    ax = left[0]
    state = TipState(ch.tip_m, ch.zeta_m)
    draw_base(ax, robot, "top")
    draw_robot(ax, robot, _state(plan.start), {}, "top", color="0.7", label="start pose", tools=False)
    pressures = {robot.tool(ch.finger_set).pressure_channel: ch.finger_pressure_pa, "body": ch.body_pressure_pa}
    draw_robot(
        ax,
        robot,
        state,
        pressures,
        "top",
        label="grasp pose",
        bending={ch.finger_set: FingerShape(ch.bending_rad, ch.pivot_rad)},
    )
    _tip_path(ax, plan, "top")
    from vine_plan.plan.scene import Solid
    from vine_plan.view.scene import object_shapes

    for k, shape in enumerate(object_shapes("o", Solid.of(obj))):  # a real surface: and its fitted solid
        label = obj.name if k == 0 else "fitted solid"
        draw_thing(ax, shape, "top", label=label, color="tab:red", alpha=0.5)
    release = next((s for s in plan.segments if s.kind == "release"), None)
    if release is not None:
        r = np.asarray(release.start.state.tip_m) / MM
        ax.plot(r[2], r[0], "v", color="tab:purple", ms=9, label=f"release at {release.t_start_s:.1f} s")
        for a in right:
            a.axvline(release.t_start_s, color="tab:purple", lw=1.2, label="release")
    view_axes(ax, "top")
    _views_legend(fig, ax)
    _cross_section(left[1], robot, result)
    _timelines(robot, plan, strip, right)
    return fig


def _real_section(ax, surface, origin, frame) -> None:
    """The real surface in the finger plane: a mesh's section (trimesh), or a scan's points within 2 mm."""
    u, n, v = frame
    if surface.faces is not None:
        import trimesh
        from matplotlib.collections import LineCollection

        mesh = trimesh.Trimesh(surface.points_m, surface.faces, process=False)
        q = np.asarray(trimesh.intersections.mesh_plane(mesh, v, origin), float).reshape(-1, 2, 3) - origin
        lines = np.stack([q @ u, q @ n], axis=-1) / MM
        ax.add_collection(LineCollection(lines, colors="k", linewidths=1.4, label="real surface (mesh section)"))
        return
    q = surface.points_m - origin
    near = np.abs(q @ v) < 2 * MM
    ax.plot(q[near] @ u / MM, q[near] @ n / MM, "k.", ms=2, label="real surface (scan points within 2 mm)")


def _cross_section(ax, robot, result) -> None:
    """The grasp in the finger plane: torus section, fingers with their thickness, the object's
    true section and the contact forces that hold it."""
    from vine_plan.models.contact import finger_axis
    from vine_plan.models.shapes import sdf
    from vine_plan.planning.grasp_checks import grasp_geometry

    ch, obj, force = result.chosen.solution, result.chosen.obj, result.force
    prm = result.chosen.contacts[0]  # the chosen grasp's contact set, computed once by the planner
    fg = prm.fingers.geom
    rt = robot.torus_radius_m / MM
    th = np.linspace(0, 2 * math.pi, 120)
    for s in (-1, 1):
        ax.fill(
            s * rt + rt * np.cos(th),
            rt * np.sin(th),
            color="0.85",
            ec="0.4",
            lw=1,
            label="torus section" if s < 0 else None,
        )
    from shapely.geometry import LineString

    axes = [finger_axis(fg, ch.toroid_rad, ch.bending_rad, pivot_rad=phi) / MM for phi in ch.pivot_rad]
    axis = axes[0]
    label = (
        f"fingers ({fg.thickness_m / MM:.0f} mm thick, {ch.finger_pressure_pa / KPA:.1f} kPa, "
        f"pivot {ch.pivot_rad[0] / DEG:.1f}°/{ch.pivot_rad[1] / DEG:.1f}°)"
    )
    for s, ax_s in zip((1, -1), axes, strict=True):  # each finger, deflected, thickened to its diameter
        outline = LineString(np.column_stack([s * ax_s[:, 0], ax_s[:, 1]])).buffer(fg.thickness_m / MM / 2)
        x, y = outline.exterior.xy
        ax.fill(x, y, color="tab:orange", alpha=0.8, ec="tab:brown", lw=0.8, label=label if s > 0 else None)
    span = max(float(np.abs(axis).max()), rt * 2, obj.dims_m[0] / MM) * 1.3
    xs = np.linspace(-span, span, 260)
    ys = np.linspace(-rt * 1.2, span * 1.6, 260)
    gx, gy = np.meshgrid(xs, ys)
    d = np.asarray(sdf(prm.shape, gx * MM, gy * MM, np.zeros_like(gx), ch.seating_m), float)
    if obj.surface is None:
        ax.contourf(gx, gy, d, levels=[-1.0, 0.0], colors=["tab:red"], alpha=0.35)
        ax.contour(gx, gy, d, levels=[0.0], colors=["tab:red"], linewidths=1.2)
        ax.plot([], [], color="tab:red", lw=6, alpha=0.35, label=f"{obj.name} (section)")
    else:  # the real surface drawn; the fitted solid as an outline (the planner's enclosing shape)
        ax.contour(gx, gy, d, levels=[0.0], colors=["tab:red"], linewidths=1.2, linestyles="--")
        ax.plot([], [], color="tab:red", lw=1.2, ls="--", label=f"{obj.name}: fitted solid (section)")
        _real_section(ax, obj.surface, np.asarray(ch.tip_m) - robot.torus_radius_m * prm.frame[1], prm.frame)
    geo = grasp_geometry(robot, obj, ch, force, result.chosen.contacts)
    u, n, _ = prm.frame
    g = np.asarray(ch.tip_m) - robot.torus_radius_m * n
    scale = 20.0 / max(max(np.linalg.norm(c["force_n"]) for c in geo["contacts"]), 1e-9)
    for k, c in enumerate(geo["contacts"]):
        p = np.asarray(c["point_mm"]) * MM - g
        f = np.array([np.dot(c["force_n"], u), np.dot(c["force_n"], n)])
        px, py = p @ u / MM, p @ n / MM
        _arrow(ax, (px, py), f * scale, color="k", lw=1.2)
        ax.plot(px, py, "k.", ms=5, label="contact forces (20 mm = largest)" if k == 0 else None)
    w = np.asarray(geo["weight_n"])
    com = np.asarray(geo["center_of_mass_mm"]) * MM - g
    cx, cy = com @ u / MM, com @ n / MM
    _arrow(ax, (cx, cy), w[:2] * scale, color="tab:blue", lw=1.5)
    ax.plot(cx, cy, "+", color="tab:blue", ms=8, label="weight at the centre of mass")
    text = (
        f"force margin {force.margin_n:.2f} N (holds the weight: {'yes' if force.holds_weight else 'no'})\n"
        f"finger {ch.finger_pressure_pa / KPA:.1f} kPa, body {ch.body_pressure_pa / KPA:.1f} kPa\n"
        f"toroid {ch.toroid_rad / DEG:.1f}°, bending {ch.bending_rad / DEG:.1f}°, seat {ch.seating_m / MM:.1f} mm"
    )
    ax.text(
        0.02,
        0.02,
        text,
        transform=ax.transAxes,
        fontsize=8,
        va="bottom",
        bbox={"fc": "white", "ec": "0.6", "alpha": 0.9},
    )
    ax.set(
        xlabel="lateral x [mm] (finger plane)",
        ylabel="distal y [mm] (from the distal-plane centre)",
        xlim=(-span, span),
    )
    ax.set_title(f"cross-section at the grasp: {ch.mode}, {ch.finger_set}", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    _legend(ax)


def delivery_figure(robot, prob, sched):
    """Deliveries: every target with its tolerance circle (used ones numbered in delivery
    order), the body at each release, and the payloads' membrane offsets against the distal
    opening over time."""
    plan = sched.plan
    fig, left, strip, right = _layout(
        f"delivery {prob.name}: {sched.total_time_s:.2f} s, "
        f"{'optimal' if sched.optimal else 'heuristic'} ({sched.method})" + _gravity_note(robot)
    )
    # each delivery ends where its payload reaches the target: the body there, per payload
    releases = [s for s in plan.segments if s.kind in ("deliver", "release")]
    used = {name: k for k, name in enumerate(sched.order)}
    for ax, view in zip(left, ("top", "side"), strict=True):
        from vine_plan.viz.robot2d import VIEWS

        (i, j), _ = VIEWS[view]
        draw_base(ax, robot, view)
        draw_robot(ax, robot, _state(plan.start), {}, view, color="0.7", label="start pose", tools=False)
        for k, s in enumerate(releases):
            st = _state(s.end)
            draw_robot(
                ax,
                robot,
                st,
                {},
                view,
                color=pyplot().get_cmap("tab10")(k % 10),
                label=f"at delivery {k + 1}",
                tools=k == 0,
            )
        _tip_path(ax, plan, view)
        import matplotlib.patches as mp

        tags = []
        for t in prob.targets:
            c = np.asarray(t.tip_m) / MM
            k = used.get(t.name)
            color = "tab:green" if k is not None else "0.5"
            ax.add_patch(mp.Circle((c[i], c[j]), max(t.tolerance_m / MM, 0.5), fill=False, ec=color, lw=1.2))
            ax.plot(c[i], c[j], "o" if k is not None else "x", color=color, ms=5)
            tag = f"{k + 1}. {t.name} ← {prob.payloads[k].name}" if k is not None else f"{t.name} (unused)"
            tags.append((tag, (c[i], c[j]), color))
        ax.plot([], [], "o", mfc="none", color="tab:green", label="target ± tolerance (used)")
        ax.plot([], [], "x", color="0.5", label="unused target")
        view_axes(ax, view)
        ax.apply_aspect()  # the final limits, so the labels are placed where they will be drawn
        for tag, xy, color in tags:
            place_label(ax, tag, xy, fontsize=7, color=color)
        if view == "top":
            _views_legend(fig, ax)
    _timelines(robot, plan, strip, right, [(p.name, p.material_m) for p in prob.payloads])
    right[2].set_title("payloads and tools on the membrane: a payload leaves at the distal opening", fontsize=9)
    return fig
