"""Deciding one grasp candidate (MODEL.md §5–6): :func:`solve_grasp_nlp`.

The precheck may refuse the object with a reason first; then IPOPT starts the grasp NLP
(:mod:`vine_plan.planning.grasp_nlp`) from the best of the coarse maps' seeds
(:mod:`vine_plan.planning.grasp_seed`). Where it stops without a grasp, the same solver
minimizes the constraints' total violation; the answer is a :class:`GraspSolution` whose
status is a verdict (docs/grasp_model.md, "How a candidate is decided").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from vine_plan.models.torus import tool_toroid_angle
from vine_plan.planning.grasp_nlp import GraspNLP
from vine_plan.planning.grasp_params import GraspParams, finger_geom
from vine_plan.planning.grasp_seed import bounds, closing_configurations, initial_guesses, precheck
from vine_plan.units import KPA

FEAS_TOL = 1e-5
"""Largest constraint violation of an accepted solution (constraints are scaled to O(1))."""


class Status(Enum):
    """Outcome of one candidate."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    PRECHECK_FAILED = "precheck_failed"
    UNDECIDED = "undecided"
    NOT_SOLVED = "not_solved"
    """Left unsolved: its bound on what it holds kept it from being chosen (the planner's call)."""


@dataclass(frozen=True)
class GraspSolution:
    """A candidate's answer: values in SI units, diagnostics and timings."""

    finger_set: str
    """Finger set name."""
    mode: str
    """``enclosure`` or ``fingertip``."""
    status: Status
    """Outcome of the NLP."""
    reason: str = ""
    """Why it failed, or the binding limits when it succeeded."""
    objective: float = math.nan
    """Objective value (lower is better)."""
    robustness: float = 0.0
    """Geometric robustness level t reached (the enclosure margins), 0–1."""
    load_factor: float = 0.0
    """Load factor reached: the NLP holds (1 + load factor) times the weight."""
    tip_m: np.ndarray | None = None
    """Grasp tip position [m], shape (3,)."""
    zeta_m: float = math.nan
    """Membrane offset of the reference mark at the grasp [m]."""
    toroid_rad: float = math.nan
    """Toroid angle of the finger set [rad]."""
    finger_pressure_pa: float = math.nan
    """Finger pressure [Pa]."""
    body_pressure_pa: float = math.nan
    """Body pressure [Pa]."""
    seating_m: float = math.nan
    """Object centre height above the distal-plane centre [m]."""
    bending_rad: float = math.nan
    """Bending of the fingers on the object [rad] (at most the free bending)."""
    fraction: float = 1.0
    """Where on the pleats the fingers touch the object (1 = fingertip)."""
    pivot_rad: tuple[float, float] = (0.0, 0.0)
    """Outward pivot φ of the right and the left finger about their bases [rad]."""
    roll_rad: float = 0.0
    """Roll of the base about its axis for this grasp [rad] (0 = as mounted)."""
    binding: tuple[str, ...] = ()
    """Constraints active at the solution."""
    basis: str = ""
    """Why an infeasible verdict holds: ``precheck`` (a necessary condition, :attr:`condition`) or
    ``converged`` (IPOPT's infeasibility detection, :attr:`min_violation`)."""
    condition: str = ""
    """The precheck's condition that refused the candidate."""
    min_violation: float = math.nan
    """Least constraint violation reached where IPOPT converged to infeasibility (scaled rows)."""
    stats: dict = field(default_factory=dict)
    """Solver statistics: iterations, return status, time."""

    @property
    def feasible(self) -> bool:
        """Whether the NLP found a grasp (the planner's later checks may still refuse it)."""
        return self.status is Status.OPTIMAL

    @property
    def infeasible(self) -> bool:
        """Whether the candidate was decided infeasible (by a precheck or a converged verdict)."""
        return self.status in (Status.INFEASIBLE, Status.PRECHECK_FAILED)


