"""Timing with ruckig: synchronized, jerk-limited, on the 10 ms grid; pressure ramps."""

import numpy as np
import pytest

from vine_plan.planning import timing
from vine_plan.planning.timing import MOTOR_DT, ramp_duration, ramp_value, time_motion
from vine_plan.robot import default_robot

R = default_robot()
V, A, J = (np.array(x) for x in (R.velocity_m_s, R.acceleration_m_s2, R.jerk_m_s3))


def _check_limits(m):
    x = m.position_m
    v = np.diff(x, axis=0) / MOTOR_DT
    a = np.diff(x, 2, axis=0) / MOTOR_DT**2
    j = np.diff(x, 3, axis=0) / MOTOR_DT**3
    assert np.all(np.abs(v) <= V * (1 + 1e-6) + 1e-12)
    assert np.all(np.abs(a) <= A * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(j) <= J * (1 + 1e-6) + 1e-6)


@pytest.mark.parametrize(
    "delta_mm", [[200, 0, 0, 0, 0], [30, -30, -30, -30, -30], [100, 80, 50, -20, 0], [1, 200, 0, 0, 0]]
)
def test_moves_are_synchronized_within_limits_on_the_grid(delta_mm):
    """Every axis stays within its limits, the duration is on the 10 ms grid, the motion stays
    on the actuator-space line, and it starts and ends at rest on the target."""
    d = np.array(delta_mm) * 1e-3
    m = time_motion(R, d)
    assert m.synchronization == "phase"
    assert m.duration_s / MOTOR_DT == pytest.approx(round(m.duration_s / MOTOR_DT), abs=1e-9)
    assert m.position_m[-1] == pytest.approx(d, abs=1e-12)
    assert np.all(m.velocity_m_s[[0, -1]] == 0)
    k = int(np.argmax(np.abs(d)))
    s = m.position_m[:, k] / d[k]
    assert np.all(np.diff(s) >= -1e-12)  # membrane drift changes monotonically
    assert np.max(np.abs(m.position_m - s[:, None] * d)) < 1e-9
    _check_limits(m)


def test_fallback_retimes_along_the_line(monkeypatch):
    """If phase synchronization did not hold, the move is re-timed along the line exactly."""
    monkeypatch.setattr(timing, "LINE_TOL_M", -1.0)  # make every phase check fail
    d = np.array([0.1, 0.08, 0.05, -0.02, 0.0])
    m = time_motion(R, d)
    assert m.synchronization == "path"
    s = m.position_m[:, 0] / d[0]
    assert np.max(np.abs(m.position_m - s[:, None] * d)) < 1e-12
    assert m.position_m[-1] == pytest.approx(d)
    _check_limits(m)


def test_minimum_duration_stretches_a_move():
    """A move can be stretched to cover a pressure ramp."""
    d = np.array([0.01, 0, 0, 0, 0])
    assert time_motion(R, d, min_duration_s=3.0).duration_s == pytest.approx(3.0)
    assert time_motion(R, np.zeros(5), min_duration_s=0.5).duration_s == pytest.approx(0.5)


def test_pressure_ramps_are_rate_limited_on_the_50hz_grid():
    """A ramp moves at its rate and lasts a multiple of 20 ms."""
    assert ramp_duration(0, 21e3, 20e3) == pytest.approx(1.06)
    t = np.arange(0, 1.2, 0.02)
    p = ramp_value(0, 21e3, 20e3, t)
    assert np.max(np.diff(p)) <= 20e3 * 0.02 + 1e-9
    assert p[-1] == pytest.approx(21e3)
    assert ramp_value(30e3, 10e3, 20e3, 2.0) == pytest.approx(10e3)
