"""The contact-force SOCP (Clarabel) on the contact model's contacts, against its cvxpy statement."""

import math

import numpy as np
import pytest

from vine_plan.models.contact import RING_SAMPLES, Config, Contact, finger_contacts, torus_contacts
from vine_plan.models.shapes import ShapeParams
from vine_plan.planning.forces import PULL_OUT, check_contact_forces, disturbance_wrenches

R_PATCH = 0.005
COM = np.array([0.0, 0.1, 0.0])
BALL = ShapeParams((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, 0.03)


def _finger(sign, squeeze_n, passive_nm=0.0, x=0.03, credit_nm=None, limit_n=math.inf):
    """A finger whose base is 0.1 m below its contact at (±x, 0.1, 0), pressing along ∓x: a squeeze
    of ``squeeze_n``, ``passive_nm`` from its planned pivot, ``credit_nm`` at the credited pivot."""
    point = np.array([sign * x, 0.1, 0.0])
    base = np.array([sign * x, 0.0, 0.0])
    m_a = squeeze_n * 0.1  # the squeeze's moment about the base (lever 0.1 m)
    credit = passive_nm if credit_nm is None else credit_nm
    return Contact(
        f"finger {'R' if sign > 0 else 'L'}",
        point,
        np.array([-sign, 0.0, 0.0]),
        0.0,
        min(10.0, limit_n),
        base,
        sign,
        m_a,
        passive_nm,
        credit,
        10 * 0.1,
        0.1,
        0.0,
        limit_n,
    )


def _ring(gap=0.01, limit_n=math.inf):
    c = Contact("torus", np.array([0.0, 0.05, 0.0]), np.array([0.0, 1.0, 0.0]), gap, min(50.0, limit_n))
    return [c._replace(limit_n=limit_n)] * RING_SAMPLES


def _check(contacts, weight, mu=0.5, wrenches=None, com=COM):
    if wrenches is None:
        wrenches, labels = disturbance_wrenches(BALL, 0.1, com)
    else:
        labels = ()
    return check_contact_forces(contacts, com, np.asarray(weight, float), mu, R_PATCH, wrenches, labels)


def test_a_pinch_holds_up_to_twice_mu_times_its_squeeze_across_the_finger_plane():
    """Squeeze N at both fingers (2 N active, 1 N more from the deflected pivots' 0.1 N m over
    the 0.1 m lever): a weight across the plane is held up to 2μN = 3 N, no more; the margin
    (extra load in every direction) falls as the weight grows."""
    pinch = [_finger(1, 2.0, 0.1), _finger(-1, 2.0, 0.1), *_ring()]
    light, heavy = _check(pinch, [0, 0, -0.5]), _check(pinch, [0, 0, -2.9])
    assert light.holds_weight and heavy.holds_weight and light.margin_n > heavy.margin_n + 0.05
    assert not _check(pinch, [0, 0, -3.1]).holds_weight
    assert not _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], [0, 0, -2.1]).holds_weight  # 2 μ 2 N


