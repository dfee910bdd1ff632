"""The CiA 402 / EPOS2 protocol both sides of the bus share: controlwords, statuswords,
operation modes, COB-IDs, emergency codes, and the object dictionaries.

The object dictionary (:func:`drive_od`, :func:`io_od`) holds the objects vine_plan uses,
with EPOS2's indices: controlword 0x6040, statusword 0x6041, modes of operation 0x6060 /
display 0x6061 (EPOS2 Position Mode = −1), Position Mode Setting Value 0x2062, position
actual 0x6064, following error actual 0x20F4, max following error 0x6065, consumer and
producer heartbeat 0x1016 / 0x1017, identity 0x1018, abort-connection option 0x6007,
quick-stop option 0x605A and deceleration 0x6085, error register 0x1001, error code
0x603F, PDO communication and mapping records 0x1400/0x1600 and 0x1800/0x1A00. The CiA
401 I/O node has analog outputs 0x6411 and inputs 0x6401.

The real backend (:mod:`vine_plan.exec.canopen`) and the simulated drives
(:mod:`vine_plan.exec.epos2_sim`) both import from here; neither imports the other.
"""

from __future__ import annotations

# ---------------------------------------------------------------------- operation modes
POSITION_MODE = -1
"""EPOS2 Position Mode (manufacturer-specific, which canopen's op_mode setter cannot select)."""
IPM_MODE = 7
"""Interpolated Position Mode (CiA 402 mode 7): the drive interpolates a FIFO of PVT records on its own clock."""
HOMING_MODE = 6
"""Homing Mode (CiA 402 mode 6)."""
IPM_SUBMODE_PVT = -1
"""Interpolation sub mode select 0x60C0: EPOS2's PVT (position, velocity, time; cubic) sub-mode."""
HOMING_ACTUAL_POSITION = 35
"""Homing method 0x6098: the current position is home; the drive sets its position actual value to the
home position 0x2081 without moving (EPOS2 "actual position" method)."""
DRIVE_MODES = {"ipm": IPM_MODE, "position": POSITION_MODE}
"""``--drive-mode`` name → 0x6060 value."""

# ---------------------------------------------------------------------- interpolated position mode
# Facts from maxon's application note "Interpolation Position Mode" (EPOS2, December 2008), as
# the issue quotes it: a FIFO of 64 PVT records, 8 bytes each (position INTEGER32 [counts], velocity
# INTEGER24, time UNSIGNED8 [ms]), at least two records while interpolation is active, else a
# queue-underflow emergency and the fault reaction. Our reading of the EPOS2 firmware specification
# for the rest (sub-indices, status bits, the velocity unit, time 0 ending a motion) is marked
# "reading" below and is what the simulated drives enforce: confirm it on the first real drive.
IPM_BUFFER_RECORDS = 64
"""FIFO capacity of an EPOS2 in IPM [records] (0x60C4:1)."""
IPM_MIN_RECORDS = 2
"""Records the FIFO must hold while interpolating (the segment being interpolated and the next)."""
IPM_RECORD_MAX_MS = 255
"""Longest record time (UNSIGNED8) [ms]."""
IPM_VELOCITY_UNIT = "rpm"
"""Reading: a PVT record's velocity is in rpm of the motor shaft (counts/s x 60 / counts_per_rev)."""
CW_IPM_ENABLE = 0x1F
"""Controlword in IPM: enable operation + bit 4 "enable IP mode" (interpolation runs while it is set)."""
CW_HOMING_START = 0x1F
"""Controlword in Homing Mode: enable operation + bit 4 "homing operation start"."""
SW_IP_MODE_ACTIVE = 0x1000
"""Statusword bit 12 in IPM: interpolation active (in Homing Mode: homing attained)."""
SW_TARGET_REACHED = 0x0400
"""Statusword bit 10: target reached (IPM: the motion's last record, time 0, was reached)."""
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

# ---------------------------------------------------------------------- controlwords
CW_SHUTDOWN = 0x06
"""Controlword: shutdown (→ READY TO SWITCH ON)."""
CW_SWITCH_ON = 0x07
"""Controlword: switch on (→ SWITCHED ON)."""
CW_ENABLE = 0x0F
"""Controlword: enable operation (→ OPERATION ENABLED)."""
CW_QUICK_STOP = 0x02
"""Controlword: quick stop (→ QUICK STOP ACTIVE)."""
CW_FAULT_RESET = 0x80
"""Controlword: fault reset (rising edge of bit 7; FAULT → SWITCH ON DISABLED)."""
CW_DISABLE_VOLTAGE = 0x00
"""Controlword: disable voltage (→ SWITCH ON DISABLED from any enabled state; the escalation)."""

STATE_AFTER = {CW_SHUTDOWN: "READY TO SWITCH ON", CW_SWITCH_ON: "SWITCHED ON", CW_ENABLE: "OPERATION ENABLED"}
"""The state each bring-up controlword leads to."""

