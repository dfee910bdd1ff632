"""CANopen backend: five Maxon EPOS2 drives and an analog I/O node over python-can.

Two drive modes (``drive_mode``):

- ``ipm`` (default): EPOS2 Interpolated Position Mode, PVT sub-mode. The motion's PVT points
  (:mod:`vine_plan.exec.pvt`) are sent ahead as RPDO2 records, keeping ``buffer_depth_s`` of
  motion in every drive's FIFO (:class:`vine_plan.exec.streaming.PvtFeeder`); the drives
  interpolate on their own clock, all started on one SYNC. SYNC comes from the bus's cyclic
  sender (the kernel's on SocketCAN), not from the streaming loop; it only paces feedback.
  Buffer status 0x20C4:3 and fill 0x60C4:2 come back by TPDO2 on every SYNC.
- ``position``: EPOS2 Position Mode (−1), one setpoint per SYNC period: the loop sends the
  five RPDOs and then the SYNC itself, so every SYNC applies exactly the setpoint sent for it;
  :class:`vine_plan.exec.streaming.SyncPeriods` counts the periods that got none or two.
  Between streams (bring-up, stop confirmation, fault reset) SYNC is cyclic again.

Bring-up (:mod:`vine_plan.exec.canopen_setup`) per drive: NMT pre-operational; identity,
host heartbeat supervision (0x1016), stop reactions (0x6007, 0x605A, 0x6085) and the
following-error window (0x6065), each read back; the mode's PDOs; NMT start; CiA 402
shutdown → switch on → enable operation; with ``home_counts``, homing method 35 sets every
drive's position actual to the given counts (the state file's, or the plan's start the
operator confirmed) without motion; then the run's mode is selected and verified on 0x6061.
Heartbeats (with their NMT state), the age of each node's last TPDO and EMCY messages are
watched. Quick stop and fault reset go by controlword; :meth:`CanopenBackend.confirm_stop`
waits for the drives to report the stop and standstill, and disables them (disable voltage)
when they do not in time.

Any python-can interface works (socketcan, pcan, kvaser, slcan, virtual). The protocol
constants and object dictionaries are :mod:`vine_plan.exec.cia402`. For drills and tests a
simulator may be attached as ``simulated`` (:class:`Simulator`, implemented by
:class:`vine_plan.exec.epos2_sim.SimulatedDrives` on the same bus); without one, nothing
here touches simulation code.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

import numpy as np

from vine_plan.errors import ExecutionError, InvalidInputError
from vine_plan.exec import canopen_setup as setup
from vine_plan.exec.backend import Backend, Feedback, StopReport
from vine_plan.exec.canopen_stop import confirm_stop
from vine_plan.exec.cia402 import (
    ABORT_QUICK_STOP,
    CW_ENABLE,
    CW_FAULT_RESET,
    CW_IPM_ENABLE,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    DRIVE_MODES,
    HEARTBEAT_COB,
    HOST_NODE_ID,
    IPM_MODE,
    QS_OPTION,
    STATE_AFTER,
    drive_od,
    io_od,
    nmt_state_name,
    state_of_statusword,
)
from vine_plan.exec.pvt import pvt_points
from vine_plan.exec.streaming import PvtFeeder, SyncPeriods
from vine_plan.planning.timing import MOTOR_DT
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import KPA


class Simulator(Protocol):
    """What the backend asks of a simulator attached as ``simulated`` (drills and tests only)."""

    @property
    def true_state(self):
        """The true pose."""

    def measure_tip(self):
        """A tip measurement (t [s], tip [m] (3,), membrane offset [m]), or None."""

    def inject(self, fault: str) -> None:
        """Start a drill fault on the bus."""

    def on_fault_reset(self) -> None:
        """Hook called at a fault reset: the operator has fixed the drilled causes."""

    def close(self) -> None:
        """Leave the bus."""


class CanopenBackend(Backend):
    """EPOS2 drives and a CiA 401 I/O node on a CAN bus."""

    name = "canopen"
    feedback_delay_ticks = 2  # applied at the next SYNC, reported by TPDO at the one after
    feedback_jitter_s = 0.3  # SYNC, TPDO and the loop run on separate threads; VM stalls of 150 ms were seen
    following_error_window_mm = 3.0
    """The drives' own following-error window 0x6065 [mm] (a backstop behind the executor's check)."""
    consumer_heartbeat_factor = 3
    """The drives fault/stop when the host's heartbeat is missing this many periods (0x1016)."""
    quick_stop_option = QS_OPTION
    """0x605A written to every drive (6: quick-stop ramp, stay in QUICK STOP ACTIVE)."""
    abort_connection_option = ABORT_QUICK_STOP
    """0x6007 written to every drive (3: quick stop on a lost host or NMT state change)."""

    def __init__(
        self,
        robot: RobotSpec,
        interface: str = "virtual",
        channel: str = "vine_plan",
        bitrate: int = 1_000_000,
        simulated: Simulator | None = None,
        drive_mode: str = "ipm",
        buffer_depth_s: float = 0.3,
        home_counts=None,
        home_from_state: bool = False,
    ) -> None:
        try:
            import canopen  # noqa: F401
        except ImportError as e:  # pragma: no cover - a core dependency
            raise InvalidInputError("the canopen backend needs canopen and python-can: pip install canopen") from e
        if drive_mode not in DRIVE_MODES:
            raise InvalidInputError(f"drive mode {drive_mode!r}: must be one of {', '.join(DRIVE_MODES)}")
        if not 0.15 <= buffer_depth_s <= 2.0:
            raise InvalidInputError(f"IPM buffer depth {buffer_depth_s!r} s: must be from 0.15 to 2 s")
        self.robot = robot
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.drive_mode, self.mode = drive_mode, DRIVE_MODES[drive_mode]
        self.drive_timed = self.mode == IPM_MODE
        self.buffer_depth_s = buffer_depth_s
        self.home_counts = None if home_counts is None else np.asarray(home_counts, dtype=np.int64)
        self.home_from_state = home_from_state
        self.counts_before_homing: list[int] | None = None
        """What the drives reported before homing (0 after a power cycle)."""
        spec = robot.canopen
        self.node_ids, self.io_node_id = spec.axis_node_ids, spec.io_node_id
        self.heartbeat_period_s = spec.heartbeat_ms / 1000.0
        self.heartbeat_ms = spec.heartbeat_ms
        self.analog_per_kpa = spec.analog_counts_per_kpa
        self.sub = dict(spec.pressure_subindex)
        self.ao, self.ai = spec.analog_output_index, spec.analog_input_index
        self.simulated = simulated
        self.channels = list(robot.pressure)
        self._lock = threading.Lock()
        self._counts = np.zeros(5, dtype=np.int64)
        self._status = [0] * 5
        self._hb = np.zeros(5)
        self._emcy = ["" for _ in range(5)]
        self._pressures: dict[str, float] = {}
        self._cw = CW_ENABLE
        self._nmt = ["BOOTUP"] * 5
        self._tpdo_t = np.zeros(5)
        self._ferr = np.zeros(5, dtype=np.int64)
        self._tpdo_n = np.zeros(5, dtype=np.int64)
        self._ipm_status = np.zeros(5, dtype=np.int64)
        self._ipm_fill = np.zeros(5, dtype=np.int64)
        self._io_t = 0.0
        self._samples: list[list[int]] | None = None  # positions per TPDO while a stop is confirmed
        self._enabled = False
        self._stop_confirmed = True
        self._host_hb = None
        self._sync_cyclic = False
        self._feeder: PvtFeeder | None = None
        self._tick = 0
        self._t_start = 0.0
        self.sync_periods = SyncPeriods()
        """Position mode: SYNC periods missed and doubled by the streaming loop."""
        self.ipm_stats = {"records_sent": 0, "min_fill": None, "peak_records": 0, "points": 0}
        """IPM: records and points sent, the peak the FIFO holds, the lowest fill seen while streaming."""
        self.identity: list[tuple[int, int]] = []
        """(vendor ID, product code) each drive reported in 0x1018."""
        self.net = None
        self.nodes = []
        self.io = None

    # ------------------------------------------------------------------ bring-up
    def connect(self) -> np.ndarray:
        """Bring the bus and drives up once; later calls return the measured positions."""
        import canopen

        if self.net is not None:
            with self._lock:
                return self._counts.copy()
        import logging

        logging.getLogger("canopen").addHandler(logging.NullHandler())  # its warnings are ours to report, in one line
        net = canopen.Network()
        try:
            net.connect(interface=self.interface, channel=self.channel, bitrate=self.bitrate)
        except Exception as e:  # python-can raises many types (CanError, OSError, ImportError, ValueError)
            raise InvalidInputError(
                f"cannot open CAN interface {self.interface!r} channel {self.channel!r}: {' '.join(str(e).split())}"
            ) from e
        self.net = net
        try:
            return self._bring_up(canopen)
        except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as e:
            raise ExecutionError(f"a drive does not answer on the bus (SDO): {' '.join(str(e).split())}") from e

    def _bring_up(self, canopen) -> np.ndarray:
        for axis, nid in enumerate(self.node_ids):
            node = canopen.RemoteNode(nid, drive_od(nid))
            self.net.add_node(node)
            self.nodes.append(node)
            node.nmt.add_heartbeat_callback(self._on_heartbeat(axis))
            node.emcy.add_callback(self._on_emcy(axis))
        self.io = canopen.RemoteNode(
            self.io_node_id, io_od(self.io_node_id, tuple(self.sub.values()), self.ao, self.ai)
        )
        self.net.add_node(self.io)
        self.io.nmt.add_heartbeat_callback(self._on_io_heartbeat)
        if HOST_NODE_ID in (*self.node_ids, self.io_node_id):
            raise ExecutionError(f"node ID {HOST_NODE_ID} is the host's heartbeat ID; give the drives other IDs")
        # the host's own heartbeat, supervised by every drive (0x1016) from here on
        self._host_hb = self.net.send_periodic(HEARTBEAT_COB + HOST_NODE_ID, bytes([0x05]), self.heartbeat_period_s)
        counts = []
        for axis, node in enumerate(self.nodes):
            node.nmt.state = "PRE-OPERATIONAL"
            setup.configure_safety(self, axis, node)
            setup.select_mode(axis, node, self.mode)
            setup.configure_mode(self, axis, node, self.mode, self._on_tpdo(axis), self._on_ipm_tpdo(axis))
            actual = node.sdo[0x6064].raw
            node.sdo[0x2062].raw = actual  # start from where the motor stands
            counts.append(actual)
        t_consumer = time.monotonic()
        self.io.nmt.state = "PRE-OPERATIONAL"
        self.io.sdo[0x1017].raw = self.heartbeat_ms
        self.io.rpdo.read()
        self.io.tpdo.read()
        setup.map_pdo(self.io.rpdo[1], [(self.ao, self.sub[ch]) for ch in self.channels], 1)
        setup.map_pdo(self.io.tpdo[1], [(self.ai, self.sub[ch]) for ch in self.channels], 1, self._on_io_tpdo)
        self._counts = np.array(counts, dtype=np.int64)
        self.counts_before_homing = [int(c) for c in counts]
        if self.home_counts is not None and self.home_from_state:
            setup.check_before_homing(self.robot, self.counts_before_homing, self.home_counts)
        if self.simulated is not None:
            self.simulated.true_state  # noqa: B018 - build the twin's FK Jacobian before streaming
        # a consumer supervises from the first heartbeat it receives: let every drive see one
        # of the host's (sent after its 0x1016 was written) before anything is enabled
        time.sleep(max(0.0, t_consumer + 1.5 * self.heartbeat_period_s - time.monotonic()))
        self._hb[:] = time.monotonic()
        self._tpdo_t[:] = self._io_t = time.monotonic()
        self.net.nmt.state = "OPERATIONAL"
        self.io.nmt.state = "OPERATIONAL"
        self._sync(cyclic=True)
        for cw in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
            self._send(self._counts, cw)
            self._wait_states(STATE_AFTER[cw])
        self._enabled, self._stop_confirmed = True, False
        if self.home_counts is not None:
            self._home()
        with self._lock:  # heartbeats are watched from the first streamed setpoint on
            self._hb[:] = np.maximum(self._hb, time.monotonic() - self.heartbeat_period_s)
        end = time.monotonic() + 3 * self.heartbeat_period_s + 0.5
        while any(s != "OPERATIONAL" for s in self._nmt) and time.monotonic() < end:
            time.sleep(0.005)  # the heartbeats report the NMT start
        if any(s != "OPERATIONAL" for s in self._nmt):
            raise ExecutionError(f"drives do not report NMT OPERATIONAL in their heartbeats: {self._nmt}")
        return self._counts.copy()

    def _home(self) -> None:
        """Homing method 35 on every drive (enabled), then the run's mode again (and its setpoint)."""
        for axis, node in enumerate(self.nodes):
            setup.home(axis, node, int(self.home_counts[axis]))
            node.sdo[0x2062].raw = int(self.home_counts[axis])  # position mode resumes from the homed position
            setup.select_mode(axis, node, self.mode)
        with self._lock:
            self._counts = self.home_counts.copy()
        end = time.monotonic() + 1.0  # the TPDOs report the homed positions
        while time.monotonic() < end:
            with self._lock:
                if np.array_equal(self._counts, self.home_counts):
                    break
            time.sleep(0.005)

    def _wait_states(self, state: str, timeout: float = 1.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if all(state_of_statusword(s) == state for s in self._status):
                    return
            time.sleep(0.005)
        with self._lock:
            got = [state_of_statusword(s) for s in self._status]
        raise ExecutionError(f"drives did not reach {state} within {timeout} s: {got}")

    def _sync(self, cyclic: bool) -> None:
        """SYNC from the bus's cyclic sender (``cyclic``) or from the streaming loop (position mode);
        back on the sender, its first SYNC waits a period after the loop's last (the grid continues)."""
        if cyclic and not self._sync_cyclic:
            last = self.sync_periods.t_last
            wait = MOTOR_DT if last is None else last + MOTOR_DT - time.monotonic()
            if last is not None and 0.0 < wait <= MOTOR_DT:
                time.sleep(wait)
            self.net.sync.start(MOTOR_DT)
        elif not cyclic and self._sync_cyclic:
            self.net.sync.stop()
        self._sync_cyclic = cyclic

    # ------------------------------------------------------------------ callbacks (bus thread)
    def _on_heartbeat(self, axis):
        def cb(state):
            self._hb[axis] = time.monotonic()
            self._nmt[axis] = nmt_state_name(state)

        return cb

    def _on_io_heartbeat(self, state):
        self._io_t = time.monotonic()

    def _on_emcy(self, axis):
        def cb(err):
            self._emcy[axis] = f"EMCY 0x{err.code:04X} on node {self.node_ids[axis]}"

        return cb

    def _on_tpdo(self, axis):
        def cb(pdo):
            with self._lock:
                self._status[axis] = int(pdo[0].raw)
                self._counts[axis] = int(pdo[1].raw)
                self._ferr[axis] = int(pdo[2].raw)
                self._tpdo_t[axis] = time.monotonic()
                self._tpdo_n[axis] += 1
                if self._samples is not None:
                    self._samples[axis].append(int(pdo[1].raw))

        return cb

    def _on_ipm_tpdo(self, axis):
        def cb(pdo):
            with self._lock:
                self._ipm_status[axis] = int(pdo[0].raw)
                self._ipm_fill[axis] = int(pdo[1].raw)

        return cb

    def _on_io_tpdo(self, pdo):
        with self._lock:
            self._io_t = time.monotonic()
            for i, ch in enumerate(self.channels):
                self._pressures[ch] = pdo[i].raw / self.analog_per_kpa * KPA

    # ------------------------------------------------------------------ streaming
    def _send(self, counts, cw: int) -> None:
        """RPDO1 of every drive: the controlword (and in position mode the setpoint)."""
        for axis, node in enumerate(self.nodes):
            node.rpdo[1][0].raw = cw
            if self.mode != IPM_MODE:
                node.rpdo[1][1].raw = int(counts[axis])
            node.rpdo[1].transmit()

    def set_pressures(self, pressures_pa) -> None:
        """The I/O node's RPDO: pressure setpoints (synchronous, applied at the next SYNC)."""
        for i, ch in enumerate(self.channels):
            if ch in pressures_pa:
                self.io.rpdo[1][i].raw = round(pressures_pa[ch] / KPA * self.analog_per_kpa)
        self.io.rpdo[1].transmit()

    def start_motion(self, counts) -> None:
        """Before a stream of ``counts`` (n, 5): IPM clears and enables every FIFO and sends the first
        ``buffer_depth_s`` of PVT records; position mode takes SYNC over into the loop."""
        self._tick = 0
        if self.mode != IPM_MODE:
            self._sync(cyclic=False)
            self.sync_periods = SyncPeriods()
            return
        points = pvt_points(counts, self.robot.counts_per_m, self.robot.counts_per_rev)
        self._feeder = PvtFeeder(points, self.buffer_depth_s)
        self.ipm_stats.update(points=len(points), peak_records=self._feeder.peak_records)
        for axis, node in enumerate(self.nodes):
            setup.checked(axis, node, 0x60C4, 6, 0)  # clear the FIFO (and refuse records) ...
            setup.checked(axis, node, 0x60C4, 6, 1)  # ... then take records again
        self._feed(0)

    def _feed(self, tick: int) -> None:
        f = self._feeder
        for i in f.due(tick):
            for axis, node in enumerate(self.nodes):
                node.rpdo[2][0].raw = f.points.record(i, axis)
                node.rpdo[2].transmit()
            self.ipm_stats["records_sent"] += 1

    def write(self, counts, pressures_pa=None) -> None:
        if self._cw == CW_ENABLE:
            self._stop_confirmed = False
        if self.mode == IPM_MODE and self._feeder is not None:
            if self._tick == 0:
                self._t_start = time.monotonic()
                if self._cw == CW_ENABLE:
                    self._send(counts, CW_IPM_ENABLE)  # every drive starts interpolating on the next SYNC
            # the drives' time, not the loop's: after a stall the loop catches up tick by tick, but the
            # records the drives need are those of now + the depth
            self._feed(max(self._tick, round((time.monotonic() - self._t_start) / MOTOR_DT)))
            if pressures_pa:
                self.set_pressures(pressures_pa)
            if self._tick > self._feeder.depth_ticks and not self._feeder.all_sent:  # the FIFO is primed
                with self._lock:
                    low = int(self._ipm_fill.min())
                m = self.ipm_stats["min_fill"]
                self.ipm_stats["min_fill"] = low if m is None else min(m, low)
            self._tick += 1
            return
        self._send(counts, self._cw)
        if pressures_pa:
            self.set_pressures(pressures_pa)
        if not self._sync_cyclic:
            t = time.monotonic()  # stamped as handed to the bus (its frame is on the bus no earlier)
            self.net.sync.transmit()  # right after the setpoints: this SYNC applies exactly them
            self.sync_periods.sent(t, counts)
        self._tick += 1

    def end_motion(self) -> None:
        """After the last setpoint of a stream: IPM clears "enable IP mode" (the drives hold their last
        point); position mode returns SYNC to the cyclic sender."""
        if self.mode == IPM_MODE and self._feeder is not None and self._cw == CW_ENABLE:
            self._send(self._counts, CW_ENABLE)
        self._feeder = None
        self._sync(cyclic=True)

    def timing(self) -> dict:
        """How the stream kept time: SYNC periods (position mode) or the IPM buffer (IPM)."""
        out = {"drive_mode": self.drive_mode}
        if self.mode == IPM_MODE:
            out["ipm"] = {**self.ipm_stats, "buffer_depth_ms": round(self.buffer_depth_s * 1e3)}
        else:
            out.update(self.sync_periods.summary())
        return out

    def advance(self, dt: float) -> None:
        """Real time: the drives (and in IPM the SYNC sender) keep the time."""

    def read(self) -> Feedback:
        with self._lock:
            status = [state_of_statusword(s) for s in self._status]
            fault = np.array([s == "FAULT" for s in status])
            reason = "; ".join(e for e in self._emcy if e)
            now = time.monotonic()
            return Feedback(
                self._counts.copy(),
                status,
                fault,
                reason or ("drive fault" if fault.any() else ""),
                now - self._hb,
                dict(self._pressures),
                nmt_state=list(self._nmt),
                tpdo_age_s=now - self._tpdo_t,
                io_age_s=now - self._io_t,
                drive_following_error=self._ferr.copy(),
                missed_sync_periods=0 if self.mode == IPM_MODE else self.sync_periods.missed,
                ipm_status=self._ipm_status.copy() if self.mode == IPM_MODE else None,
                ipm_fill=self._ipm_fill.copy() if self.mode == IPM_MODE else None,
                records_unsent=0 if self._feeder is None else len(self._feeder.points) - self._feeder.sent,
            )

    def measure_tip(self):
        if self.simulated is None:
            return None
        return self.simulated.measure_tip()

    def quick_stop(self) -> None:
        self._cw = CW_QUICK_STOP
        with self._lock:
            counts = self._counts.copy()
        self._send(counts, CW_QUICK_STOP)
        self._feeder = None
        if self.net is not None:
            self._sync(cyclic=True)  # the drives apply the stop and keep reporting on the cyclic SYNC

    def confirm_stop(self, timeout_s: float = 1.0) -> StopReport:
        """See :func:`vine_plan.exec.canopen_stop.confirm_stop`."""
        return confirm_stop(self, timeout_s)

    def fault_reset(self) -> None:
        if self.simulated is not None:
            self.simulated.on_fault_reset()
        with self._lock:
            counts = self._counts.copy()
            self._emcy = ["" for _ in range(5)]
        if any(s != "OPERATIONAL" for s in self._nmt):
            self.net.nmt.state = "OPERATIONAL"  # a drive that went NMT STOPPED takes PDOs again
        self._send(counts, CW_FAULT_RESET)  # FAULT, or QUICK STOP ACTIVE (bit 1 clear), -> SWITCH ON DISABLED
        self._wait_states("SWITCH ON DISABLED")
        for cw in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
            self._send(counts, cw)
            self._wait_states(STATE_AFTER[cw])
        self._cw = CW_ENABLE
        self._stop_confirmed = False
        self._hb[:] = time.monotonic()

    def inject(self, fault: str) -> None:
        if self.simulated is None:
            raise InvalidInputError("faults are injected only with --simulate-drives")
        self.simulated.inject(fault)

    def true_state(self):
        return self.simulated.true_state if self.simulated is not None else None

    def close(self) -> None:
        """Stop SYNC, go pre-operational and leave the bus; drives still enabled are stopped
        (and the stop confirmed) first, so close is safe even without :meth:`confirm_stop`."""
        if self.net is not None:
            try:
                if self._enabled and not self._stop_confirmed:
                    self.quick_stop()
                    self.confirm_stop()
                self.net.sync.stop()
                self.net.nmt.state = "PRE-OPERATIONAL"
            finally:
                if self._host_hb is not None:
                    self._host_hb.stop()
                    self._host_hb = None
                self.net.disconnect()
                self.net = None
                self._enabled = False
        if self.simulated is not None:
            self.simulated.close()
