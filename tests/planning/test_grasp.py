"""The grasp planner against the paper's outcomes and its own claims (issue 4)."""

import json
from pathlib import Path

import numpy as np
import pytest

from vine_plan.cli import main
from vine_plan.errors import InvalidInputError
from vine_plan.models.kinematics import TipState, encoder_counts, travel_to_counts
from vine_plan.models.membrane import state_violations
from vine_plan.models.objects import load_object
from vine_plan.plan import MOTOR_RATE_HZ, limit_violations, load_plan
from vine_plan.planning.grasp import plan_grasp, recheck_grasp
from vine_plan.robot import AXES, default_robot, parse_robot

R = default_robot()
PROBLEMS = sorted(Path("problems/grasp").glob("*.toml"))
RESULTS = {p.stem: plan_grasp(R, load_object(p)) for p in PROBLEMS}


def _cand(res, finger_set, mode):
    return next(c for c in res.candidates if c.finger_set == finger_set and c.mode == mode)


def test_every_table_s2_object_gets_an_answer_with_reasons():
    """Each object has four candidates, each with a status and a reason; the choice says why."""
    for name, res in RESULTS.items():
        assert len(res.candidates) == 4, name
        assert all(c.reason for c in res.candidates), name
        assert res.why, name


def test_beach_ball_cannot_be_enclosed():
    """The 200 mm ball exceeds the enclosure limit of both finger sets (paper Fig. 6C)."""
    res = RESULTS["ball"]
    for fs in ("fingers_120", "fingers_70"):
        c = _cand(res, fs, "enclosure")
        assert not c.feasible and "exceeds the largest enclosable" in c.reason


def test_screwdriver_slips_by_rotation_in_a_fingertip_grasp():
    """The screwdriver's offset mass defeats the fingertip contacts' torsion (paper Fig. 6B)."""
    c = _cand(RESULTS["screwdriver"], "fingers_120", "fingertip")
    assert not c.feasible and "rotational slip" in c.reason


@pytest.mark.parametrize("name", ["strawberry", "plastic_screw"])
def test_strawberry_and_plastic_screw_are_held(name):
    """Objects the paper retained get a feasible grasp and a plan."""
    res = RESULTS[name]
    assert res.feasible and res.force.holds_weight and res.force.margin_n > 0


@pytest.mark.parametrize("name", [p.stem for p in PROBLEMS])
def test_expected_outcomes_in_the_problem_files(name):
    """Each problem's `expected` entry holds."""
    obj = load_object(f"problems/grasp/{name}.toml")
    res = RESULTS[name]
    exp = obj.expected or {}
    if "feasible" in exp:
        assert res.feasible == exp["feasible"], res.why
    if "fingertip_reason" in exp:
        assert all(
            exp["fingertip_reason"] in c.reason
            for c in res.candidates
            if c.mode == "fingertip" and c.finger_set == "fingers_120"
        )
    if "enclosure_reason" in exp:
        assert all(exp["enclosure_reason"] in c.reason for c in res.candidates if c.mode == "enclosure")


FEASIBLE = [n for n, r in RESULTS.items() if r.feasible]


@pytest.mark.parametrize("name", FEASIBLE)
def test_feasible_plans_satisfy_every_claim(name):
    """Re-checked outside the optimizer: the grasp holds every constraint it claims; every
    segment end is feasible; setpoints respect velocity, acceleration and jerk; all axes of a
    segment finish together; counts follow from the kinematics."""
    res = RESULTS[name]
    plan = res.plan
    assert recheck_grasp(R, res.obj, res.chosen) == []
    assert limit_violations(plan, R) == []
    dt = 1.0 / MOTOR_RATE_HZ
    x = plan.motor_travel_mm * 1e-3
    assert np.all(np.abs(np.diff(x, 2, axis=0)) / dt**2 <= np.array(R.acceleration_m_s2) * (1 + 1e-6) + 1e-6)
    assert np.all(np.abs(np.diff(x, 3, axis=0)) / dt**3 <= np.array(R.jerk_m_s3) * (1 + 1e-6) + 1e-3)
    assert (plan.motor_counts == travel_to_counts(R, x)).all()
    for seg in plan.segments:
        end = TipState(np.array(seg.end["tip_mm"]) * 1e-3, seg.end["zeta_mm"] * 1e-3)
        assert state_violations(R, end) == [], seg.kind
        assert [seg.end["counts"][a] for a in AXES] == encoder_counts(R, end).tolist()
        i0 = round(seg.t_start_s / dt)
        i1 = round((seg.t_start_s + seg.duration_s) / dt)
        piece = x[i0 : i1 + 1]
        moving = np.abs(piece[-1] - piece[0]) > 1e-9
        if moving.any():
            frac = (piece[:, moving] - piece[0, moving]) / (piece[-1, moving] - piece[0, moving])
            assert np.max(np.ptp(frac, axis=1)) < 1e-6, seg.kind  # all axes at the same fraction: finish together


