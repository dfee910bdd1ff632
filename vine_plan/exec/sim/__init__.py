"""Simulated drives on a CAN bus (drills and tests): :mod:`~vine_plan.exec.sim.bus` (five drives and
the I/O node driving the digital twin), :mod:`~vine_plan.exec.sim.drive` (one generic CiA 402 drive),
:mod:`~vine_plan.exec.sim.epos2` and :mod:`~vine_plan.exec.sim.epos2_ipm` (an EPOS2's own modes).
The real backend never imports this package."""
