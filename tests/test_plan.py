"""The plan file: written and read back unchanged, checked against the robot it runs on."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vine_plan.errors import InvalidInputError
from vine_plan.models.kinematics import TipState
from vine_plan.plan import MOTOR_RATE_HZ, check_plan_robot, load_plan
from vine_plan.plan.check import limit_violations
from vine_plan.planning.builder import PlanBuilder
from vine_plan.robot import default_robot, parse_robot
from vine_plan.units import KPA


@pytest.fixture(scope="module")
def plan():
    """A two-segment plan: an extension, then a finger inflation."""
    robot = default_robot()
    b = PlanBuilder(robot, TipState.home(robot))
    b.move("move", TipState(np.array([0.0, 0.0, 0.4]), 0.0), "grow 100 mm")
    b.hold("inflate", {"finger_a": 30 * KPA}, "inflate fingers_120")
    return b.build("task")


def test_a_saved_plan_loads_back_equal(plan, tmp_path):
    """save() then load_plan() gives the same samples, segments and start state."""
    f = plan.save(tmp_path / "p.json")
    back = load_plan(f, default_robot())
    assert np.array_equal(back.motor_counts, plan.motor_counts)
    assert np.allclose(back.motor_travel_m, plan.motor_travel_m, atol=1e-9)
    assert np.allclose(back.pressure_pa, plan.pressure_pa, atol=1e-3)
    assert [s.kind for s in back.segments] == [s.kind for s in plan.segments]
    assert back.to_dict() == plan.to_dict() and back.duration_s == pytest.approx(plan.duration_s)


def test_the_written_file_is_the_documented_json(plan, tmp_path):
    """The file holds the schema, the robot's name and hash and samples at the motor rate."""
    d = json.loads(plan.save(tmp_path / "p.json").read_text())
    assert d["schema"] == "vine_plan.plan/2" and d["robot"]["hash"] == default_robot().hash
    assert d["motor_setpoints"]["rate_hz"] == MOTOR_RATE_HZ
    assert d["motor_setpoints"]["t_s"][1] == pytest.approx(1.0 / MOTOR_RATE_HZ)


def test_a_plan_for_another_robot_is_refused(plan):
    """A plan is refused by a robot whose hash differs, naming both robots."""
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("vine_plan") / "robots" / "prototype.toml").read_text())
    d["walls"]["friction"] = {"value": 0.9}
    other = parse_robot(d, "other.toml")
    with pytest.raises(InvalidInputError, match="plan again for this robot"):
        check_plan_robot(plan, other)


def test_a_plan_naming_other_tools_is_refused(plan):
    """Tool offsets must name the running robot's tools."""
    seg = replace(plan.segments[0], tools_zeta_m={"gripper": 0.0})
    bad = replace(plan, segments=[seg, *plan.segments[1:]])
    with pytest.raises(InvalidInputError, match="must be the robot's tools"):
        check_plan_robot(bad, default_robot())


def test_a_velocity_spike_is_a_limit_violation(plan):
    """A travel jump of 5 mm in one 10 ms tick exceeds the velocity limit and is reported with its axis."""
    assert limit_violations(plan, default_robot()) == []
    travel = plan.motor_travel_m.copy()
    travel[50:, 1] += 5e-3
    counts = np.rint(travel * default_robot().counts_per_m).astype(np.int64)
    out = limit_violations(replace(plan, motor_travel_m=travel, motor_counts=counts), default_robot())
    assert any("w1 exceeds its velocity limit" in m for m in out)


def test_counts_that_are_not_the_travel_are_refused(plan):
    """What is streamed (counts) must be the plan's travel converted, within one count."""
    counts = plan.motor_counts.copy()
    counts[40, 0] += 5_000_000
    out = limit_violations(replace(plan, motor_counts=counts), default_robot())
    assert out and "is not travel_mm x counts/m" in out[0]


def test_acceleration_and_jerk_beyond_the_limits_are_refused(plan):
    """A plan played 3x faster (9x the acceleration, 27x the jerk) is refused on its acceleration."""
    fast = np.arange(0, len(plan.motor_travel_m), 3)
    travel = plan.motor_travel_m[fast]
    counts = np.rint(travel * default_robot().counts_per_m).astype(np.int64)
    quick = replace(plan, motor_travel_m=travel, motor_counts=counts, motor_t_s=plan.motor_t_s[: len(fast)])
    out = limit_violations(quick, default_robot())
    assert any("acceleration limit" in m for m in out) and any("jerk limit" in m for m in out)


def test_travel_that_no_body_pose_explains_is_refused(plan):
    """A smooth extra payout of the tail alone (100 mm) is refused at the segment ends as travel no pose explains."""
    t = plan.motor_t_s
    travel = plan.motor_travel_m.copy()
    travel[:, 0] += 50e-3 * (1 - np.cos(np.pi * t / t[-1]))
    counts = np.rint(travel * default_robot().counts_per_m).astype(np.int64)
    out = limit_violations(replace(plan, motor_travel_m=travel, motor_counts=counts), default_robot())
    assert any("travel no body pose explains" in m for m in out)


