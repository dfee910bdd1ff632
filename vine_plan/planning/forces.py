"""Contact-force check of a grasp: a second-order-cone program, solved by Clarabel.

The contacts and their force laws are those of :mod:`vine_plan.models.contact` (the NLP
constrains the same ones). At contact i with inward normal n_i the object receives f_i and
a torsional moment τ_i n_i, with ‖(f_i − (f_i·n_i) n_i, τ_i / e)‖ ≤ μ f_i·n_i (e = (2/3) a,
the soft patch's torsion lever); a normal force of at most the contact's capacity and at
most the object's ``max_contact_force_n`` (the NLP's caps); contacts only where the bodies
touch; and for a finger the moment of f_i about its base, in the closing sense: for the
weight alone exactly the active squeeze plus the planned pivot's moment, M_a + k_rot φ (the
grasp as it is held at the geometry it is drawn in), and under a disturbance between M_a
and M_a + k_rot φ_credit (the pivot deflects further, up to the anchor limit and 20 mm of
measured tip travel, or relaxes; the geometry's change within that travel is neglected).

**Load cases.** The weight alone (its forces are the ones reported), and the weight plus
λ times each unit disturbance wrench of :func:`disturbance_wrenches`: a force through the
centre of mass along each of ±u, ±n, ±v of the finger frame (+n is the pull-out of paper
Fig. 5G), and a force across the object at each of its six extremities (the ends of its
extent along u, n and v, pushed along the other two axes both ways), whose moment about the
centre of mass grows with the object's size: what a user does to a held object (bumps it,
pulls it, catches its end).

**margin_n** is the largest λ [N] held in every one of those cases at once: the force, in
newtons, that the grasp takes on top of its weight whichever of the 30 disturbances it is.
:attr:`ForceCheck.limiting` names the disturbance that binds.

The program is written in Clarabel's standard conic form (min qᵀx, Ax + s = b, s in a
product of zero, non-negative and second-order cones) directly, as sparse triplets: cvxpy
would add about 0.7 s of import and 80 ms of compilation per solve to every plan for the
same problem (``tests/planning/test_forces.py`` keeps the cvxpy statement of it as the
reference the two are checked against).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vine_plan.models.contact import RING_SAMPLES, TOUCH_M, Contact, torsion_lever
from vine_plan.models.shapes import support

N_CONTACTS = 2 + RING_SAMPLES
AXES = ("u", "n", "v")
PULL_OUT = (0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
"""Distal extraction along the tip direction through the centre of mass (a unit wrench,
finger frame: force, then moment)."""
LAMBDA_MAX_N = 100.0
"""Largest margin the program looks for [N]."""


@dataclass(frozen=True)
class ForceCheck:
    """Answer of the contact-force SOCP."""

    holds_weight: bool
    """Whether the contacts can hold the object's weight at all."""
    margin_n: float
    """Largest extra load held in every disturbance case [N] (0 when the weight is not held)."""
    status: str
    """The solver's status, in cvxpy's words."""
    solve_time_ms: float
    """Wall time of the solve [ms]."""
    forces: tuple[tuple[np.ndarray, float], ...] = ()
    """Per contact, the force on the object [N] (finger frame, shape (3,)) and torsion [N m]
    that hold the weight alone (zeros where the bodies do not touch)."""
    limiting: str = ""
    """The disturbance that limits the margin (its label in :func:`disturbance_wrenches`)."""


def disturbance_wrenches(shape, center_y_m: float, com_m) -> tuple[np.ndarray, tuple[str, ...]]:
    """The unit disturbance wrenches of the margin, shape (30, 6) (force [N], moment about the
    centre of mass [N m] per newton), finger frame, with a label each: forces through the
    centre of mass along ±u, ±n, ±v, then forces across the object at its six extremities
    (centre ± its extent along u, n and v, :func:`vine_plan.models.shapes.support`) along the
    other two axes, both ways."""
    com = np.asarray(com_m, float)
    centre = np.array([0.0, center_y_m, 0.0])
    eye = np.eye(3)
    rows, labels = [], []
    for a in range(3):
        for s in (1.0, -1.0):
            rows.append(np.concatenate([s * eye[a], np.zeros(3)]))
            labels.append(f"{'+' if s > 0 else '-'}{AXES[a]} through the centre of mass")
    for a in range(3):
        for s in (1.0, -1.0):
            d = s * eye[a]
            end = centre + support(shape, d) * d
            for b in range(3):
                if b == a:
                    continue
                for t in (1.0, -1.0):
                    f = t * eye[b]
                    rows.append(np.concatenate([f, np.cross(end - com, f)]))
                    labels.append(f"{'+' if t > 0 else '-'}{AXES[b]} at the {'+' if s > 0 else '-'}{AXES[a]} end")
    return np.array(rows), tuple(labels)


def _cross(r) -> np.ndarray:
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


