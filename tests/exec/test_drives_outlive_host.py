"""Simulated drives that outlive their host (issue 25): `vine-plan sim-drives` holds them in their own
process on a bus that crosses processes (udp_multicast, one port per test). A host SIGKILLed mid-motion
leaves them powered where they stopped; `run --resume` takes their counts (they kept the home
reference the state file recorded), re-times the rest from there and ends where an uninterrupted
run does. Drives power-cycled while the host was away are refused in one line; so are counts the
plan cannot explain. In-process, a second host on drives the first left stopped finds them in QUICK
STOP ACTIVE and keeps their counts, and a host that would not reset them fails."""

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from tests.exec.conftest import plan_start
from vine_plan.errors import ExecutionError, InvalidInputError
from vine_plan.exec.canopen import setup as canopen_setup
from vine_plan.exec.canopen.backend import CanopenBackend
from vine_plan.exec.canopen.cia402 import bus_config
from vine_plan.exec.canopen.setup import Homing
from vine_plan.exec.executor import Executor
from vine_plan.exec.result import Drill
from vine_plan.exec.resume import RESUME_TOLERANCE_MM, plan_id, resume_from_drives
from vine_plan.exec.sim.bus import SimulatedDrives
from vine_plan.exec.state import STATE_PERIOD_S, load_state, save_state, state_at, state_counts
from vine_plan.exec.telemetry import run_time_s
from vine_plan.exec.twin import DriftModel, TwinConfig
from vine_plan.planning.timing import MOTOR_DT
from vine_plan.robot.spec import AXES
from vine_plan.units import MM

ROOT = Path(__file__).resolve().parents[2]
VP = [sys.executable, "-m", "vine_plan.cli"]


def _port() -> int:
    return 20000 + (os.getpid() * 7 + uuid.uuid4().int) % 40000


class Drives:
    """`vine-plan sim-drives` in its own process; its status file is the twin's truth."""

    def __init__(self, plan: Path, work: Path) -> None:
        self.channel = f"239.74.163.2:{_port()}"
        self.status_path = work / f"drives_{self.channel.rsplit(':', 1)[1]}.json"
        cmd = [*VP, "sim-drives", str(plan), "--channel", self.channel, "--status", str(self.status_path)]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 60
        while not self.status_path.exists() and time.monotonic() < end and self.proc.poll() is None:
            time.sleep(0.05)
        assert self.status_path.exists(), self.proc.stderr.read() if self.proc.poll() is not None else "no status"

    def status(self, states: set | None = None) -> dict:
        """The drives' status, fresh (or the first with every drive in one of ``states``, within 5 s)."""
        end = time.monotonic() + 5
        while True:
            time.sleep(0.25)
            st = json.loads(self.status_path.read_text())
            if states is None or set(st["states"].values()) <= states or time.monotonic() > end:
                return st

    def host(self, plan: Path, *args: str) -> list[str]:
        """The command of a host on these drives."""
        return [*VP, "run", str(plan), "--backend", "canopen", "--interface", "udp_multicast",
                "--channel", self.channel, "--no-realtime", *args]  # fmt: skip

    def stop(self) -> dict:
        """SIGTERM; the last status."""
        self.proc.send_signal(signal.SIGTERM)
        _out, err = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, err
        return json.loads(self.status_path.read_text())


def _tip_error_mm(robot, plan_path: Path, status: dict) -> float:
    from vine_plan.plan import load_plan

    end = load_plan(plan_path, robot).segments[-1].end.state.tip_m
    return float(np.linalg.norm(np.array(status["true_tip_mm"]) * MM - end)) / MM


def _kill_mid_motion(drives: Drives, plan: Path, state: Path, log: Path, at_s: float) -> None:
    proc = subprocess.Popen(drives.host(plan, "--confirm-home", "--state", str(state), "--log", str(log)), cwd=ROOT)
    try:
        end = time.monotonic() + 60
        while run_time_s(log) < at_s and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.02)
        time.sleep(STATE_PERIOD_S + 0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)


