"""Payload delivery scheduling, pre-positioning (issue 6)."""

import copy
import itertools
import json

import numpy as np
import pytest

from vine_plan.cli import main
from vine_plan.errors import InfeasibleError, InvalidInputError
from vine_plan.exec.backend import SimBackend, VirtualClock
from vine_plan.exec.executor import Executor
from vine_plan.planning.delivery import (
    _heuristic,
    cost_tensor,
    load_delivery,
    lower_bound,
    parse_delivery,
    preposition,
    release_zeta,
    route_time,
    schedule,
)
from vine_plan.robot import default_robot
from vine_plan.units import MM

R = default_robot()
PAPER = "problems/delivery/paper_two_payloads.toml"


def random_problem(seed: int, n_targets: int, n_payloads: int) -> dict:
    from vine_plan.planning.delivery import random_instance

    return random_instance(seed, n_targets, n_payloads)


def test_paper_two_payload_delivery_plans_and_runs_on_the_twin():
    """The paper's two-payload delivery is planned and runs to success on the twin."""
    prob = load_delivery(PAPER, R)
    s = schedule(R, prob)
    assert s.optimal and s.order in (["left", "right"], ["right", "left"])
    start = prob.start
    pressures = dict(s.plan.start_pressure_pa)
    be = SimBackend(R, start, s.plan.motor_counts[0], pressures)
    res = Executor(R, be, clock=VirtualClock()).run(s.plan)
    assert res.succeeded, res.reason


@pytest.mark.parametrize("seed", range(4))
def test_optimized_assignment_is_no_worse_than_every_order(seed):
    """On random small instances the optimum is no worse than any order evaluated with --order."""
    prob = parse_delivery(random_problem(seed, 4, 3), R, "rand")
    best = schedule(R, prob)
    names = [t.name for t in prob.targets]
    for order in itertools.permutations(names, 3):
        try:
            t = schedule(R, prob, list(order)).total_time_s
        except InfeasibleError:
            continue
        assert best.total_time_s <= t + 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_fifo_and_no_early_release_on_the_sampled_trajectory(seed):
    """Payloads leave in membrane order; at every 100 Hz sample of each delivery the next payload
    is still inside, and each delivered payload is past the opening at its move's end."""
    prob = parse_delivery(random_problem(seed, 4, 3), R, "rand")
    s = schedule(R, prob)
    mats = [p.material_m for p in prob.payloads]
    assert mats == sorted(mats, reverse=True)  # nearest the opening first
    opening = -R.torus_length_m / 2
    for k, seg in enumerate(s.plan.segments):
        z0, z1 = seg.start.state.zeta_m, seg.end.state.zeta_m
        assert z1 + prob.payloads[k].material_m > opening  # released at the end
        if k + 1 < len(prob.payloads):
            i0, i1 = round(seg.t_start_s / 0.01), round((seg.t_start_s + seg.duration_s) / 0.01)
            tr = s.plan.motor_travel_m[i0 : i1 + 1]
            drift = 0.5 * (tr[:, 0] - tr[:, 1:].mean(axis=1))
            zeta = z0 + (drift - drift[0])  # every material point drifts by ½(d_tail − mean d_W)
            assert np.all(zeta + prob.payloads[k + 1].material_m < opening)
        assert seg.end.state.zeta_m == pytest.approx(release_zeta(R, prob.payloads[k]), abs=1e-6)


def test_heuristic_is_within_its_bound_and_near_the_exact_answer():
    """The heuristic never beats the exact answer, and the lower bound is below both."""
    prob = parse_delivery(random_problem(7, 7, 5), R, "rand")
    first, c = cost_tensor(R, prob)
    exact = schedule(R, prob)
    t_h, route = _heuristic(first, c, 5, 7)
    assert route_time(first, c, route) == pytest.approx(t_h)
    assert lower_bound(first, c, 5) <= exact.total_time_s + 1e-9 <= t_h + 1e-9
    assert t_h <= exact.total_time_s * 1.2
    big = schedule(R, prob, exact_limit=3)  # forces the heuristic
    assert not big.optimal and big.bound_s <= big.total_time_s


def test_preposition_brings_the_tool_to_the_tip_after_growth():
    """Cycling by the computed amount, then eversion growth, ends with the tool at the distal point."""
    from vine_plan.models.kinematics import TipState
    from vine_plan.models.modes import cycling, eversion_growth

    d = preposition(R, "camera_1", 0.25)
    assert d["feasible"]
    h = TipState.home(R)
    m = cycling(R, h, d["cycle_mm"] * MM)
    g = eversion_growth(R, m.end, 0.25)
    assert g.end.zeta_m + R.tool("camera_1").material_m == pytest.approx(0.0, abs=1e-9)


def _problem_file(tmp_path, text):
    f = tmp_path / "d.toml"
    f.write_text(text)
    return f


BASE = """
[[targets]]
name = "A"
tip_mm = [0, 0, 450]
[[targets]]
name = "B"
tip_mm = [50, 0, 480]
"""


