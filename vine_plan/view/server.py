"""The 3D viewer on viser: a local server, a scene per frame, a timeline slider and play.

:class:`Viewer` serves a :class:`~vine_plan.view.sources.ViewSource`; :func:`screenshot`
renders one frame in a headless Chromium without a person; :func:`record` writes a
``.viser`` file of the whole timeline, which :func:`replay` serves offline with viser's own
client (``?playbackPath=``).
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import io
import logging
import math
import socket
import threading
import time
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.io import atomic_write_bytes
from vine_plan.units import KPA, MM
from vine_plan.view.scene import Shape, box_mesh, cylinder_mesh, robot_shapes, rotation_to
from vine_plan.view.sources import ViewSource, carry_offset

CONNECT_TIMEOUT_S = 90.0
"""How long a screenshot waits for the headless browser to load the page [s]."""


def check_address(host: str, port: int | None) -> int:
    """``port`` (or a free one) if it can be served on ``host`` now, else a one-line error."""
    try:
        with socket.socket() as s:
            s.bind((host, port or 0))
            return s.getsockname()[1]
    except OSError as e:
        what = f"port {port} on {host}" if port else f"host {host!r}"
        raise InvalidInputError(f"view: --host/--port: cannot serve on {what}: {e.strerror or e}") from None


def check_recording(path: str | Path) -> dict:
    """A ``.viser`` recording's duration and message count, after checking it is one whole
    (zstd frame of the stated size, msgpack header with viser's keys); else a one-line error."""
    import msgspec
    import zstandard

    p = Path(path)
    size = p.stat().st_size
    if size > 2**31:
        raise InvalidInputError(f"view: {p}: {size} bytes: a recording is at most 2 GiB")
    data = p.read_bytes()
    try:
        inner = int.from_bytes(data[:8], "little")
        if len(data) < 16 or inner > 2**33:
            raise ValueError("too short or a wrong header")
        body = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=inner)
        if len(body) != inner:
            raise ValueError(f"{len(body)} bytes decompressed, {inner} stated")
        n = int.from_bytes(body[:8], "little")
        meta = msgspec.msgpack.decode(body[8 : 8 + n])
        if not isinstance(meta, dict) or not {"durationSeconds", "messages", "viserVersion"} <= set(meta):
            raise ValueError("no viser header")
    except (ValueError, zstandard.ZstdError, msgspec.DecodeError) as e:
        raise InvalidInputError(f"view: {p}: not a whole viser recording ({e})") from None
    return {"duration_s": round(float(meta["durationSeconds"]), 3), "messages": len(meta["messages"])}


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _quat(rot: np.ndarray) -> np.ndarray:
    import viser.transforms as tf

    return tf.SO3.from_matrix(np.asarray(rot, float)).wxyz


