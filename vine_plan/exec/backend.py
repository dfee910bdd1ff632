"""Backends behind one interface, and the clocks the executor runs on.

A backend takes setpoints (encoder counts, pressures) each control period and reports
feedback (counts, drive status, faults, heartbeat ages, pressures, an optional tip
measurement). ``sim`` steps the digital twin; ``dry-run`` follows setpoints exactly and
counts what would be sent; ``canopen`` (in :mod:`vine_plan.exec.canopen.backend`) talks to CiA 402
drives (EPOS2 by default) over a python-can bus.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vine_plan.exec.twin import TwinConfig, TwinPhysics
from vine_plan.models.kinematics import TipState
from vine_plan.plan import MOTOR_DT
from vine_plan.robot.spec import AXES, RobotSpec

STANDSTILL_SAMPLES = 5
"""Consecutive samples with unchanged positions that confirm a standstill."""
STEP_S = MOTOR_DT
"""The period simulated backends step at while confirming a stop [s] (the motor period)."""


class DriveExtras(Protocol):
    """A vendor's feedback beyond the generic: it checks itself every period."""

    def check(self, t: float, memory: dict):
        """(RunStatus, why, axis) when the stream must stop, else None; ``memory`` is the watch's,
        kept from period to period of one run."""


@dataclass
class Feedback:
    """What the backend measured after a control period."""

    counts: np.ndarray
    """Encoder positions [counts], shape (5,)."""
    status: list[str]
    """Drive state per axis (CiA 402 name)."""
    fault: np.ndarray
    """Drive in fault per axis, shape (5,) bool."""
    fault_reason: str = ""
    """Why (EMCY code, state)."""
    heartbeat_age_s: np.ndarray = field(default_factory=lambda: np.zeros(5))
    """Time since each drive's last heartbeat [s], shape (5,)."""
    pressures_pa: dict = field(default_factory=dict)
    """Measured pressure per channel [Pa]."""
    nmt_state: list[str] = field(default_factory=lambda: ["OPERATIONAL"] * 5)
    """NMT state each drive last reported in its heartbeat (``OPERATIONAL``, ``PRE-OPERATIONAL``,
    ``STOPPED``, ...)."""
    tpdo_age_s: np.ndarray = field(default_factory=lambda: np.zeros(5))
    """Time since each drive's last position feedback (TPDO) [s], shape (5,)."""
    io_age_s: float = 0.0
    """Time since the I/O node's last feedback or heartbeat [s]."""
    drive_following_error: np.ndarray | None = None
    """Following error each drive reports against the setpoint it applied (its profile's following
    error actual: demand minus actual) [counts], shape (5,); None when the backend has no such
    measurement."""
    missed_sync_periods: int = 0
    """SYNC-streamed modes: SYNC periods of this stream that applied no new setpoint (see
    :class:`vine_plan.exec.canopen.streaming.SyncPeriods`)."""
    extras: DriveExtras | None = None
    """What a drive profile's drive-timed stream reports besides (EPOS2 IPM: the buffers' status
    and fill, :class:`vine_plan.exec.canopen.epos2.IpmFeedback`); None otherwise."""


@dataclass(frozen=True)
class StopReport:
    """How a stop ended, as the drives report it."""

    drives: dict
    """Final CiA 402 state of each drive, by axis name."""
    standstill_confirmed: bool
    """True when every axis was seen at rest over several samples after the stop."""
    escalated: bool = False
    """True when the quick stop was not confirmed in time and the drives were disabled."""


