"""SIGKILL drills: a host killed at random instants of a plan's motion, then ``run --resume``.

For each backend, N kills at instants drawn uniformly over the plan's run time (the log's tick
time, so every kill lands mid-stream): the host is SIGKILLed there, and ``run --resume`` (no
``--confirm-home``) must finish the plan. Each resumed run's final tip error must be the
uninterrupted run's within 0.5 mm.

- ``sim``: the digital twin in the host's process; the kill run in real time, the resume and the
  uninterrupted run ``--fast``. The twin's truth comes back from the state file's twin section.
- ``drives``: simulated drives in their own process (``vine-plan sim-drives`` on udp_multicast),
  fresh for every kill; they outlive the host, and the resume takes their counts. The tip error is
  the drives' twin's, from their status file.

    python benchmarks/crash_drill.py [--kills 20] [--backends sim drives] [--seed 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vine_plan.exec.telemetry import run_time_s

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "vine_plan.cli"]


def kill_at(cmd: list[str], log: Path, at_s: float) -> float:
    """Start ``cmd``, SIGKILL it once its log reached run time ``at_s``; the run time it reached."""
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 120
    while run_time_s(log) < at_s and p.poll() is None and time.monotonic() < end:
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    return run_time_s(log)


class SimDrives:
    """``vine-plan sim-drives`` in its own process."""

    def __init__(self, plan: Path, work: Path, port: int) -> None:
        self.channel = f"239.74.163.2:{port}"
        self.status = work / f"drives_{port}.json"
        self.proc = subprocess.Popen([*CLI, "sim-drives", str(plan), "--channel", self.channel, "--status",
                                      str(self.status)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)  # fmt: skip
        end = time.monotonic() + 60
        while not self.status.exists() and time.monotonic() < end:
            time.sleep(0.05)

    def host(self, plan: Path, *args: str) -> list[str]:
        """A host's command on these drives."""
        return [*CLI, "run", str(plan), "--backend", "canopen", "--interface", "udp_multicast", "--channel",
                self.channel, *args]  # fmt: skip

    def stop(self) -> dict:
        """Stop them; their last status."""
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=30)
        return json.loads(self.status.read_text())


def tip_error_mm(end_tip_m, status: dict) -> float:
    """The drives' twin's tip error against the plan's end [mm]."""
    return float(np.linalg.norm(np.array(status["true_tip_mm"]) / 1e3 - end_tip_m)) * 1e3


def run_json(cmd: list[str]) -> tuple[int, dict, str]:
    """Exit code, JSON summary, stderr's last line."""
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    try:
        out = json.loads(r.stdout)
    except json.JSONDecodeError:
        out = {}
    return r.returncode, out, (r.stderr.strip().splitlines() or [""])[-1]


def drill_sim(plan: Path, work: Path, instants: list[float]) -> list[dict]:
    """Kills on the twin."""
    _, clean, _ = run_json([*CLI, "run", str(plan), "--fast", "--json"])
    e0 = clean["final_tip_error_mm"]
    rows = []
    for i, at in enumerate(instants):
        state, log = work / f"sim_{i}.json", work / f"sim_{i}.jsonl"
        reached = kill_at([*CLI, "run", str(plan), "--state", str(state), "--log", str(log)], log, at)
        code, out, err = run_json([*CLI, "run", str(plan), "--state", str(state), "--resume", "--fast", "--json"])
        e = out.get("final_tip_error_mm")
        ok = code == 0 and out.get("succeeded") and e is not None and abs(e - e0) <= 0.5
        rows.append({"backend": "sim", "kill_at_s": round(reached, 2), "exit": code, "tip_error_mm": e,
                     "uninterrupted_mm": e0, "ok": bool(ok), "why": "" if ok else err})  # fmt: skip
    return rows


def drill_drives(plan: Path, work: Path, instants: list[float], end_tip_m) -> list[dict]:
    """Kills of a host on simulated drives in their own process."""
    ref = SimDrives(plan, work, 43500)
    code, _, err = run_json(ref.host(plan, "--confirm-home", "--json"))
    e0 = tip_error_mm(end_tip_m, ref.stop())
    if code != 0:
        raise SystemExit(f"the uninterrupted run on the simulated drives failed: {err}")
    rows = []
    for i, at in enumerate(instants):
        drives = SimDrives(plan, work, 43501 + i)
        state, log = work / f"drives_{i}.json", work / f"drives_{i}.jsonl"
        try:
            reached = kill_at(drives.host(plan, "--confirm-home", "--state", str(state), "--log", str(log)), log, at)
            time.sleep(0.5)  # the drives notice the lost heartbeat and stop
            code, out, err = run_json(drives.host(plan, "--state", str(state), "--resume", "--json"))
        finally:
            e = tip_error_mm(end_tip_m, drives.stop())
        ok = code == 0 and out.get("succeeded") and abs(e - e0) <= 0.5
        rows.append({"backend": "drives", "kill_at_s": round(reached, 2), "exit": code, "tip_error_mm": round(e, 4),
                     "uninterrupted_mm": round(e0, 4), "ok": bool(ok), "why": "" if ok else err})  # fmt: skip
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--backends", nargs="+", default=["sim", "drives"], choices=["sim", "drives"])
    ap.add_argument("--seed", type=int, default=1, help="seed of the kill instants")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    from vine_plan.plan import load_plan
    from vine_plan.robot import load_robot

    work = Path(tempfile.mkdtemp(prefix="vine_crash_"))
    plan = work / "plan.json"
    subprocess.run([*CLI, "grasp", str(ROOT / "problems/grasp/strawberry.toml"), "-o", str(plan)], check=True,
                   capture_output=True)  # fmt: skip
    p = load_plan(plan, load_robot(None))
    rng = random.Random(a.seed)
    rows = []
    for backend in a.backends:
        instants = sorted(rng.uniform(0.1, p.duration_s - 0.1) for _ in range(a.kills))
        if backend == "sim":
            got = drill_sim(plan, work, instants)
        else:
            got = drill_drives(plan, work, instants, p.segments[-1].end.state.tip_m)
        for r in got:
            if not a.json:
                print(f"{r['backend']:<7} kill at {r['kill_at_s']:6.2f} s  exit {r['exit']}  tip error "
                      f"{r['tip_error_mm']} mm (uninterrupted {r['uninterrupted_mm']})  "
                      f"{'ok' if r['ok'] else 'FAIL ' + r['why']}", flush=True)  # fmt: skip
        rows += got
    summary = {b: f"{sum(r['ok'] for r in rows if r['backend'] == b)}/{sum(r['backend'] == b for r in rows)}"
               for b in a.backends}  # fmt: skip
    if a.json:
        print(json.dumps({"plan_duration_s": p.duration_s, "summary": summary, "kills": rows}, indent=1))
    else:
        print(f"plan {p.duration_s:.1f} s; resumed to the uninterrupted tip error within 0.5 mm: {summary}")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
