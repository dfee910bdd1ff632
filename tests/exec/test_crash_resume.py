"""A host killed mid-stream leaves a state to resume from (issue 25): the state is written when the
stream starts and every STATE_PERIOD_S, so a SIGKILL in the first segment is resumed with
`--resume`, without `--confirm-home`."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vine_plan.exec.state import STATE_PERIOD_S, load_state
from vine_plan.exec.telemetry import run_time_s

ROOT = Path(__file__).resolve().parents[2]
VP = [sys.executable, "-m", "vine_plan.cli"]


@pytest.mark.parametrize("kill_at_s", [0.0, 1.3])
def test_a_kill_in_the_first_segment_is_resumed_without_confirm_home(robot, grow_plan_file, tmp_path, kill_at_s):
    state, log = tmp_path / "state.json", tmp_path / "run.jsonl"
    proc = subprocess.Popen([*VP, "run", str(grow_plan_file), "--state", str(state), "--log", str(log)], cwd=ROOT)
    try:
        end = time.monotonic() + 60
        while (run_time_s(log) < kill_at_s or (kill_at_s == 0.0 and not state.exists())) and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(STATE_PERIOD_S + 0.1)  # a periodic write is due
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    st = load_state(state, robot)
    assert st is not None and st["status"] == "running" and st["completed_segments"] == 0
    done = subprocess.run(
        [*VP, "run", str(grow_plan_file), "--state", str(state), "--resume", "--fast", "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["succeeded"] and load_state(state, robot)["status"] == "succeeded"
    # the twin's truth was saved with the counts: the killed run ends where an uninterrupted one does
    clean = subprocess.run(
        [*VP, "run", str(grow_plan_file), "--fast", "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert abs(out["final_tip_error_mm"] - json.loads(clean.stdout)["final_tip_error_mm"]) < 0.5


@pytest.mark.parametrize("stop_at_s", [3.0, 9.5])
def test_a_resumed_twin_run_ends_where_the_uninterrupted_one_does(robot, grasp_plan, tmp_path, stop_at_s):
    """The twin's truth (true travel, biases, the drift generator) goes in the state file's twin
    section and a resume continues the same physical run: with the calibrated drift on, the
    interrupted run's final tip error is the uninterrupted one's within 0.5 mm."""
    from vine_plan.exec.session import RunOptions, run_plan

    opts = {"fast": True, "seed": 7}
    clean = run_plan(robot, grasp_plan, RunOptions(**opts))
    state = tmp_path / "s.json"
    first = run_plan(robot, grasp_plan, RunOptions(**opts, state=state, injections=[("operator-stop", stop_at_s)]))
    assert first["status"] == "stopped_by_operator"
    saved = load_state(state, robot)
    assert "twin" in saved and saved["twin"]["true_travel_m"] != [0.0] * 5
    rest = run_plan(robot, grasp_plan, RunOptions(**opts, state=state, resume=True))
    assert rest["succeeded"], rest["reason"]
    assert clean["final_tip_error_mm"] > 2.0  # the drift is on: the comparison means something
    assert abs(rest["final_tip_error_mm"] - clean["final_tip_error_mm"]) < 0.5


def test_a_malformed_twin_section_is_refused(robot, short_plan, tmp_path):
    """The twin section is read as strictly as the rest of the state file."""
    from vine_plan.errors import InvalidInputError
    from vine_plan.exec.session import RunOptions, run_plan

    state = tmp_path / "s.json"
    run_plan(robot, short_plan, RunOptions(fast=True, state=state, injections=[("operator-stop", 0.8)]))
    d = json.loads(state.read_text())
    d["twin"]["rng"] = "not json"
    state.write_text(json.dumps(d))
    with pytest.raises(InvalidInputError, match=r"twin.rng = 'not json': must be the drift generator's state"):
        load_state(state, robot)
