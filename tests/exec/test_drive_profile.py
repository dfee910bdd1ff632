"""The drive seam (issue 24): a second vendor is one profile and a registry line.

A minimal CiA 402 profile (a generic drive streamed in cyclic synchronous position mode, with
its own vendor ID and homing method) is registered here, and the simulated bus runs a plan
against it end to end: bring-up, homing after a power cycle, streaming, stop. Nothing of
EPOS2's is used on that bus (no Position Mode −1, no 0x2062, no IPM, no rpm/s).
"""

import uuid
from dataclasses import replace

import can
import numpy as np
import pytest

from tests.exec.conftest import plan_start
from vine_plan.errors import ExecutionError, InvalidInputError
from vine_plan.exec.canopen.backend import CanopenBackend
from vine_plan.exec.canopen.cia402 import CSP_MODE
from vine_plan.exec.canopen.profile import PROFILES, DriveProfile, drive_profile, register_profile
from vine_plan.exec.config import ExecConfig
from vine_plan.exec.executor import Executor
from vine_plan.exec.sim.bus import SimulatedDrives
from vine_plan.exec.sim.drive import SimDrive
from vine_plan.exec.twin import DriftModel, TwinConfig

VENDOR = 0x000000AB


class GenericPositionDrive(DriveProfile):
    """A generic CiA 402 drive: everything as the standard has it, only its identity is its own."""

    name = "test-generic-csp"
    vendor = "a generic CiA 402 position drive (test)"
    vendor_id = VENDOR
    product_code = 0x1234


@pytest.fixture(scope="module")
def generic_robot(robot):
    register_profile(GenericPositionDrive())
    yield replace(robot, canopen=replace(robot.canopen, drive=GenericPositionDrive.name))
    PROFILES.pop(GenericPositionDrive.name, None)


def _pair(drives_robot, backend_robot, plan, **kw):
    channel = f"vp-{uuid.uuid4().hex[:8]}"
    start, pressures = plan_start(plan)
    power_cycled = kw.pop("power_cycled", False)
    sim = SimulatedDrives(
        drives_robot,
        start,
        plan.motor_counts[0],
        pressures,
        TwinConfig(drift=DriftModel(scale=0.0)),
        channel=channel,
        power_cycled=power_cycled,
    )
    return CanopenBackend(backend_robot, channel=channel, simulated=sim, **kw), sim, channel


def test_a_registered_profile_runs_a_plan_on_the_simulated_bus(generic_robot, short_plan, caplog):
    """Bring-up, streaming at one setpoint per SYNC in CSP (0x607A), the stop: the plan succeeds on
    generic drives, whose objects are the standard's; every PDO fits its frame."""
    caplog.set_level("WARNING", logger="canopen")
    be, sim, channel = _pair(generic_robot, generic_robot, short_plan)
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        res = Executor(generic_robot, be, ExecConfig(missed_sync_budget=10**6)).run(short_plan)
        frames = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            frames.append(msg)
    finally:
        be.close()
        listener.shutdown()
    assert res.succeeded, res.reason
    assert not [r.getMessage() for r in caplog.records if "PDO" in r.getMessage()]  # no mapping beyond 64 bits
    assert be.drive_mode == "position" and be.mode == CSP_MODE and not be.drive_timed
    assert all(type(d) is SimDrive for d in sim.drives)  # the generic simulated drive, not EPOS2's
    assert all(d.mode == CSP_MODE for d in sim.drives)
    assert [v for v, _ in be.identity] == [VENDOR] * 5
    final = short_plan.motor_counts[-1]
    assert [d.get(0x607A, "<i") for d in sim.drives] == final.tolist()  # the streamed setpoint object
    assert np.array_equal(sim.encoder_counts(), final) or np.abs(sim.encoder_counts() - final).max() <= 2
    # 0x6085 in the generic profile's unit: counts/s² (the axis's acceleration limit)
    cpm = generic_robot.counts_per_m
    for axis, d in enumerate(sim.drives):
        assert d.get(0x6085, "<I") == round(generic_robot.acceleration_m_s2[axis] * cpm[axis])
    sdo = [bytes(f.data) for f in frames if f.arbitration_id == 0x601]
    assert any(d[1:4] == bytes([0x60, 0x60, 0x00]) and d[4] == CSP_MODE for d in sdo)  # 0x6060 := 8
    assert not any(d[1:3] == bytes([0x62, 0x20]) for d in sdo)  # no EPOS2 0x2062
    assert "ipm" not in res.timing and res.timing["drive_mode"] == "position"


