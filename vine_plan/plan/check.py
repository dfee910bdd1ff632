"""What can be streamed to a robot: a plan checked against the robot's limits and kinematics
before any backend opens (the counts the drives will get, their derivatives, the membrane
inventory, reachable poses along the way, pressures and their slew, tool offsets)."""

from __future__ import annotations

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.plan.model import MOTOR_DT, PRESSURE_DT, Plan
from vine_plan.plan.read import check_plan_robot
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.units import KPA, MM

KINEMATIC_STRIDE = 25
"""Every this many motor samples (0.25 s: at most 10 mm of motion at 40 mm/s) the streamed travel
is solved for a pose (forward kinematics) that must exist and be reachable."""


def _kinematic_violations(plan: Plan, robot: RobotSpec) -> list[str]:
    """Every segment end must be a state the robot can be in, and the streamed travel there the
    travel the kinematics give for it (within 1 mm): travel that no body pose explains (a tail
    paid out alone, say) is refused."""
    from vine_plan.models.kinematics import TipState, forward_kinematics, ik_travel
    from vine_plan.models.membrane import state_violations

    home = TipState.home(robot)
    dt = MOTOR_DT
    guess = None
    n = len(plan.motor_travel_m)
    for k in [*range(0, n, KINEMATIC_STRIDE), n - 1]:
        fk = forward_kinematics(robot, home, plan.motor_travel_m[k], guess=guess)
        bad = [] if fk.success else ["the five travels have no common pose"]
        bad = bad or ([f"no body pose explains it ({fk.residual_m / MM:.1f} mm apart)"] if fk.residual_m > 1e-3 else [])
        bad = bad or state_violations(robot, fk.state)
        if bad:
            return [
                f"the streamed travel at t = {plan.motor_t_s[k]:.2f} s is not a state this robot can be in: {bad[0]}"
            ]
        guess = fk.state
    for i, seg in enumerate(plan.segments):
        end = seg.end.state
        bad = state_violations(robot, end)
        if bad:
            return [f"segments[{i}].end is not a state this robot can be in: {bad[0]}"]
        k = min(round(seg.t_end_s / dt), n - 1)
        want = ik_travel(robot, home, end.tip_m, end.zeta_m)
        off = np.abs(plan.motor_travel_m[k] - want)
        if off.max() > 1e-3:
            j = int(np.argmax(off))
            return [
                f"motor_setpoints.travel_mm[{k}][{j}] = {plan.motor_travel_m[k, j] / MM:.3f}: segments[{i}] ends at a "
                f"state whose {AXES[j]} travel is {want[j] / MM:.3f} mm (travel no body pose explains)"
            ]
    return []


