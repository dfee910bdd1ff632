"""Plan a grasp of the paper's strawberry, then run it on the digital twin, open and closed loop."""

from pathlib import Path

import vine_plan as vp

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    robot = vp.default_robot()
    res = vp.plan_grasp(robot, vp.load_object(ROOT / "problems" / "grasp" / "strawberry.toml"))
    print(res.why)
    print(f"margin {res.force.margin_n:.2f} N, plan {res.plan.duration_s:.1f} s in {res.timings_ms['total']:.0f} ms")
    home = vp.TipState.home(robot)
    pressures = {k: v * 1e3 for k, v in res.plan.start["pressure_kpa"].items()}
    for closed in (False, True):
        twin = vp.SimBackend(robot, home, res.plan.motor_counts[0], pressures)
        run = vp.Executor(robot, twin, vp.ExecConfig(closed_loop=closed), clock=vp.VirtualClock()).run(res.plan)
        label = "closed loop" if closed else "open loop"
        print(f"{label:<12} {run.status.value}: final tip error {run.final_tip_error_mm:.2f} mm")


if __name__ == "__main__":
    main()
