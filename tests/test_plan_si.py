"""The plan in memory is SI and typed (issue 24): its readers never convert mm or kPa of it.

mm and kPa are the plan file's units; they appear only in ``vine_plan/plan/``'s file functions.
"""

import ast
import dataclasses
import typing
from pathlib import Path

import numpy as np
import pytest

from vine_plan.models.kinematics import TipState
from vine_plan.plan import SEGMENT_KINDS, Plan, PlanState, Scene, Segment, StepRef
from vine_plan.plan.scene import Solid

PKG = Path(__file__).resolve().parents[1] / "vine_plan"
FILE_FORM = {
    "motor_travel_mm",
    "pressure_kpa",
    "tip_path_mm",
    "tools_zeta_mm",
    "pressure_target_kpa",
    "pressure_kpa_at",
}
"""The in-memory names of schema 1's plan (its file form): gone from the Plan."""


def _unit_ok(name: str) -> bool:
    return not name.endswith(("_mm", "_kpa", "_deg", "_g"))


@pytest.mark.parametrize("cls", [Plan, Segment, PlanState, StepRef, Scene, Solid])
def test_the_plans_public_fields_carry_si_units(cls):
    names = [f.name for f in dataclasses.fields(cls)] + [n for n, v in vars(cls).items() if isinstance(v, property)]
    assert names and all(_unit_ok(n) for n in names), names


def test_the_plans_fields_are_typed_si_values(plan_of_ball):
    plan = plan_of_ball
    hints = typing.get_type_hints(Plan)
    assert hints["start"] is PlanState and isinstance(plan.start.state, TipState)
    assert set(plan.start_pressure_pa) == set(plan.pressure_channels)
    assert plan.motor_travel_m.shape == plan.motor_counts.shape and plan.tip_path_m.shape[1] == 3
    assert np.abs(plan.motor_travel_m).max() < 2.0  # metres, not millimetres
    assert plan.pressure_pa.max() > 1e3  # pascals, not kilopascals
    for s in plan.segments:
        assert s.kind in SEGMENT_KINDS and s.step is None and isinstance(s.end.state, TipState)
        assert all(abs(v) < 2.0 for v in s.tools_zeta_m.values())
    assert isinstance(plan.scene, Scene) and plan.scene.objects[0].solid.dims_m[0] < 1.0


def _plan_conversions(source: str) -> list[str]:
    """Where a source reads a plan in its file form: a schema 1 name, or a state subscripted
    like the file's dict (``seg.end["tip_mm"]``)."""
    out = []
    for n in ast.walk(ast.parse(source)):
        if isinstance(n, ast.Attribute) and n.attr in FILE_FORM:
            out.append(f"line {n.lineno}: .{n.attr}")
        if isinstance(n, ast.Subscript) and isinstance(n.value, ast.Attribute) and n.value.attr in ("start", "end"):
            out.append(f"line {n.lineno}: .{n.value.attr}[...]")
    return out


@pytest.mark.parametrize("layer", ["exec", "planning", "view", "viz"])
def test_no_reader_converts_the_plans_mm_or_kpa(layer):
    bad = {
        str(p.relative_to(PKG)): found
        for p in sorted((PKG / layer).rglob("*.py"))
        if (found := _plan_conversions(p.read_text(encoding="utf-8")))
    }
    assert not bad, bad


def test_the_conversion_check_sees_a_file_form_read():
    """Not vacuous: schema 1's idioms are found."""
    src = 'a = seg.end["tip_mm"]\nb = plan.motor_travel_mm * MM\nc = plan.start.state\n'
    assert _plan_conversions(src) == ["line 1: .end[...]", "line 2: .motor_travel_mm"]


@pytest.fixture(scope="module")
def plan_of_ball():
    from vine_plan.models.objects import load_object
    from vine_plan.planning.grasp import plan_grasp
    from vine_plan.robot import default_robot

    return plan_grasp(default_robot(), load_object(PKG.parent / "problems/grasp/ball.toml")).plan
