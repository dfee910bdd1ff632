"""The digital twin's physics: drives, membrane slip, pressure regulators, tip tracker.

- Drives: each motor follows its position setpoint through a first-order lag (time
  constant ``lag_s``); the encoder reports the motor position quantized to whole counts.
- Membrane: what the membrane really travels differs from the encoder's travel by a
  per-axis traction bias (asymmetric roller traction, spool build-up) and a slip random
  walk proportional to the distance moved, both seeded (paper Results: open-loop errors
  of 5–7 % "arise from passive material drift caused by asymmetric roller traction").
  The true tip pose follows from the true travel by forward kinematics.
- Pressure regulators: rate-limited first-order systems on each channel.
- Tip tracker: a 6-DoF sensor at the tip (and one on the distal membrane point) sampled
  at 80 Hz with noise (paper S6: trakSTAR at 80 Hz).

Faults for drills (``drive-fault``, ``following-error``, ``heartbeat-loss``, ``nmt-stop``,
``stale-tpdo``, ``pressure-stuck``) are injected here so that every backend built on the twin
shows them the same way. A quick stop (``halted``, or an axis in NMT STOPPED) decelerates the
motors to rest at the robot's acceleration limit over the following periods.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vine_plan.models.kinematics import TipState, forward_kinematics
from vine_plan.robot.spec import RobotSpec

TRACKER_HZ = 80.0


@dataclass
class DriftModel:
    """Seeded membrane drift: what the membrane really travels per metre of encoder travel.

    Calibrated to the paper's open-loop errors (Results, Fig. 3B: 5.0–6.8 % of the maximum
    excursion, i.e. of the full span): axial extension and cycling both err by
    ½(b_tail + b_wall) of their travel (5.0 % and 5.7 % measured); planar steering errs by
    about |b_wall| of the displacement from the centre (2.7 mm on a ±20 mm H, 5.1 mm on
    ±40 mm arms: ≈ 13 %). The paper's waypoints are not published, so no one bias matches
    all four exactly; the defaults b_wall = −9 % (the wall rollers under-deliver) and
    b_tail = −5 % put all four at 4–9 % (mean ≈ 6 %, see ``benchmarks/trajectories.py``).
    Each run draws its biases around them (``spread``),
    plus a small asymmetry between the four walls and a slip random walk. ``scale`` = 0 is
    an ideal robot.
    """

    wall_bias: float = -0.09
    """Mean traction bias of the wall rollers [-] (calibrated, see above)."""
    tail_bias: float = -0.05
    """Mean bias of the tail spool (effective diameter) [-] (calibrated)."""
    spread: float = 0.01
    """Run-to-run standard deviation of both biases [-]."""
    asymmetry: float = 0.003
    """Standard deviation of each wall's own bias around the common one [-]."""
    slip_sigma: float = 0.001
    """Slip random walk per sqrt(metre) moved [sqrt(m)]."""
    scale: float = 1.0
    """Multiplier on all of the above (0: no drift)."""
    seed: int = 0
    """Random seed."""
    bias: np.ndarray | None = None
    """Explicit per-axis bias (overrides the model), shape (5,)."""

    def draw(self) -> tuple[np.ndarray, np.random.Generator]:
        """The per-axis bias vector and the generator for slip."""
        rng = np.random.default_rng(self.seed)
        if self.bias is not None:
            return np.asarray(self.bias, float), rng
        wall = self.wall_bias + rng.normal(0.0, self.spread)
        tail = self.tail_bias + rng.normal(0.0, self.spread)
        walls = wall + rng.normal(0.0, self.asymmetry, 4)
        return self.scale * np.concatenate([[tail], walls]), rng


class SlipPath:
    """The membrane's slip on each axis as a Brownian path in the distance its motor has moved
    [m]: the same travel slips the same, however it was timed, stopped or resumed. Drawn lazily
    from its own generator, on a grid of :data:`STEP_M`, linear between the grid points."""

    STEP_M = 1e-4

    def __init__(self, seed: int, sigma: float) -> None:
        self.seed, self.sigma = int(seed), float(sigma)
        self._rng = np.random.default_rng([self.seed, 0x5119])
        self._w = np.zeros((2, 5))

    def at(self, d_m: np.ndarray) -> np.ndarray:
        """Slip at distances moved ``d_m`` (5,) [m]."""
        x = np.asarray(d_m, float) / self.STEP_M
        need = int(np.max(x)) + 2
        if need > len(self._w):
            n = max(need - len(self._w), 1024)
            steps = self._rng.normal(0.0, self.sigma * math.sqrt(self.STEP_M), (n, 5))
            self._w = np.vstack([self._w, self._w[-1] + np.cumsum(steps, axis=0)])
        i = np.floor(x).astype(int)
        f = x - i
        ax = np.arange(5)
        return self._w[i, ax] * (1.0 - f) + self._w[i + 1, ax] * f


