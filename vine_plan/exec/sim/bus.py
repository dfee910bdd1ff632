"""Five CiA 402 drives (of the robot's drive profile) and a CiA 401 analog I/O node, simulated as
canopen ``LocalNode``s.

The protocol (controlwords, statuswords) is :mod:`vine_plan.exec.canopen.cia402` and the
object dictionaries the profile's (:mod:`vine_plan.exec.canopen.profile`), shared with the real
backend; one drive's own logic (CiA 402 state machine with quick-stop option codes, quick-stop
ramp at 0x6085, PDO COB-ID valid bit and transmission type, consumer heartbeat 0x1016 with the
abort-connection reaction 0x6007) is :class:`vine_plan.exec.sim.drive.SimDrive`, a vendor's own
modes a subclass of it (:data:`SIM_DRIVES`; EPOS2: :class:`vine_plan.exec.sim.epos2.Epos2SimDrive`).

:class:`SimulatedDrives` puts five drives and the I/O node on a python-can bus (the
``virtual`` interface in tests). Each drive decodes its RPDOs by the mappings written to it
over SDO, applies them on SYNC (an asynchronous RPDO2 record on arrival), checks its
following-error window 0x6065 (fault + EMCY 0x8611; EPOS2's factory window of 2000 counts
when the backend writes none), answers with its TPDOs per their transmission types, and
produces heartbeats (one at once whenever its NMT state changes, as CANopenNode does). A
watchdog thread supervises the host's heartbeat on the drives' own clock. The shared
:class:`vine_plan.exec.twin.TwinPhysics` is stepped once per SYNC, so the CANopen backend
is tested on the wire protocol, frame by frame.

EPOS2 drives speak Position Mode (−1, a setpoint 0x2062 applied at each SYNC), Interpolated
Position Mode (7: PVT records by RPDO2 into a 64-record FIFO, interpolated on the drive's
own clock of one SYNC per period, see :mod:`vine_plan.exec.sim.epos2_ipm`) and Homing Mode (6,
method 35: position actual := Home Position 0x2081 without motion); a generic CiA 402 drive
its profile's streamed mode (cyclic synchronous position, 0x607A) and homing method 37. With ``power_cycled``
every drive starts at position 0 while the twin stands at the start pose (incremental
encoders after a power cycle): each drive reports the twin's encoder counts minus its
offset (:attr:`SimDrive.offset`), which homing sets; :meth:`SimulatedDrives.encoder_counts`
is what the drives report, :meth:`SimulatedDrives.twin_counts` the twin's own counts.

Statistics of the drives' view, for the backend's tests: :meth:`SimulatedDrives.sync_periods`
puts the SYNCs received on the 10 ms grid of the first one (missed and doubled periods) and
counts, per drive and SYNC in Position Mode, the RPDO1 setpoints that arrived (none: the
drive repeats its setpoint; two or more: all but the last are lost). A bus time model
(:class:`BusTime`, a listener on the network's notifier plus the frames the simulator sends
itself) charges each CAN 2.0A frame (47 + 8·dlc) bits and worst-case stuffing at the
bitrate; :meth:`SimulatedDrives.bus_load` is the busy fraction of each SYNC period.

Attached to :class:`vine_plan.exec.canopen.backend.CanopenBackend` as ``simulated``, it also
offers the backend's simulator hooks: :attr:`true_state`, :meth:`measure_tip`,
:meth:`inject`, :meth:`on_fault_reset` and :meth:`close`.
"""

from __future__ import annotations

import itertools
import struct
import threading
import time
from collections import Counter, deque

import can
import numpy as np

from vine_plan.exec.canopen.cia402 import (
    EMCY_DRIVE_FAULT,
    EMCY_FOLLOWING_ERROR,
    HEARTBEAT_COB,
    RPDO1_COB,
    RPDO2_COB,
    SW,
    SYNC_COB,
    bus_config,
    io_od,
)
from vine_plan.exec.canopen.profile import drive_profile
from vine_plan.exec.sim.drive import SimDrive
from vine_plan.exec.sim.epos2 import Epos2SimDrive
from vine_plan.exec.twin import TwinConfig, TwinPhysics
from vine_plan.plan import MOTOR_DT
from vine_plan.units import KPA