def test_fingers_inflate_only_once_seated():
    """The finger channel stays at zero until the inflate segment, after the advance."""
    res = RESULTS["strawberry"]
    plan = res.plan
    ch = R.tool(res.chosen.finger_set).pressure_channel
    j = plan.pressure_channels.index(ch)
    inflate = next(s for s in plan.segments if s.kind == "inflate")
    kinds = [s.kind for s in plan.segments]
    assert kinds.index("advance") < kinds.index("inflate") < kinds.index("carry") < kinds.index("release")
    before = plan.pressure_t_s < inflate.t_start_s - 1e-9
    assert np.all(plan.pressure_kpa[before, j] == 0)
    assert plan.pressure_kpa[:, j].max() == pytest.approx(res.chosen.finger_pressure_pa / 1e3, rel=1e-6)


def test_plan_file_round_trips_and_refuses_another_robot(tmp_path):
    """A saved plan loads back identical; loading it for another robot description is refused."""
    plan = RESULTS["strawberry"].plan
    f = plan.save(tmp_path / "p.json")
    back = load_plan(f, R)
    assert json.dumps(back.to_dict(), sort_keys=True) == json.dumps(plan.to_dict(), sort_keys=True)
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("vine_plan") / "robots" / "prototype.toml").read_text())
    d["body"]["radius_mm"] = 60.0
    other = parse_robot(d, "other.toml")
    with pytest.raises(InvalidInputError, match="made for robot 'paper-prototype'"):
        load_plan(f, other)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("{}", "schema"),
        ('{"schema": "vine_plan.plan/1"}', "missing field 'robot'"),
        ("not json", "not valid JSON"),
    ],
)
def test_bad_plan_files(tmp_path, text, needle):
    """Broken plan files are one-line errors."""
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(InvalidInputError, match=needle):
        load_plan(f)


def test_cli_grasp_json_and_plot(tmp_path, capsys):
    """`grasp --json` has the summary keys; -o writes a loadable plan; --plot a PNG."""
    out, png = tmp_path / "plan.json", tmp_path / "g.png"
    code = main(["grasp", "problems/grasp/strawberry.toml", "-o", str(out), "--plot", str(png), "--json"])
    assert code == 0
    s = json.loads(capsys.readouterr().out)
    for key in (
        "feasible",
        "mode",
        "finger_set",
        "toroid_deg",
        "finger_pressure_kpa",
        "body_pressure_kpa",
        "bending_deg",
        "tip_mm",
        "margin_n",
        "duration_s",
        "solve_time_ms",
        "candidates",
    ):
        assert key in s, key
    assert s["mode"] in ("enclosure", "fingertip")
    assert all("status" in c and "reason" in c for c in s["candidates"])
    assert load_plan(out, R).duration_s == pytest.approx(s["duration_s"], abs=1e-6)
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_cli_infeasible_grasp_exits_3(capsys):
    """No feasible grasp: exit code 3 with the reasons."""
    assert main(["grasp", "problems/grasp/ball.toml"]) == 3
    assert "exceeds the largest enclosable" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('shape = "cylinder"\nlength_mm = 50\nmass_g = 10\nposition_mm = [0, 0, 500]\n', "diameter_mm = None: missing"),
        ('shape = "sphere"\ndiameter_mm = 40\nmass_g = -1\nposition_mm = [0, 0, 500]\n', "mass_g = -1: must be > 0"),
        ('shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nfriction = 0\nposition_mm = [0, 0, 500]\n', "friction = 0"),
        ('shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nposition_mm = [0, 0, 150]\n', "inside the robot"),
        ('shape = "cone"\ndiameter_mm = 40\nmass_g = 10\nposition_mm = [0, 0, 500]\n', "shape = 'cone'"),
    ],
)
def test_cli_bad_object_files_exit_2(tmp_path, capsys, text, needle):
    """Bad object files are one-line errors with exit code 2."""
    f = tmp_path / "o.toml"
    f.write_text(text)
    assert main(["grasp", str(f)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
