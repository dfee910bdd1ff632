"""CANopen backend: five CiA 402 drives and an analog I/O node over python-can.

What is vendor-specific comes from the robot's drive profile (``canopen.drive``; see
:mod:`vine_plan.exec.canopen.profile`; maxon EPOS2 by default, :mod:`vine_plan.exec.canopen.epos2`).
Two kinds of drive mode (``drive_mode``):

- a SYNC-streamed mode (``position``: EPOS2 Position Mode −1, CiA 402 cyclic synchronous
  position 8): one setpoint per SYNC period: the loop sends the five RPDOs and then the SYNC
  itself, so every SYNC applies exactly the setpoint sent for it;
  :class:`vine_plan.exec.canopen.streaming.SyncPeriods` counts the periods that got none or two.
  Between streams (bring-up, stop confirmation, fault reset) SYNC is cyclic again.
- a drive-timed mode (``ipm``: EPOS2 Interpolated Position Mode), streamed by the profile's
  :class:`~vine_plan.exec.canopen.profile.DriveTimedStream`: the motion is sent ahead into the
  drives' buffers and they interpolate on their own clock. SYNC comes from the bus's cyclic
  sender (the kernel's on SocketCAN), not from the streaming loop; it only paces feedback.

Bring-up (:mod:`vine_plan.exec.canopen.setup`) per drive: NMT pre-operational; identity,
host heartbeat supervision (0x1016), stop reactions (0x6007, 0x605A, 0x6085 in the profile's
unit) and the following-error window (0x6065), each read back; the mode's PDOs; NMT start;
CiA 402 shutdown → switch on → enable operation; with ``home_counts``, the profile's homing on
the current position sets every drive's position actual to the given counts (the state file's,
or the plan's start the operator confirmed) without motion; then the run's mode is selected and
verified on 0x6061.
Heartbeats (with their NMT state), the age of each node's last TPDO and EMCY messages are
watched. Quick stop and fault reset go by controlword; :meth:`CanopenBackend.confirm_stop`
waits for the drives to report the stop and standstill, and disables them (disable voltage)
when they do not in time.

Any python-can interface works (socketcan, pcan, kvaser, slcan, virtual). The protocol
constants are :mod:`vine_plan.exec.canopen.cia402`. For drills and tests a simulator may be
attached as ``simulated`` (:class:`Simulator`, implemented by
:class:`vine_plan.exec.sim.bus.SimulatedDrives` on the same bus); without one, nothing here
touches simulation code.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

import numpy as np

from vine_plan.errors import ExecutionError, InvalidInputError
from vine_plan.exec.backend import Backend, Feedback, StopReport
from vine_plan.exec.canopen import setup
from vine_plan.exec.canopen.cia402 import (
    ABORT_QUICK_STOP,
    CW_ENABLE,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    HEARTBEAT_COB,
    HOST_NODE_ID,
    QS_OPTION,
    STATE_AFTER,
    bus_config,
    io_od,
    nmt_state_name,
    state_of_statusword,
)
from vine_plan.exec.canopen.profile import drive_profile
from vine_plan.exec.canopen.stop import confirm_stop
from vine_plan.exec.canopen.streaming import SyncPeriods
from vine_plan.plan import MOTOR_DT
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
    """CiA 402 drives (of the robot's drive profile) and a CiA 401 I/O node on a CAN bus."""

    name = "canopen"
    feedback_delay_ticks = 2  # applied at the next SYNC, reported by TPDO at the one after
    feedback_jitter_s = 0.3  # SYNC, TPDO and the loop run on separate threads; VM stalls of 150 ms were seen
    simulator_jitter_s = 0.6
    """Added to the jitter while simulated drives share this process or host (drills, tests; python-can's
    ``virtual`` and ``udp_multicast`` buses): under load their SYNC, TPDO and heartbeat threads starve with
    the loop, a noise real drives do not have (beside the suite and busy processes: 636 ms seen)."""
    simulator_sdo_timeout_s = 2.0  # their SDO server starves with the host: CI saw over 0.6 s under load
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
        drive_mode: str | None = None,
        buffer_depth_s: float = 0.3,
        home_counts=None,
        home_from_state: bool = False,
        homing: setup.Homing | None = None,
    ) -> None:
        try:
            import canopen  # noqa: F401
        except ImportError as e:  # pragma: no cover - a core dependency
            raise InvalidInputError("the canopen backend needs canopen and python-can: pip install canopen") from e
        if not 0.15 <= buffer_depth_s <= 2.0:
            raise InvalidInputError(f"IPM buffer depth {buffer_depth_s!r} s: must be from 0.15 to 2 s")
        self.robot = robot
        try:
            self.profile = drive_profile(robot.canopen.drive)
        except InvalidInputError as e:
            raise InvalidInputError(f"{robot.source_file or robot.name}: {e}") from None
        """The drives' profile (vendor objects, modes, units, homing)."""
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.drive_mode, self.mode = self.profile.mode(drive_mode)
        self.drive_timed = self.profile.drive_timed(self.mode)
        self.buffer_depth_s = buffer_depth_s
        homing = homing or setup.Homing(home_counts, home_from_state)
        self.homing = homing
        """Where the counts come from at bring-up (homing to given counts; the state file's reference)."""
        self.home_counts = None if homing.counts is None else np.asarray(homing.counts, dtype=np.int64)
        self.home_from_state = homing.from_state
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
        self.sdo_timeout_s = 0.3  # how long an SDO answer may take [s] (canopen's; an EPOS2's take ms)
        if simulated is not None or interface in ("virtual", "udp_multicast"):  # python-can's own: on this host
            self.feedback_jitter_s = type(self).feedback_jitter_s + self.simulator_jitter_s
            self.sdo_timeout_s = self.simulator_sdo_timeout_s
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
        self._io_t = 0.0
        self._samples: list[list[int]] | None = None  # positions per TPDO while a stop is confirmed
        self._enabled = False
        self._stop_confirmed = True
        self._host_hb = None
        self._sync_cyclic = False
        self._streaming = False
        self._tick = 0
        self.sync_periods = SyncPeriods()
        """SYNC-streamed modes: SYNC periods missed and doubled by the streaming loop."""
        self.stream = self.profile.stream(self, self.mode)
        """The drive-timed stream of the mode (EPOS2 IPM), or None."""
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

        for name in ("canopen", "can"):  # their warnings are ours to report, in one line
            logging.getLogger(name).addHandler(logging.NullHandler())
        net = canopen.Network()
        try:
            net.connect(**bus_config(self.interface, self.channel, self.bitrate))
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
            node = canopen.RemoteNode(nid, self.profile.object_dictionary(nid))
            node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout_s
            self.net.add_node(node)
            self.nodes.append(node)
            node.nmt.add_heartbeat_callback(self._on_heartbeat(axis))
            node.emcy.add_callback(self._on_emcy(axis))
        self.io = canopen.RemoteNode(
            self.io_node_id, io_od(self.io_node_id, tuple(self.sub.values()), self.ao, self.ai)
        )
        self.io.sdo.RESPONSE_TIMEOUT = self.sdo_timeout_s
        self.net.add_node(self.io)
        self.io.nmt.add_heartbeat_callback(self._on_io_heartbeat)
        if HOST_NODE_ID in (*self.node_ids, self.io_node_id):
            raise ExecutionError(f"node ID {HOST_NODE_ID} is the host's heartbeat ID; give the drives other IDs")
        # the host's own heartbeat, supervised by every drive (0x1016) from here on
        self._host_hb = self.net.send_periodic(HEARTBEAT_COB + HOST_NODE_ID, bytes([0x05]), self.heartbeat_period_s)
        marks = []
        for axis, node in enumerate(self.nodes):  # nothing is written before the homing is decided
            node.nmt.state = "PRE-OPERATIONAL"
            marks.append(setup.identify(self, axis, node))
        self.counts_before_homing = [m.counts for m in marks]
        reset = setup.decide_homing(self, marks)
        counts = []
        for axis, node in enumerate(self.nodes):
            setup.configure_safety(self, axis, node)
            setup.select_mode(axis, node, self.mode)
            tpdo2 = self.stream.on_tpdo2(axis) if self.stream is not None else self._on_following_error(axis)
            self.profile.configure_mode(self, axis, node, self.mode, self._on_tpdo(axis), tpdo2)
            actual = node.sdo[0x6064].raw
            self.profile.set_setpoint(node, actual)  # start from where the motor stands
            counts.append(actual)
        t_consumer = time.monotonic()
        self.io.nmt.state = "PRE-OPERATIONAL"
        self.io.sdo[0x1017].raw = self.heartbeat_ms
        self.io.rpdo.read()
        self.io.tpdo.read()
        setup.map_pdo(self.io.rpdo[1], [(self.ao, self.sub[ch]) for ch in self.channels], 1)
        setup.map_pdo(self.io.tpdo[1], [(self.ai, self.sub[ch]) for ch in self.channels], 1, self._on_io_tpdo)
        self._counts = np.array(counts, dtype=np.int64)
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
        if reset:  # left stopped (or faulted by the lost heartbeat) by a host that died
            self._send(self._counts, CW_FAULT_RESET)
            self._wait_states("SWITCH ON DISABLED")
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
        """The profile's homing on every drive (enabled), then the run's mode again (and its setpoint)."""
        for axis, node in enumerate(self.nodes):
            self.profile.home(axis, node, int(self.home_counts[axis]))
            self.profile.set_setpoint(node, int(self.home_counts[axis]))  # streaming resumes from the homed position
            setup.select_mode(axis, node, self.mode)
        with self._lock:
            self._counts = self.home_counts.copy()
        self.home_reference = self.home_counts.copy()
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

    def _on_following_error(self, axis):
        def cb(pdo):
            with self._lock:
                self._ferr[axis] = int(pdo[0].raw)

        return cb

    def _on_tpdo(self, axis):
        def cb(pdo):
            with self._lock:
                self._status[axis] = int(pdo[0].raw)
                self._counts[axis] = int(pdo[1].raw)
                if len(pdo) > 2:  # the profile reports its following error here (EPOS2), or in TPDO2
                    self._ferr[axis] = int(pdo[2].raw)
                self._tpdo_t[axis] = time.monotonic()
                self._tpdo_n[axis] += 1
                if self._samples is not None:
                    self._samples[axis].append(int(pdo[1].raw))

        return cb

    def _on_io_tpdo(self, pdo):
        with self._lock:
            self._io_t = time.monotonic()
            for i, ch in enumerate(self.channels):
                self._pressures[ch] = pdo[i].raw / self.analog_per_kpa * KPA

    # ------------------------------------------------------------------ streaming
    def _send(self, counts, cw: int) -> None:
        """RPDO1 of every drive: the controlword (and in a SYNC-streamed mode the setpoint)."""
        for axis, node in enumerate(self.nodes):
            node.rpdo[1][0].raw = cw
            if self.stream is None:
                node.rpdo[1][1].raw = int(counts[axis])
            node.rpdo[1].transmit()

    def set_pressures(self, pressures_pa) -> None:
        """The I/O node's RPDO: pressure setpoints (synchronous, applied at the next SYNC)."""
        for i, ch in enumerate(self.channels):
            if ch in pressures_pa:
                self.io.rpdo[1][i].raw = round(pressures_pa[ch] / KPA * self.analog_per_kpa)
        self.io.rpdo[1].transmit()

    def start_motion(self, counts) -> None:
        """Before a stream of ``counts`` (n, 5): a drive-timed mode's stream starts (EPOS2 IPM: clears
        and enables every FIFO and sends the first ``buffer_depth_s`` of records); a SYNC-streamed
        mode takes SYNC over into the loop."""
        self._tick = 0
        self._streaming = True
        if self.stream is None:
            self._sync(cyclic=False)
            self.sync_periods = SyncPeriods()
            return
        self.stream.start(counts)

    def write(self, counts, pressures_pa=None) -> None:
        if self._cw == CW_ENABLE:
            self._stop_confirmed = False
        if self.stream is not None and self._streaming:
            self.stream.write(self._tick, counts, pressures_pa)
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
        """After the last setpoint of a stream: a drive-timed stream ends (EPOS2 IPM: "enable IP mode"
        cleared, the drives hold their last point); SYNC returns to the cyclic sender."""
        if self.stream is not None and self._streaming:
            self.stream.end()
        self._streaming = False
        self._sync(cyclic=True)

    def timing(self) -> dict:
        """How the stream kept time: SYNC periods (SYNC-streamed modes) or the drive-timed stream's figures."""
        out = {"drive_mode": self.drive_mode}
        if self.stream is not None:
            out.update(self.stream.timing())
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
                missed_sync_periods=0 if self.stream is not None else self.sync_periods.missed,
                extras=None if self.stream is None else self.stream.extras(),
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
        self._streaming = False
        if self.stream is not None:
            self.stream.stop()
        if self.net is not None:
            self._sync(cyclic=True)  # the drives apply the stop and keep reporting on the cyclic SYNC

    def confirm_stop(self, timeout_s: float = 1.0) -> StopReport:
        """See :func:`vine_plan.exec.canopen.stop.confirm_stop`."""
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

    @property
    def twin(self):
        """The simulated drives' twin (drills and tests), or None on a real bus."""
        return getattr(self.simulated, "twin", None)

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
