"""The contact-force SOCP (Clarabel) on the contact model's contacts, against its cvxpy statement."""

import numpy as np
import pytest

from vine_plan.models.contact import RING_SAMPLES, Contact
from vine_plan.planning.forces import check_contact_forces

R_PATCH = 0.005


def _finger(sign, squeeze_n, passive_nm=0.0, x=0.03):
    """A finger whose base is 0.1 m below its contact at (±x, 0.1, 0), pressing along ∓x."""
    point = np.array([sign * x, 0.1, 0.0])
    base = np.array([sign * x, 0.0, 0.0])
    m_a = squeeze_n * 0.1  # the squeeze's moment about the base (lever 0.1 m)
    return Contact(
        f"finger {'R' if sign > 0 else 'L'}",
        point,
        np.array([-sign, 0.0, 0.0]),
        0.0,
        10.0,
        base,
        sign,
        m_a,
        passive_nm,
        10 * 0.1,
        0.1,
    )


def _ring(gap=0.01):
    return [Contact("torus", np.array([0.0, 0.05, 0.0]), np.array([0.0, 1.0, 0.0]), gap, 50.0)] * RING_SAMPLES


def _check(contacts, weight, mu=0.5):
    return check_contact_forces(contacts, np.array([0.0, 0.1, 0.0]), np.asarray(weight, float), mu, R_PATCH)


def test_a_pinch_holds_up_to_twice_mu_times_its_squeeze_across_the_finger_plane():
    """Squeeze N at both fingers: a weight across the plane is held up to 2μN, no more; the
    margin (extra load in every direction) falls as the weight grows."""
    pinch = [_finger(1, 2.0, 0.1), _finger(-1, 2.0, 0.1), *_ring()]
    light, heavy = _check(pinch, [0, 0, -0.5]), _check(pinch, [0, 0, -1.9])
    assert light.holds_weight and heavy.holds_weight and light.margin_n > heavy.margin_n + 0.1
    assert not _check(pinch, [0, 0, -2.1]).holds_weight  # 2 μ N = 2 N


def test_a_pinch_without_passive_stiffness_has_no_margin_along_its_line():
    """With the squeeze fixed by the pressure and no pivot compliance, a push along the squeeze
    line cannot be balanced: the grasp holds its weight but has no margin."""
    f = _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], [0, 0, -0.5])
    assert f.holds_weight and f.margin_n == pytest.approx(0.0, abs=1e-6)


def test_reported_forces_hold_the_weight_inside_the_cones():
    """The weight-alone forces balance the weight and its moment, each inside its friction cone."""
    pinch = [_finger(1, 2.0), _finger(-1, 2.0), *_ring()]
    w = np.array([0.0, 0.0, -0.8])
    f = _check(pinch, w)
    forces = np.array([v for v, _ in f.forces])
    assert np.allclose(forces.sum(axis=0) + w, 0.0, atol=1e-6)
    com = np.array([0.0, 0.1, 0.0])
    moment = sum(np.cross(c.point - com, v) + t * c.normal for c, (v, t) in zip(pinch, f.forces, strict=True))
    assert np.allclose(moment, 0.0, atol=1e-6)
    for c, (v, _) in zip(pinch, f.forces, strict=True):
        n = float(v @ c.normal)
        assert np.linalg.norm(v - n * c.normal) <= 0.5 * n + 1e-6


def test_frictionless_contacts_cannot_hold_a_weight_across_the_squeeze():
    """With μ → 0 nothing holds a load across the squeeze line."""
    assert not _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], [0, 0, -0.05], mu=1e-6).holds_weight