# ---------------------------------------------------------------------- statuswords
SW = {
    "NOT READY TO SWITCH ON": 0x0000,
    "SWITCH ON DISABLED": 0x0040,
    "READY TO SWITCH ON": 0x0021,
    "SWITCHED ON": 0x0023,
    "OPERATION ENABLED": 0x0027,
    "QUICK STOP ACTIVE": 0x0007,
    "FAULT": 0x0008,
}
"""The statusword a drive reports in each CiA 402 state."""


def state_of_statusword(sw: int) -> str:
    """CiA 402 state name of a statusword."""
    if sw & 0x4F == 0x08 or sw & 0x4F == 0x0F:
        return "FAULT"
    for name, pat in (("SWITCH ON DISABLED", 0x40), ("NOT READY TO SWITCH ON", 0x00)):
        if sw & 0x4F == pat:
            return name
    for name, pat in (
        ("READY TO SWITCH ON", 0x21),
        ("SWITCHED ON", 0x23),
        ("OPERATION ENABLED", 0x27),
        ("QUICK STOP ACTIVE", 0x07),
    ):
        if sw & 0x6F == pat:
            return name
    return "UNKNOWN"


# ---------------------------------------------------------------------- option codes
QS_STAYS = frozenset({5, 6, 7, 8})
"""Quick-stop option codes (0x605A) that stay in QUICK STOP ACTIVE after stopping (CiA 402);
0-4 go on to SWITCH ON DISABLED. Only from these may 'enable operation' leave QUICK STOP ACTIVE."""
QS_OPTION = 6
"""Quick-stop option code the backend writes: quick-stop ramp (0x6085), then stay in QUICK STOP ACTIVE."""
ABORT_QUICK_STOP = 3
"""Abort-connection option code (0x6007) the backend writes: 0 none, 1 fault, 2 disable voltage,
3 quick stop (on heartbeat loss or the NMT state leaving OPERATIONAL)."""
MAXON_VENDOR_ID = 0x000000FB
"""CiA vendor ID of maxon motor (identity 0x1018:1 of every EPOS2)."""
EPOS2_PRODUCT_CODE = 0x63500000
"""Product code the simulated drives report in 0x1018:2 (illustrative; not checked)."""
HOST_NODE_ID = 0x7F
"""Node ID the host's heartbeat is produced under (COB-ID 0x77F), supervised by each drive's 0x1016."""
NMT_STATE_NAMES = {0x00: "BOOTUP", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}
"""NMT state byte of a heartbeat → name."""
HEARTBEAT_COB = 0x700
"""COB-ID base of heartbeats (plus the node id)."""


def nmt_state_name(byte: int) -> str:
    """Name of a heartbeat's NMT state byte (toggle bit masked)."""
    return NMT_STATE_NAMES.get(byte & 0x7F, f"UNKNOWN 0x{byte & 0x7F:02X}")


# ---------------------------------------------------------------------- COB-IDs and emergencies
SYNC_COB = 0x80
"""COB-ID of the SYNC message."""
RPDO1_COB = 0x200
"""COB-ID base of RPDO1 (plus the node id)."""
TPDO1_COB = 0x180
"""COB-ID base of TPDO1 (plus the node id)."""
EMCY_FOLLOWING_ERROR = 0x8611
"""EPOS2 emergency code: following error."""
EMCY_DRIVE_FAULT = 0x5113
"""EPOS2 emergency code used for a drilled drive fault (supply voltage)."""
EMCY_HEARTBEAT = 0x8130
"""CiA 301 emergency code: life guard / heartbeat error (a consumer heartbeat timed out)."""
EMCY_PARAMETER = 0x6320
"""CiA 301 emergency code: parameter error (the simulated drives' verdict on a broken configuration)."""
EMCY_IPM_UNDERFLOW = 0x8A80
"""Reading: EPOS2 IPM buffer underflow (fewer than two records while interpolating; fault reaction)."""
EMCY_IPM_OVERFLOW = 0x8A81
"""Reading: EPOS2 IPM buffer overflow (a record written to a full FIFO; fault reaction)."""
RPDO2_COB = 0x300
"""COB-ID base of RPDO2 (plus the node id): the PVT records in IPM (asynchronous: each one enters the FIFO)."""
TPDO2_COB = 0x280
"""COB-ID base of TPDO2 (plus the node id): the IPM buffer status and fill (synchronous)."""


# ---------------------------------------------------------------------- object dictionaries
def _od(node_id: int, variables: list[tuple[int, int, str, int, str, int]]):
    from canopen import objectdictionary as odm
    from canopen.objectdictionary import datatypes as dt

    types = {
        "u8": dt.UNSIGNED8,
        "u16": dt.UNSIGNED16,
        "u32": dt.UNSIGNED32,
        "i8": dt.INTEGER8,
        "i16": dt.INTEGER16,
        "i32": dt.INTEGER32,
        "u64": dt.UNSIGNED64,
    }
    od = odm.ObjectDictionary()
    od.node_id = node_id
    records: dict[int, object] = {}
    for index, sub, name, default, typ, rec in variables:
        var = odm.ODVariable(name, index, sub)
        var.data_type = types[typ]
        var.access_type = "rw"
        var.default = default
        if rec:
            if index not in records:
                records[index] = odm.ODRecord(f"rec_{index:04X}", index)
                od.add_object(records[index])
            records[index].add_member(var)
        else:
            od.add_object(var)
    return od


