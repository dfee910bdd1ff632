"""Text renderers: one per command, from the command's result dict to lines on stdout."""

from __future__ import annotations

from pathlib import Path


def _figure_line(d: dict) -> list[str]:
    """Text for `` figure line``."""
    return [f"figure written to {d['figure']}"] if d.get("figure") else []


def robot_show(d: dict) -> list[str]:
    """Every resolved value, with its source where the robot file gives one."""
    src = d["sources"]

    def line(key: str, value, path: str | None = None) -> str:
        s = src.get(path or key)
        return f"  {key:<24} {value}" + (f"    [{s}]" if s else "")

    paths = {
        "body_radius_mm": "body.radius_mm",
        "deployable_length_mm": "body.deployable_length_mm",
        "min_length_mm": "body.min_length_mm",
        "max_bend_deg": "body.max_bend_deg",
        "areal_density_g_m2": "body.areal_density_g_m2",
        "eversion_threshold_kpa": "body.eversion_threshold_kpa",
        "spool_stock_mm": "membrane.spool_stock_mm",
        "reservoir_capacity_mm": "membrane.reservoir_capacity_mm",
        "reservoir_home_mm": "membrane.reservoir_home_mm",
        "tail_anchor_mm": "tail.anchor_mm",
        "spool_diameter_mm": "tail.spool_diameter_mm",
        "roller_diameter_mm": "walls.roller_diameter_mm",
        "wrap_angle_deg": "walls.wrap_angle_deg",
        "roller_traction_n": "walls.traction_n",
        "roller_friction": "walls.friction",
        "velocity_mm_s": "limits.velocity_mm_s",
        "acceleration_mm_s2": "limits.acceleration_mm_s2",
        "jerk_mm_s3": "limits.jerk_mm_s3",
        "collapse_knockdown": "mechanics.collapse_knockdown",
        "contact_patch_mm": "mechanics.contact_patch_mm",
        "roll_deg": "mounting.roll_deg",
        "gravity_dir": "mounting.gravity",
    }
    out = [f"robot {d['name']}  (hash {d['hash']}, from {d['source_file']})"]
    skip = {"name", "hash", "source_file", "tools", "sources", "pressure", "home", "resources", "canopen"}
    out += [line(k, v, paths.get(k)) for k, v in d.items() if k not in skip]
    out.append(line("home", f"tip_mm={d['home']['tip_mm']} zeta_mm={d['home']['zeta_mm']}", "home.tip_mm"))
    for name, c in d["pressure"].items():
        out.append(
            line(
                f"pressure {name}",
                f"{c['min_kpa']:g}-{c['max_kpa']:g} kPa, {c['rate_kpa_s']:g} kPa/s",
                f"pressure.{name}.max_kpa",
            )
        )
    out.append("  tools:")
    for i, t in enumerate(d["tools"]):
        extra = ", ".join(f"{k}={v}" for k, v in t.items() if k not in ("kind", "name"))
        s = [v for k, v in src.items() if k.startswith(f"tools[{i}].")]
        out.append(f"    {t['kind']:<11} {t['name']:<14} {extra}" + (f"    [{'; '.join(s)}]" if s else ""))
    out.append("  files:")
    out += [f"    {ref:<40} sha256 {digest[:16]}" for ref, digest in d["resources"].items()]
    return out


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def cache_info(d: dict) -> list[str]:
    """Where the cache is, and every entry with its size."""
    state = "disabled by VINE_PLAN_CACHE" if not d["enabled"] else "enabled" if d["writable"] else "not writable"
    lines = [f"cache: {d['path']} ({state})"]
    lines.append(f"{len(d['entries'])} entries, {_size(d['total_bytes'])} (this version: {d['version']})")
    for e in d["entries"]:
        note = "  (stale: another version)" if e["stale"] else "" if e["valid"] else "  (damaged: rebuilt on next use)"
        lines.append(f"  {_size(e['bytes']):>9}  {e['file']}{note}")
    return lines


