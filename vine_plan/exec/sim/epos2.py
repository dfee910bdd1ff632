"""A simulated EPOS2: the generic simulated CiA 402 drive plus Interpolated Position Mode.

Interpolated Position Mode (7, PVT sub-mode 0x60C0 = −1) is interpolated by
:class:`vine_plan.exec.sim.epos2_ipm.PvtBuffer` while OPERATION ENABLED with controlword bit 4
set: its rising edge starts the motion (another sub-mode faults with EMCY 0x6320, fewer than
two records is an underflow), clearing it holds the demand; underflow (EMCY 0x8A80) and
overflow (EMCY 0x8A81) are faults; a quick stop ramps as in Position Mode and clears the FIFO,
a fault reset clears the FIFO and the errors. Statusword bit 12 while interpolating, bit 10
once the last record (time 0) is reached; 0x60C4:2 and 0x20C4:3 kept up to date. RPDO2
(asynchronous) carries the PVT records 0x20C1: each enters the FIFO on arrival; configured
synchronous, only the last record before a SYNC is applied (a backend that configures it so
loses records, and fails by the consequences).
"""

from __future__ import annotations

import struct

from vine_plan.exec.canopen.cia402 import EMCY_PARAMETER, HOMING_MODE, IPM_MODE, SW_BIT12, SW_TARGET_REACHED
from vine_plan.exec.canopen.epos2 import EMCY_IPM_OVERFLOW, EMCY_IPM_UNDERFLOW, IPM_SUBMODE_PVT
from vine_plan.exec.canopen.pvt import IPM_BUFFER_RECORDS, IPM_MIN_RECORDS
from vine_plan.exec.sim.drive import SimDrive
from vine_plan.exec.sim.epos2_ipm import PvtBuffer


class Epos2SimDrive(SimDrive):
    """A simulated EPOS2 drive (Position Mode, Interpolated Position Mode, homing method 35)."""

    HOLD_MODES = (IPM_MODE, HOMING_MODE)

    def __init__(self, node, axis: int, profile, counts_per_rev: float = 1.0) -> None:
        self.ipm = PvtBuffer(counts_per_rev)
        """The PVT FIFO and interpolator of Interpolated Position Mode."""
        super().__init__(node, axis, profile, counts_per_rev)

    @property
    def records_dropped(self) -> int:
        """PVT records refused (FIFO disabled by 0x60C4:6 = 0, or overflowing)."""
        return self.ipm.records_dropped

    def mode_bits(self) -> int:
        if self.mode == IPM_MODE:
            return (SW_BIT12 if self.ipm.active else 0) | (SW_TARGET_REACHED if self.ipm.reached else 0)
        return super().mode_bits()

    def publish(self) -> None:
        """Statusword, buffer fill 0x60C4:2 and buffer status 0x20C4:3."""
        super().publish()
        self.set(0x60C4, len(self.ipm), "<I", 2)
        self.set(0x20C4, self.ipm.status(self.get(0x20C4, "<H", 1), self.get(0x20C4, "<H", 2)), "<H", 3)

    def written(self, index: int, sub: int, data: bytes) -> None:
        if index == 0x20C1:
            self.push_record(struct.unpack("<Q", data)[0])
        elif index == 0x60C4 and sub == 6 and data[0] in (0, 1):
            self.ipm.set_enabled(data[0] == 1)
            self.publish()
        else:
            super().written(index, sub, data)

    def mode_selected(self) -> None:
        if self.mode != IPM_MODE:
            self.ipm.active = False

    def push_record(self, value: int) -> None:
        """A PVT record for the FIFO (overflow: EMCY 0x8A81 and fault)."""
        if not self.ipm.push(value):
            self.fault(EMCY_IPM_OVERFLOW, f"PVT record into a full FIFO ({IPM_BUFFER_RECORDS} records)")
        self.publish()

    def entering(self, s: str) -> None:
        if s != "OPERATION ENABLED":
            self.ipm.active = self.ipm.reached = False
        if s == "QUICK STOP ACTIVE" and self.state != s:
            self.ipm.clear()

    def fault_reset(self) -> None:
        self.ipm.reset()

    def _bit4(self, on: bool, rising: bool) -> None:
        """Controlword bit 4 in IPM: enable IP mode (its rising edge starts the motion)."""
        if self.mode != IPM_MODE:
            super()._bit4(on, rising)
        elif rising:
            sub = self.get(0x60C0, "<h")
            if sub != IPM_SUBMODE_PVT:
                self.fault(EMCY_PARAMETER, f"interpolation sub mode {sub} is not PVT ({IPM_SUBMODE_PVT})")
            elif not self.ipm.start():
                n = len(self.ipm)
                self.fault(
                    EMCY_IPM_UNDERFLOW, f"IP mode enabled with {n} record(s) in the FIFO ({IPM_MIN_RECORDS} needed)"
                )
        elif not on:
            self.ipm.active = False  # interpolation stopped: the demand holds

    def mode_setpoint(self, enc: int, dt: float) -> int | None:
        if self.mode == IPM_MODE and self.ipm.active:
            demand = self.ipm.step(dt)
            if demand is not None:
                return round(demand)
            self.fault(EMCY_IPM_UNDERFLOW, f"FIFO ran out while interpolating ({len(self.ipm)} record(s) left)")
            return enc
        return None
