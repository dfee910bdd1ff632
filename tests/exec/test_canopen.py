"""The CANopen backend against simulated EPOS2 drives on a python-can virtual bus (real time)."""

import itertools
import uuid

import can
import numpy as np
import pytest

from tests.exec.conftest import plan_start
from vine_plan.exec.canopen.backend import CanopenBackend
from vine_plan.exec.config import ExecConfig
from vine_plan.exec.executor import Executor
from vine_plan.exec.result import RunStatus
from vine_plan.exec.sim.bus import SimulatedDrives
from vine_plan.exec.twin import DriftModel, TwinConfig


def _bus(robot, plan, channel=None, **kw):
    channel = channel or f"vp-{uuid.uuid4().hex[:8]}"
    start, pressures = plan_start(plan)
    sim = SimulatedDrives(
        robot, start, plan.motor_counts[0], pressures, TwinConfig(drift=DriftModel(scale=0.0)), channel=channel
    )
    return CanopenBackend(robot, channel=channel, simulated=sim, **kw), sim, channel


@pytest.mark.parametrize("mode", ["position", "ipm"])
def test_bring_up_and_streaming_on_the_wire(robot, short_plan, mode):
    """Frame by frame: mode written by SDO (EPOS2 Position Mode −1, or IPM 7 with the PVT sub-mode −1),
    heartbeat time set, NMT start, SYNC every 10 ms, RPDOs with the controlword (position mode: with a
    setpoint per SYNC; IPM: the PVT records on RPDO2), TPDO answers, heartbeats."""
    be, _sim, channel = _bus(robot, short_plan, drive_mode=mode)
    listener = can.Bus(interface="virtual", channel=channel)
    frames = []
    try:
        # this VM's vCPU stalls by up to ~100 ms: position mode would count those as missed periods
        ex = Executor(robot, be, ExecConfig(missed_sync_budget=10**6))
        res = ex.run(short_plan)
        assert res.succeeded, res.reason
        while (msg := listener.recv(timeout=0.0)) is not None:
            frames.append(msg)
    finally:
        be.close()
        listener.shutdown()
    ids = [f.arbitration_id for f in frames]
    sdo_to_1 = [bytes(f.data) for f in frames if f.arbitration_id == 0x601]
    mode_byte = 0xFF if mode == "position" else 0x07
    assert any(d[1:4] == bytes([0x60, 0x60, 0x00]) and d[4] == mode_byte for d in sdo_to_1)  # 0x6060 := mode
    assert any(d[1:4] == bytes([0x17, 0x10, 0x00]) for d in sdo_to_1)  # 0x1017 producer heartbeat
    assert any(d[1:4] == bytes([0x16, 0x10, 0x01]) and d[6] == 0x7F for d in sdo_to_1)  # 0x1016:1 watches the host
    assert ids.count(0x77F) >= 5  # the host's own heartbeat
    assert any(f.arbitration_id == 0x000 and bytes(f.data) == bytes([0x01, 0x00]) for f in frames)  # NMT start all
    sync_t = np.array([f.timestamp for f in frames if f.arbitration_id == 0x80])
    assert len(sync_t) > 100 and abs(np.median(np.diff(sync_t)) - 0.01) < 0.002
    rpdo = [bytes(f.data) for f in frames if f.arbitration_id == 0x202]
    if mode == "position":
        assert sum(d[:2] == bytes([0x0F, 0x00]) for d in rpdo) > 100  # enable operation + setpoint
        syncs = [i for i, x in enumerate(ids) if x == 0x80]
        per_sync = [ids[a:b].count(0x202) for a, b in itertools.pairwise(syncs)]
        assert per_sync.count(1) > 100 and max(per_sync) == 1  # one setpoint per SYNC, never two
    else:
        assert any(d[:2] == bytes([0x1F, 0x00]) for d in rpdo)  # enable operation + enable IP mode
        assert any(d[1:4] == bytes([0xC0, 0x60, 0x00]) and d[4] == 0xFF for d in sdo_to_1)  # 0x60C0 := -1 (PVT)
        records = [bytes(f.data) for f in frames if f.arbitration_id == 0x302]
        assert len(records) == res.timing["ipm"]["points"] and all(len(r) == 8 for r in records)
        assert records[-1][7] == 0  # the last point's time is 0: the motion ends there
    assert ids.count(0x182) > 100 and ids.count(0x702) >= 5  # TPDO feedback, heartbeats


