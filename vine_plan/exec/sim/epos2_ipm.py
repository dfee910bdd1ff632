"""Interpolated Position Mode of one simulated EPOS2 drive: the PVT record FIFO and its interpolator.

:class:`PvtBuffer` is what a drive in IPM (0x6060 = 7, PVT sub-mode 0x60C0 = −1) holds on
its own, with the facts and readings of :mod:`vine_plan.exec.canopen.epos2` and :mod:`vine_plan.exec.canopen.pvt`:

- a FIFO of :data:`~vine_plan.exec.canopen.pvt.IPM_BUFFER_RECORDS` records, each decoded by
  :func:`vine_plan.exec.canopen.pvt.unpack_record` (position [counts, drive coordinates], velocity
  [rpm] → counts/s by :func:`~vine_plan.exec.canopen.pvt.rpm_to_counts_s`, time [ms] to the next
  point). "Buffer clear" 0x60C4:6 = 0 empties the FIFO and refuses records (they are
  counted in :attr:`PvtBuffer.records_dropped`), 1 enables it; a record into a full FIFO
  is an overflow error;
- the interpolation: started with at least :data:`~vine_plan.exec.canopen.pvt.IPM_MIN_RECORDS`
  records, τ = 0 on record 0; each drive period the demand is the Hermite cubic
  (:func:`~vine_plan.exec.canopen.pvt.hermite`) from the FIFO head to the next record at τ, then τ
  advances by the period; when τ reaches the head's time the head is consumed. A head with
  time 0 ends the motion there (target reached); a head with a time but no next record is an
  underflow error;
- the buffer status 0x20C4:3 (:data:`~vine_plan.exec.canopen.epos2.IPM_STATUS` bits): warnings
  from the levels 0x20C4:1/2, errors latched until :meth:`PvtBuffer.reset`.

The drive (:class:`vine_plan.exec.sim.epos2.Epos2SimDrive`) decides what an error does (EMCY
and the fault reaction) and when the interpolation runs (OPERATION ENABLED, mode 7, bit 4).
"""

from __future__ import annotations

from collections import deque

from vine_plan.exec.canopen.epos2 import IPM_STATUS
from vine_plan.exec.canopen.pvt import IPM_BUFFER_RECORDS, IPM_MIN_RECORDS, hermite, rpm_to_counts_s, unpack_record

_EPS_S = 1e-9
"""Tolerance of the segment-end comparison (τ accumulates periods in floating point) [s]."""


class PvtBuffer:
    """The PVT FIFO of one drive and the cubic interpolation through it."""

    def __init__(self, counts_per_rev: float) -> None:
        self.counts_per_rev = float(counts_per_rev)
        self.fifo: deque[tuple[int, float, int]] = deque()
        """Records waiting: (position [counts], velocity [counts/s], time to the next point [ms])."""
        self.enabled = False
        """0x60C4:6 = 1: the FIFO takes records."""
        self.active = False
        """Interpolating."""
        self.reached = False
        """The motion's last record (time 0) was reached."""
        self.tau = 0.0
        """Time since the FIFO head's point [s]."""
        self.errors = 0
        """Latched error bits of 0x20C4:3 (underflow / overflow)."""
        self.records_received = 0
        """Records that entered the FIFO."""
        self.records_dropped = 0
        """Records refused: FIFO disabled (0x60C4:6 = 0), or the one that overflowed it."""

    def __len__(self) -> int:
        return len(self.fifo)

    # ------------------------------------------------------------ buffer
    def set_enabled(self, on: bool) -> None:
        """0x60C4:6 written: 0 clears the FIFO and refuses records, 1 enables it."""
        if not on:
            self.fifo.clear()
        self.enabled = bool(on)

    def clear(self) -> None:
        """Empty the FIFO and stop interpolating (quick stop)."""
        self.fifo.clear()
        self.active = False
        self.reached = False

    def reset(self) -> None:
        """Fault reset: errors cleared, FIFO emptied."""
        self.clear()
        self.errors = 0

    def push(self, value: int) -> bool:
        """A record (the UNSIGNED64 of 0x20C1) arrives; False on an overflow error."""
        if not self.enabled:
            self.records_dropped += 1
            return True
        if len(self.fifo) >= IPM_BUFFER_RECORDS:
            self.records_dropped += 1
            self.errors |= IPM_STATUS["overflow_error"]
            return False
        pos, rpm, ms = unpack_record(int(value))
        self.fifo.append((pos, float(rpm_to_counts_s(rpm, self.counts_per_rev)), ms))
        self.records_received += 1
        return True

    # ------------------------------------------------------------ interpolation
    def start(self) -> bool:
        """Rising edge of "enable IP mode": start at record 0, τ = 0; False on an underflow error."""
        self.reached = False
        if len(self.fifo) < IPM_MIN_RECORDS:
            self.errors |= IPM_STATUS["underflow_error"]
            self.active = False
            return False
        self.active, self.tau = True, 0.0
        return True

    def step(self, dt: float) -> float | None:
        """The demand of this period [counts] (then τ advances by ``dt``); None on an underflow error."""
        fifo = self.fifo
        while True:
            if not fifo:
                return self._underflow()
            p0, v0, ms = fifo[0]
            if ms == 0:  # the motion's last point: hold it
                fifo.popleft()
                self.active, self.reached = False, True
                return float(p0)
            if len(fifo) < 2:
                return self._underflow()
            seg = ms / 1000.0
            if self.tau < seg - _EPS_S:
                break
            fifo.popleft()
            self.tau -= seg
        p1, v1, _ = fifo[1]
        demand = float(hermite(p0, v0, p1, v1, seg, max(0.0, self.tau)))
        self.tau += dt
        return demand

    def _underflow(self) -> None:
        self.errors |= IPM_STATUS["underflow_error"]
        self.active = False
        return None

    def status(self, underflow_level: int, overflow_level: int) -> int:
        """Interpolation buffer status 0x20C4:3."""
        n, s = len(self.fifo), self.errors
        if self.enabled:
            s |= IPM_STATUS["buffer_enabled"]
            if self.active and n <= underflow_level:
                s |= IPM_STATUS["underflow_warning"]
        if n >= overflow_level:
            s |= IPM_STATUS["overflow_warning"]
        if self.active:
            s |= IPM_STATUS["ip_active"]
        return s