class Viewer:
    """A viser server showing one source; ``show(t)`` puts the scene at time ``t`` [s]."""

    def __init__(self, src: ViewSource, host: str = "127.0.0.1", port: int | None = None) -> None:
        import viser

        logging.getLogger("websockets").setLevel(logging.CRITICAL)  # a browser that goes away is not an error
        self.src = src
        self.host = host
        self.port = check_address(host, port)
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: stdout is the result's (--json)
            self.server = viser.ViserServer(host=host, port=self.port, verbose=False)
        self.port = self.server.get_port()  # what it really serves on
        self.up = world_up(src.robot, src.roll_rad)  # against gravity: the robot grows as it does in the lab
        self.server.scene.set_up_direction(tuple(self.up))
        self.camera = framing(src)
        self.server.initial_camera.position = tuple(self.camera[0])
        self.server.initial_camera.look_at = tuple(self.camera[1])
        self.server.initial_camera.up = tuple(self.up)
        # lights of our own, none fetched or decoded asynchronously: a screenshot is lit at once
        self.server.scene.configure_environment_map(None)
        self.server.scene.add_light_ambient("/lights/ambient", intensity=0.9)
        self.server.scene.add_light_directional("/lights/key", intensity=1.8, position=(1.0, -1.5, 2.5))
        self.server.scene.add_light_directional("/lights/fill", intensity=0.6, position=(-1.5, 1.0, 1.0))
        floor = rotation_to(self.up)  # the grid is a floor under the robot, normal to gravity
        below = -(src.robot.body_radius_m * 2.5) * self.up
        self.server.scene.add_grid(
            "/grid", width=3.0, height=3.0, cell_size=0.1, plane="xy", wxyz=_quat(floor), position=tuple(below)
        )
        self.handles: dict[str, object] = {}
        self.t_s = 0.0
        self._lock = threading.Lock()
        self._gui()
        self.show(0.0)

    @property
    def url(self) -> str:
        """Where the viewer is served."""
        return f"http://{self.host}:{self.port}/"

    def _gui(self) -> None:
        gui, tl = self.server.gui, self.src.timeline
        gui.add_markdown(f"**{self.src.title}** ({self.src.robot.name})")
        self.slider = gui.add_slider(
            "time [s]",
            min=0.0,
            max=float(tl.t_s[-1]) or 1e-3,
            step=float(np.min(np.diff(tl.t_s))) if len(tl.t_s) > 1 else 0.1,
            initial_value=0.0,
        )
        marks = sorted({round(t, 2) for t, _ in tl.events} | {round(s.t0, 2) for s in tl.segments})
        if marks:  # the phases and events on the timeline itself
            self.slider.marks = tuple(marks[:40])
        self.playing = gui.add_checkbox("play", initial_value=False)
        self.speed = gui.add_dropdown("speed", ("0.5x", "1x", "2x", "5x"), initial_value="1x")
        self.info = gui.add_markdown("")
        if tl.events:
            gui.add_markdown("**events**\n\n" + "\n".join(f"- {t:.2f} s: {what}" for t, what in tl.events[:60]))
        for note in self.src.notes:
            gui.add_markdown(f"*{note}*")
        self.slider.on_update(lambda _: self.show(float(self.slider.value)))
        threading.Thread(target=self._play, daemon=True).start()

    def _play(self) -> None:
        last = time.monotonic()
        while True:
            time.sleep(0.05)
            now = time.monotonic()
            if self.playing.value:
                end = float(self.src.timeline.t_s[-1])
                t = self.slider.value + (now - last) * float(self.speed.value.rstrip("x"))
                self.slider.value = 0.0 if t > end else t
            last = now

    def _put(self, shape: Shape) -> None:
        """Add a shape, or move the one of that name (viser updates props in place)."""
        sc, d, h = self.server.scene, shape.data, self.handles.get(shape.name)
        if shape.kind in ("cylinder", "box"):
            v, f = cylinder_mesh(d) if shape.kind == "cylinder" else box_mesh(d)
            shape = Shape(shape.name, "mesh", shape.color, {"vertices": v, "faces": f}, shape.opacity)
            d = shape.data
        if h is not None and getattr(h, "_vp_kind", None) == shape.kind:
            if shape.kind == "mesh":
                h.vertices = np.asarray(d["vertices"], np.float32)
            elif shape.kind == "points":
                h.points = np.asarray(d["points"], np.float32)
            elif shape.kind == "lines":
                h.points = np.asarray(d["segments"], np.float32)
                h.thickness = float(d["thickness"])
            else:
                h.position = tuple(np.asarray(d["center"], float))
            h.visible = True
            return
        if shape.kind == "mesh" and d.get("wireframe"):
            h = sc.add_mesh_simple(shape.name, d["vertices"], d["faces"], color=shape.color, wireframe=True)
        elif shape.kind == "mesh":
            h = sc.add_mesh_simple(
                shape.name, d["vertices"], d["faces"], color=shape.color, opacity=shape.opacity, side="double"
            )
        elif shape.kind == "points":
            h = sc.add_point_cloud(shape.name, np.asarray(d["points"], np.float32), colors=shape.color,
                                   point_size=float(d["size"]))  # fmt: skip
        elif shape.kind == "lines":
            h = sc.add_line_segments(
                shape.name, np.asarray(d["segments"], np.float32), colors=shape.color, thickness=float(d["thickness"])
            )
        else:
            h = sc.add_icosphere(
                shape.name,
                radius=float(d["radius"]),
                color=shape.color,
                opacity=shape.opacity,
                position=tuple(np.asarray(d["center"], float)),
            )
        h._vp_kind = shape.kind
        self.handles[shape.name] = h

    def shapes_at(self, t: float) -> list[Shape]:
        """Everything in the scene at time ``t`` [s]."""
        from vine_plan.view.scene import moved

        src, tl = self.src, self.src.timeline
        i = tl.index_at(t)
        state, p = tl.states[i], tl.pressures_pa[i]
        on = src.bending_rad if src.on_object(t) else None  # on the object: bent only as far as the grasp
        out = robot_shapes(src.robot, state, p, bending=on)
        if tl.measured is not None:
            out += robot_shapes(src.robot, tl.measured[i], p, prefix="/measured", measured=True)
        out += [moved(th.shape, carry_offset(src, th, t)) for th in src.things]
        return out

    def show(self, t: float) -> None:
        """Put the scene at time ``t`` [s]."""
        with self._lock:
            tl = self.src.timeline
            t = float(np.clip(t, 0.0, tl.t_s[-1]))
            self.t_s = t
            shapes = self.shapes_at(t)
            names = {s.name for s in shapes}
            with self.server.atomic():
                for s in shapes:
                    self._put(s)
                for name, h in self.handles.items():
                    if name not in names:
                        h.visible = False
            self.info.content = self._info(t)

    def _info(self, t: float) -> str:
        tl = self.src.timeline
        i = tl.index_at(t)
        st = tl.states[i]
        seg = tl.segment_at(t)
        lines = [
            f"**t = {t + 0.0:.2f} s** of {tl.t_s[-1]:.2f} s",
            f"segment: {seg.label}" + (f" — {seg.note}" if seg.note else "") if seg else "segment: —",
            "tip [mm]: " + ", ".join(f"{v / MM:.1f}" for v in st.tip_m) + f"; ζ {st.zeta_m / MM:.1f} mm",
            "pressures [kPa]: " + ", ".join(f"{ch} {p / KPA:.1f}" for ch, p in tl.pressures_pa[i].items()),
        ]
        if tl.measured is not None:
            err = np.linalg.norm(np.asarray(tl.measured[i].tip_m) - np.asarray(st.tip_m)) / MM
            lines.append(
                f"measured tip off the commanded by {err:.2f} mm (orange wireframe: forward kinematics of the "
                "drives' measured counts; roller slip is not in the counts)"
            )
            past = [w for te, w in tl.events if te <= t + 1e-9]
            if past:
                lines.append(f"last event: {past[-1]}")
        return "\n\n".join(lines)

    def wait_for_client(self, timeout_s: float = CONNECT_TIMEOUT_S):
        """The first browser client to connect (InvalidInputError after ``timeout_s``)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            clients = self.server.get_clients()
            if clients:
                return next(iter(clients.values()))
            time.sleep(0.05)
        raise InvalidInputError(f"view: no browser connected to {self.url} within {timeout_s:.0f} s")

    def render(self, client, width: int = 1280, height: int = 800) -> np.ndarray:
        """What ``client`` shows now, as RGB on white, shape (height, width, 3)."""
        client.flush()
        time.sleep(0.3)  # the browser applies the last messages before it renders
        img = client.get_render(
            height,
            width,
            position=self.camera[0],
            wxyz=_look_quat(*self.camera, self.up),
            fov=math.radians(50),
            transport_format="png",
            timeout=60.0,
        )
        rgb, alpha = img[..., :3].astype(float), img[..., 3:4].astype(float) / 255.0
        return (rgb * alpha + 255.0 * (1 - alpha)).astype(np.uint8)

    def stop(self) -> None:
        """Stop the server."""
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()


def framing(src: ViewSource) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target that frame the robot over the whole timeline and its things."""
    pts = [np.asarray(st.tip_m, float) for st in src.timeline.states]
    pts += [np.asarray(th.shape.data["center"], float) for th in src.things]
    rb = src.robot.body_radius_m
    pts += [np.array([x, y, 0.0]) for x in (-2 * rb, 2 * rb) for y in (-2 * rb, 2 * rb)]
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = (lo + hi) / 2
    size = max(float(np.linalg.norm(hi - lo)), 0.3)
    up = world_up(src.robot, src.roll_rad)
    along = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    across = np.cross(up, along)
    view = 0.85 * across - 0.35 * along + 0.45 * up
    return target + view / np.linalg.norm(view) * size * 1.2, target


