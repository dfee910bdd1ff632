"""One run of a plan, assembled from options: backend, clock, resume, executor, clean-up.

:func:`run_plan` is what ``vine_plan run`` does once the robot and the plan are loaded: it
checks the options, resumes from the state file when asked, builds the backend (the digital
twin, a dry run, or the robot's drives over CANopen with optionally simulated drives on the
same bus; :mod:`vine_plan.exec.backends`), runs the executor, always releases the backend and
the log, and returns the run's summary. Printing (and the progress bar, through ``on_tick``) stays with the caller.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.exec.backend import Backend, DryRunBackend
from vine_plan.exec.backends import BACKENDS, build_backend
from vine_plan.exec.config import PRESSURE_POLICIES
from vine_plan.exec.executor import ExecConfig, Executor
from vine_plan.exec.result import Drill
from vine_plan.exec.resume import resume_from_drives, resume_from_state
from vine_plan.exec.state import load_state
from vine_plan.plan import Plan
from vine_plan.robot.spec import AXES, RobotSpec


@dataclass(frozen=True)
class RunOptions:
    """How to run a plan (the ``vine_plan run`` options)."""

    backend: str = "sim"
    """``sim`` (the digital twin), ``canopen`` (the robot's drives) or ``dry-run`` (:data:`BACKENDS`)."""
    interface: str = "virtual"
    """python-can interface (canopen)."""
    channel: str = "vine_plan"
    """python-can channel (canopen)."""
    bitrate: int = 1_000_000
    """CAN bitrate [bit/s] (canopen)."""
    simulate_drives: bool = False
    """Simulated drives (of the robot's profile) and I/O node on the bus (canopen)."""
    log: str | Path | None = None
    """Telemetry file (JSON Lines), or None."""
    state: str | Path | None = None
    """Robot state file, saved after each segment, or None."""
    resume: bool = False
    """Continue from the state file's measured positions."""
    closed_loop: bool = False
    """Correct the tip at segment ends from the tracker."""
    injections: Sequence[Drill] = ()
    """Drill faults (:class:`~vine_plan.exec.result.Drill`; a (fault, seconds) pair is taken as
    one); stored as a tuple."""
    pressure_policy: str = "hold"
    """``hold`` or ``vent`` the finger pressures after an abort."""
    seed: int = 0
    """Seed of the twin's membrane drift."""
    drift_scale: float = 1.0
    """Scale of the twin's calibrated membrane drift (0: an ideal robot)."""
    fast: bool = False
    """Run the twin in virtual time instead of real time."""
    drive_mode: str | None = None
    """canopen: a mode of the robot's drive profile (None: its default); EPOS2: ``ipm`` (interpolated
    position mode, PVT; the default) or ``position`` (one setpoint per SYNC)."""
    buffer_depth_ms: float = 300.0
    """canopen, a drive-timed mode (EPOS2 IPM): motion kept in the drives' buffers ahead of time [ms]."""
    confirm_home: bool = False
    """canopen without a state file: the operator confirms that the robot stands at the plan's start,
    where the drives are homed."""
    power_cycled: bool = False
    """Simulated drives start as after a power cycle (every position actual 0)."""
    sync_budget: int = 2
    """Position mode: SYNC periods a stream may miss before it aborts."""
    realtime: bool | None = None
    """Stream at real-time priority with memory locked (None: on for canopen, off otherwise)."""

    def __post_init__(self) -> None:
        try:
            injections = tuple(Drill.of(d) for d in self.injections)
        except (TypeError, ValueError, IndexError):
            raise InvalidInputError(
                f"injections = {self.injections!r}: must be drills or (fault, seconds) pairs"
            ) from None
        object.__setattr__(self, "injections", injections)


def check_options(options: RunOptions, robot: RobotSpec | None = None) -> None:
    """Refuse options that cannot run together (one :class:`InvalidInputError` line each); with
    ``robot``, the drive mode must be one of its drive profile's."""
    o = options
    if o.backend not in BACKENDS:
        raise InvalidInputError(f"backend {o.backend!r}: must be one of {', '.join(BACKENDS)}")
    if o.pressure_policy not in PRESSURE_POLICIES:
        raise InvalidInputError(f"pressure policy {o.pressure_policy!r}: must be one of {', '.join(PRESSURE_POLICIES)}")
    for drill in o.injections:
        drill.checked()
    if o.backend == "dry-run" and o.injections:
        raise InvalidInputError("--inject needs --backend sim or canopen --simulate-drives")
    drills = [d for d in o.injections if d.fault != "host-stall"]
    if o.backend == "canopen" and drills and not o.simulate_drives:
        raise InvalidInputError("--inject on real hardware is refused: add --simulate-drives for drills")
    if o.resume and not o.state:
        raise InvalidInputError("--resume needs --state FILE (where the last run stopped)")
    drive_timed = o.drive_mode in (None, "ipm")  # EPOS2's; the robot's profile decides below
    if robot is not None and o.backend == "canopen":
        from vine_plan.exec.canopen.profile import drive_profile

        profile = drive_profile(robot.canopen.drive)
        drive_timed = profile.drive_timed(profile.mode(o.drive_mode)[1])
    if not (math.isfinite(o.buffer_depth_ms) and 150 <= o.buffer_depth_ms <= 2000):
        raise InvalidInputError(
            f"--buffer-depth-ms {o.buffer_depth_ms!r}: must be from 150 (a PVT spacing of 100 ms and the "
            "buffer's warning margin) to 2000 [ms]"
        )
    defaults = RunOptions()
    if o.backend != "canopen" or not drive_timed:
        if o.buffer_depth_ms != defaults.buffer_depth_ms:
            raise InvalidInputError("--buffer-depth-ms applies to --backend canopen in a drive-timed mode (ipm) only")
    if o.backend != "canopen" and o.drive_mode != defaults.drive_mode:
        raise InvalidInputError("--drive-mode applies to --backend canopen only")
    if (o.backend != "canopen" or drive_timed) and o.sync_budget != defaults.sync_budget:
        raise InvalidInputError("--sync-budget applies to --backend canopen --drive-mode position only")
    if not (isinstance(o.sync_budget, int) and 0 <= o.sync_budget <= 1_000_000):
        raise InvalidInputError(f"--sync-budget {o.sync_budget!r}: must be an integer from 0 to 1000000 [periods]")
    if o.power_cycled and not (o.backend == "canopen" and o.simulate_drives):
        raise InvalidInputError("--power-cycled needs --backend canopen --simulate-drives")
    if o.closed_loop and o.backend == "canopen" and drive_timed:
        raise InvalidInputError(
            "--closed-loop needs --drive-mode position: in IPM the drives hold the next motion "
            "before a segment's end is measured"
        )


def homing(robot: RobotSpec, options: RunOptions, plan: Plan, counts0):
    """canopen: where the counts come from at bring-up (:class:`~vine_plan.exec.canopen.setup.Homing`).

    With a state file: drives that still hold the home reference it recorded were powered all along
    and keep their counts; others are homed to the file's counts (so counts mean the same membrane
    position after a power cycle), which the file gives only when it was saved at a standstill. Without
    one: the plan's start when the operator confirmed the robot stands there; else a one-line refusal
    (a powered-up EPOS2 reports 0 wherever the membrane is). None for other backends."""
    if options.backend != "canopen":
        return None
    from vine_plan.exec.canopen.setup import Homing

    state = load_state(options.state, robot) if options.state else None
    if state is not None:
        ref = state.get("homing", {}).get("reference_counts")
        return Homing(
            np.array([state["counts"][a] for a in AXES], dtype=np.int64),
            True,
            None if ref is None else np.array([ref[a] for a in AXES], dtype=np.int64),
            at_standstill=state["status"] != "running",
        )
    if options.confirm_home:
        return Homing(np.asarray(counts0, dtype=np.int64), False)
    raise InvalidInputError(
        "canopen: no state file to home the drives from; if the robot stands at the plan's start "
        f"({plan.start.describe()}) run with --confirm-home, "
        "else give --state FILE from the last run"
    )


def run_summary(result, backend: Backend) -> dict:
    """The run's JSON summary: the result's, the backend's name, what a dry run would send, and
    ``succeeded``."""
    s = result.summary()
    s["backend"] = backend.name
    if isinstance(backend, DryRunBackend):
        s["frames"] = dict(backend.frames)
        s["largest_step_counts"] = dict(zip(AXES, (int(v) for v in backend.max_step_counts), strict=True))
    s["succeeded"] = result.succeeded
    return s


def run_plan(
    robot: RobotSpec,
    plan: Plan,
    options: RunOptions,
    on_tick: Callable[[int, int], None] | None = None,
) -> dict:
    """Run ``plan`` as ``options`` say and return the summary (see :func:`run_summary`).

    With ``options.resume`` the rest of the plan after the state file's completed segments is
    re-timed from its saved positions (and the twin starts from the saved counts, tip and ζ);
    progress stays counted against the original plan. ``on_tick(k, n)`` is called after each streamed setpoint
    ``k`` of ``n``. The backend and the log are closed however the run ends.
    """
    check_options(options, robot)
    start = plan.start.state
    counts0 = plan.motor_counts[0]
    origin: dict = {}
    point = None
    full = plan
    if options.resume:  # the rest from where the state says; the twin starts there, not at the plan's start
        point = resume_from_state(robot, plan, options.state)
        plan, counts0, start = point.plan, point.counts, point.start
        origin = {"original_id": point.plan_id, "segment_offset": point.segment_offset}
    late = [d for d in options.injections if d.at_s > plan.duration_s]
    if late:
        raise InvalidInputError(
            f"injection {late[0].fault}@{late[0].at_s:g}: after the end of the plan to run "
            f"({plan.duration_s:.2f} s); it would never fire"
        )
    pressures = dict(plan.start_pressure_pa)
    home = homing(robot, options, plan, counts0)
    backend, clock = build_backend(robot, options, start, counts0, pressures, home)
    if point is not None and point.twin is not None:
        backend.restore_twin(point.twin)  # the same physical run goes on (a real robot has no twin)
    ex = None
    try:
        if point is not None and options.backend == "canopen":
            measured = backend.connect()
            if backend.kept_home:  # powered all along: their counts are newer than the state file's
                point = resume_from_drives(robot, full, options.state, measured)
                plan = point.plan
                origin = {"original_id": point.plan_id, "segment_offset": point.segment_offset}
        rt = options.realtime if options.realtime is not None else options.backend == "canopen"
        cfg = ExecConfig(
            closed_loop=options.closed_loop,
            pressure_policy=options.pressure_policy,
            realtime=rt,
            missed_sync_budget=options.sync_budget,
        )
        ex = Executor(robot, backend, cfg, clock=clock, log=options.log, state_path=options.state)
        ex.injections = list(options.injections)
        ex.on_tick = on_tick
        result = ex.run(plan, **origin)
    finally:
        backend.close()
        if ex is not None:
            ex.log.close()
    return run_summary(result, backend)
