"""The Rerun web viewer shows a g2g recording: served on loopback, opened in headless Chromium.

Needs Debian's chromium (/usr/bin/chromium) and playwright-core from npm (.ci/run installs both:
``apt-get install -y chromium`` and ``npm install --prefix .ci/node playwright-core``; or point
G2G_PLAYWRIGHT_NODE_PATH at a node_modules folder holding it). Skips, saying which is missing, otherwise.
The viewer draws into a canvas, so the check reads the screenshot: the object (grey), the source hand
(blue) and the target hand with its trajectory (orange) must all be visible; the screenshot is kept
as ``rerun_web.png`` (and ``rerun_web-filter.png``: the streams tree filtered to "k0", showing the
sample's target_hand, trajectory, contacts, anchors, verdict, pushes) in the test's tmp folder for a person
to look at. Analytics are disabled.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(__file__).parent / "browser" / "rerun_screenshot.js"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")


def _node_path() -> str | None:
    for cand in (os.environ.get("G2G_PLAYWRIGHT_NODE_PATH"), str(ROOT / ".ci/node/node_modules")):
        if cand and (Path(cand) / "playwright-core").is_dir():
            return cand
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _need() -> str | None:
    if not Path(CHROMIUM).exists():
        return f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    if shutil.which("node") is None:
        return "no node on PATH (apt-get install nodejs npm)"
    if _node_path() is None:
        return "playwright-core not found (npm install --prefix .ci/node playwright-core)"
    return None


@pytest.mark.skipif(_need() is not None, reason=str(_need()))
def test_web_viewer_shows_object_hands_and_trajectory(tmp_path: Path) -> None:
    from test_rerun_log import make_fake_run

    from g2g.objects import load_object_set
    from g2g.viz.rerun_log import SOURCE_COLOR, TARGET_COLOR, log_translations, rerun_binary

    run = make_fake_run(tmp_path / "run")
    rrd = log_translations(run / "translations", run / "t.rrd", objects=load_object_set("procedural"))
    env = {**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "xdg")}
    subprocess.run([rerun_binary(), "analytics", "disable"], env=env, capture_output=True, timeout=60, check=True)
    web, grpc = _free_port(), _free_port()
    server = subprocess.Popen([rerun_binary(), str(rrd), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port",
                               str(web), "--port", str(grpc)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        t0 = time.time()
        while True:
            try:
                socket.create_connection(("127.0.0.1", web), timeout=1).close()
                break
            except OSError:
                assert time.time() - t0 < 60 and server.poll() is None, "rerun --serve-web did not start"
                time.sleep(0.5)
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl"
        shot = tmp_path / "rerun_web.png"
        proc = subprocess.run(["node", str(SCRIPT), url, str(shot), "30000"], capture_output=True, text=True,
                              env={**env, "NODE_PATH": _node_path(), "CHROMIUM": CHROMIUM, "FILTER": "k0"}, timeout=500)
        assert proc.returncode == 0, proc.stderr[-2000:]
    finally:
        server.terminate()
        server.wait(timeout=30)
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "Rerun Viewer" in info["ax"]
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    h, w, _ = img.shape
    view = img[int(0.05 * h):int(0.75 * h), int(0.12 * w):int(0.47 * w)]  # the 3D view

    def near(color, tol: float) -> int:
        c = np.asarray(color, float)
        pix = view.reshape(-1, 3).astype(float)
        # same hue under shading: compare normalised colours, ignore dark/bright extremes
        norm = pix / np.maximum(pix.sum(1, keepdims=True), 1)
        return int((np.abs(norm - c / c.sum()).sum(1) < tol).sum())

    assert near(TARGET_COLOR, 0.08) > 500, "target hand (orange) not visible"
    assert near(SOURCE_COLOR, 0.08) > 500, "source hand (blue) not visible"
    grey = (np.abs(view - view.mean(2, keepdims=True)).max(2) < 6) & (view.mean(2) > 90) & (view.mean(2) < 200)
    assert grey.sum() > 2000, "object (grey) not visible"
