"""Tasks beyond one grasp (issue 7): every problem plans and runs, bracing, pan, bad files."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vine_plan.cli import main
from vine_plan.errors import InfeasibleError, InvalidInputError
from vine_plan.exec.backend import SimBackend, VirtualClock
from vine_plan.exec.executor import ExecConfig, Executor
from vine_plan.exec.twin import DriftModel, TwinConfig
from vine_plan.models.camera import view_direction
from vine_plan.models.kinematics import TipState
from vine_plan.planning.task_file import load_and_plan_task, plan_task
from vine_plan.robot import default_robot

R = default_robot()
TASKS = sorted(p for p in Path("problems/tasks").glob("*.toml") if not p.name.startswith("robot_"))
FEASIBLE = [p for p in TASKS if p.stem != "bracing_unsupported"]


def _run(robot, plan, closed=False):
    start, pressures = plan.start.state, dict(plan.start_pressure_pa)
    be = SimBackend(robot, start, plan.motor_counts[0], pressures, TwinConfig(drift=DriftModel(seed=1)))
    ex = Executor(robot, be, ExecConfig(closed_loop=closed), clock=VirtualClock())
    return ex.run(plan), ex


def test_the_task_problems_are_all_there():
    """Deployment, bracing (with and without), pipe inspection, navigation with delivery, stacking."""
    assert {p.stem for p in TASKS} == {
        "sequential_deployment",
        "bracing",
        "bracing_unsupported",
        "pipe_inspection",
        "navigation_delivery",
        "stacking",
    }


@pytest.mark.parametrize("path", FEASIBLE, ids=lambda p: p.stem)
def test_every_task_plans_and_runs_to_success_on_the_twin(path):
    """Each task problem plans and runs to success on the digital twin."""
    robot, res = load_and_plan_task(path)
    result, _ = _run(robot, res.plan)
    assert result.succeeded, result.reason


def test_bracing_reaches_110_cm_and_the_unbraced_extension_is_refused():
    """Without the brace the collapse check refuses the extension, with the reason; with it the
    body is planned to 110 cm."""
    with pytest.raises(InfeasibleError, match="collapse") as e:
        load_and_plan_task("problems/tasks/bracing_unsupported.toml")
    assert "unsupported span" in str(e.value) and "brace" in str(e.value)
    _, res = load_and_plan_task("problems/tasks/bracing.toml")
    assert res.plan.segments[-1].end.state.tip_m[2] >= 1.090
    assert any(s.get("support_mm") for s in res.steps)


def test_pan_covers_the_torus_with_the_tip_held_within_1_mm():
    """The camera's toroid angle sweeps 0–180°; on the twin (closed loop) the tip stays within
    1 mm of where the pan started at every pan waypoint."""
    robot, res = load_and_plan_task("problems/tasks/pipe_inspection.toml")
    pans = [i for i, s in enumerate(res.plan.segments) if s.step and s.step.kind == "pan"]
    tool = robot.tool("camera_1")
    angles = [
        math.degrees(math.pi / 2 + (res.plan.segments[i].end.state.zeta_m + tool.material_m) / robot.torus_radius_m)
        for i in pans
    ]
    assert min(angles) == pytest.approx(0.0, abs=1e-6) and max(angles) == pytest.approx(180.0, abs=1e-6)
    result, ex = _run(robot, res.plan, closed=True)
    assert result.succeeded, result.reason
    start_tip = np.asarray(res.plan.segments[pans[0]].start.state.tip_m)
    for i in pans:
        assert np.linalg.norm(ex.true_at_segment_end[i].tip_m - start_tip) < 1e-3


def test_camera_view_direction():
    """At 90° the camera looks along the tip direction; at 0° across the tip; at 180° out sideways."""
    h = TipState.home(R)
    cam = R.tool("camera_1")
    for deg, expect in (
        (90, [0, 0, 1]),
        (0, -np.array([math.cos(cam.azimuth_rad), math.sin(cam.azimuth_rad), 0])),
        (180, [math.cos(cam.azimuth_rad), math.sin(cam.azimuth_rad), 0]),
    ):
        zeta = (math.radians(deg) - math.pi / 2) * R.torus_radius_m - cam.material_m
        d, th = view_direction(R, TipState(h.tip_m, zeta), "camera_1")
        assert d == pytest.approx(expect, abs=1e-9) and math.degrees(th) == pytest.approx(deg)


@pytest.mark.parametrize(
    ("steps", "needle"),
    [
        ('[[steps]]\nkind = "dance"\n', "kind = 'dance': unknown step; known steps: grow_to"),
        ('[[steps]]\nkind = "deploy"\ntool = "laser"\ntoroid_deg = 90\n', "tool = 'laser': not a tool of robot"),
        ('[[steps]]\nkind = "release"\n', "no object is held here: a grasp step must come before it"),
        (
            '[[steps]]\nkind = "deploy"\ntool = "camera_1"\ntoroid_deg = 200\n',
            "toroid_deg = 200: must be a finite number >= 0 and <= 180",
        ),
    ],
)
def test_bad_task_files_are_one_line_errors(tmp_path, capsys, steps, needle):
    """Unknown steps, unknown tools and steps out of order exit 2 with one line naming them."""
    f = tmp_path / "t.toml"
    f.write_text('schema = "vine_plan.task/1"\n' + steps)
    assert main(["task", str(f)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_cli_task_json_plot_and_infeasible_exit(tmp_path, capsys):
    """`task --json` summarizes the steps; --plot draws; an infeasible task exits 3."""
    import json

    assert (
        main(
            [
                "task",
                "problems/tasks/pipe_inspection.toml",
                "--json",
                "--plot",
                str(tmp_path / "t.png"),
                "-o",
                str(tmp_path / "p.json"),
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert d["segments"] > 10 and any("view" in s for s in d["steps"])
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["task", "problems/tasks/bracing_unsupported.toml"]) == 3
    assert "collapse" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# The strict reader (issue "one strict reader for every file").

GROW = {"kind": "grow_to", "tip_mm": [0, 0, 500]}


def _task(*steps, **top) -> dict:
    return {"schema": "vine_plan.task/1", "name": "t", **top, "steps": [dict(s) for s in steps]}


def _refused(data, needle, error=InvalidInputError):
    with pytest.raises(error) as e:
        plan_task(R, data, "t.toml")
    msg = str(e.value)
    assert needle in msg and "\n" not in msg, msg
    return msg


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (_task(GROW, colour="red"), "colour = 'red': unknown field; allowed here:"),
        (_task(GROW, start={"tip_mm": [0, 0, 300], "zeta": 0}), "start.zeta = 0: unknown field"),
        (_task(GROW, {**GROW, "speed": 3}), "steps[1].speed = 3: unknown field; allowed here: kind, mode, tip_mm"),
        (_task({"kind": "release", "tool": "fingers_120"}), "steps[0].tool = 'fingers_120': unknown field"),
        (_task({"kind": "tilt", "pitch_deg": 5, "toroid_deg": 3}), "steps[0].toroid_deg = 3: unknown field"),
        (_task(GROW, expected={"feasible": True, "optimal": True}), "expected.optimal = True: unknown expectation"),
        (_task(GROW, expected={"feasible": "yes"}), "expected.feasible = 'yes': must be true or false"),
    ],
)
def test_unknown_keys_at_every_level_are_refused(data, needle):
    """An unknown key at the top level, in start, in any step (each kind has its own keys) or in
    expected is a one-line error naming its path and the keys allowed there."""
    _refused(data, needle)


@pytest.mark.parametrize(
    ("step", "needle"),
    [
        ({"kind": "grow_to", "tip_mm": "5"}, "steps[0].tip_mm = '5': must be a list of 3 numbers [mm]"),
        ({"kind": "grow_to", "tip_mm": [True, 0, 500]}, "steps[0].tip_mm[0] = True: must be a finite number"),
        ({"kind": "grow_to", "tip_mm": ["80", "abc", 450]}, "steps[0].tip_mm[0] = '80': must be a finite number"),
        ({"kind": "deploy", "tool": {"name": "camera_1"}, "toroid_deg": 90}, "steps[0].tool = {'name': 'camera_1'}"),
        ({"kind": "deploy", "tool": "camera_1", "toroid_deg": "90"}, "steps[0].toroid_deg = '90': must be a finite"),
        ({"kind": "inflate", "tool": "fingers_120", "pressure_kpa": "5"}, "steps[0].pressure_kpa = '5'"),
        ({"kind": "grow_to", "tip_mm": [0, 0, 500], "mode": "jump"}, "mode = 'jump': must be one of eversion"),
        ({"kind": 7}, "steps[0].kind = 7: unknown step"),
        ({"kind": "inflate", "tool": "camera_1"}, "steps[0].tool = 'camera_1': not a finger set of robot"),
        ({"kind": "deliver", "tool": "fingers_70", "tip_mm": [0, 0, 450]}, "not a payload slot of robot"),
        ({"kind": "grow_to", "tip_mm": [0, 0, -5]}, "steps[0].tip_mm = [0.0, 0.0, -5.0] mm: z must be > 0"),
    ],
)
def test_wrong_types_are_one_line_field_errors(step, needle):
    """Numbers written as strings, booleans as numbers, names as tables, unknown modes and tools of
    the wrong kind are one-line errors naming the field (with its list index), the value and what
    is allowed."""
    _refused(_task(step), needle)


@pytest.mark.parametrize("kind", ["inflate", "deflate", "deploy", "stow", "pan", "brace", "deliver"])
def test_a_step_without_its_tool_is_a_field_error(kind):
    """A step that acts on a tool but names none is the field error "steps[0].tool: missing", not
    a KeyError."""
    _refused(_task({"kind": kind}), "steps[0].tool = None: missing: this field is required")


def test_a_grasp_without_its_object_is_a_field_error():
    """A grasp step without an object file is the field error "steps[0].object: missing"."""
    _refused(_task({"kind": "grasp"}), "steps[0].object = None: missing: this field is required")


@pytest.mark.parametrize(
    ("step", "start", "needle"),
    [
        ({"kind": "grow_to", "tip_mm": [0, 0, 1e308]}, {}, "tip_mm[2] = 1e+308: must be a finite number >= -100000"),
        ({"kind": "keep_at_tip", "tip_mm": [1e308, 0, 400]}, {}, "tip_mm[0] = 1e+308"),
        ({"kind": "place", "place_mm": [0, 0, 1e308]}, {}, "place_mm[2] = 1e+308"),
        (GROW, {"zeta_mm": 1e308}, "start.zeta_mm = 1e+308: must be a finite number >= -100000 and <= 100000"),
        (GROW, {"tip_mm": [0, 0, -1e308]}, "start.tip_mm[2] = -1e+308"),
        ({"kind": "inflate", "tool": "fingers_120", "pressure_kpa": 1e308}, {}, ">= 0 and <= 50 [kPa]"),
        ({"kind": "inflate", "tool": "fingers_120", "pressure_kpa": -1}, {}, ">= 0 and <= 50 [kPa]"),
        ({"kind": "brace", "tool": "fingers_70", "support_mm": 1e308}, {}, "support_mm = 1e+308"),
        ({"kind": "pan", "tool": "camera_1", "to_deg": 90, "from_deg": 1e308}, {}, "from_deg = 1e+308"),
        ({"kind": "tilt", "pitch_deg": 1e308}, {}, "pitch_deg = 1e+308: must be a finite number >= -90 and <= 90"),
        ({"kind": "deploy", "tool": "camera_1", "wall_mm": 1e308}, {}, "wall_mm = 1e+308"),
        ({"kind": "grow_to", "tip_mm": [0, 0, 10**400]}, {}, "tip_mm[2] = 10000000000"),
    ],
)
def test_huge_numbers_are_refused_by_a_stated_range(step, start, needle):
    """Positions outside ±1e5 mm, pressures outside the channel's limits and angles outside their
    ranges are refused with the range stated, never an OverflowError."""
    data = _task(step, start=start) if start else _task(step)
    if step.get("kind") == "place":
        data = _task({"kind": "grasp", "object": "problems/grasp/cylindrical_object.toml"}, step)
    _refused(data, needle)


def test_the_number_of_steps_is_bounded():
    """A task has 1 to 1000 steps: none, or 1001, is a one-line error."""
    _refused(_task(), "steps = []: must be an array of 1 to 1000 tables [[steps]]")
    _refused(_task(*[GROW] * 1001), "must be an array of 1 to 1000 tables [[steps]]")


def test_every_step_is_validated_before_any_is_planned():
    """A malformed last step is reported (exit 2) even though an earlier step is infeasible."""
    far = {"kind": "grow_to", "tip_mm": [0, 0, 1095]}
    _refused(_task(far, far), "body would collapse", InfeasibleError)
    _refused(_task(far, {**far, "typo": 1}), "steps[1].typo = 1: unknown field")


def test_inflating_a_finger_set_still_in_the_tail_is_infeasible():
    """A finger set still stowed in the tail (behind the distal opening, ζ < −L_torus/2) is not
    inflated: the task is refused naming the step; once deployed onto the torus it inflates."""
    inflate = {"kind": "inflate", "tool": "fingers_120", "pressure_kpa": 30}
    msg = _refused(_task(GROW, inflate), "step 2 (inflate): fingers_120 is still stowed in the tail", InfeasibleError)
    assert "deploy it onto the torus or the wall" in msg
    deploy = {"kind": "deploy", "tool": "fingers_120", "toroid_deg": 0}
    res = plan_task(R, _task(GROW, deploy, inflate, {"kind": "deflate", "tool": "fingers_120"}), "t.toml")
    assert res.plan.segments[2].pressure_target_pa["finger_a"] == pytest.approx(30e3)
    assert [s.kind for s in res.plan.segments] == ["move", "move", "inflate", "deflate"]
    # deflating a stowed set is harmless
    plan_task(R, _task(GROW, {"kind": "deflate", "tool": "fingers_120"}), "t.toml")


def test_brace_deploys_its_set_before_inflating_it():
    """A brace cycles its finger set out onto the wall before inflating it; a support beyond the
    deployed wall is refused naming the step."""
    _, res = load_and_plan_task("problems/tasks/bracing.toml")
    brace = [s for s in res.plan.segments if s.step and s.step.kind == "brace"]
    assert [s.kind for s in brace] == ["move", "inflate"] and {s.step.index for s in brace} == {2}
    assert brace[0].tools_zeta_m["fingers_70"] > R.torus_length_m / 2
    assert brace[1].pressure_target_pa["finger_b"] == pytest.approx(50e3)
    assert [(p.step, p.distance_m) for p in res.plan.scene.supports] == [(2, pytest.approx(0.48))]
    far = {"kind": "brace", "tool": "fingers_70", "support_mm": 900}
    _refused(_task(GROW, far), "step 2 (brace): the support at 900 mm is not on the deployed wall", InfeasibleError)


def test_steps_report_their_duration_and_notes():
    """Each entry of TaskResult.steps keeps step and kind and adds duration_s (the sum of its
    segments' durations) and notes (its segments' notes); the durations add up to the plan's."""
    _, res = load_and_plan_task("problems/tasks/pipe_inspection.toml")
    assert [s["step"] for s in res.steps] == list(range(1, 7))
    assert sum(s["duration_s"] for s in res.steps) == pytest.approx(res.plan.duration_s, abs=1e-4)
    assert sum(len(s["notes"]) for s in res.steps) == len(res.plan.segments)
    assert res.steps[0]["notes"] == ["eversion to [0.0, 0.0, 500.0] mm"]
    assert all(isinstance(n, str) for s in res.steps for n in s["notes"])
    assert res.source == "paper Fig. 6E / movie S5" and res.expected == {"feasible": True}