class Backend:
    """Interface every backend implements."""

    name = "backend"
    heartbeat_period_s = 0.1
    """Heartbeat producer period of the drives [s] (the watchdog allows about three)."""
    feedback_delay_ticks = 0
    """Control periods between sending a setpoint and seeing its effect in the feedback."""
    feedback_jitter_s = 0.0
    """Extra timing uncertainty of the feedback (bus and thread scheduling) [s]: the following
    error's reference is the setpoint sent ``feedback_delay_ticks`` periods earlier by the clock,
    looked up among the setpoints of the last latency plus this window (a loop that stalled
    and caught up sends several setpoints at once; the drives saw only the earlier ones)."""

    drive_timed = False
    """True when the drives keep the motion's timing themselves (a drive-timed mode, EPOS2 IPM): the setpoint of plan
    tick k is where the drives are at k periods after the stream started, however late the loop."""

    def connect(self) -> np.ndarray:
        """Bring the drives up (once; later calls only measure); returns the encoder positions [counts]."""
        raise NotImplementedError

    def start_motion(self, counts: np.ndarray) -> None:
        """Before streaming the samples ``counts`` (n, 5) from tick 0 (IPM: buffer the first records)."""

    def end_motion(self) -> None:
        """After the last setpoint of a stream (the drives hold it)."""

    def timing(self) -> dict:
        """How the stream kept time (SYNC periods, IPM buffer), for the run's JSON."""
        return {}

    def write(self, counts, pressures_pa: dict[str, float] | None) -> None:
        """Send one period's setpoints."""
        raise NotImplementedError

    def advance(self, dt: float) -> None:
        """Let one control period pass (simulated backends step their physics here)."""

    def read(self) -> Feedback:
        """The latest feedback."""
        raise NotImplementedError

    def quick_stop(self) -> None:
        """Quick stop on all axes: decelerate and hold at the measured positions."""
        raise NotImplementedError

    def confirm_stop(self, timeout_s: float = 1.0) -> StopReport:
        """After :meth:`quick_stop`: wait until the drives report the quick-stop state (or the one
        their quick-stop option code leads to) and every axis is at rest over several samples;
        past ``timeout_s`` disable the drives (escalation). Backends override this."""
        raise NotImplementedError

    def set_pressures(self, pressures_pa: dict[str, float]) -> None:
        """Command pressures outside the setpoint stream (hold or vent after an abort)."""
        raise NotImplementedError

    def fault_reset(self) -> None:
        """Clear drive faults and re-enable operation."""
        raise NotImplementedError

    def inject(self, fault: str) -> None:
        """Inject a drill fault (a name of :data:`vine_plan.exec.result.FAULTS` but ``operator-stop``
        and ``exception``, which the executor itself performs)."""
        raise NotImplementedError

    def true_state(self) -> TipState | None:
        """The true pose, where the backend knows it (the twin), else None."""
        return None

    def measure_tip(self) -> tuple | None:
        """A tip measurement (t [s], tip [m] (3,), membrane offset [m]) if a tracker exists, else None."""
        return None

    def close(self) -> None:
        """Release the bus and threads."""

    home_reference = None
    """The counts the drives were homed to, which they keep while powered (CANopen), or None; the state
    file records it, so a later host knows drives that kept it from drives that lost it."""
    kept_home = False
    """The drives still held the state file's home reference at bring-up (powered all along): their
    counts are the robot's position, newer than the state file's."""

    def twin_truth(self) -> dict | None:
        """A simulated robot's truth (:meth:`TwinPhysics.snapshot`), None for a real one."""
        twin = getattr(self, "twin", None)
        return twin.snapshot() if twin is not None else None

    def restore_twin(self, snap: dict) -> None:
        """Continue a simulated robot's physical run from its saved truth (nothing on a real one)."""
        twin = getattr(self, "twin", None)
        if twin is not None:
            twin.restore(snap)


