"""The grasp planner against the paper's outcomes and its own claims (issue 4)."""

import itertools
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tests.lazy import LazyMap
from vine_plan.cli import main
from vine_plan.errors import InvalidInputError
from vine_plan.models.kinematics import encoder_counts, travel_to_counts
from vine_plan.models.membrane import state_violations
from vine_plan.models.objects import load_object
from vine_plan.plan import MOTOR_RATE_HZ, load_plan
from vine_plan.plan.check import limit_violations
from vine_plan.planning.grasp import MARGIN_TIE, approach_rolls, plan_grasp
from vine_plan.planning.grasp_checks import recheck_grasp
from vine_plan.planning.grasp_solve import Status
from vine_plan.robot import default_robot, parse_robot

R = default_robot()
PROBLEMS = sorted(Path("problems/grasp").glob("*.toml"))
RESULTS = LazyMap(  # every candidate decided, planned when a test first reads it
    (p.stem for p in PROBLEMS),
    lambda name: plan_grasp(R, load_object(f"problems/grasp/{name}.toml"), all_candidates=True),
)


def _cand(res, finger_set, mode):
    """The candidate of a finger set and mode: the feasible one if any roll gave one."""
    cs = [c for c in res.candidates if c.solution.finger_set == finger_set and c.solution.mode == mode]
    return next((c for c in cs if c.feasible), cs[0])


def test_checking_only_down_to_the_chosen_candidate_chooses_the_same_grasp():
    """The default plan checks the ranked NLP solutions until one passes; it chooses exactly what
    deciding every candidate chooses, and leaves unchecked only lower-ranked solutions and the
    candidates whose bound keeps them below the choice."""
    for name, full in RESULTS.items():
        lazy = plan_grasp(R, full.obj)
        assert lazy.feasible == full.feasible, name
        if full.feasible:
            a, b = lazy.chosen.solution, full.chosen.solution
            assert (a.finger_set, a.mode, a.roll_rad) == (b.finger_set, b.mode, b.roll_rad), name
            assert np.array_equal(a.stats["x"], b.stats["x"]), name
            da, db = lazy.plan.to_dict(), full.plan.to_dict()
            da.pop("summary"), db.pop("summary")
            assert da == db, name
        unchecked = [c for c in lazy.candidates if not c.checked]
        # an NLP solution whose plan was not timed, or a candidate its bound left unsolved
        untimed = [c for c in unchecked if c.solution.status is not Status.NOT_SOLVED]
        assert all(c.solution.feasible and not c.feasible for c in untimed), name
        for c in unchecked:
            if c.solution.status is Status.NOT_SOLVED:
                assert lazy.feasible and c.bound_n < (1 - MARGIN_TIE) * lazy.force.margin_n, name
        assert all(c.checked for c in full.candidates), name


def test_every_object_gets_an_answer_with_reasons():
    """Each object has a candidate per allowed (finger set, mode, roll), each with a reason; the choice says why."""
    for name, res in RESULTS.items():
        assert len(res.candidates) == 2 * len(res.obj.modes) * len(approach_rolls(R, res.obj)), name
        assert all(c.reason for c in res.candidates), name
        assert res.why, name


def test_table_s2_ball_is_enclosed_by_the_120_mm_fingers():
    """The 200 mm Table S2 ball was retained by an enclosure grasp with the 120-mm fingers
    (paper Results, Fig. 6C); the 70 mm set cannot enclose it."""
    res = RESULTS["ball"]
    assert res.feasible and _cand(res, "fingers_120", "enclosure").feasible
    assert "exceeds the largest enclosable" in _cand(res, "fingers_70", "enclosure").reason


def test_beach_ball_exceeds_the_enclosure_limit():
    """The beach ball cannot be enclosed by either set, and nothing else holds it (paper Fig. 6C)."""
    res = RESULTS["beach_ball"]
    assert not res.feasible
    for fs in ("fingers_120", "fingers_70"):
        assert "exceeds the largest enclosable" in _cand(res, fs, "enclosure").reason


def test_screwdriver_slips_by_rotation_in_a_fingertip_grasp():
    """The screwdriver's offset mass defeats the 120 mm fingertips' torsion (paper Fig. 6B)."""
    c = _cand(RESULTS["screwdriver"], "fingers_120", "fingertip")
    assert not c.feasible and "rotational slip" in c.reason


