"""What every figure shares: matplotlib on demand, atomic saving, and the timeline panels
(segment strip, motor travel, pressures, membrane offsets) drawn one way for every plan kind."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.units import KPA, MM

FIGURE_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg")
"""File types a figure can be written as (by its suffix)."""
AXIS_STYLES = {"tail": ("-", 2.4), "w1": ("-", 1.6), "w2": ("--", 1.6), "w3": (":", 2.2), "w4": ("-.", 1.4)}
"""Line style and width per motor: the four walls often move together, and stay visible when they do."""


def pyplot():
    """matplotlib.pyplot on the Agg backend, or a one-line error naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise InvalidInputError("figures need matplotlib: pip install 'vine-plan[plot]'") from e
    return plt


def check_figure_path(path: str | Path) -> Path:
    """A figure path in an existing folder with a supported suffix, else InvalidInputError (checked
    before any work is done)."""
    from vine_plan.io import check_folder

    p = check_folder(path)
    if p.suffix.lower().lstrip(".") not in FIGURE_FORMATS:
        raise InvalidInputError(f"{p}: a figure file must end in one of {', '.join('.' + f for f in FIGURE_FORMATS)}")
    return p


def save_figure(fig, path: str | Path) -> Path:
    """Save a figure atomically (temporary file, then rename) and close it."""
    p = Path(path)
    check_figure_path(p)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=p.suffix or ".png", dir=p.parent or ".")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
        os.replace(tmp, p)
    finally:
        Path(tmp).unlink(missing_ok=True)
        pyplot().close(fig)
    return p


def phases(segments) -> list[tuple[float, float, str]]:
    """Consecutive segments of one kind merged: (start, end, label), ``×n`` for a merged run."""
    out: list[list] = []
    for s in segments:
        t0, t1, kind = s[0], s[1], s[2]
        if out and out[-1][2] == kind:
            out[-1][1], out[-1][3] = t1, out[-1][3] + 1
        else:
            out.append([t0, t1, kind, 1])
    return [(a, b, k + (f" ×{n}" if n > 1 else "")) for a, b, k, n in out]


def segment_strip(ax, segments, duration_s: float) -> None:
    """The plan's phases as labelled bands (a label that does not fit becomes a number, listed
    below the strip), so no two labels overprint."""
    ph = phases(segments)
    colors = pyplot().get_cmap("tab20")
    notes = []
    keys = iter("abcdefghijklmnopqrstuvwxyz")
    for k, (a, b, label) in enumerate(ph):
        ax.axvspan(a, b, color=colors(k % 20), alpha=0.55, lw=0)
        width = (b - a) / max(duration_s, 1e-9)
        if width * 95 >= len(label) + 2:  # about 95 characters span the strip at this font size
            ax.text((a + b) / 2, 0.5, label, ha="center", va="center", fontsize=7.5, clip_on=True)
        else:
            key = next(keys, "?")
            ax.text((a + b) / 2, 0.5, key, ha="center", va="center", fontsize=7, clip_on=True)
            notes.append(f"{key}: {label}")
    ax.set(xlim=(0, duration_s), yticks=[], title="phases" + (":  " + ",  ".join(notes) if notes else ""))
    ax.title.set_fontsize(8)
    ax.title.set_wrap(True)
    ax.tick_params(labelbottom=False)


def phase_lines(ax, segments) -> None:
    """Thin vertical lines at the phase boundaries (labels are on the strip)."""
    for a, _, _ in phases(segments):
        ax.axvline(a, color="0.8", lw=0.7, zorder=0, gid="phase")  # explained by the phase strip


def seg_tuples(plan) -> list[tuple[float, float, str]]:
    """(start, end, label) of a plan's segments: a task step's number and kind (``2 brace``), else the kind."""
    return [(s.t_start_s, s.t_end_s, f"{s.step.index} {s.step.kind}" if s.step else s.kind) for s in plan.segments]


