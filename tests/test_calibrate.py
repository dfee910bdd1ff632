"""Finger calibration from measured samples (cvxpy + Clarabel)."""

import json

import numpy as np
import pytest

from vine_plan.calibrate import calibrate_finger, fit_monotone
from vine_plan.cli import main
from vine_plan.errors import InvalidInputError
from vine_plan.models.fingers import load_finger
from vine_plan.units import DEG, KPA


def _true_angle(p_kpa):
    return 95.0 * (p_kpa / 50.0) ** 1.7


def _true_force(p_kpa):
    return 1.8 * (1 - np.exp(-p_kpa / 30.0)) / (1 - np.exp(-50 / 30.0))


def _write_samples(path, seed=0, n=80):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 50, n)
    ang = _true_angle(p) + rng.normal(0, 2.0, n)
    frc = _true_force(p) + rng.normal(0, 0.04, n)
    rows = [f"{a:.3f},{b:.3f},{c:.4f}" for a, b, c in zip(p, ang, frc, strict=True)]
    lines = ["pressure_kpa,angle_deg,force_n", *rows]
    lines.append("45,,")  # a row with neither measurement is allowed and ignored
    path.write_text("\n".join(lines) + "\n")
    return path


def test_fit_recovers_a_known_monotone_curve_from_noisy_samples(tmp_path):
    """Calibration recovers the true curve within a few noise sigmas and reports a residual near σ."""
    f = calibrate_finger(_write_samples(tmp_path / "s.csv"), "meas", 120, 12)
    p = np.linspace(0, 50, 101)
    assert np.max(np.abs(f.bending(p * KPA) / DEG - _true_angle(p))) < 3.0
    assert np.max(np.abs(f.blocking_force(p * KPA) - _true_force(p))) < 0.06
    assert 1.4 < f.fit_residual["bending_rms_deg"] < 2.6
    assert np.all(np.diff(f.bending(p * KPA)) >= 0)
    assert not f.estimate


def test_fit_is_monotone_even_when_samples_dip():
    """A dip in the samples does not make the fitted curve decrease."""
    fit = fit_monotone([0, 10, 20, 30, 40], [0, 20, 15, 30, 40], [0, 10, 20, 30, 40])
    assert np.all(np.diff(fit.values) >= 0)
    assert fit.status.startswith("optimal")


def test_cli_writes_a_finger_file_a_robot_can_use(tmp_path, capsys):
    """`calibrate finger` writes a loadable design file; a robot file can point at it."""
    samples = _write_samples(tmp_path / "s.csv")
    out = tmp_path / "my_finger.toml"
    code = main(["calibrate", "finger", str(samples), "-o", str(out), "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["name"] == "my_finger" and res["bending_rms_deg"] > 0
    f = load_finger(str(out))
    assert f.pleats == 12 and f.length_m == pytest.approx(0.12)
    from importlib import resources

    text = (resources.files("vine_plan") / "robots" / "prototype.toml").read_text()
    robot_file = tmp_path / "robot.toml"
    robot_file.write_text(text.replace('design = "pleated_120_np12"', 'design = "my_finger.toml"'))
    assert (
        main(
            [
                "maps",
                "--robot",
                str(robot_file),
                "--finger",
                "fingers_120",
                "--json",
                "--pressure-step-kpa",
                "25",
                "--toroid-step-deg",
                "45",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["finger"]["name"] == "my_finger"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("pressure,angle\n1,2\n", "needs a header"),
        ("pressure_kpa,angle_deg,force_n\n10,abc,1\n", "line 2: angle_deg = 'abc': must be a number"),
        ("pressure_kpa,angle_deg,force_n\n10,nan,1\n", "must be a finite number"),
        ("pressure_kpa,angle_deg,force_n\n-5,3,1\n", "pressure_kpa = -5.0: must be a number >= 0"),
        ("pressure_kpa,angle_deg,force_n\n10,3,1\n20,5,2\n", "needs at least 3 samples"),
    ],
)
def test_bad_sample_files(tmp_path, text, needle):
    """Malformed sample files give one-line errors naming line and column."""
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InvalidInputError, match=needle):
        calibrate_finger(f, "x", 120, 12)


def test_cli_bad_samples_exit_2(tmp_path, capsys):
    """The CLI turns a bad sample file into exit code 2 and one line."""
    f = tmp_path / "bad.csv"
    f.write_text("pressure_kpa,angle_deg\n1,x\n")
    assert main(["calibrate", "finger", str(f), "-o", str(tmp_path / "o.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "must be a number" in err


def test_atomic_writes_respect_the_umask(tmp_path):
    """Files written atomically get the usual permissions (not mkstemp's 0600)."""
    import os

    from vine_plan.io import atomic_write_text

    old = os.umask(0o022)
    try:
        p = atomic_write_text(tmp_path / "x.txt", "hi")
    finally:
        os.umask(old)
    assert p.read_text() == "hi" and (p.stat().st_mode & 0o777) == 0o644
    assert not [f for f in tmp_path.iterdir() if f.name.endswith(".tmp")]
