"""A headless Chromium for screenshots and the browser test (Debian's ``chromium`` package).

WebGL renders through SwiftShader; the background-networking flags keep Chromium off a
closed network. Run as root it needs ``--no-sandbox``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile

from vine_plan.errors import InvalidInputError

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
    "--mute-audio",
)


def find_browser() -> str | None:
    """Path of a Chromium (``$VINE_PLAN_BROWSER`` first), or None."""
    env = os.environ.get("VINE_PLAN_BROWSER")
    if env:
        return env if shutil.which(env) else None
    for name in NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """A headless Chromium showing one URL until closed (a context manager)."""

    def __init__(self, url: str, width: int = 1280, height: int = 800) -> None:
        exe = find_browser()
        if exe is None:
            raise InvalidInputError(
                "view --screenshot: no Chromium found (install Debian's `chromium`, or set VINE_PLAN_BROWSER)"
            )
        self._profile = tempfile.TemporaryDirectory(prefix="vine_plan_chromium_", ignore_cleanup_errors=True)
        cmd = [exe, *FLAGS, f"--user-data-dir={self._profile.name}", f"--window-size={width},{height}", url]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def close(self) -> None:
        """Stop the browser and remove its profile."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._profile.cleanup()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