def cache_clear(d: dict) -> list[str]:
    """What was removed."""
    return [f"removed {d['removed']} entries ({_size(d['bytes'])}) from {d['path']}"]


def object_fit(d: dict) -> list[str]:
    """What was fitted and written."""
    f = d["fit"]
    dims = ", ".join(f"{k} {v}" for k, v in d["dimensions"].items() if k != "edges")
    return [
        f"{d['object_file']}: a {d['member']} fitted to {d['kind']} {d['source_file']} ({f['points']} points)",
        f"  {dims}; centre {d['position_mm']} mm; mass {d['mass_g']} g",
        f"  RMS residual {f['rms_mm']} mm, largest {f['max_residual_mm']} mm; pushed out {f['inflation_mm']} mm "
        f"to enclose {f['enclosed_fraction']:.1%}",
    ]


def cache_fill(d: dict) -> list[str]:
    """Which solvers are ready, and where."""
    where = d["path"] if d["enabled"] else "memory only (VINE_PLAN_CACHE is off)"
    lines = [f"robot {d['robot']} ({d['hash']}): ready in {d['wall_s']:.2f} s -> {where}"]
    lines += [f"  {name:<24} {form}" for name, form in d["solvers"].items()]
    return lines


def view(d: dict) -> list[str]:
    """What the viewer showed or wrote."""
    if d["kind"] == "recording":
        lines = [f"{d['title']}: {d['messages']} messages over {d['duration_s']:.2f} s"]
        return [*lines, f"served at {d['url']} for {d['served_s']:.1f} s"]
    lines = [f"{d['title']} on {d['robot']}: {d['frames']} frames over {d['duration_s']:.2f} s"]
    if d["things"]:
        lines.append("  with " + ", ".join(d["things"]))
    lines += [f"  note: {n}" for n in d["notes"]]
    if "screenshot" in d:
        lines.append(f"screenshot at {d['at_s']:.2f} s written to {d['screenshot']} ({d['width']}x{d['height']})")
    if "recording" in d:
        lines.append(f"recording of {d['frames']} frames written to {d['recording']} (replay: vine-plan view FILE)")
    if "url" in d:
        lines.append(f"served at {d['url']} for {d['served_s']:.1f} s")
    return lines


def robot_check(d: dict) -> list[str]:
    """Text for ``robot check``."""
    return [f"{d['file']}: valid robot description {d['name']!r} (hash {d['hash']})"]


def ik(d: dict) -> list[str]:
    """Text for ``ik``."""
    out = [
        f"from tip {[round(v, 3) for v in d['from_tip_mm']]} mm, zeta {d['from_zeta_mm']:.3f} mm",
        f"  to tip {[round(v, 3) for v in d['tip_mm']]} mm, zeta {d['zeta_mm']:.3f} mm   (robot {d['robot']})",
        f"{'axis':<6}{'travel_mm':>14}{'counts':>14}",
    ]
    out += [f"{a:<6}{t:>14.4f}{d['counts'][a]:>14d}" for a, t in d["travel_mm"].items()]
    return out


def fk(d: dict) -> list[str]:
    """Text for ``fk``."""
    return [
        f"tip      {[round(v, 4) for v in d['tip_mm']]} mm",
        f"zeta     {d['zeta_mm']:.4f} mm",
        f"residual {d['residual_mm']:.3g} mm (inconsistency of the five travels: slip, miscalibration)",
    ]


