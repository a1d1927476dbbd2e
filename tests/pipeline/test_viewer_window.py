"""The real Open3D window, on a virtual X display (Xvfb)."""

import ctypes
import ctypes.util
import os
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.pipeline.viewer_fixtures import (
    foreground,
    gray_fraction,
    gray_pixels,
    load_rgb,
    make_material_folder,
    make_output_folder,
    make_textured_folder,
    red_columns,
    red_fraction,
)
from text2mesh.pipeline import viewer

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def display():
    """A fresh Xvfb server on a display number it picks itself (-displayfd); yields ':N'."""
    executable = shutil.which("Xvfb")
    if executable is None:  # the set-up installs it: its absence is a broken set-up, not a reason to skip
        pytest.fail("Xvfb is not installed: run scripts/bootstrap.sh (make setup), which installs xvfb and libxtst6")
    read_end, write_end = os.pipe()
    server = subprocess.Popen(
        [executable, "-displayfd", str(write_end), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        pass_fds=(write_end,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    os.close(write_end)
    try:
        ready, _, _ = select.select([read_end], [], [], 30)
        number = os.read(read_end, 64).decode().strip() if ready else ""
        if not number.isdigit():
            raise RuntimeError("Xvfb did not report a display number within 30 s")
        yield f":{number}"
    finally:
        os.close(read_end)
        server.terminate()
        server.wait(timeout=30)


@pytest.fixture(scope="module")
def output_folder(tmp_path_factory):
    return make_output_folder(tmp_path_factory.mktemp("window"))


@pytest.fixture
def window_env(display, tmp_path, monkeypatch):
    runtime = tmp_path / "runtime"
    runtime.mkdir(mode=0o700)
    monkeypatch.setenv("DISPLAY", display)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(runtime))
    return dict(os.environ)


def test_display_is_detected(window_env):
    assert viewer.display_available() is True


@pytest.mark.slow
def test_cli_screenshot_of_the_real_window(window_env, tmp_path, output_folder):
    shot = tmp_path / "window.png"
    result = subprocess.run(
        [sys.executable, "cli.py", "view", str(output_folder), "--screenshot", str(shot), "--original", "--size", "400", "300"],
        cwd=ROOT, env=window_env, capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "no display" not in result.stdout  # the window, not the offscreen fallback
    image = load_rgb(shot)
    assert image.shape == (300, 400, 3)
    assert foreground(image).mean() > 0.05  # not blank
    assert red_fraction(image) > 0.03  # the stylized colours
    red, gray = red_columns(image), gray_pixels(image).any(axis=0)
    assert np.flatnonzero(gray).min() > np.flatnonzero(red).max()  # the original mesh on the right


class _Keyboard:
    """Real key presses on the X display through the XTest extension (as a user's would arrive)."""

    def __init__(self):
        x11_name, xtst_name = ctypes.util.find_library("X11"), ctypes.util.find_library("Xtst")
        if not (x11_name and xtst_name):
            pytest.fail("libX11/libXtst are missing: run scripts/bootstrap.sh (make setup), which installs them")
        self.x11, self.xtst = ctypes.CDLL(x11_name), ctypes.CDLL(xtst_name)
        self.x11.XOpenDisplay.restype = ctypes.c_void_p
        self.x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
        self.x11.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
        self.x11.XKeysymToKeycode.restype = ctypes.c_ubyte
        self.x11.XFlush.argtypes = [ctypes.c_void_p]
        self.x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
        self.xtst.XTestFakeKeyEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
        self.xtst.XTestFakeMotionEvent.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_ulong]
        self.display = self.x11.XOpenDisplay(None)

    def press(self, window, key: str, x: int, y: int) -> np.ndarray:
        """Point at (x, y) (no window manager: focus follows the pointer), press ``key``, redraw."""
        self.xtst.XTestFakeMotionEvent(self.display, -1, x, y, 0)
        code = self.x11.XKeysymToKeycode(self.display, ord(key))
        self.xtst.XTestFakeKeyEvent(self.display, code, 1, 0)
        self.xtst.XTestFakeKeyEvent(self.display, code, 0, 0)
        self.x11.XFlush(self.display)
        for _ in range(10):  # let the event reach the window's queue
            time.sleep(0.03)
            image = window.capture()
        return image

    def close(self):
        self.x11.XCloseDisplay(self.display)


@pytest.mark.slow
def test_keys_toggle_gray_geometry_and_original(window_env, output_folder):
    window = viewer.ViewerWindow(viewer.resolve_target(output_folder), viewer.ViewOptions(size=(320, 240)))
    keyboard = _Keyboard()
    try:
        coloured = window.capture()
        assert red_fraction(coloured) > 0.05
        gray = keyboard.press(window, "c", 160, 120)
        assert window.gray
        assert red_fraction(gray) == 0 and gray_fraction(gray) > 0.9
        assert foreground(gray).sum() == pytest.approx(foreground(coloured).sum(), rel=0.05)  # same geometry
        assert red_fraction(keyboard.press(window, "c", 160, 120)) > 0.05 and not window.gray
        assert window.has_original
        beside = keyboard.press(window, "o", 160, 120)
        assert window.original_shown
        assert gray_pixels(beside).sum() > 0.02 * beside.shape[0] * beside.shape[1]
        assert red_fraction(beside) > 0.01
        alone = keyboard.press(window, "o", 160, 120)
        assert not window.original_shown and gray_pixels(alone).sum() == 0
    finally:
        keyboard.close()
        window.close()


def test_key_l_turns_a_pbr_results_light_and_leaves_a_diffuse_ones(window_env, tmp_path, output_folder):
    window = viewer.ViewerWindow(viewer.resolve_target(make_material_folder(tmp_path)),
                                 viewer.ViewOptions(size=(320, 240)))
    keyboard = _Keyboard()
    try:
        before = window.capture()
        turned = keyboard.press(window, "l", 160, 120)
        assert window.light_turn == 30.0
        both = foreground(before) & foreground(turned)
        assert both.sum() > 0.2 * both.size and np.abs(before - turned)[both].mean() > 0.01  # the highlights moved
        assert np.array_equal(foreground(before), foreground(turned))  # the mesh did not
        for _ in range(11):
            back = keyboard.press(window, "l", 160, 120)
        assert window.light_turn == 0.0 and np.abs(back - before).max() <= 1 / 255 + 1e-6
    finally:
        keyboard.close()
        window.close()
    plain = viewer.ViewerWindow(viewer.resolve_target(output_folder), viewer.ViewOptions(size=(320, 240)))
    try:
        assert plain.turn_light(30.0) is False and plain.light_turn == 0.0
    finally:
        plain.close()


@pytest.mark.slow
def test_key_t_switches_to_the_textured_copy_and_back(window_env, tmp_path):
    folder = make_textured_folder(tmp_path)
    window = viewer.ViewerWindow(viewer.resolve_target(folder), viewer.ViewOptions(size=(320, 240)))
    keyboard = _Keyboard()
    try:
        plain = window.capture()
        textured = keyboard.press(window, "t", 160, 120)
        assert window.textured
        both = foreground(plain) & foreground(textured)
        assert both.sum() > 0.2 * both.size
        # The texture shows the vertex colours: Open3D lights textured meshes its own way, so
        # compare chromaticity (each colour over its brightness); an upside-down texture gives ~0.1.
        def chroma(image):
            return image / image.sum(-1, keepdims=True).clip(1e-3)

        assert np.abs(chroma(plain) - chroma(textured))[both].mean() < 0.02
        assert textured[both].std(axis=0).max() > 0.1  # and it is not a plain colour
        keyboard.press(window, "t", 160, 120)
        assert not window.textured
    finally:
        keyboard.close()
        window.close()


@pytest.mark.slow
def test_interactive_window_opens_and_waits(window_env, output_folder):
    process = subprocess.Popen(
        [sys.executable, "cli.py", "view", str(output_folder), "--size", "320", "240"],
        cwd=ROOT, env=window_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        ready, _, _ = select.select([process.stdout], [], [], 60)
        line = process.stdout.readline() if ready else ""
        assert line.startswith("keys:"), (line, process.poll())
        assert process.poll() is None  # the event loop is running
    finally:
        process.terminate()
        process.wait(timeout=30)


@pytest.mark.parametrize("anchor, seen", [((0.0, 0.0), "red"), ((180.0, 0.0), "blue")])
def test_the_window_opens_at_the_runs_anchor(window_env, tmp_path, anchor, seen):
    # red on the +x half, blue on the -x half: the camera's side decides what the window shows
    import json

    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh

    sphere = mesh_from_arrays(*procedural.icosphere(3))
    colours = np.where(sphere.vertices[:, :1] > 0, np.float32([0.9, 0.05, 0.05]), np.float32([0.05, 0.05, 0.9]))
    folder = tmp_path / "run"
    save_mesh(sphere, folder / "mesh.ply", colours.astype(np.float32))
    (folder / "config.json").write_text(json.dumps({"views": {"anchor": list(anchor)}}))
    image = load_rgb(viewer.window_screenshot(viewer.resolve_target(folder), viewer.ViewOptions(size=(200, 160)),
                                              tmp_path / "shot.png"))
    r, b = image[..., 0], image[..., 2]
    red, blue = float(((r > 3 * b) & (r > 0.1)).mean()), float(((b > 3 * r) & (b > 0.1)).mean())
    assert (red > 5 * blue) if seen == "red" else (blue > 5 * red), (red, blue)


@pytest.mark.slow
def test_keys_step_through_a_morph_folders_frames(window_env, tmp_path):
    import json

    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh

    sphere = mesh_from_arrays(*procedural.icosphere(3))
    folder = tmp_path / "morph"
    for index, colour in enumerate(([0.9, 0.05, 0.05], [0.5, 0.5, 0.5], [0.05, 0.05, 0.9])):
        save_mesh(sphere, folder / f"morph_{index:03d}.ply", np.tile(np.float32([colour]), (len(sphere.vertices), 1)))
    (folder / "morph.json").write_text(json.dumps({"steps": 2, "anchor": [90.0, 0.0]}))
    window = viewer.ViewerWindow(viewer.resolve_target(folder), viewer.ViewOptions(size=(320, 240)))
    keyboard = _Keyboard()
    try:
        assert window.frame == 0 and red_fraction(window.capture()) > 0.05
        middle = keyboard.press(window, "n", 160, 120)
        assert window.frame == 1 and red_fraction(middle) == 0 and gray_fraction(middle) > 0.9
        last = keyboard.press(window, "n", 160, 120)
        r, b = last[..., 0], last[..., 2]
        assert window.frame == 2 and ((b > 3 * r) & (b > 0.1)).mean() > 0.05
        assert window.frame == 2 and red_fraction(keyboard.press(window, "n", 160, 120)) > 0.05  # wraps to frame 0
        assert window.frame == 0
        keyboard.press(window, "b", 160, 120)
        assert window.frame == 2
    finally:
        keyboard.close()
        window.close()


def _blue_fraction(image: np.ndarray) -> float:
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return float(np.mean((b > 0.1) & (b > 3 * r) & (b > 3 * g)))


@pytest.mark.slow
def test_follow_shows_each_new_preview_of_a_running_run_and_keeps_the_camera(window_env, tmp_path, capsys):
    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh
    from text2mesh.pipeline.run.folders import RunFolder
    from text2mesh.pipeline.run.watch import set_preview_state

    folder = tmp_path / "run"
    sphere = mesh_from_arrays(*procedural.icosphere(3))
    red, blue = (np.tile(np.float32(colour), (len(sphere.vertices), 1)) for colour in ((0.9, 0.1, 0.1), (0.1, 0.1, 0.9)))
    save_mesh(sphere, folder / "preview.ply", red)
    set_preview_state(RunFolder(folder).preview, "running", iteration=10, iterations=100, similarity=0.2)
    target = viewer.resolve_target(folder)
    assert target.mesh_path == folder / "preview.ply"  # no mesh.ply yet: the run's preview is shown
    window = viewer.ViewerWindow(target, viewer.ViewOptions(size=(320, 240), follow=True))
    try:
        first = window.capture()
        assert red_fraction(first) > 0.05 and _blue_fraction(first) == 0
        assert not window.follow_step()  # nothing new
        save_mesh(sphere, folder / "preview.ply", blue)  # the run writes its next preview
        set_preview_state(RunFolder(folder).preview, "running", iteration=20, iterations=100, similarity=0.25)
        deadline = time.monotonic() + 10
        shown = window.capture()
        while _blue_fraction(shown) == 0 and time.monotonic() < deadline:  # the window's own polling
            time.sleep(0.05)
            shown = window.capture()
        assert _blue_fraction(shown) > 0.05 and red_fraction(shown) == 0
        assert foreground(shown).sum() == pytest.approx(foreground(first).sum(), rel=0.02)  # the same view
        assert f"{folder}: iteration 20 of 100, similarity 0.2500, running" in capsys.readouterr().out
    finally:
        window.close()


@pytest.mark.slow
def test_live_opens_the_window_beside_the_run_closing_it_keeps_training_and_ctrl_c_checkpoints(window_env, tmp_path):
    import json
    import re
    import selectors
    import signal

    from tests.common import procedural
    from text2mesh.io import mesh_from_arrays, save_mesh

    mesh, out = tmp_path / "sphere.obj", tmp_path / "run"
    save_mesh(mesh_from_arrays(*procedural.icosphere(3)), mesh)
    run = subprocess.Popen(
        [sys.executable, "cli.py", "stylize", str(mesh), "a red sphere", "--encoder", "demo", "--anchor", "90", "15",
         "--iterations", "2000", "--preview-every", "2", "--no-progress", "--texture", "0", "--turntable-frames", "0",
         "--no-progressive", "--out", str(out), "--live"],
        cwd=ROOT, env=window_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    selector = selectors.DefaultSelector()
    selector.register(run.stdout, selectors.EVENT_READ)

    def line_matching(pattern: str, timeout: float = 120) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if selector.select(timeout=0.5):
                line = run.stdout.readline()
                found = re.search(pattern, line)
                if found:
                    return found
            elif run.poll() is not None:
                break
        pytest.fail(f"no line matching {pattern!r} (the run's exit: {run.poll()}, stderr: {run.stderr.read()[-500:]})")

    viewer_pid = None
    try:
        viewer_pid = int(line_matching(rf"live view of {re.escape(str(out))} opened \(pid (\d+)\)").group(1))
        line_matching(rf"{re.escape(str(out))}: iteration \d+ of 2000, similarity [\d.]+, running")  # the window's
        os.kill(viewer_pid, signal.SIGTERM)  # the user closes the window
        shown = json.loads((out / "preview.json").read_text())["iteration"]
        deadline = time.monotonic() + 60
        while json.loads((out / "preview.json").read_text())["iteration"] <= shown + 4 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert run.poll() is None and json.loads((out / "preview.json").read_text())["iteration"] > shown + 4
        run.send_signal(signal.SIGINT)  # Ctrl-C in the terminal
        assert run.wait(timeout=120) == 130
        assert "stopped after iteration" in run.stderr.read()
        assert (out / "field.pt").is_file() and json.loads((out / "preview.json").read_text())["state"] == "stopped"
    finally:
        run.kill()
        if viewer_pid is not None:
            try:
                os.kill(viewer_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.slow
def test_the_window_looks_like_the_offscreen_render_and_prints_no_stray_line(display, tmp_path, output_folder):
    """Same camera, same framing, the renderer's own light: the window's screenshot is the offscreen one."""
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}  # a bare X server's session
    env["DISPLAY"] = display
    shots = {}
    for name, extra in (("window", env), ("offscreen", {k: v for k, v in env.items() if k != "DISPLAY"})):
        shots[name] = tmp_path / f"{name}.png"
        done = subprocess.run([sys.executable, "cli.py", "view", str(output_folder), "--screenshot", str(shots[name]),
                               "--size", "320", "240"], cwd=ROOT, env=extra, capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stderr
        assert "XDG_RUNTIME_DIR" not in done.stdout + done.stderr
        assert ("no display" in done.stdout) == (name == "offscreen")
    window, offscreen = load_rgb(shots["window"]), load_rgb(shots["offscreen"])
    shown, expected = foreground(window), foreground(offscreen)
    assert (shown & expected).sum() / (shown | expected).sum() > 0.98  # the same silhouette
    both = shown & expected
    assert window[..., 0][both].std() > 0.1  # shaded, not a flat silhouette
    assert np.corrcoef(window[..., 0][both], offscreen[..., 0][both])[0, 1] > 0.95  # lit from the same side
    assert np.abs(window - offscreen)[both].mean() < 0.03
