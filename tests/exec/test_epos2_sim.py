"""The simulated EPOS2 drives enforce the real contract; mis-configured backends fail (real time, virtual bus)."""

import time
import uuid

import canopen
import numpy as np
import pytest

from tests.exec.conftest import plan_start
from vine_plan.errors import ExecutionError
from vine_plan.exec.canopen import setup as canopen_setup
from vine_plan.exec.canopen.backend import CanopenBackend
from vine_plan.exec.sim.bus import SimulatedDrives
from vine_plan.exec.twin import DriftModel, TwinConfig
from vine_plan.planning.timing import MOTOR_DT
from vine_plan.units import KPA


@pytest.fixture
def bus(robot, short_plan):
    made = []

    def make(cls=CanopenBackend, **kw):
        channel = f"vp-{uuid.uuid4().hex[:8]}"
        start, pressures = plan_start(short_plan)
        cfg = TwinConfig(drift=DriftModel(scale=0.0))
        sim = SimulatedDrives(robot, start, short_plan.motor_counts[0], pressures, cfg, channel=channel)
        be = cls(robot, channel=channel, simulated=sim, **kw)
        made.append(be)
        return be, sim

    yield make
    for be in made:
        be.close()


def _stream(be, sim, counts):
    """Send one setpoint per SYNC (paced by the simulated drives, robust to stalls of the test)."""
    for c in counts:
        n = sim.sync_count
        be.write(c)
        end = time.monotonic() + 2.0
        while sim.sync_count == n and time.monotonic() < end:
            time.sleep(0.001)


def _mapper(trans_type=1, rpdo_valid=True):
    """A mis-configuring variant of the backend's PDO mapping helper (RPDO1 of every node only)."""

    def m(pdo_map, entries, tt, callback=None):
        rx1 = isinstance(pdo_map.pdo_node, canopen.pdo.RPDO) and pdo_map.map_array.od.index == 0x1600
        pdo_map.clear()
        for index, subindex in entries:
            pdo_map.add_variable(index, subindex) if subindex else pdo_map.add_variable(index)
        pdo_map.trans_type = trans_type if rx1 else tt
        pdo_map.enabled = rpdo_valid or not rx1
        pdo_map.save()
        if callback is not None:
            pdo_map.add_callback(callback)

    return m


def test_rpdo_left_invalid_is_not_received(bus, monkeypatch):
    """An RPDO whose COB-ID keeps the invalid bit is ignored by the drives, so bring-up fails."""
    monkeypatch.setattr(canopen_setup, "map_pdo", _mapper(rpdo_valid=False))
    be, sim = bus()
    with pytest.raises(ExecutionError, match="did not reach"):
        be.connect()
    assert all(d.rpdos_dropped > 0 for d in sim.drives)
    assert sim.states() == ["SWITCH ON DISABLED"] * 5


def test_asynchronous_rpdo_faults_the_drives(bus, monkeypatch):
    """RPDOs mapped with asynchronous transmission type 255 fault the drives (EMCY 0x6320) instead of being applied."""
    monkeypatch.setattr(canopen_setup, "map_pdo", _mapper(trans_type=255))
    be, sim = bus()
    with pytest.raises(ExecutionError):
        be.connect()
    assert sim.states() == ["FAULT"] * 5
    assert all("transmission type 255" in d.violations[0] for d in sim.drives)


def test_missing_consumer_heartbeat_faults_at_enable(bus, monkeypatch):
    """A backend that writes no consumer heartbeat (0x1016) cannot enable the drives: they fault."""
    real = canopen_setup.checked

    def no_consumer(axis, node, index, sub, value):
        if index != 0x1016:
            real(axis, node, index, sub, value)

    monkeypatch.setattr(canopen_setup, "checked", no_consumer)
    be, sim = bus()
    with pytest.raises(ExecutionError, match="OPERATION ENABLED"):
        be.connect()
    assert sim.states() == ["FAULT"] * 5
    assert all("0x1016" in d.violations[0] for d in sim.drives)


def test_host_heartbeat_loss_quick_stops_the_drives(bus):
    """When the host's heartbeat stops, every drive quick-stops after its consumer time (0x6007 = 3)."""
    be, sim = bus()
    be.connect()
    be._host_hb.stop()
    end = time.monotonic() + 3.0
    while sim.states() != ["QUICK STOP ACTIVE"] * 5 and time.monotonic() < end:
        time.sleep(0.01)
    assert sim.states() == ["QUICK STOP ACTIVE"] * 5
    assert all(d.hb_timed_out for d in sim.drives)


def test_safety_objects_written_and_read_back(bus, robot):
    """Bring-up leaves 0x1016, 0x6007, 0x605A, 0x6085 and 0x6065 on every drive as configured."""
    be, sim = bus()
    be.connect()
    cpm = robot.counts_per_m
    for axis, d in enumerate(sim.drives):
        assert d.consumer() == (0x7F, 3 * robot.canopen.heartbeat_ms / 1000)
        assert d.get(0x6007, "<h") == 3 and d.get(0x605A, "<h") == 6
        # the EPOS2's unit: rpm/s of the motor shaft, the axis's acceleration limit converted
        rpm_s = robot.acceleration_m_s2[axis] * cpm[axis] * 60 / robot.counts_per_rev
        assert d.get(0x6085, "<I") == int(np.rint(rpm_s)) and 1_000 < rpm_s < 100_000
        assert d.get(0x6065, "<I") == round(3e-3 * cpm[axis])
    assert all(vendor == 0xFB for vendor, _ in be.identity)


