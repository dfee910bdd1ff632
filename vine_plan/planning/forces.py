"""Contact-force check of a grasp: a second-order-cone program, solved by Clarabel.

The contacts and their force laws are those of :mod:`vine_plan.models.contact` (the
NLP constrains the same ones). At contact i with inward normal n_i the object receives
f_i and a torsional moment τ_i n_i, with ‖(f_i − (f_i·n_i) n_i, τ_i / e)‖ ≤ μ f_i·n_i
(e = (2/3) a, the soft patch's torsion lever), a normal force of at most the contact's
capacity (zero where the bodies do not touch), and for a finger the moment of f_i about
its base, in the closing sense, between the active squeeze and the squeeze plus the
passive pivot's share (the pivots react to the in-plane part of each load case's total
load).

Load cases: the weight alone (its forces are the ones reported), and the weight plus a
disturbance λ d for each of seven directions d: ±u, ±n, ±v of the finger frame and the
pull-out direction (along the tip direction, away from the robot); seven pull-out
directions give the pull-out force of paper Fig. 5G. The problem maximizes
the common λ: the grasp's margin, the largest extra load [N] held in every tested
direction.

The program is written in Clarabel's standard conic form (min qᵀx, Ax + s = b, s in a
product of zero, non-negative and second-order cones) directly: cvxpy would add about
0.7 s of import and 80 ms of compilation per solve to every plan for the same problem
(``tests/planning/test_forces.py`` keeps the cvxpy statement of it as the reference the
two are checked against).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vine_plan.models.contact import RING_SAMPLES, TOUCH_M, Contact, passive_share, torsion_lever

N_CONTACTS = 2 + RING_SAMPLES
DIRECTIONS = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
"""Disturbance directions in the finger frame (u, n, v); the pull-out direction +n is the
third and is also reported on its own."""


@dataclass(frozen=True)
class ForceCheck:
    """Answer of the contact-force SOCP."""

    holds_weight: bool
    """Whether the contacts can hold the object's weight at all."""
    margin_n: float
    """Largest extra load held in every tested direction [N] (0 when the weight is not held)."""
    status: str
    """cvxpy's status."""
    solve_time_ms: float
    """Wall time of the solve [ms]."""
    forces: tuple[tuple[np.ndarray, float], ...] = ()
    """Per contact, the force on the object [N] (finger frame, shape (3,)) and torsion [N m]
    that hold the weight alone."""


def _cross(r) -> np.ndarray:
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


CASES = 1 + len(DIRECTIONS) + 1
"""Load cases: the weight alone, then one per disturbance direction."""


class _Layout:
    """Positions in Clarabel's x: λ, then per case the forces (3 per contact) and torsions,
    then the bounds t ≥ |f| of the weight-alone forces (the objective's regularizer)."""

    lam = 0

    @staticmethod
    def f(case: int, i: int) -> int:
        return 1 + case * 4 * N_CONTACTS + 3 * i

    @staticmethod
    def tau(case: int, i: int) -> int:
        return 1 + case * 4 * N_CONTACTS + 3 * N_CONTACTS + i

    @staticmethod
    def t(i: int) -> int:
        return 1 + CASES * 4 * N_CONTACTS + 3 * i

    @staticmethod
    def size() -> int:
        return 1 + CASES * 4 * N_CONTACTS + 3 * N_CONTACTS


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
        cols, rows = np.nonzero(dense.T)  # column-major order, rows sorted within each column
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=dense.shape[1]))])
        return cls(dense.shape, indptr.astype(np.int64), rows.astype(np.int64), dense[rows, cols])


def _solve_socp(geo, caps: np.ndarray, m_hi: np.ndarray, weight_n: np.ndarray, dirs: np.ndarray):
    """One solve: (status, (λ, forces of the weight-alone case (3, k), torsions (k,))), or
    (status, None) when Clarabel finds no solution."""
    import clarabel

    L = _Layout
    k = N_CONTACTS
    n = L.size()
    n_zero = 6 * CASES
    n_nonneg = 2 + CASES * (k + 4) + 6 * k
    n_soc = 5 * CASES * k
    A = np.zeros((n_zero + n_nonneg + n_soc, n))
    b = np.zeros(A.shape[0])
    eye_k = np.tile(np.eye(3), (1, k))
    arm = np.hstack(geo["arm"])
    tors = np.array(geo["tors"]).T
    for j in range(CASES):  # zero cone: force and moment balance per case
        r, f0, t0 = 6 * j, L.f(j, 0), L.tau(j, 0)
        A[r : r + 3, f0 : f0 + 3 * k] = eye_k
        A[r : r + 3, L.lam] = dirs[:, j]
        b[r : r + 3] = -weight_n
        A[r + 3 : r + 6, f0 : f0 + 3 * k] = arm
        A[r + 3 : r + 6, t0 : t0 + k] = tors
    r = n_zero  # non-negative cone
    A[r, L.lam], b[r] = 1.0, 100.0  # λ <= 100
    A[r + 1, L.lam] = -1.0  # λ >= 0
    r += 2
    for j in range(CASES):
        for i in range(k):  # normal force within capacity
            A[r + i, L.f(j, i) : L.f(j, i) + 3] = geo["nrm"][i]
        b[r : r + k] = caps[:, j]
        r += k
        for i in range(2):  # the finger's moment between the active squeeze and squeeze + pivot
            A[r, L.f(j, i) : L.f(j, i) + 3], b[r] = -geo["row"][i], -geo["m_lo"][i]
            A[r + 1, L.f(j, i) : L.f(j, i) + 3], b[r + 1] = geo["row"][i], m_hi[i, j]
            r += 2
    for i in range(k):  # t >= ±f in the weight-alone case
        for sign in (1.0, -1.0):
            A[r : r + 3, L.t(i) : L.t(i) + 3] = -np.eye(3)
            A[r : r + 3, L.f(0, i) : L.f(0, i) + 3] = sign * np.eye(3)
            r += 3
    for j in range(CASES):  # second-order cones: (μ n·f, P f, τ) per case and contact
        for i in range(k):
            c = L.f(j, i)
            A[r, c : c + 3] = -geo["mu_nrm"][i]
            A[r + 1 : r + 4, c : c + 3] = -geo["proj"][i]
            A[r + 4, L.tau(j, i)] = -1.0
            r += 5
    q = np.zeros(n)
    q[L.lam] = -1.0
    q[L.t(0) :] = 1e-3
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)] + [
        clarabel.SecondOrderConeT(5) for _ in range(CASES * k)
    ]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(_Csc.of(np.zeros((n, n))), q, _Csc.of(A), b, cones, settings).solve()
    status = _STATUS.get(str(sol.status), str(sol.status).lower())
    if status not in ("optimal", "optimal_inaccurate"):
        return status, None
    x = np.asarray(sol.x)
    f0 = np.column_stack([x[L.f(0, i) : L.f(0, i) + 3] for i in range(k)])
    tau0 = np.array([x[L.tau(0, i)] for i in range(k)])
    return status, (float(x[L.lam]), f0, tau0)


