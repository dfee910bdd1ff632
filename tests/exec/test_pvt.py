"""PVT points for IPM: the drive's cubic passes every plan sample within the stated tolerance; records round-trip;
the feeder keeps the depth without overfilling the FIFO; SYNC periods are counted as the drives see them."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vine_plan.errors import InvalidInputError
from vine_plan.exec.canopen.pvt import (
    IPM_BUFFER_RECORDS,
    MAX_SPACING_TICKS,
    PVT_TOLERANCE_MM,
    hermite,
    interpolate,
    pack_record,
    pvt_points,
    unpack_record,
)
from vine_plan.exec.canopen.streaming import PvtFeeder, SyncPeriods

CPM = np.array([6.77e6, 5.59e6, 5.59e6, 5.59e6, 5.59e6])  # the prototype's counts per metre
CPR = 1024


@st.composite
def motions(draw):
    """Smooth-ish moves: a sum of minimum-jerk steps per axis, plus a few counts of noise."""
    n = draw(st.integers(2, 400))
    t = np.linspace(0, 1, n)
    out = np.zeros((n, 5))
    for a in range(5):
        for _ in range(draw(st.integers(0, 3))):
            t0, w = draw(st.floats(0, 1)), draw(st.floats(0.05, 1))
            amp = draw(st.floats(-2e5, 2e5))
            s = np.clip((t - t0) / w, 0, 1)
            out[:, a] += amp * (10 * s**3 - 15 * s**4 + 6 * s**5)
    noise = draw(st.integers(0, 3))
    rng = np.random.default_rng(draw(st.integers(0, 1000)))
    return np.rint(out + rng.integers(-noise, noise + 1, out.shape)).astype(np.int64)


@settings(max_examples=60, deadline=None)
@given(motions())
def test_cubic_passes_every_sample_within_tolerance(c):
    """Whatever the spacing chosen, the drive's interpolation (quantized velocity included) meets every sample."""
    pts = pvt_points(c, CPM, CPR)
    assert pts.ticks[0] == 0 and pts.ticks[-1] == len(c) - 1 and np.all(np.diff(pts.ticks) >= 1)
    assert np.all(np.diff(pts.ticks) <= MAX_SPACING_TICKS) and pts.ms[-1] == 0 and np.all(pts.ms[:-1] > 0)
    y = interpolate(pts, CPR, np.arange(len(c)))
    err_mm = np.abs(y - c) / CPM * 1e3
    assert err_mm.max() <= PVT_TOLERANCE_MM + 1e-9


def test_spacing_one_is_exact_and_smooth_moves_are_coarser():
    """max_spacing=1 puts a point on every sample; a smooth move needs far fewer points."""
    s = np.linspace(0, 1, 300)[:, None]
    c = np.rint(1e5 * (10 * s**3 - 15 * s**4 + 6 * s**5) * np.ones((1, 5))).astype(np.int64)
    assert len(pvt_points(c, CPM, CPR, max_spacing=1)) == 300
    assert len(pvt_points(c, CPM, CPR)) <= 300 // MAX_SPACING_TICKS + 3


@given(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**23), 2**23 - 1), st.integers(0, 255))
def test_record_round_trip(pos, rpm, ms):
    """8 bytes: int32 position, int24 velocity, uint8 time, little-endian."""
    v = pack_record(pos, rpm, ms)
    assert 0 <= v < 2**64 and unpack_record(v) == (pos, rpm, ms)
    assert v.to_bytes(8, "little")[:4] == pos.to_bytes(4, "little", signed=True)


@pytest.mark.parametrize(("pos", "rpm", "ms"), [(2**31, 0, 10), (0, 2**23, 10), (0, 0, 256), (0, 0, -1)])
def test_record_out_of_range_is_refused(pos, rpm, ms):
    with pytest.raises(ValueError, match="outside"):
        pack_record(pos, rpm, ms)


def test_hermite_meets_its_ends():
    assert hermite(10.0, 5.0, 30.0, -2.0, 0.1, 0.0) == pytest.approx(10.0)
    assert hermite(10.0, 5.0, 30.0, -2.0, 0.1, 0.1) == pytest.approx(30.0)


def test_feeder_keeps_the_depth_and_one_point_past_it():
    """At every tick the records sent reach past tick + depth; the FIFO never holds more than it can."""
    c = np.cumsum(np.full((500, 5), 200), axis=0)
    pts = pvt_points(c, CPM, CPR)
    f = PvtFeeder(pts, 0.3)
    assert f.peak_records <= IPM_BUFFER_RECORDS
    for k in range(500):
        f.due(k)
        if not f.all_sent:
            assert pts.ticks[f.sent - 1] > k + 30  # one point past the 30-tick depth
            in_fifo = f.sent - np.searchsorted(pts.ticks, k, side="right") + 1
            assert in_fifo <= f.peak_records
    assert f.all_sent


def test_feeder_refuses_a_depth_the_fifo_cannot_hold():
    c = np.cumsum(np.full((500, 5), 200), axis=0)
    with pytest.raises(InvalidInputError, match="holds 64"):
        PvtFeeder(pvt_points(c, CPM, CPR, max_spacing=1), 1.0)


def test_sync_periods():
    """A 50 ms gap is four missed periods; two SYNCs in one period is one doubled period."""
    s = SyncPeriods()
    for t in (0.0, 0.010, 0.020, 0.070, 0.080, 0.0845, 0.090, 0.1003):
        s.sent(t)
    assert s.summary()["missed_sync_periods"] == 4
    assert s.summary()["doubled_sync_periods"] == 1
    assert s.longest_gap_s == pytest.approx(0.05)
    late = SyncPeriods()  # a loop is never early: up to 4.9 ms late every period is on time
    rng = np.random.default_rng(0)
    for k in range(1000):
        late.sent(k * 0.01 + rng.uniform(0, 0.0049))
    assert late.missed == 0 and late.doubled == 0
    once = SyncPeriods()  # 6 ms late once: that period got no setpoint, the next two
    for k in range(100):
        once.sent(k * 0.01 + (0.006 if k == 50 else 0.0))
    assert (once.missed, once.doubled) == (1, 1)
