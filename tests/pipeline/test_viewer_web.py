"""The viewer served to a browser: a real headless Chromium opens the page, and its pixels show the
run's preview from the run's anchor as ``--screenshot`` renders it; with --follow a new preview
reaches the open page; the keys and the mouse work; the terminal holds only the viewer's own lines."""

import json
import selectors
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.common import ctrl_c_as_in_a_terminal, interrupted, procedural, reaped
from tests.pipeline.viewer_browser import Browser
from tests.pipeline.viewer_fixtures import foreground, gray_fraction, load_rgb, make_textured_folder
from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline import viewer
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.watch import set_preview_state
from text2mesh.pipeline.viewer.web import check_web

ROOT = Path(__file__).resolve().parents[2]
SIZE = (320, 240)
RED, BLUE, GREEN = (0.9, 0.05, 0.05), (0.05, 0.05, 0.9), (0.05, 0.8, 0.05)
VIEW = "#view, video"  # the page's picture: a canvas of ours (or the video element a streamed view would use)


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


def _share(image: np.ndarray, colour) -> float:
    """Share of the foreground pixels whose hue is ``colour``'s (its strongest channel clearly ahead)."""
    mask = foreground(image)
    strongest = int(np.argmax(colour))
    others = [c for c in range(3) if c != strongest]
    hue = (image[..., strongest] > 0.1) & np.all(image[..., strongest, None] > 3 * image[..., others], axis=-1)
    return float((hue & mask).sum() / max(mask.sum(), 1))


def _overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two images' foregrounds (0 for pictures of different sizes)."""
    if a.shape != b.shape:
        return 0.0
    fa, fb = foreground(a), foreground(b)
    return float((fa & fb).sum() / max((fa | fb).sum(), 1))


def _half_and_half_run(root: Path, anchor) -> Path:
    """A running run's folder: a preview sphere red where x > 0 and blue elsewhere, an anchor, an original."""
    folder = root / "run"
    sphere = mesh_from_arrays(*procedural.icosphere(3), frame=None)
    colours = np.where(sphere.vertices[:, :1] > 0, np.float32(RED), np.float32(BLUE)).astype(np.float32)
    save_mesh(sphere, folder / "preview.ply", colours)
    save_mesh(mesh_from_arrays(*procedural.cube()), root / "input.obj")
    (folder / "config.json").write_text(json.dumps({"mesh": str(root / "input.obj"), "views": {"anchor": anchor}}))
    set_preview_state(RunFolder(folder).preview, "running", iteration=10, iterations=100, similarity=0.2)
    return folder


def _offscreen(folder: Path, tmp_path: Path, name: str, **options) -> np.ndarray:
    options = viewer.ViewOptions(size=SIZE, **options)
    return load_rgb(viewer.offscreen_screenshot(viewer.resolve_target(folder), options, tmp_path / name))


def _serve(folder: Path, port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "cli.py", "view", str(folder), "--web", str(port), "--size",
                             str(SIZE[0]), str(SIZE[1]), *extra], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_as_in_a_terminal)


def _shown(browser: Browser, check, what: str) -> np.ndarray:
    """The view once ``check(image)`` holds (the page fetches and draws on its own time)."""
    def picture():
        image = browser.screenshot(VIEW)
        return image if image is not None and check(image) else None

    return browser.wait_for(picture, 30, what)


