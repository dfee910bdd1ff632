"""Body mechanics: roller traction (S1–S3), collapse, coupling, pressures (MODEL.md §6)."""

import math

import numpy as np
import pytest

from vine_plan.errors import InvalidInputError
from vine_plan.models.body import (
    base_moment,
    check_pressure,
    collapse_margin,
    collapse_moment,
    fingertip_stiffness,
    load_coupling,
    max_retraction_pressure,
    max_unsupported_span,
    pullout_force,
    roller_slip_force,
    traction_margin,
    unsupported_span,
    weight_per_length,
    wrinkle_moment,
)
from vine_plan.robot import default_robot
from vine_plan.units import DEG, KPA

R = default_robot()


def test_capstan_slip_force_at_240_degrees():
    """22.58·(e^{0.65·4.189} − 1) ≈ 321 N, inside the measured 334.91 ± 36.78 N (paper S3)."""
    f = roller_slip_force(22.58, 0.65, 240 * DEG)
    assert f == pytest.approx(22.58 * (math.exp(0.65 * 4.18879) - 1), rel=1e-6)
    assert f == pytest.approx(321, abs=1)
    assert abs(f - 334.91) <= 36.78


def test_capstan_rises_monotonically_over_the_tested_wraps():
    """Slip force rises with wrap angle over 60–240° (paper Fig. S3B) and vanishes at 0° wrap."""
    wraps = np.array([60, 75, 90, 120, 150, 180, 210, 240]) * DEG
    f = roller_slip_force(22.58, 0.65, wraps)
    assert np.all(np.diff(f) > 0)
    assert roller_slip_force(22.58, 0.65, 0.0) == 0.0


def test_max_retraction_pressure_is_where_the_no_slip_margin_vanishes():
    """At the maximum body pressure F_tail + 4F_max = P·A exactly (S3); above it retraction slips."""
    p = max_retraction_pressure(R)
    assert traction_margin(R, p) == pytest.approx(0.0, abs=1e-9)
    assert traction_margin(R, p * 1.01) < 0 < traction_margin(R, p * 0.99)
    assert p / KPA == pytest.approx(47.7, abs=0.2)  # 180° wrap on the prototype
    assert max_retraction_pressure(R, tail_force_n=50.0) > p


def test_weight_per_length_matches_the_membrane():
    """Wall plus inner tail at 140 g/m² weighs ≈ 1.10 N/m."""
    assert weight_per_length(R) == pytest.approx(1.10, abs=0.01)


def test_collapse_is_twice_wrinkling():
    """M_c = π P r³ = 2 M_w."""
    assert collapse_moment(5e3, 0.0635) == pytest.approx(2 * wrinkle_moment(5e3, 0.0635))


def test_calibrated_knockdown_reproduces_the_70_cm_sag():
    """The unsupported horizontal body wrinkles at ≈ 70 cm (paper Fig. 6D) at 4 kPa."""
    assert max_unsupported_span(R, 4e3) == pytest.approx(0.70, abs=0.01)
    assert collapse_margin(R, 4e3, 0.6) > 0 > collapse_margin(R, 4e3, 0.8)


def test_span_falls_with_tip_load_and_grows_with_pressure_and_launch_angle():
    """A tip load shortens the span; more pressure or a steeper launch lengthens it."""
    base = max_unsupported_span(R, 4e3)
    assert max_unsupported_span(R, 4e3, tip_mass_kg=0.1) < base
    assert max_unsupported_span(R, 8e3) > base
    assert max_unsupported_span(R, 4e3, launch_rad=math.radians(45)) > base
    assert math.isinf(max_unsupported_span(R, 4e3, launch_rad=math.pi / 2))
    assert collapse_margin(R, 4e3, base) == pytest.approx(0.0, abs=1e-12)


def test_bracing_shortens_the_unsupported_span():
    """A support at 50 cm lets a 110 cm body hold where the unsupported one collapses."""
    assert collapse_margin(R, 4e3, unsupported_span(1.10)) < 0
    assert collapse_margin(R, 4e3, unsupported_span(1.10, support_at_m=0.5)) > 0
    with pytest.raises(InvalidInputError, match="must lie on the body"):
        unsupported_span(1.0, 1.5)


def test_body_laws_in_casadi_agree_with_numeric_and_fd():
    """Capstan, base moment and collapse margin as CasADi expressions, with exact slopes."""
    import casadi as ca

    w, p, s = ca.SX.sym("w"), ca.SX.sym("p"), ca.SX.sym("s")
    e = ca.vertcat(
        roller_slip_force(22.58, 0.65, w), collapse_margin(R, p, s, 0.05, 0.2), base_moment(1.1, s, 0.05, 0.2)
    )
    fn = ca.Function("b", [ca.vertcat(w, p, s)], [e, ca.jacobian(e, ca.vertcat(w, p, s))])
    x0 = np.array([2.0, 6e3, 0.5])

    def num(x):
        return np.array(
            [
                roller_slip_force(22.58, 0.65, x[0]),
                collapse_margin(R, x[1], x[2], 0.05, 0.2),
                base_moment(1.1, x[2], 0.05, 0.2),
            ]
        )

    val, jac = fn(x0)
    assert np.array(val).ravel() == pytest.approx(num(x0), rel=1e-12)
    h = np.array([1e-6, 1e-2, 1e-7])
    fd = np.column_stack(
        [(num(x0 + np.eye(3)[k] * h[k]) - num(x0 - np.eye(3)[k] * h[k])) / (2 * h[k]) for k in range(3)]
    )
    assert np.array(jac) == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_fingertip_stiffness_end_points():
    """≈ 0.01 N/mm at 5 kPa to ≈ 0.07 N/mm at 40 kPa body pressure (paper Fig. 5F)."""
    assert fingertip_stiffness(R, 5e3) == pytest.approx(10.0, rel=0.05)
    assert fingertip_stiffness(R, 40e3) == pytest.approx(70.0, rel=0.05)
    k = fingertip_stiffness(R, np.linspace(5e3, 40e3, 100))
    assert np.all(np.diff(k) > 0)


