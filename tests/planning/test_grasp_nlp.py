"""The grasp NLP as a built, inspectable problem: layouts, packing, a solve, the precheck."""

from pathlib import Path

import numpy as np
import pytest

from vine_plan.models.contact import RING_SAMPLES, torsion_lever
from vine_plan.models.grasp import torsional_capacity
from vine_plan.models.kinematics import TipState
from vine_plan.models.objects import load_object
from vine_plan.planning.grasp_checks import recheck_grasp
from vine_plan.planning.grasp_constraints import FINGER_FORCE, GEOM_VARS, MODES, TORUS_FORCE, variables
from vine_plan.planning.grasp_nlp import grasp_nlp
from vine_plan.planning.grasp_params import PARAMS, GraspParams
from vine_plan.planning.grasp_seed import bounds, initial_guesses
from vine_plan.planning.grasp_solve import CONVERGED, FEAS_TOL, Status, solve_grasp_nlp
from vine_plan.planning.vector_layout import VectorLayout
from vine_plan.robot import default_robot

R = default_robot()
HOME = TipState.home(R)
STRAWBERRY = load_object(Path("problems/grasp/strawberry.toml"))


@pytest.fixture(scope="module")
def strawberry_fingertip():
    """The strawberry held at the fingertips of the 120 mm set (paper Fig. 6B-C): the NLP, its
    parameters and its solution."""
    nlp = grasp_nlp(R, "fingers_120", "fingertip")
    prm = GraspParams(R, "fingers_120", STRAWBERRY, HOME)
    return nlp, prm, solve_grasp_nlp(nlp, prm)


@pytest.mark.parametrize("mode", ["enclosure", "fingertip"])
def test_build_names_every_variable_and_parameter_from_one_table(mode):
    """A built NLP names each decision variable and parameter, and the solver's vectors have exactly those sizes."""
    nlp = grasp_nlp(R, "fingers_120", mode)
    names = nlp.x_names
    assert names[: len(GEOM_VARS)] == GEOM_VARS
    held = [f"finger {f} {c}" for f in "RL" for c in FINGER_FORCE]
    loaded = [f"finger {f} {c}+" for f in "RL" for c in FINGER_FORCE[:4]]  # the loaded case: no pivot of its own
    assert [n for n in names if n.startswith("finger ")] == held + loaded
    torus = [n for n in names if n.startswith("torus ")]
    assert len(torus) == (2 * RING_SAMPLES * len(TORUS_FORCE) if mode == "enclosure" else 0)
    assert nlp.variables is variables(mode) and names == nlp.variables.element_names()
    # the solver's vectors carry two elastic slacks per constraint row and the two weights
    assert nlp.solver.size1_in(0) == len(names) + 2 * len(nlp.labels) and len(names) == nlp.lbx.size == nlp.ubx.size
    assert nlp.params is PARAMS and nlp.solver.size1_in(1) == PARAMS.size + 2
    sizes = dict(PARAMS.blocks)
    assert sizes["center"] == 3 and sizes["shape"] == 14 and sizes["ring_gate"] == RING_SAMPLES
    assert PARAMS.size == sum(sizes.values())
    assert len(nlp.labels) == nlp.lbg.size == nlp.ubg.size == nlp.g_fn.size1_out(0)
    assert "right finger friction cone" in nlp.labels


def test_parameters_pack_and_unpack_by_name():
    """An object's parameter vector reads back by name as the values it was packed from, and packs again to itself."""
    prm = GraspParams(R, "fingers_120", STRAWBERRY, HOME)
    v = PARAMS.unpack(prm.vector)
    assert list(v) == list(PARAMS.names)
    assert v["center"] == pytest.approx(STRAWBERRY.position_m)
    assert v["mu"] == STRAWBERRY.friction and v["mass"] == STRAWBERRY.mass_kg
    assert v["weight"] == pytest.approx(prm.weight_n) and v["up"] == pytest.approx(-prm.gravity)
    assert v["start_zeta"] == HOME.zeta_m and v["start_tip"] == pytest.approx(HOME.tip_m)
    assert np.array_equal(PARAMS.pack(v), prm.vector)


def test_variable_seeds_round_trip_through_their_names():
    """A starting point unpacks to named variables (here the seat on the torus ring) and packs back to itself."""
    nlp = grasp_nlp(R, "fingers_120", "enclosure")
    prm = GraspParams(R, "fingers_120", STRAWBERRY, HOME)
    x0 = initial_guesses(nlp, prm)[0]
    v = nlp.variables.unpack(x0)
    assert v["seat"] == prm.seat_m and v["t"] == 0.5
    assert np.array_equal(nlp.variables.pack(v), x0)


