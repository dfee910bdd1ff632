"""How a run ends: its status and the result the executor returns (and logs as the summary)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.robot.spec import AXES

FAULTS = (
    "heartbeat-loss",
    "drive-fault",
    "following-error",
    "operator-stop",
    "nmt-stop",
    "stale-tpdo",
    "pressure-stuck",
    "exception",
    "host-stall",
)
"""The faults a drill may inject into a run (``operator-stop`` and ``exception`` the executor
performs itself; the others the backend). ``host-stall`` takes a duration (:attr:`Drill.stall_ms`):
the streaming loop freezes that long, as a host that stalls."""
STALL_MS = (1.0, 10_000.0)
"""The range a host stall may last [ms]."""


class Drill(NamedTuple):
    """One fault a drill injects into a run."""

    fault: str
    """One of :data:`FAULTS`."""
    at_s: float
    """When, from the run's start [s]."""
    stall_ms: float = 0.0
    """``host-stall``: how long the streaming loop freezes [ms] (within :data:`STALL_MS`)."""

    @classmethod
    def of(cls, item) -> Drill:
        """A drill, or one from a ``(fault, seconds)`` pair (what scripts and tests hand over)."""
        return item if isinstance(item, Drill) else cls(str(item[0]), float(item[1]))

    @classmethod
    def parse(cls, item: str) -> Drill:
        """From the command line's ``FAULT@SECONDS`` (``host-stall@SECONDS:MS``); a one-line
        :class:`~vine_plan.errors.InvalidInputError` names what is wrong."""
        fault, _, at = item.partition("@")
        if fault not in FAULTS:
            raise InvalidInputError(f"--inject {item!r}: fault must be one of {', '.join(FAULTS)}")
        at, _, ms = at.partition(":") if fault == "host-stall" else (at, "", "")
        try:
            t = float(at)
        except ValueError:
            raise InvalidInputError(
                f"--inject {item!r}: give the time as FAULT@SECONDS, e.g. drive-fault@2.5"
            ) from None
        if not math.isfinite(t) or not 0 <= t <= 1e6:
            raise InvalidInputError(f"--inject {item!r}: the time must be a finite number from 0 to 1e6 [s]")
        if fault != "host-stall":
            return cls(fault, t)
        try:
            stall = float(ms)
        except ValueError:
            stall = math.nan
        return cls(fault, t, stall).checked()

    def checked(self) -> Drill:
        """Return the drill when it is valid, else raise a one-line :class:`~vine_plan.errors.InvalidInputError`."""
        if self.fault not in FAULTS:
            raise InvalidInputError(f"injection {self.fault!r}: fault must be one of {', '.join(FAULTS)}")
        if not math.isfinite(self.at_s) or self.at_s < 0:
            raise InvalidInputError(
                f"injection {self.fault!r} at {self.at_s!r}: the time must be a finite number >= 0 [s]"
            )
        lo, hi = STALL_MS
        if self.fault == "host-stall" and not lo <= self.stall_ms <= hi:
            raise InvalidInputError(
                f"--inject host-stall: give the stall as host-stall@SECONDS:MS with MS from {lo:g} to {hi:g}, "
                f"not {self.stall_ms!r}"
            )
        return self


class InjectedException(RuntimeError):
    """The internal error the ``exception`` drill raises inside the streaming loop."""


class RunStatus(Enum):
    """How a run ended."""

    SUCCEEDED = "succeeded"
    PATH_TOLERANCE_VIOLATED = "path_tolerance_violated"
    GOAL_TOLERANCE_VIOLATED = "goal_tolerance_violated"
    TIMED_OUT = "timed_out"
    ABORTED_BY_DRIVE_FAULT = "aborted_by_drive_fault"
    STOPPED_BY_OPERATOR = "stopped_by_operator"
    PRESSURE_TOLERANCE_VIOLATED = "pressure_tolerance_violated"
    ABORTED_BY_ERROR = "aborted_by_error"
    """An exception inside the streaming loop: quick stop, state saved, summary logged, re-raised."""
    ABORTED_BY_HOST_TIMING = "aborted_by_host_timing"
    """The host fell behind: position mode missed more SYNC periods than the budget, or an IPM
    buffer ran low while records were still to be sent."""
    INVALID_PLAN = "invalid_plan"


ABORT_STATUSES = (
    RunStatus.PATH_TOLERANCE_VIOLATED,
    RunStatus.TIMED_OUT,
    RunStatus.ABORTED_BY_DRIVE_FAULT,
    RunStatus.STOPPED_BY_OPERATOR,
    RunStatus.PRESSURE_TOLERANCE_VIOLATED,
    RunStatus.ABORTED_BY_ERROR,
    RunStatus.ABORTED_BY_HOST_TIMING,
)
"""The statuses a run stops in mid-stream (quick stop, state saved)."""


@dataclass
class RunResult:
    """The outcome of a run."""

    status: RunStatus
    reason: str = ""
    t_s: float = 0.0
    tick: int = 0
    segment: int = -1
    segment_kind: str = ""
    axis: str = ""
    max_following_error_mm: float = 0.0
    final_tip_error_mm: float | None = None
    late_ticks: int = 0
    lateness_ms: list = field(default_factory=list)
    measured_counts: list = field(default_factory=list)
    corrections: list = field(default_factory=list)
    duration_s: float = 0.0
    planned_duration_s: float = 0.0
    drives: dict = field(default_factory=dict)
    """Each axis's final CiA 402 state, by axis name."""
    standstill_confirmed: bool = False
    """Every axis seen at rest over several samples at the end (after the stop, or holding the goal)."""
    longest_loop_gap_ms: float = 0.0
    """Longest time between two periods of the streaming loop [ms] (a host stall shows here)."""
    timing: dict = field(default_factory=dict)
    """How the backend kept time (:meth:`Backend.timing`): ``drive_mode``, and in position mode
    ``missed_sync_periods`` and ``doubled_sync_periods``, in IPM the buffer's figures."""

    @property
    def succeeded(self) -> bool:
        """Whether the plan ran to the end within tolerance."""
        return self.status is RunStatus.SUCCEEDED

    def summary(self) -> dict:
        """JSON form."""
        lat = np.array(self.lateness_ms) if self.lateness_ms else np.zeros(1)
        return {
            "status": self.status.value,
            "reason": self.reason,
            "t_s": round(self.t_s, 4),
            "tick": self.tick,
            "segment": self.segment,
            "segment_kind": self.segment_kind,
            "axis": self.axis,
            "max_following_error_mm": round(self.max_following_error_mm, 6),
            "final_tip_error_mm": None if self.final_tip_error_mm is None else round(self.final_tip_error_mm, 6),
            "duration_s": round(self.duration_s, 4),
            "planned_duration_s": round(self.planned_duration_s, 4),
            "late_ticks": self.late_ticks,
            "lateness_p50_ms": round(float(np.median(lat)), 4),
            "lateness_p99_ms": round(float(np.percentile(lat, 99)), 4),
            "measured_counts": dict(zip(AXES, self.measured_counts, strict=False)),
            "corrections": self.corrections,
            "drives": dict(self.drives),
            "standstill_confirmed": bool(self.standstill_confirmed),
            "longest_loop_gap_ms": round(self.longest_loop_gap_ms, 3),
            **self.timing,
        }
