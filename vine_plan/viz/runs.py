"""The run-log figure: what was commanded against what the drives measured, on one time axis."""

from __future__ import annotations

import numpy as np

from vine_plan.units import MM
from vine_plan.viz.common import AXIS_STYLES, phase_lines, pyplot, segment_strip


def run_figure(records: list[dict], robot=None):
    """Phases and events; commanded (thick, pale) and measured (thin) travel per axis; following
    error against the tolerance; the tip's error (forward kinematics of both); pressures."""
    from vine_plan.models.kinematics import counts_to_travel
    from vine_plan.robot import default_robot
    from vine_plan.robot.spec import AXES
    from vine_plan.view.scene import fk_states

    robot = robot or default_robot()
    plt = pyplot()
    from vine_plan.exec.telemetry import events_of, phases_of, ticks_of

    ticks = ticks_of(records)
    t = np.array([r["t"] for r in ticks])
    cmd = np.array([r["cmd"] for r in ticks], float)
    meas = np.array([r["meas"] for r in ticks], float)
    ferr = np.array([r["ferr_mm"] for r in ticks])
    end = float(t[-1])
    fig = plt.figure(figsize=(15, 12))
    n_kinds = len({r.get("event") for r in records if r.get("type") == "event"})
    fig.subplots_adjust(top=0.95, bottom=0.05, left=0.14, right=0.86)
    gs = fig.add_gridspec(6, 1, height_ratios=[0.45, 1.2, 1, 0.8, 0.9, 0.25 + 0.12 * n_kinds], hspace=0.55)
    strip = fig.add_subplot(gs[0])
    axs = [fig.add_subplot(gs[k], sharex=strip) for k in range(1, 5)]
    segment_strip(strip, phases_of(records), end)
    colors = plt.get_cmap("tab10")
    cmd_mm, meas_mm = counts_to_travel(robot, cmd) / MM, counts_to_travel(robot, meas) / MM
    for k, a in enumerate(AXES):
        ls, _ = AXIS_STYLES[a]
        c = colors(k)
        axs[0].plot(t, cmd_mm[:, k], color=c, lw=4, alpha=0.3, ls=ls)
        axs[0].plot(t, meas_mm[:, k], color=c, lw=1.0, ls=ls, label=a)
        axs[1].plot(t, np.abs(ferr[:, k]), color=c, lw=1.0, ls=ls, label=a)
    axs[0].plot([], [], color="0.3", lw=4, alpha=0.3, label="commanded (thick, pale)")
    axs[0].plot([], [], color="0.3", lw=1.0, label="measured (thin)")
    axs[0].set(ylabel="travel from home [mm]", title="travel per motor: commanded and measured")
    tol = next((r for r in records if r.get("type") == "event" and r.get("event") == "tolerances"), None)
    if tol is not None:
        lim = max(tol["following_mm"])
        axs[1].axhspan(0, lim, color="tab:green", alpha=0.1, label=f"within tolerance (≤ {lim:.2f} mm)")
        axs[1].axhline(lim, color="tab:red", ls="--", lw=1.2, label="following-error tolerance")
    axs[1].set(ylabel="|following error| [mm]", title="following error per motor")
    step = max(len(t) // 300, 1)  # the tip by forward kinematics, at about 300 points
    idx = np.arange(0, len(t), step)
    sc, _ = fk_states(robot, cmd_mm[idx] * MM)
    sm, _ = fk_states(robot, meas_mm[idx] * MM)
    err = [np.linalg.norm(np.asarray(a.tip_m) - np.asarray(b.tip_m)) / MM for a, b in zip(sm, sc, strict=True)]
    axs[2].plot(t[idx], err, color="k", lw=1.2, label="|measured − commanded| tip")
    axs[2].set(ylabel="tip error [mm]", title="tip error (forward kinematics of measured and commanded counts)")
    chans = sorted({c for r in ticks for c in r.get("p_meas_kpa", {})})
    for k, ch in enumerate(chans):
        c = colors(k + 5)
        axs[3].plot(
            t, [r.get("p_meas_kpa", {}).get(ch, np.nan) for r in ticks], color=c, lw=1.2, label=f"{ch} measured"
        )
        pt = [(r["t"], r["p_cmd_kpa"][ch]) for r in ticks if ch in r.get("p_cmd_kpa", {})]
        if pt:
            axs[3].plot(*zip(*pt, strict=True), color=c, lw=0.9, ls="--", label=f"{ch} commanded")
    axs[3].set(ylabel="pressure [kPa]", title="pressures")
    summ = next((r for r in records if r.get("type") == "summary"), None)
    marks = events_of(records)
    ev = fig.add_subplot(gs[5], sharex=strip)
    kinds: dict[str, list[float]] = {}
    for te, what in marks:  # one row per kind of event: labels never overprint
        kinds.setdefault(what, []).append(te)
        for ax in axs:
            ax.axvline(te, color="tab:red", lw=0.9, ls=":", gid="event")  # explained by the events panel
    rows = []
    for k, (what, times) in enumerate(kinds.items()):  # each kind of event on its own row, named on the axis
        ev.plot(times, [k] * len(times), "v", color="tab:red", gid="event", clip_on=False)
        when = f"{times[0]:.2f} s" if len(times) == 1 else f"×{len(times)}, {times[0]:.2f}–{times[-1]:.2f} s"
        rows.append(f"{what} ({when})")
    ev.set_yticks(range(len(rows)), rows, fontsize=7)
    ev.set(ylim=(-0.7, max(len(rows), 1) - 0.3), xlabel="time [s]")
    ev.set_title("events (also the red dotted lines above)" if rows else "events: none", fontsize=8)
    for ax in axs:
        ax.tick_params(labelbottom=False)  # one time axis, labelled under the events panel
        phase_lines(ax, phases_of(records))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), borderaxespad=0.2)
    if summ:
        fig.suptitle(f"run: {summ['status']}" + (f" — {summ['reason']}" if summ.get("reason") else ""), fontsize=11)
    else:
        fig.suptitle("run: the log ends without a summary (the run was cut off, or is still running)", fontsize=11)
    return fig
