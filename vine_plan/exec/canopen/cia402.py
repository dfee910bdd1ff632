"""The CiA 301 / CiA 402 protocol every drive profile shares: controlwords and statuswords (from
``canopen``'s p402 tables), the quick-stop and abort-connection option codes, NMT and
heartbeats, COB-IDs, the CiA 301 emergency codes, and the objects of a CiA 402 drive's
dictionary that every profile uses.

A drive profile (:mod:`vine_plan.exec.canopen.profile`) adds its vendor's objects, modes and
units; the real backend (:mod:`vine_plan.exec.canopen.backend`) and the simulated drives
(:mod:`vine_plan.exec.sim`) both read from here and from the profile; neither imports the other.
"""

from __future__ import annotations

from canopen.profiles.p402 import State402

# ---------------------------------------------------------------------- operation modes (0x6060)
PROFILE_POSITION_MODE = 1
"""CiA 402 Profile Position Mode."""
HOMING_MODE = 6
"""CiA 402 Homing Mode."""
IPM_MODE = 7
"""CiA 402 Interpolated Position Mode."""
CSP_MODE = 8
"""CiA 402 Cyclic Synchronous Position Mode: the target position 0x607A is taken at every SYNC."""

# ---------------------------------------------------------------------- controlwords (canopen's p402 table)
CW_SHUTDOWN = State402.CW_SHUTDOWN
"""Controlword: shutdown (→ READY TO SWITCH ON)."""
CW_SWITCH_ON = State402.CW_SWITCH_ON
"""Controlword: switch on (→ SWITCHED ON)."""
CW_ENABLE = State402.CW_OPERATION_ENABLED
"""Controlword: enable operation (→ OPERATION ENABLED)."""
CW_QUICK_STOP = State402.CW_QUICK_STOP
"""Controlword: quick stop (→ QUICK STOP ACTIVE)."""
CW_FAULT_RESET = State402.CW_SWITCH_ON_DISABLED
"""Controlword: fault reset (rising edge of bit 7; FAULT → SWITCH ON DISABLED)."""
CW_DISABLE_VOLTAGE = State402.CW_DISABLE_VOLTAGE
"""Controlword: disable voltage (→ SWITCH ON DISABLED from any enabled state; the escalation)."""
CW_BIT4 = 0x10
"""Controlword bit 4, operation-mode specific (homing start, enable IP mode, new set-point)."""
CW_HOMING_START = CW_ENABLE | CW_BIT4
"""Controlword in Homing Mode: enable operation + bit 4 "homing operation start"."""

STATE_AFTER = {cw: State402.CW_CODE_COMMANDS[cw] for cw in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE)}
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
SW_TARGET_REACHED = 0x0400
"""Statusword bit 10: target reached."""
SW_BIT12 = 0x1000
"""Statusword bit 12, operation-mode specific (homing attained, IP mode active, set-point acknowledge)."""


def state_of_statusword(sw: int) -> str:
    """CiA 402 state name of a statusword (``canopen``'s p402 masks; a fault reaction counts as FAULT)."""
    for name, (mask, value) in State402.SW_MASK.items():
        if sw & mask == value:
            return "FAULT" if name == "FAULT REACTION ACTIVE" else name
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
RPDO2_COB = 0x300
"""COB-ID base of RPDO2 (plus the node id)."""
TPDO2_COB = 0x280
"""COB-ID base of TPDO2 (plus the node id)."""
EMCY_FOLLOWING_ERROR = 0x8611
"""CiA 402 emergency code: following error."""
EMCY_DRIVE_FAULT = 0x5113
"""Emergency code used for a drilled drive fault (supply voltage)."""
EMCY_HEARTBEAT = 0x8130
"""CiA 301 emergency code: life guard / heartbeat error (a consumer heartbeat timed out)."""
EMCY_PARAMETER = 0x6320
"""CiA 301 emergency code: parameter error (the simulated drives' verdict on a broken configuration)."""


# ---------------------------------------------------------------------- object dictionaries
def build_od(node_id: int, variables: list[tuple[int, int, str, int, str, int]]):
    """An object dictionary of ``(index, sub, name, default, type, in a record)`` variables."""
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


