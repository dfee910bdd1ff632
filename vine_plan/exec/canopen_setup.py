"""Bring-up of one EPOS2 for :class:`vine_plan.exec.canopen.CanopenBackend`, object by object.

Each write that matters is read back (:func:`checked`); a mismatch names the drive and the
object. The steps, in order:

- :func:`configure_safety`: identity 0x1018 (maxon's vendor ID), consumer heartbeat 0x1016
  on the host (three periods), abort-connection option 0x6007 (quick stop), quick-stop
  option 0x605A (ramp, stay in QUICK STOP ACTIVE) and deceleration 0x6085 (in the EPOS2's
  own unit, rpm/s of the motor shaft: :func:`quick_stop_deceleration`), and the
  following-error window 0x6065.
- :func:`configure_mode`: the PDOs of the drive mode. Position mode (−1): RPDO1 =
  controlword + Position Mode Setting Value 0x2062, synchronous. IPM (7): 0x60C0 = −1 (PVT),
  the buffer warning levels 0x20C4:1/2, RPDO1 = controlword (synchronous: the interpolation
  starts on the same SYNC on every drive), RPDO2 = the PVT record 0x20C1 (asynchronous:
  each record enters the FIFO as it arrives), TPDO2 = buffer status 0x20C4:3 + fill 0x60C4:2.
  TPDO1 = statusword + position actual + following error actual (synchronous) in both.
- :func:`home`: Homing Mode (6), method 35 with Home Position 0x2081 = the counts the state
  file saved (or the plan's start the operator confirmed): the drive's position actual
  becomes those counts without moving, so counts mean the same membrane position after a
  power cycle. Then the run's mode is selected on 0x6060 and verified on 0x6061.
"""

from __future__ import annotations

import time

from vine_plan.errors import ExecutionError
from vine_plan.exec.cia402 import (
    CW_ENABLE,
    CW_HOMING_START,
    HOMING_ACTUAL_POSITION,
    HOMING_MODE,
    HOST_NODE_ID,
    IPM_MODE,
    IPM_OVERFLOW_WARNING_RECORDS,
    IPM_SUBMODE_PVT,
    IPM_UNDERFLOW_WARNING_RECORDS,
    MAXON_VENDOR_ID,
    SW_IP_MODE_ACTIVE,
)
from vine_plan.exec.pvt import counts_s_to_rpm
from vine_plan.robot.spec import AXES
from vine_plan.units import MM

HOMING_TIMEOUT_S = 1.0
"""Time a drive has to report "homing attained" [s]."""


def _name(axis: int, node) -> str:
    return f"drive {AXES[axis]} (node {node.id})"


def checked(axis: int, node, index: int, sub: int, value: int) -> None:
    """Write an object by SDO and read it back; a mismatch is an ExecutionError naming drive and object."""
    var = node.sdo[index][sub] if sub else node.sdo[index]
    var.raw = value
    got = var.raw
    if got != value:
        raise ExecutionError(
            f"{_name(axis, node)}: object 0x{index:04X}:{sub:02X} reads back {got}, not the {value} written"
        )


def quick_stop_deceleration(robot, axis: int) -> int:
    """The quick-stop deceleration 0x6085 of an axis: its acceleration limit in the EPOS2's unit,
    rpm/s of the motor shaft (EPOS2 Firmware Specification, 0x6083-0x6085; ETH Zurich ASL's
    libepos converts acceleration x 2 pi / (60 transmission) to rad/s^2 the same way):
    a [m/s^2] x counts_per_m [counts/m] x 60 / counts_per_rev [counts per motor revolution]."""
    counts_s2 = robot.acceleration_m_s2[axis] * robot.counts_per_m[axis]
    return max(1, int(counts_s_to_rpm(counts_s2, robot.counts_per_rev)))


def configure_safety(be, axis: int, node) -> None:
    """Identity check, then heartbeat supervision, stop reactions and the following-error window."""
    vendor, product = node.sdo[0x1018][1].raw, node.sdo[0x1018][2].raw
    if vendor != MAXON_VENDOR_ID:
        raise ExecutionError(
            f"{_name(axis, node)} reports vendor ID 0x{vendor:08X} in 0x1018, "
            f"not maxon's 0x{MAXON_VENDOR_ID:08X} (an EPOS2)"
        )
    be.identity.append((vendor, product))
    consumer_ms = be.consumer_heartbeat_factor * be.heartbeat_ms
    checked(axis, node, 0x1016, 1, (HOST_NODE_ID << 16) | consumer_ms)
    checked(axis, node, 0x6007, 0, be.abort_connection_option)
    checked(axis, node, 0x605A, 0, be.quick_stop_option)
    checked(axis, node, 0x6085, 0, quick_stop_deceleration(be.robot, axis))
    window = round(be.following_error_window_mm * MM * be.robot.counts_per_m[axis])
    checked(axis, node, 0x6065, 0, window)
    node.sdo[0x1017].raw = be.heartbeat_ms


