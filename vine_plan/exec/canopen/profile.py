"""The drive profile interface and its registry: what the CANopen backend and the simulated
drives ask of a drive vendor.

:class:`DriveProfile` is itself a complete generic CiA 402 drive: Cyclic Synchronous Position
Mode (8; the target position 0x607A applied at every SYNC) as its ``position`` mode, homing
method 37 (the current position is home, with the home offset 0x607C), the following error
actual 0x60F4 and the quick-stop deceleration 0x6085 in position units (counts) per s². A
vendor's profile overrides what its drives do differently: identity, object dictionary,
modes (including drive-timed ones such as EPOS2's interpolated position mode, streamed by a
:class:`DriveTimedStream`), bring-up of a mode, homing, units, and the feedback extras its
stream reports.

Adding a drive vendor is one module under ``vine_plan/exec/canopen/`` with a ``PROFILE`` and
one line in :data:`PROFILES` (or :func:`register_profile` at run time); a robot file names its
profile in ``canopen.drive``.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

from vine_plan.errors import ExecutionError, InvalidInputError
from vine_plan.exec.canopen import setup
from vine_plan.exec.canopen.cia402 import (
    CSP_MODE,
    CW_ENABLE,
    CW_HOMING_START,
    HOMING_MODE,
    RPDO1_COB,
    RPDO2_COB,
    SW_BIT12,
    TPDO1_COB,
    TPDO2_COB,
    build_od,
    cia402_objects,
    pdo_entries,
)


class DriveTimedStream:
    """A mode in which the drives keep the motion's timing themselves (records sent ahead into
    their buffers, interpolated on their own clock). The backend hands it the stream."""

    def start(self, counts) -> None:
        """Before a stream of ``counts`` (n, 5)."""
        raise NotImplementedError

    def write(self, tick: int, counts, pressures_pa) -> None:
        """The loop's period ``tick`` of the stream."""
        raise NotImplementedError

    def end(self) -> None:
        """After the last setpoint."""
        raise NotImplementedError

    def stop(self) -> None:
        """A quick stop: nothing more is fed."""
        raise NotImplementedError

    def timing(self) -> dict:
        """How the stream kept time, for the run summary."""
        raise NotImplementedError

    def extras(self):
        """The stream's feedback extras (see :attr:`vine_plan.exec.backend.Feedback.extras`)."""
        raise NotImplementedError


