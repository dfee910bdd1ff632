"""vine_plan: plan and execute manipulation for wall-retraction soft everting robots.

SI units inside (m, rad, s, N, Pa); files, CLI and plots speak mm, kPa and degrees.

The names below are imported on first use, so ``import vine_plan`` (and the CLI) pays only
for what a call needs.
"""

_EXPORTS = {
    "AXES": "vine_plan.robot.spec",
    "DryRunBackend": "vine_plan.exec.backend",
    "ExecConfig": "vine_plan.exec.executor",
    "ExecutionError": "vine_plan.errors",
    "Executor": "vine_plan.exec.executor",
    "FKResult": "vine_plan.models.kinematics",
    "GraspResult": "vine_plan.planning.grasp",
    "InfeasibleError": "vine_plan.errors",
    "InvalidInputError": "vine_plan.errors",
    "Inventory": "vine_plan.models.membrane",
    "Move": "vine_plan.models.modes",
    "ObjectSpec": "vine_plan.models.objects",
    "Plan": "vine_plan.plan",
    "PlanBuilder": "vine_plan.planning.builder",
    "RobotSpec": "vine_plan.robot.spec",
    "RunResult": "vine_plan.exec.executor",
    "RunStatus": "vine_plan.exec.executor",
    "SimBackend": "vine_plan.exec.backend",
    "TipState": "vine_plan.models.kinematics",
    "Tool": "vine_plan.robot.spec",
    "VinePlanError": "vine_plan.errors",
    "VirtualClock": "vine_plan.exec.backend",
    "body_extension": "vine_plan.models.modes",
    "cycling": "vine_plan.models.modes",
    "default_robot": "vine_plan.robot",
    "encoder_counts": "vine_plan.models.kinematics",
    "eversion_growth": "vine_plan.models.modes",
    "forward_kinematics": "vine_plan.models.kinematics",
    "ik_travel": "vine_plan.models.kinematics",
    "ik_travel_casadi": "vine_plan.models.kinematics",
    "inventory": "vine_plan.models.membrane",
    "load_and_plan_task": "vine_plan.planning.task_file",
    "load_delivery": "vine_plan.planning.delivery",
    "load_object": "vine_plan.models.objects",
    "load_plan": "vine_plan.plan",
    "load_robot": "vine_plan.robot",
    "membrane_point": "vine_plan.models.kinematics",
    "move_to": "vine_plan.models.modes",
    "plan_grasp": "vine_plan.planning.grasp",
    "plan_task": "vine_plan.planning.task_file",
    "preposition": "vine_plan.planning.delivery",
    "schedule": "vine_plan.planning.delivery",
    "spans": "vine_plan.models.kinematics",
    "state_violations": "vine_plan.models.membrane",
    "steering": "vine_plan.models.modes",
    "tool_offsets": "vine_plan.models.membrane",
    "travel_to_counts": "vine_plan.models.kinematics",
    "wall_retraction": "vine_plan.models.modes",
    "workspace_violations": "vine_plan.models.kinematics",
}
"""Public name -> the module that defines it (imported on first use, PEP 562)."""

__version__ = "0.7.0"

__all__ = [
    "AXES",
    "DryRunBackend",
    "ExecConfig",
    "ExecutionError",
    "Executor",
    "FKResult",
    "GraspResult",
    "InfeasibleError",
    "InvalidInputError",
    "Inventory",
    "Move",
    "ObjectSpec",
    "Plan",
    "PlanBuilder",
    "RobotSpec",
    "RunResult",
    "RunStatus",
    "SimBackend",
    "TipState",
    "Tool",
    "VinePlanError",
    "VirtualClock",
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
    "load_and_plan_task",
    "load_delivery",
    "load_object",
    "load_plan",
    "load_robot",
    "membrane_point",
    "move_to",
    "plan_grasp",
    "plan_task",
    "preposition",
    "schedule",
    "spans",
    "state_violations",
    "steering",
    "tool_offsets",
    "travel_to_counts",
    "wall_retraction",
    "workspace_violations",
]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'vine_plan' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
