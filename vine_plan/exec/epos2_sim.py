"""EPOS2 drives and a CiA 401 analog I/O node, simulated as canopen ``LocalNode``s.

The object dictionary (:func:`drive_od`, :func:`io_od`) holds the objects the backend
uses, with EPOS2's indices: controlword 0x6040, statusword 0x6041, modes of operation
0x6060 / display 0x6061 (EPOS2 Position Mode = −1), Position Mode Setting Value 0x2062,
position actual 0x6064, following error actual 0x20F4, max following error 0x6065,
producer heartbeat 0x1017, error register 0x1001, PDO communication and mapping records
0x1400/0x1600 and 0x1800/0x1A00. The I/O node has analog outputs 0x6411 and inputs 0x6401.

:class:`SimulatedDrives` puts five drives and the I/O node on a python-can bus (the
``virtual`` interface in tests). Each drive runs the CiA 402 state machine from its
controlword, decodes its RPDO by the mapping written to it over SDO, applies it on SYNC,
checks its following-error window (fault + EMCY 0x8611), answers with its TPDO on SYNC,
and produces heartbeats. The shared :class:`vine_plan.exec.twin.TwinPhysics` is stepped
once per SYNC, so the CANopen backend is tested on the wire protocol, frame by frame.
"""

from __future__ import annotations

import struct
import threading

import numpy as np

from vine_plan.exec.twin import TwinConfig, TwinPhysics

POSITION_MODE = -1
"""EPOS2 Position Mode (manufacturer-specific, which canopen's op_mode setter cannot select)."""
SYNC_COB = 0x80

# CiA 402 statusword patterns
SW = {
    "NOT READY TO SWITCH ON": 0x0000,
    "SWITCH ON DISABLED": 0x0040,
    "READY TO SWITCH ON": 0x0021,
    "SWITCHED ON": 0x0023,
    "OPERATION ENABLED": 0x0027,
    "QUICK STOP ACTIVE": 0x0007,
    "FAULT": 0x0008,
}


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


def _pdo_entries(node_id: int, rpdo_cob: int, tpdo_cob: int) -> list:
    v = []
    v += [(0x1400, 1, "RPDO1 COB-ID", rpdo_cob + node_id, "u32", 1), (0x1400, 2, "RPDO1 type", 1, "u8", 1)]
    v += [(0x1600, 0, "RPDO1 entries", 0, "u8", 1)] + [(0x1600, i, f"RPDO1 map {i}", 0, "u32", 1) for i in range(1, 9)]
    v += [
        (0x1800, 1, "TPDO1 COB-ID", tpdo_cob + node_id, "u32", 1),
        (0x1800, 2, "TPDO1 type", 1, "u8", 1),
        (0x1800, 3, "TPDO1 inhibit", 0, "u16", 1),
        (0x1800, 5, "TPDO1 event timer", 0, "u16", 1),
    ]
    v += [(0x1A00, 0, "TPDO1 entries", 0, "u8", 1)] + [(0x1A00, i, f"TPDO1 map {i}", 0, "u32", 1) for i in range(1, 9)]
    return v


def drive_od(node_id: int):
    """Object dictionary of an EPOS2 drive (the objects vine_plan uses)."""
    v = [
        (0x1001, 0, "Error register", 0, "u8", 0),
        (0x1017, 0, "Producer heartbeat time", 0, "u16", 0),
        (0x6040, 0, "Controlword", 0, "u16", 0),
        (0x6041, 0, "Statusword", SW["SWITCH ON DISABLED"], "u16", 0),
        (0x6060, 0, "Modes of operation", 0, "i8", 0),
        (0x6061, 0, "Modes of operation display", 0, "i8", 0),
        (0x2062, 0, "Position mode setting value", 0, "i32", 0),
        (0x6064, 0, "Position actual value", 0, "i32", 0),
        (0x20F4, 0, "Following error actual value", 0, "i16", 0),
        (0x6065, 0, "Max following error", 200_000, "u32", 0),
        (0x603F, 0, "Error code", 0, "u16", 0),
    ]
    return _od(node_id, v + _pdo_entries(node_id, 0x200, 0x180))


def io_od(node_id: int, subindices=(1, 2, 3), ao: int = 0x6411, ai: int = 0x6401):
    """Object dictionary of a CiA 401 analog I/O node (16-bit analog outputs ``ao``, inputs ``ai``)."""
    n = max(subindices)
    v = [(0x1001, 0, "Error register", 0, "u8", 0), (0x1017, 0, "Producer heartbeat time", 0, "u16", 0)]
    v += [(ao, 0, "AO count", n, "u8", 1)] + [(ao, i, f"AO {i}", 0, "i16", 1) for i in range(1, n + 1)]
    v += [(ai, 0, "AI count", n, "u8", 1)] + [(ai, i, f"AI {i}", 0, "i16", 1) for i in range(1, n + 1)]
    return _od(node_id, v + _pdo_entries(node_id, 0x200, 0x180))