def maps(d: dict) -> list[str]:
    """Text for ``maps``."""
    f = d["finger"]
    out = [
        f"finger {f['name']}: {f['length_mm']:.0f} mm, {f['pleats']} pleats"
        + (" (tables are estimates)" if f["estimate"] else "")
    ]
    out.append(f"{'pressure_kpa':>12}{'bending_deg':>12}{'toroid_range_deg':>18}{'best_diameter_mm':>18}")
    p, t = d["pressure_kpa"], d["toroid_deg"]
    step = max(1, round(10.0 / (p[1] - p[0]))) if len(p) > 1 else 1
    for i in range(0, len(p), step):
        ok = [t[j] for j, v in enumerate(d["max_diameter_mm"][i]) if v is not None]
        rng = f"{ok[0]:.0f}-{ok[-1]:.0f}" if ok else "none"
        bd = "-" if d["best_diameter_mm"][i] is None else f"{d['best_diameter_mm'][i]:.1f}"
        out.append(f"{p[i]:>12.0f}{d['bending_deg'][i]:>12.1f}{rng:>18}{bd:>18}")
    out.append(f"largest enclosable diameter {d['largest_diameter_mm']:.1f} mm")
    return out + _figure_line(d)


def calibrate_finger(d: dict) -> list[str]:
    """Text for ``calibrate finger``."""
    return [
        f"wrote {d['output']}: finger {d['name']!r}, {d['length_mm']:g} mm, {d['pleats']} pleats",
        f"  bending fit RMS {d['bending_rms_deg']:.3f} deg over {d['bending_samples']} samples",
        f"  force fit RMS   {d['force_rms_n']:.4f} N over {d['force_samples']} samples",
        f'  use it: design = "{d["output"]}" in a [[tools]] finger set of your robot file',
    ]


def preposition(d: dict) -> list[str]:
    """Text for ``preposition``."""
    return [
        f"cycle {d['cycle_mm']:+.1f} mm before entry: {d['tool']} at {d['tool_offset_before_mm']:.1f} mm from "
        f"the distal point, reaching it after {d['growth_mm']:.0f} mm of eversion growth"
    ]


def grasp(s: dict) -> list[str]:
    """Text for ``grasp``."""
    out = [f"object {s['object']}: candidates"]
    out.append(
        f"  {'finger set':<13}{'mode':<11}{'roll':>5}  {'status':<11}{'margin N':>9}{'ms':>8}{'iter':>6}  reason"
    )
    for c in s["candidates"]:
        margin = "-"
        if c.get("margin_n") is not None and c["feasible"]:
            margin = f"{c['margin_n']:.3f}"
        elif c.get("margin_bound_n") is not None:  # unchecked: what it holds at most
            margin = f"<={c['margin_bound_n']:.3f}"
        out.append(
            f"  {c['finger_set']:<13}{c['mode']:<11}{c['approach_roll_deg']:>5g}  {c['status']:<11}{margin:>9}"
            f"{c['solve_time_ms']:>8.1f}{c['iterations'] or 0:>6}  {c['reason']}"
        )
    n = s.get("counts", {})
    out.append(
        f"  {len(s['candidates'])} candidates: {n.get('feasible', 0)} feasible, {n.get('infeasible', 0)} infeasible, "
        f"{n.get('undecided', 0)} undecided, {n.get('unchecked', 0)} unchecked"
    )
    out.append(f"choice: {s['why']}")
    if not s["feasible"]:
        return out
    if s.get("approach_roll_deg"):
        out.append(f"  approach roll {s['approach_roll_deg']:g} deg: turn the robot's base about its axis first")
    out.append(
        f"  toroid angle {s['toroid_deg']:.1f} deg, finger {s['finger_pressure_kpa']:.1f} kPa "
        f"(bending {s['bending_deg']:.1f} deg), body {s['body_pressure_kpa']:.1f} kPa"
    )
    out.append(
        f"  tip {s['tip_mm']} mm, seating {s['seating_mm']:.1f} mm, robustness {s['robustness']:.2f}, "
        f"margin {s['margin_n']:.3f} N beyond the weight against every tested disturbance"
        + (f" (limited by a force {s['margin_limited_by']})" if s.get("margin_limited_by") else "")
    )
    for f in s.get("geometry", {}).get("fingers", ()):
        out.append(
            f"  {f['name']}: pivot {f['pivot_deg']:.2f} deg (tip travel {f['tip_travel_mm']:.1f} of "
            f"{f['credited_tip_travel_mm']:.1f} mm credited), squeeze {f['active_moment_nm']:.4f} N m + pivot "
            f"{f['passive_moment_nm']:.4f} N m; the contact force's moment {f['moment_nm']:.4f} N m"
        )
    out.append("  segments:")
    out += [f"    {seg['kind']:<10}{seg['duration_s']:>8.2f} s" for seg in s["segments"]]
    out.append(f"  total {s['duration_s']:.2f} s; planned in {s['solve_time_ms']:.1f} ms")
    if s.get("plan_file"):
        out.append(f"plan written to {s['plan_file']}")
    return out + _figure_line(s)