@dataclass
class TwinConfig:
    """Parameters of the twin."""

    lag_s: float = 0.01
    """Drive tracking time constant [s]."""
    pressure_tau_s: float = 0.1
    """Pressure regulator time constant [s]."""
    tracker_noise_m: float = 1e-4
    """Tip tracker noise (standard deviation) [m]."""
    drift: DriftModel = field(default_factory=DriftModel)
    """Membrane drift model."""
    max_following_error_counts: int = 200_000
    """The drives' own following-error window (EPOS2 0x6065) [counts]."""


class TwinPhysics:
    """State and dynamics of the simulated robot, stepped with a fixed period."""

    def __init__(
        self,
        robot: RobotSpec,
        start: TipState,
        start_counts,
        pressures_pa: dict[str, float],
        config: TwinConfig | None = None,
    ) -> None:
        self.robot = robot
        self.cfg = config or TwinConfig()
        self.cpm = robot.counts_per_m
        self.start = start
        self.start_counts = np.asarray(start_counts, dtype=np.int64)
        self.motor_m = self.start_counts / self.cpm  # motor position as travel from home [m]
        self.setpoint_counts = self.start_counts.copy()
        self.true_travel_m = np.zeros(5)  # membrane really moved since the start [m]
        self.bias, self.rng = self.cfg.drift.draw()
        d = self.cfg.drift
        self.slip = SlipPath(d.seed, d.slip_sigma * d.scale)
        self.moved_m = np.zeros(5)  # distance each motor has moved since the start [m]
        self.pressure_pa = dict(pressures_pa)
        self.pressure_cmd_pa = dict(pressures_pa)
        self.t = 0.0
        self.fault = np.zeros(5, bool)
        self.stuck = np.zeros(5, bool)
        self.heartbeat_alive = True
        self.halted = False
        self.velocity_m_s = np.zeros(5)  # motor velocity over the last step [m/s]
        self.accel_m_s2 = np.asarray(robot.acceleration_m_s2, float)
        self.nmt_stopped = np.zeros(5, bool)  # drill: the drive left NMT OPERATIONAL (holds, no PDOs)
        self.tpdo_stale = np.zeros(5, bool)  # drill: the drive's position feedback stopped updating
        self.tpdo_frozen = self.start_counts.copy()  # the last position feedback before it went stale
        self.tpdo_stale_since = 0.0
        self.pressure_stuck = False  # drill: the regulators ignore new setpoints
        self._tip_cache = (None, start)
        self._last_tracker_t = -1.0
        self._tracker = None

    # ---------------------------------------------------------------- inputs
    def command(self, counts, pressures_pa: dict[str, float] | None = None) -> None:
        """Set the motor setpoints [counts] and pressure setpoints [Pa]."""
        self.setpoint_counts = np.asarray(counts, dtype=np.int64).copy()
        if pressures_pa:
            self.command_pressures(pressures_pa)

    def command_pressures(self, pressures_pa: dict[str, float]) -> None:
        """Set pressure setpoints [Pa] (ignored while the regulators are stuck)."""
        if not self.pressure_stuck:
            self.pressure_cmd_pa.update(pressures_pa)

    def quick_stop(self) -> None:
        """Decelerate to rest at the acceleration limit and hold where the motors come to rest."""
        self.halted = True

    def at_rest(self) -> bool:
        """Every motor at rest."""
        return not np.any(self.velocity_m_s)

    def release_stop(self) -> None:
        """Allow motion again (after a fault reset / resume): faults and drills cleared."""
        self.halted = False
        self.fault[:] = False
        self.nmt_stopped[:] = False
        self.tpdo_stale[:] = False
        self.pressure_stuck = False
        self.velocity_m_s[:] = 0.0
        self.setpoint_counts = self.encoder_counts()

    # ---------------------------------------------------------------- dynamics
    def step(self, dt: float) -> None:
        """Advance the physics by ``dt`` seconds."""
        target = self.setpoint_counts / self.cpm
        a = 1.0 - math.exp(-dt / self.cfg.lag_s)
        move = (target - self.motor_m) * a
        hold = self.nmt_stopped | self.halted
        if hold.any():  # quick stop: brake at the acceleration limit from the current velocity
            v = self.velocity_m_s
            braked = np.sign(v) * np.maximum(np.abs(v) - self.accel_m_s2 * dt, 0.0)
            move = np.where(hold, 0.5 * (v + braked) * dt, move)
        move[self.stuck | self.fault] = 0.0
        self.velocity_m_s = np.where(hold, braked, move / dt) if hold.any() else move / dt
        self.velocity_m_s[self.stuck | self.fault] = 0.0
        self.motor_m = self.motor_m + move
        if self.halted:  # the drives' demand follows the braking profile
            self.setpoint_counts = self.encoder_counts()
        # membrane: bias plus slip, a random walk in the distance moved
        moved = self.moved_m + np.abs(move)
        slip = self.slip.at(moved) - self.slip.at(self.moved_m)
        self.moved_m = moved
        self.true_travel_m = self.true_travel_m + move * (1.0 + self.bias) + slip
        tau = self.cfg.pressure_tau_s
        for ch, cmd in self.pressure_cmd_pa.items():
            c = self.robot.pressure[ch]
            p = self.pressure_pa.get(ch, 0.0)
            dp = (cmd - p) * (1.0 - math.exp(-dt / tau))
            lim = c.rate_pa_s * dt
            self.pressure_pa[ch] = p + max(-lim, min(lim, dp))
        self.t += dt
        errs = np.abs(self.setpoint_counts - self.encoder_counts())
        self.fault |= errs > self.cfg.max_following_error_counts

    # ---------------------------------------------------------------- outputs
    def encoder_counts(self) -> np.ndarray:
        """Encoder positions, quantized [counts]."""
        return np.floor(self.motor_m * self.cpm + 0.5).astype(np.int64)

    def true_state(self) -> TipState:
        """The true tip pose and membrane offset (forward kinematics of the true travel)."""
        key = self.true_travel_m.tobytes()
        if self._tip_cache[0] != key:
            guess = self._tip_cache[1]
            fk = forward_kinematics(self.robot, self.start, self.true_travel_m, guess=guess)
            self._tip_cache = (key, fk.state)
        return self._tip_cache[1]

    def tracker(self) -> tuple[float, np.ndarray, float] | None:
        """The latest 80 Hz tracker sample: (time [s], tip [m] (3,), membrane offset [m]), or None."""
        if self.t - self._last_tracker_t >= 1.0 / TRACKER_HZ - 1e-9:
            s = self.true_state()
            noise = self.cfg.tracker_noise_m
            self._tracker = (self.t, s.tip_m + self.rng.normal(0, noise, 3), s.zeta_m + self.rng.normal(0, noise))
            self._last_tracker_t = self.t
        return self._tracker

    # ---------------------------------------------------------------- truth kept across a resume
    def snapshot(self) -> dict:
        """The twin's truth (what no encoder sees), for the state file's ``twin`` section: where the
        true travel is counted from, the motors, the membrane's true travel, the drawn biases, the
        drift generator's state [m], and the regulators' true pressures [Pa]."""
        import json

        return {
            "start_tip_m": [float(v) for v in self.start.tip_m],
            "start_zeta_m": float(self.start.zeta_m),
            "motor_m": [float(v) for v in self.motor_m],
            "true_travel_m": [float(v) for v in self.true_travel_m],
            "moved_m": [float(v) for v in self.moved_m],
            "bias": [float(v) for v in self.bias],
            "slip_seed": self.slip.seed,
            "slip_sigma": self.slip.sigma,
            "rng": json.dumps(self.rng.bit_generator.state),
            "pressure_pa": {ch: float(v) for ch, v in self.pressure_pa.items()},
        }

    def restore(self, snap: dict) -> None:
        """Continue the physical run a :meth:`snapshot` was taken of (a resume after a stop or a crash)."""
        import json

        self.start = TipState(np.asarray(snap["start_tip_m"], float), float(snap["start_zeta_m"]))
        self.motor_m = np.asarray(snap["motor_m"], float)
        self.true_travel_m = np.asarray(snap["true_travel_m"], float)
        self.bias = np.asarray(snap["bias"], float)
        self.moved_m = np.asarray(snap["moved_m"], float)
        self.slip = SlipPath(snap["slip_seed"], snap["slip_sigma"])
        self.rng.bit_generator.state = json.loads(snap["rng"])
        for ch, v in snap.get("pressure_pa", {}).items():  # the regulators' true pressures (held through the stop)
            if ch in self.pressure_pa:
                self.pressure_pa[ch] = float(v)
        self.setpoint_counts = self.encoder_counts()
        self.tpdo_frozen = self.setpoint_counts.copy()
        self.velocity_m_s = np.zeros(5)
        self._tip_cache = (None, self.start)

    # ---------------------------------------------------------------- faults
    def inject(self, fault: str, axis: int = 1) -> None:
        """Inject a drill fault on an axis (default w1)."""
        if fault == "drive-fault":
            self.fault[axis] = True
        elif fault == "following-error":
            self.stuck[axis] = True
        elif fault == "heartbeat-loss":
            self.heartbeat_alive = False
        elif fault == "nmt-stop":
            self.nmt_stopped[axis] = True
        elif fault == "stale-tpdo":
            if not self.tpdo_stale.any():
                self.tpdo_frozen = self.encoder_counts()
                self.tpdo_stale_since = self.t
            self.tpdo_stale[axis] = True
        elif fault == "pressure-stuck":
            self.pressure_stuck = True
        else:
            raise ValueError(f"unknown fault {fault!r}")