def test_the_robot_key_names_a_file_next_to_the_task(tmp_path):
    """``robot`` is a robot file path relative to the task file; a robot that is not a string or
    not a file is a one-line error."""
    robot, _ = load_and_plan_task("problems/tasks/sequential_deployment.toml")
    assert robot.name == "paper-prototype-two-cameras"
    for value, needle in (("{ a = 1 }", "robot = {'a': 1}: must be a non-empty string"), ('"nope.toml"', "nope")):
        f = tmp_path / "t.toml"
        f.write_text(f'robot = {value}\n[[steps]]\nkind = "grow_to"\ntip_mm = [0, 0, 500]\n')
        with pytest.raises(InvalidInputError, match=needle):
            load_and_plan_task(f)


# --------------------------------------------------------------------------------------
# Mutations of valid files: plan, or a one-line InvalidInputError / InfeasibleError.

BAD_VALUES = ("5", "", True, False, {"x": 1}, [], [1, 2], 1e308, -1e308, -1, 0, 10**400)


def _paths(obj, path=()):
    yield path
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield from _paths(v, (*path, k))


@st.composite
def mutations(draw, base: dict):
    """(op, data): ``base`` with one key deleted, one value replaced by a bad one, or an unknown key
    added to one table."""
    data = copy.deepcopy(base)
    op = draw(st.sampled_from(("delete", "replace", "add")))
    if op == "add":
        tables = [p for p in _paths(data) if isinstance(_get(data, p), dict)]
        _get(data, draw(st.sampled_from(tables)))["zz_unknown"] = 1
        return op, data
    path = draw(st.sampled_from([p for p in _paths(data) if p]))
    parent = _get(data, path[:-1])
    if op == "delete":
        del parent[path[-1]]
    else:
        parent[path[-1]] = draw(st.sampled_from(BAD_VALUES))
    return op, data


