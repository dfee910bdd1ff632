"""Payload delivery scheduling, pre-positioning (issue 6)."""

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
    pressures = {k: v * 1e3 for k, v in s.plan.start["pressure_kpa"].items()}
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
        z0, z1 = seg.start["zeta_mm"] * MM, seg.end["zeta_mm"] * MM
        assert z1 + prob.payloads[k].material_m > opening  # released at the end
        if k + 1 < len(prob.payloads):
            i0, i1 = round(seg.t_start_s / 0.01), round((seg.t_start_s + seg.duration_s) / 0.01)
            tr = s.plan.motor_travel_mm[i0 : i1 + 1] * MM
            drift = 0.5 * (tr[:, 0] - tr[:, 1:].mean(axis=1))
            zeta = z0 + (drift - drift[0])  # every material point drifts by ½(d_tail − mean d_W)
            assert np.all(zeta + prob.payloads[k + 1].material_m < opening)
        assert seg.end["zeta_mm"] * MM == pytest.approx(release_zeta(R, prob.payloads[k]), abs=1e-6)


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
