"""The commands: each takes the parsed arguments and returns ``(result, exit_code)``.

A result is a plain dict, the command's whole answer: ``--json`` prints it as it is, and
:mod:`vine_plan.cli.render` turns it into text. Commands call the library; they hold no
domain logic of their own. A failure is raised as a :class:`VinePlanError`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from vine_plan.errors import ExecutionError, InfeasibleError, InvalidInputError, VinePlanError
from vine_plan.units import DEG, KPA, MM

Result = tuple[dict, int]


def _robot(args):
    from vine_plan.robot import default_robot, load_robot

    return load_robot(args.robot) if getattr(args, "robot", None) else default_robot()


def _start_state(robot, args):
    """The start state from ``--from-tip-mm`` / ``--from-zeta-mm`` (default: home), checked."""
    from vine_plan.models.kinematics import TipState, validate_tip

    home = TipState.home(robot)
    tip = home.tip_m if getattr(args, "from_tip_mm", None) is None else np.array(args.from_tip_mm) * MM
    zeta = home.zeta_m if getattr(args, "from_zeta_mm", None) is None else args.from_zeta_mm * MM
    return TipState(validate_tip(tip, "--from-tip-mm"), float(zeta))


def _axes(values, digits=None) -> dict:
    from vine_plan.robot.spec import AXES

    if digits is None:
        return {a: int(v) for a, v in zip(AXES, values, strict=True)}
    return {a: round(float(v), digits) for a, v in zip(AXES, values, strict=True)}


def _progress(args, total: int, unit: str, desc: str):
    """A progress bar on a terminal (never with --json); None otherwise."""
    if args.json or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, leave=False)


def _check_outputs(args, figure_key: str = "plot", plan_key: str | None = "output") -> None:
    """Refuse output paths that cannot be written before any work is done."""
    from vine_plan.viz import check_figure_path

    if getattr(args, figure_key, None):
        check_figure_path(getattr(args, figure_key))
    out = getattr(args, plan_key, None) if plan_key else None
    if out:
        from vine_plan.io import check_folder

        check_folder(out)


def _figure(fig_fn, path: str) -> str:
    from vine_plan.viz import save_figure

    save_figure(fig_fn(), path)
    return path


# --------------------------------------------------------------------------------------
# Robot and kinematics.


def robot_show(args) -> Result:
    """The resolved robot description, with the source of every value."""
    return _robot(args).to_dict(), 0


def robot_check(args) -> Result:
    """Validate a robot file."""
    from vine_plan.exec.canopen.profile import drive_profile
    from vine_plan.robot import load_robot

    robot = load_robot(args.file)
    try:
        drive_profile(robot.canopen.drive)  # the drives' profile must be known (it is chosen at run time)
    except InvalidInputError as e:
        raise InvalidInputError(f"{args.file}: {e}") from None
    return {"file": args.file, "valid": True, "name": robot.name, "hash": robot.hash}, 0


def _raise_if_infeasible(robot, state, what: str) -> None:
    from vine_plan.models.membrane import state_violations

    reasons = state_violations(robot, state)
    if reasons:
        raise InfeasibleError(f"{what} is infeasible: " + "; ".join(reasons), tuple(reasons))


def ik(args) -> Result:
    """Axis travel and encoder counts from a start state to a target."""
    from vine_plan.models.kinematics import TipState, validate_tip
    from vine_plan.models.modes import move_to

    robot = _robot(args)
    start = _start_state(robot, args)
    tip = validate_tip(np.array(args.tip_mm) * MM, "--tip-mm")
    zeta = start.zeta_m if args.zeta_mm is None else args.zeta_mm * MM
    target = TipState(tip, zeta)
    _raise_if_infeasible(robot, start, "the start state")
    _raise_if_infeasible(robot, target, "the target")
    move = move_to(robot, start, target, "ik")
    return {
        "robot": robot.name,
        "robot_hash": robot.hash,
        "from_tip_mm": (start.tip_m / MM).round(9).tolist(),
        "from_zeta_mm": round(start.zeta_m / MM, 9),
        "tip_mm": (tip / MM).round(9).tolist(),
        "zeta_mm": round(zeta / MM, 9),
        "travel_mm": _axes(move.travel_m / MM, 9),
        "counts": _axes(move.counts),
    }, 0


def fk(args) -> Result:
    """Tip and membrane offset reached by measured travel."""
    from vine_plan.models.kinematics import forward_kinematics

    robot = _robot(args)
    start = _start_state(robot, args)
    res = forward_kinematics(robot, start, np.array(args.travel_mm) * MM)
    if not res.success:
        raise InfeasibleError(
            "forward kinematics did not converge for this travel (is it a travel this robot can make?)"
        )
    from vine_plan.models.kinematics import workspace_violations

    outside = workspace_violations(robot, res.state.tip_m)
    if outside:
        raise InfeasibleError(f"this travel leads outside the workspace: {'; '.join(outside)}", tuple(outside))
    return {
        "tip_mm": (res.state.tip_m / MM).round(9).tolist(),
        "zeta_mm": round(res.state.zeta_m / MM, 9),
        "residual_mm": res.residual_m / MM,
        "iterations": res.iterations,
    }, 0


def _finger_for(robot, name):
    """A finger design and its anchor offset: a robot finger set, a design name or a finger file."""
    from vine_plan.models.fingers import finger_of, load_finger
    from vine_plan.robot.spec import DEFAULT_ANCHOR_OFFSET_RAD

    sets = robot.tools_of("finger_set")
    if name is None:
        if not sets:
            raise InvalidInputError(f"robot {robot.name!r} has no finger set: pass --finger DESIGN")
        return finger_of(robot, sets[0].name), sets[0].anchor_offset_rad, sets[0].name
    if any(t.name == name for t in sets):
        return finger_of(robot, name), robot.tool(name).anchor_offset_rad, name
    try:
        return load_finger(name), DEFAULT_ANCHOR_OFFSET_RAD, None
    except InvalidInputError as e:
        names = ", ".join(t.name for t in sets)
        raise InvalidInputError(f"--finger {name!r}: not a finger set of robot {robot.name!r} ({names}) and {e}") from e


def maps(args) -> Result:
    """Bending, centerlines, workspaces and the max enclosable diameter over pressure x toroid angle."""
    from vine_plan.models.contact import FingerGeom
    from vine_plan.models.fingers import load_finger
    from vine_plan.models.grasp import enclosure_workspace, max_enclosable_radius, reachable_workspace
    from vine_plan.planning.grasp_seed import largest_enclosable_radius
    from vine_plan.robot.resources import builtin_finger_designs

    _check_outputs(args, "output", None)
    robot = _robot(args)
    design, offset, set_name = _finger_for(robot, args.finger)
    rt = robot.torus_radius_m
    fg = FingerGeom.of(design, offset, rt)
    pmax = design.max_pressure_pa / KPA
    if pmax / args.pressure_step_kpa > 10_000 or 180.0 / args.toroid_step_deg > 10_000:
        raise InvalidInputError("--pressure-step-kpa / --toroid-step-deg: at most 10000 grid steps per axis")
    pressures = np.arange(0.0, pmax + 1e-9, args.pressure_step_kpa) * KPA
    toroids = np.arange(0.0, 180.0 + 1e-9, args.toroid_step_deg) * DEG
    radius = max_enclosable_radius(design, fg, pressures[:, None], toroids[None, :])
    largest = largest_enclosable_radius(fg, float(design.bending(design.max_pressure_pa)))[0]
    diameter_mm = 2 * radius / MM
    best = [None if np.all(np.isnan(row)) else round(float(np.nanmax(row)), 3) for row in diameter_mm]
    coarse_p = np.arange(0.0, pmax + 1e-9, 10.0) * KPA
    coarse_t = np.arange(0.0, 180.0 + 1e-9, 5.0) * DEG
    reach = reachable_workspace(design, fg, coarse_p, coarse_t)
    encl = enclosure_workspace(design, fg, coarse_p, coarse_t)
    out = {
        "finger": {
            "name": design.name,
            "length_mm": round(design.length_m / MM, 6),
            "thickness_mm": round(design.thickness_m / MM, 6),
            "base_standoff_mm": round(design.standoff_m / MM, 6),
            "pleats": design.pleats,
            "estimate": design.estimate,
            "finger_set": set_name,
        },
        "anchor_offset_deg": round(offset / DEG, 6),
        "pressure_kpa": np.round(pressures / KPA, 6).tolist(),
        "toroid_deg": np.round(toroids / DEG, 6).tolist(),
        "max_diameter_mm": [[None if np.isnan(v) else round(float(v), 3) for v in row] for row in diameter_mm],
        "bending_deg": np.round(design.bending(pressures) / DEG, 6).tolist(),
        "best_diameter_mm": best,
        "largest_diameter_mm": round(2 * largest / MM, 3),
        "reachable_area_mm2": round(reach.area / MM**2, 1),
        "enclosure_area_mm2": round(encl.area / MM**2, 1),
        "figure": None,
    }
    if args.output:
        from vine_plan.viz import maps_figure

        designs = [load_finger(n) for n in builtin_finger_designs()]
        if design.name not in builtin_finger_designs():
            designs.append(design)
        out["figure"] = _figure(
            lambda: maps_figure(design, designs, rt, offset, pressures, toroids, 2 * radius, reach, encl), args.output
        )
    return out, 0


def calibrate_finger(args) -> Result:
    """Fit a monotone finger model to measured samples and write a finger file."""
    from vine_plan.calibrate import calibrate_finger as fit
    from vine_plan.io import atomic_write_text

    name = args.name or Path(args.output).stem
    design = fit(
        args.samples, name, args.length_mm, args.pleats, args.knot_step_kpa, args.thickness_mm, args.standoff_mm
    )
    atomic_write_text(args.output, design.to_toml())
    return {
        "name": name,
        "output": args.output,
        "length_mm": args.length_mm,
        "pleats": args.pleats,
        **design.fit_residual,
    }, 0


def preposition(args) -> Result:
    """Where to place a tool before entering an opening by eversion alone."""
    from vine_plan.planning.delivery import preposition as plan_preposition

    robot = _robot(args)
    d = plan_preposition(robot, args.tool, args.growth_mm * MM, _start_state(robot, args))
    if not d["feasible"]:
        raise InfeasibleError("pre-positioning is infeasible: " + "; ".join(d["reasons"]), tuple(d["reasons"]))
    return {"tool": args.tool, **d}, 0


# --------------------------------------------------------------------------------------
# Planning.


def grasp(args) -> Result:
    """Plan a grasp of an object and write the plan file; infeasible is exit 3 with the table."""
    from vine_plan.models.kinematics import TipState, validate_tip
    from vine_plan.models.objects import load_object
    from vine_plan.planning.grasp import plan_grasp

    _check_outputs(args)
    robot = _robot(args)
    obj = load_object(args.object)
    start = TipState.home(robot)
    if args.from_tip_mm is not None:
        start = TipState(validate_tip(np.array(args.from_tip_mm) * MM, "--from-tip-mm"), start.zeta_m)
    result = plan_grasp(
        robot,
        obj,
        start,
        all_candidates=args.all_candidates,
        prefer=args.prefer,
        min_margin_n=args.min_margin_n,
        prechecks=not args.no_prechecks,
    )
    s = result.summary()
    s["plan_file"] = s["figure"] = None
    if not result.feasible:
        s.update(error=f"infeasible: {result.why}", reasons=[c["reason"] for c in s["candidates"] if c["reason"]])
        return s, InfeasibleError.exit_code
    if args.output:
        s["plan_file"] = str(result.plan.save(args.output))
    if args.plot:
        from vine_plan.viz import grasp_figure

        s["figure"] = _figure(lambda: grasp_figure(robot, result), args.plot)
    return s, 0


def task(args) -> Result:
    """Plan a task file into one plan."""
    from vine_plan.planning.task_file import load_and_plan_task
    from vine_plan.robot import load_robot

    _check_outputs(args)
    robot, res = load_and_plan_task(args.task, load_robot(args.robot) if args.robot else None)
    d = {
        "task": res.name,
        "robot": robot.name,
        "duration_s": round(res.plan.duration_s, 3),
        "segments": len(res.plan.segments),
        "steps": res.steps,
        "plan_file": None,
        "figure": None,
    }
    if args.output:
        d["plan_file"] = str(res.plan.save(args.output))
    if args.plot:
        from vine_plan.view.sources import task_source
        from vine_plan.viz import plan_figure

        src = task_source(robot, res, args.task)
        d["figure"] = _figure(lambda: plan_figure(robot, res.plan, f"task {res.name}", src), args.plot)
    return d, 0


def deliver(args) -> Result:
    """Schedule payload deliveries and write the plan."""
    from vine_plan.planning.delivery import load_delivery, schedule

    _check_outputs(args)
    robot = _robot(args)
    prob = load_delivery(args.problem, robot)
    order = None
    if args.order is not None:
        order = [o.strip() for o in args.order.split(",")]
        if not all(order):
            raise InvalidInputError(f"--order = {args.order!r}: give the payload names in order, e.g. --order A,B")
    sched = schedule(robot, prob, order)
    d = {k: (float(v) if isinstance(v, np.floating) else v) for k, v in sched.to_dict(prob).items()}
    d.update(name=prob.name, payloads=len(prob.payloads), targets=len(prob.targets), plan_file=None, figure=None)
    if args.output:
        d["plan_file"] = str(sched.plan.save(args.output))
    if args.plot:
        from vine_plan.viz import delivery_figure

        d["figure"] = _figure(lambda: delivery_figure(robot, prob, sched), args.plot)
    return d, 0


# --------------------------------------------------------------------------------------
# Execution.


def _parse_inject(items) -> list:
    from vine_plan.exec.result import Drill

    return [Drill.parse(item) for item in items or []]


def run(args) -> Result:
    """Run a plan on a backend; a run that does not succeed is exit 4 with its summary."""
    from vine_plan.exec.session import RunOptions, run_plan
    from vine_plan.plan import load_plan

    robot = _robot(args)
    plan = load_plan(args.plan, robot)  # validated before any backend is opened
    opts = RunOptions(
        backend=args.backend,
        interface=args.interface,
        channel=args.channel,
        bitrate=args.bitrate,
        simulate_drives=args.simulate_drives,
        log=args.log,
        state=args.state,
        resume=args.resume,
        closed_loop=args.closed_loop,
        injections=tuple(_parse_inject(args.inject)),
        pressure_policy=args.pressure_policy,
        seed=args.seed,
        drift_scale=args.drift_scale,
        fast=args.fast,
        drive_mode=args.drive_mode,
        buffer_depth_ms=args.buffer_depth_ms,
        confirm_home=args.confirm_home,
        power_cycled=args.power_cycled,
        sync_budget=args.sync_budget,
        realtime=None if not args.no_realtime else False,
    )
    bar = _progress(args, len(plan.motor_counts), "tick", f"run ({args.backend})")
    try:
        s = run_plan(robot, plan, opts, on_tick=(lambda k, n: bar.update(k + 1 - bar.n)) if bar else None)
    except VinePlanError:
        raise
    except Exception as e:  # the executor quick-stopped, saved the state and logged before re-raising
        error = f"run aborted by an internal error ({type(e).__name__}: {e}); the drives were stopped"
        res = getattr(e, "run_result", None)
        if res is None:
            raise ExecutionError(error) from e
        return {**res.summary(), "backend": args.backend, "succeeded": False, "error": error}, ExecutionError.exit_code
    finally:
        if bar is not None:
            bar.close()
    if not s["succeeded"]:
        s["error"] = f"run {s['status']}: {s['reason']}"
        return s, ExecutionError.exit_code
    return s, 0


def sim_drives(args) -> Result:
    """Simulated drives on the bus until SIGINT/SIGTERM (or ``--duration``); SIGHUP power-cycles them."""
    import logging
    import signal
    import threading
    import time

    from vine_plan.exec.backends import _twin_config
    from vine_plan.exec.sim.bus import SimulatedDrives
    from vine_plan.exec.sim.serve import serve
    from vine_plan.plan import load_plan

    robot = _robot(args)
    plan = load_plan(args.plan, robot)
    logging.getLogger("can").addHandler(logging.NullHandler())  # a failed open is reported below, in one line
    if args.duration is not None and args.duration <= 0:
        raise InvalidInputError(f"--duration {args.duration!r}: must be a positive number of seconds")
    if not 0.0 <= args.drift_scale <= 10.0:
        raise InvalidInputError(f"--drift-scale {args.drift_scale!r}: must be from 0 to 10")
    try:
        drives = SimulatedDrives(
            robot,
            plan.start.state,
            plan.motor_counts[0],
            dict(plan.start_pressure_pa),
            _twin_config(args),
            interface=args.interface,
            channel=args.channel,
            bitrate=args.bitrate,
            power_cycled=args.power_cycled,
        )
    except Exception as e:  # python-can raises many types for an interface it cannot open
        raise InvalidInputError(
            f"cannot open CAN interface {args.interface!r} channel {args.channel!r}: {' '.join(str(e).split())}"
        ) from e
    stop, cycle = threading.Event(), threading.Event()
    why = {"stopped_by": "duration"}

    def on_stop(signum, frame):
        why["stopped_by"] = signal.Signals(signum).name
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_stop)
    signal.signal(signal.SIGHUP, lambda signum, frame: cycle.set())
    if args.duration is not None:
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    t0 = time.monotonic()
    print(
        f"simulated drives of {robot.name} on {args.interface} {args.channel} (pid {os.getpid()}; "
        "SIGHUP power-cycles them, Ctrl-C stops)",
        file=sys.stderr,
        flush=True,
    )
    out = serve(drives, robot, stop, cycle, args.status)
    return {**out, **why, "interface": args.interface, "channel": args.channel,
            "served_s": round(time.monotonic() - t0, 1)}, 0  # fmt: skip


def log_plot(args) -> Result:
    """Plot a run log."""
    from vine_plan.exec.telemetry import read_log
    from vine_plan.viz import run_figure

    _check_outputs(args, "output", None)
    records = read_log(args.file)
    robot = _robot(args)
    fig = _figure(lambda: run_figure(records, robot), args.output)
    return {"log": args.file, "records": len(records), "figure": fig}, 0
