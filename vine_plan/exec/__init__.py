"""Execution: backends (digital twin, CANopen EPOS2, dry run), the executor, telemetry and state."""
