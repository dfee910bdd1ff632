"""PlanBuilder (planning/builder.py): checked, timed segments sampled into a Plan."""

import numpy as np
import pytest

from vine_plan.errors import InfeasibleError
from vine_plan.models.kinematics import TipState, ik_travel
from vine_plan.models.modes import walls_held_zeta
from vine_plan.plan import StepRef
from vine_plan.planning.builder import PlanBuilder
from vine_plan.planning.timing import MOTOR_DT, PRESSURE_DT
from vine_plan.robot import default_robot
from vine_plan.units import KPA, MM

R = default_robot()
HOME = TipState.home(R)


def _grown(z_mm: float = 450.0) -> TipState:
    tip = np.array([0.0, 0.0, z_mm]) * MM
    return TipState(tip, walls_held_zeta(R, HOME, tip))


def test_a_move_is_a_segment_from_the_current_state_to_the_target():
    """A move appends one segment whose start is the builder's state and whose end is the target
    (tip and membrane offset), timed from the previous segment's end; the builder then stands at
    the target."""
    b = PlanBuilder(R, HOME)
    a, c = _grown(450), TipState(np.array([20.0, 0.0, 450.0]) * MM, _grown(450).zeta_m + 0.01)
    m1 = b.move("approach", a, "first")
    b.move("move", c, "second", step=StepRef(2, "tilt"))
    s1, s2 = b.segments
    assert (s1.kind, s1.note, s2.kind, s2.note) == ("approach", "first", "move", "second")
    assert (s1.step, s2.step, s2.label) == (None, StepRef(2, "tilt"), "step 2 (tilt)")
    assert s1.start.state.tip_m == pytest.approx(HOME.tip_m, abs=1e-9) and s1.start.state.zeta_m == pytest.approx(0.0)
    assert s1.end.state.tip_m == pytest.approx(a.tip_m, abs=1e-9) and s1.end.state.zeta_m == pytest.approx(a.zeta_m)
    assert s2.start.counts == s1.end.counts and s2.end.state.tip_m == pytest.approx(c.tip_m, abs=1e-9)
    assert s1.duration_s == pytest.approx(m1.duration_s) and s1.duration_s > 0
    assert s2.t_start_s == pytest.approx(s1.duration_s)
    assert np.allclose(b.state.tip_m, c.tip_m) and b.state.zeta_m == pytest.approx(c.zeta_m)
    tool = R.tools[0]
    assert s2.tools_zeta_m[tool.name] == pytest.approx(c.zeta_m + tool.material_m)


def test_a_hold_ramps_a_pressure_at_its_channel_rate_with_the_motors_still():
    """A hold is a pressure-only segment: its duration is |Δp| / rate of the channel, the 50 Hz
    setpoints ramp linearly from the old to the new pressure, and the motors do not move."""
    b = PlanBuilder(R, HOME)
    ch = R.tools_of("finger_set")[0].pressure_channel
    rate = R.pressure[ch].rate_pa_s
    b.hold("inflate", {ch: 30 * KPA}, "inflate")
    seg = b.segments[0]
    assert seg.duration_s == pytest.approx(30 * KPA / rate, abs=MOTOR_DT)
    assert seg.start.counts == seg.end.counts and seg.pressure_target_pa[ch] == pytest.approx(30 * KPA)
    plan = b.build("test")
    p = plan.pressure_pa[:, plan.pressure_channels.index(ch)] / KPA
    assert p[0] == 0 and p[-1] == pytest.approx(30) and np.all(np.diff(p) >= -1e-12)
    assert np.diff(p).max() == pytest.approx(rate / KPA * PRESSURE_DT)
    assert np.ptp(plan.motor_travel_m, axis=0) == pytest.approx(np.zeros(5))


def test_pressures_ramp_during_a_move_which_lasts_at_least_the_ramp():
    """A move with pressure targets ramps them during the motion; it lasts at least the ramp."""
    b = PlanBuilder(R, HOME)
    rate = R.pressure["body"].rate_pa_s
    start_p = b.pressure["body"]
    b.move("approach", _grown(310), pressures_pa={"body": 30 * KPA})
    assert b.segments[0].duration_s >= (30 * KPA - start_p) / rate - MOTOR_DT
    assert b.pressure["body"] == 30 * KPA and b.segments[0].pressure_target_pa["body"] == pytest.approx(30 * KPA)


def test_build_samples_the_motors_at_100_hz_and_ends_at_rest_at_the_target():
    """build() gives motor setpoints every 10 ms and pressures every 20 ms from 0 to the plan's
    duration; the last motor sample is the last target's travel from home and the motors end at
    rest (the last samples repeat)."""
    b = PlanBuilder(R, HOME)
    b.move("move", _grown(450))
    b.hold("inflate", {"finger_a": 20 * KPA})
    b.move("move", _grown(350))
    plan = b.build("test", {"what": "test"})
    assert np.diff(plan.motor_t_s) == pytest.approx(np.full(len(plan.motor_t_s) - 1, MOTOR_DT))
    assert np.diff(plan.pressure_t_s) == pytest.approx(np.full(len(plan.pressure_t_s) - 1, PRESSURE_DT))
    total = sum(s.duration_s for s in plan.segments)
    assert plan.duration_s == pytest.approx(total) and plan.pressure_t_s[-1] <= total + 1e-9
    end = ik_travel(R, HOME, b.state.tip_m, b.state.zeta_m)
    assert plan.motor_travel_m[-1] == pytest.approx(end, abs=1e-9)
    assert plan.motor_travel_m[-1] == pytest.approx(plan.motor_travel_m[-2], abs=1e-6)
    assert plan.motor_travel_m[0] == pytest.approx(np.zeros(5), abs=1e-12)
    assert plan.kind == "test" and plan.summary == {"what": "test"} and plan.robot_hash == R.hash
    assert plan.start_pressure_pa["finger_a"] == 0 and plan.pressure_pa[-1, 1] == pytest.approx(20 * KPA)


def test_an_infeasible_move_raises_naming_the_step_and_the_reason():
    """A move beyond the workspace raises InfeasibleError naming the segment, its step and why,
    and leaves the builder where it was."""
    b = PlanBuilder(R, HOME)
    far = TipState(np.array([0.0, 0.0, 1500.0]) * MM, 0.0)
    with pytest.raises(InfeasibleError) as e:
        b.move("move", far, step=StepRef(3, "grow_to"))
    msg = str(e.value)
    assert "segment 1 (step 3 (grow_to)) is infeasible" in msg and "length" in msg
    assert all(r.startswith("step 3 (grow_to): ") for r in e.value.reasons)
    assert not b.segments and np.allclose(b.state.tip_m, HOME.tip_m)


def test_an_infeasible_start_or_pressure_is_refused():
    """A start state outside the workspace, or a pressure outside its channel's range, raises
    InfeasibleError with the reason."""
    with pytest.raises(InfeasibleError, match="the start state is infeasible"):
        PlanBuilder(R, TipState(np.array([0.0, 0.0, 1500.0]) * MM, 0.0))
    b = PlanBuilder(R, HOME)
    with pytest.raises(InfeasibleError, match="finger_a pressure 80 kPa is outside 0-50 kPa"):
        b.hold("inflate", {"finger_a": 80 * KPA})


def test_a_segment_kind_outside_the_plan_kinds_is_refused():
    """Segment kinds are typed: a display string such as ``step 3 (grow_to)`` is not a kind."""
    b = PlanBuilder(R, HOME)
    with pytest.raises(ValueError, match="segment kind 'step 3 \\(grow_to\\)'"):
        b.move("step 3 (grow_to)", _grown(450))