def test_packing_refuses_missing_unknown_and_missized_blocks():
    """Packing a vector by name refuses a missing block, an unknown one and one of the wrong size."""
    layout = VectorLayout([("a", 1), ("b", 2)])
    assert np.array_equal(layout.pack(a=1.0, b=[2.0, 3.0]), [1.0, 2.0, 3.0])
    assert np.array_equal(layout.pack({"b": [2.0, 3.0]}, fill=0.0), [0.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="missing"):
        layout.pack(a=1.0)
    with pytest.raises(ValueError, match="unknown"):
        layout.pack(a=1.0, b=[2.0, 3.0], c=4.0)
    with pytest.raises(ValueError, match="expected 2"):
        layout.pack(a=1.0, b=[2.0])
    with pytest.raises(ValueError, match="twice"):
        VectorLayout([("a", 1), ("a", 2)])


def test_strawberry_solves_optimal_within_its_constraints(strawberry_fingertip):
    """The strawberry's fingertip grasp solves to optimal and meets every constraint, bound and re-check."""
    nlp, prm, sol = strawberry_fingertip
    assert sol.status is Status.OPTIMAL and sol.feasible, sol.reason
    x = sol.stats["x"]
    lbx, ubx = bounds(nlp, prm)
    assert np.all(x >= lbx) and np.all(x <= ubx)
    g = np.asarray(nlp.g_fn(x, prm.vector)).ravel()
    assert np.all(g >= nlp.lbg - FEAS_TOL) and np.all(g <= nlp.ubg + FEAS_TOL)
    v = nlp.variables.unpack(x)
    assert sol.robustness == v["t"] and sol.seating_m == v["seat"]
    assert recheck_grasp(R, STRAWBERRY, sol) == []


def test_hopeless_object_is_refused_by_the_precheck_with_a_reason():
    """A ball wider than any enclosure of the 120 mm set is refused before IPOPT runs, saying why."""
    obj = load_object(Path("problems/grasp/beach_ball.toml"))
    nlp = grasp_nlp(R, "fingers_120", "enclosure")
    sol = solve_grasp_nlp(nlp, GraspParams(R, "fingers_120", obj, HOME))
    assert sol.status is Status.PRECHECK_FAILED and not sol.feasible
    assert "exceeds the largest enclosable" in sol.reason
    assert sol.stats["iterations"] == 0


def test_nlp_torsional_capacity_is_the_model_function(strawberry_fingertip):
    """The largest torsion the NLP's friction cone admits at a finger contact is models.grasp.torsional_capacity."""
    nlp, prm, sol = strawberry_fingertip
    row = nlp.labels.index("right finger friction cone")
    e = torsion_lever(R.contact_patch_m)
    normal = 1.3

    def margin(torsion_nm):
        x = sol.stats["x"].copy()
        x[nlp.variables.index("finger R N")] = normal
        x[nlp.variables.index("finger R T")] = 0.0
        x[nlp.variables.index("finger R S")] = 0.0
        x[nlp.variables.index("finger R tau")] = torsion_nm / e  # the variable is the torsion over the lever
        return float(np.asarray(nlp.g_fn(x, prm.vector)).ravel()[row])

    lo, hi = 0.0, 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if margin(mid) >= 0 else (lo, mid)
    # the NLP smooths the cone's norm by 1e-6 N², which moves its edge by ~1e-6 relative
    assert lo == pytest.approx(torsional_capacity(STRAWBERRY.friction, R.contact_patch_m, normal), rel=1e-5)


@pytest.mark.parametrize("mode", MODES)
def test_the_elastic_problem_is_zero_at_a_grasp(mode):
    """The least-violation problem of the same solver, started at the grasp NLP's own answer,
    stays there: the total violation of a feasible point is zero."""
    nlp = grasp_nlp(R, "fingers_120", mode)
    prm = GraspParams(R, "fingers_120", STRAWBERRY, HOME)
    lbx, ubx = bounds(nlp, prm)
    sol = solve_grasp_nlp(nlp, prm)
    assert sol.feasible
    out, st = nlp.solve(sol.stats["x"], prm.vector, lbx, ubx, elastic=True)
    assert st["success"] and out["f"] < 1e-5


def test_the_elastic_problem_converges_above_zero_where_no_grasp_is():
    """The domino box (paper Table S2) at the 120 mm fingertips: the grasp NLP stops at its
    iteration limit, the least-violation problem converges from every seed to the same positive
    total, which is the sum of the rows' violations at its point; the candidate is infeasible
    on that basis."""
    nlp = grasp_nlp(R, "fingers_120", "fingertip")
    prm = GraspParams(R, "fingers_120", load_object(Path("problems/grasp/domino_box.toml")), HOME)
    lbx, ubx = bounds(nlp, prm)
    totals = []
    for x0 in initial_guesses(nlp, prm):
        out, st = nlp.solve(x0, prm.vector, lbx, ubx, elastic=True)
        assert st["return_status"] in CONVERGED
        g = np.asarray(nlp.g_fn(out["x"], prm.vector)).ravel()
        total = float(np.sum(np.maximum(nlp.lbg - g, 0) + np.maximum(g - nlp.ubg, 0)))
        assert out["f"] == pytest.approx(total, rel=1e-3, abs=1e-6)
        totals.append(out["f"])
    assert min(totals) > 0.1 and max(totals) == pytest.approx(min(totals), rel=1e-3)
    sol = solve_grasp_nlp(nlp, prm)
    assert sol.status is Status.INFEASIBLE and sol.basis == "converged"
    assert sol.stats["phases"][0][:2] == ("grasp", "Maximum_Iterations_Exceeded")
    assert sol.min_violation == pytest.approx(min(totals), rel=1e-3)


def test_an_nlp_read_back_from_the_disk_cache_has_the_formulations_own_layout():
    """A candidate's NLP loaded from the disk cache (as another process, or an xdist worker, finds
    it) is laid out by the formulation's own variable table, the very object a fresh build uses."""
    from vine_plan.planning import grasp_nlp as gn

    gn.grasp_nlp(R, "fingers_70", "fingertip")  # built here or read back: it is on disk now
    key = (R.hash, "fingers_70", "fingertip")
    kept = gn._CACHE.pop(key)
    try:
        again = gn.grasp_nlp(R, "fingers_70", "fingertip")
        assert again is not kept and again.form in ("serialized", "compiled")
        assert again.variables is variables("fingertip") and again.params is PARAMS
    finally:
        gn._CACHE[key] = kept
