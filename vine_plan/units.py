"""The one place where the units of files, CLI and plots (mm, kPa, deg) become SI and back."""

from __future__ import annotations

import math

import numpy as np

MM = 1e-3
"""Metres per millimetre."""
KPA = 1e3
"""Pascal per kilopascal."""
DEG = math.pi / 180.0
"""Radians per degree."""
GRAM = 1e-3
"""Kilograms per gram."""


def mm_to_m(value):
    """Millimetres to metres (scalars or arrays)."""
    return np.asarray(value, dtype=float) * MM if not np.isscalar(value) else float(value) * MM


def m_to_mm(value):
    """Metres to millimetres (scalars or arrays)."""
    return np.asarray(value, dtype=float) / MM if not np.isscalar(value) else float(value) / MM


def kpa_to_pa(value):
    """Kilopascal to pascal."""
    return np.asarray(value, dtype=float) * KPA if not np.isscalar(value) else float(value) * KPA


def pa_to_kpa(value):
    """Pascal to kilopascal."""
    return np.asarray(value, dtype=float) / KPA if not np.isscalar(value) else float(value) / KPA


def deg_to_rad(value):
    """Degrees to radians."""
    return np.asarray(value, dtype=float) * DEG if not np.isscalar(value) else float(value) * DEG


def rad_to_deg(value):
    """Radians to degrees."""
    return np.asarray(value, dtype=float) / DEG if not np.isscalar(value) else float(value) / DEG
