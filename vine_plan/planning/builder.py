"""Task sequences: segments from kinematic states, checked, timed, and sampled into a Plan.

:class:`PlanBuilder` is the one place where a sequence of motion and pressure segments
becomes a :class:`vine_plan.plan.Plan`: every segment's end state comes from the
kinematics, states along it are checked against workspace, inventory and tool limits,
motions are timed by ruckig and pressures ramped at their channels' rates. Grasp,
task and delivery planners all build their plans through it.
"""

from __future__ import annotations

import math

import numpy as np

from vine_plan.errors import InfeasibleError
from vine_plan.models.body import default_body_pressure
from vine_plan.models.kinematics import TipState, ik_travel, travel_to_counts
from vine_plan.models.membrane import feasible_mask, state_violations, tool_offsets
from vine_plan.plan import SEGMENT_KINDS, Plan, PlanState, Segment, StepRef
from vine_plan.plan.scene import Scene
from vine_plan.planning.timing import MOTOR_DT, PRESSURE_DT, Motion, ramp_duration, ramp_value, time_motion
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import KPA

CHECK_POINTS = 6
"""States checked inside each motion segment (besides its ends)."""


def _plan_state(robot: RobotSpec, state: TipState, travel_home_m: np.ndarray) -> PlanState:
    return PlanState.of(state, travel_to_counts(robot, travel_home_m))


def _label(kind: str, step: StepRef | None) -> str:
    """How a segment is named in messages: its task step, else its kind."""
    return step.label if step else kind


