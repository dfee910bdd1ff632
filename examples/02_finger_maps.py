"""Finger bending, the largest enclosable cylinder per pressure, and the capstan law."""

import numpy as np

import vine_plan as vp
from vine_plan.models.body import max_retraction_pressure, max_unsupported_span, roller_slip_force
from vine_plan.models.contact import FingerGeom
from vine_plan.models.fingers import finger_of
from vine_plan.models.grasp import best_enclosable_radius


def main() -> None:
    robot = vp.default_robot()
    tool = robot.tools_of("finger_set")[0]
    finger = finger_of(robot, tool.name)
    fg = FingerGeom.of(finger, tool.anchor_offset_rad, robot.torus_radius_m)
    print(f"{finger.name}: bending at 50 kPa = {np.degrees(finger.bending(50e3)):.1f} deg")
    for p_kpa in range(0, 51, 10):
        b = best_enclosable_radius(finger, fg, p_kpa * 1e3)
        print(
            f"  {p_kpa:2d} kPa: largest cylinder {2e3 * b.radius_m:6.1f} mm at toroid "
            f"{np.degrees(b.toroid_rad):5.1f} deg (band ends by {b.limit})"
        )
    print(f"roller slip force at 240 deg wrap: {roller_slip_force(22.58, 0.65, np.radians(240)):.0f} N")
    print(f"max body pressure for retraction: {max_retraction_pressure(robot) / 1e3:.1f} kPa")
    print(f"unsupported horizontal span at 4 kPa: {max_unsupported_span(robot, 4e3) * 100:.0f} cm")


if __name__ == "__main__":
    main()
