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

from dataclasses import dataclass

import numpy as np

from vine_plan.errors import ExecutionError
from vine_plan.exec.canopen.cia402 import EMCY_HEARTBEAT, HOST_NODE_ID, state_of_statusword
from vine_plan.exec.state import STATE_PERIOD_S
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
    """Heartbeat supervision, stop reactions and the following-error window (after :func:`identify`)."""
    checked(axis, node, 0x1016, 1, consumer_heartbeat(be))
    checked(axis, node, 0x6007, 0, be.abort_connection_option)
    checked(axis, node, 0x605A, 0, be.quick_stop_option)
    checked(axis, node, 0x6085, 0, be.profile.quick_stop_deceleration(be.robot, axis))
    window = round(be.following_error_window_mm * MM * be.robot.counts_per_m[axis])
    checked(axis, node, 0x6065, 0, window)
    node.sdo[0x1017].raw = be.heartbeat_ms


@dataclass(frozen=True)
class Homing:
    """Where a run's counts come from at bring-up (see :func:`vine_plan.exec.session.homing`)."""

    counts: np.ndarray | None = None
    """Home every drive to these counts (None: no homing)."""
    from_state: bool = False
    """``counts`` are the state file's (else the plan's start the operator confirmed)."""
    reference: np.ndarray | None = None
    """The home reference the state file recorded: drives that still hold it were powered all along,
    and their counts are newer than the file's."""
    at_standstill: bool = True
    """The state file was saved at a confirmed standstill (not by a periodic write mid-motion)."""


def consumer_heartbeat(be) -> int:
    """The 0x1016:1 value the host writes to every drive (its node id, three heartbeat periods)."""
    return (HOST_NODE_ID << 16) | (be.consumer_heartbeat_factor * be.heartbeat_ms)


@dataclass(frozen=True)
class Marks:
    """What a drive still holds from the last host, read before this one writes anything."""

    consumer: int
    """Its consumer heartbeat 0x1016:1."""
    home: int
    """Its home position object (the profile's: EPOS2 0x2081, CiA 402 0x607C)."""
    statusword: int
    counts: int
    """Its position actual 0x6064."""


def identify(be, axis: int, node) -> Marks:
    """The identity check (0x1018), then what the drive kept (:class:`Marks`); nothing is written."""
    be.identity.append(be.profile.check_identity(axis, node))
    sdo = node.sdo
    home = int(sdo[be.profile.home_position_index].raw)
    return Marks(int(sdo[0x1016][1].raw), home, int(sdo[0x6041].raw), int(sdo[0x6064].raw))


def decide_homing(be, marks: list[Marks]) -> bool:
    """Before anything is written: drives that kept the state file's home reference keep their counts
    (``be.kept_home``, no homing); else homing from the state file must be possible
    (:func:`check_before_homing`). True when a fault reset must come first (:func:`check_left_states`)."""
    reset = check_left_states(be, marks)
    why = kept_home(be, marks, be.homing.reference)
    if not why:  # powered since that homing: their counts are the robot's
        be.kept_home, be.home_counts = True, None
        be.home_reference = np.asarray(be.homing.reference, dtype=np.int64)
    elif be.home_counts is not None and be.home_from_state:
        check_before_homing(be.robot, [m.counts for m in marks], be.home_counts, be.homing.at_standstill, why)
    return reset


def kept_home(be, marks: list[Marks], reference) -> str:
    """'' when every drive still holds this host's heartbeat supervision and the home position it was
    homed to (``reference``, from the state file): powered since that homing, so its counts are the
    robot's (a power cycle resets both objects to their defaults); else what a drive holds instead."""
    if reference is None:
        return "no home reference in the state file"
    want = consumer_heartbeat(be)
    for axis, (m, r) in enumerate(zip(marks, reference, strict=True)):
        if m.consumer != want:
            return (
                f"drive {AXES[axis]} has consumer heartbeat 0x1016:1 = 0x{m.consumer:08X}, not this host's "
                f"0x{want:08X} (a power cycle resets it)"
            )
        if m.home != int(r):
            return f"drive {AXES[axis]} has home position {m.home}, not the state file's {int(r)} (homed since)"
    return ""


def check_left_states(be, marks: list[Marks]) -> bool:
    """The states the last host left the drives in; True when a fault reset must bring them to SWITCH
    ON DISABLED first (QUICK STOP ACTIVE after a lost host, or FAULT by the lost heartbeat). A drive in
    FAULT for another cause is refused: that cause is for the operator to clear."""
    reset = False
    for axis, (node, m) in enumerate(zip(be.nodes, marks, strict=True)):
        state = state_of_statusword(m.statusword)
        if state == "FAULT":
            code = int(node.sdo[0x603F].raw)
            if code != EMCY_HEARTBEAT:
                raise ExecutionError(
                    f"{drive_name(axis, node)} is in FAULT with error code 0x{code:04X}: clear its cause, "
                    "fault-reset it (EPOS Studio or the drive's own panel), then run again"
                )
        reset |= state != "SWITCH ON DISABLED"
    return reset


def check_before_homing(robot, before, home_counts, at_standstill: bool = True, why: str = "") -> None:
    """Homing from a state file: each drive must report either the state's counts (it stayed
    powered, within 0.5 mm) or 0 (a power-up); anything else means the axis moved while the host
    was away. A state saved mid-motion (the host died while the robot moved) gives no counts to home
    to: drives that lost their home since (``why``) are refused."""
    if not at_standstill:
        raise ExecutionError(
            f"the drives no longer hold the home they had when the host stopped mid-motion ({why}), and the "
            f"state file's counts are of up to {STATE_PERIOD_S} s before that stop: the membrane's position is "
            "unknown; check the robot, then home it at the plan's start with --confirm-home and no state file"
        )
    tol = 0.5 * MM * robot.counts_per_m
    for axis, (got, want) in enumerate(zip(before, home_counts, strict=True)):
        if abs(got - want) > tol[axis] and got != 0:
            raise ExecutionError(
                f"drive {AXES[axis]} reports {got} counts, neither the state file's {int(want)} nor 0 after a "
                "power-up: the axis moved while the host was away; check the robot, then home it at the "
                "plan's start with --confirm-home and no state file"
            )