_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
}
"""Clarabel's statuses in cvxpy's words (what :attr:`ForceCheck.status` has always said)."""


PULL_OUT = (0.0, 1.0, 0.0)
"""Distal extraction along the tip direction, finger frame."""


def check_contact_forces(
    contacts: list[Contact],
    com: np.ndarray,
    weight_n: np.ndarray,
    friction: float,
    patch_radius_m: float,
    directions: tuple[tuple[float, float, float], ...] = (*DIRECTIONS, PULL_OUT),
) -> ForceCheck:
    """Largest extra load the contacts hold in every one of ``directions`` (SOCP, Clarabel).

    ``contacts``: the two finger contacts then the ring samples (finger frame);
    ``com``: the centre of mass [m]; ``weight_n``: the weight [N], both in the finger frame;
    ``directions``: seven unit disturbance directions (default ±u, ±n, ±v and the pull-out;
    seven times :data:`PULL_OUT` gives the pull-out force)."""
    t0 = time.perf_counter()
    if len(contacts) != N_CONTACTS:
        raise ValueError(f"{len(contacts)} contacts: expected the two fingers and {RING_SAMPLES} ring samples")
    e = torsion_lever(patch_radius_m)
    com = np.asarray(com, float)
    if len(directions) != len(DIRECTIONS) + 1:
        raise ValueError(f"{len(directions)} directions: expected {len(DIRECTIONS) + 1}")
    dirs = np.zeros((3, 1 + len(directions)))
    dirs[:, 1:] = np.array(directions, float).T
    weight_n = np.asarray(weight_n, float)
    touching = [c.gap_m <= TOUCH_M for c in contacts]
    geo: dict = {k: [] for k in ("proj", "nrm", "mu_nrm", "arm", "tors", "row")}
    for c in contacts:
        n = np.asarray(c.normal, float) / np.linalg.norm(c.normal)
        geo["proj"].append(np.eye(3) - np.outer(n, n))
        geo["nrm"].append(n)
        geo["mu_nrm"].append(friction * n)
        geo["arm"].append(_cross(np.asarray(c.point, float) - com))
        geo["tors"].append(e * n)
    for i in range(2):
        c = contacts[i]
        r = np.asarray(c.point, float) - np.asarray(c.base, float)
        geo["row"].append(c.sign * np.array([-r[1], r[0], 0.0]))
    geo["m_lo"] = np.array([contacts[i].m_active for i in range(2)])

    def solve(shares):
        caps = np.zeros((N_CONTACTS, dirs.shape[1]))
        for i, c in enumerate(contacts):
            if touching[i]:
                caps[i] = [min(c.normal_capacity(sh), 1e3) for sh in shares]
        m_hi = np.array([[contacts[i].moment_range(sh)[1] for sh in shares] for i in range(2)])
        return _solve_socp(geo, caps, m_hi, weight_n, dirs)

    # The pivots resist the in-plane part of a load case's total load (weight plus disturbance),
    # which depends on the margin itself: two fixed-point passes from a disturbance the size of the
    # weight, each case at least at the weight's share (so that whether the object is held at all
    # is decided by the weight alone, as in the NLP).
    w_share = passive_share(weight_n)
    guess = float(np.linalg.norm(weight_n)) or 1.0
    out = None
    for _ in range(2):
        shares = [w_share] + [
            max(w_share, passive_share(weight_n + guess * dirs[:, j])) for j in range(1, dirs.shape[1])
        ]
        status, out = solve(shares)
        if out is None or out[0] <= 0:
            break
        guess = out[0]
    forces = ()
    if out is not None:
        _, f0, tau0 = out
        forces = tuple((f0[:, i].copy(), float(tau0[i]) * e) for i in range(N_CONTACTS))
    margin = max(out[0], 0.0) if out is not None else 0.0
    return ForceCheck(out is not None, margin, status, (time.perf_counter() - t0) * 1e3, forces)
