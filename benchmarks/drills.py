"""Every drill on every backend, through the CLI, at several times.

For each backend (``sim --fast``, ``canopen --simulate-drives`` in real time) and each fault
(``vine_plan.exec.result.FAULTS`` and SIGTERM) at each time, a grasp plan is run with
``--log`` and ``--state``; the drill passes when the run ends in the fault's status with
``standstill_confirmed``, the log ends with its summary record, and the state's counts are
the drives' final counts. Then stop, resume, stop, resume on the twin without drift: the
plan must finish once, with the final tip error of an uninterrupted run.

    python benchmarks/drills.py [--times 1.0 3.0] [--backends sim canopen] [--faults F ...]
                                [--plain N] [--busy K] [--no-resume]

``--plain N`` runs the plan N times uninterrupted first (each must succeed); ``--busy K`` keeps K
spinning processes beside everything (the loaded machine of issue 25).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vine_plan.exec.result import FAULTS

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "vine_plan.cli"]
STATUS = {
    "heartbeat-loss": "aborted_by_drive_fault",
    "drive-fault": "aborted_by_drive_fault",
    "following-error": ("path_tolerance_violated", "aborted_by_drive_fault"),
    "operator-stop": "stopped_by_operator",
    "nmt-stop": "aborted_by_drive_fault",
    "stale-tpdo": "aborted_by_drive_fault",
    "pressure-stuck": "pressure_tolerance_violated",
    "exception": "aborted_by_error",
    "host-stall": "succeeded",  # 200 ms: the twin's physics follows the loop; IPM rides it out
    "SIGTERM": "stopped_by_operator",
}
BACKEND = {
    "sim": ["--backend", "sim", "--fast"],
    "canopen": ["--backend", "canopen", "--simulate-drives", "--confirm-home"],
}


def drill(plan: Path, backend: str, fault: str, at: float, work: Path) -> str:
    """'' when the drill behaved, else what went wrong."""
    log, state = work / f"{backend}_{fault}_{at}.jsonl", work / f"{backend}_{fault}_{at}.json"
    cmd = [*CLI, "run", str(plan), *BACKEND[backend], "--log", str(log), "--state", str(state), "--json"]
    if backend == "canopen":
        cmd += ["--channel", f"drill_{fault}_{at}_{time.monotonic_ns()}"]
    if fault != "SIGTERM":
        cmd += ["--inject", f"{fault}@{at}" + (":200" if fault == "host-stall" else "")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        out, err = r.stdout, r.stderr
    else:
        if backend == "sim":
            cmd.remove("--fast")  # real time, so the signal lands mid-run
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(at + (1.5 if backend == "canopen" else 0.8))  # bring-up, then the drill time
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    if "Traceback" in err:
        return "traceback: " + err.strip().splitlines()[-1]
    try:
        s = json.loads(out)
    except json.JSONDecodeError:
        return f"no JSON on stdout: {err.strip()[:160]}"
    if fault == "exception":  # the CLI reports the internal error; the run's record is in the log
        s = json.loads(log.read_text().strip().splitlines()[-1])
    want = STATUS[fault]
    want = want if isinstance(want, tuple) else (want,)
    if s.get("status") not in want:
        return f"status {s.get('status')} ({s.get('reason')}), expected {'/'.join(want)}"
    if fault == "host-stall" and s.get("longest_loop_gap_ms", 0) < (200 if backend == "canopen" else 0):
        return f"the stall did not happen: longest loop gap {s.get('longest_loop_gap_ms')} ms"
    if not s.get("standstill_confirmed"):
        return f"standstill not confirmed: drives {s.get('drives')}"
    last = json.loads(log.read_text().strip().splitlines()[-1])
    if last.get("type") != "summary":
        return "the log does not end with its summary"
    st = json.loads(state.read_text())
    if list(st["counts"].values()) != list(s["measured_counts"].values()):
        return f"state counts {st['counts']} != drives {s['measured_counts']}"
    return ""


def stop_resume(plan: Path, work: Path) -> str:
    """Stop at 3 s, resume, stop 4 s into the rest, resume: finishes once, tip error as uninterrupted."""
    state = work / "resume.json"
    base = [*CLI, "run", str(plan), "--fast", "--drift-scale", "0", "--json"]
    whole = json.loads(subprocess.run(base, capture_output=True, text=True).stdout)
    runs = [
        [*base, "--state", str(state), "--inject", "operator-stop@3"],
        [*base, "--state", str(state), "--resume", "--inject", "operator-stop@4"],
        [*base, "--state", str(state), "--resume"],
    ]
    outs = [json.loads(subprocess.run(c, capture_output=True, text=True).stdout) for c in runs]
    st = json.loads(state.read_text())
    again = subprocess.run([*base, "--state", str(state), "--resume"], capture_output=True, text=True)
    if [o["status"] for o in outs] != ["stopped_by_operator", "stopped_by_operator", "succeeded"]:
        return f"statuses {[o['status'] for o in outs]}"
    if st["status"] != "succeeded" or again.returncode != 2:
        return f"after the end: state {st['status']}, a further resume exits {again.returncode}"
    e0, e1 = whole["final_tip_error_mm"], outs[-1]["final_tip_error_mm"]
    if e1 is None or abs(e1 - e0) > 0.5:
        return f"final tip error {e1} mm after resumes vs {e0} mm uninterrupted"
    return ""


def plain(plan: Path, backend: str, i: int, work: Path) -> str:
    """'' when an uninterrupted run succeeds with a confirmed standstill, else why not."""
    cmd = [*CLI, "run", str(plan), *BACKEND[backend], "--state", str(work / f"plain_{backend}_{i}.json"), "--json"]
    if backend == "canopen":
        cmd += ["--channel", f"plain_{i}_{time.monotonic_ns()}"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    try:
        s = json.loads(r.stdout)
    except json.JSONDecodeError:
        return f"no JSON on stdout: {r.stderr.strip()[:160]}"
    return "" if s.get("succeeded") else f"status {s.get('status')} ({s.get('reason')})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--times", type=float, nargs="+", default=[1.0, 3.0])
    ap.add_argument("--backends", nargs="+", default=["sim", "canopen"], choices=sorted(BACKEND))
    ap.add_argument("--faults", nargs="+", default=[*FAULTS, "SIGTERM"], choices=[*FAULTS, "SIGTERM"])
    ap.add_argument("--plain", type=int, default=0, help="uninterrupted runs per backend first (must succeed)")
    ap.add_argument("--busy", type=int, default=0, help="busy processes (a spinning loop each) beside the drills")
    ap.add_argument("--no-resume", action="store_true", help="skip the stop/resume chain on the twin")
    a = ap.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    try:
        return _drills(a)
    finally:
        for p in busy:
            p.kill()


def _drills(a) -> int:
    work = Path(tempfile.mkdtemp(prefix="vine_drills_"))
    plan = work / "plan.json"
    subprocess.run([*CLI, "grasp", str(ROOT / "problems/grasp/strawberry.toml"), "-o", str(plan)], check=True,
                   capture_output=True)  # fmt: skip
    bad = 0
    if a.busy:
        print(f"beside {a.busy} busy processes", flush=True)
    for backend in a.backends:
        for i in range(a.plain):
            why = plain(plan, backend, i, work)
            bad += bool(why)
            print(f"{backend:<8}{'plain run':<16}{i + 1:>6d}    {'ok' if not why else 'FAIL: ' + why}", flush=True)
        for fault in a.faults:
            for at in a.times if fault != "pressure-stuck" else (1.0, 11.6):  # pressures change from 11.5 s
                why = drill(plan, backend, fault, at, work)
                bad += bool(why)
                print(f"{backend:<8}{fault:<16}{at:>6.1f} s  {'ok' if not why else 'FAIL: ' + why}", flush=True)
    if not a.no_resume:
        why = stop_resume(plan, work)
        bad += bool(why)
        print(f"stop/resume/stop/resume on the twin: {'ok' if not why else 'FAIL: ' + why}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
