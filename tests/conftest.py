import os
import tempfile

# One fresh disk cache for the whole run (and the CLI processes it starts), never the user's.
os.environ.setdefault("VINE_PLAN_CACHE_DIR", tempfile.mkdtemp(prefix="vine_plan_test_cache_"))  # removed at the end

import numpy as np
import pytest
from hypothesis import strategies as st

from vine_plan.models.kinematics import TipState
from vine_plan.robot import default_robot


@pytest.fixture(scope="session")
def robot():
    return default_robot()


@pytest.fixture(scope="session")
def grasp_plan(robot):
    """The Table S2 strawberry's grasp plan (shared by the executor and viewer tests)."""
    from vine_plan.models.objects import load_object
    from vine_plan.planning.grasp import plan_grasp

    return plan_grasp(robot, load_object("problems/grasp/strawberry.toml")).plan


def tip_states():
    """Random tip states well inside the prototype's workspace (|bend| < ~40 deg)."""
    return st.builds(
        lambda x, y, z, zeta: TipState(np.array([x, y, z]), zeta),
        st.floats(-0.15, 0.15),
        st.floats(-0.15, 0.15),
        st.floats(0.2, 0.9),
        st.floats(-0.3, 0.3),
    )


def pytest_sessionfinish(session, exitstatus):
    import shutil
    from pathlib import Path

    if os.environ.get("PYTEST_XDIST_WORKER"):  # an xdist worker shares the run's cache: the controller removes it
        return
    own = Path(os.environ["VINE_PLAN_CACHE_DIR"])
    if own.name.startswith("vine_plan_test_cache_"):
        shutil.rmtree(own, ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``--dist loadgroup``), a module's tests run in one worker, so its
    module-level data (planned grasps) is computed once; tests marked with a group of their own
    (``ray``: one local Ray cluster at a time) keep it."""
    for item in items:
        if not any(True for _ in item.iter_markers("xdist_group")):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
