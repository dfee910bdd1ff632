"""The executor on the digital twin (virtual time): success, faults, stops, resume, state, closed loop."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.exec.conftest import plan_start
from vine_plan.cli import main
from vine_plan.exec.backend import DryRunBackend, SimBackend, VirtualClock
from vine_plan.exec.executor import ExecConfig, Executor
from vine_plan.exec.result import RunStatus
from vine_plan.exec.state import load_state, save_state, state_counts, state_record
from vine_plan.exec.telemetry import read_log
from vine_plan.exec.twin import DriftModel, TwinConfig
from vine_plan.models.kinematics import TipState
from vine_plan.problems.kinematics import EXCURSION_MM, trajectory_plan, waypoint_error

FAULT_STATUS = {
    "drive-fault": RunStatus.ABORTED_BY_DRIVE_FAULT,
    "heartbeat-loss": RunStatus.ABORTED_BY_DRIVE_FAULT,
    "following-error": RunStatus.PATH_TOLERANCE_VIOLATED,
    "operator-stop": RunStatus.STOPPED_BY_OPERATOR,
}


def _sim(robot, plan, **kw):
    start, pressures = plan_start(plan)
    return SimBackend(robot, start, plan.motor_counts[0], pressures, TwinConfig(**kw))


def test_grasp_plan_runs_to_success_on_the_twin(robot, grasp_plan, tmp_path):
    """The planner's grasp runs to success; every segment end saves the state; the log is complete."""
    be = _sim(robot, grasp_plan)
    ex = Executor(robot, be, clock=VirtualClock(), log=tmp_path / "r.jsonl", state_path=tmp_path / "s.json")
    res = ex.run(grasp_plan)
    assert res.succeeded, res.reason
    assert res.final_tip_error_mm is not None and res.max_following_error_mm < 1.0
    recs = read_log(tmp_path / "r.jsonl")
    assert recs[-1]["type"] == "summary" and recs[-1]["status"] == "succeeded"
    assert sum(r.get("event") == "segment_done" for r in recs) == len(grasp_plan.segments)
    st = load_state(tmp_path / "s.json", robot)
    assert st["completed_segments"] == len(grasp_plan.segments)
    assert np.abs(state_counts(st) - grasp_plan.motor_counts[-1]).max() < 100


@pytest.mark.parametrize("fault", sorted(FAULT_STATUS))
def test_faults_end_in_their_status_with_motion_stopped(robot, grasp_plan, tmp_path, fault):
    """Each injected fault ends the run in its status at the period it is detected: quick stop,
    no motion afterwards, the log complete up to the stop, the state saved."""
    be = _sim(robot, grasp_plan)
    ex = Executor(robot, be, clock=VirtualClock(), log=tmp_path / "r.jsonl", state_path=tmp_path / "s.json")
    ex.injections = [(fault, 8.0)]
    res = ex.run(grasp_plan)
    assert res.status is FAULT_STATUS[fault], res.reason
    assert res.t_s >= 8.0 and res.segment >= 0 and res.segment_kind
    before = be.twin.encoder_counts().copy()
    for _ in range(50):
        be.advance(0.01)
    assert (be.twin.encoder_counts() == before).all()  # motion stopped
    recs = read_log(tmp_path / "r.jsonl")
    ticks = [r for r in recs if r["type"] == "tick"]
    assert ticks[-1].get("event") == res.status.value  # detected at the last streamed period
    stop = next(r for r in recs if r.get("event") == "quick_stop")
    assert stop["tick"] == ticks[-1]["k"]  # stopped within the same control period
    assert recs[-1]["type"] == "summary"
    assert load_state(tmp_path / "s.json", robot)["status"] == res.status.value


def test_resume_after_operator_stop_finishes_the_plan(robot, grasp_plan):
    """After an operator stop, an explicit resume re-times the rest from the measured positions."""
    be = _sim(robot, grasp_plan)
    ex = Executor(robot, be, clock=VirtualClock())
    ex.injections = [("operator-stop", 6.5)]
    first = ex.run(grasp_plan)
    assert first.status is RunStatus.STOPPED_BY_OPERATOR
    second = ex.resume()
    assert second.succeeded, second.reason
    assert np.abs(be.twin.encoder_counts() - grasp_plan.motor_counts[-1]).max() < 100
    with pytest.raises(Exception, match="nothing to resume"):
        ex.resume()


def test_start_state_mismatch_and_state_file_mismatch_are_refused(robot, grasp_plan, tmp_path):
    """A robot not at the plan's start, or drives disagreeing with the state file, are refused."""
    start, pressures = plan_start(grasp_plan)
    off = grasp_plan.motor_counts[0] + np.array([0, 50_000, 0, 0, 0])
    be = SimBackend(robot, start, off, pressures)
    res = Executor(robot, be, clock=VirtualClock()).run(grasp_plan)
    assert res.status is RunStatus.INVALID_PLAN and "measured start differs" in res.reason
    st = tmp_path / "s.json"
    save_state(st, state_record(robot, [12345, 0, 0, 0, 0], TipState.home(robot), 0, "running", 0.0))
    res = Executor(robot, _sim(robot, grasp_plan), clock=VirtualClock(), state_path=st).run(grasp_plan)
    assert res.status is RunStatus.INVALID_PLAN and "state file" in res.reason and "12345" in res.reason