class DriveProfile:
    """A generic CiA 402 drive in Cyclic Synchronous Position Mode; vendors override what differs."""

    name = "cia402-csp"
    """The name a robot file's ``canopen.drive`` gives."""
    vendor = "a CiA 402 drive"
    """For messages."""
    vendor_id: int | None = None
    """0x1018:1 every drive must report (None: any)."""
    product_code = 0
    """0x1018:2 the simulated drives report."""
    modes: dict[str, int] = {"position": CSP_MODE}
    """``--drive-mode`` name → 0x6060 value. ``position`` streams one setpoint per SYNC."""
    default_mode = "position"
    setpoint_index = 0x607A
    """The position setpoint that RPDO1 carries after the controlword, applied at each SYNC."""
    following_error_index = 0x60F4
    """The drive's following error actual, reported in TPDO1 after the statusword and position."""
    following_error_type = "i32"
    home_method = 37
    """CiA 402 homing method: 37, the current position is home."""
    home_position_index = 0x607C
    """The object whose value the position actual becomes at homing (CiA 402: the home offset)."""
    factory_qs_deceleration = 10_000
    """0x6085's value as delivered [the profile's unit]."""
    factory_following_window = 2000
    """0x6065's value as delivered [counts]."""

    # ------------------------------------------------------------------ object dictionary and units
    def objects(self, node_id: int) -> list:
        """The vendor's objects besides the CiA 402 ones (:func:`cia402_objects`)."""
        return [
            (0x607A, 0, "Target position", 0, "i32", 0),
            (0x607C, 0, "Home offset", 0, "i32", 0),
            (0x60F4, 0, "Following error actual value", 0, "i32", 0),
        ]

    def object_dictionary(self, node_id: int):
        """The drive's object dictionary (the objects vine_plan uses)."""
        base = cia402_objects(
            node_id,
            self.vendor_id or 0,
            self.product_code,
            self.factory_qs_deceleration,
            self.factory_following_window,
        )
        cobs = ((RPDO1_COB, TPDO1_COB), (RPDO2_COB, TPDO2_COB))
        return build_od(node_id, base + self.objects(node_id) + pdo_entries(node_id, cobs))

    def quick_stop_deceleration(self, robot, axis: int) -> int:
        """0x6085 for an axis: its acceleration limit in the drive's unit (here counts/s²)."""
        return max(1, round(robot.acceleration_m_s2[axis] * robot.counts_per_m[axis]))

    def deceleration_counts_s2(self, value: int, counts_per_rev: float) -> float:
        """A 0x6085 value in counts/s² (what the simulated drive ramps at)."""
        return float(value)

    # ------------------------------------------------------------------ modes
    def mode(self, name: str | None) -> tuple[str, int]:
        """(name, 0x6060 value) of a ``--drive-mode`` (None: the default); refused if not this profile's."""
        name = self.default_mode if name is None else name
        if name not in self.modes:
            raise InvalidInputError(
                f"drive mode {name!r}: must be one of {', '.join(self.modes)} "
                f"(drive profile {self.name}: {self.vendor})"
            )
        return name, self.modes[name]

    def drive_timed(self, mode: int) -> bool:
        """True when the drives keep the timing of a stream in ``mode`` (see :class:`DriveTimedStream`)."""
        return False

    def stream(self, be, mode: int) -> DriveTimedStream | None:
        """The drive-timed stream of ``mode`` for backend ``be``, or None (one setpoint per SYNC)."""
        return None

    def configure_mode(self, be, axis: int, node, mode: int, on_tpdo1, on_tpdo2) -> None:
        """The PDOs of a SYNC-streamed mode: RPDO1 = controlword + setpoint (synchronous), TPDO1 =
        statusword + position actual, TPDO2 = the following error actual (synchronous; 16 + 32 + 32
        bits do not fit one frame); RPDO2 off. ``on_tpdo2`` is the backend's following-error callback."""
        node.rpdo.read()
        node.tpdo.read()
        setup.map_pdo(node.tpdo[1], [(0x6041, 0), (0x6064, 0)], 1, on_tpdo1)
        setup.map_pdo(node.tpdo[2], [(self.following_error_index, 0)], 1, on_tpdo2)
        setup.map_pdo(node.rpdo[1], [(0x6040, 0), (self.setpoint_index, 0)], 1)
        setup.disable_pdo(node.rpdo[2])

    def set_setpoint(self, node, counts: int) -> None:
        """The position setpoint a SYNC applies (before enabling: where the motor stands)."""
        node.sdo[self.setpoint_index].raw = int(counts)

    # ------------------------------------------------------------------ identity and homing
    def check_identity(self, axis: int, node) -> tuple[int, int]:
        """(vendor ID, product code) from 0x1018; a drive of another vendor is refused."""
        vendor, product = node.sdo[0x1018][1].raw, node.sdo[0x1018][2].raw
        if self.vendor_id is not None and vendor != self.vendor_id:
            raise ExecutionError(
                f"{setup.drive_name(axis, node)} reports vendor ID 0x{vendor:08X} in 0x1018, "
                f"not 0x{self.vendor_id:08X} ({self.vendor}, drive profile {self.name})"
            )
        return vendor, product

    def home(self, axis: int, node, counts: int) -> None:
        """Homing on the current position (the profile's method) with home position ``counts``; the
        drive must be OPERATION ENABLED. Verified on the statusword (homing attained) and on 0x6064."""
        setup.select_mode(axis, node, HOMING_MODE)
        setup.checked(axis, node, 0x6098, 0, self.home_method)
        setup.checked(axis, node, self.home_position_index, 0, int(counts))
        node.sdo[0x6040].raw = CW_HOMING_START
        end = time.monotonic() + setup.HOMING_TIMEOUT_S
        while not int(node.sdo[0x6041].raw) & SW_BIT12:  # bit 12 in Homing Mode: homing attained
            if time.monotonic() > end:
                raise ExecutionError(
                    f"{setup.drive_name(axis, node)} did not report homing attained within {setup.HOMING_TIMEOUT_S} s"
                )
            time.sleep(0.005)
        node.sdo[0x6040].raw = CW_ENABLE
        got = int(node.sdo[0x6064].raw)
        if got != int(counts):
            raise ExecutionError(
                f"{setup.drive_name(axis, node)} reports position {got} after homing, not the {int(counts)} homed to"
            )


PROFILES: dict[str, Any] = {
    "epos2": "vine_plan.exec.canopen.epos2",
    "cia402-csp": DriveProfile(),
}
"""Drive profile name → the profile, or the module whose ``PROFILE`` it is (imported when used)."""


def register_profile(profile: DriveProfile) -> None:
    """Add (or replace) a drive profile under its name."""
    PROFILES[profile.name] = profile


def drive_profile(name: str) -> DriveProfile:
    """The registered profile ``name``; refused naming the known ones."""
    entry = PROFILES.get(name)
    if entry is None:
        raise InvalidInputError(
            f"canopen.drive = {name!r}: no such drive profile; known: {', '.join(sorted(PROFILES))}"
        )
    if isinstance(entry, str):
        entry = PROFILES[name] = importlib.import_module(entry).PROFILE
    return entry
