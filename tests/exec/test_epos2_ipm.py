"""Simulated EPOS2 drives in IPM and Homing Mode, power-up positions, SYNC statistics and bus time
(real time, virtual bus). The test plays the host with canopen RemoteNodes: SDO, PDOs, its own
heartbeat and, mostly, SYNCs by hand, so that every SYNC the drives see is known."""

import time
import uuid

import canopen
import numpy as np
import pytest

from tests.exec.conftest import plan_start
from vine_plan.exec.canopen.cia402 import (
    CW_ENABLE,
    CW_HOMING_START,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    EMCY_PARAMETER,
    HEARTBEAT_COB,
    HOMING_MODE,
    HOST_NODE_ID,
    IPM_MODE,
    RPDO1_COB,
    RPDO2_COB,
    SW_TARGET_REACHED,
    TPDO1_COB,
    TPDO2_COB,
    state_of_statusword,
)
from vine_plan.exec.canopen.cia402 import SW_BIT12 as SW_IP_MODE_ACTIVE
from vine_plan.exec.canopen.epos2 import (
    CW_IPM_ENABLE,
    EMCY_IPM_OVERFLOW,
    EMCY_IPM_UNDERFLOW,
    HOMING_ACTUAL_POSITION,
    IPM_STATUS,
    IPM_SUBMODE_PVT,
    POSITION_MODE,
    PROFILE,
)
from vine_plan.exec.canopen.pvt import interpolate, pvt_points
from vine_plan.exec.sim.bus import SimulatedDrives
from vine_plan.exec.twin import DriftModel, TwinConfig
from vine_plan.planning.timing import MOTOR_DT

DELTA = np.array([5000, -4000, 3000, -2000, 4500])
"""Travel of the test motion on each axis [counts] (about a millimetre)."""


def _until(pred, timeout=1.0):
    end = time.monotonic() + timeout
    while not pred() and time.monotonic() < end:
        time.sleep(0.002)
    return pred()


class Host:
    """The host's side of the bus: one RemoteNode per drive, the host heartbeat, SYNCs on demand."""

    def __init__(self, robot, channel):
        self.net = canopen.Network()
        self.net.connect(interface="virtual", channel=channel, bitrate=1_000_000)
        self.nodes = []
        for nid in robot.canopen.axis_node_ids:
            node = canopen.RemoteNode(nid, PROFILE.object_dictionary(nid))
            self.net.add_node(node)
            self.nodes.append(node)
        self.hb = self.net.send_periodic(HEARTBEAT_COB + HOST_NODE_ID, bytes([0x05]), 0.02)

    def write(self, index, value, sub=0):
        """Write an object by SDO on every drive (one value, or one per drive)."""
        values = value if isinstance(value, list | tuple | np.ndarray) else [value] * len(self.nodes)
        for node, v in zip(self.nodes, values, strict=True):
            (node.sdo[index][sub] if sub else node.sdo[index]).raw = int(v)

    def read(self, index, sub=0):
        """Read an object by SDO from every drive."""
        return [int((node.sdo[index][sub] if sub else node.sdo[index]).raw) for node in self.nodes]

    def enable(self, mode):
        """Consumer heartbeat on the host, NMT OPERATIONAL, the mode, shutdown → switch on → enable."""
        self.write(0x1016, (HOST_NODE_ID << 16) | 500, sub=1)
        time.sleep(0.05)  # a host heartbeat after 0x1016 was written: supervision runs
        self.net.nmt.state = "OPERATIONAL"
        self.write(0x6060, mode)
        for cw in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
            self.write(0x6040, cw)

    def ipm(self, rpdo2_type=255, submode=IPM_SUBMODE_PVT):
        """Enabled in IPM with the FIFO on and RPDO2 = the PVT record."""
        self.enable(IPM_MODE)
        self.write(0x60C0, submode)
        self.write(0x60C4, 1, sub=6)
        for node in self.nodes:
            self.map(node.rpdo[2], RPDO2_COB + node.id, [(0x20C1, 0)], rpdo2_type)

    @staticmethod
    def map(pdo_map, cob, entries, ttype, callback=None):
        """Configure one PDO over SDO (without reading the node's PDOs first)."""
        pdo_map.cob_id = cob
        pdo_map.clear()
        for index, sub in entries:
            pdo_map.add_variable(index, sub) if sub else pdo_map.add_variable(index)
        pdo_map.trans_type = ttype
        pdo_map.enabled = True
        pdo_map.save()
        if callback is not None:
            pdo_map.add_callback(callback)

    def send_records(self, points, rows):
        """PVT records ``rows`` of ``points`` by RPDO2, to every drive."""
        for i in rows:
            for axis, node in enumerate(self.nodes):
                node.rpdo[2][0].raw = points.record(i, axis)
                node.rpdo[2].transmit()

    def syncs(self, n):
        """``n`` SYNCs, one per motor period on an absolute schedule; returns once the drives handled them
        (an SDO answer comes after every frame sent before its request)."""
        t0 = time.monotonic()
        for k in range(n):
            time.sleep(max(0.0, t0 + k * MOTOR_DT - time.monotonic()))
            self.net.sync.transmit()
        self.read(0x6041)

    def emcy(self):
        """EMCY codes received from each drive."""
        return [[e.code for e in node.emcy.log] for node in self.nodes]

    def close(self):
        """Stop SYNC and heartbeat, leave the bus."""
        self.net.sync.stop()
        self.hb.stop()
        self.net.disconnect()


