"""The viewer in a real browser: headless Chromium opens the served page and renders it.

Skipped only where no Chromium can be found (CI installs Debian's; with
``VINE_PLAN_REQUIRE_BROWSER=1``, as in ``.ci/run``, a missing browser fails instead).
"""

import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from vine_plan.view.browser import FLAGS, Browser, find_browser

pytestmark = pytest.mark.skipif(
    find_browser() is None and os.environ.get("VINE_PLAN_REQUIRE_BROWSER") != "1",
    reason="no Chromium on this machine (apt-get install chromium; .ci/run does)",
)


def _differs(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels that changed visibly."""
    return float(np.mean(np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > 24))


@pytest.fixture(scope="module")
def served(robot, plan_file):
    from vine_plan.view.server import Viewer
    from vine_plan.view.sources import load_source

    viewer = Viewer(load_source(plan_file, robot))
    browser = Browser(viewer.url, 1000, 700)
    try:
        client = viewer.wait_for_client()
        yield viewer, client
    finally:
        browser.close()
        viewer.stop()


def test_the_page_loads_the_robot_its_tools_and_the_object(served, plan_file):
    from vine_plan.view.server import nonblank

    viewer, client = served
    plan = json.loads(Path(plan_file).read_text())
    carry = next(s for s in plan["segments"] if s["kind"] == "carry")
    t = carry["t_start_s"] + 0.5  # fingers inflated on the torus, on the strawberry
    fingers = f"/robot/tools/{plan['summary']['finger_set']}"
    viewer.slider.value = t
    time.sleep(0.5)
    assert viewer.t_s == pytest.approx(t)
    for name in ("/robot/body", "/robot/torus", "/robot/tail", "/robot/wall_spans", fingers,
                 "/robot/tools/camera_1/body", "/base/roller_w1", "/things/object"):  # fmt: skip
        assert name in viewer.handles, name
    img = viewer.render(client, 1000, 700)
    assert nonblank(img) > 0.05  # not a blank page
    # each of these is really drawn in the browser: hiding it changes the picture
    for name in ("/robot/body", "/things/object", fingers):
        viewer.handles[name].visible = False
        hidden = viewer.render(client, 1000, 700)
        viewer.handles[name].visible = True
        assert _differs(img, hidden) > 0.001, name


def test_moving_the_slider_moves_the_scene(served):
    viewer, client = served
    viewer.slider.value = 0.0
    time.sleep(0.5)
    start = viewer.render(client, 1000, 700)
    viewer.slider.value = 14.0
    time.sleep(0.5)
    assert viewer.t_s == pytest.approx(14.0)  # the slider's callback moved the scene
    grasp = viewer.render(client, 1000, 700)
    assert _differs(start, grasp) > 0.005


def test_play_advances_the_timeline(served):
    viewer, _ = served
    viewer.slider.value = 1.0
    viewer.playing.value = True
    time.sleep(1.5)
    viewer.playing.value = False
    assert viewer.t_s > 1.5


def _cli(*argv):
    r = subprocess.run([sys.executable, "-m", "vine_plan.cli", *argv], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r


def test_cli_screenshots_at_two_times_differ_and_a_recording_replays_offline(plan_file, tmp_path):
    import imageio.v3 as iio

    from vine_plan.view.server import nonblank, replay

    a, b, rec = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "run.viser"
    _cli("view", str(plan_file), "--screenshot", str(a), "--at", "0")
    _cli("view", str(plan_file), "--screenshot", str(b), "--at", "14", "--record", str(rec))
    ia, ib = iio.imread(a), iio.imread(b)
    assert nonblank(ia) > 0.05 and nonblank(ib) > 0.05
    assert _differs(ia, ib) > 0.005
    assert rec.stat().st_size > 10_000
    httpd, url = replay(rec)
    try:
        assert urllib.request.urlopen(url, timeout=10).status == 200
        data = urllib.request.urlopen(url.split("?")[0] + "recording.viser", timeout=10).read()
        assert data == rec.read_bytes()
        shot = tmp_path / "replay.png"
        profile = tmp_path / "profile"
        subprocess.run(
            [find_browser(), *FLAGS, f"--user-data-dir={profile}", "--window-size=900,600",
             f"--screenshot={shot}", "--virtual-time-budget=8000", url],
            capture_output=True, timeout=180, check=False,
        )  # fmt: skip
        assert nonblank(iio.imread(shot)[..., :3]) > 0.05  # the offline client drew the recording
    finally:
        httpd.shutdown()