def test_a_pinch_without_pivot_stiffness_has_no_margin_along_its_line():
    """With the squeeze fixed by the pressure and no pivot to deflect, a push along the squeeze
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
    moment = sum(np.cross(c.point - COM, v) + t * c.normal for c, (v, t) in zip(pinch, f.forces, strict=True))
    assert np.allclose(moment, 0.0, atol=1e-6)
    for c, (v, _) in zip(pinch, f.forces, strict=True):
        n = float(v @ c.normal)
        assert np.linalg.norm(v - n * c.normal) <= 0.5 * n + 1e-6


def test_frictionless_contacts_cannot_hold_a_weight_across_the_squeeze():
    """With μ → 0 nothing holds a load across the squeeze line."""
    assert not _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], [0, 0, -0.05], mu=1e-6).holds_weight


def test_the_pivot_resists_an_in_plane_load_only_through_its_deflection():
    """A weight pushing the object into the right finger is held when the right finger's pivot is
    deflected more than the left's (each finger's moment is exactly squeeze + k_rot φ for the weight
    alone); pivots that are not deflected carry nothing, whatever they could give under a
    disturbance; equal pivots only squeeze."""
    w = np.array([1.5, 0.0, 0.0])  # pushes toward the right finger: N_R - N_L = 1.5 N
    assert _check([_finger(1, 0.5, 0.2), _finger(-1, 0.5, 0.05), *_ring()], w).holds_weight
    undeflected = [_finger(1, 0.5, 0.0, credit_nm=0.3), _finger(-1, 0.5, 0.0, credit_nm=0.3), *_ring()]
    assert not _check(undeflected, w).holds_weight
    assert not _check([_finger(1, 0.5, 0.3), _finger(-1, 0.5, 0.3), *_ring()], w).holds_weight


def test_the_credited_pivot_gives_a_margin_that_an_uncredited_one_does_not():
    """Under a disturbance the pivot may deflect further, up to the credited pivot: a grasp with
    credit holds a margin along the squeeze line, one without has none."""
    w = [0, 0, -0.5]
    with_credit = _check([_finger(1, 2.0, 0.0, credit_nm=0.1), _finger(-1, 2.0, 0.0, credit_nm=0.1), *_ring()], w)
    without = _check([_finger(1, 2.0), _finger(-1, 2.0), *_ring()], w)
    assert with_credit.margin_n > 0.1 and without.margin_n == pytest.approx(0.0, abs=1e-6)


def test_the_torus_pushes_only_where_the_object_touches_it():
    """A load toward the robot is carried by the torus when the object rests on it, not across a gap."""
    fingers = [_finger(1, 0.2), _finger(-1, 0.2)]
    w = [0.0, -3.0, 0.0]
    assert _check([*fingers, *_ring(gap=0.0)], w).holds_weight
    assert not _check([*fingers, *_ring(gap=2e-3)], w).holds_weight


def test_a_fragile_objects_force_limit_is_honoured_by_every_contact():
    """An egg's 1 N limit caps the fingers' and the torus's normal forces: the reported forces stay
    below it, the margin falls with it, and a squeeze it cannot tolerate is refused."""

    def grasp(limit, squeeze=0.6, passive=0.02):
        return [
            _finger(1, squeeze, passive, credit_nm=0.1, limit_n=limit),
            _finger(-1, squeeze, passive, credit_nm=0.1, limit_n=limit),
            *_ring(0.0, limit),
        ]

    w = [0.0, -0.5, -0.6]
    free, capped = _check(grasp(math.inf), w), _check(grasp(1.0), w)
    assert free.holds_weight and capped.holds_weight
    assert capped.margin_n < free.margin_n - 0.05
    for c, (f, _) in zip(grasp(1.0), capped.forces, strict=True):
        assert float(f @ c.normal) <= 1.0 + 1e-6
    # a squeeze of 1.2 N at the fingers is more than the egg tolerates
    assert _check(grasp(math.inf, 1.2, 0.0), w).holds_weight
    assert not _check(grasp(1.0, 1.2, 0.0), w).holds_weight


def _stick(half_length):
    """A 20 × 20 mm stick along w, centred at y = 0.1, half length ``half_length``."""
    return ShapeParams((0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0), (half_length, 0.01, 0.01), 0.0, 0.0)


def test_a_long_object_with_an_offset_load_is_refused_when_its_friction_couple_cannot_resist_it():
    """A fingertip pinch on a long stick: the weight's moment about the line through the contacts
    is resisted only by the patches' torsion (e μ N each). With the centre of mass 2 mm along the
    stick it holds; 40 mm along it, the moment exceeds the friction couple and it is refused. The
    same stick centred holds its weight, but a load at its end (the extremity disturbances) leaves
    a margin that falls with its length, which forces through the centre of mass alone never show."""
    pinch = [_finger(1, 1.0, 0.02, x=0.01), _finger(-1, 1.0, 0.02, x=0.01), *_ring()]
    w = np.array([0.0, -0.3, 0.0])  # along the pleats: across the stick
    e_mu_n = 2 * (2 / 3 * R_PATCH) * 0.5 * 1.0  # the friction couple of both patches [N m]
    for offset, held in ((0.002, True), (0.04, False)):
        com = COM + np.array([0.0, 0.0, offset])
        assert abs(0.3 * offset) < e_mu_n or not held
        wrenches, labels = disturbance_wrenches(_stick(0.075), 0.1, com)
        f = check_contact_forces(pinch, com, w, 0.5, R_PATCH, wrenches, labels)
        assert f.holds_weight is held, offset
    margins = []
    for half in (0.02, 0.075, 0.15):
        wrenches, labels = disturbance_wrenches(_stick(half), 0.1, COM)
        f = check_contact_forces(pinch, COM, w, 0.5, R_PATCH, wrenches, labels)
        margins.append(f.margin_n)
        assert "end" in f.limiting
    com_only = check_contact_forces(pinch, COM, w, 0.5, R_PATCH, wrenches[:6], labels[:6])
    assert margins[0] > margins[1] > margins[2] > 0 and com_only.margin_n > 3 * margins[2]


def test_a_grasp_whose_only_support_is_a_finger_at_its_free_shape_is_refused():
    """A 300 g ball resting on one 70-mm fingertip at its free shape (no squeeze: M_a = 0) and
    undeflected (no pivot moment): the model's contact carries no moment about the finger's base,
    so the weight is not held, however stiff the pivot would be under a disturbance. Deflected
    to its credited pivot, the same finger carries a light load."""
    from vine_plan.models.contact import finger_point
    from vine_plan.planning.grasp_params import finger_geom
    from vine_plan.robot import default_robot

    robot = default_robot()
    design, fg = finger_geom(robot, "fingers_70")
    p, r = 30e3, 0.015
    free = float(design.bending(p))
    cfg = Config(math.radians(90), free, p, 40e3, 1.0, 1.0, (0.0, 0.0))
    right, left = finger_contacts(robot, design, fg, BALL._replace(rho=r), cfg)
    x, y, _ = finger_point(fg, cfg.toroid_rad, free, 1.0)
    inner = np.array([x - fg.thickness_m / 2, y, 0.0])  # the ball rests on the fingertip's inner side
    lever = float(np.linalg.norm(inner - right.base))
    right = right._replace(point=inner, normal=np.array([-1.0, 0.0, 0.0]), gap_m=0.0, lever_m=lever)
    left = left._replace(gap_m=1.0)  # the other finger is clear of it
    assert right.m_active == pytest.approx(0.0, abs=1e-12) and right.m_passive == 0.0 and right.m_credit > 0
    ring = [c._replace(gap_m=1.0) for c in torus_contacts(robot, BALL, cfg)]  # far off the torus
    com = inner + np.array([-r, 0.0, 0.0])
    wrenches, labels = disturbance_wrenches(BALL._replace(rho=r), float(com[1]), com)
    weight = np.array([0.3 * 9.81, 0.0, 0.0])  # its weight presses it onto the finger (base rolled)

    def held(contact, w):
        return check_contact_forces([contact, left, *ring], com, w, 0.6, R_PATCH, wrenches, labels).holds_weight

    assert not held(right, weight)
    assert not held(right, 0.1 * weight)
    loaded = right._replace(m_passive=right.m_credit)  # deflected as far as it is credited
    arm = float(inner[1] - right.base[1])
    pressing = right.m_credit / arm  # the push that deflects it that far [N]
    assert held(loaded, pressing * weight / np.linalg.norm(weight))
    assert not held(loaded, weight)


def _agree(contacts, com, weight, mu, wrenches=None):
    from unittest import mock

    from vine_plan.planning import forces

    if wrenches is None:
        wrenches = disturbance_wrenches(BALL, float(com[1]), com)[0]
    a = check_contact_forces(contacts, com, np.asarray(weight, float), mu, R_PATCH, wrenches)
    before = len(_CVXPY_SOLVES)
    with mock.patch.object(forces, "_solve_socp", _cvxpy_solve_socp):
        b = check_contact_forces(contacts, com, np.asarray(weight, float), mu, R_PATCH, wrenches)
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
        ((_finger(1, 0.9, 0.05, limit_n=1.0), _finger(-1, 0.9, 0.05, limit_n=1.0)), [0, -0.5, -0.6]),
    ],
)
def test_the_direct_conic_form_agrees_with_the_cvxpy_statement(fingers, weight):
    _agree([*fingers, *_ring(gap=0.0)], COM, weight, 0.5)


def test_real_grasps_agree_with_the_cvxpy_statement_including_pull_out():
    """The contacts of planned grasps (Table S2 objects): margin and pull-out force as cvxpy has them."""
    from vine_plan.models.objects import load_object
    from vine_plan.planning.grasp import plan_grasp
    from vine_plan.planning.grasp_checks import contact_set
    from vine_plan.robot import default_robot

    robot = default_robot()
    for name in ("strawberry", "ceramic_mug", "rectangular_object"):
        obj = load_object(f"problems/grasp/{name}.toml")
        res = plan_grasp(robot, obj)
        sol = res.chosen.solution
        prm, contacts = contact_set(robot, res.chosen.obj, sol)
        com = np.array([0.0, sol.seating_m, 0.0]) + prm.com_m
        wrenches, _ = disturbance_wrenches(prm.shape, sol.seating_m, com)
        _agree(contacts, com, prm.weight_n, obj.friction, wrenches)
        _agree(contacts, com, np.zeros(3), obj.friction, np.array([PULL_OUT]))


def test_disturbances_are_unit_forces_whose_moments_grow_with_the_objects_size():
    """Six forces through the centre of mass, then 24 across the object at its extremities: each
    a unit force whose moment about the centre of mass is its arm to the extremity."""
    for half in (0.02, 0.2):
        w, labels = disturbance_wrenches(_stick(half), 0.1, COM)
        assert w.shape == (30, 6) and len(set(labels)) == 30
        assert np.allclose(np.linalg.norm(w[:, :3], axis=1), 1.0) and np.allclose(w[:6, 3:], 0.0)
        assert np.max(np.linalg.norm(w[:, 3:], axis=1)) == pytest.approx(half, rel=1e-9)


# ---- the reference: the same SOCP stated in cvxpy ----------------------------------------

_CVXPY_SOLVES: list = []


def _cvxpy_solve_socp(inp):
    """One solve of the SOCP as stated in cvxpy, with the same inputs and answer as
    :func:`vine_plan.planning.forces._solve_socp`: the reference the direct conic form is checked
    against."""
    import cvxpy as cp

    _CVXPY_SOLVES.append(1)
    k = len(inp["nrm"])
    cases = inp["wrench"].shape[1]
    lam = cp.Variable(nonneg=True)
    cons = [lam <= 100.0]
    first = None
    for j in range(cases):
        f = cp.Variable((3, k))
        tau = cp.Variable(k)
        if j == 0:
            first = (f, tau)
        w = inp["wrench"][:, j]
        cons.append(cp.sum(f, axis=1) + inp["weight"] + lam * w[:3] == 0)
        cons.append(sum(inp["arm"][i] @ f[:, i] + tau[i] * inp["tors"][i] for i in range(k)) + lam * w[3:] == 0)
        for i in range(k):
            cons += [
                cp.SOC(inp["mu"] * inp["nrm"][i] @ f[:, i], cp.hstack([inp["proj"][i] @ f[:, i], tau[i]])),
                inp["nrm"][i] @ f[:, i] <= inp["caps"][i, j],
            ]
        for r, i in enumerate(inp["fingers"]):
            cons += [inp["row"][r] @ f[:, i] >= inp["m_lo"][r, j], inp["row"][r] @ f[:, i] <= inp["m_hi"][r, j]]
    f0, tau0 = first
    prob = cp.Problem(cp.Maximize(lam - 1e-3 * cp.sum(cp.abs(f0))), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status not in ("optimal", "optimal_inaccurate") or lam.value is None:
        return prob.status, None
    return prob.status, (float(lam.value), np.asarray(f0.value).copy(), np.asarray(tau0.value).copy(), 0)


def test_the_sparse_form_handed_to_clarabel_is_scipys_canonical_csc():
    from scipy.sparse import csc_matrix

    from vine_plan.planning.forces import _Csc

    rng = np.random.default_rng(3)
    dense = rng.normal(size=(40, 25)) * (rng.random((40, 25)) < 0.2)
    dense[:, 7] = 0.0  # an empty column
    for ours in (_Csc.of(dense), _Csc.triplets(dense.shape, *np.nonzero(dense), dense[np.nonzero(dense)])):
        ref = csc_matrix(dense)
        ref.sort_indices()
        assert ours.shape == ref.shape and ours.nnz == ref.nnz
        assert np.array_equal(ours.indptr, ref.indptr) and np.array_equal(ours.indices, ref.indices)
        assert np.array_equal(ours.data, ref.data)
