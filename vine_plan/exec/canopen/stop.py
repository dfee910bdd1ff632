"""Confirmed stops on the CANopen bus (for :class:`vine_plan.exec.canopen.backend.CanopenBackend`).

After the quick-stop controlword, :func:`confirm_stop` sends a SYNC at once so the drives
apply it, reaches drives whose PDOs are silent (NMT not OPERATIONAL, stale TPDOs) by SDO,
and waits until every drive reports its stop state (per the quick-stop option 0x605A; FAULT
counts, its reaction disabled the power stage) and :data:`STANDSTILL_SAMPLES` positions
within :data:`STANDSTILL_COUNTS`; past the timeout it disables voltage on every drive.
"""

from __future__ import annotations

import time

from vine_plan.exec.backend import StopReport
from vine_plan.exec.canopen.cia402 import CW_DISABLE_VOLTAGE, CW_QUICK_STOP, QS_STAYS, state_of_statusword
from vine_plan.plan import MOTOR_DT
from vine_plan.robot.spec import AXES

STANDSTILL_SAMPLES = 5
"""Consecutive TPDO samples an axis must stay within :data:`STANDSTILL_COUNTS` to count as at rest."""
STANDSTILL_COUNTS = 2
"""Position change allowed over those samples [counts] (quantization and settling)."""


def _stop_state_reached(be, state: str) -> bool:
    # FAULT counts as stopped: the fault reaction has disabled the power stage
    if state == "FAULT":
        return True
    return state == ("QUICK STOP ACTIVE" if be.quick_stop_option in QS_STAYS else "SWITCH ON DISABLED")


def confirm_stop(be, timeout_s: float = 1.0) -> StopReport:
    """After :meth:`CanopenBackend.quick_stop`: SYNC at once so the drives apply it, then wait for every drive's
    stop state (per 0x605A) and :data:`STANDSTILL_SAMPLES` TPDO positions within
    :data:`STANDSTILL_COUNTS`; past ``timeout_s`` disable voltage on all drives (escalated)."""
    if be.net is None or not be.nodes:
        return StopReport({}, standstill_confirmed=False, escalated=False)
    with be._lock:
        be._samples = [[] for _ in be.nodes]
    be._cw = CW_QUICK_STOP
    try:
        be.net.sync.transmit()  # the quick-stop RPDOs take effect now, not at the next periodic SYNC
        silent = _unreachable_by_pdo(be)
        end = time.monotonic() + timeout_s
        while True:
            for axis in silent:
                _poll_by_sdo(be, axis)
            with be._lock:
                states = [state_of_statusword(s) for s in be._status]
                still = [
                    len(s) >= STANDSTILL_SAMPLES
                    and max(s[-STANDSTILL_SAMPLES:]) - min(s[-STANDSTILL_SAMPLES:]) <= STANDSTILL_COUNTS
                    for s in be._samples
                ]
            reached = all(_stop_state_reached(be, s) for s in states)
            if reached and all(still):
                be._stop_confirmed = True
                return StopReport(dict(zip(AXES, states, strict=True)), standstill_confirmed=True)
            if time.monotonic() > end:
                break
            time.sleep(0.005)
        # escalation: the stop was not confirmed in time, take the power away
        be._cw = CW_DISABLE_VOLTAGE
        with be._lock:
            counts = be._counts.copy()
        be._send(counts, CW_DISABLE_VOLTAGE)
        be.net.sync.transmit()
        time.sleep(3 * MOTOR_DT)  # let the TPDOs report the disabled state
        with be._lock:
            states = [state_of_statusword(s) for s in be._status]
        be._stop_confirmed = True
        return StopReport(dict(zip(AXES, states, strict=True)), standstill_confirmed=all(still), escalated=True)
    finally:
        with be._lock:
            be._samples = None


def _unreachable_by_pdo(be) -> list[int]:
    """Axes whose PDOs cannot be trusted now (NMT not OPERATIONAL, or TPDOs stale): for them the
    quick stop is written and confirmed by SDO, after NMT PRE-OPERATIONAL where SDO is needed."""
    now = time.monotonic()
    with be._lock:
        nmt = list(be._nmt)
        age = now - be._tpdo_t
    silent = [i for i in range(len(be.nodes)) if nmt[i] != "OPERATIONAL" or age[i] > 3 * MOTOR_DT]
    for i in silent:
        node = be.nodes[i]
        try:
            if nmt[i] == "STOPPED":
                node.nmt.state = "PRE-OPERATIONAL"  # SDO is served again; PDOs stay off
                time.sleep(2 * MOTOR_DT)
            node.sdo[0x6040].raw = CW_QUICK_STOP
        except Exception as e:  # noqa: BLE001 - an unanswering drive is reported, the others still stop
            with be._lock:
                be._emcy[i] = f"no SDO answer from node {node.id} during the stop ({type(e).__name__})"
    return silent


def _poll_by_sdo(be, axis: int) -> None:
    """Read a drive's statusword and position by SDO into the feedback (for a silent drive)."""
    node = be.nodes[axis]
    try:
        status, pos = int(node.sdo[0x6041].raw), int(node.sdo[0x6064].raw)
    except Exception:  # noqa: BLE001 - no answer: the drive stays unconfirmed
        return
    with be._lock:
        be._status[axis], be._counts[axis] = status, pos
        if be._samples is not None:
            be._samples[axis].append(pos)