def motor_panel(ax, plan) -> None:
    """Travel from home per motor, walls styled apart so coincident lines stay visible."""
    from vine_plan.robot.spec import AXES

    for k, a in enumerate(AXES):
        ls, lw = AXIS_STYLES[a]
        ax.plot(plan.motor_t_s, plan.motor_travel_m[:, k] / MM, ls=ls, lw=lw, label=a)
    phase_lines(ax, seg_tuples(plan))
    walls = plan.motor_travel_m[:, 1:] / MM
    same = np.allclose(walls, walls[:, :1], atol=0.05)
    ax.set(ylabel="travel from home [mm]", title="motors (100 Hz setpoints)" + ("; w1–w4 coincide" if same else ""))
    outside_legend(ax)
    ax.grid(alpha=0.3)


def outside_legend(ax) -> None:
    """A timeline panel's legend to its right, where it covers no line."""
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0, framealpha=0.9)


def pressure_panel(ax, robot, plan) -> None:
    """Pressure per channel, with each channel's limit."""
    for k, ch in enumerate(plan.pressure_channels):
        (line,) = ax.plot(plan.pressure_t_s, plan.pressure_pa[:, k] / KPA, lw=1.6, label=ch)
        if ch in robot.pressure:
            lim = robot.pressure[ch].max_pa / KPA
            ax.axhline(lim, color=line.get_color(), ls=(0, (1, 3)), lw=1.2, label=f"{ch} limit {lim:.0f} kPa")
    phase_lines(ax, seg_tuples(plan))
    ax.set(ylabel="pressure [kPa]", title="pressures (50 Hz setpoints)")
    outside_legend(ax)
    ax.grid(alpha=0.3)


def zeta_of_plan(plan) -> np.ndarray:
    """The reference mark's offset ζ at every motor setpoint [m]: the start's plus the net
    drift ½(d_tail − mean d_W) of the travel since (S18), the same for every material point."""
    from vine_plan.models.kinematics import drift_of_travel

    d = plan.motor_travel_m - plan.motor_travel_m[0]
    return plan.start.state.zeta_m + drift_of_travel(d.T)


def offsets_panel(ax, robot, plan, kinds=("finger_set", "camera", "payload"), payloads=()) -> None:
    """Each tool's membrane offset ζ_k over time against the torus (toroid 0–180°): a tool is
    usable at the tip only inside the band; a payload leaves through the distal opening at
    its lower edge (toroid 0°, where the tail enters the torus)."""
    z = zeta_of_plan(plan)
    half = robot.torus_length_m / 2 / MM
    ax.axhspan(-half, half, color="tab:green", alpha=0.12, label="on the torus (toroid 0–180°)")
    ax.axhline(0.0, color="tab:green", lw=0.8, ls="--", label="distal point (toroid 90°)")
    ax.axhline(-half, color="tab:red", lw=0.9, label="distal opening (toroid 0°)")
    colors = pyplot().get_cmap("tab10")  # the same colour per tool as in the robot views
    for n, tool in enumerate(robot.tools):
        if tool.kind in kinds:
            ax.plot(plan.motor_t_s, (z + tool.material_m) / MM, lw=1.3, color=colors(n % 10), label=tool.name)
    for name, material_m in payloads:  # a delivery's payloads (inside the tail, first in first out)
        ax.plot(plan.motor_t_s, (z + material_m) / MM, lw=1.8, ls="--", label=f"payload {name}")
    phase_lines(ax, seg_tuples(plan))
    mats = [t.material_m for t in robot.tools] + [m for _, m in payloads]
    lo = min(-3 * half, float(((z + min(mats)) / MM).min()) - 10)
    hi = max(3 * half, float(((z + max(mats)) / MM).max()) + 10)
    ax.set(
        ylim=(lo, hi),
        xlabel="time [s]",
        ylabel="membrane offset ζ [mm]",
        title="tools on the membrane (− tail side, + wall side)",
    )
    outside_legend(ax)
    ax.grid(alpha=0.3)