@pytest.fixture
def bus(robot, short_plan):
    made = []

    def make(power_cycled=False):
        channel = f"vp-{uuid.uuid4().hex[:8]}"
        start, pressures = plan_start(short_plan)
        cfg = TwinConfig(drift=DriftModel(scale=0.0))
        counts = short_plan.motor_counts[0]
        sim = SimulatedDrives(robot, start, counts, pressures, cfg, channel=channel, power_cycled=power_cycled)
        host = Host(robot, channel)
        made.append((sim, host))
        return sim, host

    yield make
    for sim, host in made:
        host.close()
        sim.close()


@pytest.fixture
def motion(robot, short_plan):
    """PVT points of a 1 s minimum-jerk move from the plan's start (records every 50 ms at most)."""
    s = np.linspace(0.0, 1.0, 101)[:, None]
    counts = np.asarray(short_plan.motor_counts[0], np.int64) + np.rint((10 * s**3 - 15 * s**4 + 6 * s**5) * DELTA)
    points = pvt_points(counts.astype(np.int64), robot.counts_per_m, robot.counts_per_rev, max_spacing=5)
    assert 20 <= len(points) <= 64
    return points


def test_homing_method_35_sets_position_without_motion(bus, short_plan):
    """After a power cycle the drives report 0; method 35 makes 0x6064 the Home Position 0x2081 at
    once, the twin does not move; another method faults the drive with EMCY 0x6320."""
    sim, host = bus(power_cycled=True)
    start = np.asarray(short_plan.motor_counts[0], np.int64)
    assert host.read(0x6064) == [0] * 5 and (sim.encoder_counts() == 0).all()
    assert (sim.twin_counts() == start).all()
    host.enable(HOMING_MODE)
    home = [int(c) + 1234 for c in start]
    host.write(0x6098, [1] + [HOMING_ACTUAL_POSITION] * 4)  # drive 0: a method the drives do not know
    host.write(0x2081, home)
    host.write(0x6040, CW_HOMING_START)
    assert host.read(0x6064)[1:] == home[1:]
    sw = host.read(0x6041)
    assert all(state_of_statusword(w) == "OPERATION ENABLED" and w & 0x1400 == 0x1400 for w in sw[1:])
    assert state_of_statusword(sw[0]) == "FAULT" and "homing method 1 is not simulated" in sim.drives[0].violations[0]
    assert _until(lambda: EMCY_PARAMETER in host.emcy()[0])
    host.syncs(10)
    assert host.read(0x6064)[1:] == home[1:]
    assert (sim.twin_counts() == start).all()  # no motion
    assert list(sim.encoder_counts()[1:]) == home[1:] and sim.encoder_counts()[0] == 0


def test_ipm_motion_runs_to_its_last_point(bus, robot, motion):
    """A PVT motion in the FIFO runs to its last point (target reached, no fault); the demand at each
    SYNC is pvt.interpolate of the same points."""
    sim, host = bus()
    host.ipm()
    host.send_records(motion, range(len(motion)))
    assert host.read(0x60C4, 2) == [len(motion)] * 5
    host.write(0x6040, CW_IPM_ENABLE)
    s0 = sim.sync_count
    n = int(motion.ticks[-1]) + 1
    host.syncs(n + 20)
    hist = [h for h in sim.history if h[0] > s0]
    demand = np.array([h[3] for h in hist[: n + 20]], float)
    ticks = np.arange(n + 20)
    assert np.abs(demand - interpolate(motion, robot.counts_per_rev, ticks)).max() <= 1
    assert np.abs(np.array(host.read(0x6064)) - motion.counts[-1]).max() <= 2
    sw = host.read(0x6041)
    assert all(state_of_statusword(w) == "OPERATION ENABLED" and w & SW_TARGET_REACHED for w in sw)
    assert not any(w & SW_IP_MODE_ACTIVE for w in sw)
    assert host.emcy() == [[]] * 5 and host.read(0x60C4, 2) == [0] * 5


