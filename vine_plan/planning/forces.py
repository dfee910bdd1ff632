"""Contact-force check of a chosen grasp: a second-order-cone program (cvxpy + Clarabel).

Soft-finger contacts: at contact i with inward normal n_i and tangents t1_i, t2_i the
object receives f_i = n_i f_n + t1_i f_t1 + t2_i f_t2 and a torsional moment τ_i n_i, with
‖(f_t1, f_t2, τ_i / e)‖ ≤ μ f_n (e = (2/3) a, the patch's torsion lever) and f_n ≤ the
contact's force capacity. The contact forces must balance the object's weight plus a
disturbance λ d for each of several directions d (±x, ±y, ±z in the base frame, and the
pull-out direction −n_E); the problem maximizes the common λ. The answer, λ in newtons,
is the grasp's margin: the largest extra load it holds in every tested direction.

The problem is built once per contact count with parameters (cvxpy DPP), then re-solved.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vine_plan.models.body import G as GRAVITY

N_DIRECTIONS = 7


@dataclass(frozen=True)
class Contact:
    """One contact on the object."""

    point_m: np.ndarray
    """Contact point, base frame [m], shape (3,)."""
    normal: np.ndarray
    """Unit normal pointing into the object, shape (3,)."""
    max_force_n: float
    """Largest normal force the contact can press with [N] (inf for the torus)."""
    label: str
    """Which body makes the contact."""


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
    directions: tuple[tuple[float, float, float], ...]
    """The disturbance directions tested."""


@lru_cache(maxsize=4)
def _problem(k: int):
    import cvxpy as cp

    grasp = [cp.Parameter((6, 4 * k), name=f"G{j}") for j in range(N_DIRECTIONS)]
    load = cp.Parameter((6, N_DIRECTIONS), name="load")  # weight wrench (same) per direction
    dist = cp.Parameter((6, N_DIRECTIONS), name="dist")  # unit disturbance wrench per direction
    mu = cp.Parameter(nonneg=True, name="mu")
    cap = cp.Parameter(k, nonneg=True, name="cap")
    lam = cp.Variable(nonneg=True, name="lam")
    cons = []
    for j in range(N_DIRECTIONS):
        f = cp.Variable(4 * k)
        cons.append(grasp[j] @ f + load[:, j] + lam * dist[:, j] == 0)
        for i in range(k):
            fn, ft1, ft2, tau = f[4 * i], f[4 * i + 1], f[4 * i + 2], f[4 * i + 3]
            cons += [cp.SOC(mu * fn, cp.hstack([ft1, ft2, tau])), fn <= cap[i]]
    prob = cp.Problem(cp.Maximize(lam), cons)
    return prob, grasp, load, dist, mu, cap, lam


def _frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, ref)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def check_contact_forces(
    contacts: list[Contact],
    com_m,
    mass_kg: float,
    friction: float,
    patch_radius_m: float,
    gravity_dir,
    pull_dir,
    cap_inf_n: float = 1e3,
) -> ForceCheck:
    """Largest extra load the contacts hold in every tested direction (SOCP, Clarabel)."""
    import cvxpy as cp

    t0 = time.perf_counter()
    k = len(contacts)
    prob, grasp, load, dist, mu, cap, lam = _problem(k)
    com = np.asarray(com_m, float)
    e = 2.0 / 3.0 * patch_radius_m
    cols = []
    for c in contacts:
        n = np.asarray(c.normal, float) / np.linalg.norm(c.normal)
        t1, t2 = _frame(n)
        arm = np.asarray(c.point_m, float) - com
        block = np.zeros((6, 4))
        for col, v in enumerate((n, t1, t2)):
            block[:3, col] = v
            block[3:, col] = np.cross(arm, v)
        block[3:, 3] = e * n  # torsion, scaled so the cone entry is τ / e
        cols.append(block)
    gmat = np.hstack(cols)
    weight = np.concatenate([np.asarray(gravity_dir, float) * GRAVITY * mass_kg, np.zeros(3)])
    dirs = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    pull = np.asarray(pull_dir, float) / np.linalg.norm(pull_dir)
    dirs.append(tuple(float(v) for v in pull))
    for j in range(N_DIRECTIONS):
        grasp[j].value = gmat
    load.value = np.tile(weight[:, None], (1, N_DIRECTIONS))
    dist.value = np.vstack([np.array(dirs, float).T, np.zeros((3, N_DIRECTIONS))])
    mu.value = friction
    cap.value = np.array([min(c.max_force_n, cap_inf_n) for c in contacts])
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return ForceCheck(False, 0.0, "solver_error", (time.perf_counter() - t0) * 1e3, tuple(dirs))
    ok = prob.status in ("optimal", "optimal_inaccurate")
    margin = float(lam.value) if ok and lam.value is not None else 0.0
    return ForceCheck(ok, margin if ok else 0.0, prob.status, (time.perf_counter() - t0) * 1e3, tuple(dirs))
