import numpy as np
import pytest

from vine_plan.models.kinematics import TipState
from vine_plan.planning.builder import PlanBuilder


@pytest.fixture(scope="session")
def short_plan(robot):
    """Extend 20 mm while cycling 10 mm, and back: about 2 s, every axis moving."""
    h = TipState.home(robot)
    b = PlanBuilder(robot, h)
    b.move("out", TipState(h.tip_m + np.array([0, 0, 0.02]), 0.01))
    b.move("back", h)
    return b.build("task")


def plan_start(plan):
    start = TipState(np.array(plan.start["tip_mm"]) * 1e-3, plan.start["zeta_mm"] * 1e-3)
    pressures = {k: v * 1e3 for k, v in plan.start["pressure_kpa"].items()}
    return start, pressures
