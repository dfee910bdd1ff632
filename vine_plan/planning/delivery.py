"""Payload delivery scheduling (paper Fig. 6F, movie S7; MODEL.md §7).

Payloads ride inside the tail at material positions along the membrane. They leave in
membrane order (first in, first out): the one nearest the opening goes first, and a
payload is released when its material point passes the distal opening, where the tail
meets the torus (ζ = −L_torus/2). Each delivery is one synchronized five-motor move that
brings the tip to its target and the payload to the opening together (timed by ruckig);
along it the next payload must stay inside, checked on the sampled trajectory.

With a pool of interchangeable payloads the scheduler chooses which target each payload
goes to, which fixes the visiting order of the targets, minimizing the total time. The
move cost c(s, a, b) from target a to target b at delivery step s (the membrane offset of
a delivery depends on which payload is leaving) is precomputed with ruckig; exact
dynamic programming over subsets (Held–Karp) solves up to ``EXACT_LIMIT`` targets, and a
nearest-neighbour + 2-opt heuristic beyond, reported with a lower bound.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vine_plan.errors import InfeasibleError, InvalidInputError
from vine_plan.models.body import collapse_margin, default_body_pressure
from vine_plan.models.kinematics import TipState, ik_travel, launch_angle, validate_tip
from vine_plan.models.membrane import state_violations
from vine_plan.plan import Plan
from vine_plan.plan.scene import Scene, SceneTarget
from vine_plan.planning.builder import PlanBuilder
from vine_plan.planning.timing import motion_limits, ruckig_trajectory
from vine_plan.robot.spec import RobotSpec
from vine_plan.schema import Table, load_toml
from vine_plan.units import GRAM, MM

DELIVERY_SCHEMA = "vine_plan.delivery/1"
EXACT_LIMIT = 14
"""Largest number of targets solved exactly."""
RELEASE_MARGIN_M = 0.01
"""How far past the opening a delivered payload is carried, so it is out [m]."""


@dataclass(frozen=True)
class Payload:
    """A payload inside the tail."""

    name: str
    material_m: float
    """Material position relative to the membrane reference mark [m]."""
    mass_kg: float
    size_m: float
    target: str = ""
    """Fixed target name (fixed assignment), else empty."""


@dataclass(frozen=True)
class Target:
    """A delivery target."""

    name: str
    tip_m: np.ndarray
    """Tip position at release [m], shape (3,)."""
    tolerance_m: float


@dataclass
class DeliveryProblem:
    """A delivery problem: payloads, targets, start state."""

    name: str
    payloads: list[Payload]
    """In membrane (release) order: the first leaves first."""
    targets: list[Target]
    start: TipState
    pool: bool
    """True: payloads are interchangeable and the scheduler assigns targets."""
    lumen_m: float
    source: str = ""
    expected: dict = field(default_factory=dict)


MAX_TARGETS = 64
"""Most targets (and payloads) in one delivery problem."""
BIG_MM = 1e5
"""Bound on positions in a delivery file [mm] (100 m)."""
DELIVERY_EXPECTED: tuple[tuple[str, type], ...] = (("feasible", bool), ("optimal", bool), ("reason", str))
"""The expectations a delivery problem may state (checked by ``vine-plan bench``)."""


def random_instance(seed: int, n_targets: int, n_payloads: int, spacing_mm: float = 45.0) -> dict:
    """A seeded random delivery problem (targets in front of the prototype, payloads in the tail)."""
    rng = np.random.default_rng(seed)
    targets = [
        {
            "name": f"T{i}",
            "tip_mm": [float(rng.uniform(-80, 80)), float(rng.uniform(-80, 80)), float(rng.uniform(420, 560))],
        }
        for i in range(n_targets)
    ]
    payloads = [
        {"name": f"P{i}", "material_mm": -180.0 - spacing_mm * i, "mass_g": 5, "size_mm": 20} for i in range(n_payloads)
    ]
    return {"name": f"random_{seed}", "assignment": "pool", "targets": targets, "payloads": payloads}


def _tip(t: Table, key: str) -> np.ndarray:
    v = t.vector(key, 3, "mm", lo=-BIG_MM, hi=BIG_MM)
    return validate_tip(np.array(v, float) * MM, f"{t.where}: {t.name(key)}")


def _read_target(t: Table, i: int) -> Target:
    name = t.string("name", default=f"T{i + 1}", max_len=100)
    tip = _tip(t, "tip_mm")
    tol = t.number("tolerance_mm", "mm", lo=0.0, hi=1e3, default=5.0) * MM
    t.finish()
    return Target(name, tip, tol)


def _check_reach(robot: RobotSpec, where: str, target: Target) -> None:
    reasons = state_violations(robot, TipState(target.tip_m, 0.0))
    reasons = [r for r in reasons if "reservoir" not in r and "spool" not in r and "tool" not in r]
    if reasons:
        raise InfeasibleError(f"{where}: target {target.name} is out of reach: {reasons[0]}", tuple(reasons))


def _read_payload(t: Table, i: int, robot: RobotSpec, lumen: float, fixed: bool, tnames: list[str]) -> Payload:
    name = t.string("name", default=f"P{i + 1}", max_len=100)
    if t.has("slot"):
        slots = [tl.name for tl in robot.tools_of("payload")]
        slot = t.string("slot", max_len=100)
        if slot not in slots:
            raise t.error("slot", slot, f"must name a payload slot of the robot: {', '.join(slots) or 'none'}")
        for k in ("material_mm", "mass_g", "size_mm"):
            if t.has(k):
                raise t.error(k, t.data[k], f"given by the slot {slot!r}: give either slot or {k}")
        tool = robot.tool(slot)
        material, mass, size = tool.material_m, tool.mass_kg, tool.size_m
    else:
        material = t.number("material_mm", "mm", lo=-BIG_MM, hi=BIG_MM) * MM
        mass = t.number("mass_g", "g", lo=0.0, hi=1e5) * GRAM
        size = t.number("size_mm", "mm", lo=0.0, lo_open=True, hi=1e3) * MM
    if size > lumen:
        raise t.error("size_mm", round(size / MM, 3), f"must be > 0 and pass the lumen ({lumen / MM:g} mm)")
    target = ""
    if fixed:
        target = t.string("target", max_len=100)
        if target not in tnames:
            raise t.error("target", target, f"must name a target: {', '.join(tnames)}")
    elif t.has("target"):
        raise t.error("target", t.data["target"], 'a payload names its target only with assignment = "fixed"')
    t.finish()
    return Payload(name, material, mass, size, target)


def _unique(r: Table, key: str, names: list[str]) -> None:
    dup = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if dup is not None:
        raise r.error(key, names, f"names must be unique ({dup!r} is given twice)")


def parse_delivery(d: dict, robot: RobotSpec, where: str = "<delivery>") -> DeliveryProblem:
    """Validate a parsed delivery table (strictly: every key at every level), then refuse targets
    out of reach (InfeasibleError)."""
    r = Table(d, where)
    if r.has("generate"):  # a seeded random instance: generate = {seed, targets, payloads}
        g = r.sub("generate")
        gen = random_instance(
            g.integer("seed", lo=0, hi=2**32 - 1, default=0),
            g.integer("targets", lo=1, hi=MAX_TARGETS, default=4),
            g.integer("payloads", lo=1, hi=MAX_TARGETS, default=3),
        )
        g.finish()
        r = Table({**gen, **d}, where)  # the file's own keys win over the generated ones
        r.has("generate")
    r.string("schema", default=DELIVERY_SCHEMA, choices=(DELIVERY_SCHEMA,))
    name = r.string("name", default=Path(where).stem or "delivery", max_len=200)
    source = r.string("source", default="", empty=True)
    fixed = r.string("assignment", default="pool", choices=("pool", "fixed")) == "fixed"
    lumen = r.number("lumen_mm", "mm", lo=0.0, lo_open=True, hi=1e3, default=robot.body_radius_m / MM) * MM
    targets = [_read_target(t, i) for i, t in enumerate(r.tables("targets", min_len=1, max_len=MAX_TARGETS))]
    tnames = [t.name for t in targets]
    _unique(r, "targets", tnames)
    rows = r.tables("payloads", min_len=1, max_len=MAX_TARGETS)
    payloads = [_read_payload(t, i, robot, lumen, fixed, tnames) for i, t in enumerate(rows)]
    _unique(r, "payloads", [p.name for p in payloads])
    mats = sorted(p.material_m for p in payloads)
    for a, b in itertools.pairwise(mats):
        if b - a < 1e-6:
            raise r.error("payloads", round(a / MM, 3), "two payloads at the same membrane position")
    if len(payloads) > len(targets):
        raise r.error("payloads", len(payloads), f"more payloads than targets ({len(targets)})")
    if fixed and len({p.target for p in payloads}) != len(payloads):
        raise r.error("payloads", [p.target for p in payloads], "two payloads share a target")
    payloads.sort(key=lambda p: -p.material_m)  # nearest the opening first
    home = TipState.home(robot)
    st = r.sub("start", required=False)
    tip = _tip(st, "tip_mm") if st.has("tip_mm") else home.tip_m
    start = TipState(tip, st.number("zeta_mm", "mm", lo=-BIG_MM, hi=BIG_MM, default=home.zeta_m / MM) * MM)
    st.finish()
    expected = r.expected("expected", DELIVERY_EXPECTED) or {}
    r.finish()
    for t in targets:  # well-formed: now whether it can be done
        _check_reach(robot, where, t)
    return DeliveryProblem(name, payloads, targets, start, not fixed, lumen, source, expected)


def load_delivery(path: str | Path, robot: RobotSpec) -> DeliveryProblem:
    """Load and validate a delivery problem file."""
    return parse_delivery(load_toml(path, "delivery file"), robot, str(path))


# --------------------------------------------------------------------------------------


def release_zeta(robot: RobotSpec, payload: Payload) -> float:
    """Membrane offset (of the reference mark) that puts a payload just past the opening [m]."""
    return -robot.torus_length_m / 2 + RELEASE_MARGIN_M - payload.material_m


def move_duration(robot: RobotSpec, a: TipState, b: TipState) -> float:
    """Duration of the synchronized, jerk-limited move between two states [s] (ruckig, no sampling)."""
    d = ik_travel(robot, a, b.tip_m, b.zeta_m)
    if np.max(np.abs(d)) < 1e-12:
        return 0.0
    vmax, amax, jmax = motion_limits(robot)
    return float(ruckig_trajectory(5, d, vmax, amax, jmax).duration)


def cost_tensor(robot: RobotSpec, prob: DeliveryProblem) -> tuple[np.ndarray, np.ndarray]:
    """(first[b], c[s, a, b]): time of the first delivery to target b from the start, and of
    delivery step s (≥ 1) from target a to target b [s]; inf where a state is infeasible."""
    n, m = len(prob.targets), len(prob.payloads)
    states = [[TipState(t.tip_m, release_zeta(robot, p)) for t in prob.targets] for p in prob.payloads]
    ok = np.array([[not _violations(robot, prob, s, st) for st in row] for s, row in enumerate(states)])
    first = np.array([move_duration(robot, prob.start, states[0][b]) if ok[0, b] else math.inf for b in range(n)])
    c = np.full((m, n, n), math.inf)
    for s in range(1, m):
        for a in range(n):
            for b in range(n):
                if a != b and ok[s, b] and ok[s - 1, a]:
                    c[s, a, b] = move_duration(robot, states[s - 1][a], states[s][b])
    return first, c


def _violations(robot: RobotSpec, prob: DeliveryProblem, step: int, state: TipState) -> list[str]:
    out = state_violations(robot, state)
    length = float(np.linalg.norm(state.tip_m))
    # payloads still inside ride along the tail: each loads the base with its own lever arm
    # (its distance from the base, about |P_E| - |ζ_k|), i.e. a moment-equivalent tip mass
    inside = sum(
        p.mass_kg * max(0.0, length + min(0.0, state.zeta_m + p.material_m)) / length for p in prob.payloads[step + 1 :]
    )
    beta = launch_angle(state.tip_m, -np.asarray(robot.gravity_dir))
    body = default_body_pressure(robot)
    if collapse_margin(robot, body, length, inside, beta) < 0:
        out.append(f"collapse: {inside / GRAM:.0f} g of payloads inside at {length / MM:.0f} mm")
    return out


@dataclass
class Schedule:
    """A delivery schedule."""

    order: list[str]
    """Target names in delivery order (payload i goes to order[i])."""
    total_time_s: float
    optimal: bool
    bound_s: float
    solve_time_ms: float
    method: str
    plan: Plan | None = None

    def to_dict(self, prob: DeliveryProblem) -> dict:
        """JSON form."""
        return {
            "problem": prob.name,
            "order": self.order,
            "assignment": {p.name: t for p, t in zip(prob.payloads, self.order, strict=False)},
            "total_time_s": round(self.total_time_s, 4),
            "optimal": self.optimal,
            "bound_s": round(self.bound_s, 4),
            "gap": round(self.total_time_s / self.bound_s - 1, 6) if self.bound_s > 0 else 0.0,
            "solve_time_ms": round(self.solve_time_ms, 3),
            "method": self.method,
            "duration_s": None if self.plan is None else round(self.plan.duration_s, 4),
        }


def route_time(first, c, route: list[int]) -> float:
    """Total move time of a route (target indices in delivery order) [s]."""
    t = first[route[0]]
    for s in range(1, len(route)):
        t += c[s, route[s - 1], route[s]]
    return float(t)


def _held_karp(first, c, m: int, n: int) -> tuple[float, list[int]]:
    """Exact best route of m deliveries over n targets (each target at most once)."""
    best = {}
    for b in range(n):
        best[(1 << b, b)] = (first[b], -1)
    layer = [(1 << b, b) for b in range(n) if math.isfinite(first[b])]
    for s in range(1, m):
        nxt = {}
        for mask, a in layer:
            base = best[(mask, a)][0]
            row = c[s, a]
            for b in range(n):
                if mask >> b & 1 or not math.isfinite(row[b]):
                    continue
                key = (mask | 1 << b, b)
                v = base + row[b]
                if key not in nxt or v < nxt[key][0]:
                    nxt[key] = (v, a)
        for k, v in nxt.items():
            best[k] = v
        layer = list(nxt)
    if not layer:
        return math.inf, []
    mask, b = min(layer, key=lambda k: best[k][0])
    total = best[(mask, b)][0]
    route = [b]
    while True:
        prev = best[(mask, b)][1]
        if prev < 0:
            break
        mask &= ~(1 << b)
        b = prev
        route.append(b)
    return total, route[::-1]


def _heuristic(first, c, m: int, n: int) -> tuple[float, list[int]]:
    """Nearest neighbour from every first target, then 2-opt moves and swaps with unused targets."""
    best_t, best_r = math.inf, []
    for start in range(n):
        if not math.isfinite(first[start]):
            continue
        route = [start]
        for s in range(1, m):
            cand = [(c[s, route[-1], b], b) for b in range(n) if b not in route]
            t, b = min(cand)
            if not math.isfinite(t):
                break
            route.append(b)
        if len(route) < m:
            continue
        t = route_time(first, c, route)
        improved = True
        while improved:
            improved = False
            for i in range(m):
                for j in range(i + 1, m):
                    r2 = route[:i] + route[i : j + 1][::-1] + route[j + 1 :]
                    t2 = route_time(first, c, r2)
                    if t2 < t - 1e-9:
                        route, t, improved = r2, t2, True
                for b in range(n):
                    if b in route:
                        continue
                    r2 = [*route[:i], b, *route[i + 1 :]]
                    t2 = route_time(first, c, r2)
                    if t2 < t - 1e-9:
                        route, t, improved = r2, t2, True
        if t < best_t:
            best_t, best_r = t, route
    return best_t, best_r


def lower_bound(first, c, m: int) -> float:
    """A lower bound on the total time: the cheapest first move plus the cheapest move of each step."""
    return float(np.min(first) + sum(np.min(c[s]) for s in range(1, m)))


def schedule(
    robot: RobotSpec, prob: DeliveryProblem, order: list[str] | None = None, exact_limit: int = EXACT_LIMIT
) -> Schedule:
    """Choose (or evaluate, with ``order``) the targets' delivery order and build its plan."""
    t0 = time.perf_counter()
    first, c = cost_tensor(robot, prob)
    m, n = len(prob.payloads), len(prob.targets)
    names = [t.name for t in prob.targets]
    bound = lower_bound(first, c, m) if m > 1 else float(np.min(first))
    if order is not None:
        unknown = [o for o in order if o not in names]
        if unknown or len(order) != m or len(set(order)) != m:
            raise InvalidInputError(f"--order {','.join(order)}: give {m} distinct targets of {', '.join(names)}")
        route = [names.index(o) for o in order]
        total, optimal, method = route_time(first, c, route), False, "given"
    elif not prob.pool:
        route = [names.index(p.target) for p in prob.payloads]
        total, optimal, method = route_time(first, c, route), True, "fixed"
    elif n <= exact_limit:
        total, route = _held_karp(first, c, m, n)
        optimal, method = True, "exact (dynamic programming over subsets)"
        bound = total
    else:
        total, route = _heuristic(first, c, m, n)
        optimal, method = False, "heuristic (nearest neighbour + 2-opt), with a lower bound"
    if not route or not math.isfinite(total):
        raise InfeasibleError(f"{prob.name}: no feasible delivery order (targets out of reach or collapse)")
    sched = Schedule([names[i] for i in route], total, optimal, bound, (time.perf_counter() - t0) * 1e3, method)
    sched.plan = build_delivery_plan(robot, prob, route)
    return sched