@pytest.mark.slow
def test_the_browser_shows_the_preview_from_the_run_s_anchor_and_each_new_preview(tmp_path):
    # azimuth 0 puts the camera on +x: from the anchor only the red half shows; the default view (90, 20)
    # would show both halves
    folder = _half_and_half_run(tmp_path, [0.0, 0.0])
    port = _free_port()
    process = _serve(folder, port, "--follow")
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    with reaped(process):
        printed = _lines_until(process, selector, f"serving the viewer at http://localhost:{port}", 90)
        expected = _offscreen(folder, tmp_path, "anchor.png")
        assert _share(expected, RED) > 0.95  # the reference itself sees the anchor's half
        with Browser((SIZE[0] + 40, SIZE[1] + 120)) as browser:
            browser.open(f"http://localhost:{port}/")
            first = _shown(browser, lambda image: foreground(image).mean() > 0.2, "the preview mesh")
            assert first.shape[:2] == (SIZE[1], SIZE[0])
            assert _share(first, RED) > 0.95 and _share(first, BLUE) < 0.01
            assert _overlap(first, expected) > 0.97  # framed as --screenshot frames it
            both = foreground(first) & foreground(expected)
            assert np.abs(first[both] - expected[both]).mean() < 0.03  # and lit as it lights it
            assert "iteration 10 of 100" in browser.evaluate("document.getElementById('caption').textContent")

            left, top = browser.evaluate("(() => { const r = document.getElementById('view')"
                                         ".getBoundingClientRect(); return [r.x, r.y]; })()")
            middle = top + SIZE[1] / 2
            browser.drag((left + 40, middle), (left + 265, middle))  # 0.4 degrees a pixel: a quarter turn
            turned = _shown(browser, lambda image: _share(image, BLUE) > 0.2, "the turned view")
            assert _share(turned, RED) > 0.2  # half of each: the camera went round
            browser.press("r")  # back to the run's view
            _shown(browser, lambda image: np.abs(image - first).mean() < 0.005, "the anchor view again")

            sphere = mesh_from_arrays(*procedural.icosphere(3), frame=None)
            save_mesh(sphere, folder / "preview.ply", np.tile(np.float32(GREEN), (len(sphere.vertices), 1)))
            set_preview_state(RunFolder(folder).preview, "running", iteration=20, iterations=100, similarity=0.25)
            printed += _lines_until(process, selector, f"{folder}: iteration 20 of 100, similarity 0.2500, running", 30)
            green = _shown(browser, lambda image: _share(image, GREEN) > 0.95, "the new preview")
            assert _overlap(green, first) > 0.97  # the camera stayed
            assert "iteration 20 of 100" in browser.evaluate("document.title")

            browser.press("c")
            _shown(browser, lambda image: gray_fraction(image) > 0.95, "gray geometry")
            browser.press("c")
            browser.press("o")  # the original cube beside the result, both framed as --screenshot --original
            with_original = _offscreen(folder, tmp_path, "original.png", show_original=True)
            _shown(browser, lambda image: _overlap(image, with_original) > 0.95, "the original beside the result")
        assert process.poll() is None  # still serving
        out, err = interrupted(process)
    assert process.returncode == 130
    # only the viewer's own lines: no renderer, WebRTC or per-request chatter
    assert printed + out.splitlines() == [printed[0], f"{folder}: iteration 20 of 100, similarity 0.2500, running"]
    assert err.strip() == "interrupted"


@pytest.mark.slow
def test_the_textured_copy_in_the_browser_is_the_textured_screenshot(tmp_path):
    folder = make_textured_folder(tmp_path)
    port = _free_port()
    process = _serve(folder, port, "--textured")
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    with reaped(process):
        _lines_until(process, selector, "serving the viewer", 90)
        expected = _offscreen(folder, tmp_path, "textured.png", textured=True)
        colours = _offscreen(folder, tmp_path, "colours.png")
        with Browser((SIZE[0] + 40, SIZE[1] + 120)) as browser:
            browser.open(f"http://localhost:{port}/")
            shown = _shown(browser, lambda image: _overlap(image, expected) > 0.97, "the textured copy")
            both = foreground(shown) & foreground(expected)
            assert np.abs(shown[both] - expected[both]).mean() < 0.04  # the texture the right way up
            browser.press("t")  # the vertex colours
            _shown(browser, lambda image: np.abs(image - colours)[foreground(colours)].mean() < 0.04,
                   "the vertex colours")


@pytest.mark.slow
def test_textured_without_a_textured_copy_is_one_line(tmp_path):
    folder = _half_and_half_run(tmp_path, [0.0, 0.0])
    # in a process of its own: a viewer that does not refuse serves for ever, and the timeout is the failure
    result = subprocess.run([sys.executable, "cli.py", "view", str(folder), "--web", str(_free_port()), "--textured"],
                            cwd=ROOT, capture_output=True, text=True, timeout=90)
    err = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(err) == 1 and "mesh_textured.obj" in err[0] and "bake" in err[0]
    assert result.stdout == ""


def test_what_keeps_the_web_viewer_from_starting_is_one_line():
    with pytest.raises(ConfigError, match=r"--web takes a TCP port in 1\.\.65535, got 0"):
        check_web(0)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(Text2MeshError, match=rf"--web {port}: the port is in use; give another"):
            check_web(port)


def test_a_port_an_earlier_viewer_just_closed_is_free():
    # the viewer's server closes each HTTP connection first, and the side that closes first keeps the
    # port in TIME_WAIT for a minute: a viewer stopped while a page was open leaves its port so, and a
    # new one on that port must start (a page in another process connects: this one's sockets may not)
    with socket.socket() as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the viewer's HTTP server binds
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        page = subprocess.Popen([sys.executable, "-c", f"import socket; socket.create_connection(('127.0.0.1', {port}))"
                                 ".recv(1)"])
        served, _ = listener.accept()
        served.close()  # the server's side closes first
        page.wait(timeout=30)
    check_web(port)
