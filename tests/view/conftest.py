import pytest


@pytest.fixture(scope="session")
def plan_file(grasp_plan, tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "strawberry.json"
    grasp_plan.save(path)
    return path