def _pdo_entries(node_id: int, cobs: tuple[tuple[int, int], ...]) -> list:
    """Communication and mapping records of RPDO n / TPDO n for each (RPDO COB base, TPDO COB base)."""
    v = []
    for n, (rpdo_cob, tpdo_cob) in enumerate(cobs):
        r, t, k = 0x1400 + n, 0x1800 + n, n + 1
        v += [(r, 1, f"RPDO{k} COB-ID", rpdo_cob + node_id, "u32", 1), (r, 2, f"RPDO{k} type", 1, "u8", 1)]
        v += [(r + 0x200, 0, f"RPDO{k} entries", 0, "u8", 1)]
        v += [(r + 0x200, i, f"RPDO{k} map {i}", 0, "u32", 1) for i in range(1, 9)]
        v += [
            (t, 1, f"TPDO{k} COB-ID", tpdo_cob + node_id, "u32", 1),
            (t, 2, f"TPDO{k} type", 1, "u8", 1),
            (t, 3, f"TPDO{k} inhibit", 0, "u16", 1),
            (t, 5, f"TPDO{k} event timer", 0, "u16", 1),
        ]
        v += [(t + 0x200, 0, f"TPDO{k} entries", 0, "u8", 1)]
        v += [(t + 0x200, i, f"TPDO{k} map {i}", 0, "u32", 1) for i in range(1, 9)]
    return v


def drive_od(node_id: int):
    """Object dictionary of an EPOS2 drive (the objects vine_plan uses)."""
    v = [
        (0x1001, 0, "Error register", 0, "u8", 0),
        (0x1016, 0, "Consumer heartbeat entries", 1, "u8", 1),
        (0x1016, 1, "Consumer heartbeat time 1", 0, "u32", 1),
        (0x1017, 0, "Producer heartbeat time", 0, "u16", 0),
        (0x1018, 0, "Identity entries", 4, "u8", 1),
        (0x1018, 1, "Vendor ID", MAXON_VENDOR_ID, "u32", 1),
        (0x1018, 2, "Product code", EPOS2_PRODUCT_CODE, "u32", 1),
        (0x1018, 3, "Revision number", 0x21210000, "u32", 1),
        (0x1018, 4, "Serial number", node_id, "u32", 1),
        (0x6007, 0, "Abort connection option code", 1, "i16", 0),
        (0x605A, 0, "Quick stop option code", 2, "i16", 0),
        (0x6085, 0, "Quick stop deceleration", 10_000, "u32", 0),  # [rpm/s], the EPOS2's factory value
        (0x6040, 0, "Controlword", 0, "u16", 0),
        (0x6041, 0, "Statusword", SW["SWITCH ON DISABLED"], "u16", 0),
        (0x6060, 0, "Modes of operation", 0, "i8", 0),
        (0x6061, 0, "Modes of operation display", 0, "i8", 0),
        (0x2062, 0, "Position mode setting value", 0, "i32", 0),
        (0x6064, 0, "Position actual value", 0, "i32", 0),
        (0x20F4, 0, "Following error actual value", 0, "i16", 0),
        (0x6065, 0, "Max following error", 2000, "u32", 0),  # EPOS2's factory window [counts]
        (0x603F, 0, "Error code", 0, "u16", 0),
        # homing: method 35 takes the current position as home, with the value of 0x2081
        (0x6098, 0, "Homing method", 7, "i8", 0),
        (0x2081, 0, "Home position", 0, "i32", 0),
        # interpolated position mode (see the IPM constants above)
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
    return _od(node_id, v + _pdo_entries(node_id, ((RPDO1_COB, TPDO1_COB), (RPDO2_COB, TPDO2_COB))))


def io_od(node_id: int, subindices=(1, 2, 3), ao: int = 0x6411, ai: int = 0x6401):
    """Object dictionary of a CiA 401 analog I/O node (16-bit analog outputs ``ao``, inputs ``ai``)."""
    n = max(subindices)
    v = [(0x1001, 0, "Error register", 0, "u8", 0), (0x1017, 0, "Producer heartbeat time", 0, "u16", 0)]
    v += [(ao, 0, "AO count", n, "u8", 1)] + [(ao, i, f"AO {i}", 0, "i16", 1) for i in range(1, n + 1)]
    v += [(ai, 0, "AI count", n, "u8", 1)] + [(ai, i, f"AI {i}", 0, "i16", 1) for i in range(1, n + 1)]
    return _od(node_id, v + _pdo_entries(node_id, ((RPDO1_COB, TPDO1_COB),)))