class _Csc:
    """A matrix in compressed sparse columns, as Clarabel reads one (the attributes of a
    canonical ``scipy.sparse.csc_matrix``): built with numpy, because importing scipy.sparse
    costs a cold plan 0.15 s. ``tests/planning/test_forces.py`` checks it against scipy."""

    has_canonical_format = True

    def __init__(self, shape, indptr, indices, data) -> None:
        self.shape, self.indptr, self.indices, self.data = shape, indptr, indices, data
        self.nnz = len(data)

    @classmethod
    def of(cls, dense: np.ndarray) -> _Csc:
        """From a dense matrix."""
        rows, cols = np.nonzero(dense)
        return cls.triplets(dense.shape, rows, cols, dense[rows, cols])

    @classmethod
    def triplets(cls, shape, rows, cols, vals) -> _Csc:
        """From (row, column, value) triplets, each position at most once; zeros dropped."""
        rows, cols, vals = (np.asarray(a) for a in (rows, cols, vals))
        keep = vals != 0
        rows, cols, vals = rows[keep], cols[keep], vals[keep].astype(float)
        order = np.lexsort((rows, cols))  # column-major, rows sorted within each column
        rows, cols, vals = rows[order], cols[order], vals[order]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=shape[1]))])
        return cls(tuple(shape), indptr.astype(np.int64), rows.astype(np.int64), vals)


class _Triplets:
    """Rows of A and b appended block by block."""

    def __init__(self) -> None:
        self.r: list = []
        self.c: list = []
        self.v: list = []
        self.b: list[float] = []

    def row(self, cols, vals, rhs: float) -> None:
        i = len(self.b)
        self.r.extend([i] * len(cols))
        self.c.extend(cols)
        self.v.extend(vals)
        self.b.append(rhs)


def _solve_socp(inp: dict):
    """One solve: (status, (λ, forces of the weight-alone case (3, k), torsions (k,), the
    binding case)), or (status, None) when Clarabel finds no solution.

    ``inp``: per touching contact i ``nrm`` (k, 3), ``proj`` (k, 3, 3), ``arm`` (k, 3, 3) (the
    cross-product matrix of the point about the centre of mass), ``tors`` (k, 3) (e n_i), ``mu``;
    ``caps`` (k, cases); the finger moment rows ``fingers`` (indices into the contacts),
    ``row`` (f, 3), ``m_lo`` and ``m_hi`` (f, cases); ``weight`` (3,) and ``wrench``
    (6, cases) (case 0, the weight alone, has a zero column)."""
    import clarabel

    k = len(inp["nrm"])
    cases = inp["wrench"].shape[1]
    per = 4 * k  # forces and torsions of one case

    def fcol(j, i):
        return 1 + j * per + 3 * i

    def tcol(j, i):
        return 1 + j * per + 3 * k + i

    n = 1 + cases * per + 3 * k  # λ, the cases, then the bounds t ≥ |f| of the weight-alone forces
    A = _Triplets()
    for j in range(cases):  # zero cone: force and moment balance per case
        for a in range(3):
            cols = [fcol(j, i) + a for i in range(k)] + [0]
            A.row(cols, [1.0] * k + [inp["wrench"][a, j]], -inp["weight"][a])
        for a in range(3):
            cols, vals = [0], [inp["wrench"][3 + a, j]]
            for i in range(k):
                cols += [fcol(j, i), fcol(j, i) + 1, fcol(j, i) + 2, tcol(j, i)]
                vals += [*inp["arm"][i][a], inp["tors"][i][a]]
            A.row(cols, vals, 0.0)
    n_zero = len(A.b)
    A.row([0], [1.0], LAMBDA_MAX_N)  # non-negative cone
    A.row([0], [-1.0], 0.0)
    for j in range(cases):
        for i in range(k):  # normal force within capacity
            A.row([fcol(j, i) + a for a in range(3)], inp["nrm"][i], inp["caps"][i, j])
        for f, i in enumerate(inp["fingers"]):  # the finger's moment within its range in this case
            cols = [fcol(j, i) + a for a in range(3)]
            A.row(cols, -inp["row"][f], -inp["m_lo"][f, j])
            A.row(cols, inp["row"][f], inp["m_hi"][f, j])
    tbase = 1 + cases * per
    for i in range(k):  # t >= ±f in the weight-alone case
        for a in range(3):
            for sign in (1.0, -1.0):
                A.row([tbase + 3 * i + a, fcol(0, i) + a], [-1.0, sign], 0.0)
    n_nonneg = len(A.b) - n_zero
    for j in range(cases):  # second-order cones: (μ n·f, P f, τ) per case and contact
        for i in range(k):
            cols = [fcol(j, i) + a for a in range(3)]
            A.row(cols, -inp["mu"] * inp["nrm"][i], 0.0)
            for a in range(3):
                A.row(cols, -inp["proj"][i][a], 0.0)
            A.row([tcol(j, i)], [-1.0], 0.0)
    q = np.zeros(n)
    q[0] = -1.0
    q[tbase:] = 1e-3
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)] + [
        clarabel.SecondOrderConeT(5) for _ in range(cases * k)
    ]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    empty = _Csc((n, n), np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(0))
    a_csc = _Csc.triplets((len(A.b), n), A.r, A.c, A.v)
    sol = clarabel.DefaultSolver(empty, q, a_csc, np.array(A.b), cones, settings).solve()
    status = _STATUS.get(str(sol.status), str(sol.status).lower())
    if status not in ("optimal", "optimal_inaccurate"):
        return status, None
    x = np.asarray(sol.x)
    f0 = np.column_stack([x[fcol(0, i) : fcol(0, i) + 3] for i in range(k)]) if k else np.zeros((3, 0))
    tau0 = np.array([x[tcol(0, i)] for i in range(k)])
    z = np.asarray(sol.z)[:n_zero].reshape(cases, 6)  # the balance rows' multipliers, per case
    binding = int(np.argmax(np.linalg.norm(z[1:], axis=1))) + 1 if cases > 1 else 0
    return status, (float(x[0]), f0, tau0, binding)


