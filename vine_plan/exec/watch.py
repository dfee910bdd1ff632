"""The executor's per-period checks: drives, bus, true following error, pressures, duration.

Every control period :meth:`Watch.check` looks, in order, at: operator stop, drive faults
(status or EMCY), NMT state (every drive must be OPERATIONAL), the stream's timing (position
mode: SYNC periods missed beyond ``missed_sync_budget``; a drive-timed mode: its own check
of the feedback extras, EPOS2 IPM a buffer error or a buffer at its underflow warning while
records are still to send), the heartbeat watchdog (about three producer periods, plus the backend's declared
timing jitter), the age of each drive's position feedback (TPDO, at most two motor periods
plus the jitter), the age of the I/O node's feedback (the heartbeat budget), the true
following error, the pressure tracking and the duration watchdog. The first violation is
the verdict.

The following error is the command delayed by the backend's latency
(``feedback_delay_ticks`` periods, looked up by send time; where the drives keep the timing,
IPM, the plan's sample at that time) minus the measured position, per axis. Its tolerance
is fixed per axis from the robot's velocity limits (those every streamed plan is checked
against) times the latency plus one period, plus the tolerance at rest, capped so that a
stuck axis is flagged before it lags 3 mm: no commanded step widens it.

A pressure channel is off when its measurement differs from its command by more than a
tolerance; it may be off while an ideal regulator at the channel's slew rate
(``robot.pressure[ch].rate_pa_s``) would still be on its way, plus a settling time.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from vine_plan.exec.result import RunStatus
from vine_plan.planning.timing import MOTOR_DT
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.units import KPA, MM

TPDO_PERIODS = 2.0
"""A drive's position feedback older than this many motor periods aborts (plus the backend's
declared timing jitter: on a host without real-time scheduling the TPDO thread is stalled too)."""
GROSS_FACTOR = 1.0
"""The host-side check (delayed command minus measured) also allows the backend's jitter at full
speed where the drive reports its own following error (that one is immune to host timing)."""
_EPS_S = 1e-6


class FollowingError:
    """The true following error: the setpoint of the latency earlier minus the measured position.

    With a ``timeline`` (the samples of a stream whose timing the drives keep, EPOS2 IPM) the
    setpoint of time t is the sample of tick round((t − latency)/period), however late the loop
    sent it; otherwise it is the setpoint the loop sent the latency earlier."""

    def __init__(self, robot: RobotSpec, backend, cfg, start_counts, t0: float, timeline=None) -> None:
        self.cpm = robot.counts_per_m
        delay = int(backend.feedback_delay_ticks)
        self.delay_s = delay * MOTOR_DT
        latency_s = (delay + 1) * MOTOR_DT  # the delay plus the drive's own period of following
        vmax = np.asarray(robot.velocity_m_s, float)
        self.tol_m = np.minimum(cfg.path_tolerance_mm * MM + vmax * latency_s, cfg.following_cap_mm * MM)
        keep = delay + 2 + math.ceil(backend.feedback_jitter_s / MOTOR_DT)
        self._sent: deque = deque([(t0 - 1e9, np.asarray(start_counts, np.int64))], maxlen=keep)
        self.timeline = None if timeline is None else np.asarray(timeline)
        self.t0 = t0

    def sent(self, t: float, sp) -> None:
        """A setpoint sent at time ``t`` [s]."""
        self._sent.append((t, sp))

    def error_m(self, t: float, counts) -> np.ndarray:
        """Delayed command minus measured [m] per axis, for feedback read at time ``t``."""
        if self.timeline is not None:
            k = min(max(round((t - self.t0 - self.delay_s) / MOTOR_DT), 0), len(self.timeline) - 1)
            return (self.timeline[k] - np.asarray(counts)) / self.cpm
        cutoff = t - self.delay_s + 0.5 * MOTOR_DT
        ref = self._sent[0][1]
        for ts, sp in reversed(self._sent):
            if ts <= cutoff:
                ref = sp
                break
        return (ref - np.asarray(counts)) / self.cpm


class PressureWatch:
    """Pressure tracking per channel against an ideal slew-rate-limited regulator."""

    def __init__(self, robot: RobotSpec, cfg, channels, measured: dict) -> None:
        self.rate = {ch: robot.pressure[ch].rate_pa_s for ch in channels if ch in measured}
        self.cmd = {ch: float(measured[ch]) for ch in self.rate}
        self.ideal = dict(self.cmd)
        self.tol = cfg.pressure_tolerance_kpa * KPA
        self.settle_s = cfg.pressure_settle_s
        self._off_since: dict[str, float] = {}

    def command(self, pressures: dict | None) -> None:
        """New pressure setpoints [Pa]."""
        if pressures:
            for ch, v in pressures.items():
                if ch in self.cmd:
                    self.cmd[ch] = float(v)

    def check(self, t: float, measured: dict) -> tuple[str, str] | None:
        """(channel, why) when a channel stayed off its command longer than its regulator needs."""
        for ch, cmd in self.cmd.items():
            lim = self.rate[ch] * MOTOR_DT
            ideal = self.ideal[ch] + max(-lim, min(lim, cmd - self.ideal[ch]))
            self.ideal[ch] = ideal
            p = measured.get(ch)
            if p is None or abs(p - cmd) <= self.tol or abs(ideal - cmd) > self.tol:
                self._off_since.pop(ch, None)
                continue
            since = self._off_since.setdefault(ch, t)
            if t - since > self.settle_s + _EPS_S:
                return ch, (
                    f"pressure {ch} at {p / KPA:.2f} kPa, commanded {cmd / KPA:.2f} kPa: off by more than "
                    f"{self.tol / KPA:.2f} kPa for {t - since:.2f} s, longer than its regulator needs at "
                    f"{self.rate[ch] / KPA:.1f} kPa/s (+{self.settle_s:.2f} s)"
                )
        return None


class Watch:
    """All per-period checks of one stream."""

    def __init__(self, robot: RobotSpec, backend, cfg, plan, start_counts, t0: float, measured: dict) -> None:
        self.cfg = cfg
        # the host sees heartbeats through its receive thread: on a host without real-time
        # scheduling it is stalled like the TPDO thread (the drives' own 0x1016 check is exact)
        self.hb_limit = cfg.heartbeat_factor * backend.heartbeat_period_s + backend.feedback_jitter_s
        self.tpdo_limit = TPDO_PERIODS * MOTOR_DT + backend.feedback_jitter_s
        self.cpm = robot.counts_per_m
        self.drive_tol_m = cfg.following_cap_mm * MM
        timeline = plan.motor_counts if backend.drive_timed else None
        self.following = FollowingError(robot, backend, cfg, start_counts, t0, timeline)
        self.gross_tol_m = (
            self.following.tol_m + GROSS_FACTOR * np.asarray(robot.velocity_m_s) * backend.feedback_jitter_s
        )
        self.pressure = PressureWatch(robot, cfg, plan.pressure_channels, measured)
        self._extras_memory: dict = {}

    def tolerances(self, fb, goal_mm: float) -> dict:
        """What the run is checked against [mm], for the log: ``following_mm`` the path tolerance per axis.
        Where the drives report their own following error (``fb``), that is checked against
        ``drive_cap_mm``, and the host's own view (a feedback jitter late) against ``host_view_mm``."""
        out = {"following_mm": np.round(self.following.tol_m / MM, 4).tolist(), "goal_mm": goal_mm}
        if fb.drive_following_error is not None:
            out["drive_cap_mm"] = round(self.drive_tol_m / MM, 4)
            out["host_view_mm"] = np.round(self.gross_tol_m / MM, 4).tolist()
        return out

    def sent(self, t: float, sp, pressures: dict | None) -> None:
        """What was sent at time ``t``."""
        self.following.sent(t, sp)
        self.pressure.command(pressures)

    def _timing(self, t: float, fb):
        """SYNC-streamed modes: SYNC periods missed beyond the budget. A drive-timed mode: its
        profile's check of the feedback extras (EPOS2 IPM: a buffer error, or a buffer down to its
        underflow warning while the host still has records to send)."""
        if fb.missed_sync_periods > self.cfg.missed_sync_budget:
            return (
                RunStatus.ABORTED_BY_HOST_TIMING,
                f"the host missed {fb.missed_sync_periods} SYNC periods (budget {self.cfg.missed_sync_budget}): "
                "the drives held their setpoint and then stepped several periods at once",
                "",
            )
        return None if fb.extras is None else fb.extras.check(t, self._extras_memory)

    def check(self, t: float, fb, stop_requested: bool, limit_s: float):
        """(status or None, why, axis, following error [m] per axis) for feedback ``fb`` at time ``t``."""
        err = self.following.error_m(t, fb.counts)
        status, why, axis = self._verdict(t, fb, err, stop_requested, limit_s)
        return status, why, axis, err

    def _verdict(self, t, fb, err, stop_requested, limit_s):
        fault = RunStatus.ABORTED_BY_DRIVE_FAULT
        if stop_requested:
            return RunStatus.STOPPED_BY_OPERATOR, "operator stop", ""
        if fb.fault.any():
            axis = AXES[int(np.argmax(fb.fault))]
            return fault, f"drive {axis} in fault ({fb.fault_reason or 'fault'})", axis
        bad_nmt = [i for i, s in enumerate(fb.nmt_state) if s != "OPERATIONAL"]
        if bad_nmt:
            i = bad_nmt[0]
            return fault, f"drive {AXES[i]} left NMT OPERATIONAL (NMT state {fb.nmt_state[i]})", AXES[i]
        timing = self._timing(t, fb)  # before the ages: a host that stalled its own SYNC explains stale TPDOs
        if timing is not None:
            return timing
        hb = np.asarray(fb.heartbeat_age_s)
        if np.any(hb > self.hb_limit):
            axis = AXES[int(np.argmax(hb))]
            return (
                fault,
                f"heartbeat lost from drive {axis} ({hb.max() * 1e3:.0f} ms > {self.hb_limit * 1e3:.0f} ms)",
                axis,
            )
        tpdo = np.asarray(fb.tpdo_age_s)
        if np.any(tpdo > self.tpdo_limit + _EPS_S):
            axis = AXES[int(np.argmax(tpdo))]
            return (
                fault,
                f"position feedback (TPDO) of drive {axis} is {tpdo.max() * 1e3:.0f} ms old "
                f"(> {self.tpdo_limit * 1e3:.0f} ms)",
                axis,
            )
        if fb.io_age_s > self.hb_limit:
            return fault, f"I/O node silent for {fb.io_age_s * 1e3:.0f} ms (> {self.hb_limit * 1e3:.0f} ms)", ""
        if fb.drive_following_error is not None:  # the drive's own, against the setpoint it applied
            own = np.abs(np.asarray(fb.drive_following_error, float)) / self.cpm
            if np.any(own > self.drive_tol_m):
                i = int(np.argmax(own))
                return (
                    RunStatus.PATH_TOLERANCE_VIOLATED,
                    f"following error on {AXES[i]} (reported by the drive): {own[i] / MM:.3f} mm > "
                    f"{self.drive_tol_m / MM:.3f} mm",
                    AXES[i],
                )
            tol = self.gross_tol_m
        else:
            tol = self.following.tol_m
        if np.any(np.abs(err) > tol):
            i = int(np.argmax(np.abs(err) / tol))
            return (
                RunStatus.PATH_TOLERANCE_VIOLATED,
                f"following error on {AXES[i]}: {abs(err[i]) / MM:.3f} mm > {tol[i] / MM:.3f} mm",
                AXES[i],
            )
        off = self.pressure.check(t, fb.pressures_pa)
        if off is not None:
            return RunStatus.PRESSURE_TOLERANCE_VIOLATED, off[1], ""
        if t > limit_s:
            return RunStatus.TIMED_OUT, f"run took {t:.2f} s, more than {limit_s:.2f} s", ""
        return None, "", ""