@pytest.mark.parametrize(
    ("payloads", "extra", "code", "needle"),
    [
        ('[[payloads]]\nname = "big"\nmaterial_mm = -200\nmass_g = 5\nsize_mm = 200\n', "", 2, "pass the lumen"),
        (
            "[[payloads]]\nmaterial_mm = -200\nmass_g = 5\nsize_mm = 20\n[[payloads]]\nmaterial_mm = -200\n"
            "mass_g = 5\nsize_mm = 20\n",
            "",
            2,
            "same membrane position",
        ),
        ("", '[[targets]]\nname = "far"\ntip_mm = [0, 0, 1500]\n', 3, "out of reach"),
        (
            '[[payloads]]\nmaterial_mm = -200\nmass_g = 5\nsize_mm = 20\ntarget = "A"\n'
            '[[payloads]]\nmaterial_mm = -250\nmass_g = 5\nsize_mm = 20\ntarget = "B"\n'
            '[[payloads]]\nmaterial_mm = -300\nmass_g = 5\nsize_mm = 20\ntarget = "A"\n',
            'assignment = "fixed"\n',
            2,
            "more payloads than targets",
        ),
    ],
)
def test_bad_delivery_files(tmp_path, capsys, payloads, extra, code, needle):
    """Oversized payloads, shared positions, unreachable targets, too many payloads: one line, exit code."""
    text = (
        (extra if extra.startswith("assignment") else "")
        + BASE
        + (extra if not extra.startswith("assignment") else "")
        + payloads
    )
    if not payloads:
        text += "[[payloads]]\nmaterial_mm = -200\nmass_g = 5\nsize_mm = 20\n"
    assert main(["deliver", str(_problem_file(tmp_path, text))]) == code
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_cli_deliver_json_and_order(capsys, tmp_path):
    """`deliver --json` has the documented keys; --order evaluates a given order."""
    assert main(["deliver", PAPER, "--json", "-o", str(tmp_path / "p.json")]) == 0
    d = json.loads(capsys.readouterr().out)
    for k in ("order", "total_time_s", "optimal", "bound_s", "solve_time_ms"):
        assert k in d
    assert main(["deliver", PAPER, "--json", "--order", "right,left"]) == 0
    d2 = json.loads(capsys.readouterr().out)
    assert d2["order"] == ["right", "left"] and d2["total_time_s"] >= d["total_time_s"] - 1e-9
    assert main(["deliver", PAPER, "--order", "left,nowhere"]) == 2
    assert "give 2 distinct targets" in capsys.readouterr().err
    with pytest.raises(InvalidInputError):
        preposition(R, "camera_1", -1.0)


# --------------------------------------------------------------------------------------
# The strict reader (issue "one strict reader for every file").

TWO = {
    "schema": "vine_plan.delivery/1",
    "targets": [{"name": "A", "tip_mm": [0, 0, 450]}, {"name": "B", "tip_mm": [50, 0, 480]}],
    "payloads": [{"name": "p", "material_mm": -200, "mass_g": 5, "size_mm": 20}],
}


DEL = object()


def _with(path: str, value) -> dict:
    """TWO with ``value`` set at a dotted path (``targets.0.tip_mm``); ``DEL`` deletes it."""
    d = copy.deepcopy(TWO)
    *head, last = path.split(".")
    t = d
    for k in head:
        t = t[int(k)] if isinstance(t, list) else t.setdefault(k, {})
    if value is DEL:
        del t[int(last) if isinstance(t, list) else last]
    else:
        t[int(last) if isinstance(t, list) else last] = value
    return d


def _refused(data, needle, error=InvalidInputError):
    with pytest.raises(error) as e:
        parse_delivery(data, R, "d.toml")
    msg = str(e.value)
    assert needle in msg and "\n" not in msg, msg


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        ("colour", "red", "d.toml: colour = 'red': unknown field; allowed here:"),
        ("targets.0.speed", 3, "targets[0].speed = 3: unknown field; allowed here: name, tip_mm, tolerance_mm"),
        ("payloads.0.colour", 1, "payloads[0].colour = 1: unknown field"),
        ("start.zeta", 0, "start.zeta = 0: unknown field"),
        ("generate", {"seed": 1, "size": 3}, "generate.size = 3: unknown field"),
        ("expected", {"feasible": True, "mode": "x"}, "expected.mode = 'x': unknown expectation"),
        ("expected", {"optimal": 1}, "expected.optimal = 1: must be true or false"),
        ("payloads.0.target", "A", 'names its target only with assignment = "fixed"'),
    ],
)
def test_delivery_unknown_keys_at_every_level_are_refused(path, value, needle):
    """An unknown key at any level of a delivery file (top, each target, payload, start, generate,
    expected) is a one-line error naming its path; a pool payload may not name a target."""
    _refused(_with(path, value), needle)