def test_passive_pivot_resists_an_in_plane_load_but_makes_no_squeeze():
    """A weight pushing the object into the right finger is held by its passive pivot; without
    the pivot the squeeze alone cannot; and the pivot adds nothing across the plane."""
    w = np.array([1.5, 0.0, 0.0])  # pushes toward the right finger
    assert _check([_finger(1, 0.5, 0.3), _finger(-1, 0.5, 0.3), *_ring()], w).holds_weight
    assert not _check([_finger(1, 0.5), _finger(-1, 0.5), *_ring()], w).holds_weight
    across = [0.0, 0.0, -0.6]  # 2 μ N = 0.5 N from the squeeze alone
    assert not _check([_finger(1, 0.5, 10.0), _finger(-1, 0.5, 10.0), *_ring()], across).holds_weight


def test_the_torus_pushes_only_where_the_object_touches_it():
    """A load toward the robot is carried by the torus when the object rests on it, not across a gap."""
    fingers = [_finger(1, 0.2), _finger(-1, 0.2)]
    w = [0.0, -3.0, 0.0]
    assert _check([*fingers, *_ring(gap=0.0)], w).holds_weight
    assert not _check([*fingers, *_ring(gap=2e-3)], w).holds_weight


def _agree(contacts, com, weight, mu, directions=None):
    from unittest import mock

    from vine_plan.planning import forces

    kw = {} if directions is None else {"directions": directions}
    a = check_contact_forces(contacts, com, np.asarray(weight, float), mu, R_PATCH, **kw)
    before = len(_CVXPY_SOLVES)
    with mock.patch.object(forces, "_solve_socp", _cvxpy_solve_socp):
        b = check_contact_forces(contacts, com, np.asarray(weight, float), mu, R_PATCH, **kw)
    assert len(_CVXPY_SOLVES) > before, "the cvxpy statement did not run"
    assert a.holds_weight == b.holds_weight
    assert a.margin_n == pytest.approx(b.margin_n, rel=1e-4, abs=1e-5)
    return a


@pytest.mark.parametrize(
    "fingers, weight",
    [
        ((_finger(1, 2.0, 0.1), _finger(-1, 2.0, 0.1)), [0, 0, -0.5]),
        ((_finger(1, 2.0, 0.1), _finger(-1, 2.0, 0.1)), [0, 0, -2.1]),
        ((_finger(1, 0.5, 0.3), _finger(-1, 0.5, 0.3)), [1.5, 0, 0]),
        ((_finger(1, 0.2), _finger(-1, 0.2)), [0, -3.0, 0]),
    ],
)
def test_the_direct_conic_form_agrees_with_the_cvxpy_statement(fingers, weight):
    _agree([*fingers, *_ring(gap=0.0)], np.array([0.0, 0.1, 0.0]), weight, 0.5)


def test_real_grasps_agree_with_the_cvxpy_statement_including_pull_out():
    """The contacts of planned grasps (Table S2 objects): margin and pull-out force as cvxpy has them."""
    from vine_plan.models.objects import load_object
    from vine_plan.planning.grasp import contact_set, plan_grasp
    from vine_plan.robot import default_robot

    robot = default_robot()
    for name in ("strawberry", "ceramic_mug", "rectangular_object"):
        obj = load_object(f"problems/grasp/{name}.toml")
        res = plan_grasp(robot, obj)
        sol = res.chosen.solution
        prm, contacts = contact_set(robot, res.chosen.obj, sol)
        com = np.array([0.0, sol.seating_m, 0.0]) + prm.com_m
        _agree(contacts, com, prm.weight_n, obj.friction)
        _agree(contacts, com, np.zeros(3), obj.friction, (PULL_OUT,) * 7)


# ---- the reference: the same SOCP stated in cvxpy ----------------------------------------

from functools import lru_cache  # noqa: E402

from vine_plan.planning.forces import DIRECTIONS, N_CONTACTS, PULL_OUT  # noqa: E402