def task(d: dict) -> list[str]:
    """Text for ``task``."""
    out = [
        f"task {d['task']} on {d['robot']}: {len(d['steps'])} steps, {d['segments']} segments, {d['duration_s']:.2f} s"
    ]
    for s in d["steps"]:
        extra = []
        if "view" in s:
            extra.append(f"view at {s['view']['toroid_deg']:.0f} deg toroid, direction {s['view']['direction']}")
        if "support_mm" in s:
            extra.append(f"support {s['support_mm']:.0f} mm")
        if "mode" in s:
            extra.append(f"{s['mode']} with {s['finger_set']}, margin {s['margin_n']:.2f} N")
        notes = s.get("notes") or []
        out.append(f"  {s['step']:>3}. {s['kind']:<12}{s.get('duration_s', 0.0):>7.2f} s  " + "; ".join(extra))
        out += [f"         {n}" for n in dict.fromkeys(notes)]
    if d.get("plan_file"):
        out.append(f"plan written to {d['plan_file']}")
    return out + _figure_line(d)


def deliver(d: dict) -> list[str]:
    """Text for ``deliver``."""
    out = [f"delivery {d['name']}: {d['payloads']} payloads, {d['targets']} targets, {d['method']}"]
    out += [f"  {p:<16} -> {t}" for p, t in d["assignment"].items()]
    quality = "optimal" if d["optimal"] else "not proven optimal"
    out.append(
        f"total {d['total_time_s']:.2f} s (bound {d['bound_s']:.2f} s, {quality}), "
        f"solved in {d['solve_time_ms']:.1f} ms"
    )
    if d.get("plan_file"):
        out.append(f"plan written to {d['plan_file']}")
    return out + _figure_line(d)


def run(s: dict) -> list[str]:
    """Text for ``run``."""
    ok = s["status"] == "succeeded"
    where = f"t = {s['t_s']:.2f} s, tick {s['tick']}, segment {s['segment']} {s['segment_kind']} {s['axis']}".strip()
    rows = [
        ("status", s["status"]),
        ("reason", s["reason"] or "-"),
        ("where", "-" if ok else where),
        ("max following error", f"{s['max_following_error_mm']:.3f} mm"),
        ("final tip error", "-" if s["final_tip_error_mm"] is None else f"{s['final_tip_error_mm']:.3f} mm"),
        ("duration", f"{s['duration_s']:.2f} s (planned {s['planned_duration_s']:.2f} s)"),
        (
            "timing",
            f"{s['late_ticks']} late ticks, lateness p50 {s['lateness_p50_ms']:.3f} ms, "
            f"p99 {s['lateness_p99_ms']:.3f} ms",
        ),
        ("corrections", str(len(s["corrections"]))),
    ]
    if "standstill_confirmed" in s and not ok:
        drives = ", ".join(f"{a} {st}" for a, st in (s.get("drives") or {}).items()) or "-"
        rows.append(("stop", f"standstill {'confirmed' if s['standstill_confirmed'] else 'NOT confirmed'}; {drives}"))
    if "drive_mode" in s:
        if "missed_sync_periods" in s:
            line = (
                f"position mode: {s['missed_sync_periods']} missed, {s['doubled_sync_periods']} doubled SYNC "
                f"periods of {s['syncs']}; longest gap {s['longest_sync_gap_ms']:.1f} ms"
            )
        else:
            ipm = s.get("ipm") or {}
            line = (
                f"IPM: {ipm.get('records_sent', 0)} records per drive ({ipm.get('points', 0)} points), "
                f"{ipm.get('buffer_depth_ms', 0)} ms buffered; lowest fill seen "
                f"{'-' if ipm.get('min_fill') is None else ipm['min_fill']}"
            )
        rows.append(("drives", f"{line}; longest loop gap {s.get('longest_loop_gap_ms', 0):.1f} ms"))
    note = (s.get("realtime") or {}).get("note")
    if note:
        rows.append(("note", note))
    if "frames" in s:
        rows.append(("would send", ", ".join(f"{v} {k}" for k, v in s["frames"].items())))
        rows.append(("largest step / tick", ", ".join(f"{a} {v}" for a, v in s["largest_step_counts"].items())))
    return [f"{k:<21}{v}" for k, v in rows]


