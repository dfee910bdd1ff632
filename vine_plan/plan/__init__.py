"""The plan, in SI (:mod:`~vine_plan.plan.model`), its scene (:mod:`~vine_plan.plan.scene`),
its file read strictly (:mod:`~vine_plan.plan.read`; schema 1 upgraded by :mod:`~vine_plan.plan.v1`)
and what of it can be streamed to a robot (:mod:`~vine_plan.plan.check`)."""

from vine_plan.plan.model import (
    MOTOR_DT,
    MOTOR_RATE_HZ,
    PLAN_SCHEMA,
    PRESSURE_DT,
    PRESSURE_RATE_HZ,
    SEGMENT_KINDS,
    Plan,
    PlanState,
    Segment,
    StepRef,
    plan_to_dict,
)
from vine_plan.plan.read import check_plan_robot, load_plan, plan_from_dict
from vine_plan.plan.scene import Scene

__all__ = [
    "MOTOR_DT",
    "MOTOR_RATE_HZ",
    "PLAN_SCHEMA",
    "PRESSURE_DT",
    "PRESSURE_RATE_HZ",
    "SEGMENT_KINDS",
    "Plan",
    "PlanState",
    "Scene",
    "Segment",
    "StepRef",
    "check_plan_robot",
    "load_plan",
    "plan_from_dict",
    "plan_to_dict",
]