def test_the_generic_profile_homes_with_its_own_method_after_a_power_cycle(generic_robot, short_plan):
    """Drives that report 0 after a power cycle are homed by method 37 onto the home offset 0x607C."""
    home = short_plan.motor_counts[0]
    be, sim, _ = _pair(generic_robot, generic_robot, short_plan, power_cycled=True, home_counts=home)
    try:
        assert be.connect().tolist() == home.tolist()
        assert be.counts_before_homing == [0] * 5
        assert [d.get(0x6098, "<b") for d in sim.drives] == [37] * 5
        assert [d.get(0x607C, "<i") for d in sim.drives] == home.tolist()
        res = Executor(generic_robot, be, ExecConfig(missed_sync_budget=10**6)).run(short_plan)
        assert res.succeeded, res.reason
    finally:
        be.close()


def test_drives_of_another_vendor_are_refused_at_bring_up(robot, generic_robot, short_plan):
    """Mis-configured on purpose: an EPOS2 robot file on a bus of generic drives stops at the identity check."""
    be, _sim, _ = _pair(generic_robot, robot, short_plan, drive_mode="position")
    try:
        with pytest.raises(ExecutionError, match=r"vendor ID 0x000000AB in 0x1018, not 0x000000FB \(maxon EPOS2"):
            be.connect()
    finally:
        be.close()


def test_a_mode_the_profile_lacks_is_refused(generic_robot):
    """A generic drive has no IPM: the option is refused naming the profile's modes."""
    with pytest.raises(InvalidInputError, match=r"drive mode 'ipm': must be one of position \(drive profile"):
        CanopenBackend(generic_robot, drive_mode="ipm")


def test_the_registry_names_its_profiles():
    """EPOS2 is a module loaded on first use; an unknown name is refused listing the known ones."""
    assert drive_profile("epos2").modes == {"ipm": 7, "position": -1}
    assert isinstance(drive_profile("cia402-csp"), DriveProfile)
    with pytest.raises(InvalidInputError, match=r"canopen.drive = 'nope': no such drive profile; known: .*epos2"):
        drive_profile("nope")


def test_a_run_on_the_generic_profile_through_the_session(generic_robot, short_plan):
    """`run --backend canopen --simulate-drives` on a robot whose drives are generic: the profile's
    default mode is used, and an IPM-only option is refused for it."""
    from vine_plan.exec.session import RunOptions, run_plan

    opts = dict(backend="canopen", simulate_drives=True, confirm_home=True, drift_scale=0.0, realtime=False)
    s = run_plan(generic_robot, short_plan, RunOptions(channel=f"vp-{uuid.uuid4().hex[:8]}", sync_budget=10**6, **opts))
    assert s["succeeded"] and s["drive_mode"] == "position"
    with pytest.raises(InvalidInputError, match="--buffer-depth-ms applies to"):
        run_plan(generic_robot, short_plan, RunOptions(buffer_depth_ms=500.0, **opts))


def test_a_robot_file_naming_an_unknown_profile_is_refused(tmp_path, capsys):
    """`robot check` and `run` refuse a `canopen.drive` no profile is registered for, naming the file."""
    from importlib import resources

    from vine_plan.cli import main

    text = (resources.files("vine_plan") / "robots" / "prototype.toml").read_text()
    bad = tmp_path / "robot.toml"
    bad.write_text(text.replace("[canopen]\n", '[canopen]\ndrive = "nope"\n', 1))
    assert main(["robot", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "canopen.drive = 'nope': no such drive profile; known: cia402-csp, epos2" in err and str(bad) in err
    assert "\n" not in err