_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
}
"""Clarabel's statuses in cvxpy's words (what :attr:`ForceCheck.status` has always said)."""


def check_contact_forces(
    contacts: list[Contact],
    com: np.ndarray,
    weight_n: np.ndarray,
    friction: float,
    patch_radius_m: float,
    wrenches: np.ndarray,
    labels: tuple[str, ...] = (),
) -> ForceCheck:
    """Largest extra load the contacts hold in every disturbance case (SOCP, Clarabel).

    ``contacts``: the two finger contacts then the ring samples (finger frame), each with its
    caps (:class:`vine_plan.models.contact.Contact`); ``com``: the centre of mass [m];
    ``weight_n``: the weight [N], both in the finger frame; ``wrenches``: unit disturbance
    wrenches about the centre of mass, shape (m, 6) (:func:`disturbance_wrenches`, or
    :data:`PULL_OUT` alone for the pull-out force), with ``labels`` naming them."""
    t0 = time.perf_counter()
    if len(contacts) != N_CONTACTS:
        raise ValueError(f"{len(contacts)} contacts: expected the two fingers and {RING_SAMPLES} ring samples")
    wrenches = np.atleast_2d(np.asarray(wrenches, float))
    if wrenches.ndim != 2 or wrenches.shape[1] != 6 or not len(wrenches):
        raise ValueError(f"wrenches of shape {wrenches.shape}: expected (m, 6), m >= 1")
    e = torsion_lever(patch_radius_m)
    com = np.asarray(com, float)
    weight_n = np.asarray(weight_n, float)
    on = [i for i, c in enumerate(contacts) if c.gap_m <= TOUCH_M]
    cases = 1 + len(wrenches)
    disturbed = np.arange(cases) > 0
    inp: dict = {"mu": friction, "weight": weight_n, "wrench": np.column_stack([np.zeros(6), wrenches.T])}
    nrm = [np.asarray(contacts[i].normal, float) / np.linalg.norm(contacts[i].normal) for i in on]
    inp["nrm"] = np.array(nrm).reshape(len(on), 3)
    inp["proj"] = np.array([np.eye(3) - np.outer(v, v) for v in nrm]).reshape(len(on), 3, 3)
    inp["arm"] = np.array([_cross(np.asarray(contacts[i].point, float) - com) for i in on]).reshape(len(on), 3, 3)
    inp["tors"] = e * inp["nrm"]
    inp["caps"] = np.array([[min(contacts[i].normal_capacity(dj), 1e3) for dj in disturbed] for i in on]).reshape(
        len(on), cases
    )
    fingers = [f for f, i in enumerate(on) if contacts[i].base is not None]
    inp["fingers"] = fingers
    rows, m_lo, m_hi = [], [], []
    for f in fingers:
        c = contacts[on[f]]
        r = np.asarray(c.point, float) - np.asarray(c.base, float)
        rows.append(c.sign * np.array([-r[1], r[0], 0.0]))
        m_lo.append([c.moment_range(dj)[0] for dj in disturbed])
        m_hi.append([c.moment_range(dj)[1] for dj in disturbed])
    inp["row"] = np.array(rows).reshape(len(fingers), 3)
    inp["m_lo"] = np.array(m_lo).reshape(len(fingers), cases)
    inp["m_hi"] = np.array(m_hi).reshape(len(fingers), cases)
    status, out = _solve_socp(inp)
    forces: tuple = ()
    limiting = ""
    margin = 0.0
    if out is not None:
        lam, f0, tau0, binding = out
        margin = max(lam, 0.0)
        full = [(np.zeros(3), 0.0)] * N_CONTACTS
        for col, i in enumerate(on):
            full[i] = (f0[:, col].copy(), float(tau0[col]) * e)
        forces = tuple(full)
        if binding and labels and margin < LAMBDA_MAX_N - 1e-6:
            limiting = labels[binding - 1]
    return ForceCheck(out is not None, margin, status, (time.perf_counter() - t0) * 1e3, forces, limiting)
