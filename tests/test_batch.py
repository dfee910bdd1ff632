"""Batch planning on a local pool and on Ray (issue 6)."""

import json
import os
from pathlib import Path

import pytest

from vine_plan.batch import RESULT_KEYS, expand, run_batch
from vine_plan.cli import main

FILES = expand("problems")


def _strip(rows):
    return [{k: r[k] for k in RESULT_KEYS} for r in rows]


def test_local_pool_solves_every_problem_in_order():
    """Each problem file gets a row, in input order, with its kind."""
    rows = run_batch(FILES, "local", workers=2)
    assert [r["problem"] for r in rows] == [str(f) for f in FILES]
    kinds = {r["kind"] for r in rows}
    assert {"grasp", "delivery", "task"} <= kinds <= {"grasp", "delivery", "task", "robot", "kinematics", "design"}
    assert all(r["summary"] or r["reason"] for r in rows)


@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time under xdist
def test_results_are_identical_on_one_or_two_workers_and_on_ray():
    """Whichever engine ran them, the results agree (timings aside)."""
    one = _strip(run_batch(FILES, "local", workers=1))
    two = _strip(run_batch(FILES, "local", workers=2))
    assert one == two
    if os.environ.get("VINE_PLAN_REQUIRE_RAY") != "1":
        pytest.importorskip("ray")
    ray_rows = _strip(run_batch(FILES, "ray", workers=2))
    assert ray_rows == one


@pytest.mark.xdist_group("ray")
def test_a_local_ray_clusters_workers_run_at_the_drivers_priority():
    """Ray nices its workers to 15 by default: beside other work on the machine they barely run while
    the driver waits. The cluster vine_plan starts runs them at niceness 0, as the local pool's."""
    if os.environ.get("VINE_PLAN_REQUIRE_RAY") != "1":
        pytest.importorskip("ray")

    def niceness(path, robot_file):  # a closure: Ray ships it by value
        return {"problem": str(path), "nice": os.nice(0)}

    rows = run_batch(FILES[:2], "ray", workers=2, fn=niceness)
    assert [r["nice"] for r in rows] == [os.nice(0)] * 2


def test_cli_batch_json_and_csv(tmp_path, capsys):
    """`batch --json` reports results and throughput; --csv writes the table."""
    csv = tmp_path / "r.csv"
    assert main(["batch", "problems/delivery", "--json", "--csv", str(csv)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["results"][0]["kind"] == "delivery" and d["problems_per_s"] > 0
    assert csv.read_text().startswith("problem,kind,status,feasible")
    assert main(["batch", "no/such/*.toml"]) == 2


def test_batch_reports_skipped_and_errors_per_row(tmp_path, capsys):
    """A robot file and a suite evaluation are `skipped`, a malformed file is an `error` row; the rest still run."""
    import shutil

    shutil.copy("problems/grasp/strawberry.toml", tmp_path / "a.toml")
    shutil.copy("problems/kinematics/H.toml", tmp_path / "b.toml")
    shutil.copy("vine_plan/robots/prototype.toml", tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text('schema = "vine_plan.object/1"\nshape = "sphere"\ndiameter_mm = "40"\n')
    (tmp_path / "e.toml").write_bytes(b"\xff\xfe")
    assert main(["batch", str(tmp_path), "--json"]) == 2
    d = json.loads(capsys.readouterr().out)
    status = {Path(r["problem"]).name: r["status"] for r in d["results"]}
    assert status == {
        "a.toml": "solved",
        "b.toml": "skipped",
        "c.toml": "skipped",
        "d.toml": "error",
        "e.toml": "error",
    }
    assert d["counts"] == {"solved": 1, "infeasible": 0, "error": 2, "skipped": 2}
    reasons = {Path(r["problem"]).name: r["reason"] for r in d["results"]}
    assert "diameter_mm = '40'" in reasons["d.toml"] and "not UTF-8" in reasons["e.toml"]
    assert d["exit_code"] == 2 and "d.toml" in d["error"] and "e.toml" in d["error"]


@pytest.mark.parametrize("n, workers", [(0, 1), (1, 1), (7, 2), (60, 2), (200, 2), (5000, 8), (100_000, 3)])
def test_chunks_cover_every_problem_once_in_order(n, workers):
    from vine_plan.batch import chunks

    parts = chunks(n, workers)
    assert [i for part in parts for i in part] == list(range(n))
    assert all(1 <= len(p) <= 16 for p in parts)
    if n >= 64 * workers:
        assert len(parts) >= 32 * workers or max(len(p) for p in parts) == 16  # the workers stay balanced


def test_startup_is_reported_apart_from_solving(capsys):
    timing: dict = {}
    rows = run_batch(expand("problems/delivery"), "local", workers=2, timing=timing)
    assert len(rows) == 3 and timing["startup_s"] >= 0 and timing["solve_s"] > 0
    assert main(["batch", "problems/delivery", "--workers", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["startup_s"] >= 0 and d["solve_s"] > 0
    assert d["problems_per_s"] == pytest.approx(len(d["results"]) / d["solve_s"], rel=0.01)