def test_an_out_and_back_excursion_to_no_reachable_pose_is_refused(plan):
    """Walls w1 and w3 driven 200 mm apart and back within one segment (its ends consistent) are caught
    between the ends: no reachable pose has those travels."""
    k = round(plan.segments[0].duration_s * MOTOR_RATE_HZ)
    bump = np.zeros(len(plan.motor_t_s))
    bump[: k + 1] = 200e-3 * np.sin(np.pi * np.arange(k + 1) / k) ** 2
    travel = plan.motor_travel_m.copy()
    travel[:, 1] += bump
    travel[:, 3] -= bump
    counts = np.rint(travel * default_robot().counts_per_m).astype(np.int64)
    out = limit_violations(replace(plan, motor_travel_m=travel, motor_counts=counts), default_robot())
    assert any("the streamed travel at t =" in m and "is not a state this robot can be in" in m for m in out), out


def test_a_schema_1_plan_file_is_read_with_typed_steps_and_its_scene():
    """A plan file of schema 1 (recorded before the typed steps) reads: ``step 2 (brace)`` becomes
    the brace step's segments, the summary's support the scene's; a malformed summary loses only
    its part of the scene."""
    import gzip

    from vine_plan.plan import plan_from_dict

    golden = Path(__file__).parent / "data" / "golden_plans" / "tasks__bracing.json.gz"
    d = json.loads(gzip.decompress(golden.read_bytes()))
    assert d["schema"] == "vine_plan.plan/1" and d["segments"][1]["kind"] == "step 2 (brace)"
    plan = plan_from_dict(d, "bracing.json")
    assert [(s.kind, s.step.index, s.step.kind) for s in plan.segments[:3]] == [
        ("move", 1, "grow_to"),
        ("move", 2, "brace"),
        ("inflate", 2, "brace"),
    ]
    assert [(p.step, p.distance_m) for p in plan.scene.supports] == [(2, pytest.approx(0.48))]
    d["summary"]["steps"][1]["support_mm"] = "far"
    assert plan_from_dict(d, "bracing.json").scene.supports == ()
    d["segments"][0]["kind"] = "step 1 (grow to)"
    with pytest.raises(InvalidInputError, match=r"segments\[0\]\.kind = 'step 1 \(grow to\)'"):
        plan_from_dict(d, "bracing.json")


@pytest.fixture(scope="module")
def stacking_doc():
    """A real task plan's file form (grasp, place, release, stow of the stacking problem)."""
    from vine_plan.planning.task_file import load_and_plan_task

    return json.dumps(
        load_and_plan_task(Path(__file__).parent.parent / "problems/tasks/stacking.toml")[1].plan.to_dict()
    )


def _mut(path, value):
    def f(d):
        *head, last = path
        for k in head:
            d = d[k]
        d[last] = value(d[last]) if callable(value) else value

    return f


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (
            _mut(("scene", "objects", 0, "solid", "dims_mm"), [64.0]),
            r"objects\[0\].solid.dims_mm = \[64.0\]: must be a list of 2 numbers",
        ),
        (_mut(("scene", "objects", 0, "solid", "shape"), "torus"), r"shape = 'torus': must be one of"),
        (_mut(("scene", "objects", 0, "solid", "frame"), lambda f: [f[0], f[0], f[0]]), "orthonormal"),
        (
            _mut(("scene", "objects", 0, "solid", "frame"), lambda f: [f[1], f[2], f[0]]),
            r"frame\[0\].*must be the axis",
        ),
        (_mut(("scene", "objects", 0, "step"), 2), r"objects\[0\].step = 2: must be a grasp step"),
        (_mut(("scene", "places", 0, "step"), 9), r"places\[0\].step = 9: must be a place step"),
        (_mut(("segments", 5, "step"), {"index": 1, "kind": "grasp"}), r"segments\[5\].step.*steps in order"),
        (_mut(("segments", 0, "step", "kind"), "Teleport!"), r"kind = 'Teleport!': must be a task step's kind"),
        (_mut(("segments", 0, "kind"), "teleport"), r"segments\[0\].kind = 'teleport': must be one of"),
    ],
    ids=[
        "cylinder-1-dim",
        "unknown-shape",
        "frame-not-orthonormal",
        "frame-not-axis",
        "object-step-not-grasp",
        "place-step-missing",
        "steps-backward",
        "step-kind-format",
        "segment-kind",
    ],
)
def test_a_malformed_scene_or_step_is_refused_naming_the_field(stacking_doc, mutate, message):
    """The scene and the steps are read as strictly as the rest: one InvalidInputError naming the field."""
    from vine_plan.plan import plan_from_dict

    d = json.loads(stacking_doc)
    assert plan_from_dict(json.loads(stacking_doc), "ok.json").scene.places  # the unmutated plan reads
    mutate(d)
    with pytest.raises(InvalidInputError, match=message):
        plan_from_dict(d, "bad.json")


def test_a_delivery_order_must_name_its_targets():
    import gzip

    from vine_plan.plan import plan_from_dict

    golden = Path(__file__).parent / "data" / "golden_plans" / "delivery__paper_two_payloads.json.gz"
    d = plan_from_dict(json.loads(gzip.decompress(golden.read_bytes())), "deliver").to_dict()
    d["scene"]["order"] = ["left", "nowhere"]
    with pytest.raises(InvalidInputError, match=r"order = \['left', 'nowhere'\]: must name distinct targets"):
        plan_from_dict(d, "bad.json")


def test_a_schema_1_file_with_schema_2_keys_is_refused():
    import gzip

    from vine_plan.plan import plan_from_dict

    golden = Path(__file__).parent / "data" / "golden_plans" / "tasks__bracing.json.gz"
    d = json.loads(gzip.decompress(golden.read_bytes()))
    d["scene"] = {}
    with pytest.raises(InvalidInputError, match=r"scene = '\.\.\.': is not a key of vine_plan\.plan/1"):
        plan_from_dict(d, "old.json")