def test_enclosure_pullout_above_fingertip_at_every_body_pressure():
    """Enclosure grasps retain more than fingertip grasps at every body pressure, both rising (Fig. 5G)."""
    p = np.linspace(5e3, 40e3, 50)
    enc, tip = pullout_force(R, p, "enclosure"), pullout_force(R, p, "fingertip")
    assert np.all(enc > tip)
    assert np.all(np.diff(enc) > 0) and np.all(np.diff(tip) > 0)
    assert load_coupling().estimate
    with pytest.raises(InvalidInputError, match="enclosure or fingertip"):
        pullout_force(R, 1e4, "pinch")


def test_coupling_data_is_replaceable(tmp_path):
    """A measured coupling file replaces the estimates; a decreasing one is refused."""
    f = tmp_path / "c.toml"
    f.write_text(
        "[stiffness]\nbody_pressure_kpa=[5,40]\nstiffness_n_mm=[0.02,0.08]\n"
        "[pullout]\nbody_pressure_kpa=[5,40]\nenclosure_n=[2,5]\nfingertip_n=[1,2]\n"
        "[pivot]\nanchor_limit_deg=15\nfinger_rigidity_ratio=10\n"
        "[torus]\ncontact_area_mm2=500\n"
    )
    c = load_coupling(str(f))
    assert c.anchor_limit_rad == pytest.approx(math.radians(15)) and c.torus_contact_area_m2 == pytest.approx(5e-4)
    assert c.measured_travel_m == pytest.approx(0.020)  # the paper's 20 mm when not stated
    assert c.stiffness(5e3) == pytest.approx(20.0) and not c.estimate
    f.write_text(f.read_text().replace("[2,5]", "[5,2]"))
    with pytest.raises(InvalidInputError, match="non-decreasing"):
        load_coupling(str(f))
    f.write_text(f.read_text().replace("[5,2]", "[2,5]").replace("anchor_limit_deg=15", "anchor_limit_deg=-3"))
    with pytest.raises(InvalidInputError, match=r"pivot.anchor_limit_deg = -3"):
        load_coupling(str(f))


def test_a_pivot_travel_beyond_the_papers_is_credited_only_with_its_measurement(tmp_path):
    """measured_travel_mm above the paper's 20 mm needs a source naming the measurement."""
    f = tmp_path / "c.toml"
    base = (
        "[stiffness]\nbody_pressure_kpa=[5,40]\nstiffness_n_mm=[0.02,0.08]\n"
        "[pullout]\nbody_pressure_kpa=[5,40]\nenclosure_n=[2,5]\nfingertip_n=[1,2]\n"
        "[torus]\ncontact_area_mm2=500\n[pivot]\nanchor_limit_deg=30\nfinger_rigidity_ratio=10\n"
    )
    f.write_text(base + "measured_travel_mm=35\n")
    with pytest.raises(InvalidInputError, match=r"pivot.measured_travel_mm = 35.*measured_travel_source"):
        load_coupling(str(f))
    f.write_text(base + 'measured_travel_mm=35\nmeasured_travel_source="our bench, 2027-01, 40 mm stroke"\n')
    assert load_coupling(str(f)).measured_travel_m == pytest.approx(0.035)


@pytest.mark.parametrize(
    ("channel", "kpa", "needle"),
    [
        ("body", 45, "body pressure_kpa = 45.0: must be within 0.25-40 kPa"),
        ("body", 0.1, "eversion threshold"),
        ("finger_a", 55, "finger_a pressure_kpa = 55.0: must be within 0-50 kPa"),
        ("finger_a", float("nan"), "must be within"),
        ("finger_z", 10, "known channels are body, finger_a, finger_b"),
    ],
)
def test_pressures_outside_their_range_are_one_line_errors(channel, kpa, needle):
    """A pressure above the limit, below the eversion threshold or NaN names its field and range."""
    with pytest.raises(InvalidInputError, match=needle.replace("(", r"\(")):
        check_pressure(R, channel, kpa * KPA)


def test_pressures_in_range_pass():
    """Pressures inside the ranges are returned unchanged."""
    assert check_pressure(R, "finger_b", 50e3) == 50e3
    assert check_pressure(R, "body", 4e3) == 4e3