def test_small_cylinder_interdigitates_in_the_planner_itself():
    """Closing around the small cylinder, the fingers of both sets cross before touching it."""
    res = RESULTS["small_cylinder"]
    assert not res.feasible
    assert all("interdigitate" in c.reason for c in res.candidates)


@pytest.mark.parametrize(
    ("name", "finger_set", "mode"),
    [
        ("strawberry", "fingers_120", "fingertip"),
        ("plastic_screw", "fingers_120", "fingertip"),
        ("ball", "fingers_120", "enclosure"),
        ("rectangular_object", "fingers_120", "enclosure"),
        ("plastic_screw", "fingers_70", "enclosure"),
        ("strawberry", "fingers_70", "enclosure"),
    ],
)
def test_the_papers_stated_grasps_hold(name, finger_set, mode):
    """Every grasp the paper states with its finger set and mode passes every check (Fig. 6B-C)."""
    c = _cand(RESULTS[name], finger_set, mode)
    assert c.feasible, c.reason
    assert c.force.holds_weight and c.force.margin_n >= 0


@pytest.mark.parametrize("name", [p.stem for p in PROBLEMS])
def test_expected_outcomes_in_the_problem_files(name):
    """Each problem's `expected` table holds, as the suite runner judges it."""
    from vine_plan.bench import _check
    from vine_plan.problems import grasp_measured

    expected = load_object(f"problems/grasp/{name}.toml").expected
    ok, bad = _check(expected, grasp_measured(RESULTS[name]))
    assert ok, bad


def test_a_candidate_the_nlp_accepts_is_not_refused_by_the_force_check():
    """The NLP constrains the contact forces the SOCP checks: every candidate that passes the
    NLP and the re-check also holds its weight in the SOCP."""
    for name, res in RESULTS.items():
        for c in res.candidates:
            if c.solution.feasible and c.force is not None:
                assert c.force.holds_weight, (name, c.solution.finger_set, c.solution.mode, c.reason)


FEASIBLE = [p.stem for p in PROBLEMS if tomllib.loads(p.read_text())["expected"].get("feasible")]  # as the paper found


@pytest.mark.parametrize("name", FEASIBLE)
def test_feasible_plans_satisfy_every_claim(name):
    """Re-checked outside the optimizer: the grasp holds every constraint it claims; every
    segment end is feasible; setpoints respect velocity, acceleration and jerk; all axes of a
    segment finish together; counts follow from the kinematics."""
    res = RESULTS[name]
    plan = res.plan
    assert recheck_grasp(R, res.chosen.obj, res.chosen.solution) == []
    assert limit_violations(plan, R) == []
    dt = 1.0 / MOTOR_RATE_HZ
    x = plan.motor_travel_m
    assert np.all(np.abs(np.diff(x, 2, axis=0)) / dt**2 <= np.array(R.acceleration_m_s2) * (1 + 1e-6) + 1e-6)
    assert np.all(np.abs(np.diff(x, 3, axis=0)) / dt**3 <= np.array(R.jerk_m_s3) * (1 + 1e-6) + 1e-3)
    assert (plan.motor_counts == travel_to_counts(R, x)).all()
    for seg in plan.segments:
        end = seg.end.state
        assert state_violations(R, end) == [], seg.kind
        assert list(seg.end.counts) == encoder_counts(R, end).tolist()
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
    ch = R.tool(res.chosen.solution.finger_set).pressure_channel
    j = plan.pressure_channels.index(ch)
    inflate = next(s for s in plan.segments if s.kind == "inflate")
    kinds = [s.kind for s in plan.segments]
    assert kinds.index("advance") < kinds.index("inflate") < kinds.index("carry") < kinds.index("release")
    before = plan.pressure_t_s < inflate.t_start_s - 1e-9
    assert np.all(plan.pressure_pa[before, j] == 0)
    assert plan.pressure_pa[:, j].max() == pytest.approx(res.chosen.solution.finger_pressure_pa, rel=1e-6)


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
        ('{"schema": "vine_plan.plan/1"}', "kind = None: missing: this field is required"),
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
    assert main(["grasp", "problems/grasp/beach_ball.toml"]) == 3
    assert "exceeds the largest enclosable" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('shape = "cylinder"\nlength_mm = 50\nmass_g = 10\nposition_mm = [0, 0, 500]\n', "diameter_mm = None: missing"),
        (
            'shape = "sphere"\ndiameter_mm = 40\nmass_g = -1\nposition_mm = [0, 0, 500]\n',
            "mass_g = -1: must be a finite number > 0",
        ),
        ('shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nfriction = 0\nposition_mm = [0, 0, 500]\n', "friction = 0"),
        (
            'shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nfriction = 0.5\nposition_mm = [0, 0, 150]\n',
            "inside the robot",
        ),
        ('shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nposition_mm = [0, 0, 500]\n', "friction = None: missing"),
        (
            'shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nfriction = 0.5\napproach_roll_deg = 45\n'
            "position_mm = [0, 0, 500]\n",
            "allows rolls of 0, 90 deg",
        ),
        (
            'shape = "sphere"\ndiameter_mm = 40\nmass_g = 10\nfriction = 0.5\nmodes = ["pinch"]\n'
            "position_mm = [0, 0, 500]\n",
            "modes = ['pinch']",
        ),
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


