"""Plan files of schema ``vine_plan.plan/1``, upgraded to the current form on reading.

Schema 1 had no typed step or scene: a task segment's kind was ``step N (kind)``, a
delivery's ``deliver <payload>``, and what the viewer drew lived in the free-form summary.
:func:`upgrade` turns such a file into the current form (a dict, validated afterwards by the
one reader): the step comes from the kind, the segment's own kind from its place in a grasp
step or its note, and the scene from the summary where its parts are well formed (a file
whose summary is not is still read, without that part of the scene).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

SCHEMA = "vine_plan.plan/1"
_STEP = re.compile(r"^step (\d+) \(([A-Za-z_][A-Za-z0-9_]*)\)$")
_GRASP_STEP = ("approach", "transport", "advance", "inflate")
"""A task's grasp step: the grasp sequence's first four segments, in order."""
_BY_STEP = {"place": "carry", "stow": "stow", "deliver": "deliver"}
_BY_NOTE = ("inflate", "deflate", "release")


def upgrade(d: dict, where: str = "<plan>") -> dict:
    """The current form of a schema 1 plan's JSON (the input is not changed); keys schema 1 did not
    have are refused."""
    from vine_plan.errors import field_error

    if "scene" in d:
        raise field_error(where, "scene", "...", f"is not a key of {SCHEMA} (the scene came with schema 2)")
    for i, s in enumerate(d.get("segments") or ()):
        if isinstance(s, dict) and "step" in s:
            raise field_error(
                where, f"segments[{i}].step", s["step"], f"is not a key of {SCHEMA} (its kind names the step)"
            )
    out = dict(d)
    out["schema"] = "vine_plan.plan/2"
    segs = d.get("segments")
    if isinstance(segs, list):
        out["segments"] = _segments(segs)
    summary = d.get("summary")
    scene = _scene(d.get("kind"), summary) if isinstance(summary, dict) else {}
    out["scene"] = scene
    return out


def _segments(segs: list) -> list:
    out, seen = [], {}
    for s in segs:
        if not isinstance(s, dict) or not isinstance(s.get("kind"), str):
            out.append(s)
            continue
        s = dict(s)
        kind, note = s["kind"], s.get("note", "")
        m = _STEP.match(kind)
        if m:
            index, step_kind = int(m.group(1)), m.group(2)
            k = seen.get(index, 0)
            seen[index] = k + 1
            s["step"] = {"index": index, "kind": step_kind}
            s["kind"] = _action(step_kind, k, note if isinstance(note, str) else "")
        elif kind.startswith("deliver "):
            s["kind"] = "deliver"
        out.append(s)
    return out


def _action(step_kind: str, k: int, note: str) -> str:
    """What the k-th segment of a task step did, as the current planner names it."""
    if step_kind == "grasp" and k < len(_GRASP_STEP):
        return _GRASP_STEP[k]
    if step_kind in _BY_STEP:
        return _BY_STEP[step_kind]
    word = note.split(" ", 1)[0]
    return word if word in _BY_NOTE else "move"


def _scene(kind: Any, s: dict) -> dict:
    scene: dict = {}
    for part in (_grasp_scene, _supports, _targets):
        try:
            scene.update(part(s))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):
            pass  # a malformed part of a free-form summary: no scene for it
    return scene


def _grasp_scene(s: dict) -> dict:
    geo = (s.get("geometry") or {}).get("object")
    if not geo:
        return {}
    from vine_plan.models.objects import frame_of_axis

    axis = [float(v) for v in geo["axis"]]
    if geo["shape"] == "box":
        dims = [float(v) for v in geo["size_mm"]]
        frame = [[float(v) for v in row] for row in geo["edges"]]
    else:
        dims = [float(geo["diameter_mm"])] + ([float(geo["length_mm"])] if "length_mm" in geo else [])
        frame = np.asarray(frame_of_axis(axis)).tolist()
    solid = {"shape": str(geo["shape"]), "center_mm": [float(v) for v in geo["center_mm"]], "axis": axis}
    solid.update(dims_mm=dims, frame=frame)
    out: dict = {"objects": [{"name": str(s.get("object", "object")), "solid": solid}]}
    if s.get("finger_set") and s.get("bending_deg") is not None:
        out["fingers"] = {
            "finger_set": str(s["finger_set"]),
            "bending_deg": float(s["bending_deg"]),
            "pivot_deg": [float(p) for p in s.get("pivot_deg", (0.0, 0.0))],
        }
    if s.get("approach_roll_deg"):
        out["approach_roll_deg"] = float(s["approach_roll_deg"])
    return out


def _supports(s: dict) -> dict:
    sup = [
        {"step": int(st["step"]), "distance_mm": float(st["support_mm"])}
        for st in s.get("steps", ())
        if st.get("kind") == "brace" and "support_mm" in st
    ]
    return {"supports": sup} if sup else {}


def _targets(s: dict) -> dict:
    out: dict = {}
    if s.get("targets"):
        out["targets"] = [
            {
                "name": str(t["name"]),
                "tip_mm": [float(v) for v in t["tip_mm"]],
                "tolerance_mm": float(t["tolerance_mm"]),
            }
            for t in s["targets"]
        ]
    if s.get("order"):
        out["order"] = [str(o) for o in s["order"]]
    return out
