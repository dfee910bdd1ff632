"""The ``vine-plan`` argument parser: one sub-command per job, shared options from parent parsers."""

from __future__ import annotations

import argparse
import math

from vine_plan.exec.backends import BACKENDS
from vine_plan.exec.config import PRESSURE_POLICIES
from vine_plan.exec.result import FAULTS


class UsageError(Exception):
    """A command line argparse refused; ``message`` is one line."""


class Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (exit code 2, reported by ``main``), not a usage block."""

    def error(self, message: str):
        """Raise instead of printing the usage block and exiting."""
        raise UsageError(f"{self.prog}: {message} (see --help)")


def finite(text: str) -> float:
    """An argument that must be a finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def positive(text: str) -> float:
    """An argument that must be a finite number > 0."""
    v = finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return v


def nonnegative(text: str) -> float:
    """A finite number >= 0 (argparse type)."""
    v = finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return v


def fraction(text: str) -> float:
    """A share from 0 to 0.2 (argparse type: the robust fraction of a scan's points)."""
    v = nonnegative(text)
    if v > 0.2:
        raise argparse.ArgumentTypeError(f"{text!r} must be from 0 to 0.2")
    return v


def count(lo: int, hi: int):
    """An integer argument within [lo, hi]."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text!r} must be from {lo} to {hi}")
        return v

    return parse


def _parents() -> dict[str, argparse.ArgumentParser]:
    """The shared options, each a parent parser."""
    robot = argparse.ArgumentParser(add_help=False)
    robot.add_argument("--robot", metavar="FILE", help="robot description (default: the embedded prototype)")
    js = argparse.ArgumentParser(add_help=False)
    js.add_argument("--json", action="store_true", help="print one JSON object for scripts (on failure too)")
    start = argparse.ArgumentParser(add_help=False)
    start.add_argument(
        "--from-tip-mm", nargs=3, type=finite, metavar=("X", "Y", "Z"), help="start tip position [mm] (default: home)"
    )
    start.add_argument(
        "--from-zeta-mm",
        type=finite,
        metavar="Z",
        help="start membrane offset of the reference mark [mm] (default: home)",
    )
    engine = argparse.ArgumentParser(add_help=False)
    engine.add_argument("--engine", choices=("local", "ray"), default="local", help="process pool or Ray")
    engine.add_argument("--workers", type=count(1, 1024), default=None, help="worker processes (default 1; bench 2)")
    engine.add_argument("--address", help="Ray cluster to join (default: start a local one)")
    engine.add_argument("--csv", metavar="FILE", help="also write the results table as CSV")
    plot = argparse.ArgumentParser(add_help=False)
    plot.add_argument("--plot", metavar="PNG", help="draw a figure here")
    out = argparse.ArgumentParser(add_help=False)
    out.add_argument("-o", "--output", metavar="PLAN.json", help="write the plan file here")
    return {"robot": robot, "json": js, "start": start, "engine": engine, "plot": plot, "output": out}


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (exposed for tests and docs). Each sub-command's ``func`` is the
    name of its command in :mod:`vine_plan.cli.commands`, or ``module.name`` for a command in
    another module of :mod:`vine_plan.cli`; its text is ``name`` in :mod:`vine_plan.cli.render`."""
    pp = _parents()
    p = Parser(prog="vine-plan", description="Plan and execute manipulation for wall-retraction vine robots.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)

    def add(parent_sub, name, func, help_, *parents):
        sp = parent_sub.add_parser(name, help=help_, parents=[pp[k] for k in parents])
        sp.set_defaults(func=func)
        return sp

    robot = sub.add_parser("robot", help="show or check a robot description")
    rsub = robot.add_subparsers(dest="robot_command", required=True, parser_class=Parser)
    add(rsub, "show", "robot_show", "print the resolved description with the source of every value", "robot", "json")
    check = add(rsub, "check", "robot_check", "validate a robot file", "json")
    check.add_argument("file")

    ik = add(sub, "ik", "ik", "inverse kinematics: travel and counts to a target", "start", "robot", "json")
    ik.add_argument("--tip-mm", nargs=3, type=finite, required=True, metavar=("X", "Y", "Z"), help="target tip [mm]")
    ik.add_argument("--zeta-mm", type=finite, metavar="Z", help="target membrane offset [mm] (default: unchanged)")

    fk = add(sub, "fk", "fk", "forward kinematics from measured travel", "start", "robot", "json")
    fk.add_argument(
        "--travel-mm", nargs=5, type=finite, required=True, metavar=("T", "W1", "W2", "W3", "W4"), help="travel [mm]"
    )

    maps = add(sub, "maps", "maps", "finger and grasp maps (bending, workspaces, max diameter)", "robot", "json")
    maps.add_argument("--finger", metavar="NAME", help="finger set of the robot, design name or finger file")
    maps.add_argument("-o", "--output", metavar="PNG", help="write the figure here")
    maps.add_argument("--pressure-step-kpa", type=positive, default=1.0, help="grid step in pressure (default 1)")
    maps.add_argument("--toroid-step-deg", type=positive, default=1.0, help="grid step in toroid angle (default 1)")

    gr = add(sub, "grasp", "grasp", "plan a grasp of an object into a plan file", "robot", "output", "plot", "json")
    gr.add_argument("object", help="object file (TOML)")
    gr.add_argument("--from-tip-mm", nargs=3, type=finite, metavar=("X", "Y", "Z"), help="start tip (default home)")
    gr.add_argument(
        "--all-candidates",
        action="store_true",
        help="decide every candidate (default: a grasp whose certified margin keeps it from being the choice or "
        "the runner-up is left unchecked, its plan not timed)",
    )
    gr.add_argument(
        "--prefer",
        choices=("margin", "time"),
        default="margin",
        help="rank by certified force margin (default; within 10%% of the best, the shorter plan wins) or by "
        "plan duration among grasps holding at least --min-margin-n",
    )
    gr.add_argument(
        "--min-margin-n",
        type=nonnegative,
        default=None,
        help="with --prefer time: the least margin a grasp must hold [N] (default: half the object's weight)",
    )
    gr.add_argument(
        "--no-prechecks",
        action="store_true",
        help="send every candidate through the NLP (no necessary-condition refusals)",
    )

    run = add(sub, "run", "run", "run a plan on the digital twin, the drives over CANopen, or dry", "robot", "json")
    run.add_argument("plan", help="plan file (JSON)")
    run.add_argument("--backend", choices=tuple(BACKENDS), default="sim")
    run.add_argument("--interface", default="virtual", help="python-can interface (socketcan, pcan, kvaser, virtual)")
    run.add_argument("--channel", default="vine_plan", help="python-can channel")
    run.add_argument("--bitrate", type=count(10_000, 1_000_000), default=1_000_000)
    run.add_argument("--simulate-drives", action="store_true", help="simulated drives and I/O node on the bus")
    run.add_argument(
        "--drive-mode",
        default=None,
        help="canopen: a mode of the robot's drive profile (default: its own); EPOS2: ipm (interpolated "
        "position mode, PVT; the default) or position (one setpoint per SYNC)",
    )
    run.add_argument(
        "--buffer-depth-ms",
        type=finite,
        default=300.0,
        help="canopen IPM: motion kept in the drives' buffers ahead of time (default 300 ms)",
    )
    run.add_argument(
        "--confirm-home",
        action="store_true",
        help="canopen without a state file: the robot stands at the plan's start; home the drives there",
    )
    run.add_argument(
        "--power-cycled", action="store_true", help="simulated drives start as after a power cycle (positions 0)"
    )
    run.add_argument(
        "--sync-budget",
        type=count(0, 1_000_000),
        default=2,
        help="canopen position mode: SYNC periods a run may miss before it aborts (default 2)",
    )
    run.add_argument("--no-realtime", action="store_true", help="canopen: stream without real-time priority")
    run.add_argument("--log", metavar="FILE", help="telemetry, JSON Lines")
    run.add_argument("--state", metavar="FILE", help="robot state file, saved after each segment")
    run.add_argument("--resume", action="store_true", help="continue from the state file's measured positions")
    run.add_argument("--closed-loop", action="store_true", help="correct the tip at segment ends from the tracker")
    run.add_argument(
        "--inject",
        action="append",
        metavar="FAULT@SECONDS",
        help=f"drill: one of {', '.join(FAULTS)} (host-stall@SECONDS:MS freezes the loop for MS ms)",
    )
    run.add_argument("--pressure-policy", choices=PRESSURE_POLICIES, default="hold", help="pressures after an abort")
    run.add_argument("--seed", type=count(0, 2**32 - 1), default=0, help="twin: drift seed")
    run.add_argument("--drift-scale", type=finite, default=1.0, help="twin: scale of the calibrated drift (0: ideal)")
    run.add_argument("--fast", action="store_true", help="twin: run in virtual time instead of real time")

    sd = add(
        sub,
        "sim-drives",
        "sim_drives",
        "simulated drives in their own process on a bus that crosses processes (they outlive a killed host)",
        "robot",
        "json",
    )
    sd.add_argument("plan", help="plan file (JSON): the twin stands at its start")
    sd.add_argument("--interface", default="udp_multicast", help="python-can interface (default udp_multicast)")
    sd.add_argument(
        "--channel",
        default="239.74.163.2:43113",
        help="python-can channel; udp_multicast: GROUP:PORT (one bus per port)",
    )
    sd.add_argument("--bitrate", type=count(10_000, 1_000_000), default=1_000_000)
    sd.add_argument("--power-cycled", action="store_true", help="the drives start as after a power cycle (positions 0)")
    sd.add_argument("--seed", type=count(0, 2**32 - 1), default=0, help="twin: drift seed")
    sd.add_argument("--drift-scale", type=finite, default=1.0, help="twin: scale of the calibrated drift (0: ideal)")
    sd.add_argument("--status", metavar="FILE", help="write the drives' positions and the twin's truth here (JSON)")
    sd.add_argument("--duration", type=finite, default=None, help="stop after this many seconds (default: a signal)")

    lg = sub.add_parser("log", help="run logs")
    lsub = lg.add_subparsers(dest="log_command", required=True, parser_class=Parser)
    lp = add(lsub, "plot", "log_plot", "plot a run log", "robot", "json")
    lp.add_argument("file")
    lp.add_argument("-o", "--output", required=True, metavar="PNG")

    dv = add(
        sub, "deliver", "deliver", "schedule payload deliveries into a plan file", "robot", "output", "plot", "json"
    )
    dv.add_argument("problem", help="delivery problem file (TOML)")
    dv.add_argument("--order", metavar="A,B,...", help="evaluate this delivery order instead of optimizing")

    bn = add(
        sub,
        "bench",
        "suite_commands.bench",
        "run the benchmark problem suite against its expectations",
        "robot",
        "engine",
        "json",
    )
    bn.add_argument("path", nargs="?", default="problems", help="suite folder, glob or file (default: problems)")
    bn.add_argument("--update-readme", metavar="README", help="rewrite the README's results section")

    tk = add(
        sub, "task", "task", "plan a task (a sequence of steps) into one plan file", "robot", "output", "plot", "json"
    )
    tk.add_argument("task", help="task file (TOML)")

    pre = add(sub, "preposition", "preposition", "where to place a tool before growing through an opening",
              "start", "robot", "json")  # fmt: skip
    pre.add_argument("--tool", required=True)
    pre.add_argument("--growth-mm", type=finite, required=True, help="eversion growth after entry [mm]")

    bt = add(
        sub,
        "batch",
        "suite_commands.batch",
        "plan many problem files on a local pool or on Ray",
        "robot",
        "engine",
        "json",
    )
    bt.add_argument("path", help="folder, glob or file")

    ob = sub.add_parser("object", help="object files from real surfaces")
    obsub = ob.add_subparsers(dest="object_command", required=True, parser_class=Parser)
    of = add(obsub, "fit", "object_commands.object_fit", "fit the object solid to a mesh or a point cloud", "json")
    of.add_argument("file", help="mesh (STL, OBJ, PLY, OFF, GLB) or points (PLY, .npy, CSV: x y z)")
    of.add_argument("-o", "--output", required=True, metavar="OBJECT.toml", help="write the object file here")
    of.add_argument("--units", choices=("mm", "m"), default="mm", help="the file's length unit (default mm)")
    of.add_argument("--mass-g", type=positive, help="the object's mass [g]")
    of.add_argument("--density", type=positive, metavar="KG_M3", help="density [kg/m^3] (a closed mesh: its volume)")
    of.add_argument("--friction", type=positive, help="friction with the fingertips (default 0.5, assumed)")
    of.add_argument("--robust-fraction", type=fraction, default=0.0,
                    help="share of a scan's points the fit may leave outside (noise), 0-0.2 (default 0)")  # fmt: skip
    of.add_argument("--tolerance-mm", type=positive, default=2.0, help="largest RMS residual accepted [mm]")
    of.add_argument("--origin-mm", type=finite, nargs=3, metavar=("X", "Y", "Z"),
                    help="where the file's origin is in the robot's base frame [mm] (default 0 0 0)")  # fmt: skip

    ca = sub.add_parser("cache", help="the on-disk cache of built solvers, maps and curves")
    casub = ca.add_subparsers(dest="cache_command", required=True, parser_class=Parser)
    add(casub, "info", "cache_commands.cache_info", "where the cache is, its entries and their sizes", "json")
    add(casub, "clear", "cache_commands.cache_clear", "remove every entry", "json")
    fill = add(
        casub,
        "fill",
        "cache_commands.cache_fill",
        "build a robot's grasp solvers and maps into the cache now",
        "robot",
        "json",
    )
    fill.add_argument(
        "--no-compile", action="store_true", help="keep the solvers serialized (default: compile them to C with cc)"
    )

    vw = add(sub, "view", "view_commands.view", "3D viewer of a plan, task or run log, in the browser", "robot", "json")
    vw.add_argument("source", help="plan (JSON), task (TOML), run log (JSONL) or a recording (.viser)")
    vw.add_argument("--plan", metavar="FILE", help="a run log's plan, for its object")
    vw.add_argument("--screenshot", metavar="PNG", help="render one frame in a headless Chromium and exit")
    vw.add_argument("--at", type=finite, metavar="SECONDS", help="time of the screenshot (default: the end)")
    vw.add_argument("--record", metavar="FILE.viser", help="write the whole timeline as a replayable recording")
    vw.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    vw.add_argument("--port", type=count(1, 65535), help="port to serve on (default: a free one)")
    vw.add_argument("--duration", type=positive, metavar="SECONDS", help="serve this long, then exit")

    cal = sub.add_parser("calibrate", help="calibrate models from measurements")
    csub = cal.add_subparsers(dest="calibrate_command", required=True, parser_class=Parser)
    cf = add(csub, "finger", "calibrate_finger", "fit a monotone finger model to measured samples", "json")
    cf.add_argument("samples", help="CSV with pressure_kpa, angle_deg, force_n columns")
    cf.add_argument("-o", "--output", required=True, metavar="TOML", help="finger file to write")
    cf.add_argument("--name", help="design name (default: the output file's stem)")
    cf.add_argument("--length-mm", type=positive, default=120.0, help="finger length (default 120)")
    cf.add_argument("--pleats", type=count(1, 1000), default=12, help="pleat count (default 12)")
    cf.add_argument("--thickness-mm", type=positive, default=12.0, help="inflated finger diameter (default 12)")
    cf.add_argument("--standoff-mm", type=finite, default=0.0, help="straight base standoff (default 0)")
    cf.add_argument("--knot-step-kpa", type=positive, default=5.0, help="fit knot spacing (default 5)")
    return p