_PRECHECK = object()
"""Default of :func:`solve_grasp_nlp`'s ``refusal``: run the precheck."""


def _at(roll_rad: float) -> str:
    return f" at roll {math.degrees(roll_rad):.0f} deg" if roll_rad else ""


ELASTIC_STARTS = 2
"""Seeds the least-violation problem starts from, in turn, until one run converges (over the
54 objects of ``benchmarks/verdicts.py``, a second seed after a converged first never reached
zero in 138 candidates, so one converged run is the verdict)."""
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""IPOPT's return statuses of a converged run."""
CONVERGED_INFEASIBLE = ("Infeasible_Problem_Detected",)
"""IPOPT's own infeasibility detection: its restoration phase converged to a point of locally
least constraint violation that is not feasible."""


def solve_grasp_nlp(nlp: GraspNLP, prm: GraspParams, refusal=_PRECHECK) -> GraspSolution:
    """Solve for one object; a failure is a value with its reason, never an exception.

    ``refusal``: the precheck's answer when the caller already has it (None: the candidate goes
    to the NLP unchecked, as with ``--no-prechecks``). The grasp problem starts from the best
    seed; where it stops without a grasp (IPOPT's iteration limit, or its own local
    infeasibility detection), the least total violation of the constraints is minimized from
    the seeds in turn until a run converges (:meth:`GraspNLP.solve`, ``elastic``): at zero, the
    grasp problem goes on from that point; converged above zero, that violation is the verdict. The answer's status:
    OPTIMAL (a grasp), INFEASIBLE with a basis (``precheck`` naming its condition, or
    ``converged`` with the least violation reached), or UNDECIDED (nothing converged)."""
    t0 = time.perf_counter()
    refusal = precheck(nlp, prm) if refusal is _PRECHECK else refusal
    common = {"finger_set": nlp.finger_set, "mode": nlp.mode, "roll_rad": prm.roll_rad}
    if refusal:
        stats = {
            "iterations": 0,
            "return_status": "precheck",
            "solve_time_ms": (time.perf_counter() - t0) * 1e3,
            "success": False,
        }
        return GraspSolution(
            status=Status.PRECHECK_FAILED,
            reason=refusal.reason,
            basis="precheck",
            condition=refusal.condition,
            stats=stats,
            **common,
        )
    lbx, ubx = bounds(nlp, prm)
    pv = prm.vector
    phases: list[tuple[str, str, int]] = []

    def run(x0, elastic=False):
        out, st = nlp.solve(x0, pv, lbx, ubx, elastic=elastic)
        phases.append(("elastic" if elastic else "grasp", st.get("return_status", ""), int(st.get("iter_count", 0))))
        return out, st

    def violation(x):
        g = np.asarray(nlp.g_fn(x, pv)).ravel()
        return g, np.maximum(nlp.lbg - g, 0) + np.maximum(g - nlp.ubg, 0)

    seeds = initial_guesses(nlp, prm)
    sol, st = run(seeds[0])
    least = None  # the converged least-violation answer, when no grasp was reached
    if not st.get("success", False) and violation(sol["x"])[1].max(initial=0) > FEAS_TOL:
        for x0 in seeds[:ELASTIC_STARTS]:
            el, est = run(x0, elastic=True)
            if est.get("return_status") not in CONVERGED:
                continue
            if violation(el["x"])[1].max(initial=0) > FEAS_TOL:
                least = el  # converged above zero: the verdict
                break
            more, mst = run(el["x"])  # a feasible point: the grasp problem goes on from it
            if mst.get("success", False) or violation(more["x"])[1].max(initial=0) <= FEAS_TOL:
                sol, st = more, mst
            else:  # the feasible point itself is the answer (optimality not proven)
                el["f"] = nlp.objective(el["x"], pv)
                sol, st = el, {**mst, "success": False, "return_status": "feasible point of the elastic problem"}
            break
    elapsed = time.perf_counter() - t0
    # IPOPT relaxes bounds by ~1e-8: the constraints are judged where it stopped (clipping first
    # would break equalities through large coefficients, a torus sample's 30 N capacity times its
    # used fraction), the answer is reported within the bounds (the re-check and the SOCP judge it)
    x_raw = (least or sol)["x"]
    x = np.clip(x_raw, lbx, ubx)
    v = nlp.variables.unpack(x)
    g, viol = violation(x_raw)
    iterations = sum(k for *_, k in phases)
    stats = {
        "iterations": iterations,
        "return_status": st.get("return_status", ""),
        "solve_time_ms": elapsed * 1e3,
        "success": bool(st.get("success", False)),
        "phases": phases,
        "x": x,
    }
    worst = int(np.argmax(viol))
    feasible_point = viol.max(initial=0) <= FEAS_TOL
    if not feasible_point or not stats["success"]:
        if feasible_point:  # a feasible point at a stop that proved nothing: a grasp all the same
            stats["note"] = f"stopped ({stats['return_status']}) at a feasible point: optimality not proven"
        else:
            detected = any(ph[0] == "grasp" and ph[1] in CONVERGED_INFEASIBLE for ph in phases)
            converged = least is not None or detected
            status = Status.INFEASIBLE if converged else Status.UNDECIDED
            if least is not None:
                min_violation = least["f"]
                what = (
                    f"least total violation {min_violation:.3g} at convergence, most in {nlp.labels[worst]} "
                    f"({viol[worst]:.3g})"
                )
            elif detected:
                min_violation = float(viol[worst])
                what = f"least violation {viol[worst]:.3g} ({nlp.labels[worst]}) at IPOPT's converged infeasibility"
            else:
                min_violation = math.nan
                what = (
                    f"undecided after {iterations} iterations: no run converged "
                    f"({', '.join(f'{k} {r}' for k, r, _ in phases)}); {nlp.labels[worst]} still violated by "
                    f"{viol[worst]:.3g}"
                )
            reason = f"no {nlp.mode} grasp with {nlp.finger_set}{_at(prm.roll_rad)}: {what}"
            if nlp.mode == "enclosure" and converged:  # why, where a verdict was reached (not when undecided)
                _, fg = finger_geom(nlp.robot, nlp.finger_set)
                tight = closing_configurations(fg, nlp.upper("bend"), prm, slack_m=1e-3)
                if tight.with_crossing and not tight.without_crossing:
                    reason = (
                        f"the fingers of {nlp.finger_set} interdigitate (they close on it only by crossing): " + reason
                    )
            return GraspSolution(
                status=status,
                reason=reason,
                objective=float(sol["f"]),
                basis="converged" if converged else "",
                min_violation=float(min_violation),
                stats=stats,
                **common,
            )
    active = tuple(
        lab
        for lab, gi, lo, hi in zip(nlp.labels, g, nlp.lbg, nlp.ubg, strict=True)
        if lo != hi and (abs(gi - lo) < 1e-5 or abs(gi - hi) < 1e-5)
    )
    return GraspSolution(
        status=Status.OPTIMAL,
        reason="binding: " + ", ".join(active[:6]) + (" …" if len(active) > 6 else "") if active else "no binding",
        objective=float(sol["f"]),
        robustness=v["t"],
        load_factor=v["t_load"],
        tip_m=np.array([v["px"], v["py"], v["pz"]]),
        zeta_m=v["zeta"],
        toroid_rad=float(tool_toroid_angle(nlp.robot, nlp.robot.tool(nlp.finger_set), v["zeta"])),
        finger_pressure_pa=v["p_finger_kpa"] * KPA,
        body_pressure_pa=v["p_body_kpa"] * KPA,
        seating_m=v["seat"],
        bending_rad=v["bend"],
        fraction=v["fraction"],
        pivot_rad=(v["finger R pivot"], v["finger L pivot"]),
        binding=active,
        stats=stats,
        **common,
    )
