"""The benchmark suite runner (issue 8)."""

import json
import os
import shutil

import pytest

from vine_plan.cli import main


def test_the_whole_suite_passes(capsys):
    """`vine-plan bench` passes on the whole suite, with the JSON keys documented."""
    code = main(["bench", "problems", "--json", "--workers", "2"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0, [p for p in d["problems"] if not p["passed"]]
    assert d["summary"]["failed"] == 0 and d["summary"]["passed"] == len(d["problems"]) >= 25
    assert {"name", "kind", "passed", "solve_time_ms"} <= set(d["problems"][0])
    assert {"passed", "failed", "p50_ms", "p95_ms"} <= set(d["summary"])
    assert {p["kind"] for p in d["problems"]} >= {"grasp", "delivery", "task", "kinematics", "design"}


@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time under xdist
def test_the_suite_passes_on_ray(capsys):
    """The same whole-suite run on the Ray engine (a local cluster) passes too."""
    if os.environ.get("VINE_PLAN_REQUIRE_RAY") != "1":
        pytest.importorskip("ray")
    code = main(["bench", "problems", "--engine", "ray", "--workers", "2", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["summary"]["failed"] == 0


def test_a_changed_expectation_fails_naming_the_problem(tmp_path, capsys):
    """Editing one problem's expected outcome (in a temporary copy) makes the runner fail with its name."""
    shutil.copytree("problems/grasp", tmp_path / "grasp")
    f = tmp_path / "grasp" / "strawberry.toml"
    text = f.read_text()
    assert "expected = { feasible = true" in text
    f.write_text(text.replace("expected = { feasible = true", "expected = { feasible = false"))
    assert main(["bench", str(tmp_path / "grasp")]) == 1
    out = capsys.readouterr()
    assert "strawberry.toml" in out.err and "FAIL" in out.out


def test_update_readme_rewrites_only_its_section(tmp_path, capsys):
    """--update-readme replaces the text between the markers."""
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- bench:start -->\nold\n<!-- bench:end -->\noutro\n")
    assert main(["bench", "problems/delivery", "--update-readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("intro\n") and text.endswith("outro\n") and "old" not in text
    assert "| problem | kind | expected | got | metric | ms |" in text


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda t: t.replace("expected = { feasible = true", "expected = { feasiblex = true"), "feasiblex"),
        (lambda t: t.replace("friction = 0.5", 'friction = "0.5"'), "friction = '0.5'"),
        (lambda t: t + "\n[[[[oops", "not valid TOML"),
        (lambda t: t.replace('"fingers_120/', '"fingers_12/', 1), "unknown finger set 'fingers_12'"),
    ],
)
def test_a_malformed_problem_is_a_fail_row_and_the_rest_still_run(tmp_path, capsys, edit, needle):
    """One malformed problem is a FAIL row naming it and its error; every other problem is still evaluated."""
    shutil.copy("problems/grasp/strawberry.toml", tmp_path / "good.toml")
    src = "problems/grasp/plastic_screw.toml"
    text = open(src, encoding="utf-8").read()
    assert edit(text) != text
    (tmp_path / "bad.toml").write_text(edit(text))
    code = main(["bench", str(tmp_path), "--json", "--workers", "1"])
    d = json.loads(capsys.readouterr().out)
    rows = {os.path.basename(r["name"]): r for r in d["problems"]}
    assert code == 1 and d["exit_code"] == 1 and "bad.toml" in d["error"]
    assert rows["good.toml"]["passed"] and not rows["bad.toml"]["passed"]
    assert rows["bad.toml"]["got"].startswith("error:") and needle in rows["bad.toml"]["got"]


def test_a_known_disagreement_is_reported_apart_never_as_a_pass(tmp_path, capsys):
    """A problem whose model outcome differs from the paper's only in the keys its
    known_disagreement names is `disagrees (known)` with its reason: not a pass, counted apart, and
    the suite does not fail on it; a difference in any other key still fails; a known disagreement
    that no longer occurs says so."""
    text = open("problems/grasp/beach_ball.toml", encoding="utf-8").read()
    assert "expected = { feasible = false" in text
    wrong = text.replace("expected = { feasible = false", "expected = { feasible = true")
    reason = 'reason = "the model cannot enclose it although the paper held it (test)"'
    (tmp_path / "known.toml").write_text(wrong + f'\nknown_disagreement = {{ keys = ["feasible"], {reason} }}\n')
    (tmp_path / "other.toml").write_text(
        wrong.replace('enclosure_reason = "exceeds the largest enclosable"', 'enclosure_reason = "no such words"')
        + f'\nknown_disagreement = {{ keys = ["feasible"], {reason} }}\n'
    )
    (tmp_path / "gone.toml").write_text(text + f'\nknown_disagreement = {{ keys = ["feasible"], {reason} }}\n')
    code = main(["bench", str(tmp_path), "--json", "--workers", "1"])
    d = json.loads(capsys.readouterr().out)
    rows = {os.path.basename(r["name"]): r for r in d["problems"]}
    assert rows["known.toml"]["status"] == "disagrees (known)" and not rows["known.toml"]["passed"]
    assert "the model cannot enclose it" in rows["known.toml"]["got"]
    assert rows["other.toml"]["status"] == "FAIL"
    assert rows["gone.toml"]["status"] == "pass" and "no longer occurs" in rows["gone.toml"]["got"]
    assert d["summary"]["disagrees_known"] == 1 and d["summary"]["failed"] == 1 and d["summary"]["passed"] == 1
    assert code == 1 and "other.toml" in d["error"] and "known.toml" not in d["error"]
    (tmp_path / "other.toml").unlink()
    assert main(["bench", str(tmp_path)]) == 0
    assert "1 disagree (known)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ('{ keys = ["mode"], reason = "a long enough reason for the test" }', "'mode' is not a key"),
        ('{ keys = ["feasible"], reason = "short" }', "must say why"),
    ],
)
def test_a_known_disagreement_must_name_expected_keys_and_a_reason(tmp_path, capsys, table, needle):
    """known_disagreement may only cover keys of the file's expected table, with a written reason."""
    text = open("problems/grasp/beach_ball.toml", encoding="utf-8").read()
    (tmp_path / "bad.toml").write_text(text + f"\nknown_disagreement = {table}\n")
    main(["bench", str(tmp_path), "--json", "--workers", "1"])
    d = json.loads(capsys.readouterr().out)
    assert needle in d["problems"][0]["got"]
