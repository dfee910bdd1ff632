import pytest

from vine_plan.models.objects import load_object
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot


@pytest.fixture(scope="session")
def robot():
    return default_robot()


@pytest.fixture(scope="session")
def grasp_plan(robot):
    return plan_grasp(robot, load_object("problems/grasp/strawberry.toml")).plan


@pytest.fixture(scope="session")
def plan_file(grasp_plan, tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "strawberry.json"
    grasp_plan.save(path)
    return path
