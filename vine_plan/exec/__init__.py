"""Execution: backends (the digital twin, a dry run, CiA 402 drives over CANopen in canopen/ and
simulated drives in sim/), the executor, telemetry and state."""
