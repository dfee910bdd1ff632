"""The one place where the units of files, CLI and plots (mm, kPa, deg) become SI and back:
multiply by these constants on the way in, divide on the way out."""

from __future__ import annotations

import math

MM = 1e-3
"""Metres per millimetre."""
KPA = 1e3
"""Pascal per kilopascal."""
DEG = math.pi / 180.0
"""Radians per degree."""
GRAM = 1e-3
"""Kilograms per gram."""
