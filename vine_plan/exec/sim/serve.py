"""Simulated drives in their own process: the robot's five drives and I/O node on a bus that
crosses processes, so they outlive the host that drives them (``vine_plan sim-drives``).

:func:`serve` puts :class:`vine_plan.exec.sim.bus.SimulatedDrives` on the bus (python-can's
``udp_multicast`` on the loopback, channel ``GROUP:PORT``; any interface python-can opens works)
with the twin standing at a plan's start, and keeps them there until it is told to stop. A host
(``vine_plan run --backend canopen`` without ``--simulate-drives``) drives them as it would real
drives; killed, it leaves them powered where they stopped (heartbeat lost: quick stop) for the
next host to find. A request to power-cycle (SIGHUP from the command) resets them as a power cut
would (:meth:`SimulatedDrives.power_cycle`).

The status file (atomic, every :data:`STATUS_PERIOD_S` and at exit) is what a drill reads of the
truth it cannot ask the bus: the drives' positions and states, and the twin's true tip and
membrane offset.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np

from vine_plan.io import atomic_write_text
from vine_plan.robot.spec import AXES
from vine_plan.units import MM

STATUS_SCHEMA = "vine_plan.sim_drives/1"
STATUS_PERIOD_S = 0.1
"""How often the status file is written [s]."""


def status(drives, robot) -> dict:
    """What the drives report and the twin's truth, in the edge's units (mm)."""
    true = drives.true_state
    with drives.lock:
        states = [d.state for d in drives.drives]
        nmt = [d.node.nmt.state for d in drives.drives]
        syncs = drives.sync_count
    return {
        "schema": STATUS_SCHEMA,
        "pid": os.getpid(),
        "robot": robot.name,
        "robot_hash": robot.hash,
        "syncs": syncs,
        "counts": dict(zip(AXES, (int(v) for v in drives.encoder_counts()), strict=True)),
        "twin_counts": dict(zip(AXES, (int(v) for v in drives.twin_counts()), strict=True)),
        "states": dict(zip(AXES, states, strict=True)),
        "nmt": dict(zip(AXES, nmt, strict=True)),
        "true_tip_mm": np.round(true.tip_m / MM, 6).tolist(),
        "true_zeta_mm": round(true.zeta_m / MM, 6),
    }


def serve(
    drives,
    robot,
    stop: threading.Event,
    power_cycle: threading.Event | None = None,
    status_path: str | Path | None = None,
) -> dict:
    """Keep ``drives`` on the bus until ``stop`` is set; power-cycle them whenever ``power_cycle`` is
    set (then cleared); write the status file. Returns the last status."""
    last = 0.0
    try:
        while not stop.wait(0.02):
            if power_cycle is not None and power_cycle.is_set():
                power_cycle.clear()
                drives.power_cycle()
            now = time.monotonic()
            if status_path and now - last >= STATUS_PERIOD_S:
                atomic_write_text(status_path, json.dumps(status(drives, robot)))
                last = now
    finally:
        out = status(drives, robot)
        if status_path:
            atomic_write_text(status_path, json.dumps({**out, "stopped": True}))
        drives.close()
    return out