@pytest.mark.parametrize(
    ("generate", "needle"),
    [
        ({"targets": 1e308}, "generate.targets = 1e+308: must be an integer from 1 to 64"),
        ({"targets": 65}, "generate.targets = 65: must be an integer from 1 to 64"),
        ({"payloads": 0}, "generate.payloads = 0: must be an integer from 1 to 64"),
        ({"payloads": "3"}, "generate.payloads = '3': must be an integer"),
        ({"targets": True}, "generate.targets = True: must be an integer"),
        ({"seed": -1}, "generate.seed = -1: must be an integer from 0 to 4294967295"),
        ({"seed": 2**32}, "generate.seed = 4294967296: must be an integer from 0 to 4294967295"),
        ({"seed": 1.5}, "generate.seed = 1.5: must be an integer"),
    ],
)
def test_generate_takes_bounded_integers(generate, needle):
    """``generate = {seed, targets, payloads}`` takes integers: targets and payloads 1..64, seed
    0..2**32−1; ``targets = 1e308`` is refused at once instead of hanging."""
    _refused({"schema": "vine_plan.delivery/1", "generate": generate}, needle)


def test_generate_still_makes_the_seeded_instance():
    """A generated instance is the seeded random_instance, with the file's own keys on top."""
    prob = parse_delivery({"generate": {"seed": 3, "targets": 6, "payloads": 2}, "name": "mine"}, R, "g.toml")
    assert prob.name == "mine" and len(prob.targets) == 6 and len(prob.payloads) == 2 and prob.pool


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        ("targets.0.tip_mm", [0, 0, 1e308], "targets[0].tip_mm[2] = 1e+308: must be a finite number >= -100000"),
        ("targets.0.tip_mm", ["80", "abc", 450], "targets[0].tip_mm[0] = '80': must be a finite number"),
        ("targets.0.tip_mm", [True, 0, 450], "targets[0].tip_mm[0] = True"),
        ("start.tip_mm", [0, 0, 1e308], "start.tip_mm[2] = 1e+308"),
        ("start.zeta_mm", -1e308, "start.zeta_mm = -1e+308"),
        ("payloads.0.material_mm", 1e308, "payloads[0].material_mm = 1e+308"),
        ("payloads.0.mass_g", "5", "payloads[0].mass_g = '5'"),
        ("targets.0.tolerance_mm", -1, "targets[0].tolerance_mm = -1"),
        ("lumen_mm", 1e308, "lumen_mm = 1e+308"),
        ("targets.0.name", "", "targets[0].name = '': must be a non-empty string"),
        ("payloads.0.name", {"a": 1}, "payloads[0].name = {'a': 1}: must be a non-empty string"),
        ("name", "", "name = '': must be a non-empty string"),
        ("targets.1.name", "A", "targets = ['A', 'A']: names must be unique"),
        ("payloads.0.slot", "fingers_70", "payloads[0].slot = 'fingers_70': must name a payload slot"),
        ("targets", [], "targets = []: must be an array of 1 to 64 tables"),
        ("targets", [{"tip_mm": [0, 0, 450]}] * 65, "must be an array of 1 to 64 tables [[targets]]"),
        ("payloads", DEL, "payloads = None: missing"),
        ("assignment", "greedy", "assignment = 'greedy': must be one of pool, fixed"),
    ],
)
def test_delivery_values_are_typed_and_bounded(path, value, needle):
    """Positions within ±1e5 mm (1e308 is refused, not an OverflowError in the kinematics),
    numbers not strings or booleans, names non-empty strings, unique, slots that are payload slots,
    1..64 targets and payloads."""
    _refused(_with(path, value), needle)


def test_a_slot_payload_takes_its_size_from_the_slot():
    """A payload that names a slot may not also give material_mm, mass_g or size_mm."""
    d = {**TWO, "payloads": [{"slot": "sample_1", "size_mm": 10}]}
    _refused(d, "payloads[0].size_mm = 10: given by the slot 'sample_1'")


def test_delivery_expected_is_read():
    """The problem's expected table is validated and kept on the problem."""
    prob = load_delivery("problems/delivery/random_seed1.toml", R)
    assert prob.expected == {"feasible": True, "optimal": True} and prob.source.startswith("generated")


@pytest.mark.parametrize("name", ["paper_two_payloads", "random_seed1"])
def test_mutated_delivery_files_plan_or_raise_a_vine_plan_error(name):
    """Random mutations of a valid delivery file (a key deleted, a value replaced by a string,
    boolean, table, huge or negative number, an unknown key added) either schedule or raise
    InvalidInputError / InfeasibleError, never any other exception; an unknown key is always
    refused."""
    from hypothesis import HealthCheck, given, settings

    from tests.planning.test_task_file import check_mutation, mutations
    from vine_plan.schema import load_toml

    path = f"problems/delivery/{name}.toml"
    base = load_toml(path, "delivery file")

    @settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(mutations(base))
    def run(case):
        op, data = case
        check_mutation(op, lambda: schedule(R, parse_delivery(data, R, path)))

    run()