def world_up(robot, roll_rad: float = 0.0) -> np.ndarray:
    """The up direction of the scene: against the robot's gravity, in the base frame turned by
    ``roll_rad`` (a grasp approached at a roll)."""
    g = -np.asarray(robot.gravity_at_roll(roll_rad), float)
    return g / np.linalg.norm(g)


def _look_quat(position: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera orientation (OpenCV convention: +z forward, +y down) looking from ``position``
    at ``target`` with ``up`` up in the world."""
    fwd = np.asarray(target, float) - np.asarray(position, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, float))
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    return _quat(np.column_stack([right, down, fwd]))


def save_png(img: np.ndarray, path: str | Path) -> Path:
    """Write an image atomically as PNG."""
    import imageio.v3 as iio

    return atomic_write_bytes(path, iio.imwrite("<bytes>", img, extension=".png"))


def screenshot(
    src: ViewSource, path: str | Path, at_s: float | None = None, width: int = 1280, height: int = 800
) -> dict:
    """Render one frame (``at_s``, default the end) in a headless Chromium to a PNG."""
    from vine_plan.view.browser import Browser

    end = float(src.timeline.t_s[-1])
    t = end if at_s is None else at_s
    if not math.isfinite(t) or not 0.0 <= t <= end + 1e-9:
        raise InvalidInputError(f"view: --at = {at_s!r} s: must be within 0-{end:.2f} s (the timeline)")
    viewer = Viewer(src)
    try:
        with Browser(viewer.url, width, height):
            client = viewer.wait_for_client()
            viewer.show(t)
            img = viewer.render(client, width, height)
    finally:
        viewer.stop()
    save_png(img, path)
    return {
        "screenshot": str(path),
        "at_s": round(t, 3) + 0.0,  # never "-0.0"
        "width": width,
        "height": height,
        "nonblank_fraction": round(nonblank(img), 4),
    }


def nonblank(img: np.ndarray) -> float:
    """Fraction of pixels that are not the white background."""
    return float(np.mean(np.any(img < 245, axis=-1)))


def record(src: ViewSource, path: str | Path, speed: float = 1.0) -> dict:
    """Write the whole timeline as a ``.viser`` recording (replay: ``vine-plan view FILE.viser``)."""
    viewer = Viewer(src)
    try:
        ser = viewer.server.get_scene_serializer()
        tl = src.timeline
        for k, t in enumerate(tl.t_s):
            viewer.show(float(t))
            if k + 1 < len(tl.t_s):
                ser.insert_sleep(float(tl.t_s[k + 1] - t) / speed)
        data = ser.serialize()
    finally:
        viewer.stop()
    atomic_write_bytes(path, data)
    return {
        "recording": str(path),
        "frames": len(tl.t_s),
        "bytes": len(data),
        "duration_s": round(float(tl.t_s[-1]), 3),
    }


def replay(path: str | Path, host: str = "127.0.0.1", port: int | None = None):
    """Serve viser's client and a recording over HTTP, offline; returns (server, url)."""
    import viser

    build = Path(viser.__file__).parent / "client" / "build"
    if not (build / "index.html").is_file():
        raise InvalidInputError(f"view: viser's client is not installed ({build})")
    rec = Path(path).resolve()
    port = check_address(host, port)

    class Handler(http.server.SimpleHTTPRequestHandler):
        def translate_path(self, p: str) -> str:
            if p.split("?")[0] == "/recording.viser":
                return str(rec)
            return super().translate_path(p)

        def log_message(self, *a) -> None:
            pass

    class Server(http.server.ThreadingHTTPServer):
        daemon_threads = True

        def handle_error(self, request, client_address) -> None:  # a browser that goes away
            pass

    httpd = Server((host, port), functools.partial(Handler, directory=str(build)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, f"http://{host}:{port}/?playbackPath=/recording.viser"
