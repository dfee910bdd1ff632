"""The viewer's geometry, without a browser: what it draws is what the plan streams."""

import json
import math

import numpy as np
import pytest

from vine_plan.cli import main
from vine_plan.models.contact import finger_set_pose
from vine_plan.models.kinematics import WALL_AZIMUTHS_RAD, distal_frame_xyz
from vine_plan.units import MM
from vine_plan.view.scene import plan_timeline, robot_shapes, run_timeline
from vine_plan.view.sources import carry_offset, load_source


def test_the_frames_are_where_the_streamed_travel_puts_the_robot(robot, grasp_plan):
    """Forward kinematics of the motor setpoints meets every segment end the plan states."""
    tl = plan_timeline(robot, grasp_plan, fps=100.0)
    assert tl.fk_residual_mm < 1e-3
    for seg in grasp_plan.segments:
        i = tl.index_at(seg.t_start_s + seg.duration_s)
        assert abs(tl.t_s[i] - (seg.t_start_s + seg.duration_s)) < 0.011
        np.testing.assert_allclose(np.asarray(tl.states[i].tip_m), seg.end.state.tip_m, atol=0.5 * MM)
        assert abs(tl.states[i].zeta_m - seg.end.state.zeta_m) < 0.5 * MM


def test_body_tube_runs_from_the_rollers_to_the_distal_plane_and_the_torus_wraps_the_tip(robot, grasp_plan):
    tl = plan_timeline(robot, grasp_plan)
    state = tl.states[len(tl.states) // 2]
    shapes = {s.name: s for s in robot_shapes(robot, state, tl.pressures_pa[0])}
    body = shapes["/robot/body"].data["vertices"]
    rb, rt = robot.body_radius_m, robot.torus_radius_m
    ring0 = body[: len(body) // 8]
    np.testing.assert_allclose(np.hypot(ring0[:, 0], ring0[:, 1]), rb, rtol=1e-9)
    np.testing.assert_allclose(ring0[:, 2], 0.0, atol=1e-12)
    p = np.asarray(state.tip_m)
    n = np.array(distal_frame_xyz(*p)[:3])
    g = p - rt * n
    top = body[-len(body) // 8 :]
    np.testing.assert_allclose(np.linalg.norm(top - g, axis=1), rb, rtol=1e-9)
    np.testing.assert_allclose((top - g) @ n, 0.0, atol=1e-9)
    tor = shapes["/robot/torus"].data["vertices"]
    # every torus vertex is R_t from the core circle (radius R_t around G, in the distal plane)
    rel = tor - g
    axial = rel @ n
    radial = np.linalg.norm(rel - np.outer(axial, n), axis=1)
    np.testing.assert_allclose(np.hypot(radial - rt, axial), rt, rtol=1e-6)
    assert (axial >= -1e-12).all()  # the distal half only
    assert abs(axial.max() - rt) < 1e-9  # its most distal ring is the tip plane
    spans = shapes["/robot/wall_spans"].data["segments"]
    for seg, phi in zip(spans, WALL_AZIMUTHS_RAD, strict=True):
        np.testing.assert_allclose(seg[0], [rb * math.cos(phi), rb * math.sin(phi), 0.0], atol=1e-12)


def test_fingers_are_drawn_where_the_model_puts_them(robot, grasp_plan):
    tl = plan_timeline(robot, grasp_plan)
    tool = robot.tool("fingers_120")
    for i in range(0, len(tl.t_s), 7):
        state, p = tl.states[i], tl.pressures_pa[i]
        theta = math.pi / 2 + (state.zeta_m + tool.material_m) / robot.torus_radius_m
        shapes = {s.name: s for s in robot_shapes(robot, state, p)}
        if 0 <= theta <= math.pi:
            segs = shapes["/robot/tools/fingers_120"].data["segments"]
            pose = finger_set_pose(robot, state, "fingers_120", p[tool.pressure_channel], 24)
            np.testing.assert_allclose(segs[23, 1], pose.tips_m[0], atol=1e-12)
            np.testing.assert_allclose(segs[-1, 1], pose.tips_m[1], atol=1e-12)
        else:
            assert "/robot/tools/fingers_120/stowed_0" in shapes


def test_the_object_rides_with_the_tip_from_inflation_to_release(robot, plan_file):
    src = load_source(plan_file, robot)
    (obj,) = src.things
    t0, t1 = obj.carried
    kinds = [s[2] for s in src.timeline.segments]
    assert kinds.index("carry") > kinds.index("inflate")
    tl = src.timeline
    lift = np.asarray(tl.states[tl.index_at(t1)].tip_m) - np.asarray(tl.states[tl.index_at(t0)].tip_m)
    assert np.linalg.norm(lift) > 1e-3  # the carry lifts it
    np.testing.assert_allclose(carry_offset(src, obj, t1 + 2.0), lift)
    np.testing.assert_allclose(carry_offset(src, obj, t0 - 1.0), 0.0)


def test_a_run_log_gives_commanded_and_measured_poses_and_its_events(robot, plan_file, tmp_path, capsys):
    log = tmp_path / "run.jsonl"
    assert main(["run", str(plan_file), "--fast", "--log", str(log), "--inject", "following-error@12"]) != 0
    capsys.readouterr()
    src = load_source(log, robot, plan_file)
    tl = src.timeline
    assert tl.measured is not None and len(tl.measured) == len(tl.states)
    assert [th.shape.name for th in src.things] == ["/things/object"]
    times = [t for t, _ in tl.events]
    assert any("inject following-error" in w for _, w in tl.events)
    assert tl.events[-1][1].startswith("end: path_tolerance_violated")
    assert 12.0 <= times[-1] < 13.0
    err = [
        np.linalg.norm(np.asarray(m.tip_m) - np.asarray(c.tip_m)) for m, c in zip(tl.measured, tl.states, strict=True)
    ]
    assert max(err) > 0  # the twin drifts: measured is not a copy of commanded
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    assert run_timeline(robot, recs).t_s[-1] == pytest.approx(max(r["t"] for r in recs if r["type"] == "tick"))


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["view", "plan.txt"], "unknown file type '.txt'"),
        (["view", "missing.json"], "no such file"),
        (["view", "PLAN", "--screenshot", "x.jpg"], "--screenshot x.jpg: must end in .png"),
        (["view", "PLAN", "--at", "3"], "--at needs --screenshot"),
        (["view", "PLAN", "--plan", "PLAN"], "only a run log takes the plan"),
        (["view", "PLAN", "--screenshot", "OUT", "--at", "-1"], "--at = -1.0 s: must be within 0-"),
        (["view", "PLAN", "--at", "nan", "--screenshot", "OUT"], "not a finite number"),
        (["view", "PLAN", "--robot", "ROBOT", "--screenshot", "OUT"], "made for robot"),
        (["view", "EMPTYLOG"], "no tick records"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(plan_file, tmp_path, capsys, argv, needle):
    from vine_plan.robot.resources import package_file

    robot_file = tmp_path / "other.toml"
    text = package_file("robots/prototype.toml").read_text()
    robot_file.write_text(
        text.replace("deployable_length_mm = { value = 1100", "deployable_length_mm = { value = 1090")
    )
    empty = tmp_path / "empty.jsonl"
    empty.write_text('{"type":"event","event":"start","t_s":0}\n')
    subs = {"PLAN": str(plan_file), "OUT": str(tmp_path / "o.png"), "ROBOT": str(robot_file), "EMPTYLOG": str(empty)}
    code = main([subs.get(a, a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "o.png").exists()


def test_the_cli_serves_the_viewer_and_a_recording(plan_file, tmp_path):
    """`vine-plan view` serves the page until its time is up; a recording replays the same way."""
    import signal
    import subprocess
    import sys
    import urllib.request

    from vine_plan.view.server import free_port

    rec = tmp_path / "r.viser"
    assert main(["view", str(plan_file), "--record", str(rec)]) == 0
    for source in (plan_file, rec):
        port = free_port()
        cmd = [sys.executable, "-m", "vine_plan.cli", "view", str(source), "--port", str(port), "--duration", "60"]
        proc = subprocess.Popen([*cmd, "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            first = proc.stderr.readline()  # printed once the viewer is up
            assert f"viewer at http://127.0.0.1:{port}/" in first
            page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
            assert "<html" in page.lower()
        finally:
            proc.send_signal(signal.SIGINT)  # Ctrl-C: the viewer stops and reports
            out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert json.loads(out)["url"] == f"http://127.0.0.1:{port}/" + (
            "?playbackPath=/recording.viser" if source == rec else ""
        )


def test_what_the_checker_broke_is_refused_in_one_line(plan_file, tmp_path, capsys):
    """A cut recording, junk for a recording, a busy port, an unknown host, a log of another
    plan and a log with a NaN time: each one line and exit 2; a cut-off log says so."""
    import socket

    rec = tmp_path / "r.viser"
    assert main(["view", str(plan_file), "--record", str(rec)]) == 0
    cut = tmp_path / "cut.viser"
    cut.write_bytes(rec.read_bytes()[:1000])
    junk = tmp_path / "junk.viser"
    junk.write_bytes(b"not a recording at all")
    log = tmp_path / "run.jsonl"
    main(["run", str(plan_file), "--fast", "--log", str(log)])
    lines = log.read_text().splitlines()
    other = tmp_path / "other.json"  # a valid plan, not the one the log ran
    assert main(["task", "problems/tasks/bracing.toml", "-o", str(other)]) == 0
    nan = tmp_path / "nan.jsonl"
    recs = [json.loads(x) for x in lines]
    ticks = [i for i, r in enumerate(recs) if r["type"] == "tick"]
    bad = lines[ticks[3]].replace('"t":', '"t":NaN,"x":', 1)
    nan.write_text("\n".join([*lines[: ticks[3]], bad, *lines[ticks[3] + 1 :]]))
    noferr = tmp_path / "noferr.jsonl"
    noferr.write_text(
        "\n".join([*lines[: ticks[3]], lines[ticks[3]].replace('"ferr_mm"', '"ferr"', 1), *lines[ticks[3] + 1 :]])
    )
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = str(busy.getsockname()[1])
    capsys.readouterr()
    cases = [
        (["view", str(cut), "--duration", "1"], "not a whole viser recording"),
        (["view", str(junk), "--duration", "1"], "not a whole viser recording"),
        (["view", str(plan_file), "--port", port, "--duration", "1"], f"cannot serve on port {port}"),
        (["view", str(plan_file), "--host", "999.1.1.1", "--duration", "1"], "cannot serve on host"),
        (["view", str(log), "--plan", str(other), "--duration", "1"], "the log is of another plan"),
        (["view", str(nan), "--duration", "1"], "t = nan"),
        (["log", "plot", str(nan), "-o", str(tmp_path / "x.png")], "t = nan"),
        (["log", "plot", str(noferr), "-o", str(tmp_path / "x.png")], "ferr_mm = None"),
    ]
    try:
        for argv, needle in cases:
            code = main(argv)
            err = capsys.readouterr().err.strip().splitlines()
            assert code == 2, argv
            assert len(err) == 1 and needle in err[0], (argv, err)
    finally:
        busy.close()
    half = tmp_path / "half.jsonl"
    half.write_text("\n".join(lines[: len(lines) // 2]))
    src = load_source(half)
    assert any("cut off" in n for n in src.notes)
