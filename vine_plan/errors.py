"""One exception family for vine_plan, each member carrying the CLI exit code it maps to.

Exit codes for the whole tool: 0 success, 2 invalid input, 3 infeasible request,
4 an execution that did not succeed.
"""

from __future__ import annotations


class VinePlanError(Exception):
    """Base of every error vine_plan raises on purpose; ``exit_code`` is what the CLI returns."""

    exit_code = 1


class InvalidInputError(VinePlanError, ValueError):
    """Input that is malformed or outside the model's domain (a file, a field, an argument)."""

    exit_code = 2


class InfeasibleError(VinePlanError):
    """A well-formed request the robot cannot carry out; ``reasons`` lists why."""

    exit_code = 3

    def __init__(self, message: str, reasons: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.reasons = tuple(reasons) if reasons else (message,)


class ExecutionError(VinePlanError):
    """A run on a backend that did not end in success."""

    exit_code = 4


def field_error(where: str, field: str, value: object, allowed: str) -> InvalidInputError:
    """Build the one-line error that names the place, the field, the value and what is allowed."""
    prefix = f"{where}: " if where else ""
    return InvalidInputError(f"{prefix}{field} = {value!r}: {allowed}")


def number_field(
    d: dict,
    key: str,
    where: str,
    unit: str,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    default: object = ...,
) -> float:
    """A finite number from a parsed file table, else a one-line error naming the field.

    ``lo`` bounds it from below (excluded when ``lo_open``), ``hi`` from above; a missing key takes ``default``
    or is an error when no default is given.
    """
    import math

    if key not in d:
        if default is ...:
            raise field_error(where, key, None, f"missing: this field is required [{unit}]")
        return default  # type: ignore[return-value]
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise field_error(where, key, v, f"must be a finite number [{unit}]")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise field_error(where, key, v, f"must be {'>' if lo_open else '>='} {lo:g} [{unit}]")
    if hi is not None and v > hi:
        raise field_error(where, key, v, f"must be <= {hi:g} [{unit}]")
    return float(v)