def pdo_entries(node_id: int, cobs: tuple[tuple[int, int], ...]) -> list:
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


def cia402_objects(node_id: int, vendor_id: int, product_code: int, qs_deceleration: int, max_following: int) -> list:
    """The CiA 301 / 402 objects every drive profile has (identity, heartbeats, stop reactions,
    controlword, statusword, modes, position actual, following-error window, homing method, error
    code), with the vendor's identity and factory values."""
    return [
        (0x1001, 0, "Error register", 0, "u8", 0),
        (0x1016, 0, "Consumer heartbeat entries", 1, "u8", 1),
        (0x1016, 1, "Consumer heartbeat time 1", 0, "u32", 1),
        (0x1017, 0, "Producer heartbeat time", 0, "u16", 0),
        (0x1018, 0, "Identity entries", 4, "u8", 1),
        (0x1018, 1, "Vendor ID", vendor_id, "u32", 1),
        (0x1018, 2, "Product code", product_code, "u32", 1),
        (0x1018, 3, "Revision number", 0x21210000, "u32", 1),
        (0x1018, 4, "Serial number", node_id, "u32", 1),
        (0x6007, 0, "Abort connection option code", 1, "i16", 0),
        (0x605A, 0, "Quick stop option code", 2, "i16", 0),
        (0x6085, 0, "Quick stop deceleration", qs_deceleration, "u32", 0),
        (0x6040, 0, "Controlword", 0, "u16", 0),
        (0x6041, 0, "Statusword", SW["SWITCH ON DISABLED"], "u16", 0),
        (0x6060, 0, "Modes of operation", 0, "i8", 0),
        (0x6061, 0, "Modes of operation display", 0, "i8", 0),
        (0x6064, 0, "Position actual value", 0, "i32", 0),
        (0x6065, 0, "Max following error", max_following, "u32", 0),
        (0x603F, 0, "Error code", 0, "u16", 0),
        (0x6098, 0, "Homing method", 7, "i8", 0),
    ]


def io_od(node_id: int, subindices=(1, 2, 3), ao: int = 0x6411, ai: int = 0x6401):
    """Object dictionary of a CiA 401 analog I/O node (16-bit analog outputs ``ao``, inputs ``ai``)."""
    n = max(subindices)
    v = [(0x1001, 0, "Error register", 0, "u8", 0), (0x1017, 0, "Producer heartbeat time", 0, "u16", 0)]
    v += [(ao, 0, "AO count", n, "u8", 1)] + [(ao, i, f"AO {i}", 0, "i16", 1) for i in range(1, n + 1)]
    v += [(ai, 0, "AI count", n, "u8", 1)] + [(ai, i, f"AI {i}", 0, "i16", 1) for i in range(1, n + 1)]
    return build_od(node_id, v + pdo_entries(node_id, ((RPDO1_COB, TPDO1_COB),)))


# ---------------------------------------------------------------------- the bus
def bus_config(interface: str, channel: str, bitrate: int) -> dict:
    """python-can's arguments for a bus (``canopen.Network.connect``): ``interface``, ``channel`` and
    ``bitrate``, and for ``udp_multicast`` (a bus that crosses processes on one host, as simulated drives
    in their own process need) a channel ``GROUP:PORT`` (IPv6: ``[GROUP]:PORT``) split into the
    multicast group and its UDP port: the group alone does not separate two buses on one host (a
    socket bound to a port receives every group joined on it), the port does."""
    out: dict = {"interface": interface, "channel": channel, "bitrate": bitrate}
    if interface != "udp_multicast":
        return out
    group, sep, port = channel.rpartition(":") if not channel.endswith("]") else ("", "", "")
    if sep and port.isdigit() and (group.startswith("[") or ":" not in group):
        if not 1024 <= int(port) <= 65535:
            raise ValueError(f"channel {channel!r}: port {port} must be from 1024 to 65535")
        out.update(channel=group.strip("[]"), port=int(port))
    else:
        out["channel"] = channel.strip("[]")
    return out