def build_delivery_plan(robot: RobotSpec, prob: DeliveryProblem, route: list[int]) -> Plan:
    """One synchronized move per delivery; the next payload is checked never to reach the
    opening early on the sampled trajectory."""
    b = PlanBuilder(robot, prob.start)
    opening = -robot.torus_length_m / 2
    for s, ti in enumerate(route):
        p, t = prob.payloads[s], prob.targets[ti]
        target = TipState(t.tip_m, release_zeta(robot, p))
        before = b.state
        motion = b.move("deliver", target, f"{p.name} to {t.name}: tip and payload arrive together")
        if s + 1 < len(prob.payloads):
            nxt = prob.payloads[s + 1]
            d = ik_travel(robot, before, target.tip_m, target.zeta_m)
            k = int(np.argmax(np.abs(d)))
            frac = motion.position_m[:, k] / d[k] if abs(d[k]) > 0 else np.zeros(len(motion.position_m))
            zeta_path = before.zeta_m + frac * (target.zeta_m - before.zeta_m)  # phase-synchronized line
            if np.any(zeta_path + nxt.material_m >= opening):
                raise InfeasibleError(f"delivery of {p.name}: {nxt.name} would reach the opening early")
    summary = {
        "problem": prob.name,
        "order": [prob.targets[i].name for i in route],
        "payloads": [p.name for p in prob.payloads],
        "targets": [  # every target, used or not, for figures and the viewer
            {
                "name": t.name,
                "tip_mm": np.round(np.asarray(t.tip_m) / MM, 4).tolist(),
                "tolerance_mm": t.tolerance_m / MM,
            }
            for t in prob.targets
        ],
    }
    scene = Scene(
        targets=tuple(
            SceneTarget(t.name, tuple(float(v) for v in t.tip_m), float(t.tolerance_m)) for t in prob.targets
        ),
        order=tuple(prob.targets[i].name for i in route),
    )
    return b.build("delivery", summary, scene)


