"""The plan: what the executor runs, in SI, and how its file is written (JSON, schema ``vine_plan.plan/2``).

A :class:`Plan` holds the robot description's hash, the start state, every segment (its
typed kind and task step, timing, start and end states, tool offsets, pressure targets,
synchronization), the motor setpoints sampled at 100 Hz (encoder counts, and travel), the
pressure setpoints at 50 Hz, the predicted tip path, the typed :class:`~vine_plan.plan.scene.Scene`
(what it acts on) and a ``summary`` for people (the grasp's candidates' table: written,
never read back by code). Everything in memory is SI; mm and kPa appear only in this
package's file functions: :func:`plan_to_dict` here, :func:`vine_plan.plan.read.plan_from_dict`.
Files are written atomically.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vine_plan.io import atomic_write_text
from vine_plan.models.kinematics import TipState
from vine_plan.plan.scene import Scene, scene_to_dict
from vine_plan.robot.spec import AXES
from vine_plan.units import KPA, MM

PLAN_SCHEMA = "vine_plan.plan/2"
"""The schema written; :data:`vine_plan.plan.v1.SCHEMA` files are read and upgraded."""
MOTOR_RATE_HZ = 100
"""Motor control rate [Hz] (paper S5.5: 100 Hz): the one definition of the control period."""
PRESSURE_RATE_HZ = 50
"""Pressure update rate [Hz] (paper S5.5: 50 Hz)."""
MOTOR_DT = 1.0 / MOTOR_RATE_HZ
"""Motor control period [s]: the plan's sample step, the executor's tick, the drives' SYNC."""
PRESSURE_DT = 1.0 / PRESSURE_RATE_HZ
"""Pressure update period [s]."""
SEGMENT_KINDS = (
    "approach",
    "transport",
    "advance",
    "inflate",
    "carry",
    "release",
    "retract",
    "stow",
    "move",
    "deflate",
    "deliver",
)
"""What a segment does: a grasp's sequence (approach … stow), a task step's motion (``move``),
pressure holds (``inflate``, ``deflate``, ``release``), a payload's delivery (``deliver``)."""


@dataclass(frozen=True)
class PlanState:
    """A state the plan passes through: the tip and membrane position, and the encoder counts."""

    state: TipState
    """Tip position and membrane position [m]."""
    counts: tuple[int, ...]
    """Absolute encoder counts per axis, in :data:`AXES` order."""

    @classmethod
    def of(cls, state: TipState, counts) -> PlanState:
        """A state at the file's resolution (1e-6 mm), so that a plan in memory is the plan its
        file reads back, and what is planned from a segment's end is the same either way."""
        tip = np.round(np.asarray(state.tip_m, float) / MM, 6) * MM
        return cls(TipState(tip, round(float(state.zeta_m) / MM, 6) * MM), tuple(int(c) for c in counts))

    def describe(self) -> str:
        """For messages: ``tip [x, y, z] mm, zeta z mm``."""
        tip = np.round(np.asarray(self.state.tip_m) / MM, 3).tolist()
        return f"tip {tip} mm, zeta {self.state.zeta_m / MM:.3f} mm"


@dataclass(frozen=True)
class StepRef:
    """The task step a segment belongs to."""

    index: int
    """1-based step number in the task file."""
    kind: str
    """The step's kind (``grow_to``, ``grasp``, ``brace``, …)."""

    @property
    def label(self) -> str:
        """For people: ``step 2 (brace)``."""
        return f"step {self.index} ({self.kind})"


@dataclass
class Segment:
    """One segment of a plan (SI)."""

    kind: str
    """What it does: one of :data:`SEGMENT_KINDS`."""
    t_start_s: float
    """Start time in the plan [s]."""
    duration_s: float
    """Duration [s]."""
    start: PlanState
    end: PlanState
    tools_zeta_m: dict[str, float]
    """Offset of every tool from the distal point at the segment end [m]."""
    pressure_target_pa: dict[str, float]
    """Pressure per channel at the segment end [Pa]."""
    synchronization: str = "none"
    """How the motion was timed: ``phase``, ``path`` or ``none``."""
    note: str = ""
    """Why this segment exists."""
    step: StepRef | None = None
    """The task step it belongs to (None outside a task)."""

    @property
    def t_end_s(self) -> float:
        """End time in the plan [s]."""
        return self.t_start_s + self.duration_s

    @property
    def label(self) -> str:
        """For people: ``step 2 (brace)`` in a task, else the kind."""
        return self.step.label if self.step else self.kind


