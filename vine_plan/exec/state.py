"""The persisted robot state: encoder positions, membrane drift, tools, inventory.

Saved atomically when a stream starts, every :data:`STATE_PERIOD_S` while it runs, after
each segment, at every stop (once the drives confirmed standstill) and at the end, loaded at
start; the executor refuses to run when the drives report
positions other than the state file's. Progress is kept against the original plan: its
``plan_id`` (:func:`vine_plan.exec.resume.plan_id`) and ``completed_segments`` of that plan,
however many resumes it took; ``tip_mm``/``zeta_mm`` are those at the recorded counts.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from vine_plan.errors import field_error
from vine_plan.exec.result import RunStatus
from vine_plan.io import atomic_write_text
from vine_plan.models.kinematics import TipState, counts_to_travel
from vine_plan.models.membrane import inventory, tool_offsets
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.schema import Table, load_json
from vine_plan.units import KPA, MM

STATE_SCHEMA = "vine_plan.state/1"
STATUSES = ("running", *(s.value for s in RunStatus if s is not RunStatus.INVALID_PLAN))
"""What the executor writes as ``status``: ``running`` after each segment, else the status the
run ended in (``succeeded`` at the end)."""
PLAN_ID = re.compile(r"[0-9a-f]{16}")
"""A plan id: 16 lower-case hex digits (or empty: a state not tied to a plan)."""
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
"""The range of a CiA 402 position (0x6064 and the setpoint objects are INTEGER32) [counts]."""
STATE_PERIOD_S = 0.25
"""While streaming, the state is also written this often, in wall time [s] (besides the stream's start, each
segment end and the stop), so that a crash leaves the drives' counts of at most this long ago."""
MAX_SEGMENTS = 1_000_000
"""Upper bound on ``completed_segments`` (any real plan has far fewer)."""


def state_record(
    robot: RobotSpec,
    counts,
    estimate: TipState,
    segment: int,
    status: str,
    t_s: float,
    plan_id: str = "",
    twin: dict | None = None,
    homing=None,
) -> dict:
    """The state file's content (``segment``: segments of the plan ``plan_id`` completed; ``twin``:
    a simulated robot's truth, :meth:`~vine_plan.exec.twin.TwinPhysics.snapshot`, kept in a
    twin-only section that a real robot's state never has; ``homing``: the counts the drives were
    homed to, which they keep while powered (CANopen), or None)."""
    c = np.asarray(counts, dtype=np.int64)
    home_counts = np.zeros(5, dtype=np.int64)
    inv = inventory(robot, counts_to_travel(robot, c - home_counts))
    return {
        "schema": STATE_SCHEMA,
        "robot_hash": robot.hash,
        "robot": robot.name,
        "counts": _axes_counts(c),
        "tip_mm": np.round(estimate.tip_m / MM, 6).tolist(),
        "zeta_mm": round(estimate.zeta_m / MM, 6),
        "tools_zeta_mm": {k: round(v / MM, 6) for k, v in tool_offsets(robot, estimate.zeta_m).items()},
        "inventory": {
            "spool_mm": round(inv.spool_m / MM, 6),
            "reservoir_mm": [round(v / MM, 6) for v in inv.reservoir_m],
        },
        "plan_id": plan_id,
        "completed_segments": int(segment),
        "status": status,
        "t_s": round(t_s, 6),
        **({} if twin is None else {"twin": _twin_dict(twin)}),
        **({} if homing is None else {"homing": {"reference_counts": _axes_counts(homing)}}),
    }


def _axes_counts(counts) -> dict:
    return dict(zip(AXES, (int(v) for v in counts), strict=True))


def _twin_dict(snap: dict) -> dict:
    """A twin snapshot's file form (mm; full precision: the run continues from it)."""
    return {
        "start_tip_mm": [v / MM for v in snap["start_tip_m"]],
        "start_zeta_mm": snap["start_zeta_m"] / MM,
        "motor_mm": [v / MM for v in snap["motor_m"]],
        "true_travel_mm": [v / MM for v in snap["true_travel_m"]],
        "moved_mm": [v / MM for v in snap["moved_m"]],
        "bias": list(snap["bias"]),
        "slip_seed": snap["slip_seed"],
        "slip_sigma": snap["slip_sigma"],
        "rng": snap["rng"],
        **({"pressure_kpa": {k: v / KPA for k, v in snap["pressure_pa"].items()}} if "pressure_pa" in snap else {}),
    }


