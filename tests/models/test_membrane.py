"""Membrane inventory and tool positions (MODEL.md §3)."""

import numpy as np
import pytest

from vine_plan.models.kinematics import TipState
from vine_plan.models.membrane import (
    inventory,
    inventory_of_state,
    inventory_violations,
    state_violations,
    tool_offsets,
    tool_region,
)
from vine_plan.robot import default_robot

R = default_robot()


def test_home_inventory_is_the_configured_stock():
    """At home nothing has moved: spool and reservoirs hold their home content."""
    inv = inventory_of_state(R, TipState.home(R))
    assert inv.spool_m == pytest.approx(R.spool_stock_m)
    assert inv.reservoir_m == pytest.approx([R.reservoir_home_m] * 4)


def test_tail_payout_empties_spool_and_wall_retraction_fills_reservoir():
    """Tail payout empties the spool; wall payin fills the reservoir."""
    inv = inventory(R, [0.1, -0.05, -0.05, -0.05, -0.05])
    assert inv.spool_m == pytest.approx(R.spool_stock_m - 0.1)
    assert inv.reservoir_m == pytest.approx([R.reservoir_home_m + 0.05] * 4)


def test_out_of_membrane_and_overfull_reservoir_are_reasons():
    """Overdrawing the spool or overfilling a reservoir gives a reason, not a crash."""
    assert "out of membrane" in inventory_violations(R, inventory(R, [R.spool_stock_m + 0.01, 0, 0, 0, 0]))[0]
    over = inventory(R, [0, -(R.reservoir_capacity_m - R.reservoir_home_m) - 0.01, 0, 0, 0])
    assert "overfull" in inventory_violations(R, over)[0]
    empty = inventory(R, [0, 0, 0, R.reservoir_home_m + 0.01, 0])
    assert "empty" in inventory_violations(R, empty)[0]


def test_tools_drift_together():
    """Every tool's offset is the reference offset plus its material position."""
    offs = tool_offsets(R, 0.123)
    for t in R.tools:
        assert offs[t.name] == pytest.approx(0.123 + t.material_m)


def test_tool_regions_along_the_membrane():
    """A material point moves spool → tail → torus → wall → reservoir as its offset grows."""
    s = TipState.home(R)
    half = R.torus_length_m / 2
    assert tool_region(R, s, -5.0, 0.0) == "spool"
    assert tool_region(R, s, -0.2, 0.0) == "tail"
    assert tool_region(R, s, 0.0, 0.0) == "torus"
    assert tool_region(R, s, half + 0.1, 0.0) == "wall"
    assert tool_region(R, s, half + 5.0, 0.0) == "reservoir"


def test_tool_past_the_rollers_is_infeasible():
    """Cycling a tool out past the wall rollers is reported as a reason."""
    s = TipState(np.array(R.home_tip_m), 1.0)
    reasons = state_violations(R, s)
    assert any("past the wall rollers" in r for r in reasons)


def test_feasible_mask_agrees_with_state_violations():
    """The vectorized test accepts exactly the states that have no violation."""
    rng = np.random.default_rng(3)
    tips = np.column_stack([rng.uniform(-0.4, 0.4, 300), rng.uniform(-0.4, 0.4, 300), rng.uniform(-0.1, 1.2, 300)])
    zetas = rng.uniform(-1.0, 1.5, 300)
    from vine_plan.models.membrane import feasible_mask

    mask = feasible_mask(R, tips, zetas)
    ref = [not state_violations(R, TipState(t, z)) for t, z in zip(tips, zetas, strict=True)]
    assert mask.tolist() == ref
    assert 20 < mask.sum() < 280  # both outcomes are exercised
