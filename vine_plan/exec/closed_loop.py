"""Closed-loop correction at a segment end: the measured tip pose back to the planned one.

The encoders' estimate of the state is forward kinematics of the counts (absolute travel
from home); the measured pose (tip tracker, membrane offset) is taken through inverse
kinematics to the planned segment end, giving a short extra move (timed by ruckig) and an
offset kept for the rest of the plan. A correction larger than a maximum is refused with a
reason: the executor aborts instead of commanding it.
"""

from __future__ import annotations

import numpy as np

from vine_plan.models.kinematics import TipState, counts_to_travel, forward_kinematics, ik_travel, travel_to_counts
from vine_plan.plan import Plan
from vine_plan.planning.timing import time_motion
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.units import MM


def correction(robot: RobotSpec, threshold_mm: float, max_mm: float, plan: Plan, seg: int, fb, meas):
    """None (no measurement, or a residual below ``threshold_mm``), a reason string (a correction
    beyond ``max_mm`` on some axis), or (offset [counts] (5,), setpoints, info for the log)."""
    if meas is None:
        return None
    s = plan.segments[seg]
    planned = s.end.state
    # counts are absolute (travel from home): the encoders' own estimate of the state
    travel = counts_to_travel(robot, fb.counts)
    est = forward_kinematics(robot, TipState.home(robot), travel, guess=planned).state
    measured = TipState(np.asarray(meas[1], float), float(meas[2]) if meas[2] is not None else est.zeta_m)
    delta = ik_travel(robot, measured, planned.tip_m, planned.zeta_m)
    if np.max(np.abs(delta)) < threshold_mm * MM:
        return None
    dcounts = travel_to_counts(robot, delta)
    big = np.abs(delta) / MM
    if np.max(big) > max_mm:
        i = int(np.argmax(big))
        return (
            f"closed-loop correction at the end of segment {seg} ({s.kind}) would move axis {AXES[i]} by "
            f"{big[i]:.2f} mm, more than the maximum {max_mm} mm: not commanded "
            "(check the tracker and the robot)"
        )
    motion = time_motion(robot, delta)
    base = fb.counts.astype(np.int64)
    setpoints = [base + travel_to_counts(robot, p) for p in motion.position_m[1:]]
    info = {
        "segment": seg,
        "kind": s.kind,
        "tip_error_mm": round(float(np.linalg.norm(measured.tip_m - planned.tip_m)) / MM, 4),
        "zeta_error_mm": round((measured.zeta_m - planned.zeta_m) / MM, 4),
        "correction_mm": np.round(delta / MM, 4).tolist(),
    }
    return dcounts, setpoints, info
