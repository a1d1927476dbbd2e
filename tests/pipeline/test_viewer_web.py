"""The viewer served to a browser (Open3D's WebRTC visualizer): headless Chromium opens the page and
the viewer's video appears; with --follow a new preview reaches it."""

import os
import selectors
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.common import procedural
from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline.run.watch import set_preview_state
from text2mesh.pipeline.viewer.web import check_web

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _lines_until(process, selector, wanted: str, timeout: float) -> list[str]:
    """The process's stdout lines up to the first that contains ``wanted`` (fails after ``timeout`` s)."""
    lines, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not selector.select(timeout=0.5):
            if process.poll() is not None:
                break
            continue
        line = process.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip("\n"))
        if wanted in line:
            return lines
    pytest.fail(f"no line with {wanted!r} within {timeout} s; the viewer printed {lines} (exit {process.poll()})")


def _sphere(folder: Path, colour) -> None:
    sphere = mesh_from_arrays(*procedural.icosphere(3))
    save_mesh(sphere, folder / "preview.ply", np.tile(np.float32(colour), (len(sphere.vertices), 1)))


@pytest.mark.slow
def test_headless_chromium_opens_the_page_and_the_viewer_s_video_appears(tmp_path):
    chromium = shutil.which("chromium")
    if chromium is None:  # the set-up installs it: its absence is a broken set-up, not a reason to skip
        pytest.fail("chromium is not installed: run scripts/bootstrap.sh (make setup)")
    folder = tmp_path / "run"
    _sphere(folder, (0.9, 0.1, 0.1))
    set_preview_state(folder, "running", iteration=10, iterations=100, similarity=0.2)
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}  # a server without a display
    process = subprocess.Popen([sys.executable, "cli.py", "view", str(folder), "--web", str(port), "--follow",
                                "--size", "320", "240"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True)
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    try:
        _lines_until(process, selector, f"serving the viewer at http://localhost:{port}", 90)
        page = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom",
                               "--virtual-time-budget=8000", f"http://localhost:{port}"],
                              capture_output=True, text=True, timeout=90)
        assert "Open3D WebVisualizer" in page.stdout
        assert 'id="video_window_0"' in page.stdout  # the page connected and made the viewer's video
        _sphere(folder, (0.1, 0.1, 0.9))  # the run writes its next preview
        set_preview_state(folder, "running", iteration=20, iterations=100, similarity=0.25)
        _lines_until(process, selector, f"{folder}: iteration 20 of 100, similarity 0.2500, running", 30)
        assert process.poll() is None  # still serving
    finally:
        process.kill()
        process.wait(timeout=30)


def test_what_keeps_the_web_viewer_from_starting_is_one_line():
    with pytest.raises(ConfigError, match=r"--web takes a TCP port in 1\.\.65535, got 0"):
        check_web(0)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(Text2MeshError, match=rf"--web {port}: the port is in use; give another"):
            check_web(port)
