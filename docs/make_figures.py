"""Every figure the CLI writes, regenerated for the README (run from the project root).

Run: ``python docs/make_figures.py [--out docs/figures] [--only NAME,...]``. Each figure is
made by the CLI itself (``vine-plan ... --plot`` / ``-o``), exactly as a user makes it; the
3D viewer's frames come from ``vine-plan view --screenshot`` (needs Chromium).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def jobs(out: Path, tmp: Path) -> dict[str, list[list[str]]]:
    """Figure name -> the CLI calls that make it (the last writes the figure)."""
    plan, log = tmp / "strawberry.json", tmp / "run.jsonl"
    grasp = ["grasp", "problems/grasp/strawberry.toml", "-o", str(plan), "--plot", str(out / "grasp.png")]
    return {
        "grasp": [grasp],
        "task_bracing": [["task", "problems/tasks/bracing.toml", "--plot", str(out / "task_bracing.png")]],
        "task_sequential_deployment": [
            ["task", "problems/tasks/sequential_deployment.toml", "--plot", str(out / "task_sequential_deployment.png")]
        ],
        "task_stacking": [["task", "problems/tasks/stacking.toml", "--plot", str(out / "task_stacking.png")]],
        "task_pipe_inspection": [
            ["task", "problems/tasks/pipe_inspection.toml", "--plot", str(out / "task_pipe_inspection.png")]
        ],
        "deliver": [["deliver", "problems/delivery/paper_two_payloads.toml", "--plot", str(out / "deliver.png")]],
        "log": [
            grasp[:4],
            ["run", str(plan), "--fast", "--log", str(log), "--inject", "following-error@12"],
            ["log", "plot", str(log), "-o", str(out / "log.png")],
        ],
        "maps": [["maps", "--finger", "fingers_120", "-o", str(out / "maps.png")]],
        "view_grasp": [grasp[:4], ["view", str(plan), "--screenshot", str(out / "view_grasp.png"), "--at", "21"]],
        "view_task": [
            ["view", "problems/tasks/bracing.toml", "--screenshot", str(out / "view_task.png"), "--at", "40"]
        ],
    }


def main() -> None:
    """Make the figures named by ``--only`` (default: all)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures"))
    ap.add_argument("--only", default="", help="comma-separated figure names")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="vine_plan_figures_") as t:
        todo = jobs(out.resolve(), Path(t))
        for name in [n for n in args.only.split(",") if n] or list(todo):
            for call in todo[name]:
                cmd = [sys.executable, "-m", "vine_plan.cli", *call]
                r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
                if r.returncode not in (0, 4) or (call[0] != "run" and r.returncode):
                    raise SystemExit(f"{name}: vine-plan {' '.join(call)} failed ({r.returncode}): {r.stderr.strip()}")
            print(f"{name}: {out / (name + '.png')}")


if __name__ == "__main__":
    main()