def _get(data, path):
    for k in path:
        data = data[k]
    return data


def check_mutation(op, fn) -> None:
    """``fn()`` plans or raises InvalidInputError / InfeasibleError (an added key: always invalid)."""
    try:
        fn()
    except (InvalidInputError, InfeasibleError) as e:
        assert "\n" not in str(e)
        if op == "add":
            assert isinstance(e, InvalidInputError) and "zz_unknown" in str(e), str(e)
    else:
        assert op != "add", "an unknown key was accepted"


MUTATED = ("navigation_delivery", "pipe_inspection", "sequential_deployment", "bracing")


@pytest.mark.parametrize("name", MUTATED)
def test_mutated_task_files_plan_or_raise_a_vine_plan_error(name):
    """Random mutations of a valid task file (a key deleted, a value replaced by a string, boolean,
    table, huge or negative number, an unknown key added) either plan or raise InvalidInputError /
    InfeasibleError, never any other exception; an unknown key is always refused."""
    from vine_plan.robot import load_robot
    from vine_plan.schema import load_toml

    path = Path(f"problems/tasks/{name}.toml")
    base = load_toml(path, "task file")
    robot = load_robot(path.parent / base["robot"]) if "robot" in base else R

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(mutations(base))
    def run(case):
        op, data = case
        check_mutation(op, lambda: plan_task(robot, data, str(path), path.parent))

    run()


def test_a_payload_is_delivered_once_and_pan_moves_cameras():
    """A second delivery of the same payload, and a pan of a payload slot, are refused naming the step."""
    twice = _task(
        {"kind": "deliver", "tool": "sample_1", "tip_mm": [40, 0, 640]},
        {"kind": "deliver", "tool": "sample_1", "tip_mm": [40, 0, 600]},
    )
    _refused(twice, "steps[1] (deliver): payload 'sample_1' was delivered by an earlier step")
    _refused(_task({"kind": "pan", "tool": "sample_1", "to_deg": 40}), "not a camera of robot")