SIM_DRIVES: dict[str, type[SimDrive]] = {"epos2": Epos2SimDrive}
"""Drive profile name → its simulated drive; a profile not named here gets the generic CiA 402 one."""
DRILLS = ("drive-fault", "following-error", "heartbeat-loss", "nmt-stop", "stale-tpdo", "pressure-stuck")
"""Faults :meth:`SimulatedDrives.inject` knows."""

_NMT_BYTE = {"OPERATIONAL": 0x05, "STOPPED": 0x04, "PRE-OPERATIONAL": 0x7F, "INITIALISING": 0x00}
SYNC_LOG = 360_000
"""SYNCs kept for :meth:`SimulatedDrives.sync_periods` and :meth:`SimulatedDrives.bus_load` (an hour)."""
_FRAME_BITS = tuple(47 + 8 * n + (34 + 8 * n - 1) // 4 for n in range(9))
"""Bits on the wire of a CAN 2.0A data frame with n data bytes, worst-case bit stuffing included."""


class BusTime(can.Listener):
    """Bus occupancy per SYNC period: every frame seen (and every frame the simulator sends) is
    charged its bits at the bitrate; :meth:`sync` closes a period. Cheap: one add per frame.

    The simulator's own frames are counted at ``bus.send``; an interface whose periodic sends
    bypass it (socketcan's broadcast manager) leaves the drives' heartbeats uncounted.
    """

    def __init__(self, bitrate: int) -> None:
        self.bitrate = bitrate
        self._lock = threading.Lock()
        self._bits = self._frames = 0
        self._t: float | None = None
        self.periods: deque = deque(maxlen=SYNC_LOG)
        """Closed periods: (start [monotonic s], length [s], bits, frames)."""

    def on_message_received(self, msg: can.Message) -> None:
        """A frame another node sent."""
        self.frame(0 if msg.is_remote_frame else len(msg.data))

    def frame(self, dlc: int) -> None:
        """Charge one frame of ``dlc`` data bytes to the current period."""
        with self._lock:
            self._bits += _FRAME_BITS[min(dlc, 8)]
            self._frames += 1

    def sync(self, t: float) -> None:
        """A SYNC at monotonic time ``t``: the period since the previous one is closed."""
        with self._lock:
            if self._t is not None:
                self.periods.append((self._t, t - self._t, self._bits, self._frames))
            self._t, self._bits, self._frames = t, 0, 0

    def load(self, since: float | None = None, until: float | None = None) -> dict:
        """Busy time of each closed period (begun in [since, until)) over its length (at least one motor
        period): max, mean."""
        with self._lock:
            ps = [p for p in self.periods if (since is None or p[0] >= since) and (until is None or p[0] < until)]
        if not ps:
            return {"max": 0.0, "mean": 0.0, "periods": 0, "frames": 0}
        f = [bits / self.bitrate / max(dt, MOTOR_DT) for _t, dt, bits, _n in ps]
        return {"max": max(f), "mean": sum(f) / len(f), "periods": len(f), "frames": sum(p[3] for p in ps)}


def _mapping(node, base: int) -> list[tuple[int, int, int]]:
    """(index, subindex, bits) entries of a PDO mapping stored in a LocalNode."""
    n = struct.unpack("<B", node.get_data(base, 0))[0]
    out = []
    for i in range(1, n + 1):
        v = struct.unpack("<I", node.get_data(base, i))[0]
        out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
    return out


class SimulatedDrives:
    """Five drives (of the robot's profile) and an I/O node on a python-can bus, driving the twin's physics."""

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
        power_cycled: bool = False,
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
        self.net.connect(**bus_config(interface, channel, bitrate), receive_own_messages=False)
        self.bus_time = BusTime(bitrate)
        """Bus occupancy per SYNC period (see :meth:`bus_load`)."""
        self.net.notifier.add_listener(self.bus_time)
        send = self.net.bus.send  # the simulator's own frames (PDOs, SDO answers, EMCYs, heartbeats)

        def counted(msg, timeout=None):
            self.bus_time.frame(0 if msg.is_remote_frame else len(msg.data))
            return send(msg, timeout)

        self.net.bus.send = counted
        self.clock = time.monotonic
        """The drives' clock of SYNC reception [s] (statistics, TPDO event timers); a test may replace it."""
        self._syncs: deque = deque(maxlen=SYNC_LOG)
        """Per SYNC received: (monotonic time, per drive the RPDO1 setpoints since the last one or −1)."""
        self.lock = threading.RLock()
        self.drives: list[SimDrive] = []
        self.hb_seen: dict[int, float] = {}
        """Producer node id → monotonic time of its last heartbeat (as the drives' consumers see it)."""
        self._hb_subscribed: set[int] = set()
        profile = drive_profile(spec.drive)
        drive_cls = SIM_DRIVES.get(profile.name, SimDrive)
        for axis, nid in enumerate(node_ids):
            node = canopen.LocalNode(nid, profile.object_dictionary(nid))
            self.net.add_node(node)
            d = drive_cls(node, axis, profile, robot.counts_per_rev)
            d.lag_s = self.twin.cfg.lag_s
            self._power_on(d, int(start_counts[axis]), int(start_counts[axis]) if power_cycled else 0)
            node.add_write_callback(self._on_write(d))
            self.net.subscribe(RPDO1_COB + nid, self._on_rpdo(d, 1))
            self.net.subscribe(RPDO2_COB + nid, self._on_rpdo(d, 2))
            self.drives.append(d)
            node.nmt.state = "PRE-OPERATIONAL"
        self.io = canopen.LocalNode(io_node_id, io_od(io_node_id, tuple(self.sub.values()), self.ao, self.ai))
        self.net.add_node(self.io)
        self.io.nmt.state = "PRE-OPERATIONAL"
        self.io_latched: bytes | None = None
        self.io_violations: list[str] = []
        self.pressure_stuck = False
        self._nmt_seen = {n.id: n.nmt.state for n in self._nodes()}
        self.net.subscribe(0x000, self._on_nmt)
        self.net.subscribe(RPDO1_COB + io_node_id, self._on_io_rpdo)
        self.net.subscribe(SYNC_COB, self._on_sync)
        self.sync_count = 0
        self._last_sync: float | None = None
        """Monotonic time of the last SYNC (or of the last period the drives ran on their own clock)."""
        self.history: deque = deque(maxlen=5000)
        """Per SYNC: (sync count, positions (5,), drive states, demands (5,)), in drive coordinates."""
        self._stop = threading.Event()
        self._watch = threading.Thread(target=self._watchdog, name="epos2-sim-watchdog", daemon=True)
        self._watch.start()

    def _nodes(self):
        return [d.node for d in self.drives] + [self.io]

    @staticmethod
    def _power_on(d: SimDrive, enc: int, offset: int) -> None:
        """A drive as it powers up with the motor at the twin's encoder count ``enc``: position actual and
        setpoint ``enc − offset``, SWITCH ON DISABLED."""
        d.offset = offset
        d.set(0x6064, enc - offset, "<i")
        d.set(d.profile.setpoint_index, enc - offset, "<i")
        d.set(0x6041, SW["SWITCH ON DISABLED"], "<H")
        d.publish()

    def power_cycle(self) -> None:
        """Every node loses power and comes back (a drill while no host is on the bus): the object
        dictionaries at their defaults (no heartbeat supervision 0x1016, no home position, PDOs as
        shipped), SWITCH ON DISABLED, a boot-up message and PRE-OPERATIONAL, and every position actual 0
        wherever the motor stands (incremental encoders). The twin keeps its truth: the membrane did not move."""
        with self.lock:
            enc = self.twin.encoder_counts()
            for node in self._nodes():
                node.nmt.stop_heartbeat()
                node.data_store.clear()
            for d in self.drives:
                lag = d.lag_s
                type(d).__init__(d, d.node, d.axis, d.profile, d.counts_per_rev)  # the drive's own state, as shipped
                d.lag_s = lag
                self._power_on(d, int(enc[d.axis]), int(enc[d.axis]))
            self.io_latched, self.pressure_stuck = None, False
            self.hb_seen.clear()
            for node in self._nodes():
                node.nmt.state = "PRE-OPERATIONAL"
                self._nmt_seen[node.id] = node.nmt.state
                self.net.send_message(HEARTBEAT_COB + node.id, bytes([_NMT_BYTE["INITIALISING"]]))  # boot-up

    # --------------------------------------------------------------- SDO and NMT side
    def _on_write(self, d: SimDrive):
        def cb(index, subindex, od, data):
            with self.lock:
                d.written(index, subindex, bytes(data))
                if index == 0x1016 and subindex:
                    node = (struct.unpack("<I", data)[0] >> 16) & 0x7F
                    if node and node not in self._hb_subscribed:
                        self._hb_subscribed.add(node)
                        self.net.subscribe(HEARTBEAT_COB + node, self._on_heartbeat)

        return cb

    def _on_heartbeat(self, can_id, data, timestamp) -> None:
        self.hb_seen[can_id - HEARTBEAT_COB] = time.monotonic()

    def _on_nmt(self, can_id, data, timestamp) -> None:
        """After the nodes applied an NMT command: heartbeat at once on a change; a drive that
        left OPERATIONAL reacts per 0x6007."""
        with self.lock:
            self._nmt_changed()

    def _nmt_changed(self) -> None:
        for node in self._nodes():
            state = node.nmt.state
            if state == self._nmt_seen.get(node.id):
                continue
            self._nmt_seen[node.id] = state
            d = next((d for d in self.drives if d.node is node), None)
            if d is None or d.alive:
                self.net.send_message(HEARTBEAT_COB + node.id, bytes([_NMT_BYTE.get(state, 0)]))
            if d is not None and state != "OPERATIONAL":
                d.abort_connection(f"NMT state {state}")

    def _watchdog(self) -> None:
        while not self._stop.wait(0.01):
            with self.lock:
                now = time.monotonic()
                for d in self.drives:
                    d.supervise(self.hb_seen, now)
                self._free_run(now)

    # --------------------------------------------------------------- PDO side
    def _on_rpdo(self, d: SimDrive, n: int):
        def cb(can_id, data, timestamp):
            with self.lock:
                if d.receive_rpdo(can_id, bytes(data), n):
                    self._apply(d, n, bytes(data))

        return cb

    def _apply(self, d: SimDrive, n: int, data: bytes) -> None:
        """RPDO n's frame into the drive's objects, each write with its reaction (controlword, record)."""
        pos = 0
        for index, sub, bits in _mapping(d.node, 0x1600 + n - 1):
            k = bits // 8
            d.node.data_store.setdefault(index, {})[sub] = data[pos : pos + k]
            d.written(index, sub, data[pos : pos + k])
            pos += k

    def _on_io_rpdo(self, can_id, data, timestamp):
        with self.lock:
            cob = struct.unpack("<I", self.io.get_data(0x1400, 1))[0]
            ttype = struct.unpack("<B", self.io.get_data(0x1400, 2))[0]
            if cob & 0x80000000 or (cob & 0x7FF) != can_id or self.io.nmt.state != "OPERATIONAL":
                return
            if ttype > 240:  # no fault state on an I/O node: the setpoint is refused, and said so
                self.io_violations.append(f"I/O RPDO1 transmission type {ttype} is not synchronous")
                return
            self.io_latched = bytes(data)

    def _decode(self, node, base, data: bytes) -> None:
        pos = 0
        for index, sub, bits in _mapping(node, base):
            n = bits // 8
            node.data_store.setdefault(index, {})[sub] = data[pos : pos + n]
            pos += n

    def _encode(self, node, base) -> bytes:
        return b"".join(node.get_data(index, sub) for index, sub, _bits in _mapping(node, base))

    def _on_sync(self, can_id, data, timestamp) -> None:
        with self.lock:
            now = self.clock()
            # when the frame was on the bus (python-can stamps it with the wall clock), not when this
            # thread got to it: a backlog of this simulator's own is not a timing fault of the host
            lag = min(max(0.0, time.time() - timestamp), 1.0) if timestamp and self.clock is time.monotonic else 0.0
            on_bus = now - lag
            self.bus_time.sync(now)
            self._syncs.append((on_bus, tuple(d.setpoints_received() for d in self.drives)))
            self.sync_count += 1
            self._last_sync = time.monotonic()
            out = self._period(now)
        for cob, payload in out:
            self.net.send_message(cob, payload)

    def _free_run(self, now: float) -> None:
        """The host is gone (its heartbeat timed out) and sends no SYNC: the drives keep their own clock
        (a quick-stop ramp, an interpolation runs on), one motor period at a time, with nobody to answer."""
        if self._last_sync is None or not any(d.hb_timed_out for d in self.drives):
            return
        while now - self._last_sync > 3 * MOTOR_DT:
            self._period(now)
            self._last_sync += MOTOR_DT

    def _period(self, now: float) -> list[tuple[int, bytes]]:
        """One motor period of every drive and of the twin; the TPDOs due (COB-ID, payload)."""
        out = []
        tw = self.twin
        enc = tw.encoder_counts()
        sp = tw.setpoint_counts.copy()
        demand = np.zeros(5, np.int64)
        for d in self.drives:
            for n in (1, 2):
                if d.latched[n] is not None and d.node.nmt.state == "OPERATIONAL":
                    self._apply(d, n, d.latched[n])
                d.latched[n] = None
            demand[d.axis] = d.setpoint(d.commanded(), int(enc[d.axis]) - d.offset, MOTOR_DT)
            sp[d.axis] = demand[d.axis] + d.offset
        if self.io_latched is not None and self.io.nmt.state == "OPERATIONAL":
            self._decode(self.io, 0x1600, self.io_latched)
            if not self.pressure_stuck:
                tw.pressure_cmd_pa.update(
                    {
                        ch: struct.unpack("<h", self.io.get_data(self.ao, self.sub[ch]))[0] / self.analog_per_kpa * KPA
                        for ch in self.channels
                    }
                )
        self.io_latched = None
        tw.halted = False  # every drive controls its own setpoint (hold, ramp or follow)
        tw.command(sp)
        tw.step(MOTOR_DT)  # one SYNC period
        enc = tw.encoder_counts()
        for d in self.drives:
            if tw.fault[d.axis] and d.state != "FAULT":
                d.fault(EMCY_FOLLOWING_ERROR if tw.stuck[d.axis] else EMCY_DRIVE_FAULT)
            err = int(sp[d.axis] - enc[d.axis])
            if abs(err) > d.get(0x6065, "<I") and d.state in ("OPERATION ENABLED", "QUICK STOP ACTIVE"):
                d.fault(EMCY_FOLLOWING_ERROR)
            d.measured(int(enc[d.axis]) - d.offset, MOTOR_DT)
            d.report_following_error(err)
        offsets = np.array([d.offset for d in self.drives], np.int64)
        states = tuple(d.state for d in self.drives)
        self.history.append((self.sync_count, enc - offsets, states, demand))
        for ch in self.channels:
            self.io.data_store.setdefault(self.ai, {})[self.sub[ch]] = struct.pack(
                "<h", round(tw.pressure_pa[ch] / KPA * self.analog_per_kpa)
            )
        for d in self.drives:
            for n in (1, 2):
                cob = d.tpdo_cob(self.sync_count, now, n)
                if cob is not None and _mapping(d.node, 0x1A00 + n - 1):
                    out.append((cob, self._encode(d.node, 0x1A00 + n - 1)))
        io_cob = struct.unpack("<I", self.io.get_data(0x1800, 1))[0]
        if self.io.nmt.state == "OPERATIONAL" and not io_cob & 0x80000000 and _mapping(self.io, 0x1A00):
            out.append((io_cob & 0x7FF, self._encode(self.io, 0x1A00)))
        return out

    # --------------------------------------------------------------- drills
    def inject(self, fault: str, axis: int = 1) -> None:
        """Drill faults on the wire (see :data:`DRILLS`); drive drills act on ``axis`` (default w1)."""
        with self.lock:
            d = self.drives[axis]
            if fault == "drive-fault":
                self.twin.fault[axis] = True
                d.fault(EMCY_DRIVE_FAULT)
            elif fault == "following-error":
                self.twin.stuck[axis] = True
            elif fault == "heartbeat-loss":
                d.node.nmt.stop_heartbeat()
                d.alive = False
            elif fault == "nmt-stop":  # as if an NMT stop reached this drive: no PDOs, heartbeat says STOPPED
                d.node.nmt.state = "STOPPED"
                self._nmt_changed()
            elif fault == "stale-tpdo":
                d.tpdo_mute = True
            elif fault == "pressure-stuck":  # the regulators hold the pressure they have and ignore setpoints
                self.pressure_stuck = True
                self.twin.pressure_cmd_pa.update(self.twin.pressure_pa)
            else:
                raise ValueError(f"unknown fault {fault!r}; known: {', '.join(DRILLS)}")

    def on_fault_reset(self) -> None:
        """The backend's fault-reset hook: undo the drills (the operator fixed the cause; NMT is the backend's)."""
        with self.lock:
            self.twin.stuck[:] = False
            self.twin.fault[:] = False
            self.pressure_stuck = False
            for d in self.drives:
                d.tpdo_mute = False
                if not d.alive:
                    d.node.nmt.start_heartbeat(d.get(0x1017, "<H"))
                    d.alive = True

    def close(self) -> None:
        """Stop the watchdog and heartbeats and leave the bus."""
        self._stop.set()
        self._watch.join(timeout=1.0)
        for node in self._nodes():
            node.nmt.stop_heartbeat()
        self.net.disconnect()

    def states(self) -> list[str]:
        """CiA 402 state of each drive."""
        with self.lock:
            return [d.state for d in self.drives]

    @property
    def true_state(self):
        """The twin's true pose."""
        return self.twin.true_state()

    def measure_tip(self):
        """The twin's latest tracker sample (see :meth:`TwinPhysics.tracker`)."""
        with self.lock:
            return self.twin.tracker()

    def encoder_counts(self) -> np.ndarray:
        """The drives' positions (what they report on 0x6064: the twin's counts minus each offset)."""
        with self.lock:
            return self.twin.encoder_counts() - np.array([d.offset for d in self.drives], np.int64)

    def twin_counts(self) -> np.ndarray:
        """The twin's own encoder counts (the physical motor positions, whatever the drives were homed to)."""
        with self.lock:
            return self.twin.encoder_counts()

    def sync_periods(self, since: float | None = None, until: float | None = None) -> dict:
        """The SYNCs received in monotonic time [``since``, ``until``) (all by default), on the 10 ms
        grid of the first one (bin = round((t − t₀)/period)): ``missed`` bins without a SYNC between the
        first and the last, ``doubled`` bins with two or more, ``setpoints_missing`` /
        ``setpoints_overwritten`` (drive, SYNC) pairs in Position Mode, OPERATION ENABLED, with no / two
        or more new RPDO1 setpoints (the drives' view: a SYNC after the host's last setpoint, drives still
        enabled, is a missing one), ``syncs`` the count and ``longest_gap_s`` the longest time between two."""
        with self.lock:
            log = [e for e in self._syncs if (since is None or e[0] >= since) and (until is None or e[0] < until)]
        out = {"missed": 0, "doubled": 0, "setpoints_missing": 0, "setpoints_overwritten": 0, "syncs": len(log)}
        out["longest_gap_s"] = max((b[0] - a[0] for a, b in itertools.pairwise(log)), default=0.0)
        if not log:
            return out
        t0 = log[0][0]
        bins = Counter(round((t - t0) / MOTOR_DT) for t, _ in log)
        out["missed"] = max(bins) + 1 - len(bins)
        out["doubled"] = sum(1 for c in bins.values() if c >= 2)
        out["setpoints_missing"] = sum(1 for _t, ns in log for n in ns if n == 0)
        out["setpoints_overwritten"] = sum(1 for _t, ns in log for n in ns if n >= 2)
        return out

    def bus_load(self, since: float | None = None, until: float | None = None) -> dict:
        """Bus occupancy of the SYNC periods begun in [``since``, ``until``): ``max`` and ``mean`` busy
        fraction of a period (frame bits at the bitrate over the time between the two SYNCs, at least
        one motor period), ``periods`` and ``frames`` counted (see :class:`BusTime`)."""
        return self.bus_time.load(since, until)
