"""Finger calibration: monotone fits of measured bending and blocking force (cvxpy + Clarabel).

Samples (pressure, angle) and (pressure, force) come from a CSV file with columns
``pressure_kpa``, ``angle_deg``, ``force_n`` (either of the last two may be blank in a
row). Each curve is fitted as values at evenly spaced pressure knots, linearly
interpolated at the samples, minimizing the squared error plus a small curvature
penalty, subject to non-negative, non-decreasing knot values. The result is a finger
design file whose tables are the knots (evaluated by the monotone PCHIP of
:mod:`vine_plan.models.fingers`).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.models.fingers import FingerDesign
from vine_plan.units import DEG, KPA, MM


class MonotoneFit(NamedTuple):
    """A monotone least-squares fit on pressure knots."""

    knots: np.ndarray
    """Knot pressures, shape (k,), in the samples' unit."""
    values: np.ndarray
    """Fitted non-decreasing values at the knots, shape (k,)."""
    rms: float
    """Root-mean-square residual at the samples, in the values' unit."""
    status: str
    """The solver's status."""


def fit_monotone(x, y, knots, smoothing: float = 1e-3) -> MonotoneFit:
    """Fit non-negative, non-decreasing knot values to samples (x, y) with Clarabel."""
    import cvxpy as cp

    x, y, knots = (np.asarray(a, dtype=float) for a in (x, y, knots))
    k = len(knots)
    idx = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, k - 2)
    t = (x - knots[idx]) / (knots[idx + 1] - knots[idx])
    a = np.zeros((len(x), k))
    a[np.arange(len(x)), idx] = 1 - t
    a[np.arange(len(x)), idx + 1] = t
    v = cp.Variable(k)
    scale = max(float(np.ptp(y)), 1e-9)
    objective = cp.sum_squares((a @ v - y) / scale) + smoothing * len(x) * cp.sum_squares(cp.diff(v, 2) / scale)
    prob = cp.Problem(cp.Minimize(objective), [cp.diff(v) >= 0, v >= 0])
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as e:
        raise InvalidInputError(f"calibration fit failed in the Clarabel solver: {e}") from e
    if v.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        raise InvalidInputError(f"calibration fit failed: solver status {prob.status}")
    values = np.maximum.accumulate(np.maximum(v.value, 0.0))  # remove solver round-off below 0 / dips
    rms = float(np.sqrt(np.mean((a @ values - y) ** 2)))
    return MonotoneFit(knots, values, rms, prob.status)


def read_samples(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(pressure_kpa, angle_deg) and (pressure_kpa, force_n) samples from a CSV file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise InvalidInputError(f"{p}: cannot read samples: {e.strerror}") from e
    rows = list(csv.DictReader(line for line in text.splitlines() if line.strip() and not line.startswith("#")))
    need = {"pressure_kpa"}
    cols = set(rows[0]) if rows else set()
    if not rows or not need <= cols or not ({"angle_deg", "force_n"} & cols):
        raise InvalidInputError(
            f"{p}: needs a header with pressure_kpa and angle_deg and/or force_n, found {sorted(cols) or 'no rows'}"
        )
    pa, aa, pf, ff = [], [], [], []
    for i, row in enumerate(rows, start=2):

        def num(col, row=row, i=i):
            s = (row.get(col) or "").strip()
            if not s:
                return None
            try:
                v = float(s)
            except ValueError:
                raise InvalidInputError(f"{p}: line {i}: {col} = {s!r}: must be a number") from None
            if not math.isfinite(v):
                raise InvalidInputError(f"{p}: line {i}: {col} = {s!r}: must be a finite number")
            return v

        pr = num("pressure_kpa")
        if pr is None or pr < 0:
            raise InvalidInputError(f"{p}: line {i}: pressure_kpa = {pr!r}: must be a number >= 0 [kPa]")
        ang, frc = num("angle_deg"), num("force_n")
        if ang is not None:
            pa.append(pr)
            aa.append(ang)
        if frc is not None:
            pf.append(pr)
            ff.append(frc)
    for name, xs in (("angle_deg", pa), ("force_n", pf)):
        if len(xs) < 3 or len(set(xs)) < 2:
            raise InvalidInputError(f"{p}: {name}: needs at least 3 samples at 2 or more pressures, found {len(xs)}")
    return np.array(pa), np.array(aa), np.array(pf), np.array(ff)


def calibrate_finger(
    path: str | Path,
    name: str,
    length_mm: float,
    pleats: int,
    knot_step_kpa: float = 5.0,
    thickness_mm: float = 12.0,
    standoff_mm: float = 0.0,
) -> FingerDesign:
    """Fit a finger design to measured samples; the design records its fit residuals."""
    if not math.isfinite(length_mm) or length_mm <= 0:
        raise InvalidInputError(f"length_mm = {length_mm!r}: must be a finite number > 0 [mm]")
    if pleats < 1:
        raise InvalidInputError(f"pleats = {pleats!r}: must be an integer >= 1")
    if not math.isfinite(thickness_mm) or not 0 < thickness_mm <= length_mm:
        raise InvalidInputError(f"thickness_mm = {thickness_mm!r}: must be > 0 and at most the length [mm]")
    if not math.isfinite(standoff_mm) or not 0 <= standoff_mm <= length_mm:
        raise InvalidInputError(f"standoff_mm = {standoff_mm!r}: must be >= 0 and at most the length [mm]")
    if not math.isfinite(knot_step_kpa) or knot_step_kpa <= 0:
        raise InvalidInputError(f"knot_step_kpa = {knot_step_kpa!r}: must be > 0 [kPa]")
    pa, aa, pf, ff = read_samples(path)
    top = max(pa.max(), pf.max())
    knots = np.arange(0.0, top + knot_step_kpa * 0.999, knot_step_kpa)
    knots[-1] = max(knots[-1], top)
    bend = fit_monotone(pa, aa, knots)
    force = fit_monotone(pf, ff, knots)
    return FingerDesign(
        name=name,
        length_m=length_mm * MM,
        pleats=pleats,
        pressure_pa=tuple(float(k) * KPA for k in knots),
        bending_rad=tuple(float(v) * DEG for v in bend.values),
        force_pressure_pa=tuple(float(k) * KPA for k in knots),
        force_n=tuple(float(v) for v in force.values),
        thickness_m=thickness_mm * MM,
        standoff_m=standoff_mm * MM,
        estimate=False,
        source=f"calibrated from {Path(path).name} (monotone fit, cvxpy + Clarabel)",
        fit_residual={
            "bending_rms_deg": round(bend.rms, 6),
            "force_rms_n": round(force.rms, 6),
            "bending_samples": len(pa),
            "force_samples": len(pf),
        },
    )
