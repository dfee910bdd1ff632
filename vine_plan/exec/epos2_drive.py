"""One simulated EPOS2 drive: CiA 402 state machine, quick-stop ramp, PDO contract, heartbeat consumer,
Interpolated Position Mode and homing.

:class:`SimDrive` wraps a canopen ``LocalNode`` (its object dictionary is
:func:`vine_plan.exec.cia402.drive_od`) and holds what the drive decides on its own:

- the CiA 402 state machine from the controlword, with the quick-stop option code 0x605A
  (0-4: stop, then SWITCH ON DISABLED; 5-8: stop and stay in QUICK STOP ACTIVE, from which
  only 'enable operation' returns to OPERATION ENABLED);
- the quick stop itself: a ramp at the quick-stop deceleration 0x6085 (rpm/s of the motor
  shaft, the EPOS2's unit, turned into counts/s² by the drive's encoder resolution) from the
  velocity the motor had, not a stop within one period;
- the PDO contract of CiA 301: an RPDO or TPDO whose COB-ID (0x1400:1 / 0x1800:1) has the
  invalid bit 31 set is neither received nor sent; an RPDO is applied at the next SYNC when
  its transmission type (0x1400:2) is synchronous (0-240). An asynchronous RPDO (254/255)
  would apply each setpoint on arrival, off the SYNC grid: the backend's interpolation
  contract is broken, so the drive faults with EMCY 0x6320 (parameter error) instead of
  accepting it silently; reserved types (241-253) fault the same way;
- the consumer heartbeat 0x1016 (producer node, time [ms]): supervised from the first
  heartbeat received; a timeout sends EMCY 0x8130 and reacts per the abort-connection option
  code 0x6007 (1 fault, 2 disable voltage, 3 quick stop), as does the NMT state leaving
  OPERATIONAL while enabled (CiA 402 lists "NMT stopped" among the abort-connection events).
  Enabling operation while no producer is supervised faults with EMCY 0x6320: a drive that
  would keep moving after its host died is treated as mis-configured (a contract of these
  simulated drives; a real EPOS2 would just not supervise);
- RPDO2 (0x1401/0x1601) carries PVT records (0x20C1) for Interpolated Position Mode, under
  the same COB-ID and NMT rules as RPDO1: asynchronous (254/255), each frame enters the FIFO
  on arrival; synchronous (0-240), as CiA 301 has it, the frame is latched and only the last
  one received before a SYNC is applied at that SYNC (a backend that configures it so loses
  records, and fails by the consequences); reserved types fault like RPDO1's. TPDO2
  (0x1801/0x1A01) is sent on SYNC by the same rules as TPDO1;
- Interpolated Position Mode (7, PVT sub-mode 0x60C0 = −1), interpolated by
  :class:`vine_plan.exec.epos2_ipm.PvtBuffer` while OPERATION ENABLED with controlword bit 4
  set: its rising edge starts the motion (another sub-mode faults with EMCY 0x6320, fewer
  than two records is an underflow), clearing it holds the demand; underflow (EMCY 0x8A80) and
  overflow (EMCY 0x8A81) are faults; a quick stop ramps as in Position Mode and clears the
  FIFO, a fault reset clears the FIFO and the errors. Statusword bit 12 while interpolating,
  bit 10 once the last record (time 0) is reached; 0x60C4:2 and 0x20C4:3 kept up to date;
- Homing Mode (6), method 35 only (another faults with EMCY 0x6320): the rising edge of bit 4
  makes the position actual 0x6064 the Home Position 0x2081 at once, without motion
  (statusword bits 12 and 10: homing attained, target reached); in mode 6 the motor holds;
- an encoder offset (:attr:`SimDrive.offset`): every position the drive reports or is given
  (0x6064, 0x2062, PVT records, the quick-stop ramp) is in its own coordinates, the twin's
  encoder counts minus the offset (a power cycle zeroes incremental encoders; homing moves it).
"""

from __future__ import annotations

import math
import struct
import time