class SimBackend(Backend):
    """The digital twin as a backend."""

    name = "sim"

    def __init__(
        self,
        robot: RobotSpec,
        start: TipState,
        start_counts,
        pressures_pa: dict[str, float],
        config: TwinConfig | None = None,
    ) -> None:
        self.robot = robot
        self.twin = TwinPhysics(robot, start, start_counts, pressures_pa, config)
        self._hb_last = 0.0

    def connect(self) -> np.ndarray:
        self.twin.true_state()  # build the forward-kinematics Jacobian before the loop starts
        return self.twin.encoder_counts()

    def write(self, counts, pressures_pa=None) -> None:
        self.twin.command(counts, pressures_pa)

    def advance(self, dt: float) -> None:
        self.twin.step(dt)
        if self.twin.heartbeat_alive:
            self._hb_last = self.twin.t

    def read(self) -> Feedback:
        tw = self.twin
        status = ["FAULT" if f else ("QUICK STOP ACTIVE" if tw.halted else "OPERATION ENABLED") for f in tw.fault]
        counts = tw.encoder_counts()
        tpdo_age = np.zeros(5)
        if tw.tpdo_stale.any():  # the stale axes report the last position feedback they sent
            counts = np.where(tw.tpdo_stale, tw.tpdo_frozen, counts)
            tpdo_age = np.where(tw.tpdo_stale, tw.t - tw.tpdo_stale_since, 0.0)
        reason = (
            "EMCY 0x8611 following error"
            if (tw.fault & tw.stuck).any()
            else ("EMCY 0x5113 drive fault" if tw.fault.any() else "")
        )
        return Feedback(
            counts=counts,
            status=status,
            fault=tw.fault.copy(),
            fault_reason=reason,
            heartbeat_age_s=np.full(5, tw.t - self._hb_last),
            pressures_pa=dict(tw.pressure_pa),
            nmt_state=["STOPPED" if s else "OPERATIONAL" for s in tw.nmt_stopped],
            tpdo_age_s=tpdo_age,
        )

    def measure_tip(self):
        return self.twin.tracker()

    def quick_stop(self) -> None:
        self.twin.quick_stop()

    def confirm_stop(self, timeout_s: float = 1.0) -> StopReport:
        """Step the twin while the motors brake at the acceleration limit until the positions
        stay unchanged over :data:`STANDSTILL_SAMPLES` samples; past ``timeout_s`` (twin time)
        the drives are disabled. The positions are then read directly (as an SDO upload of
        0x6064 would), so a stale position feedback ends here."""
        tw = self.twin
        last, still, t_end = tw.encoder_counts(), 0, tw.t + timeout_s
        while still < STANDSTILL_SAMPLES and tw.t < t_end:
            self.advance(STEP_S)
            now = tw.encoder_counts()
            still = still + 1 if (now == last).all() and tw.at_rest() else 0
            last = now
        tw.tpdo_stale[:] = False
        confirmed = still >= STANDSTILL_SAMPLES
        if not confirmed:  # escalation: disable the drives (the motors are braked)
            tw.velocity_m_s[:] = 0.0
        state = "QUICK STOP ACTIVE" if confirmed else "SWITCH ON DISABLED"
        drives = {a: ("FAULT" if f else state) for a, f in zip(AXES, tw.fault, strict=True)}
        return StopReport(drives, confirmed, escalated=not confirmed)

    def set_pressures(self, pressures_pa) -> None:
        self.twin.command_pressures(pressures_pa)

    def fault_reset(self) -> None:
        self.twin.release_stop()
        self.twin.stuck[:] = False
        self.twin.heartbeat_alive = True
        self._hb_last = self.twin.t

    def inject(self, fault: str) -> None:
        self.twin.inject(fault)

    def true_state(self) -> TipState | None:
        return self.twin.true_state()


class DryRunBackend(Backend):
    """Follows setpoints exactly and counts the frames a CANopen run would send."""

    name = "dry-run"

    def __init__(self, start_counts, pressures_pa: dict[str, float]) -> None:
        self.counts = np.asarray(start_counts, dtype=np.int64).copy()
        self.pressures = dict(pressures_pa)
        self.frames = {"rpdo": 0, "sync": 0, "io_rpdo": 0}
        self.max_step_counts = np.zeros(5, dtype=np.int64)

    def connect(self) -> np.ndarray:
        return self.counts.copy()

    def write(self, counts, pressures_pa=None) -> None:
        c = np.asarray(counts, dtype=np.int64)
        self.max_step_counts = np.maximum(self.max_step_counts, np.abs(c - self.counts))
        self.counts = c.copy()
        self.frames["rpdo"] += 5
        self.frames["sync"] += 1
        if pressures_pa:
            self.pressures.update(pressures_pa)
            self.frames["io_rpdo"] += 1

    def read(self) -> Feedback:
        return Feedback(
            self.counts.copy(), ["OPERATION ENABLED"] * 5, np.zeros(5, bool), pressures_pa=dict(self.pressures)
        )

    def quick_stop(self) -> None:
        pass

    def confirm_stop(self, timeout_s: float = 1.0) -> StopReport:
        """Immediate: the setpoints are followed exactly, so the axes stand where the last one was."""
        return StopReport(dict.fromkeys(AXES, "QUICK STOP ACTIVE"), True)

    def set_pressures(self, pressures_pa) -> None:
        self.pressures.update(pressures_pa)

    def fault_reset(self) -> None:
        pass

    def inject(self, fault: str) -> None:
        raise ValueError("faults cannot be injected on the dry-run backend")


class RealClock:
    """Monotonic wall clock; sleeps coarsely, then spins the last millisecond."""

    def now(self) -> float:
        """Seconds on the monotonic clock."""
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        """Wait until monotonic time ``t``."""
        while True:
            left = t - time.monotonic()
            if left <= 0:
                return
            if left > 0.0015:
                time.sleep(left - 0.001)


class VirtualClock:
    """Simulated time: sleeping jumps ahead, so the twin runs as fast as it computes."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        """Current virtual time [s]."""
        return self.t

    def sleep_until(self, t: float) -> None:
        """Jump to ``t``."""
        self.t = max(self.t, t)
