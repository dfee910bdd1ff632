"""Every long-running command stops on SIGINT and SIGTERM within 2 s and reports (issue 25),
also when started as a background job of a script, which inherits SIGINT ignored."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
VP = [sys.executable, "-m", "vine_plan.cli"]
WITHIN_S = 2.0


def _background(cmd, **kw):
    """As `cmd &` in a non-interactive shell starts it: SIGINT ignored."""
    return subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
        **kw,
    )


def _stop(proc, sig) -> tuple[float, str, str]:
    t = time.monotonic()
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    return time.monotonic() - t, out, err


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    from vine_plan.models.kinematics import TipState
    from vine_plan.planning.builder import PlanBuilder
    from vine_plan.robot import default_robot

    robot = default_robot()
    h = TipState.home(robot)
    b = PlanBuilder(robot, h)
    b.move("move", TipState(h.tip_m + np.array([0.0, 0.0, 0.05]), 0.0))
    return b.build("task").save(tmp_path_factory.mktemp("sig") / "plan.json")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_viewer_stops_and_reports(plan_file, sig):
    from vine_plan.view.server import free_port

    pytest.importorskip("viser")
    proc = _background([*VP, "view", str(plan_file), "--port", str(free_port()), "--duration", "120", "--json"])
    assert "viewer at" in proc.stderr.readline()
    took, out, err = _stop(proc, sig)
    assert took < WITHIN_S, f"{took:.2f} s"
    assert proc.returncode == 0, err
    assert json.loads(out)["stopped_by"] == sig.name


@pytest.mark.parametrize(
    ("command", "sig"),
    [("batch", signal.SIGINT), ("batch", signal.SIGTERM), ("bench", signal.SIGTERM)],
    ids=["batch-SIGINT", "batch-SIGTERM", "bench-SIGTERM"],
)
def test_batch_and_bench_stop_their_workers_and_say_how_far_they_got(command, sig):
    proc = _background([*VP, command, "problems/grasp", "--workers", "2", "--json"])
    time.sleep(4.0)  # the workers are up and solving
    took, out, err = _stop(proc, sig)
    assert took < WITHIN_S, f"{took:.2f} s"
    assert proc.returncode == 130
    d = json.loads(out)
    assert d["exit_code"] == 130 and d["error"].startswith(f"interrupted ({sig.name}")
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 1 + err.count("CasADi")


def test_cache_fill_stops_while_it_builds(tmp_path):
    """The CasADi build (which holds the interpreter in C++) runs in a child process group that the
    command kills at once."""
    env = dict(os.environ, VINE_PLAN_CACHE_DIR=str(tmp_path / "cache"))
    proc = _background([*VP, "cache", "fill", "--json"], env=env)
    time.sleep(4.0)  # into the build
    assert proc.poll() is None, "cache fill ended before the signal: the test would prove nothing"
    took, out, _err = _stop(proc, signal.SIGTERM)
    assert took < WITHIN_S, f"{took:.2f} s"
    assert proc.returncode == 130 and json.loads(out)["error"] == "interrupted (SIGTERM)"
    time.sleep(0.5)
    assert not _with_env(env["VINE_PLAN_CACHE_DIR"]), "build processes (child, compilers) left running"
    assert not list((tmp_path / "cache").rglob(".compile-*")), "the build's work directories were left"


def _with_env(value: str) -> list[int]:
    """Processes whose environment holds ``value``."""
    out = []
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and value.encode() in (d / "environ").read_bytes():
                out.append(int(d.name))
        except OSError:
            continue
    return out
