"""run_plan: the run assembled from options (backend, clock, resume, executor, clean-up) and its summary."""

import math
import uuid

import pytest

from vine_plan.errors import InvalidInputError
from vine_plan.exec.result import Drill, RunResult, RunStatus
from vine_plan.exec.session import RunOptions, run_plan
from vine_plan.exec.state import load_state
from vine_plan.exec.telemetry import read_log
from vine_plan.robot.spec import AXES

RESULT_KEYS = set(RunResult(RunStatus.SUCCEEDED).summary())


def test_dry_run_reports_frames_and_steps(robot, short_plan):
    """On the dry-run backend the summary is the result's plus the backend, the frames that would be
    sent, the largest step per axis and ``succeeded``."""
    s = run_plan(robot, short_plan, RunOptions(backend="dry-run"))
    assert set(s) == RESULT_KEYS | {"backend", "frames", "largest_step_counts", "succeeded"}
    assert s["status"] == "succeeded" and s["succeeded"] is True and s["backend"] == "dry-run"
    n = len(short_plan.motor_counts)
    assert s["frames"] == {"rpdo": 5 * n, "sync": n, "io_rpdo": s["frames"]["io_rpdo"]} and s["frames"]["io_rpdo"] > 0
    assert list(s["largest_step_counts"]) == list(AXES) and max(s["largest_step_counts"].values()) > 0


def test_sim_runs_to_success_and_reports_progress(robot, short_plan, tmp_path):
    """On the twin in virtual time the plan succeeds; on_tick sees every setpoint of n; the log is
    closed complete and the state saved."""
    ticks = []
    options = RunOptions(backend="sim", fast=True, log=tmp_path / "r.jsonl", state=tmp_path / "s.json")
    s = run_plan(robot, short_plan, options, on_tick=lambda k, n: ticks.append((k, n)))
    assert s["succeeded"] and s["status"] == "succeeded" and s["backend"] == "sim"
    assert set(s) == RESULT_KEYS | {"backend", "succeeded"}
    n = len(short_plan.motor_counts)
    assert ticks[-1] == (n - 1, n) and all(t[1] == n for t in ticks)
    assert read_log(tmp_path / "r.jsonl")[-1] == {"type": "summary", **{k: s[k] for k in RESULT_KEYS}}
    assert load_state(tmp_path / "s.json", robot)["completed_segments"] == len(short_plan.segments)


def test_injected_fault_then_resume_from_the_state_file(robot, short_plan, tmp_path):
    """A drilled drive fault ends the run unsucceeded with the state saved; a later run with resume
    re-times the rest from the saved positions and finishes the plan."""
    state = tmp_path / "s.json"
    first = run_plan(
        robot, short_plan, RunOptions(fast=True, state=state, injections=[("drive-fault", 0.5)], drift_scale=0.0)
    )
    assert first["status"] == "aborted_by_drive_fault" and first["succeeded"] is False
    saved = load_state(state, robot)
    assert saved["status"] == "aborted_by_drive_fault" and saved["completed_segments"] < len(short_plan.segments)
    second = run_plan(robot, short_plan, RunOptions(fast=True, state=state, resume=True, drift_scale=0.0))
    assert second["succeeded"], second["reason"]
    assert second["planned_duration_s"] < short_plan.duration_s
    final = load_state(state, robot)  # progress of the original plan, however it was resumed
    assert final["completed_segments"] == len(short_plan.segments) and final["status"] == "succeeded"


def test_resume_of_a_finished_plan_is_refused(robot, short_plan, tmp_path):
    """Resuming from a state file whose segments are all done is refused, naming the file."""
    state = tmp_path / "s.json"
    assert run_plan(robot, short_plan, RunOptions(backend="dry-run", state=state))["succeeded"]
    with pytest.raises(InvalidInputError, match="the plan already finished"):
        run_plan(robot, short_plan, RunOptions(backend="dry-run", state=state, resume=True))