from vine_plan.exec.cia402 import (
    EMCY_HEARTBEAT,
    EMCY_IPM_OVERFLOW,
    EMCY_IPM_UNDERFLOW,
    EMCY_PARAMETER,
    HOMING_ACTUAL_POSITION,
    HOMING_MODE,
    IPM_BUFFER_RECORDS,
    IPM_MIN_RECORDS,
    IPM_MODE,
    IPM_SUBMODE_PVT,
    POSITION_MODE,
    QS_STAYS,
    SW,
    SW_IP_MODE_ACTIVE,
    SW_TARGET_REACHED,
)
from vine_plan.exec.epos2_ipm import PvtBuffer
from vine_plan.exec.pvt import rpm_to_counts_s
from vine_plan.planning.timing import MOTOR_DT


class SimDrive:
    """A simulated EPOS2 drive's own logic around its ``LocalNode``."""

    def __init__(self, node, axis: int, counts_per_rev: float = 1.0) -> None:
        self.node = node
        self.axis = axis
        self.latched: dict[int, bytes | None] = {1: None, 2: None}
        """RPDO n → the synchronous frame waiting for the next SYNC."""
        self.offset = 0
        """Encoder offset: the drive's position = the twin's encoder counts − offset [counts]."""
        self.ipm = PvtBuffer(counts_per_rev)
        """The PVT FIFO and interpolator of Interpolated Position Mode."""
        self.homed = False
        """Homing attained (method 35 done) since the last homing start."""
        self.rpdo1_new = 0
        """RPDO1 frames received since the last SYNC while OPERATION ENABLED in Position Mode."""
        self.state = "SWITCH ON DISABLED"
        self.last_cw = 0
        self.alive = True
        """Heartbeat producer running (drill ``heartbeat-loss`` stops it)."""
        self.tpdo_mute = False
        """Drill ``stale-tpdo``: heartbeats go on, TPDOs stop."""
        self.vel = 0.0
        """Motor velocity over the last SYNC period [counts/s]."""
        self.prev_enc: float | None = None
        self.qs_pos: float | None = None
        self.qs_vel = 0.0
        self.lag_s = 0.0
        """Tracking time constant of the motor (the twin's) [s]."""
        self.demand: float | None = None
        """Position demand of the last period [counts]."""
        self.demand_vel = 0.0
        """Velocity of the position demand [counts/s]."""
        self.hb_timed_out = False
        self.violations: list[str] = []
        """Why the drive refused its configuration (contract faults), for tests and drills."""
        self.rpdos_dropped = 0
        """RPDOs not received (invalid COB-ID or a COB-ID not configured)."""
        self.tpdo_last_t = {1: 0.0, 2: 0.0}
        self.fault_code = 0

    # ------------------------------------------------------------ object dictionary
    def set(self, index, value, fmt, sub=0):
        """Store ``value`` (struct format ``fmt``) in the object dictionary."""
        self.node.data_store.setdefault(index, {})[sub] = struct.pack(fmt, value)

    def get(self, index, fmt, sub=0):
        """Read an object (struct format ``fmt``)."""
        return struct.unpack(fmt, self.node.get_data(index, sub))[0]

    @property
    def records_dropped(self) -> int:
        """PVT records refused (FIFO disabled by 0x60C4:6 = 0, or overflowing)."""
        return self.ipm.records_dropped

    @property
    def mode(self) -> int:
        """Modes of operation display 0x6061."""
        return self.get(0x6061, "<b")

    def publish(self) -> None:
        """Statusword 0x6041 (state, plus the mode's bits 10 and 12), buffer fill 0x60C4:2, status 0x20C4:3."""
        sw = SW[self.state]
        if self.state == "OPERATION ENABLED":
            mode = self.mode
            if mode == HOMING_MODE and self.homed:
                sw |= SW_IP_MODE_ACTIVE | SW_TARGET_REACHED  # homing attained, target reached
            elif mode == IPM_MODE:
                sw |= (SW_IP_MODE_ACTIVE if self.ipm.active else 0) | (SW_TARGET_REACHED if self.ipm.reached else 0)
        self.set(0x6041, sw, "<H")
        self.set(0x60C4, len(self.ipm), "<I", 2)
        self.set(0x20C4, self.ipm.status(self.get(0x20C4, "<H", 1), self.get(0x20C4, "<H", 2)), "<H", 3)

    def written(self, index: int, sub: int, data: bytes) -> None:
        """An object was written (by SDO, or by an RPDO when it is applied): the drive's reaction."""
        if index == 0x6060:  # the drive reports the mode it accepted
            mode = struct.unpack("<b", data)[0]
            self.set(0x6061, mode, "<b")
            if mode != IPM_MODE:
                self.ipm.active = False
            self.publish()
        elif index == 0x6040:
            self.controlword(struct.unpack("<H", data)[0])
        elif index == 0x20C1:
            self.push_record(struct.unpack("<Q", data)[0])
        elif index == 0x60C4 and sub == 6 and data[0] in (0, 1):
            self.ipm.set_enabled(data[0] == 1)
            self.publish()

    def push_record(self, value: int) -> None:
        """A PVT record for the FIFO (overflow: EMCY 0x8A81 and fault)."""
        if not self.ipm.push(value):
            self.fault(EMCY_IPM_OVERFLOW, f"PVT record into a full FIFO ({IPM_BUFFER_RECORDS} records)")
        self.publish()

    @property
    def qs_option(self) -> int:
        """Quick-stop option code 0x605A."""
        return self.get(0x605A, "<h")

    def consumer(self) -> tuple[int, float] | None:
        """(producer node id, consumer time [s]) from 0x1016:1, or None when not supervising."""
        v = self.get(0x1016, "<I", 1)
        node, ms = (v >> 16) & 0x7F, v & 0xFFFF
        return (node, ms / 1000.0) if node and ms else None

    # ------------------------------------------------------------ faults
    def fault(self, code: int, why: str = "") -> bool:
        """Go to FAULT with an EMCY (once); True when the state changed."""
        if why:
            self.violations.append(why)
        if self.state == "FAULT":
            return False
        self._enter("FAULT")
        self.fault_code = code
        self.set(0x603F, code, "<H")
        self.set(0x1001, 0x01, "<B")
        self.node.emcy.send(code, 0x01)
        return True

    def _enter(self, s: str) -> None:
        if s != "OPERATION ENABLED":
            self.ipm.active = self.ipm.reached = False
        if s == "QUICK STOP ACTIVE" and self.state != s:
            self.ipm.clear()
            # the ramp starts at the motor's own velocity (not a demand that jumped after a stalled
            # host), from where a first-order-lag follower at that velocity has its demand
            self.qs_vel = self.vel
            a = 1.0 - math.exp(-MOTOR_DT / self.lag_s) if self.lag_s > 0 else 1.0
            self.qs_pos = float(self.get(0x6064, "<i")) + self.vel * MOTOR_DT * (1.0 / a - 1.0)
        self.state = s
        self.publish()

    # ------------------------------------------------------------ CiA 402 state machine
    def controlword(self, cw: int) -> None:
        """Apply a controlword (CiA 402 transitions; fault reset on the rising edge of bit 7)."""
        s, last = self.state, self.last_cw
        self.last_cw = cw
        if s == "FAULT":
            if cw & 0x80 and not last & 0x80:
                self.ipm.reset()
                self._enter("SWITCH ON DISABLED")
            return
        enabled = ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE")
        if cw & 0x02 == 0:  # disable voltage (transitions 7, 9, 10, 12)
            if s in enabled:
                self._enter("SWITCH ON DISABLED")
        elif cw & 0x04 == 0:  # quick stop (transitions 7, 10, 11)
            if s in ("READY TO SWITCH ON", "SWITCHED ON"):
                self._enter("SWITCH ON DISABLED")
            elif s == "OPERATION ENABLED":
                self._enter("QUICK STOP ACTIVE")
        elif cw & 0x8F == 0x06:  # shutdown (transitions 2, 6, 8)
            if s in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
                self._enter("READY TO SWITCH ON")
        elif cw & 0x8F == 0x07:  # switch on / disable operation (3, 5)
            if s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
                self._enter("SWITCHED ON")
        elif cw & 0x8F == 0x0F:  # enable operation (4, 16)
            if s == "SWITCHED ON" or (s == "QUICK STOP ACTIVE" and self.qs_option in QS_STAYS):
                if self.consumer() is None:
                    self.fault(EMCY_PARAMETER, "enable operation without a consumer heartbeat (0x1016) on the host")
                else:
                    self._enter("OPERATION ENABLED")
        if self.state == "OPERATION ENABLED":
            self._bit4(bool(cw & 0x10), bool(cw & 0x10 and not last & 0x10))
        self.publish()

    def _bit4(self, on: bool, rising: bool) -> None:
        """Controlword bit 4 in OPERATION ENABLED: homing start (mode 6), enable IP mode (mode 7)."""
        mode = self.mode
        if mode == HOMING_MODE and rising:
            self._home()
        elif mode == IPM_MODE and rising:
            sub = self.get(0x60C0, "<h")
            if sub != IPM_SUBMODE_PVT:
                self.fault(EMCY_PARAMETER, f"interpolation sub mode {sub} is not PVT ({IPM_SUBMODE_PVT})")
            elif not self.ipm.start():
                n = len(self.ipm)
                self.fault(
                    EMCY_IPM_UNDERFLOW, f"IP mode enabled with {n} record(s) in the FIFO ({IPM_MIN_RECORDS} needed)"
                )
        elif mode == IPM_MODE and not on:
            self.ipm.active = False  # interpolation stopped: the demand holds

    def _home(self) -> None:
        """Homing method 35: the position actual becomes the Home Position 0x2081, without motion."""
        self.homed = False
        method = self.get(0x6098, "<b")
        if method != HOMING_ACTUAL_POSITION:
            self.fault(EMCY_PARAMETER, f"homing method {method} is not simulated (only {HOMING_ACTUAL_POSITION})")
            return
        home = self.get(0x2081, "<i")
        delta = self.get(0x6064, "<i") - home
        self.offset += delta
        self.set(0x6064, home, "<i")
        if self.prev_enc is not None:
            self.prev_enc -= delta
        if self.demand is not None:
            self.demand -= delta
        self.homed = True

    def abort_connection(self, why: str) -> None:
        """React per 0x6007 to a lost host (heartbeat timeout, NMT leaving OPERATIONAL)."""
        if self.state not in ("OPERATION ENABLED", "QUICK STOP ACTIVE"):
            return
        opt = self.get(0x6007, "<h")
        if opt == 1:
            self.fault(EMCY_HEARTBEAT, why)
        elif opt == 2:
            self._enter("SWITCH ON DISABLED")
        elif opt == 3 and self.state == "OPERATION ENABLED":
            self._enter("QUICK STOP ACTIVE")

    def supervise(self, hb_seen: dict[int, float], now: float | None = None) -> None:
        """Consumer heartbeat check (from the drive's own timer, not the SYNC)."""
        c = self.consumer()
        if c is None:
            return
        node, limit = c
        seen = hb_seen.get(node)
        if seen is None:  # supervision starts with the first heartbeat received
            return
        late = (time.monotonic() if now is None else now) - seen > limit
        if late and not self.hb_timed_out:
            self.hb_timed_out = True
            self.node.emcy.send(EMCY_HEARTBEAT, 0x10)
            self.abort_connection(f"host heartbeat (node {node}) missing for more than {limit * 1e3:.0f} ms")
        elif not late:
            self.hb_timed_out = False

    # ------------------------------------------------------------ PDO contract
    def receive_rpdo(self, can_id: int, data: bytes, n: int = 1) -> bool:
        """An RPDO n frame on its default COB-ID: latch it if the configuration allows; True when
        it is to be applied now (asynchronous RPDO2: a PVT record enters the FIFO on arrival)."""
        cob = self.get(0x1400 + n - 1, "<I", 1)
        if cob & 0x80000000 or (cob & 0x7FF) != can_id:
            self.rpdos_dropped += 1  # not valid: CiA 301 says the PDO does not exist
            return False
        if self.node.nmt.state != "OPERATIONAL":
            return False
        ttype = self.get(0x1400 + n - 1, "<B", 2)
        if ttype > 240 and (n == 1 or ttype < 254):
            kind = "is not synchronous (1-240)" if n == 1 else "is reserved (241-253)"
            self.fault(EMCY_PARAMETER, f"RPDO{n} transmission type {ttype} {kind}")
            return False
        if ttype >= 254:
            return True
        if n == 1 and self.state == "OPERATION ENABLED" and self.mode == POSITION_MODE:
            self.rpdo1_new += 1
        self.latched[n] = bytes(data)  # synchronous: the last frame before the SYNC wins
        return False

    def setpoints_received(self) -> int:
        """At a SYNC: RPDO1 frames since the last one (−1 when not OPERATION ENABLED in Position Mode)."""
        n, self.rpdo1_new = self.rpdo1_new, 0
        return n if self.state == "OPERATION ENABLED" and self.mode == POSITION_MODE else -1

    def tpdo_cob(self, sync_count: int, now: float, n: int = 1) -> int | None:
        """COB-ID to send TPDO n on at this SYNC, or None (invalid, muted, not due, not OPERATIONAL)."""
        cob = self.get(0x1800 + n - 1, "<I", 1)
        if cob & 0x80000000 or self.tpdo_mute or self.node.nmt.state != "OPERATIONAL":
            return None
        ttype = self.get(0x1800 + n - 1, "<B", 2)
        if 1 <= ttype <= 240:
            due = sync_count % ttype == 0
        elif ttype == 0:
            due = True  # acyclic synchronous: the values change every period here
        elif ttype >= 254:
            timer = self.get(0x1800 + n - 1, "<H", 5) / 1000.0
            due = timer > 0 and now - self.tpdo_last_t[n] >= timer
        else:
            due = False  # RTR-only types
        if due:
            self.tpdo_last_t[n] = now
            return cob & 0x7FF
        return None

    # ------------------------------------------------------------ motion
    def setpoint(self, commanded: int | None, enc: int, dt: float) -> int:
        """The position the drive controls to this period [counts] (its demand)."""
        sp = self._setpoint(commanded, enc, dt)
        if self.demand is not None:
            self.demand_vel = (sp - self.demand) / dt
        self.demand = float(sp)
        self.publish()
        return sp

    def _setpoint(self, commanded: int | None, enc: int, dt: float) -> int:
        if self.state == "OPERATION ENABLED":
            if commanded is not None:  # Position Mode: the setting value 0x2062
                return commanded
            mode = self.mode
            if mode == IPM_MODE and self.ipm.active:
                demand = self.ipm.step(dt)
                if demand is not None:
                    return round(demand)
                self.fault(EMCY_IPM_UNDERFLOW, f"FIFO ran out while interpolating ({len(self.ipm)} record(s) left)")
                return enc
            if mode in (IPM_MODE, HOMING_MODE) and self.demand is not None:
                return round(self.demand)  # not interpolating / homing: hold the demand
        if self.state == "QUICK STOP ACTIVE" and self.qs_pos is not None:
            dec = float(rpm_to_counts_s(self.get(0x6085, "<I"), self.ipm.counts_per_rev))  # rpm/s -> counts/s²
            v = self.qs_vel
            abrupt = dec <= 0 or self.qs_option in (0, 3, 4)  # coast / current or voltage limit: no ramp
            v_new = 0.0 if abrupt else (max(0.0, abs(v) - dec * dt) * (1 if v > 0 else -1))
            self.qs_pos += 0.5 * (v + v_new) * dt
            self.qs_vel = v_new
            if v_new == 0.0 and self.qs_option not in QS_STAYS:
                self._enter("SWITCH ON DISABLED")
            return round(self.qs_pos)
        return enc  # disabled, stopped or in fault: hold

    def measured(self, enc: int, dt: float) -> None:
        """Record the encoder after a period (velocity estimate for the quick-stop ramp)."""
        if self.prev_enc is not None:
            self.vel = (enc - self.prev_enc) / dt
        self.prev_enc = float(enc)
        self.set(0x6064, int(enc), "<i")
