"""Host-side streaming bookkeeping: SYNC periods in position mode, PVT records ahead in IPM.

:class:`SyncPeriods` counts what the drives experience in EPOS2 Position Mode, where each
SYNC applies the setpoint sent before it. The SYNCs are put on the 10 ms grid of the first
one (bin = round((t − t₀)/period); a loop is late, never early, so a SYNC more than half a
period later than the first one's phase falls in the next period). A bin without a SYNC is
a **missed** period: the drive held its last setpoint for a period, then applies two
periods' step at once. A bin with two or more is a **doubled** period: two steps within one
period. On a loop that sends the RPDOs and then the SYNC each period, both are zero when the
loop keeps time to better than half a period.

:class:`PvtFeeder` decides which PVT records to send in interpolated position mode: at
plan tick k every record whose point lies at or before k + depth is sent (and one more, so
the drive always holds the segment after the depth), never more than the drive's FIFO
holds. The drive keeps the timing from then on; a host stall shorter than the depth costs
nothing.
"""

from __future__ import annotations

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.exec.canopen.pvt import IPM_BUFFER_RECORDS, IPM_MIN_RECORDS, PvtPoints
from vine_plan.plan import MOTOR_DT


class SyncPeriods:
    """Missed and doubled SYNC periods, counted as SYNCs are sent (O(1) each)."""

    def __init__(self, period_s: float = MOTOR_DT) -> None:
        self.period_s = period_s
        self.t_first: float | None = None
        self._bin = -1
        self._in_bin = 0
        self.syncs = 0
        self.missed = 0
        """Periods without a SYNC between the first and the last one."""
        self.doubled = 0
        """Periods with two or more SYNCs."""
        self.longest_gap_s = 0.0
        """Longest time between two SYNCs [s]."""
        self._last_t: float | None = None
        self.largest_step = None
        """Largest change of the applied setpoint from one period to the next [counts] per axis (a
        missed period makes the next one step twice), when setpoints are given to :meth:`sent`."""
        self._prev_sp = self._bin_sp = None

    @property
    def t_last(self) -> float | None:
        """Monotonic time of the last SYNC sent."""
        return self._last_t

    def sent(self, t: float, setpoint=None) -> None:
        """A SYNC sent at monotonic time ``t`` [s], applying ``setpoint`` [counts] (optional)."""
        self._step(t, setpoint)
        self.syncs += 1
        if self._last_t is not None:
            self.longest_gap_s = max(self.longest_gap_s, t - self._last_t)
        self._last_t = t
        if self.t_first is None:
            self.t_first, self._bin, self._in_bin = t, 0, 1
            return
        b = round((t - self.t_first) / self.period_s)
        if b <= self._bin:  # within the current period (or a clock that did not advance)
            self._in_bin += 1
            if self._in_bin == 2:
                self.doubled += 1
            return
        self.missed += b - self._bin - 1
        self._bin, self._in_bin = b, 1

    def _step(self, t: float, setpoint) -> None:
        if setpoint is None:
            return
        sp = np.asarray(setpoint, np.int64)
        new_bin = self.t_first is None or round((t - self.t_first) / self.period_s) > self._bin
        if new_bin:  # the setpoint the drives held through the previous period
            if self._bin_sp is not None:
                self._prev_sp = self._bin_sp
        self._bin_sp = sp.copy()
        if self._prev_sp is not None:
            step = np.abs(sp - self._prev_sp)
            self.largest_step = step if self.largest_step is None else np.maximum(self.largest_step, step)

    def summary(self) -> dict:
        """The counts for a run's JSON."""
        return {
            "missed_sync_periods": self.missed,
            "doubled_sync_periods": self.doubled,
            "syncs": self.syncs,
            "longest_sync_gap_ms": round(self.longest_gap_s * 1e3, 3),
            "largest_period_step_counts": None if self.largest_step is None else [int(v) for v in self.largest_step],
        }


class PvtFeeder:
    """Which PVT records to send at each plan tick to keep ``depth_s`` of motion in the drives."""

    def __init__(self, points: PvtPoints, depth_s: float) -> None:
        self.points = points
        self.depth_ticks = max(1, round(depth_s / MOTOR_DT))
        self.sent = 0
        """Records sent so far (the same on every drive)."""
        ticks = points.ticks
        # the most records the FIFO holds at once: the records from the one being interpolated to
        # the one past the depth, over every window of the motion
        worst = 0
        j = 0
        for i in range(len(ticks)):
            while j < len(ticks) and ticks[j] <= ticks[i] + self.depth_ticks:
                j += 1
            worst = max(worst, min(j + 1, len(ticks)) - i)
        if worst > IPM_BUFFER_RECORDS:
            raise InvalidInputError(
                f"IPM buffer depth {depth_s * 1e3:.0f} ms needs {worst} records in the drives' FIFO at once; "
                f"it holds {IPM_BUFFER_RECORDS}: choose a shorter depth"
            )
        self.peak_records = worst

    def due(self, tick: int) -> range:
        """Indices of the records to send now, at plan tick ``tick`` (empty once all are sent)."""
        ticks = self.points.ticks
        # every point up to tick + depth, and the first one past it: the drive never runs dry at the depth
        past = int(np.searchsorted(ticks, tick + self.depth_ticks, side="right"))
        end = max(self.sent, min(len(ticks), max(past + 1, IPM_MIN_RECORDS)))
        out = range(self.sent, end)
        self.sent = end
        return out

    @property
    def all_sent(self) -> bool:
        """Every record of the motion is in the drives (the FIFO may drain to its end)."""
        return self.sent >= len(self.points)