def _read_twin(t: Table) -> dict:
    """A state's twin section, read strictly, as the snapshot it was written from (SI)."""
    mm = [lambda k, n: [v * MM for v in t.vector(k, n, "mm", lo=-1e7, hi=1e7)]][0]
    rng = t.string("rng", max_len=2000)
    try:
        state = json.loads(rng)
        ok = (
            isinstance(state, dict)
            and isinstance(state.get("bit_generator"), str)
            and isinstance(state.get("state"), dict)
        )
    except json.JSONDecodeError:
        ok = False
    if not ok:
        raise t.error("rng", rng[:60], "must be the drift generator's state (numpy bit_generator.state as JSON)")
    snap = {
        "start_tip_m": mm("start_tip_mm", 3),
        "start_zeta_m": t.number("start_zeta_mm", "mm", lo=-1e7, hi=1e7) * MM,
        "motor_m": mm("motor_mm", 5),
        "true_travel_m": mm("true_travel_mm", 5),
        "moved_m": mm("moved_mm", 5),
        "bias": list(t.vector("bias", 5, "", lo=-1.0, hi=1.0)),
        "slip_seed": t.integer("slip_seed", lo=0, hi=2**63 - 1),
        "slip_sigma": t.number("slip_sigma", "sqrt(m)", lo=0.0, hi=1.0),
        "rng": rng,
    }
    if t.has("pressure_kpa"):
        p = t.sub("pressure_kpa")
        snap["pressure_pa"] = {ch: p.number(ch, "kPa", lo=-200.0, hi=1000.0) * KPA for ch in p.keys()}
        p.finish()
    t.finish()
    return snap


def state_at(
    robot: RobotSpec,
    plan,
    completed: int,
    counts,
    done: int,
    status: str,
    t_s: float,
    plan_id: str = "",
    twin: dict | None = None,
    homing=None,
) -> dict:
    """The state record at measured ``counts``, ``completed`` segments into ``plan`` (``done`` of the
    original plan): tip and ζ by forward kinematics of the counts, from the last completed
    segment's end (or the plan's start)."""
    from vine_plan.models.kinematics import forward_kinematics

    guess = plan.segments[min(completed, len(plan.segments)) - 1].end.state if completed > 0 else plan.start.state
    travel = counts_to_travel(robot, np.asarray(counts))
    est = forward_kinematics(robot, TipState.home(robot), travel, guess=guess).state
    return state_record(robot, counts, est, done, status, t_s, plan_id, twin, homing)


def save_state(path: str | Path, record: dict) -> None:
    """Write the state file atomically."""
    atomic_write_text(path, json.dumps(record, indent=1))


def load_state(path: str | Path, robot: RobotSpec | None = None) -> dict | None:
    """Load a state file (None if it does not exist); refuse a malformed one and another robot's state.

    The file is read by :func:`vine_plan.schema.load_json` and checked by :func:`check_state`;
    every problem is one :class:`InvalidInputError` line naming the file and the field.
    """
    p = Path(path)
    if not p.exists():
        return None
    return check_state(load_json(p, "state file"), str(p), robot)