def test_vent_policy_vents_the_fingers_on_abort(robot, grasp_plan):
    """With the vent policy the finger channels are commanded to zero after an abort; body held."""
    be = _sim(robot, grasp_plan)
    ex = Executor(robot, be, ExecConfig(pressure_policy="vent"), clock=VirtualClock())
    inflate = next(s for s in grasp_plan.segments if s.kind == "carry")
    ex.injections = [("drive-fault", inflate.t_start_s + 0.1)]
    res = ex.run(grasp_plan)
    assert res.status is RunStatus.ABORTED_BY_DRIVE_FAULT
    assert be.twin.pressure_cmd_pa["finger_a"] == 0.0 and be.twin.pressure_cmd_pa["body"] > 0


def test_dry_run_reports_what_would_be_sent(robot, short_plan):
    """The dry run follows the setpoints and counts the frames."""
    _start, pressures = plan_start(short_plan)
    be = DryRunBackend(short_plan.motor_counts[0], pressures)
    res = Executor(robot, be, clock=VirtualClock()).run(short_plan)
    assert res.succeeded
    assert be.frames["rpdo"] == 5 * len(short_plan.motor_counts) and be.frames["sync"] == len(short_plan.motor_counts)


@pytest.mark.parametrize("name", ["H", "plus", "axial", "cycling"])
def test_closed_loop_meets_one_percent_where_open_loop_drifts(robot, name):
    """On the twin with its calibrated drift, the paper's trajectories err by a few percent open
    loop and under 1 % of the maximum excursion closed loop."""
    plan, pts = trajectory_plan(robot, name)
    errs = {}
    for closed in (False, True):
        _start, pressures = plan_start(plan)
        be = SimBackend(robot, pts[0], plan.motor_counts[0], pressures, TwinConfig(drift=DriftModel(seed=2)))
        ex = Executor(robot, be, ExecConfig(closed_loop=closed), clock=VirtualClock())
        res = ex.run(plan)
        assert res.succeeded, res.reason
        errs[closed] = waypoint_error(name, ex.true_at_segment_end, pts[1:]).percent
    assert errs[False] > 2.0
    assert errs[True] < 1.0, f"{name}: closed loop {errs[True]:.2f}% of {EXCURSION_MM[name]} mm"


def test_sigkill_leaves_a_readable_state_and_log(robot, grasp_plan, tmp_path):
    """A run killed mid-way (SIGKILL) leaves a state file that loads and a log that parses."""
    plan_file = grasp_plan.save(tmp_path / "p.json")
    log, state = tmp_path / "r.jsonl", tmp_path / "s.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vine_plan.cli", "run", str(plan_file), "--log", str(log), "--state", str(state)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not (state.exists() and log.exists() and log.stat().st_size > 5000):
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert load_state(state, robot)["status"] == "running"
    lines = log.read_text().splitlines()
    assert len(lines) > 10
    for line in lines[:-1]:
        json.loads(line)
    recs = read_log(log)
    assert recs[0]["event"] == "tolerances" and recs[1]["type"] == "tick"  # the limits first, for `log plot`


def test_cli_run_json_and_exit_codes(robot, grasp_plan, tmp_path, capsys):
    """`run --json` has the documented keys; a failed run exits 4; bad arguments exit 2."""
    plan_file = grasp_plan.save(tmp_path / "p.json")
    assert main(["run", str(plan_file), "--fast", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    for key in ("status", "max_following_error_mm", "final_tip_error_mm", "duration_s", "late_ticks"):
        assert key in s
    assert main(["run", str(plan_file), "--fast", "--json", "--inject", "drive-fault@3"]) == 4
    assert json.loads(capsys.readouterr().out)["status"] == "aborted_by_drive_fault"
    assert main(["run", str(plan_file), "--backend", "dry-run", "--json"]) == 0
    dry = json.loads(capsys.readouterr().out)
    assert dry["frames"]["sync"] == len(grasp_plan.motor_counts) and dry["largest_step_counts"]["tail"] > 0
    assert main(["run", str(plan_file), "--inject", "meteor@3"]) == 2
    assert "fault must be one of" in capsys.readouterr().err
    assert main(["run", str(plan_file), "--backend", "canopen", "--inject", "drive-fault@1"]) == 2
    assert "refused" in capsys.readouterr().err


def test_cli_log_plot(robot, grasp_plan, tmp_path, capsys):
    """`log plot` draws a run log."""
    plan_file = grasp_plan.save(tmp_path / "p.json")
    log = tmp_path / "r.jsonl"
    assert main(["run", str(plan_file), "--fast", "--log", str(log), "--inject", "operator-stop@4"]) == 4
    assert main(["log", "plot", str(log), "-o", str(tmp_path / "run.png")]) == 0
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"
