"""The executor's tolerances, watchdogs and policies (:class:`ExecConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

PRESSURE_POLICIES = ("hold", "vent")
"""What happens to the pressures after an abort."""


@dataclass
class ExecConfig:
    """Tolerances, watchdogs and policies."""

    path_tolerance_mm: float = 1.0
    """Following error allowed at rest, per axis [mm] (plus the velocity limit x the latency)."""
    following_cap_mm: float = 2.5
    """Cap on the following-error tolerance [mm]: at most 0.4 mm more per period at the velocity
    limit, so a stuck axis is flagged before it lags 3 mm."""
    goal_tolerance_mm: float = 0.2
    """Final position error allowed per axis [mm]."""
    start_tolerance_mm: float = 0.5
    """Allowed difference between the measured and the plan's start position [mm]."""
    settle_s: float = 0.5
    """Time allowed to meet the goal tolerance after the last setpoint [s]."""
    heartbeat_factor: float = 3.0
    """Heartbeat watchdog: this many producer periods without a heartbeat aborts (also the I/O
    node's feedback budget)."""
    pressure_tolerance_kpa: float = 3.0
    """Pressure tracking: a channel further than this from its command is off [kPa]."""
    pressure_settle_s: float = 0.5
    """Pressure tracking: time a channel may stay off after its regulator, at its slew rate,
    would have reached the command [s]."""
    stop_timeout_s: float = 1.0
    """Time the drives have to confirm a quick stop before they are disabled [s]."""
    pressure_policy: str = "hold"
    """On abort: ``hold`` the pressures, or ``vent`` the finger channels."""
    closed_loop: bool = False
    """Correct the residual tip error at segment ends from a tip measurement."""
    correction_rounds: int = 3
    """Measure-and-correct rounds per segment end (the residual shrinks by the slip each round)."""
    correction_threshold_mm: float = 0.05
    """Residual below which no further correction is made [mm]."""
    max_correction_mm: float = 20.0
    """Largest closed-loop correction of any axis at one segment end [mm]; beyond it the run aborts
    (``path_tolerance_violated``) instead of commanding it."""
    late_threshold_ms: float = 1.0
    """A tick later than this is counted as late [ms]."""
    missed_sync_budget: int = 2
    """Position mode: SYNC periods of one stream allowed to pass without a new setpoint; one more
    aborts (``aborted_by_host_timing``). Each costs the drives a held period and a double step."""
    realtime: bool = False
    """Stream at real-time priority (SCHED_FIFO) with memory locked, where the host allows it."""