def limit_violations(plan: Plan, robot: RobotSpec, tol: float = 1e-6) -> list[str]:
    """Why a plan cannot be streamed to this robot (empty when it can). The streamed encoder
    counts must be the plan's travel converted (within one count), so the travel's velocity,
    acceleration and jerk (finite differences at the motor rate) bound what the drives get:
    within the robot's limits; the membrane inventory
    within the spool and reservoirs at every sample; the motion ending at rest; pressures
    within their channels' ranges and slew rates; tool offsets those of the segment ends."""
    out: list[str] = []
    cpm = np.asarray(robot.counts_per_m, float)
    counts = plan.motor_counts.astype(float)
    expect = np.rint(plan.motor_travel_m * cpm)
    off = np.abs(counts - expect) > 1.0 + 1e-9
    if off.any():
        i, k = np.argwhere(off)[0]
        out.append(
            f"motor_setpoints.counts[{i}][{k}] = {int(counts[i, k])}: is not travel_mm x counts/m "
            f"({int(expect[i, k])} counts for {plan.motor_travel_m[i, k] / MM:g} mm on axis {AXES[k]})"
        )
        return out
    dt = MOTOR_DT
    # the counts are the travel within one count (checked above); the derivatives are checked on
    # the travel, exact to its 1e-6 mm rounding, so count quantization cannot hide a 30 % excess
    x = plan.motor_travel_m
    q = 1e-9  # the file's rounding of travel_mm [m]
    for order, (name, limit, unit, slack) in enumerate(
        (
            ("velocity", robot.velocity_m_s, "mm/s", 1.0),
            ("acceleration", robot.acceleration_m_s2, "mm/s^2", 2.0),
            ("jerk", robot.jerk_m_s3, "mm/s^3", 4.0),
        ),
        start=1,
    ):
        if len(x) <= order:
            break
        deriv = np.diff(x, n=order, axis=0) / dt**order
        allowed = np.asarray(limit) * (1 + tol) + slack * q / dt**order + 1e-9
        bad = np.abs(deriv) > allowed
        if bad.any():
            i, k = np.argwhere(bad)[0]
            out.append(
                f"axis {AXES[k]} exceeds its {name} limit at t = {plan.motor_t_s[i]:.2f} s: "
                f"{abs(deriv[i, k]) / MM:.1f} {unit} > {limit[k] / MM:g} {unit}"
            )
    travel = plan.motor_travel_m
    spool = robot.spool_stock_m - travel[:, 0]
    reservoir = robot.reservoir_home_m - travel[:, 1:]
    if spool.min() < -1e-6:
        i = int(np.argmin(spool))
        out.append(
            f"out of membrane on the tail spool at t = {plan.motor_t_s[i]:.2f} s (needs {-spool[i] / MM:.1f} mm more)"
        )
    if reservoir.min() < -1e-6 or reservoir.max() > robot.reservoir_capacity_m + 1e-6:
        i, k = np.argwhere((reservoir < -1e-6) | (reservoir > robot.reservoir_capacity_m + 1e-6))[0]
        out.append(
            f"wall reservoir w{k + 1} leaves 0-{robot.reservoir_capacity_m / MM:g} mm at t = {plan.motor_t_s[i]:.2f} s"
        )
    if len(x) > 1:
        # a jerk-limited stop still moves j dt^3 / 6 in its last period: the end velocity is
        # at rest when the last step's mean velocity is below j dt^2 / 2 (plus one count)
        v_end = np.abs(x[-1] - x[-2]) / dt
        if np.any(v_end > 0.5 * np.asarray(robot.jerk_m_s3) * dt * dt * 1.01 + 1e-12):
            out.append("the plan does not end at rest")
    pdt = PRESSURE_DT
    for j, ch in enumerate(plan.pressure_channels):
        c = robot.pressure.get(ch)
        if c is None:
            out.append(f"pressure channel {ch!r} is not on this robot")
            continue
        col = plan.pressure_pa[:, j]
        if col.min() < c.min_pa - 1e-3 or col.max() > c.max_pa + 1e-3:
            out.append(f"pressure {ch} leaves {c.min_pa / KPA:g}-{c.max_pa / KPA:g} kPa")
        if len(col) > 1:
            rate = np.abs(np.diff(col)) / pdt
            if rate.max() > c.rate_pa_s * (1 + 1e-3) + 1e-3 / pdt:
                i = int(np.argmax(rate))
                out.append(
                    f"pressure {ch} changes at {rate[i] / KPA:.1f} kPa/s at t = {plan.pressure_t_s[i]:.2f} s, "
                    f"beyond its regulator's {c.rate_pa_s / KPA:g} kPa/s"
                )
    out += _kinematic_violations(plan, robot)
    for i, seg in enumerate(plan.segments):
        for tool in robot.tools:
            want = seg.end.state.zeta_m + tool.material_m
            have = seg.tools_zeta_m.get(tool.name)
            if have is None or abs(have - want) > 1e-6:
                shown = None if have is None else round(have / MM, 6)
                out.append(
                    f"segments[{i}].tools_zeta_mm.{tool.name} = {shown!r}: the tool is at {want / MM:.3f} mm "
                    "(the segment end's zeta plus its material position)"
                )
                break
    return out


def check_streamable(robot: RobotSpec, plan: Plan) -> None:
    """Refuse (one InvalidInputError line) a plan made for another robot, or whose streamed
    counts break the robot's limits (:func:`limit_violations`)."""
    check_plan_robot(plan, robot)
    bad = limit_violations(plan, robot)
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise InvalidInputError(f"the plan cannot be streamed to robot {robot.name!r}: {bad[0]}{more}")