@dataclass
class Plan:
    """A complete, timed plan (SI)."""

    robot_name: str
    """Name of the robot description it was made for."""
    robot_hash: str
    """Hash of that description (:attr:`RobotSpec.hash`)."""
    kind: str
    """What the plan does: ``grasp``, ``task``, ``delivery``."""
    start: PlanState
    """Start state."""
    start_pressure_pa: dict[str, float]
    """Pressure per channel at the start [Pa]."""
    segments: list[Segment]
    """The segments in order."""
    motor_t_s: np.ndarray
    """Motor setpoint times, shape (n,) [s], 100 Hz."""
    motor_counts: np.ndarray
    """Absolute encoder targets, shape (n, 5) [counts]."""
    motor_travel_m: np.ndarray
    """The same as travel from home, shape (n, 5) [m]."""
    pressure_t_s: np.ndarray
    """Pressure setpoint times, shape (m,) [s], 50 Hz."""
    pressure_channels: tuple[str, ...]
    """Pressure channel names, in column order."""
    pressure_pa: np.ndarray
    """Pressure setpoints, shape (m, channels) [Pa]."""
    tip_path_t_s: np.ndarray
    """Times of the predicted tip positions, shape (k,) [s]."""
    tip_path_m: np.ndarray
    """Predicted tip positions at the segment boundaries and along moves, shape (k, 3) [m]."""
    scene: Scene = field(default_factory=Scene)
    """What the plan acts on (objects, finger pose, supports, places, targets)."""
    summary: dict = field(default_factory=dict)
    """The report for people (a grasp's choice, margins and candidates): written, never read back."""

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return float(self.motor_t_s[-1]) if len(self.motor_t_s) else 0.0

    def pressure_pa_at(self, t_s: float) -> dict[str, float]:
        """Pressure setpoint per channel at time ``t_s`` [Pa] (linear between the 50 Hz samples)."""
        return {
            ch: float(np.interp(t_s, self.pressure_t_s, self.pressure_pa[:, k]))
            for k, ch in enumerate(self.pressure_channels)
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON form (see :func:`plan_to_dict`)."""
        return plan_to_dict(self)

    def save(self, path: str | Path) -> Path:
        """Write the plan atomically."""
        return atomic_write_text(path, json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":")))


# --------------------------------------------------------------------------------------
# The file form: mm, kPa, counts.


def state_dict(p: PlanState) -> dict:
    """A state's file form (``tip_mm``, ``zeta_mm``, ``counts`` per axis)."""
    return {
        "tip_mm": np.round(np.asarray(p.state.tip_m) / MM, 6).tolist(),
        "zeta_mm": round(p.state.zeta_m / MM, 6),
        "counts": dict(zip(AXES, (int(c) for c in p.counts), strict=True)),
    }


def _segment_dict(s: Segment) -> dict:
    d = {
        "kind": s.kind,
        "t_start_s": round(s.t_start_s, 6),
        "duration_s": round(s.duration_s, 6),
        "start": state_dict(s.start),
        "end": state_dict(s.end),
        "tools_zeta_mm": {k: round(v / MM, 6) for k, v in s.tools_zeta_m.items()},
        "pressure_target_kpa": {k: round(v / KPA, 6) for k, v in s.pressure_target_pa.items()},
        "synchronization": s.synchronization,
        "note": s.note,
    }
    if s.step is not None:
        d["step"] = {"index": s.step.index, "kind": s.step.kind}
    return d


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The plan's file form: mm, kPa, counts, rounded to 1e-6 of their unit."""
    start = state_dict(plan.start)
    start["pressure_kpa"] = {k: round(v / KPA, 6) for k, v in plan.start_pressure_pa.items()}
    tip = np.column_stack([plan.tip_path_t_s, np.asarray(plan.tip_path_m, float).reshape(-1, 3) / MM])
    return {
        "schema": PLAN_SCHEMA,
        "kind": plan.kind,
        "robot": {"name": plan.robot_name, "hash": plan.robot_hash},
        "duration_s": round(plan.duration_s, 6),
        "start": start,
        "segments": [_segment_dict(s) for s in plan.segments],
        "motor_setpoints": {
            "rate_hz": MOTOR_RATE_HZ,
            "axes": list(AXES),
            "t_s": np.round(plan.motor_t_s, 6).tolist(),
            "counts": plan.motor_counts.astype(int).tolist(),
            "travel_mm": np.round(plan.motor_travel_m / MM, 6).tolist(),
        },
        "pressure_setpoints": {
            "rate_hz": PRESSURE_RATE_HZ,
            "channels": list(plan.pressure_channels),
            "t_s": np.round(plan.pressure_t_s, 6).tolist(),
            "kpa": np.round(plan.pressure_pa / KPA, 6).tolist(),
        },
        "tip_path_mm": np.round(tip, 6).tolist(),
        "scene": scene_to_dict(plan.scene),
        "summary": plan.summary,
    }
