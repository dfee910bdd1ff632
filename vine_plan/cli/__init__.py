"""The ``vine-plan`` command: :mod:`.parser` reads the arguments, :mod:`.commands` does the
job and returns a result dict, :mod:`.render` prints it (or ``--json`` prints it as JSON).

Exit codes: 0 success, 1 a benchmark outcome that differs from its expectation, 2 invalid
input, 3 infeasible request, 4 a run that did not succeed. Errors are one line on stderr,
never a traceback; with ``--json`` stdout is always one JSON object, on failure too
(``error``, ``exit_code`` and, where infeasible, ``reasons``).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Sequence

from vine_plan.cli.parser import UsageError, build_parser
from vine_plan.errors import InfeasibleError, InvalidInputError, VinePlanError

__all__ = ["build_parser", "main", "run"]


def _emit_json(obj: dict) -> None:
    print(json.dumps(obj, indent=2, allow_nan=False, default=_jsonable), flush=True)


def _jsonable(v):
    import numpy as np

    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON serializable: {type(v).__name__}")


def _fail(args, what: str, message: str, code: int, reasons: tuple[str, ...] = ()) -> int:
    """Report a failure: one line on stderr (``vine-plan: <what>: <message>``), and one JSON
    object on stdout with --json."""
    msg = " ".join(str(message).split())
    print(f"vine-plan: {what}: {msg}", file=sys.stderr, flush=True)
    if getattr(args, "json", False):
        out: dict = {"error": msg, "exit_code": code}
        if reasons:
            out["reasons"] = [" ".join(r.split()) for r in reasons]
        _emit_json(out)
    return code


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""What stops a command: Ctrl-C, and SIGTERM (a service manager, ``kill``, a script's ``kill %1``)."""


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _stop_on_signals() -> dict:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the main thread, installed explicitly: a job
    started in the background of a script inherits SIGINT ignored, and SIGTERM would kill it
    without a word. ``run`` puts its own handlers over these while it streams (an operator stop).
    Returns the handlers to restore."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    old = {}
    for sig in STOP_SIGNALS:
        old[sig] = signal.getsignal(sig)
        signal.signal(sig, _interrupt)
    return old


def _restore(old: dict) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    from vine_plan.cli import commands, render

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as e:
        wants_json = "--json" in (sys.argv[1:] if argv is None else list(argv))
        return _fail(argparse.Namespace(json=wants_json), "error", str(e), InvalidInputError.exit_code)
    except SystemExit as e:  # --help
        return int(e.code or 0)
    module, _, name = args.func.rpartition(".")
    old = _stop_on_signals()
    try:
        if module:
            import importlib

            command = getattr(importlib.import_module(f"vine_plan.cli.{module}"), name)
        else:
            command = getattr(commands, name)
        result, code = command(args)
    except InfeasibleError as e:
        return _fail(args, "infeasible", str(e), e.exit_code, e.reasons)
    except VinePlanError as e:
        return _fail(args, "error", str(e), e.exit_code)
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM before the command could stop by itself: no traceback
        why = str(e) or "SIGINT"
        return _fail(args, "error", f"interrupted ({why})", 130)
    finally:
        _restore(old)
    try:
        if args.json:
            _emit_json({**result, "exit_code": code})
        else:
            for line in getattr(render, name)(result):
                print(line)
            sys.stdout.flush()
    except BrokenPipeError:
        return code
    if code and "error" in result:
        print(f"vine-plan: {' '.join(str(result['error']).split())}", file=sys.stderr, flush=True)
    return code


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())
