"""One simulated CiA 402 drive of a drive profile: state machine, quick-stop ramp, PDO contract,
heartbeat consumer, the profile's SYNC-streamed position mode and homing on the current position.

:class:`SimDrive` wraps a canopen ``LocalNode`` (its object dictionary is the profile's,
:meth:`vine_plan.exec.canopen.profile.DriveProfile.object_dictionary`) and holds what the drive
decides on its own, reading the vendor's facts (setpoint and following-error objects, homing
method and home position object, the unit of 0x6085) from the profile; a vendor's own modes are
a subclass (EPOS2's interpolated position mode: :class:`vine_plan.exec.sim.epos2.Epos2SimDrive`):

- the CiA 402 state machine from the controlword, with the quick-stop option code 0x605A
  (0-4: stop, then SWITCH ON DISABLED; 5-8: stop and stay in QUICK STOP ACTIVE, from which
  only 'enable operation' returns to OPERATION ENABLED);
- the quick stop itself: a ramp at the quick-stop deceleration 0x6085 (in the profile's unit:
  rpm/s of the motor shaft on an EPOS2, turned into counts/s² by the drive's encoder resolution)
  from the velocity the motor had, not a stop within one period;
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
- RPDO2 (0x1401/0x1601), under the same COB-ID and NMT rules as RPDO1: asynchronous
  (254/255), each frame is applied on arrival; synchronous (0-240), as CiA 301 has it, the
  frame is latched and only the last one received before a SYNC is applied at that SYNC;
  reserved types fault like RPDO1's. TPDO2 (0x1801/0x1A01) is sent on SYNC by the same rules
  as TPDO1;
- the profile's ``position`` mode (EPOS2 Position Mode −1 with 0x2062; CiA 402 cyclic
  synchronous position 8 with 0x607A): the setpoint object, as RPDO1 left it, is the demand of
  each SYNC;
- Homing Mode (6), the profile's method only (another faults with EMCY 0x6320): the rising
  edge of bit 4 makes the position actual 0x6064 the profile's home position object (EPOS2
  0x2081, CiA 402 0x607C) at once, without motion (statusword bits 12 and 10: homing attained,
  target reached); in mode 6 the motor holds;
- an encoder offset (:attr:`SimDrive.offset`): every position the drive reports or is given
  (0x6064, the setpoint, a vendor mode's records, the quick-stop ramp) is in its own
  coordinates, the twin's encoder counts minus the offset (a power cycle zeroes incremental
  encoders; homing moves it).
"""

from __future__ import annotations

import math
import struct
import time

from vine_plan.exec.canopen.cia402 import (
    EMCY_HEARTBEAT,
    EMCY_PARAMETER,
    HOMING_MODE,
    QS_STAYS,
    SW,
    SW_BIT12,
    SW_TARGET_REACHED,
)
from vine_plan.plan import MOTOR_DT


