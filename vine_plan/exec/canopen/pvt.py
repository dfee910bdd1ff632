"""PVT points for EPOS2 interpolated position mode, from a plan's 10 ms motor samples.

In IPM the drive interpolates between position–velocity–time records with a cubic (the
Hermite cubic through both points' positions and velocities), on its own clock. The plan
already holds positions on the 10 ms grid; velocities are their central differences (zero at
the plan's ends, where it is at rest). Points are chosen greedily: from each point the next
is the farthest sample (at most :data:`MAX_SPACING_TICKS` periods, within the record time's
UNSIGNED8 [ms]) for which the cubic the drive will run, with the velocity quantized as it is
sent, passes every plan sample in between within :data:`PVT_TOLERANCE_MM` on every axis. All
five drives get points at the same sample times, so one record index is one time on every
drive. The last point's time is 0: the motion ends there and the drive holds it.

A record is 8 bytes, little-endian: position INTEGER32 [counts], velocity INTEGER24
(:data:`IPM_VELOCITY_UNIT`: rpm of the motor shaft), time UNSIGNED8
[ms] to the next point. :func:`pack_record` / :func:`unpack_record` are that layout, used
by the backend that sends records and by the simulated drives that receive them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vine_plan.plan import MOTOR_DT
from vine_plan.units import MM

# ---------------------------------------------------------------------- interpolated position mode
# Facts from maxon's application note "Interpolation Position Mode" (EPOS2, December 2008), as
# the issue quotes it: a FIFO of 64 PVT records, 8 bytes each (position INTEGER32 [counts], velocity
# INTEGER24, time UNSIGNED8 [ms]), at least two records while interpolation is active, else a
# queue-underflow emergency and the fault reaction. Our reading of the EPOS2 firmware specification
# for the rest (sub-indices, status bits, the velocity unit, time 0 ending a motion) is marked
# "reading" below and is what the simulated drives enforce: confirm it on the first real drive.
IPM_BUFFER_RECORDS = 64
"""FIFO capacity of an EPOS2 in IPM [records] (0x60C4:1)."""
IPM_MIN_RECORDS = 2
"""Records the FIFO must hold while interpolating (the segment being interpolated and the next)."""
IPM_RECORD_MAX_MS = 255
"""Longest record time (UNSIGNED8) [ms]."""
IPM_VELOCITY_UNIT = "rpm"
"""Reading: a PVT record's velocity is in rpm of the motor shaft (counts/s x 60 / counts_per_rev)."""

PVT_TOLERANCE_MM = 0.02
"""Largest distance between the drive's interpolated position and any plan sample [mm]."""
MAX_SPACING_TICKS = 10
"""Longest spacing of two points [motor periods] (100 ms, below the record time's
:data:`IPM_RECORD_MAX_MS`: a 300 ms buffer
holds at least three points)."""
assert MAX_SPACING_TICKS * round(MOTOR_DT * 1000) <= IPM_RECORD_MAX_MS
INT24_MAX = 2**23 - 1
"""Largest velocity a record holds."""


@dataclass(frozen=True)
class PvtPoints:
    """The PVT points of one motion, common to the five drives."""

    ticks: np.ndarray
    """Plan sample index of each point, shape (m,), strictly increasing from 0 to the last sample."""
    counts: np.ndarray
    """Position of each point [counts], shape (m, 5)."""
    rpm: np.ndarray
    """Velocity of each point as sent [rpm of the motor shaft], shape (m, 5)."""
    ms: np.ndarray
    """Time from each point to the next [ms], shape (m,); 0 on the last point."""

    def __len__(self) -> int:
        return len(self.ticks)

    def record(self, i: int, axis: int) -> int:
        """Record ``i`` of drive ``axis``, packed (see :func:`pack_record`)."""
        return pack_record(int(self.counts[i, axis]), int(self.rpm[i, axis]), int(self.ms[i]))


def pack_record(position: int, rpm: int, ms: int) -> int:
    """One PVT record as the UNSIGNED64 written to 0x20C1 (bytes: position int32, velocity int24, time u8)."""
    if not -(2**31) <= position < 2**31:
        raise ValueError(f"PVT position {position} counts outside INTEGER32")
    if not -INT24_MAX - 1 <= rpm <= INT24_MAX:
        raise ValueError(f"PVT velocity {rpm} rpm outside INTEGER24")
    if not 0 <= ms <= IPM_RECORD_MAX_MS:
        raise ValueError(f"PVT time {ms} ms outside UNSIGNED8")
    return (position & 0xFFFFFFFF) | ((rpm & 0xFFFFFF) << 32) | (ms << 56)


