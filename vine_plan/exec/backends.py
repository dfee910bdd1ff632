"""The backends a plan runs on, by name: one registry for the ``run`` command's choices and the
session. Each entry builds the backend and the clock it runs on from the run's options (its
modules are imported only when it is built)."""

from __future__ import annotations

from collections.abc import Callable

from vine_plan.errors import InvalidInputError


def _twin_config(o):
    from vine_plan.exec.twin import DriftModel, TwinConfig

    return TwinConfig(drift=DriftModel(seed=o.seed, scale=o.drift_scale))


def _sim(robot, o, start, counts0, pressures, home):
    """The digital twin, in virtual time with ``fast``."""
    from vine_plan.exec.backend import RealClock, SimBackend, VirtualClock

    return SimBackend(robot, start, counts0, pressures, _twin_config(o)), VirtualClock() if o.fast else RealClock()


def _dry_run(robot, o, start, counts0, pressures, home):
    """Setpoints followed exactly and counted."""
    from vine_plan.exec.backend import DryRunBackend, VirtualClock

    return DryRunBackend(counts0, pressures), VirtualClock()


def _canopen(robot, o, start, counts0, pressures, home):
    """The robot's drives over CANopen, with simulated drives on the same bus for drills."""
    from vine_plan.exec.backend import RealClock
    from vine_plan.exec.canopen.backend import CanopenBackend

    sim = None
    if o.simulate_drives:
        from vine_plan.exec.sim.bus import SimulatedDrives

        try:
            sim = SimulatedDrives(
                robot,
                start,
                counts0,
                pressures,
                _twin_config(o),
                interface=o.interface,
                channel=o.channel,
                bitrate=o.bitrate,
                power_cycled=o.power_cycled,
            )
        except InvalidInputError:
            raise
        except Exception as e:  # python-can raises many types for an interface it cannot open
            raise InvalidInputError(
                f"cannot open CAN interface {o.interface!r} channel {o.channel!r} for the simulated drives: "
                f"{' '.join(str(e).split())}"
            ) from e
    try:
        be = CanopenBackend(
            robot,
            o.interface,
            o.channel,
            o.bitrate,
            simulated=sim,
            drive_mode=o.drive_mode,
            buffer_depth_s=o.buffer_depth_ms / 1e3,
            homing=home,
        )
        return be, RealClock()
    except BaseException:
        if sim is not None:
            sim.close()
        raise


BACKENDS: dict[str, Callable] = {"sim": _sim, "canopen": _canopen, "dry-run": _dry_run}
"""Backend name → builder ``(robot, options, start, counts0, pressures_pa, homing) -> (backend, clock)``
(``homing``: :class:`vine_plan.exec.canopen.setup.Homing`, canopen only)."""


def build_backend(robot, options, start, counts0, pressures, home=None):
    """The backend ``options.backend`` names, and its clock."""
    builder = BACKENDS.get(options.backend)
    if builder is None:
        raise InvalidInputError(f"backend {options.backend!r}: must be one of {', '.join(BACKENDS)}")
    return builder(robot, options, start, counts0, pressures, home)