class PlanBuilder:
    """Accumulates checked, timed segments from a start state and start pressures [Pa]."""

    def __init__(self, robot: RobotSpec, start: TipState, pressures_pa: dict[str, float] | None = None) -> None:
        self.robot = robot
        self.home = TipState.home(robot)
        self.start = TipState(np.asarray(start.tip_m, float).copy(), float(start.zeta_m))
        self.state = self.start
        self.pressure = {ch: 0.0 for ch in robot.pressure}
        self.pressure["body"] = default_body_pressure(robot)
        self.pressure.update(pressures_pa or {})
        self.start_pressure = dict(self.pressure)
        self.t = 0.0
        self.segments: list[Segment] = []
        self._motor: list[np.ndarray] = [self._travel_home(self.state)[None, :]]
        self._ramps: list[tuple[float, dict[str, tuple[float, float, float]]]] = []
        self._tip: list[tuple[float, np.ndarray]] = [(0.0, self.state.tip_m.copy())]
        reasons = state_violations(robot, self.state)
        if reasons:
            raise InfeasibleError("the start state is infeasible: " + "; ".join(reasons), tuple(reasons))

    def _travel_home(self, state: TipState) -> np.ndarray:
        return ik_travel(self.robot, self.home, state.tip_m, state.zeta_m)

    def _check_along(self, kind: str, a: TipState, b: TipState) -> None:
        fr = np.linspace(0.0, 1.0, CHECK_POINTS + 2)[1:]
        tips = a.tip_m[None, :] + fr[:, None] * (b.tip_m - a.tip_m)[None, :]
        zetas = a.zeta_m + fr * (b.zeta_m - a.zeta_m)
        ok = feasible_mask(self.robot, tips, zetas)
        if ok.all():
            return
        for s in fr[~ok]:
            st = TipState(a.tip_m + s * (b.tip_m - a.tip_m), a.zeta_m + s * (b.zeta_m - a.zeta_m))
            reasons = state_violations(self.robot, st)
            if reasons:
                where = "at its end" if s == 1.0 else f"{100 * s:.0f}% along"
                msg = f"segment {len(self.segments) + 1} ({kind}) is infeasible {where}: " + "; ".join(reasons)
                raise InfeasibleError(msg, tuple(f"{kind}: {r}" for r in reasons))

    def _ramps_for(self, targets_pa: dict[str, float] | None):
        ramps, longest = {}, 0.0
        for ch, p1 in (targets_pa or {}).items():
            c = self.robot.pressure[ch]
            if not c.min_pa - 1e-9 <= p1 <= c.max_pa + 1e-9:
                raise InfeasibleError(
                    f"{ch} pressure {p1 / KPA:g} kPa is outside {c.min_pa / KPA:g}-{c.max_pa / KPA:g} kPa"
                )
            p0 = self.pressure[ch]
            if abs(p1 - p0) > 1e-9:
                ramps[ch] = (p0, p1, c.rate_pa_s)
                longest = max(longest, ramp_duration(p0, p1, c.rate_pa_s))
        return ramps, longest

    def move(
        self,
        kind: str,
        target: TipState,
        note: str = "",
        pressures_pa: dict[str, float] | None = None,
        step: StepRef | None = None,
    ) -> Motion:
        """A motion segment to ``target`` (with optional pressure ramps during it), of task ``step``."""
        target = TipState(np.asarray(target.tip_m, float).copy(), float(target.zeta_m))
        self._check_along(_label(kind, step), self.state, target)
        ramps, ramp_t = self._ramps_for(pressures_pa)
        delta = ik_travel(self.robot, self.state, target.tip_m, target.zeta_m)
        motion = time_motion(self.robot, delta, min_duration_s=ramp_t)
        self._append(kind, target, motion, ramps, note, step)
        return motion

    def hold(
        self,
        kind: str,
        pressures_pa: dict[str, float],
        note: str = "",
        min_duration_s: float = 0.0,
        step: StepRef | None = None,
    ) -> None:
        """A pressure-only segment: motors hold while channels ramp to ``pressures_pa``."""
        ramps, ramp_t = self._ramps_for(pressures_pa)
        motion = time_motion(self.robot, np.zeros(5), min_duration_s=max(ramp_t, min_duration_s, MOTOR_DT))
        self._append(kind, self.state, motion, ramps, note, step)

    def _append(self, kind, target, motion: Motion, ramps, note, step) -> None:
        if kind not in SEGMENT_KINDS:
            raise ValueError(f"segment kind {kind!r}: must be one of {', '.join(SEGMENT_KINDS)}")
        start_home = self._travel_home(self.state)
        end_home = self._travel_home(target)
        for ch, (_p0, p1, _r) in ramps.items():
            self.pressure[ch] = p1
        self._ramps.append((self.t, ramps))
        seg = Segment(
            kind=kind,
            t_start_s=round(self.t, 6),
            duration_s=round(motion.duration_s, 6),
            start=_plan_state(self.robot, self.state, start_home),
            end=_plan_state(self.robot, target, end_home),
            tools_zeta_m=dict(tool_offsets(self.robot, target.zeta_m)),
            pressure_target_pa=dict(self.pressure),
            synchronization=motion.synchronization,
            note=note,
            step=step,
        )
        self.segments.append(seg)
        if len(motion.t_s) > 1:
            self._motor.append(start_home[None, :] + motion.position_m[1:])
            frac = np.linspace(0, 1, 5)[1:]
            for f in frac:
                tip = self.state.tip_m + f * (target.tip_m - self.state.tip_m)
                self._tip.append((self.t + f * motion.duration_s, tip))
        self.t += motion.duration_s
        self.state = target

    def build(self, kind: str, summary: dict | None = None, scene: Scene | None = None) -> Plan:
        """The finished plan (``summary``: its report for people; ``scene``: what it acts on)."""
        travel = np.vstack(self._motor)
        t = np.arange(len(travel)) * MOTOR_DT
        channels = tuple(self.robot.pressure)
        n_p = math.floor(self.t / PRESSURE_DT + 1e-9) + 1
        pt = np.arange(n_p) * PRESSURE_DT
        pk = np.empty((n_p, len(channels)))
        current = dict(self.start_pressure)
        bounds = [t0 for t0, _ in self._ramps] + [math.inf]
        for k, (t0, ramps) in enumerate(self._ramps):
            sl = (pt >= t0 - 1e-9) & (pt < bounds[k + 1] - 1e-9)
            for j, ch in enumerate(channels):
                if ch in ramps:
                    p0, p1, rate = ramps[ch]
                    pk[sl, j] = ramp_value(p0, p1, rate, pt[sl] - t0)
                    current[ch] = p1
                else:
                    pk[sl, j] = current[ch]
        last = pt >= bounds[-2] - 1e-9 if self._ramps else np.ones(n_p, bool)
        for j, ch in enumerate(channels):  # the final sample holds every channel's last target
            pk[last & (pt >= self.t - 1e-9), j] = current[ch]
        return Plan(
            robot_name=self.robot.name,
            robot_hash=self.robot.hash,
            kind=kind,
            start=_plan_state(self.robot, self.start, self._travel_home(self.start)),
            start_pressure_pa=dict(self.start_pressure),
            segments=self.segments,
            motor_t_s=np.round(t, 6),
            motor_counts=travel_to_counts(self.robot, travel),
            motor_travel_m=travel,
            pressure_t_s=np.round(pt, 6),
            pressure_channels=channels,
            pressure_pa=pk,
            tip_path_t_s=np.array([tt for tt, _ in self._tip]),
            tip_path_m=np.array([p for _, p in self._tip]).reshape(-1, 3),
            scene=scene or Scene(),
            summary=summary or {},
        )
