"""A host killed mid-stream leaves a state to resume from (issue 25): the state is written when the
stream starts and every STATE_PERIOD_S, so a SIGKILL in the first segment is resumed with
`--resume`, without `--confirm-home`."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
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


def _segment(plan, kind):
    return next(i for i, s in enumerate(plan.segments) if s.kind == kind)


@pytest.mark.parametrize("kind", ["inflate", "release"])
def test_a_resume_inside_a_pressure_segment_finishes_its_ramp_before_anything_moves(robot, grasp_plan, kind):
    """Stopped a third into an inflation (or a release), the rest replays that segment's ramp from where it
    stopped, for the time it had left, with the motors held, and starts from the pressures held at the stop:
    the object is not lifted before the grip is inflated, nor the tip retracted before it lets go."""
    from vine_plan.exec.resume import retime_rest
    from vine_plan.planning.timing import MOTOR_DT

    i = _segment(grasp_plan, kind)
    s = grasp_plan.segments[i]
    tick = round((s.t_start_s + s.duration_s / 3) / MOTOR_DT)
    end = round((s.t_start_s + s.duration_s) / MOTOR_DT)
    rest = retime_rest(robot, grasp_plan, tick, grasp_plan.motor_counts[tick])
    first = rest.segments[0]
    assert first.kind == kind and abs(first.duration_s - (end - tick) * MOTOR_DT) <= 2 * MOTOR_DT
    n = round(first.duration_s / MOTOR_DT)
    assert (rest.motor_counts[: n + 1] == grasp_plan.motor_counts[tick]).all()  # nothing moves meanwhile
    np.testing.assert_allclose(rest.pressure_pa[: (end - tick) // 2], grasp_plan.pressure_pa[tick // 2 : end // 2])
    held = dict(zip(grasp_plan.pressure_channels, grasp_plan.pressure_pa[tick // 2], strict=True))
    assert rest.start_pressure_pa == {**grasp_plan.start_pressure_pa, **held}


def test_a_twin_resumed_inside_the_inflation_holds_the_object_when_it_lifts(robot, grasp_plan, tmp_path):
    """End to end on the twin: stopped inside the inflation and resumed in a new run, the finger is at its
    grasp pressure when the carry starts, as in the uninterrupted run (and the twin keeps its pressures)."""
    from vine_plan.exec.session import RunOptions, run_plan
    from vine_plan.exec.telemetry import read_log

    i = _segment(grasp_plan, "inflate")
    s = grasp_plan.segments[i]
    state, log = tmp_path / "s.json", tmp_path / "r.jsonl"
    stop_at = s.t_start_s + s.duration_s / 3
    first = run_plan(robot, grasp_plan, RunOptions(fast=True, state=state, injections=[("operator-stop", stop_at)]))
    assert first["status"] == "stopped_by_operator"
    assert "pressure_pa" in load_state(state, robot)["twin"]  # read back in SI
    rest = run_plan(robot, grasp_plan, RunOptions(fast=True, state=state, resume=True, log=log))
    assert rest["succeeded"], rest["reason"]
    ticks = [r for r in read_log(log) if r.get("type") == "tick"]
    a, b = (round(t / 0.02) for t in (s.t_start_s, s.t_start_s + s.duration_s))
    k = int(np.argmax(grasp_plan.pressure_pa[b] - grasp_plan.pressure_pa[a]))  # the finger being inflated
    finger, target = grasp_plan.pressure_channels[k], grasp_plan.pressure_pa[b, k] / 1e3  # kPa
    assert ticks[0]["p_meas_kpa"][finger] < 0.5 * target  # the finger was far from its grasp pressure
    moves = next(r for r in ticks if r["cmd"] != ticks[0]["cmd"])  # the carry's first step
    assert moves["p_meas_kpa"][finger] >= 0.9 * target, (moves["t"], moves["p_meas_kpa"], target)
    assert ticks[0]["p_meas_kpa"]["body"] > 0.9 * grasp_plan.pressure_pa[round(stop_at / 0.02)][0] / 1e3