def map_pdo(pdo_map, entries, trans_type: int, callback=None) -> None:
    """Configure one PDO of a node over SDO: map ``entries`` (index, subindex), the transmission
    type, enabled; subscribe ``callback`` to its reception."""
    pdo_map.clear()
    for index, subindex in entries:
        if subindex:
            pdo_map.add_variable(index, subindex)
        else:
            pdo_map.add_variable(index)
    pdo_map.trans_type = trans_type
    pdo_map.enabled = True
    pdo_map.save()
    if callback is not None:
        pdo_map.add_callback(callback)


def configure_mode(be, axis: int, node, mode: int, tpdo1_cb, tpdo2_cb) -> None:
    """The PDOs (and for IPM the PVT sub-mode and buffer warning levels) of the drive mode."""
    node.rpdo.read()
    node.tpdo.read()
    map_pdo(node.tpdo[1], [(0x6041, 0), (0x6064, 0), (0x20F4, 0)], 1, tpdo1_cb)
    if mode == IPM_MODE:
        checked(axis, node, 0x60C0, 0, IPM_SUBMODE_PVT)
        checked(axis, node, 0x20C4, 1, IPM_UNDERFLOW_WARNING_RECORDS)
        checked(axis, node, 0x20C4, 2, IPM_OVERFLOW_WARNING_RECORDS)
        map_pdo(node.rpdo[1], [(0x6040, 0)], 1)
        map_pdo(node.rpdo[2], [(0x20C1, 0)], 255)
        map_pdo(node.tpdo[2], [(0x20C4, 3), (0x60C4, 2)], 1, tpdo2_cb)
    else:
        map_pdo(node.rpdo[1], [(0x6040, 0), (0x2062, 0)], 1)
        for pdo in (node.rpdo[2], node.tpdo[2]):  # left over from an IPM run: switched off
            pdo.clear()
            pdo.enabled = False
            pdo.save()


def select_mode(axis: int, node, mode: int) -> None:
    """Write 0x6060 and verify 0x6061 (canopen's ``op_mode`` setter knows only the standard modes)."""
    node.sdo[0x6060].raw = mode
    got = node.sdo[0x6061].raw
    if got != mode:
        raise ExecutionError(f"{_name(axis, node)} reports mode {got} on 0x6061, not the mode {mode} selected")


def home(axis: int, node, counts: int) -> None:
    """Homing method 35 (current position is home) with Home Position ``counts``; the drive must be
    OPERATION ENABLED. Verified on the statusword (homing attained) and on 0x6064."""
    select_mode(axis, node, HOMING_MODE)
    checked(axis, node, 0x6098, 0, HOMING_ACTUAL_POSITION)
    checked(axis, node, 0x2081, 0, int(counts))
    node.sdo[0x6040].raw = CW_HOMING_START
    end = time.monotonic() + HOMING_TIMEOUT_S
    while not int(node.sdo[0x6041].raw) & SW_IP_MODE_ACTIVE:  # bit 12 in Homing Mode: homing attained
        if time.monotonic() > end:
            raise ExecutionError(f"{_name(axis, node)} did not report homing attained within {HOMING_TIMEOUT_S} s")
        time.sleep(0.005)
    node.sdo[0x6040].raw = CW_ENABLE
    got = int(node.sdo[0x6064].raw)
    if got != int(counts):
        raise ExecutionError(f"{_name(axis, node)} reports position {got} after homing, not the {int(counts)} homed to")


def check_before_homing(robot, before, home_counts) -> None:
    """Homing from a state file: each drive must report either the state's counts (it stayed
    powered, within 0.5 mm) or 0 (a power-up); anything else means the axis moved while the host
    was away."""
    tol = 0.5 * MM * robot.counts_per_m
    for axis, (got, want) in enumerate(zip(before, home_counts, strict=True)):
        if abs(got - want) > tol[axis] and got != 0:
            raise ExecutionError(
                f"drive {AXES[axis]} reports {got} counts, neither the state file's {int(want)} nor 0 after a "
                "power-up: the axis moved while the host was away; check the robot, then home it at the "
                "plan's start with --confirm-home and no state file"
            )