def test_ipm_underflow_when_records_stop(bus, motion):
    """Records stop mid-motion: when the FIFO holds a segment but not its end, EMCY 0x8A80 and FAULT,
    with the underflow error bit in 0x20C4:3 (the drive does not wait for the host)."""
    sim, host = bus()
    host.ipm()
    k = len(motion) // 2
    host.send_records(motion, range(k))
    host.write(0x6040, CW_IPM_ENABLE)
    s0 = sim.sync_count
    host.syncs(int(motion.ticks[k - 1]) + 5)
    states = [h[2][0] for h in sim.history if h[0] > s0]
    assert states.index("FAULT") == motion.ticks[k - 1]  # at the end of the last complete segment
    assert sim.states() == ["FAULT"] * 5
    assert all(s & IPM_STATUS["underflow_error"] for s in host.read(0x20C4, 3))
    assert _until(lambda: all(EMCY_IPM_UNDERFLOW in e for e in host.emcy()))


def test_ipm_bit4_cleared_holds_and_quick_stop_ramps(bus, motion, robot):
    """Mid-motion, clearing controlword bit 4 holds the demand (the FIFO keeps its records); a quick
    stop while interpolating ramps down at 0x6085 over several periods and clears the FIFO."""
    sim, host = bus()
    host.ipm()
    host.write(0x6085, round(40_000 * 60 / robot.counts_per_rev))  # 40 000 counts/s² in rpm/s: ~0.2 s to stop
    host.write(0x605A, 6)  # ramp, then stay in QUICK STOP ACTIVE
    host.send_records(motion, range(len(motion)))
    host.write(0x6040, CW_IPM_ENABLE)
    host.syncs(30)
    host.write(0x6040, CW_ENABLE)  # bit 4 cleared
    assert not any(w & SW_IP_MODE_ACTIVE for w in host.read(0x6041))
    s1 = sim.sync_count
    host.syncs(5)
    held = [h[3] for h in sim.history if h[0] > s1]
    assert all((d == held[0]).all() for d in held) and min(host.read(0x60C4, 2)) >= 2
    host.write(0x6040, CW_IPM_ENABLE)  # a new rising edge: the motion goes on from the FIFO
    host.syncs(10)
    assert all(w & SW_IP_MODE_ACTIVE for w in host.read(0x6041))
    s2 = sim.sync_count
    host.write(0x6040, 0x02)  # quick stop
    assert sim.states() == ["QUICK STOP ACTIVE"] * 5 and host.read(0x60C4, 2) == [0] * 5
    host.syncs(40)
    pos = np.array([h[1][0] for h in sim.history if h[0] >= s2], float)
    v = np.abs(np.diff(pos))
    assert v[0] > 40 and int(np.argmax(v <= 1)) >= 5  # it was moving, and stopped over several periods
    assert sim.states() == ["QUICK STOP ACTIVE"] * 5


def test_ipm_overflow_and_disabled_buffer(bus, motion):
    """Records into a disabled FIFO are dropped; the 65th record into an enabled one is an overflow
    (EMCY 0x8A81, FAULT); a fault reset clears the FIFO and the error."""
    sim, host = bus()
    host.ipm()
    host.write(0x60C4, 0, sub=6)  # buffer clear: disabled
    host.send_records(motion, [0, 1])
    assert host.read(0x60C4, 2) == [0] * 5 and all(d.ipm.records_dropped == 2 for d in sim.drives)
    host.write(0x60C4, 1, sub=6)
    host.send_records(motion, [i % len(motion) for i in range(64)])
    assert host.read(0x60C4, 2) == [64] * 5 and sim.states() == ["OPERATION ENABLED"] * 5
    host.send_records(motion, [0])
    assert _until(lambda: sim.states() == ["FAULT"] * 5)
    assert all(s & IPM_STATUS["overflow_error"] for s in host.read(0x20C4, 3))
    assert _until(lambda: all(EMCY_IPM_OVERFLOW in e for e in host.emcy()))
    host.write(0x6040, 0x80)
    assert host.read(0x60C4, 2) == [0] * 5 and not any(s & 0x0300 for s in host.read(0x20C4, 3))


