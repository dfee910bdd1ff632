"""The maxon EPOS2 drive profile: identity, object dictionary, units, modes (EPOS2 Position
Mode −1, one setpoint 0x2062 per SYNC; Interpolated Position Mode 7, PVT sub-mode, streamed
ahead into each drive's FIFO and timed by the drives), homing method 35, and the IPM
buffer's feedback and checks.

EPOS2 velocities are motor-shaft rpm and its accelerations rpm/s (EPOS2 Firmware
Specification, 0x6083-0x6085; ETH Zurich ASL's libepos converts ``acceleration × 2π /
(60 · transmission)`` to rad/s²): the quick-stop deceleration 0x6085 is written in rpm/s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vine_plan.exec.canopen import setup
from vine_plan.exec.canopen.cia402 import CW_BIT4, CW_ENABLE, IPM_MODE
from vine_plan.exec.canopen.profile import DriveProfile, DriveTimedStream
from vine_plan.exec.canopen.pvt import (
    IPM_BUFFER_RECORDS,
    counts_s_to_rpm,
    pvt_points,
    rpm_to_counts_s,
)
from vine_plan.exec.canopen.streaming import PvtFeeder
from vine_plan.plan import MOTOR_DT

POSITION_MODE = -1
"""EPOS2 Position Mode (manufacturer-specific, which canopen's op_mode setter cannot select)."""
IPM_SUBMODE_PVT = -1
"""Interpolation sub mode select 0x60C0: EPOS2's PVT (position, velocity, time; cubic) sub-mode."""
HOMING_ACTUAL_POSITION = 35
"""Homing method 0x6098: the current position is home; the drive sets its position actual value to the
home position 0x2081 without moving (EPOS2 "actual position" method)."""
MAXON_VENDOR_ID = 0x000000FB
"""CiA vendor ID of maxon motor (identity 0x1018:1 of every EPOS2)."""
EPOS2_PRODUCT_CODE = 0x63500000
"""Product code the simulated drives report in 0x1018:2 (illustrative; not checked)."""

# ---------------------------------------------------------------------- interpolated position mode
# (the records, the FIFO size and the velocity unit are in :mod:`vine_plan.exec.canopen.pvt`)
CW_IPM_ENABLE = CW_ENABLE | CW_BIT4
"""Controlword in IPM: enable operation + bit 4 "enable IP mode" (interpolation runs while it is set)."""
IPM_STATUS = {
    "underflow_warning": 0x0001,
    "overflow_warning": 0x0002,
    "underflow_error": 0x0100,
    "overflow_error": 0x0200,
    "buffer_enabled": 0x4000,
    "ip_active": 0x8000,
}
"""Reading: bits of the interpolation buffer status 0x20C4:3."""
IPM_UNDERFLOW_WARNING_RECORDS = 2
"""0x20C4:1 written by the backend: the underflow warning bit is set at or below this fill [records]
(two: the drive holds only the segment it interpolates; with records still to send, the host is
behind by the whole buffer depth)."""
IPM_OVERFLOW_WARNING_RECORDS = 60
"""0x20C4:2 written by the backend: the overflow warning bit is set at or above this fill [records]."""
EMCY_IPM_UNDERFLOW = 0x8A80
"""Reading: EPOS2 IPM buffer underflow (fewer than two records while interpolating; fault reaction)."""
EMCY_IPM_OVERFLOW = 0x8A81
"""Reading: EPOS2 IPM buffer overflow (a record written to a full FIFO; fault reaction)."""
LOW_BUFFER_PERIODS = 3
"""IPM: motor periods a drive may go on reporting its underflow warning while the host still has
records to send (the host refills it within a period or two after a stall shorter than the buffer)."""


class Epos2(DriveProfile):
    """maxon EPOS2 drives."""

    name = "epos2"
    vendor = "maxon EPOS2"
    vendor_id = MAXON_VENDOR_ID
    product_code = EPOS2_PRODUCT_CODE
    modes = {"ipm": IPM_MODE, "position": POSITION_MODE}
    default_mode = "ipm"
    setpoint_index = 0x2062
    following_error_index = 0x20F4
    following_error_type = "i16"
    home_method = HOMING_ACTUAL_POSITION
    home_position_index = 0x2081
    factory_qs_deceleration = 10_000  # [rpm/s], the EPOS2's factory value

    def objects(self, node_id: int) -> list:
        """Position Mode Setting Value 0x2062, following error actual 0x20F4, Home Position 0x2081,
        and the interpolated position mode's objects."""
        return [
            (0x2062, 0, "Position mode setting value", 0, "i32", 0),
            (0x20F4, 0, "Following error actual value", 0, "i16", 0),
            (0x2081, 0, "Home position", 0, "i32", 0),
            (0x60C0, 0, "Interpolation sub mode select", 0, "i16", 0),
            (0x60C4, 0, "Interpolation data configuration entries", 6, "u8", 1),
            (0x60C4, 1, "Maximum buffer size", IPM_BUFFER_RECORDS, "u32", 1),
            (0x60C4, 2, "Actual buffer size", 0, "u32", 1),  # reading: records now in the FIFO
            (0x60C4, 3, "Buffer organisation", 0, "u8", 1),  # 0: FIFO
            (0x60C4, 4, "Buffer position", 0, "u16", 1),
            (0x60C4, 5, "Size of data record", 8, "u8", 1),
            (0x60C4, 6, "Buffer clear", 0, "u8", 1),  # 0: clear the FIFO and refuse records, 1: enable it
            (0x20C1, 0, "Interpolation data record", 0, "u64", 0),
            (0x20C4, 0, "Interpolation buffer status entries", 3, "u8", 1),
            (0x20C4, 1, "Underflow warning level", 0, "u16", 1),
            (0x20C4, 2, "Overflow warning level", IPM_BUFFER_RECORDS, "u16", 1),
            (0x20C4, 3, "Interpolation buffer status", 0, "u16", 1),
        ]

    def quick_stop_deceleration(self, robot, axis: int) -> int:
        """0x6085 of an axis: its acceleration limit in the EPOS2's unit, rpm/s of the motor shaft:
        a [m/s^2] x counts_per_m [counts/m] x 60 / counts_per_rev [counts per motor revolution]."""
        counts_s2 = robot.acceleration_m_s2[axis] * robot.counts_per_m[axis]
        return max(1, int(counts_s_to_rpm(counts_s2, robot.counts_per_rev)))

    def deceleration_counts_s2(self, value: int, counts_per_rev: float) -> float:
        """rpm/s of the motor shaft → counts/s² by the encoder resolution."""
        return float(rpm_to_counts_s(value, counts_per_rev))

    def drive_timed(self, mode: int) -> bool:
        return mode == IPM_MODE

    def stream(self, be, mode: int) -> DriveTimedStream | None:
        return Epos2Ipm(be) if mode == IPM_MODE else None

    def configure_mode(self, be, axis: int, node, mode: int, on_tpdo1, on_tpdo2) -> None:
        """TPDO1 = statusword + position actual + following error 0x20F4 (synchronous). Position
        Mode (−1): RPDO1 = controlword + Position Mode Setting Value 0x2062, synchronous. IPM (7):
        0x60C0 = −1 (PVT), the buffer warning levels 0x20C4:1/2, RPDO1 = controlword (synchronous:
        the interpolation starts on the same SYNC on every drive), RPDO2 = the PVT record 0x20C1
        (asynchronous: each record enters the FIFO as it arrives), TPDO2 = buffer status 0x20C4:3 +
        fill 0x60C4:2."""
        node.rpdo.read()
        node.tpdo.read()
        # TPDO1 = statusword + position actual + following error actual (16-bit: one frame)
        setup.map_pdo(node.tpdo[1], [(0x6041, 0), (0x6064, 0), (0x20F4, 0)], 1, on_tpdo1)
        if mode != IPM_MODE:  # Position Mode: RPDO1 = controlword + setting value 0x2062
            setup.map_pdo(node.rpdo[1], [(0x6040, 0), (0x2062, 0)], 1)
            for pdo in (node.rpdo[2], node.tpdo[2]):  # left over from an IPM run: switched off
                setup.disable_pdo(pdo)
            return
        setup.checked(axis, node, 0x60C0, 0, IPM_SUBMODE_PVT)
        setup.checked(axis, node, 0x20C4, 1, IPM_UNDERFLOW_WARNING_RECORDS)
        setup.checked(axis, node, 0x20C4, 2, IPM_OVERFLOW_WARNING_RECORDS)
        setup.map_pdo(node.rpdo[1], [(0x6040, 0)], 1)
        setup.map_pdo(node.rpdo[2], [(0x20C1, 0)], 255)
        setup.map_pdo(node.tpdo[2], [(0x20C4, 3), (0x60C4, 2)], 1, on_tpdo2)


PROFILE = Epos2()


@dataclass(frozen=True)
class IpmFeedback:
    """The IPM buffer as the drives report it (``Feedback.extras`` of an EPOS2 IPM stream)."""

    status: np.ndarray
    """Each drive's interpolation buffer status 0x20C4:3, shape (5,)."""
    fill: np.ndarray
    """Records in each drive's FIFO (0x60C4:2), shape (5,)."""
    records_unsent: int
    """PVT records of the motion the host has still to send."""

    def check(self, t: float, memory: dict):
        """A buffer error, or a buffer down to its underflow warning while the host still has
        records to send (it fell behind), as (status, why, axis); else None. ``memory`` is the
        watch's, kept between periods."""
        from vine_plan.exec.result import RunStatus
        from vine_plan.robot.spec import AXES

        st = np.asarray(self.status, np.int64)
        for name in ("underflow_error", "overflow_error"):
            bad = np.flatnonzero(st & IPM_STATUS[name])
            if len(bad):
                i = int(bad[0])
                why = f"drive {AXES[i]}: IPM buffer {name.replace('_', ' ')} (0x20C4:3 = 0x{int(st[i]):04X})"
                return RunStatus.ABORTED_BY_DRIVE_FAULT, why, AXES[i]
        low = np.flatnonzero(st & IPM_STATUS["underflow_warning"])
        # the status is from the SYNC before this period's records went out: only a warning that
        # outlasts LOW_BUFFER_PERIODS of feeding means the host cannot catch up
        if not (len(low) and self.records_unsent > 0):
            memory.pop("low_since", None)
        else:
            memory.setdefault("low_since", t)
        since = memory.get("low_since")
        if since is not None and t - since > LOW_BUFFER_PERIODS * MOTOR_DT:
            i = int(low[0])
            return (
                RunStatus.ABORTED_BY_HOST_TIMING,
                f"drive {AXES[i]}: IPM buffer down to {int(self.fill[i])} records with {self.records_unsent} still "
                f"to send: the host fell behind by the buffer depth and did not catch up in {LOW_BUFFER_PERIODS} "
                "periods",
                AXES[i],
            )
        return None


class Epos2Ipm(DriveTimedStream):
    """EPOS2 Interpolated Position Mode, PVT sub-mode: the motion's PVT points
    (:mod:`vine_plan.exec.canopen.pvt`) are sent ahead as RPDO2 records, keeping ``buffer_depth_s``
    of motion in every drive's FIFO (:class:`vine_plan.exec.canopen.streaming.PvtFeeder`); the
    drives interpolate on their own clock, all started on one SYNC. Buffer status 0x20C4:3 and
    fill 0x60C4:2 come back by TPDO2 on every SYNC."""

    def __init__(self, be) -> None:
        self.be = be
        self.feeder: PvtFeeder | None = None
        self.t_start = 0.0
        self.status = np.zeros(5, dtype=np.int64)
        self.fill = np.zeros(5, dtype=np.int64)
        self.stats = {"records_sent": 0, "min_fill": None, "peak_records": 0, "points": 0}
        """Records and points sent, the peak the FIFO holds, the lowest fill seen while streaming."""

    def on_tpdo2(self, axis: int):
        def cb(pdo):
            with self.be._lock:
                self.status[axis] = int(pdo[0].raw)
                self.fill[axis] = int(pdo[1].raw)

        return cb

    def start(self, counts) -> None:
        """Clear and enable every FIFO, then send the first ``buffer_depth_s`` of PVT records."""
        be = self.be
        points = pvt_points(counts, be.robot.counts_per_m, be.robot.counts_per_rev)
        self.feeder = PvtFeeder(points, be.buffer_depth_s)
        self.stats.update(points=len(points), peak_records=self.feeder.peak_records)
        for axis, node in enumerate(be.nodes):
            setup.checked(axis, node, 0x60C4, 6, 0)  # clear the FIFO (and refuse records) ...
            setup.checked(axis, node, 0x60C4, 6, 1)  # ... then take records again
        self._feed(0)

    def _feed(self, tick: int) -> None:
        f = self.feeder
        for i in f.due(tick):
            for axis, node in enumerate(self.be.nodes):
                node.rpdo[2][0].raw = f.points.record(i, axis)
                node.rpdo[2].transmit()
            self.stats["records_sent"] += 1

    def write(self, tick: int, counts, pressures_pa) -> None:
        be = self.be
        if self.feeder is None:
            return
        if tick == 0:
            self.t_start = time.monotonic()
            if be._cw == CW_ENABLE:
                be._send(counts, CW_IPM_ENABLE)  # every drive starts interpolating on the next SYNC
        # the drives' time, not the loop's: after a stall the loop catches up tick by tick, but the
        # records the drives need are those of now + the depth
        self._feed(max(tick, round((time.monotonic() - self.t_start) / MOTOR_DT)))
        if pressures_pa:
            be.set_pressures(pressures_pa)
        if tick > self.feeder.depth_ticks and not self.feeder.all_sent:  # the FIFO is primed
            with be._lock:
                low = int(self.fill.min())
            m = self.stats["min_fill"]
            self.stats["min_fill"] = low if m is None else min(m, low)

    def end(self) -> None:
        """Clear "enable IP mode": the drives hold their last point."""
        if self.feeder is not None and self.be._cw == CW_ENABLE:
            self.be._send(self.be._counts, CW_ENABLE)
        self.feeder = None

    def stop(self) -> None:
        self.feeder = None

    def timing(self) -> dict:
        return {"ipm": {**self.stats, "buffer_depth_ms": round(self.be.buffer_depth_s * 1e3)}}

    def extras(self) -> IpmFeedback:
        unsent = 0 if self.feeder is None else len(self.feeder.points) - self.feeder.sent
        return IpmFeedback(self.status.copy(), self.fill.copy(), unsent)
