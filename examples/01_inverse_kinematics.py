"""Inverse and forward kinematics on the paper's prototype, and the five motion modes."""

import numpy as np

import vine_plan as vp


def main() -> None:
    robot = vp.default_robot()
    home = vp.TipState.home(robot)
    for name, move in [
        ("eversion growth 100 mm", vp.eversion_growth(robot, home, 0.1)),
        ("wall retraction 50 mm", vp.wall_retraction(robot, home, 0.05)),
        ("cycling 30 mm", vp.cycling(robot, home, 0.03)),
        ("body extension 50 mm", vp.body_extension(robot, home, 0.05)),
        ("steering 10 deg pitch", vp.steering(robot, home, np.radians(10))),
    ]:
        print(f"{name:<24} travel_mm={np.round(move.travel_m * 1e3, 2).tolist()}")
    target = vp.TipState.from_mm([30, -20, 450], 15)
    move = vp.move_to(robot, home, target)
    fk = vp.forward_kinematics(robot, home, move.travel_m)
    print("FK back:", np.round(fk.state.tip_m * 1e3, 6).tolist(), "mm; residual", fk.residual_m, "m")


if __name__ == "__main__":
    main()
