"""vine_plan: plan and execute manipulation for wall-retraction soft everting robots.

SI units inside (m, rad, s, N, Pa); files, CLI and plots speak mm, kPa and degrees.
"""

from vine_plan.errors import ExecutionError, InfeasibleError, InvalidInputError, VinePlanError
from vine_plan.models.kinematics import (
    FKResult,
    TipState,
    encoder_counts,
    forward_kinematics,
    ik_travel,
    ik_travel_casadi,
    membrane_point,
    spans,
    travel_to_counts,
    workspace_violations,
)
from vine_plan.models.membrane import Inventory, inventory, state_violations, tool_offsets
from vine_plan.models.modes import (
    Move,
    body_extension,
    cycling,
    eversion_growth,
    move_to,
    steering,
    wall_retraction,
)
from vine_plan.robot import AXES, RobotSpec, Tool, default_robot, load_robot

__version__ = "0.1.0"

__all__ = [
    "AXES",
    "ExecutionError",
    "FKResult",
    "InfeasibleError",
    "InvalidInputError",
    "Inventory",
    "Move",
    "RobotSpec",
    "TipState",
    "Tool",
    "VinePlanError",
    "__version__",
    "body_extension",
    "cycling",
    "default_robot",
    "encoder_counts",
    "eversion_growth",
    "forward_kinematics",
    "ik_travel",
    "ik_travel_casadi",
    "inventory",
    "load_robot",
    "membrane_point",
    "move_to",
    "spans",
    "state_violations",
    "steering",
    "tool_offsets",
    "travel_to_counts",
    "wall_retraction",
    "workspace_violations",
]
