"""Bring-up of one drive for :class:`vine_plan.exec.canopen.backend.CanopenBackend`, object by object.

Each write that matters is read back (:func:`checked`); a mismatch names the drive and the
object. The helpers (:func:`checked`, :func:`map_pdo`, :func:`select_mode`) are the ones every
profile's bring-up goes through (and tests mis-configure on purpose). :func:`configure_safety`:
identity 0x1018 (the profile's vendor), consumer heartbeat 0x1016 on the host (three periods),
abort-connection option 0x6007 (quick stop), quick-stop option 0x605A (ramp, stay in QUICK STOP
ACTIVE) and deceleration 0x6085 (in the profile's own unit: rpm/s of the motor shaft on an
EPOS2), and the following-error window 0x6065. The mode's PDOs and the homing are the
profile's (:mod:`vine_plan.exec.canopen.profile`).
"""

from __future__ import annotations

from vine_plan.errors import ExecutionError
from vine_plan.exec.canopen.cia402 import HOST_NODE_ID
from vine_plan.robot.spec import AXES
from vine_plan.units import MM

HOMING_TIMEOUT_S = 1.0
"""Time a drive has to report "homing attained" [s]."""


def drive_name(axis: int, node) -> str:
    """How messages name a drive."""
    return f"drive {AXES[axis]} (node {node.id})"


def checked(axis: int, node, index: int, sub: int, value: int) -> None:
    """Write an object by SDO and read it back; a mismatch is an ExecutionError naming drive and object."""
    var = node.sdo[index][sub] if sub else node.sdo[index]
    var.raw = value
    got = var.raw
    if got != value:
        raise ExecutionError(
            f"{drive_name(axis, node)}: object 0x{index:04X}:{sub:02X} reads back {got}, not the {value} written"
        )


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


def disable_pdo(pdo_map) -> None:
    """Switch a PDO off (left over from another mode's run)."""
    pdo_map.clear()
    pdo_map.enabled = False
    pdo_map.save()


def select_mode(axis: int, node, mode: int) -> None:
    """Write 0x6060 and verify 0x6061 (canopen's ``op_mode`` setter knows only the standard modes)."""
    node.sdo[0x6060].raw = mode
    got = node.sdo[0x6061].raw
    if got != mode:
        raise ExecutionError(f"{drive_name(axis, node)} reports mode {got} on 0x6061, not the mode {mode} selected")


def configure_safety(be, axis: int, node) -> None:
    """Identity check, then heartbeat supervision, stop reactions and the following-error window."""
    be.identity.append(be.profile.check_identity(axis, node))
    consumer_ms = be.consumer_heartbeat_factor * be.heartbeat_ms
    checked(axis, node, 0x1016, 1, (HOST_NODE_ID << 16) | consumer_ms)
    checked(axis, node, 0x6007, 0, be.abort_connection_option)
    checked(axis, node, 0x605A, 0, be.quick_stop_option)
    checked(axis, node, 0x6085, 0, be.profile.quick_stop_deceleration(be.robot, axis))
    window = round(be.following_error_window_mm * MM * be.robot.counts_per_m[axis])
    checked(axis, node, 0x6065, 0, window)
    node.sdo[0x1017].raw = be.heartbeat_ms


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