def sim_drives(d: dict) -> list[str]:
    """Text for ``sim-drives``."""
    states = ", ".join(f"{a} {st}" for a, st in d["states"].items())
    tip = ", ".join(f"{v:.3f}" for v in d["true_tip_mm"])
    return [
        f"simulated drives on {d['interface']} {d['channel']}: served {d['served_s']} s, stopped by {d['stopped_by']}",
        f"{d['syncs']} SYNCs; drives {states}",
        f"twin: tip ({tip}) mm, membrane offset {d['true_zeta_mm']:.3f} mm",
    ]


def log_plot(d: dict) -> list[str]:
    """Text for ``log plot``."""
    return [f"{d['log']}: {d['records']} records", *_figure_line(d)]


def bench(d: dict) -> list[str]:
    """Text for ``bench``."""
    out = [f"{'problem':<40}{'kind':<12}{'result':<19}{'ms':>9}  metric / difference"]
    for r in d["problems"]:
        name = Path(r["name"]).as_posix().split("problems/")[-1]
        detail = r["metric"] if r["passed"] else r["got"]
        out.append(f"{name[-39:]:<40}{r['kind']:<12}{r['status']:<19}{r['solve_time_ms']:>9.0f}  {detail}")
    s = d["summary"]
    out.append(
        f"{s['passed']} passed, {s['failed']} failed, {s['disagrees_known']} disagree (known); "
        f"solve time p50 {s['p50_ms']:.0f} ms, p95 {s['p95_ms']:.0f} ms"
    )
    if d.get("csv"):
        out.append(f"results written to {d['csv']}")
    return out


def batch(d: dict) -> list[str]:
    """Text for ``batch``."""
    out = [f"{'problem':<44}{'kind':<11}{'status':<11}{'ms':>9}  {'summary':<50}  reason"]
    for r in d["results"]:
        out.append(
            f"{r['problem'][-43:]:<44}{r['kind']:<11}{r['status']:<11}{r['solve_time_ms']:>9.1f}  "
            f"{r['summary'] or '-':<50}  {r['reason'] or '-'}"
        )
    c = d["counts"]
    rate = f"{d['problems_per_s']:.2f} problems/s" if d["problems_per_s"] else "-"
    out.append(
        f"{len(d['results'])} problems in {d['wall_s']:.2f} s on {d['engine']} ({d['startup_s']:.2f} s start-up "
        f"and warm-up, then {rate}): {c['solved']} solved, "
        f"{c['infeasible']} infeasible, {c['error']} errors, {c['skipped']} skipped"
    )
    if d.get("csv"):
        out.append(f"results written to {d['csv']}")
    return out
