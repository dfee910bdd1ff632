import numpy as np
import pytest

from vine_plan.models.kinematics import TipState
from vine_plan.planning.builder import PlanBuilder


@pytest.fixture(scope="session")
def short_plan(robot):
    """Extend 20 mm while cycling 10 mm, and back: about 2 s, every axis moving."""
    h = TipState.home(robot)
    b = PlanBuilder(robot, h)
    b.move("move", TipState(h.tip_m + np.array([0, 0, 0.02]), 0.01))
    b.move("move", h)
    return b.build("task")


def plan_start(plan):
    return plan.start.state, dict(plan.start_pressure_pa)


@pytest.fixture(scope="session")
def grow_plan_file(robot, tmp_path_factory):
    """Grow 120 mm (about 4 s), then steer, as a file: a kill at 1-2 s falls in the first segment, mid-motion."""
    h = TipState.home(robot)
    b = PlanBuilder(robot, h)
    b.move("move", TipState(h.tip_m + np.array([0.0, 0.0, 0.12]), 0.0))
    b.move("move", TipState(h.tip_m + np.array([0.02, 0.0, 0.12]), 0.0))
    return b.build("task").save(tmp_path_factory.mktemp("grow") / "plan.json")