def test_read_back_mismatch_names_drive_and_object(bus):
    """A drive that reads back another following-error window than written stops bring-up, naming both."""
    be, sim = bus()
    sim.drives[2].node.add_read_callback(lambda index, subindex, od: 2000 if index == 0x6065 else None)
    with pytest.raises(ExecutionError, match=r"drive w2 .*0x6065"):
        be.connect()


def test_foreign_vendor_is_refused(bus):
    """A node whose identity 0x1018 is not maxon's is refused at bring-up."""
    be, sim = bus()
    sim.drives[3].set(0x1018, 0x1234, "<I", 1)
    with pytest.raises(ExecutionError, match=r"drive w3 .*vendor ID"):
        be.connect()


def test_confirm_stop_mid_motion(bus, short_plan):
    """After a stop mid-motion, confirm_stop reports QUICK STOP ACTIVE and standstill on every axis."""
    be, sim = bus(drive_mode="position")
    be.connect()
    _stream(be, sim, short_plan.motor_counts[:50])
    be.quick_stop()
    rep = be.confirm_stop(timeout_s=3.0)
    assert rep.drives == {a: "QUICK STOP ACTIVE" for a in ("tail", "w1", "w2", "w3", "w4")}
    assert rep.standstill_confirmed and not rep.escalated
    before = sim.encoder_counts()
    time.sleep(0.1)
    assert np.abs(sim.encoder_counts() - before).max() <= 2


def _quick_stop_speeds(bus, robot, short_plan, decel=None):
    """Stream to the fastest point of the plan, quick-stop, and return the tail's speed per period
    from just before the stop [counts], and the most it may drop per period at the axis's
    acceleration limit; ``decel``: per axis, a value to put in 0x6085 first."""
    be, sim = bus(drive_mode="position")
    be.connect()
    for axis, d in enumerate(sim.drives):
        if decel is not None:
            d.set(0x6085, decel[axis], "<I")
    counts = short_plan.motor_counts
    k = int(np.argmax(np.abs(np.diff(counts[:, 0]))))
    _stream(be, sim, counts[: k + 1])
    be.quick_stop()
    assert be.confirm_stop(timeout_s=3.0).standstill_confirmed
    hist = list(sim.history)
    i0 = next(i for i, h in enumerate(hist) if h[2][0] == "QUICK STOP ACTIVE")
    v = np.abs(np.diff(np.array([h[1][0] for h in hist[i0 - 2 :]], float)))  # counts per period
    return v, robot.acceleration_m_s2[0] * robot.counts_per_m[0] * MOTOR_DT**2


def test_quick_stop_decelerates_at_6085(bus, robot, short_plan):
    """The quick stop ramps the fastest axis down over several periods at 0x6085, not in one period."""
    v, dv_max = _quick_stop_speeds(bus, robot, short_plan)
    assert v[0] > 10 * dv_max  # it was moving fast
    stop = int(np.argmax(v <= 2))
    assert stop >= 5  # several periods, not one
    assert np.all(np.diff(v[: stop + 1]) >= -1.3 * dv_max - 2)  # never faster than the deceleration


def test_a_deceleration_written_in_counts_would_stop_abruptly(bus, robot, short_plan):
    """The simulated drives read 0x6085 in rpm/s as an EPOS2 does: the acceleration limit written
    in counts/s² (what the backend once wrote) is 68x too large there, and the drive brakes as hard
    as its motor follows, several times faster than the axis may decelerate: the ramp test above
    would catch it."""
    counts_s2 = [round(a * c) for a, c in zip(robot.acceleration_m_s2, robot.counts_per_m, strict=True)]
    v, dv_max = _quick_stop_speeds(bus, robot, short_plan, decel=counts_s2)
    stop = int(np.argmax(v <= 2))
    assert v[0] > 10 * dv_max  # it was moving fast
    assert np.max(-np.diff(v[: stop + 1])) > 3 * dv_max  # braking faster than the axis may


def test_nmt_stop_shows_within_three_syncs(bus):
    """A drive forced to NMT STOPPED shows in Feedback.nmt_state within three SYNC periods."""
    be, sim = bus()
    be.connect()
    assert be.read().nmt_state == ["OPERATIONAL"] * 5
    s0 = sim.sync_count
    sim.inject("nmt-stop", axis=2)
    end = time.monotonic() + 2.0
    while be.read().nmt_state[2] != "STOPPED" and time.monotonic() < end:
        time.sleep(0.001)
    assert be.read().nmt_state[2] == "STOPPED" and sim.sync_count - s0 <= 3
    assert be.read().nmt_state[:2] == ["OPERATIONAL"] * 2


def test_stale_tpdo_shows_growing_age(bus, robot):
    """A drive that keeps its heartbeat but stops its TPDOs shows a growing tpdo_age_s."""
    be, sim = bus()
    be.connect()
    sim.inject("stale-tpdo", axis=1)
    time.sleep(0.1)
    a1 = be.read().tpdo_age_s[1]
    time.sleep(0.3)
    fb = be.read()
    assert fb.tpdo_age_s[1] > a1 + 0.2
    assert fb.tpdo_age_s[[0, 2, 3, 4]].max() < fb.tpdo_age_s[1] / 2
    assert fb.heartbeat_age_s[1] < 3 * robot.canopen.heartbeat_ms / 1000


def test_pressure_stuck_ignores_setpoints(bus):
    """With pressure-stuck, the I/O node's regulators hold their pressure whatever is commanded."""
    be, sim = bus()
    be.connect()
    time.sleep(0.05)
    p0 = be.read().pressures_pa["body"]
    sim.inject("pressure-stuck")
    be.set_pressures({"body": p0 + 20 * KPA})
    time.sleep(0.4)
    fb = be.read()
    assert abs(fb.pressures_pa["body"] - p0) < 0.5 * KPA and fb.io_age_s < 0.2