def test_a_host_killed_mid_motion_is_resumed_from_the_drives_own_counts(robot, grow_plan_file, tmp_path):
    clean = Drives(grow_plan_file, tmp_path)
    try:
        r = subprocess.run(
            clean.host(grow_plan_file, "--confirm-home", "--json"), cwd=ROOT, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
    finally:
        uninterrupted = _tip_error_mm(robot, grow_plan_file, clean.stop())
    drives = Drives(grow_plan_file, tmp_path)
    state, log = tmp_path / "state.json", tmp_path / "run.jsonl"
    try:
        _kill_mid_motion(drives, grow_plan_file, state, log, 1.5)
        saved = load_state(state, robot)
        assert saved["status"] == "running" and "homing" in saved
        left = drives.status({"QUICK STOP ACTIVE"})
        assert set(left["states"].values()) == {"QUICK STOP ACTIVE"}  # the host's heartbeat was lost
        moved = np.abs(np.array([left["counts"][a] for a in AXES]) - state_counts(saved)) / robot.counts_per_m / MM
        assert moved.max() > 1.0, "the drives stood where the state file says: the test would prove nothing"
        r = subprocess.run(drives.host(grow_plan_file, "--state", str(state), "--resume", "--json"),
                           cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr
        out = json.loads(r.stdout)
        assert out["succeeded"] and load_state(state, robot)["status"] == "succeeded"
    finally:
        truth = drives.stop()
    # the drives' counts were the robot's: the interrupted run ends where the uninterrupted one does
    assert abs(_tip_error_mm(robot, grow_plan_file, truth) - uninterrupted) < 0.5


def test_drives_power_cycled_while_the_host_was_away_are_refused_in_one_line(robot, grow_plan_file, tmp_path):
    drives = Drives(grow_plan_file, tmp_path)
    state, log = tmp_path / "state.json", tmp_path / "run.jsonl"
    try:
        _kill_mid_motion(drives, grow_plan_file, state, log, 1.5)
        drives.proc.send_signal(signal.SIGHUP)  # a power cut and back
        st = drives.status({"SWITCH ON DISABLED"})
        assert set(st["counts"].values()) == {0} and set(st["states"].values()) == {"SWITCH ON DISABLED"}
        r = subprocess.run(drives.host(grow_plan_file, "--state", str(state), "--resume"),
                           cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
        # a refused bring-up wrote nothing: asked again (and with --confirm-home), the same refusal
        again = subprocess.run(drives.host(grow_plan_file, "--state", str(state), "--resume", "--confirm-home"),
                               cwd=ROOT, capture_output=True, text=True, timeout=120)  # fmt: skip
    finally:
        drives.stop()
    assert again.returncode == r.returncode and again.stderr == r.stderr
    assert r.returncode != 0 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no longer hold the home" in lines[0] and "--confirm-home" in lines[0], r.stderr
    assert "consumer heartbeat 0x1016:1 = 0x00000000" in lines[0]  # what the drive holds instead, named


def test_udp_multicast_channels_name_a_port():
    assert bus_config("udp_multicast", "239.74.163.2:43200", 10**6) == {
        "interface": "udp_multicast", "channel": "239.74.163.2", "port": 43200, "bitrate": 10**6}  # fmt: skip
    assert bus_config("udp_multicast", "[ff15::1]:43200", 10**6)["channel"] == "ff15::1"
    assert bus_config("udp_multicast", "ff15::1", 10**6) == {"interface": "udp_multicast", "channel": "ff15::1",
                                                              "bitrate": 10**6}  # fmt: skip
    assert bus_config("socketcan", "can0:1", 10**6)["channel"] == "can0:1"
    with pytest.raises(ValueError, match="port 80 must be from 1024"):
        bus_config("udp_multicast", "239.74.163.2:80", 10**6)


def test_drives_on_python_cans_own_bus_get_the_simulators_allowance(robot):
    """udp_multicast is python-can's bus between processes of this host, virtual its bus within one process:
    drives there share the host's CPUs (their scheduling noise is the host's); a real bus does not."""
    base, extra = CanopenBackend.feedback_jitter_s, CanopenBackend.simulator_jitter_s
    assert CanopenBackend(robot, "udp_multicast", "239.74.163.2:43200").feedback_jitter_s == base + extra
    assert CanopenBackend(robot, "socketcan", "can0").feedback_jitter_s == base
    sim_sdo = CanopenBackend.simulator_sdo_timeout_s
    assert CanopenBackend(robot, "udp_multicast", "239.74.163.2:43200").sdo_timeout_s == sim_sdo
    assert CanopenBackend(robot, "socketcan", "can0").sdo_timeout_s == 0.3
    assert CanopenBackend(robot, "virtual", "vp").sdo_timeout_s == sim_sdo


# ---------------------------------------------------------------------- in process, one virtual bus
def _drives(robot, plan, channel):
    start, pressures = plan_start(plan)
    return SimulatedDrives(robot, start, plan.motor_counts[0], pressures, TwinConfig(drift=DriftModel(scale=0.0)),
                           channel=channel)  # fmt: skip


def _stopped_run(robot, plan, channel, state):
    """A first host runs the plan until an operator stop and leaves; the drives stay on the bus."""
    be = CanopenBackend(robot, channel=channel, homing=Homing(plan.motor_counts[0]))
    try:
        ex = Executor(robot, be, state_path=state)
        ex.injections = [Drill("operator-stop", 1.0)]
        res = ex.run(plan)
    finally:
        be.close()
    assert res.status.value == "stopped_by_operator"
    return load_state(state, robot)


def test_a_second_host_keeps_the_counts_of_drives_that_kept_their_home(robot, short_plan, tmp_path):
    channel = f"vp-{uuid.uuid4().hex[:8]}"
    sim = _drives(robot, short_plan, channel)
    state = tmp_path / "s.json"
    try:
        saved = _stopped_run(robot, short_plan, channel, state)
        assert set(sim.states()) == {"QUICK STOP ACTIVE"}
        ref = np.array([saved["homing"]["reference_counts"][a] for a in AXES])
        be = CanopenBackend(robot, channel=channel, homing=Homing(state_counts(saved), True, ref, at_standstill=True))
        try:
            got = be.connect()
            assert be.kept_home and np.array_equal(got, sim.encoder_counts())
            assert set(sim.states()) == {"OPERATION ENABLED"}
        finally:
            be.close()
    finally:
        sim.close()


def test_a_host_that_does_not_reset_drives_left_in_quick_stop_fails(robot, short_plan, tmp_path, monkeypatch):
    """Mis-configured on purpose: without the fault reset at bring-up, drives a dead host left in QUICK STOP
    ACTIVE do not take 'shutdown' (CiA 402 has no such transition), and the bring-up fails."""
    channel = f"vp-{uuid.uuid4().hex[:8]}"
    sim = _drives(robot, short_plan, channel)
    try:
        _stopped_run(robot, short_plan, channel, tmp_path / "s.json")
        monkeypatch.setattr(canopen_setup, "check_left_states", lambda be, marks: False)
        be = CanopenBackend(robot, channel=channel, homing=Homing(short_plan.motor_counts[0]))
        try:
            with pytest.raises(ExecutionError, match="did not reach READY TO SWITCH ON"):
                be.connect()
        finally:
            be.close()
    finally:
        sim.close()


def test_drives_with_another_home_reference_are_homed_again(robot, short_plan, tmp_path):
    """A home position other than the state file's (another host homed them since) is not 'kept'."""
    channel = f"vp-{uuid.uuid4().hex[:8]}"
    sim = _drives(robot, short_plan, channel)
    try:
        saved = _stopped_run(robot, short_plan, channel, tmp_path / "s.json")
        other = np.array([saved["homing"]["reference_counts"][a] for a in AXES]) + 1
        be = CanopenBackend(robot, channel=channel, homing=Homing(state_counts(saved), True, other))
        try:
            be.connect()
            assert not be.kept_home and np.array_equal(be.home_reference, state_counts(saved))
        finally:
            be.close()
    finally:
        sim.close()


def test_counts_the_plan_cannot_explain_are_refused(robot, grasp_plan, tmp_path):
    """resume_from_drives: counts along the plan's path after the saved ones are taken (the rest starts
    there); an axis beyond that path by more than the tolerance is refused, naming it."""
    state = tmp_path / "s.json"
    seg = max(range(len(grasp_plan.segments)), key=lambda i: grasp_plan.segments[i].duration_s)
    s0 = grasp_plan.segments[seg]
    k = round((s0.t_start_s + s0.duration_s / 3) / MOTOR_DT)  # mid-motion, in that segment
    counts = grasp_plan.motor_counts
    saved = counts[k]
    rec = state_at(robot, grasp_plan, seg, saved, seg, "running", k * MOTOR_DT, plan_id(grasp_plan), None, saved * 0)
    save_state(state, rec)
    later = counts[k + 20]
    point = resume_from_drives(robot, grasp_plan, state, later)
    assert np.array_equal(point.plan.motor_counts[0], later) and point.segment_offset == seg
    np.testing.assert_array_equal(point.plan.motor_counts[-1], counts[-1])
    tol = (RESUME_TOLERANCE_MM + 0.5) * MM * robot.counts_per_m[2]
    off = later.copy()
    off[2] = counts[k:, 2].max() + round(tol)  # beyond anything the plan does on w2 from there
    with pytest.raises(InvalidInputError, match=r"drive w2 reports .* outside what the plan explains"):
        resume_from_drives(robot, grasp_plan, state, off)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--channel", "239.74.163.2:80"], "port 80 must be from 1024 to 65535"),
        (["--channel", "not-an-address"], "cannot open CAN interface 'udp_multicast' channel 'not-an-address'"),
        (["--duration", "-1"], "--duration -1.0: must be a positive number of seconds"),
        (["--drift-scale", "nan"], "'nan' is not a finite number"),
    ],
)
def test_sim_drives_refuses_bad_input_in_one_line(grow_plan_file, args, says):
    r = subprocess.run([*VP, "sim-drives", str(grow_plan_file), *args], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and says in r.stderr, r.stderr


def test_sim_drives_serves_for_its_duration_and_reports(grow_plan_file, tmp_path):
    cmd = [
        *VP,
        "sim-drives",
        str(grow_plan_file),
        "--channel",
        f"239.74.163.2:{_port()}",
        "--duration",
        "0.5",
        "--json",
    ]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["stopped_by"] == "duration" and d["syncs"] == 0 and set(d["states"].values()) == {"SWITCH ON DISABLED"}