def preposition(robot: RobotSpec, tool_name: str, growth_m: float, start: TipState | None = None) -> dict:
    """Where to cycle a tool before entering a tight opening by eversion alone, so that it
    emerges at the tip (the distal point) when growth of ``growth_m`` ends (paper Discussion)."""
    from vine_plan.models.modes import walls_held_zeta

    if not math.isfinite(growth_m) or not 0 < growth_m <= robot.deployable_length_m:
        raise InvalidInputError(
            f"--growth-mm = {growth_m / MM!r}: must be a finite number > 0 and at most the deployable length "
            f"({robot.deployable_length_m / MM:g} mm)"
        )
    tool = robot.tool(tool_name)
    start = start or TipState.home(robot)
    n = start.tip_m / np.linalg.norm(start.tip_m)
    end_tip = start.tip_m + growth_m * n
    drift = walls_held_zeta(robot, start, end_tip) - start.zeta_m  # eversion carries the membrane outward
    zeta_before = -drift - tool.material_m  # reference-mark offset that ends with the tool at ζ = 0
    cycle = zeta_before - start.zeta_m
    before = TipState(start.tip_m, zeta_before)
    after = TipState(end_tip, zeta_before + drift)
    reasons = state_violations(robot, before) + state_violations(robot, after)
    return {
        "tool": tool_name,
        "growth_mm": round(growth_m / MM, 3),
        "cycle_mm": round(cycle / MM, 3),
        "tool_offset_before_mm": round((zeta_before + tool.material_m) / MM, 3),
        "tool_offset_after_mm": round((after.zeta_m + tool.material_m) / MM, 6),
        "feasible": not reasons,
        "reasons": reasons,
    }
