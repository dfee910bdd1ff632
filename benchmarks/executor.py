"""Executor timing in real time, position mode against IPM on CANopen with simulated drives.

Run: ``python benchmarks/executor.py [--seconds S] [--stalls 100 200 250 280 320]``.

Rows, all in one run so the ratios compare like with like:

- **baseline**: the bare 100 Hz rate limiter (no backend), and a spinning probe that counts
  the gaps over 5 ms in which this process got no CPU at all (a VM's vCPU being descheduled;
  nothing in user space avoids them);
- the twin (``sim``) and CANopen in **position mode** and in **IPM**: loop lateness, missed
  and doubled SYNC periods (the host's count and the drives' own), the largest per-period
  step of the applied setpoint against the plan's largest step, the longest loop gap;
- the **longest host stall survived**: ``host-stall`` drills of growing length on a short
  plan, per mode (position mode at its default budget of 2 missed periods).
"""

from __future__ import annotations

import argparse
import time
import uuid

import numpy as np

from vine_plan.exec.backend import RealClock, SimBackend
from vine_plan.exec.canopen.backend import CanopenBackend
from vine_plan.exec.config import ExecConfig
from vine_plan.exec.executor import Executor
from vine_plan.exec.sim.bus import SimulatedDrives
from vine_plan.exec.twin import DriftModel, TwinConfig
from vine_plan.models.kinematics import TipState
from vine_plan.planning.builder import PlanBuilder
from vine_plan.robot import default_robot


def _plan(robot, seconds):
    h = TipState.home(robot)
    b = PlanBuilder(robot, h)
    while b.t < seconds:
        b.move("out", TipState(h.tip_m + np.array([0, 0, 0.04]), 0.02))
        b.move("back", h)
    return b.build("task")


def bare_rate_limiter(ticks: int) -> np.ndarray:
    clock = RealClock()
    t0 = clock.now()
    late = []
    for k in range(ticks):
        target = t0 + k * 0.01
        clock.sleep_until(target)
        late.append((clock.now() - target) * 1e3)
    return np.array(late)


def cpu_gaps(seconds: float) -> list[float]:
    """Gaps over 5 ms [ms] seen by a loop that only reads the clock."""
    t = time.monotonic()
    end, gaps = t + seconds, []
    while t < end:
        n = time.monotonic()
        if n - t > 0.005:
            gaps.append((n - t) * 1e3)
        t = n
    return gaps


def _canopen(robot, plan, mode, budget=2, injections=()):
    start = TipState.home(robot)
    pressures = {k: v * 1e3 for k, v in plan.start["pressure_kpa"].items()}
    ch = f"bench-{uuid.uuid4().hex[:6]}"
    sim = SimulatedDrives(
        robot, start, plan.motor_counts[0], pressures, TwinConfig(drift=DriftModel(scale=0.0)), channel=ch
    )
    be = CanopenBackend(robot, channel=ch, simulated=sim, drive_mode=mode)
    try:
        ex = Executor(robot, be, ExecConfig(missed_sync_budget=budget))
        ex.injections = list(injections)
        res = ex.run(plan)
        since = be.sync_periods.t_first
        seen = sim.sync_periods(since=since, until=be.sync_periods.t_last) if since is not None else None
        hist = np.array([h[1] for h in sim.history])
        seen = {**(seen or {}), "bus": sim.bus_load(since=since or be._t_start)}  # from the stream start
    finally:
        be.close()
    return res, seen, hist


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--stalls", type=float, nargs="+", default=[50, 100, 200, 250, 280, 320])
    args = ap.parse_args()
    robot = default_robot()
    plan = _plan(robot, args.seconds)
    n = len(plan.motor_counts)
    plan_step = np.abs(np.diff(plan.motor_counts, axis=0)).max(axis=0)
    base = bare_rate_limiter(n)
    gaps = cpu_gaps(args.seconds)
    start = TipState.home(robot)
    pressures = {k: v * 1e3 for k, v in plan.start["pressure_kpa"].items()}
    sim_res = Executor(robot, SimBackend(robot, start, plan.motor_counts[0], pressures)).run(plan)
    runs = {mode: _canopen(robot, plan, mode, budget=10**6) for mode in ("position", "ipm")}

    print(
        f"{n} ticks at 100 Hz ({plan.duration_s:.1f} s); CPU gaps > 5 ms with nothing else to do: {len(gaps)}", end=""
    )
    print(f" (longest {max(gaps, default=0):.1f} ms)")
    print(f"{'loop':<22}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}{'p99/bare':>9}{'gap ms':>8}  {'status':<10} timing")
    base_p99 = float(np.percentile(base, 99))
    rows = [("rate limiter alone", base, None, ""), ("sim (twin)", np.array(sim_res.lateness_ms), sim_res, "")]
    for mode, (res, seen, hist) in runs.items():
        s = res.summary()
        if mode == "position":
            step = np.array(s["largest_period_step_counts"] or plan_step)
            timing = (
                f"missed {s['missed_sync_periods']} doubled {s['doubled_sync_periods']} of {s['syncs']} SYNCs "
                f"(drives saw {seen['missed']}/{seen['doubled']}); "
                f"largest period step {np.max(step / plan_step):.2f}x plan"
            )
        else:
            step = np.abs(np.diff(hist, axis=0)).max(axis=0) if len(hist) > 1 else plan_step
            ipm = s["ipm"]
            timing = (
                f"{ipm['points']} PVT points, peak {ipm['peak_records']} records buffered; "
                f"largest period step {np.max(step / plan_step):.2f}x plan"
            )
        timing += f"; bus load mean {seen['bus']['mean']:.0%}, max {seen['bus']['max']:.0%} of a period"
        rows.append((f"canopen {mode}", np.array(res.lateness_ms), res, timing))
    for name, late, res, timing in rows:
        status = "" if res is None else res.status.value[:10]
        gap = "" if res is None else f"{res.longest_loop_gap_ms:.1f}"
        print(
            f"{name:<22}{np.median(late):>8.3f}{np.percentile(late, 99):>8.3f}{late.max():>8.1f}"
            f"{np.percentile(late, 99) / max(base_p99, 1e-6):>9.1f}{gap:>8}  {status:<10} {timing}"
        )
    short = _plan(robot, 2.0)
    print("longest host stall survived (short plan, stall at 0.8 s):")
    for mode in ("position", "ipm"):
        survived = 0.0
        for ms in args.stalls:
            res, _seen, _h = _canopen(robot, short, mode, injections=[(f"host-stall:{ms:g}", 0.8)])
            ok = res.succeeded
            print(f"  {mode:<9} {ms:>5.0f} ms: {res.status.value}")
            if ok:
                survived = max(survived, ms)
        print(f"  {mode}: longest stall survived {survived:.0f} ms")


if __name__ == "__main__":
    main()
