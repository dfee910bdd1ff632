"""Suite problems of kind ``kinematics``: the paper's validation trajectories (Fig. 3B, S6)
as plans, run on the twin, and their waypoint errors.

H (40 mm) and "+" (80 mm) planar positioning, axial extension and retraction (200 mm),
and membrane cycling (60 mm). Each waypoint is a segment; the mean waypoint error is the
distance between the true pose after settling and the commanded one (the membrane
offset for cycling, which the paper measured with a sensor on the distal fold), in mm
and as a percentage of the maximum excursion. The paper measured 2.7, 5.1, 10.0 and
3.4 mm open loop (5.0–6.8 %, n = 5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vine_plan.models.kinematics import TipState
from vine_plan.planning.builder import PlanBuilder
from vine_plan.robot.spec import RobotSpec
from vine_plan.schema import Table
from vine_plan.units import MM

KINEMATICS_SCHEMA = "vine_plan.bench.kinematics/1"
TRAJECTORIES = ("H", "plus", "axial", "cycling")
KINEMATICS_EXPECTED = (("(open|closed)_loop_percent_(min|max)", float),)

PAPER_ERRORS_MM = {"H": 2.7, "plus": 5.1, "axial": 10.0, "cycling": 3.4}
"""Open-loop mean waypoint errors measured in the paper (Results, Fig. 3B)."""
EXCURSION_MM = {"H": 40.0, "plus": 80.0, "axial": 200.0, "cycling": 60.0}
"""Maximum commanded excursion of each trajectory (paper Results)."""
CENTRE_MM = (0.0, 0.0, 400.0)


def waypoints(name: str) -> list[TipState]:
    """Waypoints of a validation trajectory (tip [m], membrane offset [m])."""
    cx, cy, cz = CENTRE_MM
    if name == "H":
        xy = [(-20, -20), (-20, 20), (-20, 0), (20, 0), (20, 20), (20, -20)]
        pts = [((cx + x), (cy + y), cz) for x, y in xy]
        return [TipState.from_mm(p, 0.0) for p in pts]
    if name == "plus":
        xy = [(0, 0), (40, 0), (-40, 0), (0, 40), (0, -40)]  # the four arm ends, through the centre
        return [TipState.from_mm((cx + x, cy + y, cz), 0.0) for x, y in xy]
    if name == "axial":
        return [TipState.from_mm((cx, cy, cz + dz), 0.0) for dz in (0, 100, 200, 100, 0)]
    if name == "cycling":
        return [TipState.from_mm(CENTRE_MM, z) for z in (0, 30, 60, 30, 0)]
    raise ValueError(f"unknown trajectory {name!r}: one of {', '.join(TRAJECTORIES)}")


def trajectory_plan(robot: RobotSpec, name: str):
    """The trajectory as a plan starting at its first waypoint."""
    pts = waypoints(name)
    b = PlanBuilder(robot, pts[0])
    for i, p in enumerate(pts[1:], start=1):
        b.move("move", p, f"{name} waypoint {i}")
    return b.build("task"), pts


@dataclass
class TrajectoryError:
    """Mean waypoint error of one run."""

    name: str
    mean_mm: float
    percent: float


def waypoint_error(name: str, true_states: list[TipState], commanded: list[TipState]) -> TrajectoryError:
    """Mean waypoint error of the true end states against the commanded waypoints."""
    if name == "cycling":
        errs = [abs(t.zeta_m - c.zeta_m) for t, c in zip(true_states, commanded, strict=True)]
    else:
        errs = [float(np.linalg.norm(t.tip_m - c.tip_m)) for t, c in zip(true_states, commanded, strict=True)]
    mean = float(np.mean(errs)) / MM
    return TrajectoryError(name, mean, 100.0 * mean / EXCURSION_MM[name])


def trajectory_errors(robot: RobotSpec, name: str, seeds: int, closed_loop: bool) -> list[TrajectoryError]:
    """Run a validation trajectory on the twin (calibrated drift, one seed per run) and measure
    each run's mean waypoint error."""
    from vine_plan.errors import ExecutionError
    from vine_plan.exec.backend import SimBackend, VirtualClock
    from vine_plan.exec.executor import ExecConfig, Executor
    from vine_plan.exec.twin import DriftModel, TwinConfig

    plan, pts = trajectory_plan(robot, name)
    pressures = dict(plan.start_pressure_pa)
    out = []
    for seed in range(seeds):
        be = SimBackend(robot, pts[0], plan.motor_counts[0], pressures, TwinConfig(drift=DriftModel(seed=seed)))
        ex = Executor(robot, be, ExecConfig(closed_loop=closed_loop), clock=VirtualClock())
        res = ex.run(plan)
        if not res.succeeded:
            raise ExecutionError(f"{name} (seed {seed}): {res.reason}")
        out.append(waypoint_error(name, ex.true_at_segment_end, pts[1:]))
    return out


@dataclass(frozen=True)
class KinematicsProblem:
    """A trajectory-accuracy problem: run ``trajectory`` ``seeds`` times, open and closed loop."""

    trajectory: str
    seeds: int
    paper_percent: float | None
    source: str
    expected: dict | None


def parse_kinematics(data: dict, where: str) -> KinematicsProblem:
    """Validate a ``vine_plan.bench.kinematics/1`` file."""
    r = Table(data, where)
    r.string("schema", choices=(KINEMATICS_SCHEMA,))
    prob = KinematicsProblem(
        trajectory=r.string("trajectory", choices=TRAJECTORIES),
        seeds=r.integer("seeds", lo=1, hi=100, default=5),
        paper_percent=r.number("paper_percent", "%", lo=0, hi=100, default=None),
        source=r.string("source", default="", empty=True),
        expected=r.expected("expected", KINEMATICS_EXPECTED),
    )
    r.finish()
    return prob


def evaluate_kinematics(robot: RobotSpec, prob: KinematicsProblem) -> tuple[dict, str]:
    """Mean open- and closed-loop waypoint errors [% of the excursion], and a one-line metric."""
    out = {}
    for closed in (False, True):
        errs = [e.percent for e in trajectory_errors(robot, prob.trajectory, prob.seeds, closed)]
        out["closed_loop_percent" if closed else "open_loop_percent"] = round(float(np.mean(errs)), 4)
    paper = "?" if prob.paper_percent is None else f"{prob.paper_percent:g}"
    metric = f"open {out['open_loop_percent']:.2f}% (paper {paper}%), closed {out['closed_loop_percent']:.2f}%"
    return out, metric