def test_pull_out_rises_with_body_pressure_and_enclosure_beats_fingertip():
    """Paper Fig. 5G: for a 100 mm cylinder held at 50 kPa finger pressure, the pull-out force
    rises with body pressure (5-40 kPa), enclosure above fingertip at every pressure."""
    from vine_plan.models.objects import parse_object
    from vine_plan.planning.grasp_checks import pull_out_force

    cyl = parse_object(
        {
            "shape": "cylinder",
            "diameter_mm": 100,
            "length_mm": 150,
            "axis": [0, 1, 0],
            "mass_g": 50,
            "friction": 0.5,
            "position_mm": [0, 0, 550],
            "finger_sets": ["fingers_120"],
        },
        "pull_out_cylinder",
    )
    res = plan_grasp(R, cyl, rolls=(0.0,), all_candidates=True)
    enc, tip = _cand(res, "fingers_120", "enclosure"), _cand(res, "fingers_120", "fingertip")
    assert enc.feasible and tip.feasible, (enc.reason, tip.reason)
    curves = {
        name: [pull_out_force(R, cyl, c.solution, 50e3, pb * 1e3) for pb in (5, 10, 20, 30, 40)]
        for name, c in (("enclosure", enc), ("fingertip", tip))
    }
    for name, f in curves.items():
        assert all(b >= a - 1e-6 for a, b in itertools.pairwise(f)), (name, f)
        assert f[-1] > f[0], (name, f)
    assert all(e > t for e, t in zip(curves["enclosure"], curves["fingertip"], strict=True)), curves


def test_a_candidates_parameters_and_contact_set_are_built_once(monkeypatch, tmp_path):
    """Issue 24: one GraspParams per (roll, finger set), shared by its NLP, re-check, force check and
    sequence; one contact set per checked candidate, reused by the summary and the figure."""
    from vine_plan.planning import grasp as grasp_mod
    from vine_plan.planning import grasp_checks
    from vine_plan.planning.grasp_params import GraspParams
    from vine_plan.viz import grasp_figure

    built, sets = [], []
    init = GraspParams.__init__

    def counted_init(self, *a, **kw):
        built.append(a[1])
        init(self, *a, **kw)

    real = grasp_checks.contact_set

    def counted(*a, **kw):
        sets.append(a[2].finger_set)
        return real(*a, **kw)

    monkeypatch.setattr(GraspParams, "__init__", counted_init)
    monkeypatch.setattr(grasp_mod, "contact_set", counted)
    monkeypatch.setattr(grasp_checks, "contact_set", counted)
    ball = load_object("problems/grasp/ball.toml")
    res = plan_grasp(R, ball)
    n_sets = len(R.tools_of("finger_set")) * len(approach_rolls(R, ball))
    assert len(built) == n_sets  # once per (roll, finger set), whatever the modes and checks
    checked = [c for c in res.candidates if c.contacts is not None]
    assert len(sets) == len(checked) and checked
    res.summary()
    grasp_figure(R, res).savefig(tmp_path / "g.png")
    assert len(sets) == len(checked) and len(built) == n_sets