def _mapping(node, base: int) -> list[tuple[int, int, int]]:
    """(index, subindex, bits) entries of a PDO mapping stored in a LocalNode."""
    n = struct.unpack("<B", node.get_data(base, 0))[0]
    out = []
    for i in range(1, n + 1):
        v = struct.unpack("<I", node.get_data(base, i))[0]
        out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
    return out


class _Drive:
    def __init__(self, node, axis: int) -> None:
        self.node = node
        self.axis = axis
        self.latched: bytes | None = None
        self.state = "SWITCH ON DISABLED"
        self.last_cw = 0
        self.alive = True

    def set(self, index, value, fmt, sub=0):
        self.node.data_store.setdefault(index, {})[sub] = struct.pack(fmt, value)

    def get(self, index, fmt, sub=0):
        return struct.unpack(fmt, self.node.get_data(index, sub))[0]


class SimulatedDrives:
    """Five EPOS2 drives and an I/O node on a python-can bus, driving the twin's physics."""

    def __init__(
        self,
        robot,
        start,
        start_counts,
        pressures_pa,
        config: TwinConfig | None = None,
        interface: str = "virtual",
        channel: str = "vine_plan",
        bitrate: int = 1_000_000,
    ) -> None:
        import canopen

        self.twin = TwinPhysics(robot, start, start_counts, pressures_pa, config)
        self.robot = robot
        spec = robot.canopen
        node_ids, io_node_id = spec.axis_node_ids, spec.io_node_id
        self.sub = dict(spec.pressure_subindex)
        self.ao, self.ai = spec.analog_output_index, spec.analog_input_index
        self.channels = list(robot.pressure)
        self.analog_per_kpa = spec.analog_counts_per_kpa
        self.net = canopen.Network()
        self.net.connect(interface=interface, channel=channel, bitrate=bitrate, receive_own_messages=False)
        self.lock = threading.Lock()
        self.drives = []
        for axis, nid in enumerate(node_ids):
            node = canopen.LocalNode(nid, drive_od(nid))
            self.net.add_node(node)
            d = _Drive(node, axis)
            d.set(0x6064, int(start_counts[axis]), "<i")
            d.set(0x2062, int(start_counts[axis]), "<i")
            d.set(0x6041, SW["SWITCH ON DISABLED"], "<H")
            node.add_write_callback(self._on_write(d))
            self.net.subscribe(0x200 + nid, self._on_rpdo(d))
            self.drives.append(d)
            node.nmt.state = "PRE-OPERATIONAL"
        self.io = canopen.LocalNode(io_node_id, io_od(io_node_id, tuple(self.sub.values()), self.ao, self.ai))
        self.net.add_node(self.io)
        self.io.nmt.state = "PRE-OPERATIONAL"
        self.io_latched: bytes | None = None
        self.net.subscribe(0x200 + io_node_id, self._on_io_rpdo)
        self.net.subscribe(SYNC_COB, self._on_sync)
        self.sync_count = 0

    # --------------------------------------------------------------- SDO side
    def _on_write(self, d: _Drive):
        def cb(index, subindex, od, data):
            if index == 0x6060:  # the drive reports the mode it accepted
                mode = struct.unpack("<b", data)[0]
                d.set(0x6061, mode, "<b")
            elif index == 0x6040:
                self._controlword(d, struct.unpack("<H", data)[0])

        return cb

    # --------------------------------------------------------------- PDO side
    def _on_rpdo(self, d: _Drive):
        def cb(can_id, data, timestamp):
            d.latched = bytes(data)  # synchronous RPDO: takes effect at the next SYNC

        return cb

    def _on_io_rpdo(self, can_id, data, timestamp):
        self.io_latched = bytes(data)

    def _decode(self, node, base, data: bytes) -> None:
        pos = 0
        for index, sub, bits in _mapping(node, base):
            n = bits // 8
            node.data_store.setdefault(index, {})[sub] = data[pos : pos + n]
            pos += n

    def _encode(self, node, base) -> bytes:
        return b"".join(node.get_data(index, sub) for index, sub, _bits in _mapping(node, base))

    def _controlword(self, d: _Drive, cw: int) -> None:
        s = d.state
        if s == "FAULT":
            if cw & 0x80 and not d.last_cw & 0x80:
                s = "SWITCH ON DISABLED"
        elif cw & 0x82 == 0x00 and s != "SWITCH ON DISABLED":  # disable voltage
            s = "SWITCH ON DISABLED"
        elif cw & 0x87 == 0x06:
            s = "READY TO SWITCH ON"
        elif cw & 0x8F == 0x07 and s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
            s = "SWITCHED ON"
        elif cw & 0x8F == 0x0F and s in ("SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE"):
            s = "OPERATION ENABLED"
        elif cw & 0x86 == 0x02 and s == "OPERATION ENABLED":
            s = "QUICK STOP ACTIVE"
        d.last_cw = cw
        d.state = s
        d.set(0x6041, SW[s], "<H")

    def _fault(self, d: _Drive, code: int) -> None:
        if d.state != "FAULT":
            d.state = "FAULT"
            d.set(0x6041, SW["FAULT"], "<H")
            d.set(0x603F, code, "<H")
            d.set(0x1001, 0x01, "<B")
            d.node.emcy.send(code, 0x01)

    def _on_sync(self, can_id, data, timestamp) -> None:
        with self.lock:
            self.sync_count += 1
            tw = self.twin
            sp = tw.setpoint_counts.copy()
            for d in self.drives:
                if d.latched is not None and d.node.nmt.state == "OPERATIONAL":
                    self._decode(d.node, 0x1600, d.latched)
                    d.latched = None
                    self._controlword(d, d.get(0x6040, "<H"))
                    if d.state == "OPERATION ENABLED" and d.get(0x6061, "<b") == POSITION_MODE:
                        sp[d.axis] = d.get(0x2062, "<i")
            if self.io_latched is not None and self.io.nmt.state == "OPERATIONAL":
                self._decode(self.io, 0x1600, self.io_latched)
                self.io_latched = None
                cmd = {
                    ch: struct.unpack("<h", self.io.get_data(self.ao, self.sub[ch]))[0] / self.analog_per_kpa * 1e3
                    for ch in self.channels
                }
                tw.pressure_cmd_pa.update(cmd)
            halted = [d.state != "OPERATION ENABLED" for d in self.drives]
            tw.halted = all(halted)
            for d in self.drives:
                if d.state != "OPERATION ENABLED":
                    sp[d.axis] = tw.encoder_counts()[d.axis]  # a disabled or stopped drive holds
            tw.command(sp)
            tw.step(0.01)
            enc = tw.encoder_counts()
            for d in self.drives:
                if tw.fault[d.axis] and d.state != "FAULT":
                    self._fault(d, 0x8611 if tw.stuck[d.axis] else 0x5113)
                err = int(sp[d.axis] - enc[d.axis])
                if abs(err) > d.get(0x6065, "<I") and d.state == "OPERATION ENABLED":
                    self._fault(d, 0x8611)
                d.set(0x6064, int(enc[d.axis]), "<i")
                d.set(0x20F4, max(-32768, min(32767, err)), "<h")
            for ch in self.channels:
                self.io.data_store.setdefault(self.ai, {})[self.sub[ch]] = struct.pack(
                    "<h", round(tw.pressure_pa[ch] / 1e3 * self.analog_per_kpa)
                )
        for d in self.drives:
            if d.node.nmt.state == "OPERATIONAL" and _mapping(d.node, 0x1A00):
                self.net.send_message(0x180 + d.node.id, self._encode(d.node, 0x1A00))
        if self.io.nmt.state == "OPERATIONAL" and _mapping(self.io, 0x1A00):
            self.net.send_message(0x180 + self.io.id, self._encode(self.io, 0x1A00))

    # --------------------------------------------------------------- drills
    def inject(self, fault: str, axis: int = 1) -> None:
        """Drill faults on the wire: a drive fault (EMCY), a stuck axis, lost heartbeats."""
        with self.lock:
            d = self.drives[axis]
            if fault == "drive-fault":
                self.twin.fault[axis] = True
                self._fault(d, 0x5113)
            elif fault == "following-error":
                self.twin.stuck[axis] = True
            elif fault == "heartbeat-loss":
                d.node.nmt.stop_heartbeat()
                d.alive = False
            else:
                raise ValueError(f"unknown fault {fault!r}")

    def clear_faults(self) -> None:
        """Undo drills (the operator fixed the cause)."""
        with self.lock:
            self.twin.stuck[:] = False
            self.twin.fault[:] = False
            for d in self.drives:
                if not d.alive:
                    d.node.nmt.start_heartbeat(d.get(0x1017, "<H"))
                    d.alive = True

    def close(self) -> None:
        """Stop heartbeats and leave the bus."""
        for d in self.drives:
            d.node.nmt.stop_heartbeat()
        self.net.disconnect()

    @property
    def true_state(self):
        """The twin's true pose."""
        return self.twin.true_state()

    def encoder_counts(self) -> np.ndarray:
        """The drives' positions."""
        with self.lock:
            return self.twin.encoder_counts()