def unpack_record(value: int) -> tuple[int, int, int]:
    """(position [counts], velocity [rpm], time [ms]) of a packed record."""
    pos = value & 0xFFFFFFFF
    rpm = (value >> 32) & 0xFFFFFF
    ms = (value >> 56) & 0xFF
    return pos - (1 << 32) if pos & 0x80000000 else pos, rpm - (1 << 24) if rpm & 0x800000 else rpm, ms


def rpm_to_counts_s(rpm, counts_per_rev: float):
    """Velocity of a record [rpm of the motor shaft] → [counts/s]."""
    return np.asarray(rpm, float) * counts_per_rev / 60.0


def counts_s_to_rpm(v, counts_per_rev: float) -> np.ndarray:
    """Velocity [counts/s] → the record's integer [rpm of the motor shaft]."""
    return np.rint(np.asarray(v, float) * 60.0 / counts_per_rev).astype(np.int64)


def hermite(p0, v0, p1, v1, duration_s: float, s):
    """Position of the cubic through (p0, v0) at 0 and (p1, v1) at ``duration_s``, at times ``s`` [s]
    (positions in counts, velocities in counts/s; broadcasts)."""
    s = np.asarray(s, float)
    if duration_s <= 0:
        return np.broadcast_to(np.asarray(p1, float), np.broadcast(s, p1).shape).copy()
    u = s / duration_s
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * duration_s * v0 + h01 * p1 + h11 * duration_s * v1


def sample_velocity(counts: np.ndarray, dt: float = MOTOR_DT) -> np.ndarray:
    """Velocity at each sample [counts/s]: central differences, zero at both ends (rest)."""
    c = np.asarray(counts, float)
    v = np.zeros_like(c)
    if len(c) > 2:
        v[1:-1] = (c[2:] - c[:-2]) / (2 * dt)
    return v


def pvt_points(
    counts: np.ndarray,
    counts_per_m: np.ndarray,
    counts_per_rev: float,
    tolerance_mm: float = PVT_TOLERANCE_MM,
    max_spacing: int = MAX_SPACING_TICKS,
) -> PvtPoints:
    """The points of a motion through the samples ``counts`` (n, 5) on the 10 ms grid.

    ``max_spacing=1`` gives one point per sample (exact at every sample by construction)."""
    c = np.asarray(counts, np.int64)
    n = len(c)
    if n == 0:
        raise ValueError("a motion needs at least one sample")
    tol = tolerance_mm * MM * np.asarray(counts_per_m, float)
    rpm = counts_s_to_rpm(sample_velocity(c), counts_per_rev)
    v = rpm_to_counts_s(rpm, counts_per_rev)  # what the drive will use
    ticks = [0]
    i = 0
    while i < n - 1:
        j = min(i + max_spacing, n - 1)
        while j > i + 1:
            s = (np.arange(i + 1, j) - i)[:, None] * MOTOR_DT
            path = hermite(c[i], v[i], c[j], v[j], (j - i) * MOTOR_DT, s)
            if np.all(np.abs(path - c[i + 1 : j]) <= tol):
                break
            j -= 1
        ticks.append(j)
        i = j
    t = np.asarray(ticks, np.int64)
    ms = np.zeros(len(t), np.int64)
    ms[:-1] = np.diff(t) * round(MOTOR_DT * 1000)
    return PvtPoints(t, c[t].copy(), rpm[t].copy(), ms)


def interpolate(points: PvtPoints, counts_per_rev: float, ticks) -> np.ndarray:
    """The drive's interpolated position [counts] at plan sample indices ``ticks`` (shape (k,)) → (k, 5)."""
    ticks = np.asarray(ticks, float)
    v = rpm_to_counts_s(points.rpm, counts_per_rev)
    out = np.empty((len(ticks), points.counts.shape[1]))
    seg = np.clip(np.searchsorted(points.ticks, ticks, side="right") - 1, 0, len(points) - 1)
    for r, (k, i) in enumerate(zip(ticks, seg, strict=True)):
        if i >= len(points) - 1:
            out[r] = points.counts[-1]
            continue
        d = (points.ticks[i + 1] - points.ticks[i]) * MOTOR_DT
        out[r] = hermite(points.counts[i], v[i], points.counts[i + 1], v[i + 1], d, (k - points.ticks[i]) * MOTOR_DT)
    return out
