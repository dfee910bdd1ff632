"""The finger and grasp maps figure (paper Figs. 4C, 4D, 5B–5D)."""

from __future__ import annotations

import math

import numpy as np

from vine_plan.units import DEG, KPA, MM
from vine_plan.viz.common import pyplot


def _fill(ax, geom, **kw):
    """Fill a shapely (multi)polygon."""
    polys = getattr(geom, "geoms", [geom])
    first = True
    for g in polys:
        if g.geom_type != "Polygon" or g.is_empty:
            continue
        x, y = g.exterior.xy
        ax.fill(np.asarray(x) / MM, np.asarray(y) / MM, label=kw.pop("label", None) if first else None, **kw)
        first = False


def maps_figure(
    design, designs, torus_radius_m, offset_rad, pressures_pa, toroids_rad, diameter_m, reachable, enclosure
):
    """The finger/grasp maps: bending vs pressure (Fig. 4C), centerlines (Fig. 4D),
    workspaces (Fig. 5B/5D) and the max-enclosable-diameter map (Fig. 5C)."""
    from vine_plan.models.fingers import centerline

    plt = pyplot()
    fig, axs = plt.subplots(2, 2, figsize=(12, 10))
    ax = axs[0, 0]
    p = np.linspace(0, max(d.max_pressure_pa for d in designs), 101)
    for d in designs:
        style = "-" if d.name == design.name else "--"
        ax.plot(
            p / KPA,
            d.bending(p) / DEG,
            style,
            lw=2.2 if d.name == design.name else 1.2,
            label=f"{d.name} ({d.length_m / MM:.0f} mm, N_p={d.pleats})",
        )
        ax.plot(np.array(d.pressure_pa) / KPA, np.array(d.bending_rad) / DEG, "k.", ms=4, label="_table")
    ax.plot([], [], "k.", ms=4, label="tabulated values (the data file's points)")
    ax.set(
        xlabel="finger pressure [kPa]",
        ylabel="bending angle [deg]",
        title="Bending vs pressure" + (" (estimates from the paper's curves)" if design.estimate else ""),
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axs[0, 1]
    cmap = plt.get_cmap("viridis")
    for i, pk in enumerate(np.arange(0, design.max_pressure_pa / KPA + 1e-9, 10)):
        pts = centerline(design, pk * KPA, 0.0, 0.0, math.pi / 2, 40)
        ax.plot(pts[:, 0] / MM, pts[:, 1] / MM, color=cmap(i / 5), label=f"{pk:.0f} kPa")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title=f"{design.name} centerlines (base at origin)", aspect="equal")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axs[1, 0]
    _fill(ax, reachable, color="0.75", label="reachable")
    _fill(ax, enclosure, color="tab:green", alpha=0.6, label="enclosure-compatible")
    th = np.linspace(0, 2 * math.pi, 100)
    rt = torus_radius_m
    for s in (-1, 1):
        ax.plot(
            (s * rt + rt * np.cos(th)) / MM,
            rt * np.sin(th) / MM,
            "k-",
            lw=1,
            label=f"torus cross-section (R_t = {rt / MM:.2f} mm)" if s < 0 else None,
        )
    pmax = float(np.max(pressures_pa)) / KPA
    ax.set(
        xlabel="x [mm] (lateral)",
        ylabel="y [mm] (distal)",
        aspect="equal",
        title=f"Finger workspace: every pressure 0–{pmax:.0f} kPa (10 kPa steps), toroid 0–180°\n"
        f"(anchor offset {offset_rad / DEG:.0f}°)",
    )
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, frameon=False)
    ax.grid(alpha=0.3)

    ax = axs[1, 1]
    dmm = np.asarray(diameter_m, float) / MM
    im = ax.pcolormesh(
        np.asarray(toroids_rad) / DEG,
        np.asarray(pressures_pa) / KPA,
        np.ma.masked_invalid(dmm),
        shading="nearest",
        cmap="magma",
    )
    fig.colorbar(im, ax=ax, label="max enclosable diameter [mm]")
    tor, prs = np.asarray(toroids_rad) / DEG, np.asarray(pressures_pa) / KPA
    ok = ~np.all(np.isnan(dmm), axis=1)
    if ok.any():
        best = np.array([tor[np.nanargmax(row)] for row in dmm[ok]])
        ax.plot(best, prs[ok], "-", color="cyan", lw=1.5, zorder=3, label="best toroid angle per pressure")
        k = int(np.nanargmax(np.where(np.isnan(dmm), -1.0, dmm)) // dmm.shape[1])
        j = int(np.nanargmax(dmm[k]))
        ax.plot(tor[j], prs[k], "*", color="cyan", ms=12, mec="k", label=f"largest on this grid: {dmm[k, j]:.1f} mm")
    ax.contour(tor, prs, np.isfinite(dmm).astype(float), levels=[0.5], colors=["tab:green"], linewidths=1.6)
    ax.plot([], [], color="tab:green", lw=1.6, label="limit: enclosure possible / none")
    ax.axhline(10.0, color="0.6", lw=1, ls=":", label="10 kPa: fingers inflated (below: limp)")
    ax.set(
        xlabel="toroid angle [deg]",
        ylabel="finger pressure [kPa]",
        title="Max enclosable cylinder (blank: none)",
        xlim=(0, 180),
    )
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)
    fig.suptitle(f"vine_plan maps: {design.name}", fontsize=13)
    fig.tight_layout()
    return fig
