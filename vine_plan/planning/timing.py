"""Time-parameterization: jerk-limited, synchronized five-axis moves (ruckig) and pressure ramps.

Each motion segment is one ruckig trajectory over the five axes (membrane travel [m]),
from rest to rest, within the robot's per-axis velocity, acceleration and jerk limits,
with its duration on the 10 ms control grid (``DurationDiscretization.Discrete``). Phase
synchronization keeps the motion on the straight line in actuator space, so membrane
drift changes monotonically; ruckig falls back silently when it cannot phase-synchronize,
so the line is verified on the samples and, if it did not hold, the segment is re-timed
as a one-dimensional ruckig profile along the line (exact by construction). Intermediate
waypoints are never set (that feature calls a remote service).

Pressure changes are rate-limited linear ramps on their own channels, on the 20 ms grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vine_plan.errors import InfeasibleError
from vine_plan.plan import MOTOR_DT, PRESSURE_DT  # the control periods, defined once there
from vine_plan.robot.spec import RobotSpec

LINE_TOL_M = 1e-9
"""Largest deviation from the actuator-space line accepted as phase-synchronized [m]."""


@dataclass(frozen=True)
class Motion:
    """A timed five-axis move, sampled on the motor grid."""

    duration_s: float
    """Duration, a multiple of MOTOR_DT [s]."""
    t_s: np.ndarray
    """Sample times from 0 to duration, shape (n,) [s]."""
    position_m: np.ndarray
    """Axis positions relative to the segment start, shape (n, 5) [m]."""
    velocity_m_s: np.ndarray
    """Axis velocities, shape (n, 5) [m/s]."""
    acceleration_m_s2: np.ndarray
    """Axis accelerations, shape (n, 5) [m/s^2]."""
    synchronization: str
    """``phase`` (ruckig held the line), ``path`` (re-timed along the line) or ``none`` (no motion)."""


def motion_limits(robot: RobotSpec):
    """Per-axis velocity, acceleration and jerk limits as arrays [m/s, m/s^2, m/s^3]."""
    return (np.array(robot.velocity_m_s), np.array(robot.acceleration_m_s2), np.array(robot.jerk_m_s3))


def ruckig_trajectory(dofs: int, delta, vmax, amax, jmax, min_duration: float = 0.0):
    """A rest-to-rest, phase-synchronized ruckig trajectory by ``delta`` on the 10 ms grid."""
    from ruckig import DurationDiscretization, InputParameter, Result, Ruckig, Synchronization, Trajectory

    otg = Ruckig(dofs, MOTOR_DT)
    inp = InputParameter(dofs)
    inp.current_position = [0.0] * dofs
    inp.current_velocity = [0.0] * dofs
    inp.current_acceleration = [0.0] * dofs
    inp.target_position = [float(v) for v in delta]
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = [float(v) for v in vmax]
    inp.max_acceleration = [float(v) for v in amax]
    inp.max_jerk = [float(v) for v in jmax]
    inp.synchronization = Synchronization.Phase
    inp.duration_discretization = DurationDiscretization.Discrete
    if min_duration > 0:
        inp.minimum_duration = min_duration
    traj = Trajectory(dofs)
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise InfeasibleError(f"ruckig could not time the move: {result}")
    return traj


def _sample(traj, duration: float):
    n = round(duration / MOTOR_DT)
    t = np.arange(n + 1) * MOTOR_DT
    end = traj.duration
    at = traj.at_time
    samples = np.array([at(ti if ti < end else end) for ti in t.tolist()])  # (n+1, 3, dofs)
    return t, samples[:, 0, :], samples[:, 1, :], samples[:, 2, :]


def time_motion(robot: RobotSpec, delta_m, min_duration_s: float = 0.0) -> Motion:
    """Time a rest-to-rest move of the five axes by ``delta_m`` (5,) [m]."""
    delta = np.asarray(delta_m, dtype=float)
    vmax, amax, jmax = motion_limits(robot)
    if np.max(np.abs(delta)) < 1e-12:
        n = math.ceil(min_duration_s / MOTOR_DT - 1e-9)
        t = np.arange(n + 1) * MOTOR_DT
        z = np.zeros((n + 1, 5))
        return Motion(n * MOTOR_DT, t, z, z.copy(), z.copy(), "none")
    traj = ruckig_trajectory(5, delta, vmax, amax, jmax, min_duration_s)
    duration = round(round(traj.duration / MOTOR_DT) * MOTOR_DT, 9)
    t, pos, vel, acc = _sample(traj, duration)
    pos[-1], vel[-1], acc[-1] = delta, 0.0, 0.0  # exactly at rest on the target
    k = int(np.argmax(np.abs(delta)))
    s = pos[:, k] / delta[k]
    if np.max(np.abs(pos - s[:, None] * delta[None, :])) <= LINE_TOL_M:
        return Motion(duration, t, pos, vel, acc, "phase")
    # ruckig fell back to time synchronization: re-time along the line as one DoF s ∈ [0, 1]
    scale = np.abs(delta)
    moving = scale > 0
    traj1 = ruckig_trajectory(
        1,
        [1.0],
        [np.min(vmax[moving] / scale[moving])],
        [np.min(amax[moving] / scale[moving])],
        [np.min(jmax[moving] / scale[moving])],
        min_duration_s,
    )
    duration = round(round(traj1.duration / MOTOR_DT) * MOTOR_DT, 9)
    t, sp, sv, sa = _sample(traj1, duration)
    sp[-1], sv[-1], sa[-1] = 1.0, 0.0, 0.0
    return Motion(duration, t, sp * delta, sv * delta, sa * delta, "path")


def ramp_duration(p0_pa: float, p1_pa: float, rate_pa_s: float) -> float:
    """Duration of a rate-limited ramp, rounded up to the pressure grid [s]."""
    raw = abs(p1_pa - p0_pa) / rate_pa_s
    return math.ceil(raw / PRESSURE_DT - 1e-9) * PRESSURE_DT


def ramp_value(p0_pa: float, p1_pa: float, rate_pa_s: float, t_s):
    """Pressure of a linear ramp from p0 toward p1 at ``rate_pa_s``, at times ``t_s`` [Pa]."""
    t = np.asarray(t_s, dtype=float)
    step = np.clip(t * rate_pa_s, 0.0, abs(p1_pa - p0_pa))
    return p0_pa + math.copysign(1.0, p1_pa - p0_pa) * step