@lru_cache(maxsize=1)
def _problem():
    import cvxpy as cp

    k = N_CONTACTS
    proj = [cp.Parameter((3, 3), name=f"P{i}") for i in range(k)]
    nrm = [cp.Parameter(3, name=f"n{i}") for i in range(k)]
    mu_nrm = [cp.Parameter(3, name=f"mun{i}") for i in range(k)]
    arm = [cp.Parameter((3, 3), name=f"C{i}") for i in range(k)]
    tors = [cp.Parameter(3, name=f"en{i}") for i in range(k)]
    row = [cp.Parameter(3, name=f"m{i}") for i in range(2)]
    cases = 1 + len(DIRECTIONS) + 1
    m_lo = cp.Parameter(2, name="m_lo")
    m_hi = cp.Parameter((2, cases), name="m_hi")
    cap = cp.Parameter((k, cases), nonneg=True, name="cap")
    weight = cp.Parameter(3, name="weight")
    dirs = cp.Parameter((3, cases), name="dirs")
    lam = cp.Variable(nonneg=True, name="lam")
    cons = [lam <= 100.0]
    first = None
    for j in range(cases):
        f = cp.Variable((3, k), name=f"f{j}")
        tau = cp.Variable(k, name=f"tau{j}")
        if j == 0:
            first = (f, tau)
        load = lam * dirs[:, j] if j > 0 else 0.0
        cons.append(cp.sum(f, axis=1) + weight + load == 0)
        cons.append(sum(arm[i] @ f[:, i] + tau[i] * tors[i] for i in range(k)) == 0)
        for i in range(k):
            normal = nrm[i] @ f[:, i]
            cone = cp.SOC(mu_nrm[i] @ f[:, i], cp.hstack([proj[i] @ f[:, i], tau[i]]))
            cons += [cone, normal <= cap[i, j]]
        for i in range(2):
            cons += [row[i] @ f[:, i] >= m_lo[i], row[i] @ f[:, i] <= m_hi[i, j]]
    f0, _ = first
    objective = cp.Maximize(lam - 1e-3 * cp.sum(cp.abs(f0)))
    prob = cp.Problem(objective, cons)
    params = {
        "proj": proj,
        "nrm": nrm,
        "arm": arm,
        "tors": tors,
        "row": row,
        "m_lo": m_lo,
        "m_hi": m_hi,
        "cap": cap,
        "mu_nrm": mu_nrm,
        "weight": weight,
        "dirs": dirs,
    }
    return prob, params, lam, first


_CVXPY_SOLVES: list = []


def _cvxpy_solve_socp(geo, caps, m_hi, weight_n, dirs):
    """One solve of the SOCP as stated in cvxpy (as it shipped before issue 15), with the same
    inputs and answer as :func:`vine_plan.planning.forces._solve_socp`: the reference the direct
    conic form is checked against."""
    import cvxpy as cp

    _CVXPY_SOLVES.append(1)
    prob, prm, lam, (f0, tau0) = _problem()
    for i in range(N_CONTACTS):
        for name in ("proj", "nrm", "mu_nrm", "arm", "tors"):
            prm[name][i].value = geo[name][i]
    for i in range(2):
        prm["row"][i].value = geo["row"][i]
    prm["m_lo"].value = geo["m_lo"]
    prm["weight"].value = weight_n
    prm["dirs"].value = dirs
    prm["cap"].value = caps
    prm["m_hi"].value = m_hi
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in ("optimal", "optimal_inaccurate") or lam.value is None:
        return prob.status, None
    return prob.status, (float(lam.value), np.asarray(f0.value).copy(), np.asarray(tau0.value).copy())


def test_the_sparse_form_handed_to_clarabel_is_scipys_canonical_csc():
    from scipy.sparse import csc_matrix

    from vine_plan.planning.forces import _Csc

    rng = np.random.default_rng(3)
    dense = rng.normal(size=(40, 25)) * (rng.random((40, 25)) < 0.2)
    dense[:, 7] = 0.0  # an empty column
    ours, ref = _Csc.of(dense), csc_matrix(dense)
    ref.sort_indices()
    assert ours.shape == ref.shape and ours.nnz == ref.nnz
    assert np.array_equal(ours.indptr, ref.indptr) and np.array_equal(ours.indices, ref.indices)
    assert np.array_equal(ours.data, ref.data)