def test_synchronous_rpdo2_loses_records(bus, motion):
    """RPDO2 configured synchronous (type 1): of the records sent between two SYNCs only the last one
    enters the FIFO, so the motion cannot start (underflow) and never reaches its end."""
    sim, host = bus()
    host.ipm(rpdo2_type=1)
    host.send_records(motion, range(10))
    host.syncs(1)
    assert _until(lambda: sim.sync_count >= 1)
    assert host.read(0x60C4, 2) == [1] * 5  # 10 sent
    host.write(0x6040, CW_IPM_ENABLE)
    host.send_records(motion, range(10, len(motion)))
    host.syncs(int(motion.ticks[-1]) // 4)
    assert sim.states() == ["FAULT"] * 5
    assert np.abs(sim.encoder_counts() - motion.counts[-1]).min() > 1000
    assert _until(lambda: all(EMCY_IPM_UNDERFLOW in e for e in host.emcy()))


def test_submode_not_pvt_faults_at_ip_enable(bus, motion):
    """Interpolation sub mode 0x60C0 left at 0: enabling IP mode faults the drives with EMCY 0x6320."""
    sim, host = bus()
    host.ipm(submode=0)
    host.send_records(motion, range(4))
    host.write(0x6040, CW_IPM_ENABLE)
    assert sim.states() == ["FAULT"] * 5
    assert all("interpolation sub mode 0 is not PVT" in d.violations[0] for d in sim.drives)
    assert _until(lambda: all(EMCY_PARAMETER in e for e in host.emcy()))


def test_tpdo2_reports_buffer_on_sync(bus, motion):
    """TPDO2 mapped with 0x20C4:3 and 0x60C4:2 comes on each SYNC with the FIFO's fill and status."""
    _sim, host = bus()
    got = {}
    host.ipm()
    for axis, node in enumerate(host.nodes):

        def cb(pdo, axis=axis):
            got.setdefault(axis, []).append((int(pdo[0].raw), int(pdo[1].raw)))

        host.map(node.tpdo[2], TPDO2_COB + node.id, [(0x20C4, 3), (0x60C4, 2)], 1, cb)
    host.send_records(motion, range(5))
    host.syncs(3)
    assert _until(lambda: all(len(got.get(a, [])) >= 3 for a in range(5)))
    for a in range(5):
        status, fill = got[a][-1]
        assert fill == 5 and status & IPM_STATUS["buffer_enabled"] and not status & IPM_STATUS["ip_active"]


def test_sync_periods_missed_doubled_and_setpoints(bus):
    """SYNCs 10 ms apart with one 50 ms gap and one period with two: 4 missed, 1 doubled; in Position
    Mode, a period with two setpoints overwrites one, a period (or second SYNC) with none misses one.
    The drives' clock reads the planned reception times (a stall of the test thread would move them)."""
    sim, host = bus()
    host.enable(POSITION_MODE)
    pos = host.read(0x6064)
    for node in host.nodes:
        host.map(node.rpdo[1], RPDO1_COB + node.id, [(0x6040, 0), (0x2062, 0)], 1)
    slots = [*range(10), *range(14, 25)]
    planned = [100.0 + slot * MOTOR_DT + 0.002 * (-1) ** slot for slot in [*slots[:17], 20, *slots[17:]]]
    sim.clock = iter(planned).__next__
    for slot in slots:
        for _ in range({5: 2, 7: 0}.get(slot, 1)):
            for node, p in zip(host.nodes, pos, strict=True):
                node.rpdo[1][0].raw, node.rpdo[1][1].raw = CW_ENABLE, p
                node.rpdo[1].transmit()
        host.net.sync.transmit()
        if slot == 20:
            host.net.sync.transmit()
    host.read(0x6041)
    st = sim.sync_periods(since=100.0)
    assert st["syncs"] == 22 and (st["missed"], st["doubled"]) == (4, 1)
    assert (st["setpoints_missing"], st["setpoints_overwritten"]) == (10, 5)
    assert sim.states() == ["OPERATION ENABLED"] * 5


def test_bus_load_of_a_streamed_motion(bus, motion):
    """With periodic SYNC, TPDO1 + TPDO2 answers and records streamed, the bus is busy a plausible
    fraction of each period, the drives' own frames included."""
    sim, host = bus()
    host.ipm()
    for node in host.nodes:
        host.map(node.tpdo[1], TPDO1_COB + node.id, [(0x6041, 0), (0x6064, 0), (0x20F4, 0)], 1)
        host.map(node.tpdo[2], TPDO2_COB + node.id, [(0x20C4, 3), (0x60C4, 2)], 1)
    since = time.monotonic()
    host.net.sync.start(MOTOR_DT)
    for i in range(len(motion)):  # a record per drive every period, ten ahead of the start
        if i == 10:
            host.write(0x6040, CW_IPM_ENABLE)
        host.send_records(motion, [i])
        time.sleep(MOTOR_DT)
    load = sim.bus_load(since)
    assert load["periods"] >= 20 and load["frames"] >= 11 * load["periods"]  # SYNC + 10 TPDOs at least
    assert 0.08 < load["mean"] <= load["max"] < 1.0
    assert sim.states() == ["OPERATION ENABLED"] * 5
