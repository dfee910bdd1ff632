"""The ``view`` sub-command: the 3D viewer of a plan, a task or a run log (:mod:`vine_plan.view`).

As in :mod:`vine_plan.cli.commands`, the function maps parsed arguments to (result dict,
exit code); :mod:`vine_plan.cli.render` prints the result.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from vine_plan.cli.commands import Result
from vine_plan.errors import InvalidInputError


def _viser() -> None:
    try:
        import viser  # noqa: F401
    except ImportError:
        raise InvalidInputError("view: the viewer needs viser: pip install 'vine-plan[view]'") from None


def view(args) -> Result:
    """Serve the scene, or render one frame (``--screenshot``), or write a recording (``--record``)."""
    from vine_plan.io import check_folder
    from vine_plan.view.sources import load_source, source_kind

    _viser()
    kind = source_kind(args.source)
    for opt, path, suffix in (("--screenshot", args.screenshot, ".png"), ("--record", args.record, ".viser")):
        if path is not None:
            if Path(path).suffix.lower() != suffix:
                raise InvalidInputError(f"view: {opt} {path}: must end in {suffix}")
            check_folder(path)
    if args.at is not None and args.screenshot is None:
        raise InvalidInputError("view: --at needs --screenshot FILE.png")
    if kind == "recording":
        if args.screenshot or args.record or args.plan:
            raise InvalidInputError(
                f"view: {args.source}: a recording is replayed as it is (no --screenshot, --record or --plan)"
            )
        from vine_plan.view.server import check_recording, replay

        info = check_recording(args.source)
        httpd, url = replay(args.source, args.host, args.port)
        out = {"source": str(args.source), "kind": kind, "title": f"recording {args.source}", **info}
        return _serve(url, args.duration, httpd.shutdown, out)
    robot = None
    if args.robot:
        from vine_plan.robot import load_robot

        robot = load_robot(args.robot)
    src = load_source(args.source, robot, args.plan)
    out = {
        "source": str(args.source),
        "kind": src.kind,
        "title": src.title,
        "robot": src.robot.name,
        "frames": len(src.timeline.t_s),
        "duration_s": round(float(src.timeline.t_s[-1]), 3),
        "things": [th.shape.name.rsplit("/", 1)[-1] for th in src.things],
        "events": len(src.timeline.events),
        "notes": src.notes,
    }
    from vine_plan.view import server

    if args.screenshot or args.record:
        if args.record:
            out.update(server.record(src, args.record))
        if args.screenshot:
            out.update(server.screenshot(src, args.screenshot, args.at))
        return out, 0
    viewer = server.Viewer(src, args.host, args.port)
    return _serve(viewer.url, args.duration, viewer.stop, out)


def _serve(url: str, duration_s: float | None, stop, out: dict) -> Result:
    """Print where the viewer is, then serve until Ctrl-C or SIGTERM (or ``duration_s``)."""
    t0 = time.monotonic()
    stopped_by = "duration"
    try:
        print(f"viewer at {url} (Ctrl-C to stop)", file=sys.stderr, flush=True)  # a signal from here on is a stop
        while duration_s is None or time.monotonic() - t0 < duration_s:
            time.sleep(0.2)
    except KeyboardInterrupt as e:  # SIGINT or SIGTERM (the CLI installs both explicitly)
        stopped_by = str(e) or "SIGINT"
    finally:
        stop()
    return {**out, "url": url, "served_s": round(time.monotonic() - t0, 1), "stopped_by": stopped_by}, 0