def test_grasp_plan_runs_on_canopen(robot, grasp_plan):
    """The planner's grasp runs to success over the wire protocol."""
    be, sim, _ = _bus(robot, grasp_plan)
    try:
        res = Executor(robot, be).run(grasp_plan)
    finally:
        be.close()
    assert res.succeeded, res.reason
    goal = 0.2e-3 * robot.counts_per_m  # the executor's goal tolerance (0.2 mm per axis)
    assert np.all(np.abs(sim.encoder_counts() - grasp_plan.motor_counts[-1]) <= goal)


@pytest.mark.parametrize(
    ("fault", "status"),
    [
        ("drive-fault", RunStatus.ABORTED_BY_DRIVE_FAULT),
        ("heartbeat-loss", RunStatus.ABORTED_BY_DRIVE_FAULT),
        ("following-error", RunStatus.PATH_TOLERANCE_VIOLATED),  # before the drives. 3 mm window (0x6065)
        ("operator-stop", RunStatus.STOPPED_BY_OPERATOR),
        ("nmt-stop", RunStatus.ABORTED_BY_DRIVE_FAULT),  # its PDOs stop: the stop is confirmed by SDO
        ("stale-tpdo", RunStatus.ABORTED_BY_DRIVE_FAULT),
    ],
)
def test_faults_on_canopen_end_in_their_status(robot, short_plan, fault, status, tmp_path):
    """Each fault, injected mid-plan on the bus, ends in its status with motion stopped and the log complete."""
    import time

    from vine_plan.exec.telemetry import read_log

    be, sim, _ = _bus(robot, short_plan)
    try:
        ex = Executor(robot, be, log=tmp_path / "r.jsonl")
        ex.injections = [(fault, 0.6)]
        res = ex.run(short_plan)
        assert res.status is status, res.reason
        assert res.standstill_confirmed, res.drives
        rep = be.confirm_stop(timeout_s=2.0)  # the executor confirmed it already; the drives still report it
        assert rep.standstill_confirmed and not rep.escalated, rep
        before = sim.encoder_counts().copy()
        time.sleep(0.2)
        assert np.abs(sim.encoder_counts() - before).max() <= 1  # stopped (a count of settling)
        ex.log.close()
        recs = read_log(tmp_path / "r.jsonl")
        ticks = [r for r in recs if r["type"] == "tick"]
        stop = next(r for r in recs if r.get("event") == "quick_stop")
        assert stop["tick"] == ticks[-1]["k"] and recs[-1]["type"] == "summary"
        # the log names every limit the run is held to: the drives' own cap, and the host's later view
        tol = recs[0]
        assert tol["event"] == "tolerances" and tol["drive_cap_mm"] == ExecConfig().following_cap_mm
        assert all(h > f for h, f in zip(tol["host_view_mm"], tol["following_mm"], strict=True))
    finally:
        be.close()


def test_resume_after_operator_stop_on_canopen(robot, short_plan):
    """Operator stop on the bus, then an explicit resume finishes the plan."""
    be, _sim, _ = _bus(robot, short_plan)
    try:
        ex = Executor(robot, be)
        ex.injections = [("operator-stop", 0.6)]
        assert ex.run(short_plan).status is RunStatus.STOPPED_BY_OPERATOR
        res = ex.resume()
        assert res.succeeded, res.reason
    finally:
        be.close()


@pytest.mark.parametrize("fault", ["stale-tpdo", "heartbeat-loss"])
def test_a_real_fault_is_caught_within_its_budget_with_the_simulators_allowance(robot, grasp_plan, fault):
    """The in-process simulator's allowance (scheduling noise of its own threads) does not hide a
    real fault: silent position feedback or a lost heartbeat still ends the run within its budget."""
    from vine_plan.exec.watch import TPDO_PERIODS

    be, _sim, _ = _bus(robot, grasp_plan)
    try:
        assert be.feedback_jitter_s == CanopenBackend.feedback_jitter_s + CanopenBackend.simulator_jitter_s
        ex = Executor(robot, be)
        ex.injections = [(fault, 2.0)]
        res = ex.run(grasp_plan)
    finally:
        be.close()
    assert res.status is RunStatus.ABORTED_BY_DRIVE_FAULT, res.reason
    budget = (
        TPDO_PERIODS * 0.01 + be.feedback_jitter_s
        if fault == "stale-tpdo"
        else ExecConfig().heartbeat_factor * be.heartbeat_period_s + be.feedback_jitter_s
    )
    assert res.t_s - 2.0 <= budget + 0.1, (res.t_s, budget)
