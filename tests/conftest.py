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

    own = Path(os.environ["VINE_PLAN_CACHE_DIR"])
    if own.name.startswith("vine_plan_test_cache_"):
        shutil.rmtree(own, ignore_errors=True)