class SimDrive:
    """A simulated CiA 402 drive's own logic around its ``LocalNode`` (the profile's facts)."""

    HOLD_MODES: tuple[int, ...] = (HOMING_MODE,)
    """Modes in which an enabled drive holds its last demand when it has none of its own."""

    def __init__(self, node, axis: int, profile, counts_per_rev: float = 1.0) -> None:
        self.node = node
        self.axis = axis
        self.profile = profile
        """The drive profile whose drive this is (:class:`vine_plan.exec.canopen.profile.DriveProfile`)."""
        self.counts_per_rev = counts_per_rev
        self.stream_mode = profile.modes["position"]
        """The mode whose setpoint object each SYNC applies."""
        self.latched: dict[int, bytes | None] = {1: None, 2: None}
        """RPDO n → the synchronous frame waiting for the next SYNC."""
        self.offset = 0
        """Encoder offset: the drive's position = the twin's encoder counts − offset [counts]."""
        self.homed = False
        """Homing attained (method 35 done) since the last homing start."""
        self.rpdo1_new = 0
        """RPDO1 frames received since the last SYNC while OPERATION ENABLED in the streamed mode."""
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
    def mode(self) -> int:
        """Modes of operation display 0x6061."""
        return self.get(0x6061, "<b")

    def mode_bits(self) -> int:
        """Statusword bits 10 and 12 of the mode (Homing Mode: homing attained, target reached)."""
        if self.mode == HOMING_MODE and self.homed:
            return SW_BIT12 | SW_TARGET_REACHED
        return 0

    def publish(self) -> None:
        """Statusword 0x6041: the state, plus the mode's bits 10 and 12 while OPERATION ENABLED."""
        sw = SW[self.state]
        if self.state == "OPERATION ENABLED":
            sw |= self.mode_bits()
        self.set(0x6041, sw, "<H")

    def written(self, index: int, sub: int, data: bytes) -> None:
        """An object was written (by SDO, or by an RPDO when it is applied): the drive's reaction."""
        if index == 0x6060:  # the drive reports the mode it accepted
            self.set(0x6061, struct.unpack("<b", data)[0], "<b")
            self.mode_selected()
            self.publish()
        elif index == 0x6040:
            self.controlword(struct.unpack("<H", data)[0])

    def mode_selected(self) -> None:
        """After 0x6060 was written (a vendor mode may stop)."""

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

    def entering(self, s: str) -> None:
        """Before the state becomes ``s`` (a vendor mode may stop or clear its buffer)."""

    def fault_reset(self) -> None:
        """At a fault reset (a vendor mode may clear its buffer and errors)."""

    def _enter(self, s: str) -> None:
        self.entering(s)
        if s == "QUICK STOP ACTIVE" and self.state != s:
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
                self.fault_reset()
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
        """Controlword bit 4 in OPERATION ENABLED: homing start (mode 6); a vendor mode's meaning."""
        if self.mode == HOMING_MODE and rising:
            self._home()

    def _home(self) -> None:
        """Homing on the current position (the profile's method): the position actual becomes the
        profile's home position object, without motion."""
        self.homed = False
        method, want = self.get(0x6098, "<b"), self.profile.home_method
        if method != want:
            self.fault(EMCY_PARAMETER, f"homing method {method} is not simulated (only {want})")
            return
        home = self.get(self.profile.home_position_index, "<i")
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
        if n == 1 and self.state == "OPERATION ENABLED" and self.mode == self.stream_mode:
            self.rpdo1_new += 1
        self.latched[n] = bytes(data)  # synchronous: the last frame before the SYNC wins
        return False

    def setpoints_received(self) -> int:
        """At a SYNC: RPDO1 frames since the last one (−1 when not OPERATION ENABLED in the streamed mode)."""
        n, self.rpdo1_new = self.rpdo1_new, 0
        return n if self.state == "OPERATION ENABLED" and self.mode == self.stream_mode else -1

    def commanded(self) -> int | None:
        """The streamed mode's setpoint object (None in another mode)."""
        return self.get(self.profile.setpoint_index, "<i") if self.mode == self.stream_mode else None

    def report_following_error(self, err: int) -> None:
        """The profile's following error actual object."""
        if self.profile.following_error_type == "i16":
            self.set(self.profile.following_error_index, max(-32768, min(32767, err)), "<h")
        else:
            self.set(self.profile.following_error_index, max(-(2**31), min(2**31 - 1, err)), "<i")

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
            if commanded is not None:  # the streamed mode: its setpoint object
                return commanded
            own = self.mode_setpoint(enc, dt)
            if own is not None:
                return own
            if self.mode in self.HOLD_MODES and self.demand is not None:
                return round(self.demand)  # homing, a vendor mode not moving: hold the demand
        if self.state == "QUICK STOP ACTIVE" and self.qs_pos is not None:
            dec = self.profile.deceleration_counts_s2(self.get(0x6085, "<I"), self.counts_per_rev)  # -> counts/s²
            v = self.qs_vel
            abrupt = dec <= 0 or self.qs_option in (0, 3, 4)  # coast / current or voltage limit: no ramp
            v_new = 0.0 if abrupt else (max(0.0, abs(v) - dec * dt) * (1 if v > 0 else -1))
            self.qs_pos += 0.5 * (v + v_new) * dt
            self.qs_vel = v_new
            if v_new == 0.0 and self.qs_option not in QS_STAYS:
                self._enter("SWITCH ON DISABLED")
            return round(self.qs_pos)
        return enc  # disabled, stopped or in fault: hold

    def mode_setpoint(self, enc: int, dt: float) -> int | None:
        """A vendor mode's demand this period while OPERATION ENABLED (None: none of its own)."""
        return None

    def measured(self, enc: int, dt: float) -> None:
        """Record the encoder after a period (velocity estimate for the quick-stop ramp)."""
        if self.prev_enc is not None:
            self.vel = (enc - self.prev_enc) / dt
        self.prev_enc = float(enc)
        self.set(0x6064, int(enc), "<i")