def test_canopen_with_simulated_drives(robot, short_plan):
    """On the CANopen backend with simulated drives on a virtual bus the plan succeeds (real time)."""
    options = RunOptions(
        backend="canopen",
        simulate_drives=True,
        channel=f"vp-{uuid.uuid4().hex[:8]}",
        drift_scale=0.0,
        confirm_home=True,
    )
    s = run_plan(robot, short_plan, options)
    assert s["succeeded"], s["reason"]
    assert s["backend"] == "canopen"


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (RunOptions(backend="dry-run", injections=[("drive-fault", 1.0)]), "--inject needs --backend sim"),
        (RunOptions(backend="canopen", injections=[("drive-fault", 1.0)]), "--inject on real hardware is refused"),
        (RunOptions(resume=True), "--resume needs --state FILE"),
        (RunOptions(backend="serial"), "backend 'serial': must be one of"),
        (RunOptions(pressure_policy="drop"), "pressure policy 'drop': must be one of"),
        (RunOptions(injections=[("meteor", 1.0)]), "fault must be one of"),
        (RunOptions(injections=[("drive-fault", -1.0)]), "finite number >= 0"),
        (RunOptions(injections=[("drive-fault", float("nan"))]), "finite number >= 0"),
        (RunOptions(backend="canopen", simulate_drives=True), "no state file to home the drives from"),
        (RunOptions(backend="canopen", drive_mode="velocity"), "drive mode 'velocity': must be one of"),
        (RunOptions(backend="canopen", buffer_depth_ms=5000.0), "--buffer-depth-ms 5000.0: must be from 150"),
        (RunOptions(backend="canopen", buffer_depth_ms=90.0), "--buffer-depth-ms 90.0: must be from 150"),
        (RunOptions(backend="sim", drive_mode="position"), "--drive-mode applies to --backend canopen only"),
        (RunOptions(backend="sim", buffer_depth_ms=500.0), "--buffer-depth-ms applies to"),
        (RunOptions(backend="canopen", sync_budget=9), "--sync-budget applies to"),
        (RunOptions(injections=[("drive-fault", 1000.0)]), "after the end of the plan to run"),
        (RunOptions(backend="sim", power_cycled=True), "--power-cycled needs --backend canopen --simulate-drives"),
        (RunOptions(backend="canopen", closed_loop=True), "--closed-loop needs --drive-mode position"),
        (RunOptions(injections=[Drill("host-stall", 1.0, 0.0)]), "host-stall@SECONDS:MS with MS from 1 to 10000"),
        (RunOptions(injections=[Drill("host-stall", 1.0, math.nan)]), "host-stall@SECONDS:MS with MS from 1 to 10000"),
        (RunOptions(injections=[("host-stall", 1.0)]), "host-stall@SECONDS:MS with MS from 1 to 10000"),
    ],
    ids=[
        "inject-dry-run",
        "inject-hardware",
        "resume-no-state",
        "backend",
        "policy",
        "fault",
        "time",
        "nan-time",
        "no-home",
        "drive-mode",
        "buffer-depth",
        "buffer-depth-low",
        "mode-on-sim",
        "depth-on-sim",
        "budget-in-ipm",
        "inject-after-end",
        "power-cycle-sim",
        "closed-loop-ipm",
        "stall-zero",
        "stall-nan",
        "stall-missing",
    ],
)
def test_option_errors(robot, short_plan, options, message):
    """Options that cannot run together are refused with one InvalidInputError line before anything starts."""
    with pytest.raises(InvalidInputError, match=message) as e:
        run_plan(robot, short_plan, options)
    assert "\n" not in str(e.value)


def test_resume_without_a_state_file_on_disk_is_refused(robot, short_plan, tmp_path):
    """Resuming from a state path where no file exists is refused, naming the path."""
    with pytest.raises(InvalidInputError, match="no state file to resume from"):
        run_plan(robot, short_plan, RunOptions(state=tmp_path / "absent.json", resume=True))


def test_injections_that_are_not_pairs_are_refused():
    """RunOptions refuses injections that are neither drills nor (fault, seconds) pairs, and stores
    them as a tuple of drills."""
    with pytest.raises(InvalidInputError, match="must be drills or \\(fault, seconds\\) pairs"):
        RunOptions(injections=[("drive-fault", "soon")])
    assert RunOptions(injections=[["drive-fault", 2]]).injections == (Drill("drive-fault", 2.0),)


@pytest.mark.parametrize(
    ("item", "drill"),
    [
        ("drive-fault@2.5", Drill("drive-fault", 2.5)),
        ("host-stall@0.8:200", Drill("host-stall", 0.8, 200.0)),
        ("operator-stop@0", Drill("operator-stop", 0.0)),
    ],
)
def test_a_drill_is_parsed_into_its_fields(item, drill):
    """--inject FAULT@SECONDS[:MS] becomes a structured drill: the stall's length is a field, not
    part of the fault's name."""
    assert Drill.parse(item) == drill


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("meteor@1", "fault must be one of"),
        ("drive-fault@soon", "give the time as FAULT@SECONDS"),
        ("drive-fault@-1", "finite number from 0 to 1e6"),
        ("host-stall@1", "host-stall@SECONDS:MS with MS from 1 to 10000"),
        ("host-stall@1:abc", "host-stall@SECONDS:MS with MS from 1 to 10000"),
        ("host-stall@1:20000", "host-stall@SECONDS:MS with MS from 1 to 10000"),
    ],
)
def test_a_bad_drill_is_one_line_naming_it(item, message):
    with pytest.raises(InvalidInputError, match=message.replace("(", "\\(")):
        Drill.parse(item)