def check_state(data: dict, where: str, robot: RobotSpec | None = None) -> dict:
    """The state record in ``data``, every field checked (``where`` names the file in errors).

    All fields :func:`state_record` writes are required and no others are allowed; counts are
    integers within the drives' 32-bit range, the status one the executor writes, and given
    ``robot``, the record must be of that robot (its hash).
    """
    t = Table(data, where)
    schema = t.raw("schema", what=f" (must be {STATE_SCHEMA!r})")
    if schema != STATE_SCHEMA:
        raise t.error("schema", schema, f"must be {STATE_SCHEMA!r}")
    robot_hash = t.string("robot_hash")
    if robot is not None and robot_hash != robot.hash:
        raise t.error("robot_hash", robot_hash, f"the state is of another robot (this one is {robot.hash})")
    c = t.sub("counts")
    counts = {a: c.integer(a, lo=INT32_MIN, hi=INT32_MAX) for a in AXES}
    c.finish()
    tools = t.sub("tools_zeta_mm")
    tools_zeta = {k: tools.number(k, "mm", lo=None, hi=None) for k in tools.keys()}
    inv = t.sub("inventory")
    inventory_mm = {
        "spool_mm": inv.number("spool_mm", "mm", lo=None, hi=None),
        "reservoir_mm": list(inv.vector("reservoir_mm", 4, "mm", lo=None, hi=None)),
    }
    inv.finish()
    record = {
        "schema": STATE_SCHEMA,
        "robot_hash": robot_hash,
        "robot": t.string("robot"),
        "counts": counts,
        "tip_mm": list(t.vector("tip_mm", 3, "mm", lo=None, hi=None)),
        "zeta_mm": t.number("zeta_mm", "mm", lo=None, hi=None),
        "tools_zeta_mm": tools_zeta,
        "inventory": inventory_mm,
        "plan_id": t.string("plan_id", empty=True, max_len=16),
        "completed_segments": t.integer("completed_segments", lo=0, hi=MAX_SEGMENTS),
        "status": t.string("status", choices=STATUSES),
        "t_s": t.number("t_s", "s", lo=0.0, hi=1e6),
    }
    if t.has("twin"):
        record["twin"] = _read_twin(t.sub("twin"))
    if t.has("homing"):
        h = t.sub("homing")
        ref = h.sub("reference_counts")
        record["homing"] = {"reference_counts": {a: ref.integer(a, lo=INT32_MIN, hi=INT32_MAX) for a in AXES}}
        ref.finish()
        h.finish()
    t.finish()
    if record["plan_id"] and not PLAN_ID.fullmatch(record["plan_id"]):
        raise t.error("plan_id", record["plan_id"], "must be 16 lower-case hex digits or empty")
    if robot is not None:
        _check_consistent(record, where, robot)
    return record


def _check_consistent(record: dict, where: str, robot: RobotSpec) -> None:
    """The record must describe a state this robot can be in, and agree with itself: the
    inventory is the one its counts give, the tools are the robot's at the recorded ζ, the tip
    inside the workspace and the inventory possible."""
    from vine_plan.models.kinematics import workspace_violations
    from vine_plan.models.membrane import inventory_violations

    tools = {tl.name: tl for tl in robot.tools}
    named = record["tools_zeta_mm"]
    if set(named) != set(tools):
        raise field_error(where, "tools_zeta_mm", sorted(named), f"must name the robot's tools: {sorted(tools)}")
    for name, v in named.items():
        want = record["zeta_mm"] + tools[name].material_m / MM
        if abs(v - want) > 1e-3:
            allowed = f"must be zeta_mm plus its material position ({want:.3f} mm)"
            raise field_error(where, f"tools_zeta_mm.{name}", v, allowed)
    inv = inventory(robot, counts_to_travel(robot, state_counts(record)))
    have = record["inventory"]
    if abs(have["spool_mm"] - inv.spool_m / MM) > 1e-2 or any(
        abs(a - b / MM) > 1e-2 for a, b in zip(have["reservoir_mm"], inv.reservoir_m, strict=True)
    ):
        raise field_error(
            where,
            "inventory",
            have,
            f"must be the inventory of the recorded counts (spool {inv.spool_m / MM:.3f} mm, reservoirs "
            f"{[round(float(r) / MM, 3) for r in inv.reservoir_m]} mm)",
        )
    bad = inventory_violations(robot, inv) + workspace_violations(robot, np.array(record["tip_mm"]) * MM)
    if bad:
        raise field_error(where, "counts", record["counts"], f"not a state this robot can be in: {bad[0]}")


def state_counts(record: dict) -> np.ndarray:
    """Encoder positions of a state record, axis order."""
    return np.array([record["counts"][a] for a in AXES], dtype=np.int64)
